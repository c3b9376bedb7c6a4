//! `muse bench`: speed measurements that go into the README. Each target is
//! run several times and the median reported, since the machine is shared.

use std::time::Instant;

use anyhow::{Context, Result};

use burn::tensor::Device;
use muse_core::data::GrayImage;
use muse_estimator::compute::{ComputeDevice, seeded};
use muse_estimator::inference::predict::MuseEstimator;
use muse_estimator::inference::stream::MuseStream;
use muse_estimator::kernels::scan::kernel::{
    ScanInputs, ScanShape, selective_scan, selective_scan_backward,
};
use muse_estimator::network::encoders::FeatureEncoders;
use muse_estimator::network::encoders::inertial::{INERTIAL_WINDOW_SAMPLES, ImuWindow};
use muse_estimator::network::encoders::keypoint::Thumbnail;
use muse_estimator::network::model::{
    CovarianceBase, Modalities, ModelSpec, MuseConfig, MuseMode, TokenLayout,
};
use muse_estimator::records::inputs::{batch, fit_normalisation};
use muse_estimator::records::synthetic::mis_scaled_flight;
use muse_estimator::records::window::{StreamInputs, WINDOW_FRAMES, Window};
use muse_estimator::training::train::{TrainOptions, Trainer, windows_of};
use muse_scenarios::generate::generate;
use muse_scenarios::runner::vio_calibration;
use muse_scenarios::scenario::Scenario;
use muse_sim::dynamics::arena::{Arena, ArenaSpec};
use muse_sim::flight::{Recording, fly};
use muse_sim::render::{BenchConfig, benchmark};
use muse_vio::odometry::{ImuFeed, Vio, VioParams};

/// Median of the values (which must not be empty).
fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Median wall time of `repeats` runs of `work` (at least one), s, after
/// one untimed warm-up run.
fn median_wall_s(repeats: usize, work: &dyn Fn()) -> f64 {
    work();
    median(
        (0..repeats.max(1))
            .map(|_| {
                let started = Instant::now();
                work();
                started.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

/// Times `generate` of `scenario` into a temporary folder, and the flight
/// alone into memory, `repeats` times each; prints simulated seconds per
/// wall second.
pub fn bench_generate(scenario: &Scenario, repeats: usize) -> Result<()> {
    let repeats = repeats.max(1);
    let dir = tempfile::tempdir().context("temporary folder for the benchmark")?;
    let (spec, motion) = scenario.build()?;
    let mut flight_s = Vec::new();
    let mut generate_s = Vec::new();
    for i in 0..repeats {
        let started = Instant::now();
        let mut recording = Recording::default();
        fly(&spec, &motion, &mut recording, &mut |_| {})?;
        flight_s.push(started.elapsed().as_secs_f64());

        let started = Instant::now();
        generate(
            scenario,
            &dir.path().join(format!("run{i}")),
            false,
            &mut |_| {},
        )?;
        generate_s.push(started.elapsed().as_secs_f64());
    }
    let simulated = scenario.duration_s;
    let (flight, full) = (median(flight_s), median(generate_s));
    let cameras = match (scenario.camera.enabled, scenario.camera.motion_blur) {
        (false, _) => "no cameras".to_string(),
        (true, blur) => format!(
            "stereo {}x{} at {} Hz, motion blur {}",
            scenario.camera.resolution[0],
            scenario.camera.resolution[1],
            scenario.camera.rate_hz,
            if blur { "on" } else { "off" }
        ),
    };
    println!(
        "generate {} ({simulated:.0} s simulated, {cameras}, median of {repeats}):",
        scenario.name
    );
    println!(
        "  flight in memory (physics, control, sensors): {flight:.3} s wall, {:.1}x real time",
        simulated / flight
    );
    println!(
        "  full generate (flight and every file): {full:.3} s wall, {:.1}x real time",
        simulated / full
    );
    Ok(())
}

/// Times the renderer alone on stereo pairs in the default room: 376 x 240
/// and 752 x 480 sharp, and 376 x 240 with 2 and 8 blur sub-frames.
pub fn bench_render(pairs: usize) -> Result<()> {
    let arena = Arena::new(ArenaSpec::default())?;
    for (width, height, subframes_per_view) in
        [(376, 240, 1), (752, 480, 1), (376, 240, 2), (376, 240, 8)]
    {
        let config = BenchConfig {
            width,
            height,
            subframes_per_view,
            pairs,
        };
        let report = benchmark(&arena, &config)?;
        println!(
            "render {width} x {height}, {subframes_per_view} sub-frame(s) per eye: {:.0} stereo pairs/s ({:.2} ms mean, {:.2} ms max) on {}",
            report.pairs_per_s, report.mean_ms, report.max_ms, report.adapter
        );
    }
    Ok(())
}

/// Times the VIO alone on one core (front end and filter, in one rayon
/// thread) over the IMU samples and stereo pairs of `scenario`, flown and
/// rendered into memory first; prints frames per second.
pub fn bench_vio(scenario: &Scenario, repeats: usize) -> Result<()> {
    if !scenario.camera.enabled {
        anyhow::bail!("scenario {} has no camera to run the VIO on", scenario.name);
    }
    let repeats = repeats.max(1);
    let (spec, motion) = scenario.build()?;
    let mut recording = Recording::default();
    fly(&spec, &motion, &mut recording, &mut |_| {})?;
    let calibration = vio_calibration(&spec)?;
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .context("a one-thread pool for the benchmark")?;
    let mut wall_s = Vec::new();
    let mut estimates = 0;
    for _ in 0..repeats {
        let mut vio = Vio::new(calibration.clone(), VioParams::default())?;
        let started = Instant::now();
        estimates = one_thread.install(|| -> Result<usize> {
            let mut produced = 0;
            let mut imu = ImuFeed::new(&recording.imu);
            for frame in &recording.frames {
                imu.push_through(&mut vio, frame.timestamp_ns)?;
                produced += vio
                    .push_frame(frame.timestamp_ns, &frame.left, &frame.right)?
                    .len();
            }
            Ok(produced)
        })?;
        wall_s.push(started.elapsed().as_secs_f64());
    }
    let wall = median(wall_s);
    let frames = recording.frames.len();
    println!(
        "vio {} ({frames} stereo pairs {}x{} at {} Hz, {estimates} poses, one thread, median of {repeats}): {wall:.3} s wall, {:.0} frames/s, {:.2} ms per frame",
        scenario.name,
        scenario.camera.resolution[0],
        scenario.camera.resolution[1],
        scenario.camera.rate_hz,
        frames as f64 / wall,
        1e3 * wall / frames as f64
    );
    Ok(())
}

/// Windows of synthetic mis-scaled flights (no rendering needed), and the
/// paper-sized model for them.
fn synthetic_windows(count: usize) -> (Vec<Window>, MuseConfig) {
    let flight = mis_scaled_flight("bench", WINDOW_FRAMES + count, 0.05, 0.002, 1);
    let spec = ModelSpec {
        mode: MuseMode::NonZeroMean,
        layout: TokenLayout::Concatenated,
        modalities: Modalities::ALL,
        inputs: StreamInputs::PRETRAINED,
        covariance_base: CovarianceBase::Free,
    };
    let windows = windows_of(&[&flight], WINDOW_FRAMES, 1, spec.inputs);
    let config = MuseConfig::paper(
        spec,
        fit_normalisation(&windows, spec.inputs),
        "bench".into(),
    );
    (windows, config)
}

/// Times MUSE training steps (forward, backward, both AdamW updates) at the
/// paper's sizes: `batch` windows of T = 100 frames, 300 tokens, on every
/// core rayon sees; prints the median step.
pub fn bench_train_step(batch: usize, steps: usize, device: ComputeDevice) -> Result<()> {
    let (windows, config) = synthetic_windows(batch);
    let refs: Vec<&Window> = windows.iter().take(batch).collect();
    let mut trainer = Trainer::new(
        config,
        TrainOptions::default(),
        &device.device()?.autodiff(),
    );
    trainer
        .step(&refs)
        .map_err(|(term, value)| anyhow::anyhow!("{term} is {value} in the warm-up step"))?;
    let mut wall_s = Vec::new();
    for _ in 0..steps.max(1) {
        let started = Instant::now();
        trainer
            .step(&refs)
            .map_err(|(term, value)| anyhow::anyhow!("{term} is {value}"))?;
        wall_s.push(started.elapsed().as_secs_f64());
    }
    println!(
        "muse train step on {device} (batch {batch}, {} tokens, width 128, 4 blocks, {} rayon threads, the batch in {} shard(s), median of {}): {:.3} s",
        3 * WINDOW_FRAMES,
        rayon::current_num_threads(),
        trainer.shards(),
        wall_s.len(),
        median(wall_s)
    );
    Ok(())
}

/// Times MUSE inference on one core: one window at batch 1 as
/// `MuseEstimator::predict` runs it (the plain-loop network on the CPU)
/// and through burn's forward pass, and the streaming update per frame
/// (interleaved layout); prints medians.
pub fn bench_inference(repeats: usize, window_device: ComputeDevice) -> Result<()> {
    let (windows, config) = synthetic_windows(1);
    let device = window_device.device()?;
    let model = seeded(&device, 0, |device| config.init(device));
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .context("a one-thread pool for the benchmark")?;
    let estimator = MuseEstimator::new(model.clone(), config.clone());
    let (predict_s, forward_s) = one_thread.install(|| {
        let input = batch(
            &[&windows[0]],
            &config.normalisation,
            config.spec.covariance_base,
            &device,
        )
        .input;
        (
            median_wall_s(repeats, &|| {
                std::hint::black_box(estimator.predict(&windows[0]));
            }),
            median_wall_s(repeats, &|| {
                let output = model.forward(&input);
                let _ = output.ldl.into_data();
            }),
        )
    });
    println!(
        "muse inference on {window_device}, one window of {} frames at batch 1 (`MuseEstimator::predict`: inputs, network, Gaussians), one thread, median of {}: {:.2} ms; burn's forward pass alone: {:.2} ms",
        WINDOW_FRAMES,
        repeats.max(1),
        1e3 * predict_s,
        1e3 * forward_s
    );
    let flight = mis_scaled_flight("bench", WINDOW_FRAMES, 0.05, 0.002, 2);
    let mut interleaved = config;
    interleaved.spec.layout = TokenLayout::Interleaved;
    let model = seeded(&Device::flex(), 0, |device| interleaved.init(device));
    let mut stream = MuseStream::new(&model, &interleaved)?;
    let mut update_s = Vec::new();
    for _ in 0..repeats.max(1).div_ceil(10) {
        stream.reset();
        for frame in &flight.frames {
            let started = Instant::now();
            std::hint::black_box(stream.push(frame));
            update_s.push(started.elapsed().as_secs_f64());
        }
    }
    println!(
        "muse streaming update (interleaved layout, one frame = 3 tokens), one thread, median of {}: {:.3} ms",
        update_s.len(),
        1e3 * median(update_s)
    );
    bench_encoders(&one_thread, repeats)
}

/// Times the selective-scan kernel alone at one training step's size
/// (`batch` sequences of 300 tokens, 256 channels, 16 states, as each of
/// the 4 Mamba blocks runs it) on every core rayon sees: forward, and
/// backward (which recomputes the states); prints medians, and
/// nanoseconds per state element and core.
pub fn bench_scan(batch: usize, repeats: usize) -> Result<()> {
    let shape = ScanShape {
        batch,
        length: 3 * WINDOW_FRAMES,
        channels: 256,
        state: 16,
    };
    // Fixed values in Mamba's ranges: raw steps in (-7, 0), A in (-8, -0.5).
    let pattern = |len: usize, low: f32, high: f32| -> Vec<f32> {
        (0..len)
            .map(|k| low + (high - low) * ((k * 7919 % 1013) as f32 / 1013.0))
            .collect()
    };
    let sequence = shape.sequence_len();
    let (u, delta, z) = (
        pattern(sequence, -1.0, 1.0),
        pattern(sequence, -7.0, 0.0),
        pattern(sequence, -3.0, 3.0),
    );
    let a = pattern(shape.state_matrix_len(), -8.0, -0.5);
    let (b, c) = (
        pattern(shape.input_matrix_len(), -1.0, 1.0),
        pattern(shape.input_matrix_len(), -1.0, 1.0),
    );
    let d = pattern(shape.channels, -1.0, 1.0);
    let grad_y = pattern(sequence, -1.0, 1.0);
    let inputs = ScanInputs {
        shape,
        u: &u,
        delta: &delta,
        a: &a,
        b: &b,
        c: &c,
        d: &d,
        z: &z,
    };
    let forward_s = median_wall_s(repeats, &|| {
        std::hint::black_box(selective_scan(&inputs));
    });
    let backward_s = median_wall_s(repeats, &|| {
        std::hint::black_box(selective_scan_backward(&inputs, &grad_y));
    });
    let threads = rayon::current_num_threads();
    let per_element_ns =
        |wall_s: f64| 1e9 * wall_s * threads as f64 / (sequence * shape.state) as f64;
    println!(
        "selective scan (batch {batch}, {} tokens, {} channels, {} states, {threads} rayon threads, median of {}): forward {:.1} ms ({:.2} ns per state element and core), backward {:.1} ms ({:.2} ns)",
        shape.length,
        shape.channels,
        shape.state,
        repeats.max(1),
        1e3 * forward_s,
        per_element_ns(forward_s),
        1e3 * backward_s,
        per_element_ns(backward_s),
    );
    Ok(())
}

/// Times the frozen encoders' work per frame on one thread: the thumbnails
/// of a 376 x 240 stereo pair and the keypoint encoder on them, and the
/// inertial encoder on one second of IMU; prints medians.
fn bench_encoders(pool: &rayon::ThreadPool, repeats: usize) -> Result<()> {
    let encoders = FeatureEncoders::shipped()?;
    let image = GrayImage {
        width: 376,
        height: 240,
        pixels: (0..376 * 240)
            .map(|k: u32| (k * 7919 % 251) as u8)
            .collect(),
    };
    let window: ImuWindow = (0..INERTIAL_WINDOW_SAMPLES)
        .map(|k| [0.1, -0.2, 0.05 * k as f32, 0.3, 0.1, 9.81, 1.0])
        .collect();
    let time = |work: &dyn Fn()| 1e3 * median_wall_s(repeats, work);
    let (keypoint_ms, inertial_ms) = pool.install(|| {
        let keypoint = time(&|| {
            let pair = (Thumbnail::of(&image), Thumbnail::of(&image));
            std::hint::black_box(encoders.keypoint.stereo_features(&[pair]));
        });
        let inertial = time(&|| {
            let windows = std::slice::from_ref(&window);
            std::hint::black_box(encoders.inertial.features(windows, encoders.device()));
        });
        (keypoint, inertial)
    });
    println!(
        "frozen encoders per frame, one thread, median of {}: keypoint (two 376 x 240 thumbnails) {keypoint_ms:.3} ms, inertial (1 s of IMU) {inertial_ms:.3} ms",
        repeats.max(1)
    );
    Ok(())
}

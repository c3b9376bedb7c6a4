//! The queries the flight loop and the renderer make of a validated
//! schedule, at the sensors' rates.

use crate::render::LightGains;
use nalgebra::{UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha12Rng;

use super::kinds::{NOMINAL_ACCEL_RANGE_M_S2, NOMINAL_GYRO_RANGE_RAD_S};
use super::{Fault, FaultEffect, FaultError, FaultSchedule, NS_PER_S, Occluder};
use muse_core::data::ImuSample;
use muse_core::lie::SE3;

/// The ChaCha stream of IMU dropout draws (the IMU's noise uses stream 1).
const IMU_DROPOUT_STREAM: u64 = 2;
/// The ChaCha stream of frame drop draws.
const FRAME_DROP_STREAM: u64 = 3;
/// Bits of a draw's block number that hold the sample (frame, burst) index;
/// the fault's index sits above them. 2^40 samples are 170 years at 200 Hz,
/// and ChaCha's 64-bit block counter leaves room for 2^24 faults.
const INDEX_BITS: u32 = 40;
/// 32-bit words per ChaCha block.
const BLOCK_WORDS: u128 = 16;

/// What the faults do to one IMU sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuEffects {
    /// The sample is lost.
    pub dropped: bool,
    /// Gyro clip per axis, rad/s, while an `imu_saturation` acts.
    pub gyro_range_rad_s: Option<f64>,
    /// Accelerometer clip per axis, m/s^2, while an `imu_saturation` acts.
    pub accel_range_m_s2: Option<f64>,
    /// Added to the gyro reading and to the ground-truth gyro bias, rad/s,
    /// IMU frame.
    pub gyro_bias_offset: Vector3<f64>,
    /// Added to the accelerometer reading and to the ground-truth
    /// accelerometer bias, m/s^2, IMU frame.
    pub accel_bias_offset: Vector3<f64>,
}

impl ImuEffects {
    /// No fault acting.
    pub const NONE: Self = Self {
        dropped: false,
        gyro_range_rad_s: None,
        accel_range_m_s2: None,
        gyro_bias_offset: Vector3::new(0.0, 0.0, 0.0),
        accel_bias_offset: Vector3::new(0.0, 0.0, 0.0),
    };

    /// The faulted sample: `None` when dropped; otherwise the bias offsets
    /// added, then each axis clipped to `[-range, range]`. Timestamps are
    /// kept.
    ///
    /// Take every sample from the IMU model, dropped or not, and apply the
    /// faults afterwards: the model's noise stream then advances as in an
    /// unfaulted flight and the kept samples are bit-identical to it.
    pub fn apply(&self, sample: &ImuSample) -> Option<ImuSample> {
        if self.dropped {
            return None;
        }
        let clip = |v: Vector3<f64>, range: Option<f64>| match range {
            Some(r) => v.map(|x| x.clamp(-r, r)),
            None => v,
        };
        Some(ImuSample {
            timestamp_ns: sample.timestamp_ns,
            gyro: clip(sample.gyro + self.gyro_bias_offset, self.gyro_range_rad_s),
            accel: clip(sample.accel + self.accel_bias_offset, self.accel_range_m_s2),
        })
    }
}

/// What the faults do to one stereo frame (both images alike).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraEffects {
    /// The frame is lost (both images).
    pub dropped: bool,
    /// Exposure to render with, ms.
    pub exposure_ms: f64,
    /// Multiplier of the camera's read noise (1: unchanged).
    pub read_noise_factor: f64,
    /// Added to the frame's stamp, nanoseconds: the image is rendered at
    /// the true time and written with the shifted stamp.
    pub timestamp_offset_ns: i64,
}

/// A fault with its window in nanoseconds.
#[derive(Debug, Clone)]
struct Scheduled {
    start_ns: i64,
    end_ns: i64,
    fault: Fault,
}

impl Scheduled {
    fn is_active(&self, t_ns: i64) -> bool {
        (self.start_ns..self.end_ns).contains(&t_ns)
    }

    fn elapsed_s(&self, t_ns: i64) -> f64 {
        (t_ns - self.start_ns) as f64 / NS_PER_S
    }

    fn window_s(&self) -> f64 {
        (self.end_ns - self.start_ns) as f64 / NS_PER_S
    }
}

/// A validated schedule ready for the flight: the queries the IMU loop
/// (200 Hz), the camera (20 Hz) and the renderer make, each a scan of the
/// faults with no allocation except [`FaultInjector::light_gains`]'s one
/// vector.
#[derive(Debug, Clone)]
pub struct FaultInjector {
    scheduled: Vec<Scheduled>,
    light_count: usize,
    imu_dropout_rng: ChaCha12Rng,
    frame_drop_rng: ChaCha12Rng,
}

impl FaultInjector {
    /// Validates `schedule` for a flight of `duration_s` seconds in a scene
    /// with `light_count` lights (see [`FaultSchedule::validate`]) and seeds
    /// its draws with the scenario's `seed`.
    pub fn new(
        schedule: &FaultSchedule,
        seed: u64,
        duration_s: f64,
        light_count: usize,
    ) -> Result<Self, FaultError> {
        schedule.validate(duration_s, light_count)?;
        let rng = |stream| {
            let mut rng = ChaCha12Rng::seed_from_u64(seed);
            rng.set_stream(stream);
            rng
        };
        Ok(Self {
            scheduled: schedule
                .faults
                .iter()
                .map(|fault| Scheduled {
                    start_ns: fault.start_ns(),
                    end_ns: fault.end_ns(),
                    fault: fault.clone(),
                })
                .collect(),
            light_count,
            imu_dropout_rng: rng(IMU_DROPOUT_STREAM),
            frame_drop_rng: rng(FRAME_DROP_STREAM),
        })
    }

    /// The faults acting at `t_ns`, with their schedule indices.
    fn active(&self, t_ns: i64) -> impl Iterator<Item = (usize, &Scheduled)> {
        self.scheduled
            .iter()
            .enumerate()
            .filter(move |(_, s)| s.is_active(t_ns))
    }

    /// What the faults do to the IMU sample taken at `t_ns`, the
    /// `sample_index`-th of the recording (counted from 0 at the start,
    /// dropped samples included, as in an unfaulted flight). The ground-truth
    /// biases at `t_ns` are the IMU model's plus the returned offsets.
    pub fn imu_effects(&self, t_ns: i64, sample_index: u64) -> ImuEffects {
        let mut effects = ImuEffects::NONE;
        for (index, s) in self.active(t_ns) {
            let intensity = s.fault.intensity;
            match &s.fault.effect {
                FaultEffect::ImuDropout(p) => {
                    let draw_index = match p.burst_s {
                        Some(burst_s) => {
                            let burst_ns = ((burst_s * NS_PER_S).round() as i64).max(1);
                            ((t_ns - s.start_ns) / burst_ns) as u64
                        }
                        None => sample_index,
                    };
                    effects.dropped |=
                        uniform(&self.imu_dropout_rng, index, draw_index) < intensity;
                }
                FaultEffect::ImuSaturation(p) => {
                    let gyro = lerp(NOMINAL_GYRO_RANGE_RAD_S, p.gyro_range_rad_s, intensity);
                    let accel = lerp(NOMINAL_ACCEL_RANGE_M_S2, p.accel_range_m_s2, intensity);
                    effects.gyro_range_rad_s =
                        Some(effects.gyro_range_rad_s.map_or(gyro, |r| r.min(gyro)));
                    effects.accel_range_m_s2 =
                        Some(effects.accel_range_m_s2.map_or(accel, |r| r.min(accel)));
                }
                FaultEffect::ImuBiasJump(p) => {
                    effects.gyro_bias_offset += Vector3::from(p.gyro_rad_s) * intensity;
                    effects.accel_bias_offset += Vector3::from(p.accel_m_s2) * intensity;
                }
                _ => {}
            }
        }
        effects
    }

    /// What the faults do to the stereo frame whose exposure is centred on
    /// the true time `t_ns`, the `frame_index`-th of the recording (counted
    /// from 0, dropped frames included), for a camera whose nominal exposure
    /// is `nominal_exposure_ms`.
    pub fn camera_effects(
        &self,
        t_ns: i64,
        frame_index: u64,
        nominal_exposure_ms: f64,
    ) -> CameraEffects {
        let mut effects = CameraEffects {
            dropped: false,
            exposure_ms: nominal_exposure_ms,
            read_noise_factor: 1.0,
            timestamp_offset_ns: 0,
        };
        for (index, s) in self.active(t_ns) {
            let intensity = s.fault.intensity;
            match &s.fault.effect {
                FaultEffect::MotionBlur(p) => {
                    let extra_ms = (p.max_exposure_ms - nominal_exposure_ms).max(0.0);
                    effects.exposure_ms = nominal_exposure_ms + intensity * extra_ms;
                }
                FaultEffect::FrameDrop(_) => {
                    effects.dropped |=
                        uniform(&self.frame_drop_rng, index, frame_index) < intensity;
                }
                FaultEffect::CameraImuTimeOffset(p) => {
                    effects.timestamp_offset_ns =
                        (intensity * p.max_offset_ms * 1e6).round() as i64;
                }
                FaultEffect::ImageNoise(p) => {
                    effects.read_noise_factor = lerp(1.0, p.max_read_noise_factor, intensity);
                }
                _ => {}
            }
        }
        effects
    }

    /// The light gains at `t_ns`: every `lighting` fault acting multiplies
    /// the gains it covers (all lights and the ambient, or its one light) by
    /// its mode's gain. `lights` has one entry per light of the scene.
    pub fn light_gains(&self, t_ns: i64) -> LightGains {
        let mut gains = LightGains {
            ambient: 1.0,
            lights: vec![1.0; self.light_count],
        };
        for (_, s) in self.active(t_ns) {
            let FaultEffect::Lighting(p) = &s.fault.effect else {
                continue;
            };
            let gain = p.mode.gain(
                s.fault.intensity,
                s.elapsed_s(t_ns),
                s.window_s(),
                p.frequency_hz.unwrap_or(0.0),
            );
            match p.light {
                None => {
                    gains.ambient *= gain;
                    gains.lights.iter_mut().for_each(|g| *g *= gain);
                }
                Some(light) => {
                    if let Some(g) = gains.lights.get_mut(light) {
                        *g *= gain;
                    }
                }
            }
        }
        gains
    }

    /// The occluders in the scene at `t_ns`. `world_from_camera_at(t)` gives
    /// the camera's pose at time `t` (ns; camera z along the optical axis,
    /// as in EuRoC); it is asked for the middle of each acting occluder's
    /// window, where an automatic path crosses the view, so it must know
    /// the flight ahead (the reference trajectory does).
    pub fn occluders_at<'a>(
        &'a self,
        t_ns: i64,
        mut world_from_camera_at: impl FnMut(i64) -> SE3 + 'a,
    ) -> impl Iterator<Item = Occluder> + 'a {
        self.active(t_ns)
            .filter(|(_, s)| matches!(s.fault.effect, FaultEffect::Occluder(_)))
            .filter_map(move |(_, s)| {
                let world_from_camera_mid = world_from_camera_at(s.fault.mid_ns());
                s.fault.occluder_at(t_ns, &world_from_camera_mid)
            })
    }

    /// The calibration error of an `extrinsic_error` fault, if the schedule
    /// has one: `E = cam0_true_from_cam0_written`, rotation `intensity *
    /// rotation_deg` (roll, pitch, yaw) and translation `intensity *
    /// translation_m`. The calibration written to cam0's `sensor.yaml` is
    /// `body_from_cam0 * E`; cam1's is `body_from_cam0 * E * cam0_from_cam1`,
    /// so the stereo calibration stays right. Rendering uses the true
    /// extrinsics.
    pub fn extrinsic_error(&self) -> Option<SE3> {
        self.scheduled.iter().find_map(|s| match &s.fault.effect {
            FaultEffect::ExtrinsicError(p) => {
                let intensity = s.fault.intensity;
                let [roll, pitch, yaw] = p.rotation_deg.map(|d| (intensity * d).to_radians());
                Some(SE3::from_parts(
                    (Vector3::from(p.translation_m) * intensity).into(),
                    UnitQuaternion::from_euler_angles(roll, pitch, yaw),
                ))
            }
            _ => None,
        })
    }
}

/// `from + t * (to - from)`.
fn lerp(from: f64, to: f64, t: f64) -> f64 {
    from + t * (to - from)
}

/// The uniform in `[0, 1)` of fault `fault_index` for sample `index`: the
/// first draw of the ChaCha block `(fault_index << 40) | index` of
/// `stream_rng`'s stream.
fn uniform(stream_rng: &ChaCha12Rng, fault_index: usize, index: u64) -> f64 {
    let block = ((fault_index as u128) << INDEX_BITS) | u128::from(index & ((1 << INDEX_BITS) - 1));
    let mut rng = stream_rng.clone();
    rng.set_word_pos(block * BLOCK_WORDS);
    rng.random::<f64>()
}

#[cfg(test)]
mod tests {
    use rand_distr::StandardNormal;

    use super::super::{
        CameraImuTimeOffsetParams, ExtrinsicErrorParams, FrameDropParams, ImageNoiseParams,
        ImuBiasJumpParams, ImuDropoutParams, ImuSaturationParams, LightingMode, LightingParams,
        MotionBlurParams,
    };
    use super::*;

    const SEED: u64 = 7;
    const DURATION_S: f64 = 60.0;
    const IMU_PERIOD_NS: i64 = 5_000_000;
    const FRAME_PERIOD_NS: i64 = 50_000_000;

    fn fault(start_s: f64, end_s: f64, intensity: f64, effect: FaultEffect) -> Fault {
        Fault {
            start_s,
            end_s,
            intensity,
            effect,
        }
    }

    fn injector(faults: Vec<Fault>, light_count: usize) -> FaultInjector {
        FaultInjector::new(&FaultSchedule { faults }, SEED, DURATION_S, light_count)
            .expect("the test schedule is valid")
    }

    fn ns(seconds: f64) -> i64 {
        (seconds * NS_PER_S).round() as i64
    }

    /// A noisy IMU stream of a flight's first `seconds`, 200 Hz, drawn from
    /// the IMU's own stream as `ImuModel` does.
    fn imu_stream(seconds: f64) -> Vec<ImuSample> {
        let mut rng = ChaCha12Rng::seed_from_u64(SEED);
        rng.set_stream(1);
        let mut normal3 = || Vector3::<f64>::from_fn(|_, _| rng.sample::<f64, _>(StandardNormal));
        (0..ns(seconds) / IMU_PERIOD_NS)
            .map(|i| ImuSample {
                timestamp_ns: i * IMU_PERIOD_NS,
                gyro: 0.01 * normal3(),
                accel: Vector3::new(0.0, 0.0, 9.81) + 0.05 * normal3(),
            })
            .collect()
    }

    /// The stream through the injector: `(sample_index, faulted sample)` of
    /// the samples kept.
    fn faulted(injector: &FaultInjector, stream: &[ImuSample]) -> Vec<(usize, ImuSample)> {
        stream
            .iter()
            .enumerate()
            .filter_map(|(i, s)| {
                injector
                    .imu_effects(s.timestamp_ns, i as u64)
                    .apply(s)
                    .map(|kept| (i, kept))
            })
            .collect()
    }

    fn dropout(start_s: f64, end_s: f64, intensity: f64, burst_s: Option<f64>) -> Fault {
        fault(
            start_s,
            end_s,
            intensity,
            FaultEffect::ImuDropout(ImuDropoutParams { burst_s }),
        )
    }

    #[test]
    fn imu_dropout_loses_every_sample_in_the_window_and_leaves_the_others_identical() {
        let stream = imu_stream(30.0);
        let clean = faulted(&injector(vec![], 0), &stream);
        assert_eq!(clean.len(), stream.len());
        let kept = faulted(&injector(vec![dropout(20.0, 22.0, 1.0, None)], 0), &stream);
        let window = ns(20.0)..ns(22.0);
        assert_eq!(kept.len(), stream.len() - 400, "2 s at 200 Hz are lost");
        for (i, sample) in &kept {
            assert!(!window.contains(&sample.timestamp_ns));
            assert_eq!(*sample, stream[*i], "sample {i} changed");
        }
        assert!(
            stream
                .iter()
                .filter(|s| !window.contains(&s.timestamp_ns))
                .all(|s| kept.iter().any(|(_, k)| k == s))
        );
    }

    #[test]
    fn imu_dropout_bursts_lose_the_stated_fraction_only_in_the_window() {
        // 20 s window, 0.1 s bursts: 200 bursts, each lost with p = 0.3.
        // The lost fraction's sd is sqrt(0.3 * 0.7 / 200) = 0.032; 0.1 is
        // three sd. Seed fixed, so the test is deterministic.
        let stream = imu_stream(30.0);
        let schedule = vec![dropout(5.0, 25.0, 0.3, Some(0.1))];
        let kept = faulted(&injector(schedule.clone(), 0), &stream);
        let window = ns(5.0)..ns(25.0);
        let in_window = stream
            .iter()
            .filter(|s| window.contains(&s.timestamp_ns))
            .count();
        let lost = stream.len() - kept.len();
        let fraction = lost as f64 / in_window as f64;
        assert!((fraction - 0.3).abs() < 0.1, "lost fraction {fraction}");
        for (i, sample) in &kept {
            assert_eq!(*sample, stream[*i]);
        }
        let outside = stream
            .iter()
            .filter(|s| !window.contains(&s.timestamp_ns))
            .count();
        let kept_outside = kept
            .iter()
            .filter(|(_, s)| !window.contains(&s.timestamp_ns))
            .count();
        assert_eq!(kept_outside, outside, "nothing lost outside the window");
        // Losses come in whole bursts: each 0.1 s slot is kept or lost whole.
        let lost_times: Vec<i64> = stream
            .iter()
            .enumerate()
            .filter(|(i, _)| !kept.iter().any(|(k, _)| k == i))
            .map(|(_, s)| s.timestamp_ns)
            .collect();
        for t in &lost_times {
            let slot_start = ns(5.0) + (t - ns(5.0)) / ns(0.1) * ns(0.1);
            let slot_samples = (slot_start..slot_start + ns(0.1)).step_by(IMU_PERIOD_NS as usize);
            for u in slot_samples {
                assert!(lost_times.contains(&u), "{u} kept in a lost burst");
            }
        }
        // Deterministic, and another seed loses other bursts.
        assert_eq!(faulted(&injector(schedule.clone(), 0), &stream), kept);
        let other =
            FaultInjector::new(&FaultSchedule { faults: schedule }, SEED + 1, DURATION_S, 0)
                .expect("valid");
        assert_ne!(faulted(&other, &stream), kept);
    }

    #[test]
    fn imu_dropout_without_bursts_loses_about_the_fraction_sample_by_sample() {
        // 4000 samples at p = 0.5: sd of the fraction 0.008, tolerance 0.04.
        let stream = imu_stream(30.0);
        let kept = faulted(&injector(vec![dropout(5.0, 25.0, 0.5, None)], 0), &stream);
        let fraction = (stream.len() - kept.len()) as f64 / 4000.0;
        assert!((fraction - 0.5).abs() < 0.04, "lost fraction {fraction}");
        let none = faulted(&injector(vec![dropout(5.0, 25.0, 0.0, None)], 0), &stream);
        assert_eq!(none.len(), stream.len(), "intensity 0 loses nothing");
    }

    #[test]
    fn saturation_clips_each_axis_exactly_at_the_interpolated_range() {
        let params = ImuSaturationParams {
            gyro_range_rad_s: 2.0,
            accel_range_m_s2: 20.0,
        };
        let injector = injector(
            vec![fault(1.0, 2.0, 0.5, FaultEffect::ImuSaturation(params))],
            0,
        );
        let gyro_range = (NOMINAL_GYRO_RANGE_RAD_S + 2.0) / 2.0;
        let accel_range = (NOMINAL_ACCEL_RANGE_M_S2 + 20.0) / 2.0;
        let sample = ImuSample {
            timestamp_ns: ns(1.5),
            gyro: Vector3::new(100.0, -100.0, 0.25),
            accel: Vector3::new(-500.0, 3.0, 500.0),
        };
        let effects = injector.imu_effects(ns(1.5), 300);
        assert_eq!(effects.gyro_range_rad_s, Some(gyro_range));
        let clipped = effects.apply(&sample).expect("not dropped");
        assert_eq!(clipped.gyro, Vector3::new(gyro_range, -gyro_range, 0.25));
        assert_eq!(clipped.accel, Vector3::new(-accel_range, 3.0, accel_range));
        assert_eq!(clipped.timestamp_ns, sample.timestamp_ns);
        let outside = injector.imu_effects(ns(2.0), 400);
        assert_eq!(outside, ImuEffects::NONE);
        assert_eq!(outside.apply(&sample), Some(sample));
    }

    #[test]
    fn bias_jump_adds_exactly_inside_and_nothing_outside() {
        let params = ImuBiasJumpParams {
            gyro_rad_s: [0.02, -0.04, 0.5],
            accel_m_s2: [0.2, 0.0, -1.0],
        };
        let injector = injector(
            vec![fault(10.0, 12.0, 0.5, FaultEffect::ImuBiasJump(params))],
            0,
        );
        let stream = imu_stream(15.0);
        for (i, sample) in stream.iter().enumerate() {
            let effects = injector.imu_effects(sample.timestamp_ns, i as u64);
            let out = effects.apply(sample).expect("nothing dropped");
            if (ns(10.0)..ns(12.0)).contains(&sample.timestamp_ns) {
                assert_eq!(effects.gyro_bias_offset, Vector3::new(0.01, -0.02, 0.25));
                assert_eq!(effects.accel_bias_offset, Vector3::new(0.1, 0.0, -0.5));
                assert_eq!(out.gyro, sample.gyro + Vector3::new(0.01, -0.02, 0.25));
                assert_eq!(out.accel, sample.accel + Vector3::new(0.1, 0.0, -0.5));
            } else {
                assert_eq!(effects, ImuEffects::NONE);
                assert_eq!(out, *sample);
            }
        }
    }

    fn lighting(
        mode: LightingMode,
        frequency_hz: Option<f64>,
        light: Option<usize>,
    ) -> FaultEffect {
        FaultEffect::Lighting(LightingParams {
            mode,
            frequency_hz,
            light,
        })
    }

    /// Sample times of a window `[start_s, end_s)`, the start included.
    fn times_in(start_s: f64, end_s: f64) -> Vec<i64> {
        let times: Vec<i64> = (ns(start_s)..ns(end_s)).step_by(7_000_001).collect();
        assert!(times.len() > 100);
        times
    }

    #[test]
    fn lighting_gains_follow_each_mode_and_are_one_outside() {
        let (start, end, intensity) = (30.0, 40.0, 0.8);
        /// The gain expected `tau` seconds into the window.
        type Gain = fn(f64) -> f64;
        let formulas: [(LightingMode, Option<f64>, Gain); 4] = [
            (LightingMode::Step, None, |_| 1.0 - 0.8),
            (LightingMode::Ramp, None, |tau| 1.0 - 0.8 * tau / 10.0),
            (LightingMode::Flicker, Some(5.0), |tau| {
                1.0 - 0.8 * (1.0 - (2.0 * std::f64::consts::PI * 5.0 * tau).cos()) / 2.0
            }),
            (LightingMode::Blackout, None, |_| 0.0),
        ];
        for (mode, frequency_hz, formula) in formulas {
            let injector = injector(
                vec![fault(
                    start,
                    end,
                    intensity,
                    lighting(mode, frequency_hz, None),
                )],
                3,
            );
            for t in times_in(start, end) {
                let expected = formula((t - ns(start)) as f64 / NS_PER_S);
                let gains = injector.light_gains(t);
                assert!((gains.ambient - expected).abs() < 1e-12, "{mode:?} at {t}");
                assert_eq!(gains.lights.len(), 3);
                for g in &gains.lights {
                    assert!((g - expected).abs() < 1e-12, "{mode:?} at {t}");
                }
            }
            for t in [0, ns(start) - 1, ns(end), ns(DURATION_S) - 1] {
                let gains = injector.light_gains(t);
                assert_eq!(
                    gains,
                    LightGains {
                        ambient: 1.0,
                        lights: vec![1.0; 3]
                    }
                );
            }
        }
    }

    #[test]
    fn flicker_and_ramp_hit_their_extremes() {
        let ramp = injector(
            vec![fault(
                0.0,
                10.0,
                0.6,
                lighting(LightingMode::Ramp, None, None),
            )],
            1,
        );
        assert_eq!(ramp.light_gains(0).ambient, 1.0);
        assert!((ramp.light_gains(ns(5.0)).ambient - 0.7).abs() < 1e-12);
        let flicker = injector(
            vec![fault(
                0.0,
                10.0,
                0.6,
                lighting(LightingMode::Flicker, Some(2.0), None),
            )],
            1,
        );
        assert_eq!(flicker.light_gains(0).ambient, 1.0);
        // Half a period (0.25 s) in: the darkest point, 1 - intensity.
        assert!((flicker.light_gains(ns(0.25)).ambient - 0.4).abs() < 1e-12);
        assert!((flicker.light_gains(ns(0.5)).ambient - 1.0).abs() < 1e-12);
    }

    #[test]
    fn blackout_is_dark_at_any_intensity_above_zero_and_off_at_zero() {
        for (intensity, expected) in [(1.0, 0.0), (0.01, 0.0), (0.0, 1.0)] {
            let injector = injector(
                vec![fault(
                    1.0,
                    2.0,
                    intensity,
                    lighting(LightingMode::Blackout, None, None),
                )],
                2,
            );
            let gains = injector.light_gains(ns(1.5));
            assert_eq!(
                gains,
                LightGains {
                    ambient: expected,
                    lights: vec![expected; 2]
                }
            );
        }
    }

    #[test]
    fn one_light_dims_alone_while_global_faults_dim_everything_and_multiply() {
        let injector = injector(
            vec![
                fault(1.0, 5.0, 0.5, lighting(LightingMode::Step, None, Some(1))),
                fault(3.0, 6.0, 0.2, lighting(LightingMode::Step, None, None)),
            ],
            3,
        );
        let only_light_1 = injector.light_gains(ns(2.0));
        assert_eq!(
            only_light_1,
            LightGains {
                ambient: 1.0,
                lights: vec![1.0, 0.5, 1.0]
            }
        );
        let both = injector.light_gains(ns(4.0));
        assert!((both.ambient - 0.8).abs() < 1e-12);
        let expected = [0.8, 0.4, 0.8];
        for (g, e) in both.lights.iter().zip(expected) {
            assert!((g - e).abs() < 1e-12, "{both:?}");
        }
        let global_only = injector.light_gains(ns(5.5));
        assert!((global_only.lights[1] - 0.8).abs() < 1e-12);
    }

    fn frame_drop(start_s: f64, end_s: f64, intensity: f64) -> Fault {
        fault(
            start_s,
            end_s,
            intensity,
            FaultEffect::FrameDrop(FrameDropParams {}),
        )
    }

    /// `(frame index, dropped)` for every 20 Hz frame of the flight.
    fn frames_dropped(injector: &FaultInjector) -> Vec<(i64, bool)> {
        (0..ns(DURATION_S) / FRAME_PERIOD_NS)
            .map(|k| {
                let t = k * FRAME_PERIOD_NS;
                (t, injector.camera_effects(t, k as u64, 5.0).dropped)
            })
            .collect()
    }

    #[test]
    fn frame_drop_at_full_intensity_drops_every_frame_in_the_window_and_none_outside() {
        let frames = frames_dropped(&injector(vec![frame_drop(10.0, 20.0, 1.0)], 0));
        for (t, dropped) in frames {
            assert_eq!(dropped, (ns(10.0)..ns(20.0)).contains(&t), "frame at {t}");
        }
    }

    #[test]
    fn frame_drop_at_half_intensity_drops_about_half_deterministically() {
        // 800 frames in 40 s at p = 0.5: sd of the fraction 0.018; 0.07 is
        // four sd. Seed fixed.
        let schedule = vec![frame_drop(10.0, 50.0, 0.5)];
        let frames = frames_dropped(&injector(schedule.clone(), 0));
        let in_window: Vec<bool> = frames
            .iter()
            .filter(|(t, _)| (ns(10.0)..ns(50.0)).contains(t))
            .map(|(_, d)| *d)
            .collect();
        assert_eq!(in_window.len(), 800);
        let fraction = in_window.iter().filter(|d| **d).count() as f64 / 800.0;
        assert!((fraction - 0.5).abs() < 0.07, "dropped fraction {fraction}");
        assert!(
            frames
                .iter()
                .filter(|(t, _)| !(ns(10.0)..ns(50.0)).contains(t))
                .all(|(_, d)| !d)
        );
        assert_eq!(frames_dropped(&injector(schedule.clone(), 0)), frames);
        // Queried backwards, each frame still gets the same answer.
        let injector = injector(schedule, 0);
        for (k, (t, dropped)) in frames.iter().enumerate().rev() {
            assert_eq!(injector.camera_effects(*t, k as u64, 5.0).dropped, *dropped);
        }
    }

    #[test]
    fn frame_and_imu_draws_are_independent_of_each_other() {
        // The same window and index through both streams differ somewhere.
        let injector = injector(
            vec![dropout(10.0, 20.0, 0.5, None), frame_drop(10.0, 20.0, 0.5)],
            0,
        );
        let t = ns(15.0);
        let differs = (0..64u64).any(|k| {
            injector.imu_effects(t, k).dropped != injector.camera_effects(t, k, 5.0).dropped
        });
        assert!(differs);
    }

    #[test]
    fn time_offset_motion_blur_and_image_noise_scale_with_intensity_inside_the_window() {
        let injector = injector(
            vec![
                fault(
                    2.0,
                    4.0,
                    0.5,
                    FaultEffect::CameraImuTimeOffset(CameraImuTimeOffsetParams {
                        max_offset_ms: 20.0,
                    }),
                ),
                fault(
                    2.0,
                    4.0,
                    0.25,
                    FaultEffect::MotionBlur(MotionBlurParams {
                        max_exposure_ms: 45.0,
                    }),
                ),
                fault(
                    3.0,
                    4.0,
                    0.5,
                    FaultEffect::ImageNoise(ImageNoiseParams {
                        max_read_noise_factor: 9.0,
                    }),
                ),
            ],
            0,
        );
        let inside = injector.camera_effects(ns(2.5), 50, 5.0);
        assert_eq!(
            inside,
            CameraEffects {
                dropped: false,
                exposure_ms: 15.0,
                read_noise_factor: 1.0,
                timestamp_offset_ns: 10_000_000,
            }
        );
        let later = injector.camera_effects(ns(3.5), 70, 5.0);
        assert_eq!(later.read_noise_factor, 5.0);
        let outside = injector.camera_effects(ns(4.0), 80, 5.0);
        assert_eq!(
            outside,
            CameraEffects {
                dropped: false,
                exposure_ms: 5.0,
                read_noise_factor: 1.0,
                timestamp_offset_ns: 0,
            }
        );
        // A camera already exposing longer than max_exposure_ms is left alone.
        assert_eq!(injector.camera_effects(ns(2.5), 50, 60.0).exposure_ms, 60.0);
    }

    #[test]
    fn extrinsic_error_scales_rotation_and_translation_with_intensity() {
        let params = ExtrinsicErrorParams {
            rotation_deg: [0.0, 0.0, 10.0],
            translation_m: [0.02, -0.04, 0.0],
        };
        let injector = injector(
            vec![fault(
                0.0,
                DURATION_S,
                0.5,
                FaultEffect::ExtrinsicError(params),
            )],
            0,
        );
        let error = injector.extrinsic_error().expect("the schedule has one");
        assert!((error.translation.vector - Vector3::new(0.01, -0.02, 0.0)).norm() < 1e-15);
        assert!((error.rotation.angle() - 5f64.to_radians()).abs() < 1e-12);
        let axis = error.rotation.axis().expect("a rotation").into_inner();
        assert!((axis - Vector3::z()).norm() < 1e-12);
        // A point 1 m ahead of the written camera: a perturbed calibration
        // maps it through the error first.
        let body_from_cam0 = SE3::translation(0.1, 0.0, 0.0);
        let written = body_from_cam0 * error;
        let p = nalgebra::Point3::new(0.0, 0.0, 1.0);
        assert!(((written * p) - (body_from_cam0 * (error * p))).norm() < 1e-15);
        assert_eq!(self::injector(vec![], 0).extrinsic_error(), None);
    }
}

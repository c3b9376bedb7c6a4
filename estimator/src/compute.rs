//! Where the MUSE network runs: burn's Flex backend on the CPU (the
//! default, with the hand-written kernels of [`crate::kernels::scan`] and
//! [`crate::kernels::conv`]), or, in a build with the `wgpu` feature, burn's wgpu
//! backend (Vulkan, Metal or DX12 on a GPU; Mesa's llvmpipe on a machine
//! without one), where the scan and the convolution run as cubecl kernels.
//!
//! The streaming update ([`crate::inference::stream`]) and the frozen encoders'
//! features run on the CPU either way: they are one frame at a time.

use std::fmt;
use std::str::FromStr;
use std::sync::{Mutex, PoisonError};

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor};

/// The compute device of training and inference.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum ComputeDevice {
    /// burn's Flex backend on every core rayon sees.
    #[default]
    Cpu,
    /// burn's wgpu backend on the adapter wgpu prefers (a high-power GPU
    /// first; `CUBECL_WGPU_DEFAULT_DEVICE` overrides it).
    Wgpu,
}

/// Why a compute device cannot be had.
#[derive(Debug, thiserror::Error)]
pub enum ComputeError {
    /// A name that is not a device.
    #[error("unknown compute device `{0}` (cpu or wgpu)")]
    Unknown(String),
    /// The device is `wgpu` and the build has no `wgpu` feature.
    #[error(
        "this build of muse has no GPU backend: rebuild it with `cargo build --release --features wgpu`"
    )]
    NotBuilt,
    /// wgpu found no adapter, or could not open it (shared: the first
    /// attempt's error is the answer to every later one).
    #[cfg(feature = "wgpu")]
    #[error(
        "no wgpu adapter could be opened ({0}): install a GPU driver, or Mesa's software Vulkan driver (apt install mesa-vulkan-drivers libvulkan1)"
    )]
    NoAdapter(#[source] std::sync::Arc<burn::tensor::wgpu::WgpuInitError>),
}

impl FromStr for ComputeDevice {
    type Err = ComputeError;

    fn from_str(name: &str) -> Result<Self, Self::Err> {
        match name {
            "cpu" => Ok(Self::Cpu),
            "wgpu" => Ok(Self::Wgpu),
            other => Err(ComputeError::Unknown(other.to_string())),
        }
    }
}

impl fmt::Display for ComputeDevice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Cpu => "cpu",
            Self::Wgpu => "wgpu",
        })
    }
}

impl ComputeDevice {
    /// burn's device for inference (call `.autodiff()` on it to train).
    pub fn device(self) -> Result<Device, ComputeError> {
        match self {
            Self::Cpu => Ok(Device::flex()),
            Self::Wgpu => wgpu_device(),
        }
    }
}

/// The wgpu device, opened on first use: burn's wgpu runtime can be set up
/// once a process, so the first outcome is kept (its error behind an `Arc`,
/// as burn's is not `Clone`).
#[cfg(feature = "wgpu")]
fn wgpu_device() -> Result<Device, ComputeError> {
    use std::sync::{Arc, OnceLock};
    static OPENED: OnceLock<Result<Device, Arc<burn::tensor::wgpu::WgpuInitError>>> =
        OnceLock::new();
    OPENED
        .get_or_init(|| Device::wgpu_options().init().map_err(Arc::new))
        .clone()
        .map_err(ComputeError::NoAdapter)
}

#[cfg(not(feature = "wgpu"))]
fn wgpu_device() -> Result<Device, ComputeError> {
    Err(ComputeError::NotBuilt)
}

/// The module `init` builds on `device`, its random numbers from burn's
/// generator seeded by `seed`, under one lock for the whole process.
/// burn keeps one generator a backend for every thread, and draws most
/// parameters lazily, on their first use: two draws at once (two
/// trainings side by side, a model loaded while another is initialised)
/// take each other's numbers, and an initialisation no longer follows from
/// its seed. So every parameter of the module is drawn here, before the
/// lock is let go, and every draw from burn's generator in this workspace
/// goes through here.
pub fn seeded<M: Module>(device: &Device, seed: u64, init: impl FnOnce(&Device) -> M) -> M {
    static GENERATOR: Mutex<()> = Mutex::new(());
    let _held = GENERATOR.lock().unwrap_or_else(PoisonError::into_inner);
    device.seed(seed);
    let module = init(device);
    module.visit(&mut DrawNow);
    module
}

/// Draws each lazily initialised float parameter it visits.
struct DrawNow;

impl ModuleVisitor for DrawNow {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        param.val();
    }
}

/// Test support: asserts that `seeded` draws `init`'s weights as its
/// first use (`use_once`) drew them before `seeded` existed. burn draws a
/// layer's weights on first use, in the forward pass's order, and `seeded`
/// in the fields' order: the two must agree for a seed to give the weights
/// that trained the shipped models and encoders.
#[cfg(test)]
pub(crate) fn assert_drawn_as_at_first_use<M: Module>(
    init: impl Fn(&Device) -> M,
    use_once: impl Fn(&M, &Device),
) {
    struct Values(Vec<f32>);
    impl ModuleVisitor for Values {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let values = param.val().into_data().try_to_vec::<f32>();
            self.0.extend(values.expect("f32 parameters"));
        }
    }
    let values = |module: M| {
        let mut values = Values(Vec::new());
        module.visit(&mut values);
        values.0
    };
    let device = Device::flex().autodiff();
    let at_first_use = seeded(&device, 3, |device| {
        let module = init(device);
        use_once(&module, device);
        module
    });
    let drawn = seeded(&device, 3, &init);
    assert_eq!(values(at_first_use), values(drawn));
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::LinearConfig;
    use burn::tensor::Distribution;

    /// A layer's weights (drawn on first use), as a model's are.
    fn weights(device: &Device) -> Vec<f32> {
        seeded(device, 1, |device| LinearConfig::new(16, 32).init(device))
            .weight
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32")
    }

    #[test]
    fn a_seeded_layer_is_its_seeds_while_another_thread_draws() {
        let device = Device::flex();
        let alone = weights(&device);
        let start = std::sync::Barrier::new(2);
        std::thread::scope(|scope| {
            scope.spawn(|| {
                start.wait();
                for _ in 0..2000 {
                    seeded(&device, 2, |device| {
                        Tensor::<1>::random([64], Distribution::Default, device)
                    });
                }
            });
            start.wait();
            for _ in 0..2000 {
                assert_eq!(weights(&device), alone);
            }
        });
    }

    #[test]
    fn device_names_parse_and_print_back() {
        for device in [ComputeDevice::Cpu, ComputeDevice::Wgpu] {
            assert_eq!(
                device.to_string().parse::<ComputeDevice>().ok(),
                Some(device)
            );
        }
        let Err(error) = "cuda".parse::<ComputeDevice>() else {
            panic!("cuda is not a device of this build");
        };
        assert!(error.to_string().contains("`cuda`"), "{error}");
    }

    #[cfg(not(feature = "wgpu"))]
    #[test]
    fn a_build_without_the_wgpu_feature_says_how_to_get_it() {
        let Err(error) = ComputeDevice::Wgpu.device() else {
            panic!("a wgpu device without the feature");
        };
        assert!(error.to_string().contains("--features wgpu"), "{error}");
    }
}

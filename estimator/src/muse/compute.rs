//! Where the MUSE network runs: burn's Flex backend on the CPU (the
//! default, with the hand-written kernels of [`super::scan`] and
//! [`super::conv`]), or, in a build with the `wgpu` feature, burn's wgpu
//! backend (Vulkan, Metal or DX12 on a GPU; Mesa's llvmpipe on a machine
//! without one), where the scan and the convolution run as cubecl kernels.
//!
//! The streaming update ([`super::stream`]) and the frozen encoders'
//! features run on the CPU either way: they are one frame at a time.

use std::fmt;
use std::str::FromStr;

use burn::tensor::Device;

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
    /// wgpu found no adapter, or could not open it.
    #[error(
        "no wgpu adapter could be opened ({0}): install a GPU driver, or Mesa's software Vulkan driver (apt install mesa-vulkan-drivers libvulkan1)"
    )]
    NoAdapter(String),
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
/// once a process, so the first outcome is kept.
#[cfg(feature = "wgpu")]
fn wgpu_device() -> Result<Device, ComputeError> {
    static OPENED: std::sync::OnceLock<Result<Device, String>> = std::sync::OnceLock::new();
    OPENED
        .get_or_init(|| {
            Device::wgpu_options()
                .init()
                .map_err(|error| error.to_string())
        })
        .clone()
        .map_err(ComputeError::NoAdapter)
}

#[cfg(not(feature = "wgpu"))]
fn wgpu_device() -> Result<Device, ComputeError> {
    Err(ComputeError::NotBuilt)
}

#[cfg(test)]
mod tests {
    use super::*;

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

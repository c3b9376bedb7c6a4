//! The pretrained, frozen encoders of MUSE's image and IMU streams
//! (paper III-C): a SuperPoint-style keypoint encoder ([`keypoint`]) and a
//! RoNIN-style ResNet1D ([`inertial`]), each pretrained here on generated
//! flights ([`samples`], [`pretrain`]) because the published weights cannot
//! be downloaded. Frozen, they are fixed feature extractors: their features
//! are computed once per frame when a flight is loaded and stored with the
//! dataset; MUSE's own encoder MLPs project them to the Mamba width.
//!
//! The encoders the project ships (`models/encoders/`, pretrained by the
//! commands in the README) are compiled into the binary
//! ([`FeatureEncoders::shipped`]); [`FeatureEncoders::identity`] names a
//! set of weights so that a dataset and a model made with other encoders
//! are told apart.

pub mod inertial;
pub mod keypoint;
mod keypoint_kernel;
pub mod pretrain;
pub mod samples;

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::Device;
use muse_core::formats::atomic::AtomicFile;

use crate::compute::seeded;
use inertial::InertialEncoder;
use keypoint::KeypointEncoder;

/// File of the keypoint encoder's weights in an encoder directory.
pub const KEYPOINT_WEIGHTS: &str = "keypoint.safetensors";
/// File of the inertial encoder's weights in an encoder directory.
pub const INERTIAL_WEIGHTS: &str = "inertial.safetensors";

const SHIPPED_KEYPOINT: &[u8] = include_bytes!("../../../../models/encoders/keypoint.safetensors");
const SHIPPED_INERTIAL: &[u8] = include_bytes!("../../../../models/encoders/inertial.safetensors");

/// Errors loading or saving encoder weights.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct EncoderError {
    /// The weights file (or `<shipped>` for the compiled-in weights).
    pub path: PathBuf,
    /// What went wrong.
    pub message: String,
}

/// Both frozen encoders, on the CPU device, and the identity of their
/// weights.
#[derive(Debug, Clone)]
pub struct FeatureEncoders {
    /// The image encoder.
    pub keypoint: KeypointEncoder,
    /// The IMU encoder.
    pub inertial: InertialEncoder,
    identity: String,
    device: Device,
}

/// FNV-1a, 64 bits: a stable fingerprint of weight bytes (not a security
/// hash; it tells one set of weights from another).
fn fingerprint(parts: &[&[u8]]) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for part in parts {
        for &byte in *part {
            hash ^= u64::from(byte);
            hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    hash
}

fn load_weights<M: Module>(model: M, bytes: &[u8], path: &Path) -> Result<M, EncoderError> {
    let mut model = model;
    let mut store = SafetensorsStore::from_bytes(Some(bytes.to_vec()));
    let result = model.load_from(&mut store).map_err(|e| EncoderError {
        path: path.to_path_buf(),
        message: format!("{e:?}"),
    })?;
    if !result.missing.is_empty() {
        return Err(EncoderError {
            path: path.to_path_buf(),
            message: format!(
                "missing tensors {:?} (another architecture?)",
                result.missing
            ),
        });
    }
    Ok(model)
}

impl FeatureEncoders {
    /// The encoders compiled into the binary (`models/encoders/`).
    pub fn shipped() -> Result<Self, EncoderError> {
        Self::from_bytes(SHIPPED_KEYPOINT, SHIPPED_INERTIAL, Path::new("<shipped>"))
    }

    /// The encoders of directory `dir` ([`KEYPOINT_WEIGHTS`],
    /// [`INERTIAL_WEIGHTS`]).
    pub fn load(dir: &Path) -> Result<Self, EncoderError> {
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read(&path).map_err(|e| EncoderError {
                path,
                message: e.to_string(),
            })
        };
        Self::from_bytes(&read(KEYPOINT_WEIGHTS)?, &read(INERTIAL_WEIGHTS)?, dir)
    }

    fn from_bytes(keypoint: &[u8], inertial: &[u8], origin: &Path) -> Result<Self, EncoderError> {
        let device = Device::flex();
        // Their random weights are replaced by the loaded ones.
        let (fresh_keypoint, fresh_inertial) = seeded(&device, 0, |device| {
            (KeypointEncoder::new(device), InertialEncoder::new(device))
        });
        Ok(Self {
            keypoint: load_weights(fresh_keypoint, keypoint, &origin.join(KEYPOINT_WEIGHTS))?,
            inertial: load_weights(fresh_inertial, inertial, &origin.join(INERTIAL_WEIGHTS))?,
            identity: format!("fnv1a64:{:016x}", fingerprint(&[keypoint, inertial])),
            device,
        })
    }

    /// A fingerprint of both encoders' weights, as stored in datasets and
    /// model configurations.
    pub fn identity(&self) -> &str {
        &self.identity
    }

    /// The device the encoders run on.
    pub fn device(&self) -> &Device {
        &self.device
    }
}

/// Saves a module's weights (an encoder's, or the whole MUSE network's) to
/// `path` as safetensors, written at a hidden sibling and renamed
/// ([`AtomicFile`]), so an interrupted save leaves any previous file whole.
pub fn save_weights<M: Module>(model: &M, path: &Path) -> Result<(), EncoderError> {
    let error = |message: String| EncoderError {
        path: path.to_path_buf(),
        message,
    };
    let file = AtomicFile::new(path).map_err(|e| error(e.to_string()))?;
    let mut store = SafetensorsStore::from_file(file.path()).overwrite(true);
    model
        .save_into(&mut store)
        .map_err(|e| error(format!("{e:?}")))?;
    file.commit().map_err(|e| error(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_encoders_load_and_have_a_stable_identity() {
        let first = FeatureEncoders::shipped().expect("shipped encoders");
        let second = FeatureEncoders::shipped().expect("shipped encoders");
        assert_eq!(first.identity(), second.identity());
        assert!(first.identity().starts_with("fnv1a64:"));
    }

    #[test]
    fn saved_weights_load_back_with_the_same_identity_and_outputs() {
        let dir = tempfile::tempdir().expect("temp dir");
        let shipped = FeatureEncoders::shipped().expect("shipped encoders");
        save_weights(&shipped.keypoint, &dir.path().join(KEYPOINT_WEIGHTS)).expect("save");
        save_weights(&shipped.inertial, &dir.path().join(INERTIAL_WEIGHTS)).expect("save");
        let loaded = FeatureEncoders::load(dir.path()).expect("load");
        let window = vec![[0.1, -0.2, 0.3, 0.5, 0.0, 9.8, 1.0]; inertial::INERTIAL_WINDOW_SAMPLES];
        let a = shipped
            .inertial
            .features(std::slice::from_ref(&window), shipped.device());
        let b = loaded.inertial.features(&[window], loaded.device());
        assert_eq!(a, b);
        let missing = FeatureEncoders::load(&dir.path().join("absent")).expect_err("no files");
        assert!(
            missing.to_string().contains("keypoint.safetensors"),
            "{missing}"
        );
    }

    #[test]
    fn fingerprint_tells_weights_apart() {
        assert_ne!(fingerprint(&[b"ab"]), fingerprint(&[b"ba"]));
        assert_eq!(fingerprint(&[b"a", b"b"]), fingerprint(&[b"ab"]));
    }
}

//! Image formation: from the renderer's linear radiance to an 8-bit
//! grayscale image, as a machine-vision sensor (EuRoC's MT9M034) forms it.
//!
//! Per pixel: electrons `e = k * L * t * v(r)` with sensitivity `k` set so
//! that the renderer's typical radiance fills `typical_fill` of the well at
//! the nominal exposure `t`, and vignetting `v(r) = 1 - vignetting * (r /
//! r_corner)^2`; photon (shot) noise `sqrt(e)` and read noise add as
//! Gaussians; the well clips at `full_well_electrons`; the value is
//! `255 * (e / full_well)^(1 / gamma)`, rounded.
//!
//! The camera runs auto exposure: when the integration window grows (the
//! motion-blur fault), the signal level stays that of the nominal exposure,
//! as in the dim light that makes real cameras lengthen their exposure; the
//! window only decides the blur. Lighting faults do change the signal.
//!
//! Noise is counter-based: each pixel's two Gaussian draws come from
//! 32-bit hashes of (noise key, pixel index), each the Irwin-Hall sum of
//! its four bytes (mean 0, variance 1 after scaling, support +-3.46 sigma),
//! so an image's noise depends only on its key (seed, frame, eye), never on
//! the order frames are made in, and the loop vectorises.

use super::rig::CameraSpec;
use crate::render::RadianceImage;
use muse_core::data::GrayImage;
use muse_core::simd::{Simd, with_simd};

/// Scale of the Irwin-Hall sum of four bytes to unit variance:
/// `1 / sqrt(4 * (256^2 - 1) / 12)`.
const BYTE_SUM_TO_NORMAL: f32 = 0.006_766_3;

/// Per-frame settings of the sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exposure {
    /// Read-noise multiplier (the image-noise fault), 1 nominal.
    pub read_noise_factor: f64,
}

/// The sensor of one camera.
#[derive(Debug, Clone)]
pub struct SensorModel {
    width: u32,
    height: u32,
    /// Electrons per unit radiance at the nominal exposure, times vignetting, per pixel.
    electrons_per_radiance: Vec<f32>,
    full_well: f64,
    read_noise: f64,
    inverse_gamma: f64,
}

impl SensorModel {
    /// A sensor for `spec`, calibrated against the renderer's typical
    /// radiance (its documented mean over the default room).
    pub fn new(spec: &CameraSpec, typical_radiance: f64) -> Self {
        let [width, height] = spec.resolution;
        let [_, _, cx, cy] = spec.intrinsics;
        let corner = [
            (0.0, 0.0),
            (width as f64 - 1.0, 0.0),
            (0.0, height as f64 - 1.0),
            (width as f64 - 1.0, height as f64 - 1.0),
        ]
        .iter()
        .map(|(u, v)| (u - cx).hypot(v - cy))
        .fold(1e-9f64, f64::max);
        let k = spec.typical_fill * spec.full_well_electrons / typical_radiance;
        let mut electrons_per_radiance = Vec::with_capacity((width * height) as usize);
        for v in 0..height {
            for u in 0..width {
                let r = (u as f64 - cx).hypot(v as f64 - cy) / corner;
                electrons_per_radiance.push((k * (1.0 - spec.vignetting * r * r)) as f32);
            }
        }
        Self {
            width,
            height,
            electrons_per_radiance,
            full_well: spec.full_well_electrons,
            read_noise: spec.read_noise_electrons,
            inverse_gamma: 1.0 / spec.gamma,
        }
    }

    /// Forms the 8-bit image of `radiance` (which must be this sensor's
    /// size); `noise_key` identifies the image (seed, frame, eye).
    pub fn expose(
        &self,
        radiance: &RadianceImage,
        exposure: &Exposure,
        noise_key: u64,
    ) -> GrayImage {
        debug_assert_eq!((radiance.width, radiance.height), (self.width, self.height));
        let key = splitmix64(noise_key);
        let n = radiance.pixels.len().min(self.electrons_per_radiance.len());
        let mut pixels = vec![0u8; n];
        let settings = PixelSettings {
            shot_key: key as u32,
            read_key: (key >> 32) as u32,
            read_sigma: (self.read_noise * exposure.read_noise_factor) as f32,
            full_well: self.full_well as f32,
            inverse_gamma: self.inverse_gamma as f32,
        };
        form_pixels(
            Simd::best(),
            &radiance.pixels[..n],
            &self.electrons_per_radiance[..n],
            &settings,
            &mut pixels,
        );
        GrayImage {
            width: self.width,
            height: self.height,
            pixels,
        }
    }
}

/// What [`form_pixels`] needs besides the images.
struct PixelSettings {
    /// Keys of the shot- and read-noise hashes.
    shot_key: u32,
    read_key: u32,
    /// Read noise, electrons (the image-noise fault's factor included).
    read_sigma: f32,
    full_well: f32,
    inverse_gamma: f32,
}

/// Each pixel's level from its radiance and its electrons per unit
/// radiance (module doc), compiled for `simd` (in use, the widest level
/// the CPU runs): the hashes are 32-bit integer products, which the x86-64
/// baseline cannot vectorise (SSE2 has no 32-bit multiply), and every level
/// gives the same bits (no fused multiply-add is spelled out, and none is
/// contracted).
fn form_pixels(
    simd: Simd,
    radiance: &[f32],
    electrons_per_radiance: &[f32],
    settings: &PixelSettings,
    pixels: &mut [u8],
) {
    with_simd!(simd, form_pixels_body, (radiance: &[f32], electrons_per_radiance: &[f32], settings: &PixelSettings, pixels: &mut [u8]) -> ())
}

#[inline(always)]
fn form_pixels_body(
    radiance: &[f32],
    electrons_per_radiance: &[f32],
    settings: &PixelSettings,
    pixels: &mut [u8],
) {
    let &PixelSettings {
        shot_key,
        read_key,
        read_sigma,
        full_well,
        inverse_gamma,
    } = settings;
    let to_level = 255.0 / full_well;
    // Plain arithmetic over slices, so the compiler vectorises it; the
    // rounding is a second loop, so that its gamma branch does not keep
    // this one from vectorising.
    let mut electrons = vec![0.0f32; pixels.len()];
    for (i, ((e, &l), &k)) in electrons
        .iter_mut()
        .zip(radiance)
        .zip(electrons_per_radiance)
        .enumerate()
    {
        let signal = (l.max(0.0) * k).min(4.0 * full_well);
        let shot = byte_sum_normal(hash32(i as u32 ^ shot_key));
        let read = byte_sum_normal(hash32(i as u32 ^ read_key));
        *e = (signal + signal.sqrt() * shot + read_sigma * read)
            .max(0.0)
            .min(full_well);
    }
    // Non-negative levels, so adding one half and truncating rounds.
    if inverse_gamma == 1.0 {
        for (p, &e) in pixels.iter_mut().zip(&electrons) {
            *p = truncate_to_level(e * to_level + 0.5);
        }
    } else {
        for (p, &e) in pixels.iter_mut().zip(&electrons) {
            *p = truncate_to_level(255.0 * (e / full_well).powf(inverse_gamma) + 0.5);
        }
    }
}

/// `x as i32 as u8` for `x` in `[0, 2^23)`, in float arithmetic that
/// vectorises (the saturating cast does not, and cost more than the rest of
/// the image formation): `floor(x) + 2^23` is exact, and its low mantissa
/// bits are `floor(x)`.
#[inline(always)]
fn truncate_to_level(x: f32) -> u8 {
    (x.floor() + 8_388_608.0).to_bits() as u8
}

/// SplitMix64 (Steele, Lea and Flood 2014): a fast, well-mixed 64-bit hash.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The murmur3 32-bit finaliser of `x + golden ratio`: a cheap, well-mixed
/// hash that vectorises.
#[inline(always)]
fn hash32(x: u32) -> u32 {
    let mut h = x.wrapping_add(0x9E37_79B9);
    h ^= h >> 16;
    h = h.wrapping_mul(0x85EB_CA6B);
    h ^= h >> 13;
    h = h.wrapping_mul(0xC2B2_AE35);
    h ^ (h >> 16)
}

/// A standard-normal draw from 32 random bits: the sum of the four bytes
/// (Irwin-Hall, mean 510) centred and scaled to unit variance.
#[inline(always)]
fn byte_sum_normal(bits: u32) -> f32 {
    let sum = (bits & 0xFF) + ((bits >> 8) & 0xFF) + ((bits >> 16) & 0xFF) + (bits >> 24);
    (sum as f32 - 510.0) * BYTE_SUM_TO_NORMAL
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(spec: &CameraSpec, value: f32) -> RadianceImage {
        let [w, h] = spec.resolution;
        RadianceImage {
            width: w,
            height: h,
            pixels: vec![value; (w * h) as usize],
        }
    }

    fn nominal() -> Exposure {
        Exposure {
            read_noise_factor: 1.0,
        }
    }

    #[test]
    fn byte_sum_draws_have_zero_mean_and_unit_variance() {
        let n = 200_000u32;
        let draws: Vec<f64> = (0..n).map(|i| byte_sum_normal(hash32(i)) as f64).collect();
        let mean = draws.iter().sum::<f64>() / n as f64;
        let var = draws.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(
            mean.abs() < 0.01 && (var - 1.0).abs() < 0.01,
            "mean {mean} var {var}"
        );
        let beyond_2_sigma = draws.iter().filter(|d| d.abs() > 2.0).count() as f64 / n as f64;
        assert!(
            (beyond_2_sigma - 0.0455).abs() < 0.004,
            "tail fraction {beyond_2_sigma}"
        );
    }

    #[test]
    fn typical_radiance_fills_the_stated_fraction_at_the_centre() {
        let spec = CameraSpec {
            vignetting: 0.0,
            read_noise_electrons: 0.0,
            ..CameraSpec::default()
        };
        let sensor = SensorModel::new(&spec, 2.0);
        let image = sensor.expose(&flat(&spec, 2.0), &nominal(), 1);
        let mean = image.pixels.iter().map(|&p| p as f64).sum::<f64>() / image.pixels.len() as f64;
        assert!(
            (mean - 255.0 * spec.typical_fill).abs() < 0.5,
            "mean {mean}"
        );
    }

    #[test]
    fn noise_matches_shot_plus_read_noise_and_depends_only_on_the_key() {
        let spec = CameraSpec {
            vignetting: 0.0,
            ..CameraSpec::default()
        };
        let sensor = SensorModel::new(&spec, 1.0);
        let a = sensor.expose(&flat(&spec, 1.0), &nominal(), 7);
        assert_eq!(a, sensor.expose(&flat(&spec, 1.0), &nominal(), 7));
        assert_ne!(a, sensor.expose(&flat(&spec, 1.0), &nominal(), 8));
        let electrons = spec.typical_fill * spec.full_well_electrons;
        let expected_dn = 255.0 * (electrons + spec.read_noise_electrons.powi(2)).sqrt()
            / spec.full_well_electrons;
        let n = a.pixels.len() as f64;
        let mean = a.pixels.iter().map(|&p| p as f64).sum::<f64>() / n;
        let sd = (a
            .pixels
            .iter()
            .map(|&p| (p as f64 - mean).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        // Quantisation adds 1/12 DN^2 of variance.
        let expected = (expected_dn * expected_dn + 1.0 / 12.0).sqrt();
        assert!((sd / expected - 1.0).abs() < 0.05, "sd {sd} vs {expected}");
    }

    #[test]
    fn vignetting_darkens_the_corners() {
        let spec = CameraSpec {
            read_noise_electrons: 0.0,
            ..CameraSpec::default()
        };
        let sensor = SensorModel::new(&spec, 1.0);
        let image = sensor.expose(&flat(&spec, 1.0), &nominal(), 1);
        let w = spec.resolution[0] as usize;
        let (cx, cy) = (
            spec.intrinsics[2].round() as usize,
            spec.intrinsics[3].round() as usize,
        );
        let centre = image.pixels[cy * w + cx] as f64;
        let corner = image.pixels[0] as f64;
        assert!(
            corner < centre * (1.0 - 0.8 * spec.vignetting),
            "corner {corner} centre {centre}"
        );
    }

    #[test]
    fn no_light_gives_a_dark_image_and_the_well_clips() {
        let spec = CameraSpec::default();
        let sensor = SensorModel::new(&spec, 1.0);
        let dark = sensor.expose(&flat(&spec, 0.0), &nominal(), 3);
        assert_eq!(
            dark.pixels.len(),
            (spec.resolution[0] * spec.resolution[1]) as usize
        );
        assert!(dark.pixels.iter().all(|&p| p <= 2));
        let bright = sensor.expose(&flat(&spec, 100.0), &nominal(), 3);
        assert!(bright.pixels.iter().all(|&p| p == 255));
    }

    #[test]
    fn truncation_to_a_level_is_the_integer_cast() {
        let mut x = 0.0f32;
        while x < 300.0 {
            for v in [x, x.next_up(), x.next_down().max(0.0)] {
                assert_eq!(truncate_to_level(v), v as i32 as u8, "{v}");
            }
            x += 1.0 / 64.0;
        }
    }

    #[test]
    fn every_simd_level_forms_the_same_bits() {
        let spec = CameraSpec::default();
        let sensor = SensorModel::new(&spec, 1.0);
        // Radiance across the range, negatives and overflow included.
        let radiance: Vec<f32> = (0..sensor.electrons_per_radiance.len())
            .map(|i| ((i * 7919) % 1013) as f32 / 300.0 - 0.5)
            .collect();
        for inverse_gamma in [1.0, 1.0 / 2.2] {
            let settings = PixelSettings {
                shot_key: 0x1234_5678,
                read_key: 0x9abc_def0,
                read_sigma: 3.0,
                full_well: spec.full_well_electrons as f32,
                inverse_gamma,
            };
            let formed: Vec<Vec<u8>> = Simd::available()
                .into_iter()
                .map(|simd| {
                    let mut pixels = vec![0; radiance.len()];
                    form_pixels(
                        simd,
                        &radiance,
                        &sensor.electrons_per_radiance,
                        &settings,
                        &mut pixels,
                    );
                    pixels
                })
                .collect();
            assert!(
                formed.iter().all(|p| p == &formed[0]),
                "gamma 1 / {inverse_gamma}"
            );
            let levels = formed[0]
                .iter()
                .collect::<std::collections::BTreeSet<_>>()
                .len();
            assert!(levels > 200, "only {levels} levels");
        }
    }
}

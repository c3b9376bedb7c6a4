//! 8-bit grayscale PNG images, the format of EuRoC's `cam0/data/<ns>.png`.
//!
//! Writing uses the `png` crate's fastest setting (fdeflate with the Up
//! filter: several times faster than the balanced level, files a little
//! larger) and is deterministic. Reading
//! accepts 8-bit grayscale, and converts 8-bit RGB/RGBA (some datasets ship
//! colour) to gray with the Rec. 601 luma weights.

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::Path;

use super::{FormatError, FormatErrorKind};
use crate::data::GrayImage;

fn image_error(path: &Path, message: impl std::fmt::Display) -> FormatError {
    FormatError::whole_file(
        path,
        FormatErrorKind::Image {
            message: message.to_string(),
        },
    )
}

/// Encodes a grayscale image as PNG bytes.
pub fn encode_gray_png(image: &GrayImage) -> Result<Vec<u8>, png::EncodingError> {
    let mut bytes = Vec::with_capacity(image.pixels.len() / 2);
    let mut encoder = png::Encoder::new(&mut bytes, image.width, image.height);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::Fastest);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(&image.pixels)?;
    writer.finish()?;
    Ok(bytes)
}

/// Writes a grayscale image to `path` as PNG.
pub fn write_gray_png(path: impl AsRef<Path>, image: &GrayImage) -> Result<(), FormatError> {
    let path = path.as_ref();
    if image.pixels.len() != image.width as usize * image.height as usize {
        return Err(image_error(
            path,
            format_args!(
                "{} pixels for a {} x {} image",
                image.pixels.len(),
                image.width,
                image.height
            ),
        ));
    }
    let bytes = encode_gray_png(image).map_err(|e| image_error(path, e))?;
    let file = File::create(path).map_err(|e| FormatError::io(path, "create", e))?;
    let mut writer = BufWriter::new(file);
    writer
        .write_all(&bytes)
        .map_err(|e| FormatError::io(path, "write", e))?;
    writer
        .flush()
        .map_err(|e| FormatError::io(path, "write", e))
}

/// Reads a PNG image as 8-bit grayscale.
pub fn read_gray_png(path: impl AsRef<Path>) -> Result<GrayImage, FormatError> {
    let path = path.as_ref();
    let file = File::open(path).map_err(|e| FormatError::io(path, "open", e))?;
    let mut decoder = png::Decoder::new(BufReader::new(file));
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().map_err(|e| image_error(path, e))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| image_error(path, "image too large"))?;
    let mut buffer = vec![0u8; size];
    let info = reader
        .next_frame(&mut buffer)
        .map_err(|e| image_error(path, e))?;
    if info.bit_depth != png::BitDepth::Eight {
        return Err(image_error(
            path,
            format_args!("{:?}-bit samples, expected 8-bit", info.bit_depth),
        ));
    }
    let (width, height) = (info.width, info.height);
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => {
            return Err(image_error(path, "an indexed-colour image after expansion"));
        }
    };
    let row_bytes = info.line_size;
    let pixels = (0..height as usize)
        .flat_map(|v| {
            let row = &buffer[v * row_bytes..v * row_bytes + width as usize * channels];
            row.chunks_exact(channels).map(move |p| match channels {
                1 | 2 => p[0],
                _ => {
                    (0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64).round() as u8
                }
            })
        })
        .collect();
    Ok(GrayImage {
        width,
        height,
        pixels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(width: u32, height: u32) -> GrayImage {
        GrayImage {
            width,
            height,
            pixels: (0..width * height)
                .map(|i| ((i * 7 + i / width * 13) % 256) as u8)
                .collect(),
        }
    }

    #[test]
    fn png_round_trip_is_identical_and_deterministic() {
        let dir = tempfile::tempdir().unwrap();
        let image = gradient(376, 240);
        let path = dir.path().join("1403636579763555584.png");
        write_gray_png(&path, &image).unwrap();
        assert_eq!(read_gray_png(&path).unwrap(), image);
        let again = dir.path().join("again.png");
        write_gray_png(&again, &image).unwrap();
        assert_eq!(
            std::fs::read(&path).unwrap(),
            std::fs::read(&again).unwrap()
        );
    }

    #[test]
    fn rgb_images_read_as_luma() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rgb.png");
        let mut bytes = Vec::new();
        {
            let mut encoder = png::Encoder::new(&mut bytes, 2, 1);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            let mut writer = encoder.write_header().unwrap();
            writer.write_image_data(&[255, 0, 0, 10, 200, 30]).unwrap();
        }
        std::fs::write(&path, bytes).unwrap();
        let image = read_gray_png(&path).unwrap();
        assert_eq!(image.pixels, vec![76, 124]);
    }

    #[test]
    fn broken_and_missing_files_name_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("broken.png");
        std::fs::write(&path, b"not a png").unwrap();
        let message = read_gray_png(&path).unwrap_err().to_string();
        assert!(
            message.contains("broken.png") && message.contains("image"),
            "{message}"
        );
        let message = read_gray_png(dir.path().join("none.png"))
            .unwrap_err()
            .to_string();
        assert!(message.contains("none.png"), "{message}");
        let bad = GrayImage {
            width: 4,
            height: 4,
            pixels: vec![0; 3],
        };
        assert!(write_gray_png(dir.path().join("bad.png"), &bad).is_err());
    }
}

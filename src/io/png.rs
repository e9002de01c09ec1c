//! 8-bit sRGB PNG output: linear radiance clamped to [0, 1], then sRGB-encoded.

use std::path::Path;

use crate::error::{Error, Result};
use crate::gbuffer::Image;

/// The sRGB transfer function of a linear value, clamped to [0, 1] (NaN → 0).
pub fn srgb8(linear: f32) -> u8 {
    let c = if linear.is_nan() {
        0.0
    } else {
        linear.clamp(0.0, 1.0)
    };
    let s = if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

/// Writes RGB8 bytes as a PNG, atomically.
pub fn write_rgb8(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<()> {
    super::write_atomically(path, |tmp| encode_rgb8(tmp, path, width, height, rgb))
}

/// Encodes RGB8 bytes as a PNG into the file at `tmp`; errors name `path`, the
/// destination. Through a buffer of its own that is flushed explicitly: a buffer
/// flushed only when dropped loses the error of its last write (a full disk), and the
/// file would look finished.
pub(crate) fn encode_rgb8(
    tmp: &Path,
    path: &Path,
    width: u32,
    height: u32,
    rgb: &[u8],
) -> Result<()> {
    use image::ImageEncoder;
    use std::io::Write;
    let io_error = |source| Error::Io {
        path: path.into(),
        source,
    };
    let file = std::fs::OpenOptions::new()
        .write(true)
        .truncate(true)
        .open(tmp)
        .map_err(io_error)?;
    let mut out = std::io::BufWriter::new(file);
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(rgb, width, height, image::ExtendedColorType::Rgb8)
        .map_err(|e| match e {
            image::ImageError::IoError(source) => io_error(source),
            e => Error::Image {
                path: path.into(),
                message: e.to_string(),
            },
        })?;
    out.flush().map_err(io_error)
}

/// The 8-bit sRGB bytes of `image`.
pub(crate) fn srgb_bytes(image: &Image) -> Vec<u8> {
    image.pixels.iter().flatten().map(|&c| srgb8(c)).collect()
}

/// Writes `image` as an sRGB PNG.
pub fn write_image(path: &Path, image: &Image) -> Result<()> {
    write_rgb8(path, image.width, image.height, &srgb_bytes(image))
}

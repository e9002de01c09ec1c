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

/// Encodes RGB8 bytes as a PNG at `tmp`; errors name `path`, the destination.
pub(crate) fn encode_rgb8(
    tmp: &Path,
    path: &Path,
    width: u32,
    height: u32,
    rgb: &[u8],
) -> Result<()> {
    image::save_buffer_with_format(
        tmp,
        rgb,
        width,
        height,
        image::ExtendedColorType::Rgb8,
        image::ImageFormat::Png,
    )
    .map_err(|e| Error::Image {
        path: path.into(),
        message: e.to_string(),
    })
}

/// The 8-bit sRGB bytes of `image`.
pub(crate) fn srgb_bytes(image: &Image) -> Vec<u8> {
    image.pixels.iter().flatten().map(|&c| srgb8(c)).collect()
}

/// Writes `image` as an sRGB PNG.
pub fn write_image(path: &Path, image: &Image) -> Result<()> {
    write_rgb8(path, image.width, image.height, &srgb_bytes(image))
}

//! Files in and out: OpenEXR G-buffers and images, PNG previews.
//!
//! Every output is written under a temporary name in the destination's folder and
//! renamed into place, so a failed or interrupted write never leaves a half-written
//! file under the real name (nor replaces a good one).

pub mod exr;
pub mod gltf;
pub mod png;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The temporary name `path` is written under: same folder, so the rename is atomic.
fn temporary_name(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    path.with_file_name(format!(".{name}.illum-tmp-{}", std::process::id()))
}

/// Calls `write` with a temporary path, then renames it to `path`. On any error the
/// temporary file is removed and `path` is left as it was.
pub fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    if path.file_name().is_none() {
        return Err(Error::Io {
            path: path.into(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file name"),
        });
    }
    let tmp = temporary_name(path);
    let result = write(&tmp).and_then(|()| {
        std::fs::rename(&tmp, path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Writes `image` to `path` as EXR (linear float) or PNG (8-bit sRGB, clamped),
/// chosen by the extension.
pub fn write_image(path: &Path, image: &crate::Image) -> Result<()> {
    match extension(path).as_deref() {
        Some("exr") => exr::write_image(path, image),
        Some("png") => png::write_image(path, image),
        _ => Err(Error::Image {
            path: path.into(),
            message: "unknown output format: use a .exr (linear float) or .png (sRGB) name".into(),
        }),
    }
}

fn extension(path: &Path) -> Option<String> {
    path.extension().map(|e| e.to_string_lossy().to_lowercase())
}

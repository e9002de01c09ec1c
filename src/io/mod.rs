//! Files in and out: OpenEXR G-buffers and images, PNG previews.
//!
//! Every output is written under a temporary name in the destination's folder and
//! renamed into place, so a failed or interrupted write never leaves a half-written
//! file under the real name (nor replaces a good one). [`Outputs`] does that for all
//! of a run's files at once: none is replaced unless the whole run succeeded.

pub mod exr;
pub mod gltf;
pub mod png;
mod temp;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// Removes every temporary file this process is writing, and makes later writes fail
/// instead of creating new ones. For a SIGINT/SIGTERM handler before it exits: it only
/// touches atomics and calls `unlink(2)`, both async-signal-safe (no lock, no
/// allocation). A write in flight at that moment fails at its rename; a file another
/// thread creates in the instant after the sweep is removed by the next run that writes
/// the same name.
pub fn remove_temporaries() {
    temp::remove_all();
}

/// Calls `write` with a temporary path, then renames it to `path`. On any error the
/// temporary file is removed and `path` is left as it was.
pub fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let mut outputs = Outputs::new();
    outputs.write(path, write)?;
    outputs.commit()
}

/// A run's outputs, all or nothing: each is written under a temporary name in its
/// destination's folder, and [`Outputs::commit`] renames them all into place once the
/// whole run has succeeded. Dropped without a commit (an error, a panic), it removes
/// the temporary files and leaves every destination as it was.
///
/// The temporary names are short (see `temp.rs`), so any legal output name works, and
/// each write first removes the temporary files of its name that a killed run left
/// behind (those whose process is gone).
#[derive(Default)]
pub struct Outputs {
    staged: Vec<Staged>,
}

struct Staged {
    temporary: PathBuf,
    destination: PathBuf,
    _registration: temp::Registration,
}

impl Outputs {
    /// No outputs yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Writes one output: `write` gets the temporary path (an empty file, created for
    /// it), and may replace the file there.
    pub fn write(&mut self, path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
        let io_error = |source| Error::Io {
            path: path.into(),
            source,
        };
        let Some(name) = path.file_name() else {
            return Err(io_error(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "not a file name",
            )));
        };
        temp::remove_stale(path, name);
        let (temporary, registration) = create_temporary(path, name).map_err(io_error)?;
        if let Err(e) = write(&temporary) {
            let _ = std::fs::remove_file(&temporary);
            return Err(e);
        }
        self.staged.push(Staged {
            temporary,
            destination: path.into(),
            _registration: registration,
        });
        Ok(())
    }

    /// Writes `text` to `path`.
    pub fn text(&mut self, path: &Path, text: &str) -> Result<()> {
        self.write(path, |tmp| {
            std::fs::write(tmp, text).map_err(|source| Error::Io {
                path: path.into(),
                source,
            })
        })
    }

    /// Renames every output into place, in the order written. A rename in one folder
    /// fails only when the folder itself went away or became read-only mid-run; then
    /// the outputs not yet renamed are removed and the error names the first that
    /// failed.
    pub fn commit(mut self) -> Result<()> {
        for staged in std::mem::take(&mut self.staged) {
            if let Err(source) = std::fs::rename(&staged.temporary, &staged.destination) {
                let _ = std::fs::remove_file(&staged.temporary);
                return Err(Error::Io {
                    path: staged.destination,
                    source,
                });
            }
        }
        Ok(())
    }
}

impl Drop for Outputs {
    fn drop(&mut self) {
        for staged in &self.staged {
            let _ = std::fs::remove_file(&staged.temporary);
        }
    }
}

/// Creates a fresh temporary file for `path`, registered for [`remove_temporaries`].
/// The create is exclusive, so a leftover of the same name (another process that had
/// this pid) is never written into.
fn create_temporary(
    path: &Path,
    name: &std::ffi::OsStr,
) -> std::io::Result<(PathBuf, temp::Registration)> {
    for _ in 0..16 {
        let temporary = temp::fresh_name(path, name);
        let Some(registration) = temp::register(&temporary) else {
            return Err(std::io::Error::new(
                std::io::ErrorKind::Interrupted,
                "the run is being stopped",
            ));
        };
        match std::fs::File::create_new(&temporary) {
            Ok(_) => return Ok((temporary, registration)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::AlreadyExists,
        "no free temporary name beside it",
    ))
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

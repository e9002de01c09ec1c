//! Files in and out: OpenEXR G-buffers and images, PNG previews.
//!
//! Every output is written under a temporary name in the destination's folder and
//! renamed into place, so a failed or interrupted write never leaves a half-written
//! file under the real name (nor replaces a good one). [`Outputs`] does that for all
//! of a run's files at once: none is replaced unless the whole run succeeded. Each
//! temporary file is flushed and `fsync`ed before its rename, so a file under its real
//! name was written whole: a full disk or a file-size limit is the run's error, never
//! an empty frame. [`Claims`] keeps a run's outputs off its inputs and off each other,
//! by file identity; [`complete`] tells a finished output from a broken one.

pub mod complete;
pub mod exr;
mod exr_check;
pub mod gltf;
mod identity;
pub mod png;
mod temp;

pub use identity::{resolve_entry, Claims, FileIdentity};

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The largest glTF JSON illum reads: 64 MiB, some hundred thousand lights.
/// Checked before reading, so a huge or endless file (`/dev/zero`) costs nothing.
pub const JSON_CAP: u64 = 64 << 20;

/// The largest regular scene file illum reads: 1 GiB, about four million lights at
/// the ~250 bytes a light takes in JSON, so that million-light scenes (culled by
/// range) can be shaded from a file. Checked against the file's stated size before
/// reading; a file that states none (a device, a pipe: `/dev/zero`) is held to
/// [`JSON_CAP`], so an endless one costs at most that.
pub const SCENE_JSON_CAP: u64 = 1 << 30;

/// The cap for the scene file at `path`: [`SCENE_JSON_CAP`] for a regular file,
/// [`JSON_CAP`] for anything else (or when its kind cannot be read).
pub(crate) fn scene_cap(path: &Path) -> u64 {
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => SCENE_JSON_CAP,
        _ => JSON_CAP,
    }
}

/// Reads at most `cap` bytes of `path`, or fails naming the size and the cap before
/// reading anything when the file says it is larger. A file that grows past its
/// stated size (a device, a pipe) is cut off at `cap + 1` bytes and refused.
pub(crate) fn read_capped(path: &Path, cap: u64, what: &'static str) -> Result<Vec<u8>> {
    use std::io::Read;
    let io_error = |source| Error::Io {
        path: path.into(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io_error)?;
    let size = file.metadata().map_err(io_error)?.len();
    let too_large = |size| Error::TooLarge {
        path: path.into(),
        what,
        size,
        cap,
    };
    if size > cap {
        return Err(too_large(size));
    }
    let mut bytes = Vec::with_capacity(size as usize);
    file.take(cap + 1)
        .read_to_end(&mut bytes)
        .map_err(io_error)?;
    if bytes.len() as u64 > cap {
        return Err(too_large(bytes.len() as u64));
    }
    Ok(bytes)
}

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
    /// Open, holding the writer's `flock` (see `temp.rs`), until the rename.
    _locked: std::fs::File,
    _registration: temp::Registration,
}

impl Outputs {
    /// No outputs yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Writes one output: `write` gets the temporary path (an empty file, created for
    /// it) and writes into that file (not a new one in its place: the lock and the
    /// `fsync` are on the file created). Its data reaches the disk before this returns.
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
        if path.is_dir() {
            // Caught here rather than at the commit's rename, where the outputs
            // renamed before it would already be in place.
            return Err(io_error(std::io::Error::new(
                std::io::ErrorKind::IsADirectory,
                "a folder has this name",
            )));
        }
        temp::remove_stale(path, name);
        let (temporary, locked, registration) = create_temporary(path, name).map_err(io_error)?;
        let written = write(&temporary).and_then(|()| {
            // Data and size on the disk before the rename can make the file visible
            // under its real name; a delayed ENOSPC or EIO shows up here.
            check_same_file(&locked, &temporary)
                .and_then(|()| locked.sync_all())
                .map_err(io_error)
        });
        if let Err(e) = written {
            let _ = std::fs::remove_file(&temporary);
            return Err(e);
        }
        self.staged.push(Staged {
            temporary,
            destination: path.into(),
            _locked: locked,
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

    /// Writes `image` to `path` as EXR or PNG, by the extension (see [`write_image`]).
    pub fn image(&mut self, path: &Path, image: &crate::Image) -> Result<()> {
        match image_format(path)? {
            ImageFormat::Exr => self.write(path, |tmp| {
                exr::encode_image(tmp, path, image)?;
                written_whole(tmp, path, ImageFormat::Exr, (image.width, image.height))
            }),
            ImageFormat::Png => {
                let bytes = png::srgb_bytes(image);
                self.rgb8(path, image.width, image.height, &bytes)
            }
        }
    }

    /// Writes RGB8 bytes to `path` as a PNG; a name that does not end in `.png` is
    /// refused, since the bytes would not be what the name says.
    pub fn rgb8(&mut self, path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<()> {
        png_name(path)?;
        self.write(path, |tmp| {
            png::encode_rgb8(tmp, path, width, height, rgb)?;
            written_whole(tmp, path, ImageFormat::Png, (width, height))
        })
    }

    /// Writes a G-buffer to `path` (see [`exr::write_gbuffer`]).
    pub fn gbuffer(
        &mut self,
        path: &Path,
        g: &crate::GBuffer,
        layer: &str,
        half: bool,
    ) -> Result<()> {
        self.write(path, |tmp| exr::encode_gbuffer(tmp, path, g, layer, half))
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

/// Fails unless the image at `tmp` is complete (see [`complete`]): an encoder that
/// writes its last bytes when dropped (the PNG encoder's IEND chunk) drops their error
/// too, and a file without its end must not be renamed into place.
fn written_whole(tmp: &Path, path: &Path, format: ImageFormat, size: (u32, u32)) -> Result<()> {
    if complete::is_complete(tmp, format, Some(size)) {
        return Ok(());
    }
    Err(Error::Image {
        path: path.into(),
        message: "the image was not written whole (its end is missing)".into(),
    })
}

/// Fails unless `tmp` is still the file `locked` is: a writer that put a new file in
/// its place would leave it unlocked and unsynced.
fn check_same_file(locked: &std::fs::File, tmp: &Path) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        let (a, b) = (locked.metadata()?, std::fs::metadata(tmp)?);
        if (a.dev(), a.ino()) != (b.dev(), b.ino()) {
            return Err(std::io::Error::other(
                "the temporary file was replaced while being written",
            ));
        }
    }
    #[cfg(not(unix))]
    let _ = (locked, tmp);
    Ok(())
}

/// Creates a fresh temporary file for `path`, registered for [`remove_temporaries`]
/// and locked (see `temp.rs`). The create is exclusive, so a leftover of the same
/// name (another process that had this pid) is never written into.
fn create_temporary(
    path: &Path,
    name: &std::ffi::OsStr,
) -> std::io::Result<(PathBuf, std::fs::File, temp::Registration)> {
    for _ in 0..16 {
        let temporary = temp::fresh_name(path, name);
        let Some(registration) = temp::register(&temporary) else {
            return Err(std::io::Error::new(
                std::io::ErrorKind::Interrupted,
                "the run is being stopped",
            ));
        };
        match std::fs::File::create_new(&temporary) {
            Ok(file) => {
                if let Err(e) = temp::lock(&file) {
                    let _ = std::fs::remove_file(&temporary);
                    return Err(e);
                }
                return Ok((temporary, file, registration));
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::AlreadyExists,
        "no free temporary name beside it",
    ))
}

/// An output image's format, by its name's extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageFormat {
    /// Linear float RGB.
    Exr,
    /// 8-bit sRGB, clamped.
    Png,
}

/// The format `path`'s extension names, or an error naming `path`: for checking an
/// output name before any work.
pub fn image_format(path: &Path) -> Result<ImageFormat> {
    match extension(path).as_deref() {
        Some("exr") => Ok(ImageFormat::Exr),
        Some("png") => Ok(ImageFormat::Png),
        _ => Err(Error::Image {
            path: path.into(),
            message: "unknown output format: use a .exr (linear float) or .png (sRGB) name".into(),
        }),
    }
}

/// Refuses a PNG output whose name says otherwise (`--mask m.exr`).
pub fn png_name(path: &Path) -> Result<()> {
    match extension(path).as_deref() {
        Some("png") => Ok(()),
        _ => Err(Error::Image {
            path: path.into(),
            message: "this output is a PNG: give it a .png name".into(),
        }),
    }
}

/// Writes `image` to `path` as EXR (linear float) or PNG (8-bit sRGB, clamped),
/// chosen by the extension.
pub fn write_image(path: &Path, image: &crate::Image) -> Result<()> {
    let mut outputs = Outputs::new();
    outputs.image(path, image)?;
    outputs.commit()
}

fn extension(path: &Path) -> Option<String> {
    path.extension().map(|e| e.to_string_lossy().to_lowercase())
}

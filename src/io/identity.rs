//! Which file a path names, so that no output of a run replaces one of its inputs or
//! another of its outputs, however the two paths are spelled.
//!
//! Paths are compared by what they reach, not by their text: an existing file by its
//! device and inode after following links (so a symbolic link, a symlinked folder and
//! a hard link all count as the same file), and a file not yet there by where it would
//! be created: the longest existing ancestor canonicalised, with the remaining
//! components applied by their text (`sub/../g.exr` is `g.exr` once `sub` is made).

use std::ffi::OsStr;
use std::path::{Component, Path, PathBuf};

use crate::error::{Error, Result};

/// What a path reaches: an existing file, or the place a new one would be made.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum FileIdentity {
    /// An existing file (or folder), after following links.
    Existing { device: u64, inode: u64 },
    /// Nothing there yet: the absolute path it would be created at, every existing
    /// folder on the way canonicalised.
    New(PathBuf),
}

impl FileIdentity {
    /// The identity of `path`. Fails only for a name longer than its file system
    /// allows (`ENAMETOOLONG`), which no later write could get past either.
    pub fn of(path: &Path) -> std::io::Result<FileIdentity> {
        match std::fs::metadata(path) {
            Ok(m) => return Ok(existing(&m, path)),
            Err(e) if is_name_too_long(&e) => return Err(e),
            Err(_) => {}
        }
        let entry = resolve_entry(path)?;
        match std::fs::metadata(&entry) {
            Ok(m) => Ok(existing(&m, &entry)),
            Err(e) if is_name_too_long(&e) => Err(e),
            Err(_) => Ok(FileIdentity::New(entry)),
        }
    }
}

#[cfg(unix)]
fn existing(m: &std::fs::Metadata, _path: &Path) -> FileIdentity {
    use std::os::unix::fs::MetadataExt;
    FileIdentity::Existing {
        device: m.dev(),
        inode: m.ino(),
    }
}

#[cfg(not(unix))]
fn existing(_m: &std::fs::Metadata, path: &Path) -> FileIdentity {
    FileIdentity::New(std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf()))
}

fn is_name_too_long(e: &std::io::Error) -> bool {
    #[cfg(unix)]
    {
        e.raw_os_error() == Some(libc::ENAMETOOLONG)
    }
    #[cfg(not(unix))]
    {
        let _ = e;
        false
    }
}

/// The directory entry `path` names, as an absolute path whose folders are
/// canonicalised as far as they exist: the entry a rename onto `path` replaces. The
/// last component itself is not followed (a link there is the entry).
pub fn resolve_entry(path: &Path) -> std::io::Result<PathBuf> {
    let absolute = std::path::absolute(path)?;
    let (Some(parent), Some(name)) = (absolute.parent(), absolute.file_name()) else {
        return Ok(std::fs::canonicalize(&absolute).unwrap_or(absolute));
    };
    let mut dir = resolve_dir(parent)?;
    check_name_length(&dir, name)?;
    dir.push(name);
    Ok(dir)
}

/// `dir` canonicalised up to its longest existing ancestor, the rest by its text. A
/// `..` in the rest may climb back into existing folders, whose links then count: so
/// the result is resolved once more, which ends, having no `..` left.
fn resolve_dir(dir: &Path) -> std::io::Result<PathBuf> {
    let components: Vec<Component> = dir.components().collect();
    let mut k = components.len();
    let base = loop {
        let prefix: PathBuf = components[..k].iter().collect();
        match std::fs::canonicalize(&prefix) {
            Ok(c) => break c,
            Err(e) if is_name_too_long(&e) => return Err(e),
            Err(_) if k <= 1 => break prefix,
            Err(_) => k -= 1,
        }
    };
    let mut resolved = base.clone();
    let mut climbed = false;
    for c in &components[k..] {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                resolved.pop();
                climbed = true;
            }
            Component::Normal(n) => {
                check_name_length(&base, n)?;
                resolved.push(n);
            }
            Component::RootDir | Component::Prefix(_) => resolved.push(c.as_os_str()),
        }
    }
    if climbed {
        return resolve_dir(&resolved);
    }
    Ok(resolved)
}

/// Fails with `ENAMETOOLONG` when `name` is longer than the file system of the
/// existing folder at or above `near` allows.
#[cfg(unix)]
fn check_name_length(near: &Path, name: &OsStr) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let mut at = near;
    while !at.exists() {
        match at.parent() {
            Some(p) => at = p,
            None => break,
        }
    }
    let Ok(c) = std::ffi::CString::new(at.as_os_str().as_bytes()) else {
        return Ok(());
    };
    // SAFETY: `c` is a valid NUL-terminated string; pathconf only reads it.
    let max = unsafe { libc::pathconf(c.as_ptr(), libc::_PC_NAME_MAX) };
    if max > 0 && name.len() as u64 > max as u64 {
        return Err(std::io::Error::from_raw_os_error(libc::ENAMETOOLONG));
    }
    Ok(())
}

#[cfg(not(unix))]
fn check_name_length(_near: &Path, _name: &OsStr) -> std::io::Result<()> {
    Ok(())
}

struct Claim {
    what: String,
    path: PathBuf,
    identity: FileIdentity,
}

/// The files one run reads and writes, so that an output that would replace an
/// input, or a second output on the path of a first, is refused before any work.
/// `what` names each file for the error: a flag (`--out`), or a frame.
#[derive(Default)]
pub struct Claims {
    inputs: Vec<Claim>,
    outputs: Vec<Claim>,
}

impl Claims {
    /// None yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records an input. One that cannot be reached is left out: reading it fails later,
    /// naming it, and nothing can be written over what is not there.
    pub fn input(&mut self, what: &str, path: &Path) {
        if let Ok(identity @ FileIdentity::Existing { .. }) = FileIdentity::of(path) {
            self.inputs.push(Claim {
                what: what.into(),
                path: path.into(),
                identity,
            });
        }
    }

    /// Records an output, or fails naming both files when it is an input or an
    /// earlier output, or when its name is longer than the file system allows.
    pub fn output(&mut self, what: &str, path: &Path) -> Result<()> {
        let refuse = |message: String| Error::Io {
            path: path.into(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, message),
        };
        let identity = FileIdentity::of(path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        if let Some(c) = self.inputs.iter().find(|c| c.identity == identity) {
            return Err(refuse(format!(
                "{what} would replace the input {} ({}); write it elsewhere",
                c.what,
                c.path.display()
            )));
        }
        if let Some(c) = self.outputs.iter().find(|c| c.identity == identity) {
            return Err(refuse(format!(
                "{what} and {} ({}) name the same file; give each output its own",
                c.what,
                c.path.display()
            )));
        }
        self.outputs.push(Claim {
            what: what.into(),
            path: path.into(),
            identity,
        });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("illum-identity-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn spellings_of_one_file_are_one_identity() {
        let d = dir("spell");
        let f = d.join("g.exr");
        std::fs::write(&f, b"x").unwrap();
        let id = FileIdentity::of(&f).unwrap();
        assert_eq!(FileIdentity::of(&d.join("not-yet/../g.exr")).unwrap(), id);
        assert_eq!(FileIdentity::of(&d.join("./g.exr")).unwrap(), id);
        std::fs::hard_link(&f, d.join("h.exr")).unwrap();
        assert_eq!(FileIdentity::of(&d.join("h.exr")).unwrap(), id);
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(&d, d.join("link")).unwrap();
            assert_eq!(FileIdentity::of(&d.join("link/g.exr")).unwrap(), id);
            assert_eq!(
                FileIdentity::of(&d.join("link/new.exr")).unwrap(),
                FileIdentity::of(&d.join("new.exr")).unwrap()
            );
        }
        assert_ne!(FileIdentity::of(&d.join("other.exr")).unwrap(), id);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn an_overlong_name_is_enametoolong() {
        let d = dir("long");
        let e = FileIdentity::of(&d.join("n".repeat(300))).unwrap_err();
        assert!(is_name_too_long(&e), "{e}");
        let e = FileIdentity::of(&d.join("missing").join("n".repeat(300))).unwrap_err();
        assert!(is_name_too_long(&e), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}

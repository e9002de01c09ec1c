//! Frame sequences as render farms write them: frame lists (`1001-1100`, `1-10x2`,
//! `1-10:2`, `1,5,10-20`, `-5-5`), file-name patterns (`f.####.exr`, `f.@.exr`,
//! `f.%04d.exr`, `{stem}`), and shards of an expanded list.
//!
//! The grammar follows oiiotool, Nuke and OpenJD so that a frame range a scheduler
//! hands out can be passed through unchanged.

use std::fmt;
use std::path::{Path, PathBuf};

/// Past this many frames a spec is almost certainly a typo (`1-10000000000`), and
/// expanding it would only exhaust memory.
pub const MAX_FRAMES: usize = 10_000_000;

/// A malformed frame spec or pattern: the message names the offending part.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SpecError(pub String);

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SpecError {}

fn err<T>(message: impl Into<String>) -> Result<T, SpecError> {
    Err(SpecError(message.into()))
}

mod spec;
pub use spec::{parse_frames, FrameSpec};

#[derive(Clone, Debug, PartialEq, Eq)]
enum Piece {
    Text(String),
    /// The frame number, zero-padded to `width` digits (0: unpadded). As in printf,
    /// a minus sign counts towards the width: frame −5 at width 4 is `-005`.
    Frame {
        width: usize,
    },
    Stem,
}

/// A file-name pattern: text with frame tokens (`#` per padded digit, `@` for an
/// unpadded number, printf `%d`/`%0Nd`, `%%` for a literal `%`) and, in output
/// patterns, `{stem}` for the input file's stem.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Pattern {
    source: String,
    pieces: Vec<Piece>,
}

impl Pattern {
    /// Parses `source`; `stem` says whether `{stem}` is allowed (output patterns).
    pub fn parse(source: &str, stem: bool) -> Result<Pattern, SpecError> {
        let bad = |m: String| SpecError(format!("pattern `{source}`: {m}"));
        let mut pieces = Vec::new();
        let mut text = String::new();
        let mut chars = source.char_indices().peekable();
        let push = |pieces: &mut Vec<Piece>, text: &mut String, p: Piece| {
            if !text.is_empty() {
                pieces.push(Piece::Text(std::mem::take(text)));
            }
            pieces.push(p);
        };
        while let Some((k, c)) = chars.next() {
            match c {
                '#' => {
                    let mut width = 1;
                    while chars.next_if(|&(_, c)| c == '#').is_some() {
                        width += 1;
                    }
                    push(&mut pieces, &mut text, Piece::Frame { width });
                }
                '@' => {
                    if chars.peek().is_some_and(|&(_, c)| c == '@') {
                        return Err(bad(
                            "`@` stands for the whole unpadded number; write one `@`, \
                             or one `#` per padded digit"
                                .into(),
                        ));
                    }
                    push(&mut pieces, &mut text, Piece::Frame { width: 0 });
                }
                '%' => {
                    if chars.next_if(|&(_, c)| c == '%').is_some() {
                        text.push('%');
                        continue;
                    }
                    let rest = &source[k + 1..];
                    let end = rest
                        .find(|c: char| !c.is_ascii_digit())
                        .ok_or_else(|| bad("`%` must be followed by d, 0Nd or %".into()))?;
                    if !rest[end..].starts_with('d') {
                        return Err(bad(format!(
                            "`%{}` is not a frame token (use %d, %04d or %%)",
                            &rest[..=end]
                        )));
                    }
                    let width = if end == 0 {
                        0
                    } else {
                        rest[..end]
                            .parse::<usize>()
                            .ok()
                            .filter(|&w| w <= 32)
                            .ok_or_else(|| bad("frame width over 32".into()))?
                    };
                    for _ in 0..=end {
                        chars.next();
                    }
                    push(&mut pieces, &mut text, Piece::Frame { width });
                }
                '{' if source[k..].starts_with("{stem}") => {
                    if !stem {
                        return Err(bad("{stem} is only for output patterns".into()));
                    }
                    for _ in 0.."stem}".len() {
                        chars.next();
                    }
                    push(&mut pieces, &mut text, Piece::Stem);
                }
                c => text.push(c),
            }
        }
        if !text.is_empty() {
            pieces.push(Piece::Text(text));
        }
        Ok(Pattern {
            source: source.to_string(),
            pieces,
        })
    }

    /// `DIR/{stem}.EXTENSION`, with the folder taken as plain text (a `#` in its name
    /// is not a token).
    pub fn stem_in(dir: &Path, extension: &str) -> Pattern {
        let mut prefix = dir.to_string_lossy().into_owned();
        if !prefix.is_empty() && !prefix.ends_with(std::path::MAIN_SEPARATOR) {
            prefix.push(std::path::MAIN_SEPARATOR);
        }
        Pattern {
            source: format!("{prefix}{{stem}}.{extension}"),
            pieces: vec![
                Piece::Text(prefix),
                Piece::Stem,
                Piece::Text(format!(".{extension}")),
            ],
        }
    }

    /// Whether the pattern has a frame token.
    pub fn has_frame(&self) -> bool {
        self.pieces.iter().any(|p| matches!(p, Piece::Frame { .. }))
    }

    /// Whether the pattern has `{stem}`.
    pub fn has_stem(&self) -> bool {
        self.pieces.contains(&Piece::Stem)
    }

    /// The frame whose path is `text`, if any: the reverse of [`Pattern::path`] for a
    /// pattern with a frame token and no `{stem}`.
    pub fn frame_of(&self, text: &str) -> Option<i64> {
        if !self.has_frame() || self.has_stem() {
            return None;
        }
        let prefix: String = self
            .pieces
            .iter()
            .map_while(|p| match p {
                Piece::Text(t) => Some(t.as_str()),
                _ => None,
            })
            .collect();
        let rest = text.strip_prefix(&prefix)?;
        let sign = usize::from(rest.starts_with('-'));
        let digits = rest[sign..].bytes().take_while(u8::is_ascii_digit).count();
        (1..=digits)
            .rev()
            .filter_map(|n| rest[..sign + n].parse::<i64>().ok())
            .find(|&f| {
                self.path(Some(f), Path::new(""))
                    .is_ok_and(|p| p.as_os_str() == text)
            })
    }

    /// The pattern with its leading folder (the text up to the last `/` before the
    /// first token; `.` when there is none) replaced by `dir(folder)`: to compare paths
    /// with the pattern after resolving links in the folder.
    pub fn rebased(&self, dir: impl FnOnce(&Path) -> PathBuf) -> Pattern {
        let (head, rest) = match self.pieces.first() {
            Some(Piece::Text(t)) => match t.rfind(std::path::MAIN_SEPARATOR) {
                Some(k) => (&t[..k.max(1)], &t[k + 1..]),
                None => (".", t.as_str()),
            },
            _ => (".", ""),
        };
        let mut prefix = dir(Path::new(head)).to_string_lossy().into_owned();
        if !prefix.ends_with(std::path::MAIN_SEPARATOR) {
            prefix.push(std::path::MAIN_SEPARATOR);
        }
        prefix.push_str(rest);
        let mut pieces = self.pieces.clone();
        match pieces.first_mut() {
            Some(Piece::Text(t)) => *t = prefix,
            _ => pieces.insert(0, Piece::Text(prefix)),
        }
        let source = pieces
            .iter()
            .map(|p| match p {
                Piece::Text(t) => t.clone(),
                Piece::Frame { width: 0 } => "@".into(),
                Piece::Frame { width } => "#".repeat(*width),
                Piece::Stem => "{stem}".into(),
            })
            .collect();
        Pattern { source, pieces }
    }

    /// The path for `frame` (None: no frame number, for file lists), with `input`'s
    /// stem for `{stem}`.
    pub fn path(&self, frame: Option<i64>, input: &Path) -> Result<PathBuf, SpecError> {
        let mut out = String::new();
        for p in &self.pieces {
            match p {
                Piece::Text(t) => out.push_str(t),
                Piece::Frame { width } => match frame {
                    Some(f) => out.push_str(&format!("{f:0width$}")),
                    None => {
                        return err(format!(
                            "pattern `{}` has a frame token but the inputs are a file list \
                             (use --input PATTERN --frames SPEC, or {{stem}})",
                            self.source
                        ))
                    }
                },
                Piece::Stem => out.push_str(
                    &input
                        .file_stem()
                        .map_or("frame".into(), |s| s.to_string_lossy()),
                ),
            }
        }
        Ok(PathBuf::from(out))
    }
}

impl fmt::Display for Pattern {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str(&self.source)
    }
}

/// The number of chunks of `chunk_size` frames in `total` frames.
pub fn chunk_count(total: usize, chunk_size: usize) -> usize {
    total.div_ceil(chunk_size.max(1))
}

/// The index range of chunk `index` (0-based) of `chunk_size` frames in `total`
/// frames, or an error when there is no such chunk.
pub fn chunk(
    total: usize,
    chunk_size: usize,
    index: usize,
) -> Result<std::ops::Range<usize>, SpecError> {
    if chunk_size == 0 {
        return err("--chunk-size must be at least 1");
    }
    let count = chunk_count(total, chunk_size);
    if index >= count {
        return err(format!(
            "task index {index} is past the last chunk: {total} frames in chunks of \
             {chunk_size} make {count} task(s), indices 0-{}",
            count.saturating_sub(1)
        ));
    }
    let start = index * chunk_size;
    Ok(start..(start + chunk_size).min(total))
}

/// Frames written compactly for a log line: `1001-1004,1010`.
pub fn describe(frames: &[i64]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut k = 0;
    while k < frames.len() {
        let mut end = k;
        while end + 1 < frames.len() && frames[end + 1] == frames[end] + 1 {
            end += 1;
        }
        parts.push(if end == k {
            frames[k].to_string()
        } else {
            format!("{}-{}", frames[k], frames[end])
        });
        k = end + 1;
    }
    parts.join(",")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(s: &str) -> Vec<i64> {
        parse_frames(s).unwrap_or_else(|e| panic!("{s}: {e}"))
    }

    #[test]
    fn frame_specs_of_the_field() {
        assert_eq!(frames("1001-1004"), [1001, 1002, 1003, 1004]);
        assert_eq!(frames("1-10x2"), [1, 3, 5, 7, 9]);
        assert_eq!(frames("1-10:3"), [1, 4, 7, 10]);
        assert_eq!(frames("1,5,10-12"), [1, 5, 10, 11, 12]);
        assert_eq!(frames("-5-5").len(), 11);
        assert_eq!(frames("-5-5")[0], -5);
        assert_eq!(frames("-10--8"), [-10, -9, -8]);
        assert_eq!(frames("-3"), [-3]);
        assert_eq!(frames(" 7 , 3"), [7, 3]);
        assert_eq!(frames("0-0"), [0]);
    }

    #[test]
    fn bad_frame_specs_name_the_item() {
        for (spec, part) in [
            ("", "empty"),
            ("1-", "expected a frame number"),
            ("a", "expected a frame number"),
            ("5-1", "starts after it ends"),
            ("1-10x0", "step"),
            ("1-10x", "step"),
            ("1-10:-2", "step"),
            ("1,,2", "empty item"),
            ("1-3,2", "listed twice"),
            ("1-5y2", "unexpected"),
            ("99999999999999999999", "out of range"),
            ("0-100000000", "more than"),
        ] {
            let e = parse_frames(spec).expect_err(spec).0;
            assert!(e.contains(part), "{spec}: {e}");
        }
    }

    #[test]
    fn patterns_expand_every_token() {
        let p = |s: &str, f: i64| {
            Pattern::parse(s, true)
                .unwrap()
                .path(Some(f), Path::new("in/shot_a.0007.exr"))
                .unwrap()
                .to_string_lossy()
                .into_owned()
        };
        assert_eq!(p("f.####.exr", 7), "f.0007.exr");
        assert_eq!(p("f.#.exr", 1001), "f.1001.exr");
        assert_eq!(p("f.@.exr", 7), "f.7.exr");
        assert_eq!(p("f.%04d.exr", 7), "f.0007.exr");
        assert_eq!(p("f.%d.exr", -7), "f.-7.exr");
        assert_eq!(p("f.####.exr", -5), "f.-005.exr");
        assert_eq!(p("100%%/f%03d", 5), "100%/f005");
        assert_eq!(p("out/{stem}.png", 5), "out/shot_a.0007.png");
        assert_eq!(p("out/{stem}_#.png", 5), "out/shot_a.0007_5.png");
        assert_eq!(p("a/{x}.exr", 5), "a/{x}.exr");
        let list = Pattern::parse("o/{stem}.exr", true).unwrap();
        assert_eq!(
            list.path(None, Path::new("b/f0.exr")).unwrap(),
            Path::new("o/f0.exr")
        );
        assert!(Pattern::parse("o/#.exr", true)
            .unwrap()
            .path(None, Path::new("x.exr"))
            .is_err());
    }

    #[test]
    fn bad_patterns_are_refused() {
        for (s, part) in [
            ("f.@@@.exr", "one `@`"),
            ("f.%s.exr", "not a frame token"),
            ("f.%", "must be followed"),
            ("f.%099d", "over 32"),
        ] {
            let e = Pattern::parse(s, true).expect_err(s).0;
            assert!(e.contains(part), "{s}: {e}");
        }
        assert!(Pattern::parse("in/{stem}.exr", false).is_err());
        assert!(!Pattern::parse("plain.exr", false).unwrap().has_frame());
        assert!(Pattern::parse("x%%", false)
            .unwrap()
            .path(None, Path::new(""))
            .is_ok());
    }

    #[test]
    fn shards_cover_the_list_once() {
        let total = 10;
        let mut all = Vec::new();
        for i in 0..chunk_count(total, 4) {
            all.extend(chunk(total, 4, i).unwrap());
        }
        assert_eq!(all, (0..10).collect::<Vec<_>>());
        assert_eq!(chunk(10, 4, 2).unwrap(), 8..10);
        assert_eq!(chunk_count(8, 1), 8);
        assert!(chunk(10, 4, 3).unwrap_err().0.contains("3 task(s)"));
        assert!(chunk(10, 0, 0).is_err());
    }

    #[test]
    fn a_path_reads_back_to_its_frame() {
        for (source, f) in [
            ("in/f.####.exr", 7),
            ("in/f.####.exr", -5),
            ("in/f.####.exr", 123_456),
            ("in/f.@.exr", 42),
            ("in/f%03d_#.exr", 9),
            ("in/f.#.1.exr", 31),
        ] {
            let p = Pattern::parse(source, false).unwrap();
            let path = p.path(Some(f), Path::new("")).unwrap();
            assert_eq!(p.frame_of(path.to_str().unwrap()), Some(f), "{source}");
        }
        let p = Pattern::parse("in/f.####.exr", false).unwrap();
        assert_eq!(p.frame_of("in/f.7.exr"), None, "padding differs");
        assert_eq!(p.frame_of("in/g.0007.exr"), None);
        let rebased = p.rebased(|d| Path::new("/real").join(d));
        assert_eq!(rebased.frame_of("/real/in/f.0007.exr"), Some(7));
    }

    #[test]
    fn frame_lists_read_compactly() {
        assert_eq!(describe(&[1, 2, 3, 5, 7, 8]), "1-3,5,7-8");
        assert_eq!(describe(&[-1, 0, 1]), "-1-1");
        assert_eq!(describe(&[]), "");
    }
}

//! The checks an EXR header must pass before the decoder allocates anything for it.
//!
//! A header alone decides how much memory a decoder allocates: a 647-byte file can
//! claim 100000² pixels. So the header is parsed here first, by a reader that holds
//! every length it meets against the bytes the file has left, and the claims are
//! rejected up front when they are inconsistent (an inverted or overflowing data
//! window, an unknown pixel type or compression), when the file is too small to hold
//! them, or when the decoded samples would exceed the budget
//! ([`super::exr::ReadOptions::max_bytes`]).
//!
//! "Too small to hold them": every chunk needs its offset-table entry and its chunk
//! header, and its data cannot be smaller than the decoded bytes divided by the
//! compression's largest possible ratio (see [`max_ratio`]).
//!
//! Then the offset table and every chunk header it points at (`chunks.rs`): a table
//! that does not match the header is refused as OpenEXR's own reader refuses it. A
//! channel named twice is refused too.

mod chunks;

use std::io::{BufRead, BufReader, Read};
use std::path::Path;

use crate::error::{Error, Result};

/// OpenEXR's coordinates stay within ±(2³⁰ − 1) (the reference library's limit).
const COORDINATE_LIMIT: i64 = (i32::MAX / 2) as i64;
const SEVERAL_PARTS: &str =
    "several parts; illum reads single-part files (Blender's multilayer EXR is one part)";
/// The attributes parsed here are small; anything larger is hostile.
const ATTRIBUTE_LIMIT: u64 = 1 << 20;

fn bad(path: &Path, message: String) -> Error {
    Error::GBuffer {
        origin: path.display().to_string(),
        message,
    }
}

struct Reader<R> {
    inner: R,
    left: u64,
}

impl<R: BufRead> Reader<R> {
    fn bytes(&mut self, n: u64, what: &str) -> std::result::Result<Vec<u8>, String> {
        if n > self.left {
            return Err(format!(
                "{what} claims {n} bytes, the file has {} left",
                self.left
            ));
        }
        let mut v = vec![0; n as usize];
        self.inner
            .read_exact(&mut v)
            .map_err(|e| format!("reading {what}: {e}"))?;
        self.left -= n;
        Ok(v)
    }

    fn skip(&mut self, n: u64, what: &str) -> std::result::Result<(), String> {
        if n > self.left {
            return Err(format!(
                "{what} claims {n} bytes, the file has {} left",
                self.left
            ));
        }
        let copied = std::io::copy(&mut (&mut self.inner).take(n), &mut std::io::sink())
            .map_err(|e| format!("reading {what}: {e}"))?;
        if copied != n {
            return Err(format!("{what}: the file ends early"));
        }
        self.left -= n;
        Ok(())
    }

    fn u32(&mut self, what: &str) -> std::result::Result<u32, String> {
        let b = self.bytes(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// A NUL-terminated name of at most 255 bytes.
    fn name(&mut self) -> std::result::Result<String, String> {
        let mut v = Vec::new();
        loop {
            if self.left == 0 {
                return Err("an attribute name: the file ends early".into());
            }
            let mut b = [0u8; 1];
            self.inner
                .read_exact(&mut b)
                .map_err(|e| format!("reading an attribute name: {e}"))?;
            self.left -= 1;
            if b[0] == 0 {
                return Ok(text(&v));
            }
            if v.len() == 255 {
                return Err("an attribute name longer than 255 bytes".into());
            }
            v.push(b[0]);
        }
    }
}

/// What one part's header claims.
#[derive(Default)]
struct Part {
    window: Option<[i32; 4]>,
    /// Bytes per sample and x, y sampling of each channel.
    channels: Vec<(u64, u32, u32)>,
    compression: Option<u8>,
    tiles: Option<chunks::TileLayout>,
    chunk_count: Option<u32>,
    line_order: Option<u8>,
    deep: bool,
}

/// Attribute text (names, channel names) as OpenEXR defines it, UTF-8; a byte that is
/// not part of valid UTF-8 is shown escaped (`\xff`), so that a name is never shown
/// as mojibake and no two different names read the same by accident of decoding.
pub(crate) fn text(bytes: &[u8]) -> String {
    let mut out = String::with_capacity(bytes.len());
    for chunk in bytes.utf8_chunks() {
        out.push_str(chunk.valid());
        for b in chunk.invalid() {
            out.push_str(&format!("\\x{b:02x}"));
        }
    }
    out
}

fn i32_at(b: &[u8], at: usize) -> i32 {
    match b.get(at..at + 4) {
        Some(w) => i32::from_le_bytes([w[0], w[1], w[2], w[3]]),
        None => 0,
    }
}

/// `chlist`: per channel a name, pixel type, pLinear, 3 reserved bytes and the
/// sampling; a NUL ends the list. A name given twice is refused, as OpenEXR does: the
/// decoder would fill one of the two and leave the other as zeros.
fn channels(v: &[u8]) -> std::result::Result<Vec<(u64, u32, u32)>, String> {
    let mut out = Vec::new();
    let mut names = std::collections::HashSet::new();
    let mut at = 0;
    while at < v.len() && v[at] != 0 {
        let end = v[at..]
            .iter()
            .position(|&b| b == 0)
            .ok_or("a channel name without its end")?;
        let raw = &v[at..at + end];
        let name = text(raw);
        if !names.insert(raw) {
            return Err(format!("channel {name} appears twice in the channel list"));
        }
        at += end + 1;
        if v.len() < at + 16 {
            return Err(format!("channel {name}: its description is cut short"));
        }
        let bytes = match i32_at(v, at) {
            0 | 2 => 4,
            1 => 2,
            t => return Err(format!("channel {name}: unknown pixel type {t}")),
        };
        let (xs, ys) = (i32_at(v, at + 8), i32_at(v, at + 12));
        if xs < 1 || ys < 1 {
            return Err(format!("channel {name}: sampling {xs}x{ys} (must be >= 1)"));
        }
        out.push((bytes, xs as u32, ys as u32));
        at += 16;
    }
    Ok(out)
}

/// More attributes than any real header has (the reference library writes about ten).
const ATTRIBUTE_COUNT_LIMIT: usize = 10_000;

fn part<R: BufRead>(r: &mut Reader<R>) -> std::result::Result<Part, String> {
    let mut p = Part::default();
    // A name given twice, or one of these with another type, would let this check and
    // the decoder read different headers (this one the second data window, the
    // decoder the first): both are refused, as OpenEXR defines one of each.
    let mut seen = std::collections::HashSet::new();
    for _ in 0..ATTRIBUTE_COUNT_LIMIT {
        let name = r.name()?;
        if name.is_empty() {
            return Ok(p);
        }
        let kind = r.name()?;
        if !seen.insert(name.clone()) {
            return Err(format!("attribute {name} appears twice"));
        }
        let size = r.u32(&format!("attribute {name}"))?;
        let what = format!("attribute {name}");
        let expected = match name.as_str() {
            "channels" => Some("chlist"),
            "dataWindow" | "displayWindow" => Some("box2i"),
            "compression" => Some("compression"),
            "tiles" => Some("tiledesc"),
            "chunkCount" => Some("int"),
            "lineOrder" => Some("lineOrder"),
            "type" => Some("string"),
            _ => None,
        };
        if let Some(t) = expected {
            if kind != t {
                return Err(format!("{what} has type {kind}, not {t}"));
            }
        }
        let parsed = matches!(
            name.as_str(),
            "channels"
                | "dataWindow"
                | "compression"
                | "tiles"
                | "chunkCount"
                | "lineOrder"
                | "type"
        );
        if !parsed {
            r.skip(u64::from(size), &what)?;
            continue;
        }
        if u64::from(size) > ATTRIBUTE_LIMIT {
            return Err(format!("{what} claims {size} bytes"));
        }
        let v = r.bytes(u64::from(size), &what)?;
        let need = |n: usize| {
            if v.len() < n {
                Err(format!("{what} is {} bytes, needs {n}", v.len()))
            } else {
                Ok(())
            }
        };
        match name.as_str() {
            "channels" => p.channels = channels(&v)?,
            "dataWindow" => {
                need(16)?;
                p.window = Some([0, 4, 8, 12].map(|at| i32_at(&v, at)));
            }
            "compression" => {
                need(1)?;
                p.compression = Some(v[0]);
            }
            "tiles" => {
                need(9)?;
                p.tiles = Some(chunks::TileLayout {
                    size: (i32_at(&v, 0) as u32, i32_at(&v, 4) as u32),
                    level_mode: v[8] & 0x0f,
                    rounding: v[8] >> 4,
                });
            }
            "lineOrder" => {
                need(1)?;
                p.line_order = Some(v[0]);
            }
            "chunkCount" => {
                need(4)?;
                p.chunk_count = Some(i32_at(&v, 0) as u32);
            }
            _ => p.deep = v.starts_with(b"deep"),
        }
    }
    Err(format!("more than {ATTRIBUTE_COUNT_LIMIT} attributes"))
}

/// Scanlines per chunk of each compression (OpenEXR's table); `None`: unknown.
fn lines_per_chunk(compression: u8) -> Option<u64> {
    Some(match compression {
        0..=2 => 1,
        3 | 5 => 16,
        4 | 6..=8 => 32,
        9 => 256,
        _ => return None,
    })
}

/// The largest ratio of decoded to stored bytes each compression can reach, with
/// margin: none 1; RLE 64 (two bytes per run of up to 128); ZIP and ZIPS 1032
/// (deflate's limit); PXR24 1376 (deflate over 24 of every 32 float bits); B44 and
/// B44A 11 (3 bytes per flat 4×4 block of halves); PIZ 1024 (its Huffman coder's
/// run code packs at most 255 values into ~10 bits); DWAA and DWAB 65536 (DCT
/// coefficients behind deflate: generous, as their bound is hard to state).
fn max_ratio(compression: u8) -> u64 {
    match compression {
        0 => 1,
        1 => 64,
        2 | 3 => 1032,
        4 => 1024,
        5 => 1376,
        6 | 7 => 11,
        _ => 65536,
    }
}

/// Parses `path`'s header and checks its claims against the file and `budget`, then
/// its chunk table against the header.
pub(crate) fn check(path: &Path, budget: u64) -> Result<()> {
    let file = std::fs::File::open(path).map_err(|source| Error::Io {
        path: path.into(),
        source,
    })?;
    let len = file
        .metadata()
        .map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?
        .len();
    let mut r = Reader {
        inner: BufReader::new(file),
        left: len,
    };
    let mut head = || -> std::result::Result<(u32, Part), String> {
        if r.u32("the magic number")? != 20_000_630 {
            return Err("not an OpenEXR file (wrong magic number)".into());
        }
        let version = r.u32("the version")?;
        let first = part(&mut r)?;
        // Multi-part: the headers end with an empty one.
        if version & 0x1000 != 0 && r.bytes(1, "the part headers")?[0] != 0 {
            return Err(SEVERAL_PARTS.into());
        }
        Ok((version, first))
    };
    let (version, p) = match head() {
        Ok(v) => v,
        Err(m) if m == SEVERAL_PARTS => return Err(bad(path, m)),
        Err(m) => return Err(bad(path, format!("not a readable OpenEXR header: {m}"))),
    };
    let header_bytes = len - r.left;
    {
        let claim = claim(&p, version).map_err(|m| bad(path, m))?;
        let samples = claim.decoded;
        let least_file = u128::from(header_bytes) + claim.least_bytes;
        if samples > u128::from(budget) {
            return Err(Error::Budget {
                origin: path.display().to_string(),
                what: format!(
                    "a {}x{} image of {} channels{}",
                    claim.width,
                    claim.height,
                    p.channels.len(),
                    p.tiles.map_or(String::new(), |t| format!(
                        " in {}x{} tiles",
                        t.size.0, t.size.1
                    ))
                ),
                claimed: u64::try_from(samples).unwrap_or(u64::MAX),
                budget,
            });
        }
        if least_file > u128::from(len) {
            return Err(bad(
                path,
                format!(
                    "the header claims a {}x{} image of {} channels ({} bytes of samples), \
                     which needs a file of at least {least_file} bytes; the file has {len}",
                    claim.width,
                    claim.height,
                    p.channels.len(),
                    claim.samples
                ),
            ));
        }
    }
    chunks::check(r.inner.get_ref(), len, header_bytes, &p)
        .map_err(|m| bad(path, format!("a corrupt chunk table: {m}")))
}

struct Claim {
    width: i64,
    height: i64,
    /// Bytes of decoded samples in the data window.
    samples: u128,
    /// Bytes the decoder holds at once: the window's, or one whole tile's if larger.
    decoded: u128,
    least_bytes: u128,
}

fn claim(p: &Part, version: u32) -> std::result::Result<Claim, String> {
    if p.deep || version & 0x800 != 0 {
        return Err("deep data; a G-buffer has one sample per pixel".into());
    }
    let [x0, y0, x1, y1] = p.window.ok_or("no dataWindow attribute")?;
    if x1 < x0 || y1 < y0 {
        return Err(format!(
            "inverted data window (x {x0}..{x1}, y {y0}..{y1}): max below min"
        ));
    }
    if [x0, y0, x1, y1]
        .iter()
        .any(|&c| i64::from(c).abs() >= COORDINATE_LIMIT)
    {
        return Err(format!(
            "data window (x {x0}..{x1}, y {y0}..{y1}) beyond OpenEXR's coordinate limit \
             of ±{}",
            COORDINATE_LIMIT - 1
        ));
    }
    let width = i64::from(x1) - i64::from(x0) + 1;
    let height = i64::from(y1) - i64::from(y0) + 1;
    let compression = p.compression.ok_or("no compression attribute")?;
    let lines = lines_per_chunk(compression).ok_or(format!("unknown compression {compression}"))?;
    let (w, h) = (width as u128, height as u128);
    let samples: u128 = p
        .channels
        .iter()
        .map(|&(b, xs, ys)| w.div_ceil(u128::from(xs)) * h.div_ceil(u128::from(ys)) * u128::from(b))
        .sum();
    // Only tiled parts have a `tiles` attribute.
    let (chunks, chunk_header) = match p.tiles.map(|t| t.size) {
        Some((tx, ty)) => {
            if tx == 0 || ty == 0 {
                return Err(format!("tiles of {tx}x{ty} pixels"));
            }
            (w.div_ceil(u128::from(tx)) * h.div_ceil(u128::from(ty)), 20)
        }
        _ => (h.div_ceil(u128::from(lines)), 8),
    };
    let chunks = chunks.max(u128::from(p.chunk_count.unwrap_or(0)));
    // The decoder decompresses a whole tile at once, however much of it lies outside
    // the data window: a tile larger than the image claims its own area (found by the
    // fuzzer: 8323136x64 tiles on a 4x3 image made it allocate 862 MB).
    let decoded = match p.tiles.map(|t| t.size) {
        Some((tx, ty)) => {
            let (tx, ty) = (u128::from(tx), u128::from(ty));
            let tile: u128 = p
                .channels
                .iter()
                .map(|&(b, xs, ys)| {
                    tx.div_ceil(u128::from(xs)) * ty.div_ceil(u128::from(ys)) * u128::from(b)
                })
                .sum();
            samples.max(tile)
        }
        None => samples,
    };
    // Offset-table entry and chunk header per chunk, and the data at best compressed.
    let least_bytes = chunks * (8 + chunk_header) + samples / u128::from(max_ratio(compression));
    Ok(Claim {
        width,
        height,
        samples,
        decoded,
        least_bytes,
    })
}

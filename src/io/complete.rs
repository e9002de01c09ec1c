//! Whether a file is a complete image, from its header and its length alone: what
//! `illum batch --skip-existing` asks of an output before it counts a frame as done.
//!
//! A PNG must be 8-bit RGB (what illum writes) of the expected size in its IHDR chunk
//! and end with the IEND chunk. An EXR must be one part (scan lines, or tiles of one
//! level as illum writes) with float R, G and B channels, its data window of the
//! expected size, and an offset table whose every entry lies inside the file, the last
//! chunk ending within the file's length.
//! Nothing else is decoded, so checking a 4K frame costs a few reads. A file that
//! cannot be read, a folder, or anything else is not complete.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

use super::ImageFormat;

/// The most header bytes read before an EXR counts as not one of illum's images.
const HEADER_CAP: u64 = 1 << 20;

/// Whether `path` holds a complete image in `format`, `size` pixels wide and high when
/// a size is given.
pub fn is_complete(path: &Path, format: ImageFormat, size: Option<(u32, u32)>) -> bool {
    let Ok(mut file) = File::open(path) else {
        return false;
    };
    let Ok(meta) = file.metadata() else {
        return false;
    };
    if !meta.is_file() {
        return false;
    }
    let found = match format {
        ImageFormat::Png => png_size(&mut file, meta.len()),
        ImageFormat::Exr => exr_output_size(&mut file, meta.len()),
    };
    match (found, size) {
        (Some(found), Some(expected)) => found == expected,
        (Some(_), None) => true,
        (None, _) => false,
    }
}

/// The size of the EXR at `path` from its header (the first part's data window), or
/// `None` when it is not an EXR that says.
pub fn exr_size(path: &Path) -> Option<(u32, u32)> {
    let file = File::open(path).ok()?;
    let mut r = std::io::BufReader::new(file.take(HEADER_CAP));
    read_header(&mut r).map(|(_, header)| header.size)
}

/// A complete PNG's size: 8-bit RGB, IEND at the end.
fn png_size(file: &mut File, len: u64) -> Option<(u32, u32)> {
    const SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];
    const IEND: [u8; 12] = [0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xae, 0x42, 0x60, 0x82];
    let mut head = [0u8; 8 + 8 + 13];
    file.read_exact(&mut head).ok()?;
    let be = |k: usize| u32::from_be_bytes([head[k], head[k + 1], head[k + 2], head[k + 3]]);
    let is_rgb8 = head[..8] == SIGNATURE
        && be(8) == 13
        && &head[12..16] == b"IHDR"
        && head[24] == 8
        && head[25] == 2;
    if !is_rgb8 || len < (head.len() + IEND.len()) as u64 {
        return None;
    }
    let mut tail = [0u8; 12];
    file.seek(SeekFrom::End(-12)).ok()?;
    file.read_exact(&mut tail).ok()?;
    (tail == IEND).then_some((be(16), be(20)))
}

struct Header {
    size: (u32, u32),
    /// Scan lines per chunk, by the compression.
    lines_per_chunk: Option<u32>,
    /// A tiled file's tile size, when it has one level.
    tiles: Option<(u32, u32)>,
    chunk_count: Option<u64>,
    rgb_float: bool,
}

impl Header {
    /// The number of chunks in the offset table, and each chunk's header size.
    fn chunks(&self, tiled: bool) -> Option<(u64, u64)> {
        let (w, h) = (u64::from(self.size.0), u64::from(self.size.1));
        let counted = if tiled {
            let (tw, th) = self.tiles?;
            (w.div_ceil(u64::from(tw)) * h.div_ceil(u64::from(th)), 20)
        } else {
            (h.div_ceil(u64::from(self.lines_per_chunk?)), 8)
        };
        match self.chunk_count {
            Some(n) if n != counted.0 => None,
            _ => Some(counted),
        }
    }
}

const TILED: u32 = 0x200;
const LONG_NAMES: u32 = 0x400;
const DEEP: u32 = 0x800;
const MULTIPART: u32 = 0x1000;

/// A complete EXR output's size: one part, float RGB, every chunk inside.
fn exr_output_size(file: &mut File, len: u64) -> Option<(u32, u32)> {
    let mut r = std::io::BufReader::new(&mut *file);
    let (version, header) = read_header(&mut (&mut r).take(HEADER_CAP))?;
    if version & (DEEP | MULTIPART) != 0 || !header.rgb_float {
        return None;
    }
    let (chunks, chunk_header) = header.chunks(version & TILED != 0)?;
    let table_start = r.stream_position().ok()?;
    let table_end = table_start.checked_add(chunks.checked_mul(8)?)?;
    if table_end > len {
        return None;
    }
    let mut last = 0u64;
    let mut entry = [0u8; 8];
    for _ in 0..chunks {
        r.read_exact(&mut entry).ok()?;
        let offset = u64::from_le_bytes(entry);
        // A writer stopped before it filled the table in leaves zeros there.
        if offset < table_end || offset >= len {
            return None;
        }
        last = last.max(offset);
    }
    drop(r);
    file.seek(SeekFrom::Start(last)).ok()?;
    let mut chunk = [0u8; 20];
    let chunk = &mut chunk[..chunk_header as usize];
    file.read_exact(chunk).ok()?;
    let k = chunk.len() - 4;
    let size = i32::from_le_bytes([chunk[k], chunk[k + 1], chunk[k + 2], chunk[k + 3]]);
    let end = last
        .checked_add(chunk_header)?
        .checked_add(u64::try_from(size).ok()?)?;
    (end <= len).then_some(header.size)
}

/// The version field and the first header of an EXR.
fn read_header(r: &mut impl Read) -> Option<(u32, Header)> {
    let mut magic = [0u8; 8];
    r.read_exact(&mut magic).ok()?;
    if magic[..4] != [0x76, 0x2f, 0x31, 0x01] {
        return None;
    }
    let version = u32::from_le_bytes([magic[4], magic[5], magic[6], magic[7]]);
    if version & 0xff != 2 {
        return None;
    }
    let name_cap = if version & LONG_NAMES != 0 { 255 } else { 31 };
    let (mut size, mut lines_per_chunk, mut rgb_float) = (None, None, false);
    let (mut tiles, mut chunk_count) = (None, None);
    loop {
        let name = read_name(r, name_cap)?;
        if name.is_empty() {
            break;
        }
        let kind = read_name(r, name_cap)?;
        let mut n = [0u8; 4];
        r.read_exact(&mut n).ok()?;
        let n = u64::try_from(i32::from_le_bytes(n)).ok()?;
        let mut value = Vec::new();
        r.take(n).read_to_end(&mut value).ok()?;
        if value.len() as u64 != n {
            return None;
        }
        match (name.as_slice(), kind.as_slice()) {
            (b"dataWindow", b"box2i") => size = data_window(&value),
            (b"compression", b"compression") => {
                lines_per_chunk = value.first().and_then(|&c| lines_for(c));
            }
            (b"channels", b"chlist") => rgb_float = is_rgb_float(&value),
            (b"tiles", b"tiledesc") => tiles = one_level_tiles(&value),
            (b"chunkCount", b"int") => {
                chunk_count = value
                    .get(..4)
                    .and_then(|b| u64::try_from(i32::from_le_bytes(b.try_into().ok()?)).ok());
            }
            _ => {}
        }
    }
    let header = Header {
        size: size?,
        lines_per_chunk,
        tiles,
        chunk_count,
        rgb_float,
    };
    Some((version, header))
}

fn read_name(r: &mut impl Read, cap: usize) -> Option<Vec<u8>> {
    let mut name = Vec::new();
    let mut b = [0u8; 1];
    loop {
        r.read_exact(&mut b).ok()?;
        if b[0] == 0 {
            return Some(name);
        }
        if name.len() == cap {
            return None;
        }
        name.push(b[0]);
    }
}

fn data_window(v: &[u8]) -> Option<(u32, u32)> {
    if v.len() != 16 {
        return None;
    }
    let i = |k: usize| i64::from(i32::from_le_bytes([v[k], v[k + 1], v[k + 2], v[k + 3]]));
    let (w, h) = (i(8) - i(0) + 1, i(12) - i(4) + 1);
    Some((u32::try_from(w).ok()?, u32::try_from(h).ok()?))
}

/// The tile size of a one-level tile description (no mip or rip maps).
fn one_level_tiles(v: &[u8]) -> Option<(u32, u32)> {
    if v.len() != 9 || v[8] & 0x0f != 0 {
        return None;
    }
    let u = |k: usize| u32::from_le_bytes([v[k], v[k + 1], v[k + 2], v[k + 3]]);
    let (w, h) = (u(0), u(4));
    (w > 0 && h > 0).then_some((w, h))
}

/// Scan lines per chunk of OpenEXR's compression codes.
fn lines_for(compression: u8) -> Option<u32> {
    match compression {
        0..=2 => Some(1),
        3 | 5 => Some(16),
        4 | 6..=8 => Some(32),
        9 => Some(256),
        _ => None,
    }
}

/// Whether a channel list is exactly B, G, R, each 32-bit float and full resolution.
fn is_rgb_float(mut v: &[u8]) -> bool {
    let mut names = Vec::new();
    while let Some(end) = v.iter().position(|&b| b == 0) {
        if end == 0 {
            break;
        }
        let Some(rest) = v.get(end + 1..end + 17) else {
            return false;
        };
        let i = |k: usize| i32::from_le_bytes([rest[k], rest[k + 1], rest[k + 2], rest[k + 3]]);
        if i(0) != 2 || i(8) != 1 || i(12) != 1 {
            return false;
        }
        names.push(&v[..end]);
        v = &v[end + 17..];
    }
    names == [b"B".as_slice(), b"G", b"R"]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("illum-complete-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn image(w: u32, h: u32) -> crate::Image {
        crate::Image {
            width: w,
            height: h,
            pixels: vec![[0.25, 0.5, 1.0]; (w * h) as usize],
        }
    }

    /// Every cut of a written image is incomplete; the whole one is complete, and
    /// only at its own size.
    fn check_cuts(path: &Path, format: ImageFormat) {
        let bytes = std::fs::read(path).unwrap();
        assert!(is_complete(path, format, Some((37, 41))));
        assert!(is_complete(path, format, None));
        assert!(!is_complete(path, format, Some((41, 37))));
        let cut = path.with_extension("cut");
        for len in (0..bytes.len()).step_by(7).chain([bytes.len() - 1]) {
            std::fs::write(&cut, &bytes[..len]).unwrap();
            assert!(!is_complete(&cut, format, None), "{format:?} cut at {len}");
        }
    }

    #[test]
    fn whole_images_are_complete_and_cut_ones_are_not() {
        let d = dir("cuts");
        let png = d.join("o.png");
        super::super::write_image(&png, &image(37, 41)).unwrap();
        check_cuts(&png, ImageFormat::Png);
        let exr = d.join("o.exr");
        super::super::write_image(&exr, &image(37, 41)).unwrap();
        check_cuts(&exr, ImageFormat::Exr);
        assert_eq!(exr_size(&exr), Some((37, 41)));
        // Scan lines, as other writers make them, in chunks of 16 lines (ZIP).
        use exr::prelude::*;
        let scan = d.join("scan.exr");
        let encoding = Encoding {
            compression: Compression::ZIP16,
            blocks: Blocks::ScanLines,
            line_order: LineOrder::Increasing,
        };
        let channels = SpecificChannels::rgb(|_: Vec2<usize>| (0.5f32, 0.25f32, 1.0f32));
        Image::from_encoded_channels((37, 41), encoding, channels)
            .write()
            .to_file(&scan)
            .unwrap();
        check_cuts(&scan, ImageFormat::Exr);
        assert!(!is_complete(&d, ImageFormat::Exr, None), "a folder");
        assert!(
            !is_complete(&png, ImageFormat::Exr, None),
            "a PNG is no EXR"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }
}

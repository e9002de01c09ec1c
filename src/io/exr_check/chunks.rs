//! The offset table and the chunk headers it points at, checked before any chunk is
//! decoded.
//!
//! The decoder places a chunk where the chunk's own header says (its scanline y, or
//! its tile and level), and reads whatever bytes each offset-table entry points at.
//! So a table whose entries all point at the first chunk, or chunks that all claim
//! y = 0, decoded "fine": one band of rows written many times, every other row left
//! as background. OpenEXR's own reader refuses both (it checks each chunk's
//! coordinates against the entry that led to it); so does this check, before
//! anything is allocated for the pixels:
//! - the table has one entry per chunk of every level, each pointing past the table
//!   and inside the file, at a chunk whose data ends inside the file;
//! - no two entries point at the same chunk, and no two chunks overlap;
//! - each chunk's header names the coordinates its entry stands for;
//! - where the header promises an order (`lineOrder` INCREASING_Y or DECREASING_Y),
//!   the chunks lie in it.

use std::fs::File;
use std::os::unix::fs::FileExt;

use super::Part;

/// OpenEXR's `lineOrder` values.
const INCREASING_Y: u8 = 0;
const DECREASING_Y: u8 = 1;

/// What one offset-table entry stands for: the first scanline of a chunk of lines, or
/// a tile's (x, y) index and its level's (x, y) index.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Coordinates {
    Line(i32),
    Tile([i32; 4]),
}

impl std::fmt::Display for Coordinates {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Coordinates::Line(y) => write!(f, "y = {y}"),
            Coordinates::Tile([x, y, lx, ly]) => {
                write!(f, "tile ({x}, {y}) of level ({lx}, {ly})")
            }
        }
    }
}

/// The tile layout of a tiled part: tile size, level mode (0 one level, 1 mipmap,
/// 2 ripmap) and rounding mode (0 down, 1 up), as `tiledesc` stores them.
#[derive(Clone, Copy, Default)]
pub(super) struct TileLayout {
    pub size: (u32, u32),
    pub level_mode: u8,
    pub rounding: u8,
}

/// `⌊log₂ x⌋` or `⌈log₂ x⌉` for x ≥ 1, as OpenEXR counts levels.
fn log2(x: u64, round_up: bool) -> u32 {
    let floor = 63 - x.max(1).leading_zeros();
    if round_up && !x.is_power_of_two() {
        floor + 1
    } else {
        floor
    }
}

/// A level's size along one axis (OpenEXR's `levelSize`).
fn level_size(size: u64, level: u32, round_up: bool) -> u64 {
    let scaled = if round_up {
        size.div_ceil(1 << level)
    } else {
        size >> level
    };
    scaled.max(1)
}

/// Every offset-table entry's coordinates, in the table's order: scanline chunks top
/// to bottom; tiles level by level (a ripmap's x levels inside its y levels), each
/// level's tiles row by row.
fn expected(p: &Part, width: u64, height: u64, y0: i32) -> Result<Vec<Coordinates>, String> {
    let Some(t) = p.tiles else {
        let lines = p
            .compression
            .and_then(super::lines_per_chunk)
            .ok_or("unknown compression")?;
        return Ok((0..height.div_ceil(lines))
            .map(|k| Coordinates::Line((i64::from(y0) + (k * lines) as i64) as i32))
            .collect());
    };
    let (tx, ty) = (u64::from(t.size.0), u64::from(t.size.1));
    let round_up = match t.rounding {
        0 => false,
        1 => true,
        r => return Err(format!("unknown tile rounding mode {r}")),
    };
    let levels: Vec<(u32, u32)> = match t.level_mode {
        0 => vec![(0, 0)],
        1 => (0..=log2(width.max(height), round_up))
            .map(|l| (l, l))
            .collect(),
        2 => (0..=log2(height, round_up))
            .flat_map(|ly| (0..=log2(width, round_up)).map(move |lx| (lx, ly)))
            .collect(),
        m => return Err(format!("unknown tile level mode {m}")),
    };
    let mut out = Vec::new();
    for (lx, ly) in levels {
        let columns = level_size(width, lx, round_up).div_ceil(tx);
        let rows = level_size(height, ly, round_up).div_ceil(ty);
        for y in 0..rows {
            for x in 0..columns {
                out.push(Coordinates::Tile([
                    x as i32, y as i32, lx as i32, ly as i32,
                ]));
            }
        }
    }
    Ok(out)
}

fn i32_at(b: &[u8], at: usize) -> i32 {
    super::i32_at(b, at)
}

/// One chunk as its entry and header describe it.
struct Chunk {
    entry: usize,
    start: u64,
    end: u64,
}

/// Checks the offset table that starts at byte `table_at` of `file` (`len` bytes)
/// against the part `p` describes.
pub(super) fn check(file: &File, len: u64, table_at: u64, p: &Part) -> Result<(), String> {
    let [x0, y0, x1, y1] = p.window.ok_or("no dataWindow attribute")?;
    let width = (i64::from(x1) - i64::from(x0) + 1) as u64;
    let height = (i64::from(y1) - i64::from(y0) + 1) as u64;
    let expected = expected(p, width, height, y0)?;
    let n = expected.len() as u64;
    if let Some(claimed) = p.chunk_count {
        if u64::from(claimed) != n {
            return Err(format!(
                "chunkCount says {claimed} chunks; the data window and tiles need {n}"
            ));
        }
    }
    let table_end = n
        .checked_mul(8)
        .and_then(|b| b.checked_add(table_at))
        .filter(|&end| end <= len)
        .ok_or_else(|| {
            format!("the offset table of {n} entries does not fit in the file ({len} bytes)")
        })?;
    let mut table = vec![0u8; (table_end - table_at) as usize];
    file.read_exact_at(&mut table, table_at)
        .map_err(|e| format!("reading the offset table: {e}"))?;
    let offsets: Vec<u64> = table
        .chunks_exact(8)
        .map(|b| u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
        .collect();
    drop(table);
    let header_len: u64 = if p.tiles.is_some() { 20 } else { 8 };
    for (entry, &offset) in offsets.iter().enumerate() {
        if offset < table_end || offset.saturating_add(header_len) > len {
            return Err(format!(
                "offset-table entry {entry} points at byte {offset}, outside the chunks \
                 (bytes {table_end}..{len})"
            ));
        }
    }
    same_chunk(&offsets)?;
    let mut chunks = Vec::with_capacity(offsets.len());
    let mut header = [0u8; 20];
    for (entry, (&start, &want)) in offsets.iter().zip(&expected).enumerate() {
        let header = &mut header[..header_len as usize];
        file.read_exact_at(header, start)
            .map_err(|e| format!("reading chunk {entry}'s header: {e}"))?;
        let found = match want {
            Coordinates::Line(_) => Coordinates::Line(i32_at(header, 0)),
            Coordinates::Tile(_) => Coordinates::Tile([0, 4, 8, 12].map(|at| i32_at(header, at))),
        };
        if found != want {
            return Err(format!(
                "offset-table entry {entry} should point at the chunk of {want}; the chunk \
                 at byte {start} says {found}"
            ));
        }
        let size = i32_at(header, header_len as usize - 4);
        let end = u64::try_from(size)
            .ok()
            .map(|s| start + header_len + s)
            .filter(|&end| end <= len)
            .ok_or_else(|| {
                format!(
                    "chunk {entry} ({want}) at byte {start} claims {size} bytes of data; \
                     the file has {} after its header",
                    len - start - header_len
                )
            })?;
        chunks.push(Chunk { entry, start, end });
    }
    in_order(p, &chunks)?;
    chunks.sort_unstable_by_key(|c| c.start);
    for pair in chunks.windows(2) {
        if pair[0].end > pair[1].start {
            return Err(format!(
                "chunks {} and {} overlap (bytes {}..{} and {}..)",
                pair[0].entry, pair[1].entry, pair[0].start, pair[0].end, pair[1].start
            ));
        }
    }
    Ok(())
}

/// Two entries that point at one chunk.
fn same_chunk(offsets: &[u64]) -> Result<(), String> {
    let mut sorted: Vec<(u64, usize)> = offsets.iter().copied().zip(0..).collect();
    sorted.sort_unstable();
    match sorted.windows(2).find(|w| w[0].0 == w[1].0) {
        Some(w) => Err(format!(
            "offset-table entries {} and {} both point at the chunk at byte {}",
            w[0].1.min(w[1].1),
            w[0].1.max(w[1].1),
            w[0].0
        )),
        None => Ok(()),
    }
}

/// The order the header promises: scanline chunks top to bottom (INCREASING_Y) or
/// bottom to top (DECREASING_Y); tiles of INCREASING_Y in the table's order. Tiles of
/// DECREASING_Y are not held to one: OpenEXR writes each level's rows bottom to top,
/// the exr crate the whole table backwards, and readers need neither.
fn in_order(p: &Part, chunks: &[Chunk]) -> Result<(), String> {
    let decreasing = match (p.line_order, p.tiles.is_some()) {
        (Some(INCREASING_Y), _) => false,
        (Some(DECREASING_Y), false) => true,
        _ => return Ok(()),
    };
    for pair in chunks.windows(2) {
        let ordered = if decreasing {
            pair[1].start < pair[0].start
        } else {
            pair[0].start < pair[1].start
        };
        if !ordered {
            let order = if decreasing {
                "DECREASING_Y"
            } else {
                "INCREASING_Y"
            };
            return Err(format!(
                "line order {order}, but chunk {} lies at byte {} and chunk {} at byte {}",
                pair[0].entry, pair[0].start, pair[1].entry, pair[1].start
            ));
        }
    }
    Ok(())
}

//! Where the decoder's lines go: straight into the G-buffer's per-pixel vectors, with
//! every chunk of the data window accounted for.

use exr::meta::attribute::ChannelList;
use exr::prelude::*;

/// Where each channel's samples go: component `c` of RGB destination `k`, or the
/// scalar (shininess) destination; channels illum does not read go nowhere.
pub(super) struct Targets {
    of_channel: Vec<Option<Target>>,
    pub rgb: Vec<Vec<[f32; 3]>>,
    pub scalar: Option<Vec<f32>>,
    coverage: Coverage,
    /// Decompressed bytes so far, and the most the read may decompress.
    decompressed: u64,
    budget: u64,
}

#[derive(Clone, Copy)]
enum Target {
    Rgb { slot: usize, component: usize },
    Scalar,
}

/// Which chunks of the data window's level 0 the decoder has handed over: a chunk
/// never handed over would leave its pixels as zeros (background), a chunk handed
/// over twice would mean another is missing.
pub(super) struct Coverage {
    /// Pixels per chunk (the tile size, or the width by the scanlines per chunk).
    block: (usize, usize),
    columns: usize,
    size: (usize, usize),
    seen: Vec<bool>,
}

impl Coverage {
    pub fn new(size: (usize, usize), block: (usize, usize)) -> Coverage {
        let block = (block.0.max(1), block.1.max(1));
        let columns = size.0.div_ceil(block.0);
        let rows = size.1.div_ceil(block.1);
        Coverage {
            block,
            columns,
            size,
            seen: vec![false; columns * rows],
        }
    }

    fn mark(&mut self, at: Vec2<usize>, size: Vec2<usize>) -> exr::error::UnitResult {
        let (x, y) = (at.x(), at.y());
        let (bx, by) = self.block;
        let whole = |start: usize, step: usize, side: usize, n: usize| {
            start.is_multiple_of(step) && start < side && n == step.min(side - start)
        };
        if !whole(x, bx, self.size.0, size.x()) || !whole(y, by, self.size.1, size.y()) {
            return Err(exr::error::Error::Invalid(
                format!(
                    "a chunk at pixel ({x}, {y}) of {}x{} pixels is not one of the data \
                     window's {bx}x{by} chunks",
                    size.x(),
                    size.y()
                )
                .into(),
            ));
        }
        let k = (y / by) * self.columns + x / bx;
        if std::mem::replace(&mut self.seen[k], true) {
            return Err(exr::error::Error::Invalid(
                format!("the chunk at pixel ({x}, {y}) came twice").into(),
            ));
        }
        Ok(())
    }

    /// The first chunk never handed over, as its rows and columns.
    pub fn first_missing(&self) -> Option<String> {
        let k = self.seen.iter().position(|&s| !s)?;
        let (bx, by) = self.block;
        let (x, y) = ((k % self.columns) * bx, (k / self.columns) * by);
        let rows = (y, (y + by).min(self.size.1) - 1);
        let columns = (x, (x + bx).min(self.size.0) - 1);
        Some(format!(
            "the chunk of rows {}..={} (columns {}..={}) of the data window was never read",
            rows.0, rows.1, columns.0, columns.1
        ))
    }
}

impl Targets {
    pub fn new(channels: usize, coverage: Coverage, budget: u64) -> Targets {
        Targets {
            of_channel: vec![None; channels],
            rgb: Vec::new(),
            scalar: None,
            coverage,
            decompressed: 0,
            budget,
        }
    }

    /// A zeroed RGB destination for channels `c` (x, y, z); returns its slot.
    pub fn rgb(&mut self, c: [usize; 3], pixels: usize) -> usize {
        let slot = self.rgb.len();
        self.rgb.push(touched_zeros(pixels));
        for (component, k) in c.into_iter().enumerate() {
            self.of_channel[k] = Some(Target::Rgb { slot, component });
        }
        slot
    }

    pub fn scalar(&mut self, channel: usize, pixels: usize) {
        self.scalar = Some(touched_zeros(pixels));
        self.of_channel[channel] = Some(Target::Scalar);
    }

    pub fn coverage(&self) -> &Coverage {
        &self.coverage
    }

    /// Writes a decompressed block's lines into their destinations. A block that is
    /// not one of the data window's chunks, or comes twice, or a line outside the
    /// data window, or of another length than its channel's samples say, is an
    /// error, never an out-of-bounds write; so are decompressed bytes beyond the
    /// budget, counted as they come (the header's claim was checked before, but the
    /// decompressor's output is what takes the memory).
    pub fn insert(
        &mut self,
        channels: &ChannelList,
        types: &[SampleType],
        block: &exr::block::UncompressedBlock,
        width: usize,
        height: usize,
    ) -> exr::error::UnitResult {
        self.decompressed = self.decompressed.saturating_add(block.data.len() as u64);
        if self.decompressed > self.budget {
            return Err(exr::error::Error::Invalid(
                format!(
                    "the chunks decompress to more than the budget of {} bytes",
                    self.budget
                )
                .into(),
            ));
        }
        self.coverage
            .mark(block.index.pixel_position, block.index.pixel_size)?;
        for line in block.lines(channels) {
            let at = line.location;
            let Some(target) = self.of_channel.get(at.channel).copied().flatten() else {
                continue;
            };
            let (x, y, n) = (at.position.x(), at.position.y(), at.sample_count);
            if y >= height || x.checked_add(n).is_none_or(|end| end > width) {
                return Err(exr::error::Error::Invalid(
                    "a block outside the data window".into(),
                ));
            }
            let start = y * width + x;
            let (bytes, ty) = (line.value, types[at.channel]);
            match target {
                Target::Rgb { slot, component } => {
                    let row = &mut self.rgb[slot][start..start + n];
                    decode(bytes, ty, row.iter_mut().map(|p| &mut p[component]))?;
                }
                Target::Scalar => {
                    if let Some(s) = self.scalar.as_mut() {
                        decode(bytes, ty, s[start..start + n].iter_mut())?;
                    }
                }
            }
        }
        Ok(())
    }
}

/// `n` zeros, written in order now. A zeroed allocation (`vec![0; n]`) is mapped
/// lazily, so the first write to each page would come in the file's block order
/// (64×64 tiles scatter it across the image), and the kernel would hand out the
/// physical pages in that scattered order; the backends, which stream through the
/// G-buffer in pixel order, were measurably slower on such pages (BENCHMARKS.md,
/// *The whole command*).
fn touched_zeros<T: Copy + Default>(n: usize) -> Vec<T> {
    let mut v = Vec::with_capacity(n);
    // Opaque, so that the compiler cannot turn the fill back into a zeroed allocation.
    v.resize(n, std::hint::black_box(T::default()));
    v
}

/// Writes a line's samples (native-endian, as the decompressor leaves them) into
/// `into`, which holds one place per sample.
fn decode<'a>(
    bytes: &[u8],
    ty: SampleType,
    into: impl ExactSizeIterator<Item = &'a mut f32>,
) -> exr::error::UnitResult {
    let n = into.len();
    match ty {
        SampleType::F32 if bytes.len() == 4 * n => {
            for (to, b) in into.zip(bytes.chunks_exact(4)) {
                *to = f32::from_ne_bytes([b[0], b[1], b[2], b[3]]);
            }
        }
        SampleType::F16 if bytes.len() == 2 * n => {
            for (to, b) in into.zip(bytes.chunks_exact(2)) {
                *to = f16::from_bits(u16::from_ne_bytes([b[0], b[1]])).to_f32();
            }
        }
        _ => {
            return Err(exr::error::Error::Invalid(
                "a line of the wrong length".into(),
            ))
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chunk_never_handed_over_is_named_and_one_handed_over_twice_is_refused() {
        // A 10x40 window of 16-line chunks: rows 0..16, 16..32, 32..40.
        let mut c = Coverage::new((10, 40), (10, 16));
        c.mark(Vec2(0, 0), Vec2(10, 16)).unwrap();
        c.mark(Vec2(0, 32), Vec2(10, 8)).unwrap();
        let missing = c.first_missing().expect("rows 16..32 are missing");
        assert!(missing.contains("rows 16..=31"), "{missing}");
        assert!(c.mark(Vec2(0, 0), Vec2(10, 16)).is_err(), "twice");
        assert!(c.mark(Vec2(0, 8), Vec2(10, 16)).is_err(), "not a chunk");
        assert!(c.mark(Vec2(0, 16), Vec2(10, 8)).is_err(), "cut short");
        c.mark(Vec2(0, 16), Vec2(10, 16)).unwrap();
        assert_eq!(c.first_missing(), None);
    }

    /// The decompressed bytes are counted as the blocks come, whatever the header
    /// claimed: the block past the budget is refused before it is written anywhere.
    #[test]
    fn decompressed_bytes_past_the_budget_are_refused() {
        let one = ChannelDescription::named("Normal.X", SampleType::F32);
        let channels = ChannelList::new(std::iter::once(one).collect());
        // A 4x4 window of one-line chunks; 16 bytes a line; a budget of three lines.
        let mut t = Targets::new(1, Coverage::new((4, 4), (4, 1)), 48);
        t.scalar(0, 16);
        let line = |y: usize| exr::block::UncompressedBlock {
            index: exr::block::BlockIndex {
                layer: 0,
                pixel_position: Vec2(0, y),
                pixel_size: Vec2(4, 1),
                level: Vec2(0, 0),
            },
            data: 1f32.to_ne_bytes().repeat(4),
        };
        for y in 0..3 {
            t.insert(&channels, &[SampleType::F32], &line(y), 4, 4)
                .unwrap();
        }
        let e = t
            .insert(&channels, &[SampleType::F32], &line(3), 4, 4)
            .unwrap_err();
        assert!(e.to_string().contains("budget of 48 bytes"), "{e}");
        assert_eq!(t.scalar.as_ref().unwrap()[12..], [0.0; 4]);
    }
}

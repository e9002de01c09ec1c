//! Reading inputs. G-buffers: corrupt chunk tables and channel lists refused as
//! OpenEXR's own reader refuses them; every compression, tiling, level mode, line
//! order and shifted data window still read as the exr crate reads them; passes the
//! scene needs decided from the header; UTF-8 layer and channel names. Scenes: a
//! million lights shaded in memory proportional to their decoded size.

use super::*;
use exr::math::RoundingMode;
use exr::meta::attribute::LevelMode;
use exr::prelude::*;

/// A pass's three channel values at pixel `i`: distinct per channel and pixel, and
/// exact in half floats (multiples of 1/64 below 16), so that a lossless
/// compression gives them back bit for bit.
fn value(channel: usize, i: usize) -> f32 {
    ((i * 7 + channel * 13) % 1000) as f32 / 64.0 - 7.0
}

const PASSES: [(&str, [&str; 3]); 3] = [
    ("Normal", ["X", "Y", "Z"]),
    ("Position", ["X", "Y", "Z"]),
    ("DiffCol", ["R", "G", "B"]),
];

/// The nine channel names of a G-buffer under `prefix` (`"ViewLayer."` or empty).
fn names(prefix: &str) -> Vec<String> {
    PASSES
        .iter()
        .flat_map(|(pass, comps)| comps.iter().map(move |c| format!("{prefix}{pass}.{c}")))
        .collect()
}

fn samples(values: Vec<f32>, half: bool) -> FlatSamples {
    if half {
        FlatSamples::F16(values.into_iter().map(f16::from_f32).collect())
    } else {
        FlatSamples::F32(values)
    }
}

/// How a test file is laid out.
#[derive(Clone, Copy, Debug)]
struct Layout {
    compression: Compression,
    /// None: scanlines; else the tile size and the level mode.
    tiles: Option<((usize, usize), LevelMode, RoundingMode)>,
    line_order: LineOrder,
    half: bool,
    origin: (i32, i32),
}

impl Layout {
    fn scanlines(compression: Compression) -> Layout {
        Layout {
            compression,
            tiles: None,
            line_order: LineOrder::Increasing,
            half: false,
            origin: (0, 0),
        }
    }
}

/// Channel `k`'s samples at every level of `layout`: level 0 holds [`value`]; the
/// smaller levels hold 99, which a reader that took them for level 0 would show.
fn levels(k: usize, size: (usize, usize), layout: &Layout) -> Levels<FlatSamples> {
    let level0 = || {
        samples(
            (0..size.0 * size.1).map(|i| value(k, i)).collect(),
            layout.half,
        )
    };
    let small = |(w, h): (usize, usize)| samples(vec![99.0; w * h], layout.half);
    match layout.tiles {
        Some((_, LevelMode::MipMap, round)) => {
            let maps = exr::meta::mip_map_levels(round, Vec2(size.0, size.1))
                .map(|(l, s)| if l == 0 { level0() } else { small((s.0, s.1)) })
                .collect();
            Levels::Mip {
                rounding_mode: round,
                level_data: maps,
            }
        }
        Some((_, LevelMode::RipMap, round)) => {
            let map_data = exr::meta::rip_map_levels(round, Vec2(size.0, size.1))
                .map(|(l, s)| {
                    if l == Vec2(0, 0) {
                        level0()
                    } else {
                        small((s.0, s.1))
                    }
                })
                .collect();
            let count = |side| exr::meta::compute_level_count(round, side);
            Levels::Rip {
                rounding_mode: round,
                level_data: RipMaps {
                    map_data,
                    level_count: Vec2(count(size.0), count(size.1)),
                },
            }
        }
        _ => Levels::Singular(level0()),
    }
}

/// Writes a `size` G-buffer of `names` (Normal, Position, DiffCol) laid out as
/// `layout`.
fn write_layout(path: &Path, names: &[String], size: (usize, usize), layout: &Layout) {
    let list: SmallVec<[AnyChannel<Levels<FlatSamples>>; 4]> = names
        .iter()
        .enumerate()
        .map(|(k, n)| {
            AnyChannel::new(
                Text::from_slice_unchecked(n.as_bytes()),
                levels(k, size, layout),
            )
        })
        .collect();
    let blocks = match layout.tiles {
        None => Blocks::ScanLines,
        Some((t, _, _)) => Blocks::Tiles(Vec2(t.0, t.1)),
    };
    let attributes = LayerAttributes {
        layer_position: Vec2(layout.origin.0, layout.origin.1),
        ..LayerAttributes::default()
    };
    let encoding = Encoding {
        compression: layout.compression,
        blocks,
        line_order: layout.line_order,
    };
    let layer = Layer::new(size, attributes, encoding, AnyChannels::sort(list));
    Image::from_layer(layer)
        .write()
        .to_file(path)
        .unwrap_or_else(|e| panic!("writing {layout:?}: {e}"));
}

/// Channel `name` of `path`'s level 0 as the exr crate's own reader decodes it.
fn exr_crate_samples(path: &Path) -> std::collections::HashMap<String, Vec<f32>> {
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .unwrap();
    image
        .layer_data
        .channel_data
        .list
        .iter()
        .map(|c| {
            let v: Vec<f32> = c.sample_data.values_as_f32().collect();
            (String::from_utf8_lossy(c.name.bytes()).into_owned(), v)
        })
        .collect()
}

#[test]
fn every_compression_tiling_level_mode_line_order_and_window_reads_as_the_exr_crate_does() {
    let dir = tempdir("layouts");
    let size = (37, 29);
    let lossless = [
        Compression::Uncompressed,
        Compression::RLE,
        Compression::ZIP1,
        Compression::ZIP16,
        Compression::PIZ,
    ];
    let lossy = [Compression::PXR24, Compression::B44, Compression::B44A];
    let tilings = [
        None,
        Some(((16, 12), LevelMode::Singular, RoundingMode::Down)),
        Some(((64, 64), LevelMode::Singular, RoundingMode::Down)),
        Some(((8, 8), LevelMode::MipMap, RoundingMode::Down)),
        Some(((8, 4), LevelMode::MipMap, RoundingMode::Up)),
        Some(((16, 8), LevelMode::RipMap, RoundingMode::Down)),
        Some(((8, 8), LevelMode::RipMap, RoundingMode::Up)),
    ];
    let names = names("");
    let mut count = 0;
    for compression in lossless.into_iter().chain(lossy) {
        for tiles in tilings {
            for line_order in [
                LineOrder::Increasing,
                LineOrder::Decreasing,
                LineOrder::Unspecified,
            ] {
                // The exr crate writes no scanline file of unspecified order.
                if tiles.is_none() && line_order == LineOrder::Unspecified {
                    continue;
                }
                for (half, origin) in [(false, (0, 0)), (true, (-3, 5)), (false, (1000, -77))] {
                    let layout = Layout {
                        compression,
                        tiles,
                        line_order,
                        half,
                        origin,
                    };
                    let path = dir.join(format!("layout-{count}.exr"));
                    write_layout(&path, &names, size, &layout);
                    let g = io::exr::read_gbuffer(&path, None)
                        .unwrap_or_else(|e| panic!("{layout:?}: {e}"));
                    assert_eq!((g.width(), g.height()), (37, 29), "{layout:?}");
                    let theirs = exr_crate_samples(&path);
                    let ours = [
                        g.normals(),
                        g.positions().expect("positions"),
                        g.albedo().expect("albedo"),
                    ];
                    for (k, name) in names.iter().enumerate() {
                        let got: Vec<f32> = ours[k / 3].iter().map(|p| p[k % 3]).collect();
                        let want = &theirs[name];
                        assert!(
                            got.iter()
                                .zip(want)
                                .all(|(a, b)| a.to_bits() == b.to_bits()),
                            "{layout:?}: {name} differs from the exr crate's reading"
                        );
                        if lossless.contains(&compression) {
                            let source = (0..got.len()).map(|i| value(k, i));
                            assert!(
                                got.iter().copied().eq(source),
                                "{layout:?}: {name} differs from what was written"
                            );
                        }
                    }
                    count += 1;
                }
            }
        }
    }
    assert_eq!(count, 8 * (2 + 6 * 3) * 3);
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---- Corrupt chunk tables ----

/// Where the offset table starts: after the header's attributes and their closing NUL.
fn table_start(b: &[u8]) -> usize {
    let mut at = 8;
    let cstr = |at: &mut usize| {
        let end = b[*at..].iter().position(|&c| c == 0).unwrap();
        let s = &b[*at..*at + end];
        *at += end + 1;
        s.is_empty()
    };
    loop {
        if cstr(&mut at) {
            return at;
        }
        cstr(&mut at);
        let size = u32::from_le_bytes(b[at..at + 4].try_into().unwrap()) as usize;
        at += 4 + size;
    }
}

/// The offset table: its start, and its entries (it ends where the first chunk
/// begins).
fn offsets(b: &[u8]) -> (usize, Vec<u64>) {
    let start = table_start(b);
    let mut entries = Vec::new();
    let mut end = usize::MAX;
    let mut at = start;
    while at < end {
        let o = u64::from_le_bytes(b[at..at + 8].try_into().unwrap());
        end = end.min(o as usize);
        entries.push(o);
        at += 8;
    }
    (start, entries)
}

fn set_u64(b: &mut [u8], at: usize, v: u64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}

fn set_i32(b: &mut [u8], at: usize, v: i32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

/// The file's chunks rewritten in the reverse of their order, the table updated to
/// match: a file whose every entry and chunk agree, stored against its line order.
fn reversed_chunks(b: &[u8]) -> Vec<u8> {
    let (start, table) = offsets(b);
    let first = table.iter().min().copied().unwrap() as usize;
    let chunk = |o: u64| {
        let o = o as usize;
        let size = i32::from_le_bytes(b[o + 4..o + 8].try_into().unwrap()) as usize;
        &b[o..o + 8 + size]
    };
    let mut out = b[..first].to_vec();
    let mut new_offsets = vec![0u64; table.len()];
    for (k, &o) in table.iter().enumerate().rev() {
        new_offsets[k] = out.len() as u64;
        out.extend_from_slice(chunk(o));
    }
    for (k, o) in new_offsets.into_iter().enumerate() {
        set_u64(&mut out, start + 8 * k, o);
    }
    out
}

type Patch = fn(&mut Vec<u8>);

/// The corrupt files: (what, layout, the patch, what the error must say, whether the
/// code before these checks shaded it with exit 0).
fn corrupt_files() -> Vec<(&'static str, Layout, Patch, &'static str)> {
    let zip16 = Layout::scanlines(Compression::ZIP16);
    let tiled = Layout {
        tiles: Some(((16, 16), LevelMode::Singular, RoundingMode::Down)),
        ..Layout::scanlines(Compression::ZIP1)
    };
    let mip = Layout {
        tiles: Some(((16, 16), LevelMode::MipMap, RoundingMode::Down)),
        ..Layout::scanlines(Compression::RLE)
    };
    vec![
        (
            "every offset-table entry pointing at chunk 0",
            zip16,
            |b| {
                let (start, table) = offsets(b);
                for k in 0..table.len() {
                    set_u64(b, start + 8 * k, table[0]);
                }
            },
            "offset-table entries 0 and 1 both point at the chunk",
        ),
        (
            "every chunk claiming y = 0",
            zip16,
            |b| {
                for o in offsets(b).1 {
                    set_i32(b, o as usize, 0);
                }
            },
            "entry 1 should point at the chunk of y = 16; the chunk at byte",
        ),
        (
            "an entry beyond the end of the file",
            zip16,
            |b| {
                let start = offsets(b).0;
                let len = b.len() as u64;
                set_u64(b, start + 8, len + 100);
            },
            "offset-table entry 1 points at byte",
        ),
        (
            "a chunk claiming more bytes than the file has",
            zip16,
            |b| {
                let o = offsets(b).1[1] as usize;
                set_i32(b, o + 4, 1 << 30);
            },
            "claims 1073741824 bytes of data",
        ),
        (
            "chunks stored against their INCREASING_Y line order",
            zip16,
            |b| *b = reversed_chunks(b),
            "line order INCREASING_Y, but chunk 0 lies at byte",
        ),
        (
            "a tile claiming to be its left neighbour",
            tiled,
            |b| {
                let o = offsets(b).1[1] as usize;
                set_i32(b, o, 0);
            },
            "should point at the chunk of tile (1, 0) of level (0, 0)",
        ),
        (
            "a level-0 tile claiming level 1",
            mip,
            |b| {
                let o = offsets(b).1[0] as usize;
                set_i32(b, o + 8, 1);
                set_i32(b, o + 12, 1);
            },
            "says tile (0, 0) of level (1, 1)",
        ),
        (
            "Normal.X twice in the channel list",
            zip16,
            |b| {
                let at = b.windows(9).position(|w| w == b"Normal.W\0").unwrap();
                b[at + 7] = b'X';
            },
            "channel Normal.X appears twice",
        ),
    ]
}

#[test]
fn corrupt_chunk_tables_and_duplicate_channels_are_refused_naming_the_file() {
    let f = inputs("corrupt-chunks");
    let mut names = names("");
    // Sorted before Normal.X, so that the patch keeps the list sorted.
    names.insert(3, "Normal.W".into());
    for (k, (what, layout, patch, needle)) in corrupt_files().into_iter().enumerate() {
        let path = f.dir.join(format!("corrupt-{k}.exr"));
        write_layout(&path, &names, (40, 48), &layout);
        let out = f.dir.join(format!("out-{k}.exr"));
        let shade = |path: &Path| {
            illum()
                .args(["shade", "--backend", "cpu", "--gbuffer"])
                .arg(path)
                .arg("--scene")
                .arg(&f.scene)
                .arg("--out")
                .arg(&out)
                .output()
                .unwrap()
        };
        let o = shade(&path);
        assert!(
            o.status.success(),
            "{what}: the intact file: {}",
            stderr(&o)
        );
        std::fs::remove_file(&out).unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        patch(&mut bytes);
        std::fs::write(&path, &bytes).unwrap();
        let o = shade(&path);
        let err = stderr(&o);
        assert_clean_error(&o, what);
        assert!(err.contains(&format!("corrupt-{k}.exr")), "{what}: {err}");
        assert!(err.contains(needle), "{what}: `{needle}` not in {err}");
        assert!(!out.exists(), "{what}");
        assert!(io::exr::read_gbuffer(&path, None).is_err(), "{what}");
    }
}

// ---- What the scene needs, from the header ----

/// A `side`² ZIP G-buffer of zeros with normals only, built from one chunk of a
/// small file written by the exr crate: some megabytes on disk for gigabytes of
/// samples.
fn zeros_without_albedo(path: &Path, side: usize) {
    let small = path.with_extension("small.exr");
    let lines = 16; // ZIP16's chunk
    let list: SmallVec<[AnyChannel<FlatSamples>; 4]> = ["X", "Y", "Z"]
        .iter()
        .map(|c| {
            AnyChannel::new(
                format!("Normal.{c}").as_str(),
                FlatSamples::F32(vec![0.0; side * lines]),
            )
        })
        .collect();
    let encoding = Encoding {
        compression: Compression::ZIP16,
        blocks: Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    let layer = Layer::new(
        (side, lines),
        LayerAttributes::default(),
        encoding,
        AnyChannels::sort(list),
    );
    Image::from_layer(layer).write().to_file(&small).unwrap();
    let b = std::fs::read(&small).unwrap();
    std::fs::remove_file(&small).unwrap();
    let (start, table) = offsets(&b);
    assert_eq!(table.len(), 1);
    let chunk = &b[table[0] as usize + 4..];
    let mut header = b[..start].to_vec();
    // Both windows: (0, 0)..(side - 1, 15) becomes (0, 0)..(side - 1, side - 1).
    let max = (lines as i32 - 1).to_le_bytes();
    let mut patched = 0;
    for at in 0..header.len() - 16 {
        if header[at..at + 4] == 0i32.to_le_bytes()
            && header[at + 4..at + 8] == 0i32.to_le_bytes()
            && header[at + 8..at + 12] == (side as i32 - 1).to_le_bytes()
            && header[at + 12..at + 16] == max
        {
            set_i32(&mut header, at + 12, side as i32 - 1);
            patched += 1;
        }
    }
    assert_eq!(patched, 2, "the data and display windows");
    let chunks = side / lines;
    let count = b"chunkCount\0int\0\x04\0\0\0";
    let at = header
        .windows(count.len())
        .position(|w| w == count)
        .unwrap()
        + count.len();
    set_i32(&mut header, at, chunks as i32);
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    use std::io::Write;
    out.write_all(&header).unwrap();
    let first = (header.len() + 8 * chunks) as u64;
    let each = (4 + chunk.len()) as u64;
    for k in 0..chunks as u64 {
        out.write_all(&(first + k * each).to_le_bytes()).unwrap();
    }
    for k in 0..chunks {
        out.write_all(&((k * lines) as i32).to_le_bytes()).unwrap();
        out.write_all(chunk).unwrap();
    }
    out.flush().unwrap();
}

/// The issue's file: 16384² zeros (3 GiB of float samples claimed, within the default
/// budget) without the albedo the scene's diffuse term reads. Before the header
/// decided it, the read took 3.3 GB and seconds to fail on the missing albedo.
#[test]
fn a_missing_pass_is_refused_from_the_header_before_anything_is_decoded() {
    let _serial = serial();
    let dir = tempdir("missing-albedo");
    let gbuffer = dir.join("zeros.exr");
    zeros_without_albedo(&gbuffer, 16384);
    let len = std::fs::metadata(&gbuffer).unwrap().len();
    assert!(len < 16 << 20, "{len} bytes");
    let scene = dir.join("diffuse.json");
    std::fs::write(
        &scene,
        r#"{"eye": [0, 0, 5], "material": {"kd": 0.8, "ks": 0},
            "lights": [{"type": "directional", "direction": [0, 0, -1]}]}"#,
    )
    .unwrap();
    let out = dir.join("out.exr");
    let (o, seconds, rss) = measured_shade(&gbuffer, &scene, &out);
    let err = stderr(&o);
    assert_clean_error(&o, "missing albedo");
    assert!(err.contains("zeros.exr"), "{err}");
    assert!(
        err.contains("no albedo (DiffCol.R/G/B or Diffuse Color.R/G/B) channels"),
        "{err}"
    );
    assert!(seconds < 2.0, "{seconds:.2} s");
    assert!(rss < 128 << 20, "{} MiB resident", rss >> 20);
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---- UTF-8 names ----

#[test]
fn utf8_layer_names_select_their_layer_and_read_back_unmangled() {
    let f = inputs("utf8-layer");
    let layer = "Vüé层🌈";
    let path = f.dir.join("utf8.exr");
    let layout = Layout::scanlines(Compression::ZIP1);
    write_layout(&path, &names(&format!("{layer}.")), (8, 8), &layout);
    let out = f.dir.join("out.exr");
    let o = illum()
        .args(["shade", "--backend", "cpu", "--layer", layer, "--gbuffer"])
        .arg(&path)
        .arg("--scene")
        .arg(&f.scene)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let g = io::exr::read_gbuffer(&path, Some(layer)).unwrap();
    assert_eq!(g.normals()[5][1], value(1, 5));
    // Two layers, one of them not valid UTF-8: the error lists both, the first as
    // written, the second with its bad byte escaped.
    let two = f.dir.join("two.exr");
    let mut both = names(&format!("{layer}."));
    let bad = "Z\u{1}.";
    both.extend(names(bad));
    write_layout(&two, &both, (8, 8), &layout);
    let mut bytes = std::fs::read(&two).unwrap();
    for at in 0..bytes.len() - 3 {
        if &bytes[at..at + 3] == b"Z\x01." {
            bytes[at + 1] = 0xff;
        }
    }
    std::fs::write(&two, &bytes).unwrap();
    let e = io::exr::read_gbuffer(&two, None).unwrap_err().to_string();
    assert!(
        e.contains(&format!("several view layers ({layer}, Z\\xff)")),
        "{e}"
    );
    let e = io::exr::read_gbuffer(&two, Some("nope"))
        .unwrap_err()
        .to_string();
    assert!(e.contains(layer) && e.contains("Z\\xff"), "{e}");
    assert!(io::exr::read_gbuffer(&two, Some(layer)).is_ok());
}

// ---- Memory proportional to the scene ----

/// Runs `illum` with `args`: (output, peak RSS in bytes), through the trampoline of
/// `super::measured`.
fn measured_illum(args: &[&std::ffi::OsStr]) -> (std::process::Output, u64) {
    let (o, _, rss) = measured(illum().args(args));
    (o, rss)
}

/// A scene of `n` unranged point lights (none culled by range), in the short form a
/// generator writes.
fn many_lights(path: &Path, n: usize) {
    use std::io::Write;
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    write!(
        out,
        r#"{{"eye": [0, 0, 5], "material": {{"kd": 0.8, "ks": 0.2, "shininess": 8}}, "lights": ["#
    )
    .unwrap();
    let mut x = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (x >> 40) as f64 / (1u64 << 24) as f64
    };
    for k in 0..n {
        let (a, b, c) = (next(), next(), next());
        write!(
            out,
            r#"{}{{"type":"point","position":[{:.3},{:.3},{:.3}],"intensity":1e-6}}"#,
            if k == 0 { "" } else { "," },
            a * 10.0 - 5.0,
            b * 10.0 - 5.0,
            c * 5.0 + 1.0
        )
        .unwrap();
    }
    write!(out, "]}}").unwrap();
    out.flush().unwrap();
}

/// A million unranged lights on a 16×16 G-buffer: on each backend, the memory the
/// shading takes beyond the same run with a thousand lights (the process, the
/// driver, the compiled pipeline, the G-buffer and the image) is at most twice the
/// lights' decoded size. Before, the GPU took 2.3 times: the packed lights on the
/// host (128 MB), and their upload buffer, made twice as large as they (256 MB) and
/// resident on lavapipe.
#[test]
fn a_million_lights_take_at_most_twice_their_decoded_size_on_every_backend() {
    let _serial = serial();
    let f = inputs("many-lights");
    let n = 1_000_000;
    let scene = f.dir.join("million.json");
    many_lights(&scene, n);
    // The same variant (compensated blocks) with a thousand lights.
    let few = f.dir.join("few.json");
    many_lights(&few, 1000);
    let decoded = (n * std::mem::size_of::<illum::scene::Light>()) as u64;
    for backend in ["cpu", "gpu"] {
        let out = f.dir.join(format!("out-{backend}.exr"));
        let run = |scene: &Path| {
            let args: Vec<&std::ffi::OsStr> = vec![
                "shade".as_ref(),
                "--backend".as_ref(),
                backend.as_ref(),
                "--gbuffer".as_ref(),
                f.gbuffer.as_os_str(),
                "--scene".as_ref(),
                scene.as_os_str(),
                "--out".as_ref(),
                out.as_os_str(),
            ];
            let (o, rss) = measured_illum(&args);
            assert!(o.status.success(), "{backend}: {}", stderr(&o));
            rss
        };
        let base = run(&few);
        let peak = run(&scene);
        let ratio = peak.saturating_sub(base) as f64 / decoded as f64;
        eprintln!(
            "{backend}: {} MiB peak, {} MiB with 1000 lights, {} MiB of lights: {ratio:.2}x",
            peak >> 20,
            base >> 20,
            decoded >> 20
        );
        assert!(ratio <= 2.0, "{backend}: {ratio:.2} times the lights' size");
    }
}

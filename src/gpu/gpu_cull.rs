//! Clustered light culling on the GPU, for the record path, whose inputs the host
//! cannot read: three compute passes recorded before the shading
//! (`shaders/cull.wgsl`).
//!
//! 1. **Bounds**: one workgroup per 16×16 tile reads each pixel with the shading's
//!    own loaders (the inputs section `src/shader.rs` writes for the frame's layout:
//!    buffers, images, or positions reconstructed from depth) and reduces the surface
//!    pixels' P − eye to a box, counting them, and marking a tile where some surface
//!    position is not finite. It then cuts the tile's surface pixels into
//!    [`TILE_CLUSTERS`] depth clusters, equal slices of their range of distances from
//!    the eye (2.5D, as Olsson and Assarsson's clustered shading slices a tile's depth
//!    range), reduces each cluster's positions to its own box, and writes each pixel's
//!    cluster number (2 bits) beside the tile's ranges. A tile across a silhouette so
//!    keeps the near surface apart from the far one, and a slope is cut into strips.
//! 2. **Group assignment**: one workgroup per group of [`GROUP_TILES`]×[`GROUP_TILES`]
//!    tiles forms the union of its tiles' boxes (f32 `min`/`max`, exact; a group with
//!    a tile whose positions are not all finite is never culled), tests the lights 64
//!    at a time, one per invocation, counting the ones that may reach the group's
//!    box; it then takes a region as long as that from the pool the tiles take theirs
//!    from too, and tests the lights again, compacting the ones that reach the box
//!    into the region with a workgroup prefix sum, so the group's list is in ascending
//!    light order and as long as it is.
//! 3. **Assignment**: one workgroup per tile tests its group's list against the tile's
//!    box and, where that does not rule a light out, against each cluster's box, first
//!    counting each cluster's list (and keeping, up to 2,048, the lights that reach
//!    some cluster in workgroup memory with their clusters' bits), then taking one
//!    region for them together from a pool shared by all tiles (an atomic count; lists
//!    are as long as they are, not as a fixed region allows), then writing them with a
//!    prefix sum from what it kept (past 2,048, from the group's list tested again), so
//!    each cluster's list is in ascending light order too: the shading adds the same
//!    nonzero terms in the same order as unculled.
//!
//! Tests of a light against a box drop from clusters × lights to groups × lights plus,
//! per tile, its group's list (and per cluster the lights that reach the tile): with
//! many small lights a group lists a small part of them.
//!
//! The shading (`CULLED`) then reads the pixel's cluster's list through
//! `pixel_cluster`, which reads the number the bounds pass wrote: the cut is made once,
//! so it needs no arithmetic to agree between passes. Any cut is sound, since each
//! cluster's box holds exactly its own pixels' positions.
//!
//! # Why a light left out adds exactly zero
//! Let P be the f32 position the shading reads at a surface pixel of the cluster (the box
//! holds exactly the min and max of those values: f32 `min`/`max` are exact), L the
//! light's f32 position, R its range (`attenuation.w`) and, for glTF attenuation,
//! W = 1/`attenuation.x` its window, u = 2⁻²⁴.
//! - **The shading's distance is at least the box's, less a little.** It computes
//!   v = fl(L − P) per component, so |vᵢ| ≥ |Lᵢ − Pᵢ|(1 − u) (a flush of a subnormal
//!   difference to 0 lowers |v| by less than 2⁻¹²⁶ per component), then
//!   d = max(`safe_length`(v), 10⁻⁶): the dot product of three squares rounds by at
//!   most 3u relative (contracted or not; squares that underflow lose less than 2⁻¹⁴⁹
//!   each, against d² ≥ 10⁻³⁰ on that branch), Vulkan's `sqrt` is within about 4.5 ulp
//!   (as 1/`inverseSqrt`), and the scaled branch adds a division of 2.5 ulp. So
//!   d ≥ |L − P|(1 − 1.2·10⁻⁶) − 3·10⁻³⁸, and |L − P| ≥ the exact distance from L to
//!   the box.
//! - **The assignment's distance is at most the box's, plus a little.** It computes
//!   the gaps fl(loᵢ − Lᵢ), fl(Lᵢ − hiᵢ) (each within u relative; `max` with 0 is
//!   exact) and the same `safe_length`: at most the exact distance times
//!   (1 + 1.2·10⁻⁶), plus the same absolute amount. Its reach fl(1/`attenuation.x`) is
//!   within 2.5 ulp of W, and fl(r·(1 + 10⁻⁴)) within 1 ulp.
//! - **The test** leaves a light out only when dist > r·(1 + 10⁻⁴) + 10⁻³⁰ with
//!   r = min(R, W): then every pixel's d exceeds r by more than 10⁻⁴·r/2, far beyond the
//!   rounding above. d > R makes `falloff` return 0; d ≥ W makes q = fl(d·fl(1/W))
//!   ≥ 1, so q⁴ ≥ 1 (rounding is monotonic and 1 is exact) and the window clamps to 0,
//!   att = 0. The light's terms are then 0 × finite: its diffuse and specular terms and
//!   its ambient part are +0 or −0, and adding a zero to a sum that is never −0 leaves
//!   it as it was (the compensated sum's correction too, while the sum is finite). So
//!   the sums, and the image, are bit for bit those of the unculled shading of every
//!   light in one run (the record path's unculled frames of more than 512 lights sum
//!   per light chunk, and the host path's `--full` plans in one run). The one
//!   exception: once a compensated sum has overflowed to ±∞, Neumaier's correction for
//!   an added zero is ∞ − ∞ = NaN, so such a pixel is NaN unculled and ±∞ culled (the
//!   host's tiled culling skips the same zeros).
//! - **The two levels** test with the same `may_reach`, and the derivation above holds
//!   for any box that holds every surface position of the tile: the group's box does
//!   (it is the exact union of its tiles' boxes). So a light the group leaves out is
//!   proved to add zero to every pixel of each of its tiles, and the tile keeps, of its
//!   group's list, the lights its own box does not rule out. The group's gaps are at
//!   most the tile's component by component (rounding is monotonic), so away from the
//!   thresholds of `safe_length`'s two branches and gaps that overflow to ∞ (where the
//!   tile's distance is NaN and keeps the light) the tile's list is the one a test of
//!   every light would give; either way every light left out is proved zero.
//! - Lights without a reach (directional, or no range and no window), with a position
//!   that is not finite, and tiles with a surface position that is not finite are never
//!   culled; a NaN distance compares false, so it keeps the light.
//!
//! Not culled: lights behind every normal of a tile (the host's normal-cone test) —
//! their δ is 0 but the record path's boxes carry no cone; the range test is the one
//! that scales with many small lights.
//!
//! # Capacity and overflow
//! A frame slot's list buffer holds the identity list 0, 1, …, n − 1 (written by the
//! host), then one pool of `capacity` entries per tile and per tile of every group
//! (capacity derived from the buffer's size), from which the groups' lists take their
//! regions first and then the tiles' lists theirs, each as long as it counted. A fixed
//! region per group, its tiles' share, left the groups far from the eye without their
//! lists at a million lights (4 of 40 groups of a 960×540 frame, each of whose tiles
//! then tested every light), while the groups near the eye used little of theirs. A
//! group that finds the pool full, or whose list did not come out of the writing sweep
//! as counted, gets the identity list, and its tiles test every light (as with one
//! level). A group's list is never longer than the lights, which the shading's loop
//! takes whole (below). A tile
//! that finds the pool full shades each cluster with its group's list, and so does one
//! whose lists did not come out of the writing sweep as counted: up to 2,048 lights
//! that reach a cluster, its workgroup keeps them between the two sweeps, and beyond
//! that the writing sweep tests the group's list again, in code compiled apart from
//! the counting sweep's, which need not round the same way at a margin. Either is
//! slower, never wrong; `PairCounts` counts both. Which tiles find the pool full
//! depends on the order the device runs them in; the image does not. The identity list
//! reaches the shading only for a tile with a position that is not finite, or of an
//! overflowed group and overflowing itself; so that the shading's loop takes it whole
//! on lavapipe too (which ends an invocation's loops after 65535 iterations in all),
//! culling applies up to the lights that loop takes (1,040,000 with
//! `LightLoop::GroupedLongLists`, past 260,000 lights). The groups' ranges
//! follow the tiles' in the range buffer. Blocked sums end their blocks at fixed scene
//! light indices (the shader's `enter_block`), so a list groups its lights as the whole
//! list does. Frames of more than one pixel pass, of more lights than that, and frames
//! whose lights or lists do not fit one storage binding, shade unculled.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::record::Work;
use crate::error::Result;
use crate::kernel::layout::{PackedLight, PackedParams, LIGHT_STRIDE};
use crate::shader::{InputLayout, LightLoop};
use crate::vk::{
    self, Binding, BindingKind, Buffer, BufferHandle, BufferRange, ComputePipeline, DescriptorSets,
    DeviceLimits, MemoryUse, Pass, Recorded,
};

/// Tile edge in pixels (the host's tiles: `crate::cull::TILE`).
pub const TILE: u32 = crate::cull::TILE;
/// Entries of the clusters' list pool per tile, unless lowered
/// ([`super::EngineOptions`]).
pub const TILE_CAPACITY: u32 = 256;
/// Depth clusters per tile (`TILE_CLUSTERS` in the shaders).
pub const TILE_CLUSTERS: u32 = 4;
/// `tile_ranges` entries per tile: its clusters' ranges, then 8 entries (16 words) of
/// its 256 pixels' 2-bit cluster numbers (`TILE_RANGE_ENTRIES` in the shaders).
const TILE_RANGE_ENTRIES: u64 = TILE_CLUSTERS as u64 + 8;
/// Tiles along each edge of a group of the first assignment level (`GROUP_TILES` in
/// the shader).
pub const GROUP_TILES: u32 = 8;
/// The entry point of the group assignment in `shaders/cull.wgsl`.
const ASSIGN_GROUPS_ENTRY_POINT: &str = "assign_groups";

/// Where the culling passes bind their counts and tile boxes: the output's binding,
/// which they do not use, so they bind no more storage buffers than the shading does.
const CULL_DATA_BINDING: usize = 4;
const TILE_BOX_BYTES: u64 = 32;
/// The counts ahead of the boxes (`CullData` in the shader).
const COUNTS_BYTES: u64 = 32;

/// What the assignment of the last frame recorded with a slot counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub struct PairCounts {
    /// Σ over clusters of surface pixels × lights listed: the pairs the shading
    /// evaluated.
    pub evaluated: u64,
    /// Surface pixels × lights.
    pub total: u64,
    /// Tiles that found the pool full, or whose lists did not come out as counted, and
    /// shaded with their group's list.
    pub overflowed_tiles: u32,
    /// Groups of tiles that found the pool full, or whose list did not come out as
    /// counted, and got every light.
    pub overflowed_groups: u32,
    /// Entries of the pool per tile, and per tile of each group, in that frame.
    pub capacity: u32,
}

/// The three culling pipelines for one input layout.
pub(super) struct PassPipelines {
    bounds: ComputePipeline,
    assign_groups: ComputePipeline,
    assign: ComputePipeline,
}

/// The culling pipelines of one device, per input layout.
pub(super) struct CullPipelines {
    device: Arc<vk::Device>,
    compiled: Mutex<HashMap<InputLayout, Arc<PassPipelines>>>,
}

/// The binding kinds of the culling passes: the shading's, with a storage buffer (the
/// counts and boxes) in place of the output.
fn binding_kinds(layout: &InputLayout) -> Vec<BindingKind> {
    let mut kinds = layout.binding_kinds();
    kinds[CULL_DATA_BINDING] = BindingKind::Storage;
    kinds
}

impl CullPipelines {
    pub(super) fn new(device: &Arc<vk::Device>) -> CullPipelines {
        CullPipelines {
            device: device.clone(),
            compiled: Mutex::new(HashMap::new()),
        }
    }

    /// The pipelines for `layout`, compiled on first use (and whether now).
    fn get(&self, layout: InputLayout) -> Result<(Arc<PassPipelines>, bool)> {
        let mut cache = self.compiled.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(p) = cache.get(&layout) {
            return Ok((p.clone(), false));
        }
        let kinds = binding_kinds(&layout);
        let push = std::mem::size_of::<PackedParams>() as u32;
        let pipeline = |entry: &str| -> Result<ComputePipeline> {
            let spirv = crate::shader::compile_cull(&layout, entry)?;
            #[allow(
                clippy::expect_used,
                reason = "entry points are constant identifiers of the shader"
            )]
            let name = std::ffi::CString::new(entry).expect("no NUL in names");
            ComputePipeline::new(&self.device, &spirv, &name, &kinds, push)
        };
        let p = Arc::new(PassPipelines {
            bounds: pipeline(crate::shader::TILE_BOUNDS_ENTRY_POINT)?,
            assign_groups: pipeline(ASSIGN_GROUPS_ENTRY_POINT)?,
            assign: pipeline(crate::shader::ASSIGN_ENTRY_POINT)?,
        });
        cache.insert(layout, p.clone());
        Ok((p, true))
    }
}

/// The culling of one frame: its pipelines, its tiles and the list capacity it asks
/// for.
pub(super) struct GpuCull {
    pipelines: Arc<PassPipelines>,
    tiles: u32,
    groups: u32,
    capacity: u32,
}

impl GpuCull {
    /// Tile regions' worth of entries the lists take past the identity list: the
    /// tiles', then the groups' ([`GROUP_TILES`]² each).
    fn regions(&self) -> u64 {
        regions(self.tiles as u64, self.groups as u64)
    }
}

/// Pool entries per tile unless the options say: a sixteenth of the lights, from
/// [`TILE_CAPACITY`] up to what keeps a slot's list buffer within [`LIST_BUDGET`] (and
/// the device's storage range). A tile whose lists do not fit gets every light, so with
/// many lights the capacity was most of the frame's cost while each tile had a fixed
/// region: at 100,003 lights on a 960×540 frame, 256 entries left 145 tiles with every
/// light (3.6 G pairs, 45 s on lavapipe), 4,096 left 41 (1.1 G, 10 s; BENCHMARKS.md,
/// *Culling on the GPU*). The groups' lists take from the same pool.
fn default_capacity(lights: u64, regions: u64, limits: &DeviceLimits) -> u64 {
    let budget = LIST_BUDGET.min(limits.max_storage_buffer_range) / 4;
    let fitting = budget.saturating_sub(lights) / regions.max(1);
    (lights / 16).clamp(TILE_CAPACITY as u64, fitting.max(TILE_CAPACITY as u64))
}

/// Bytes a frame slot's list buffer may take by [`default_capacity`].
pub const LIST_BUDGET: u64 = 64 << 20;

/// The most lights the group pass tests in its two loops of 64 at a time (counting,
/// then writing): lavapipe ends an invocation's loops after 65535 iterations in all
/// (with a margin, as `LightLoop::longest_list`).
const MAX_GROUP_PASS_LIGHTS: u64 = 64 * 32_500;

/// Bytes of the counts, the tile boxes and the cluster boxes.
fn box_bytes(tiles: u64) -> u64 {
    COUNTS_BYTES + tiles * (1 + TILE_CLUSTERS as u64) * TILE_BOX_BYTES
}

/// Bytes of `tile_ranges`: per tile its clusters' ranges and pixels' clusters, then the
/// groups' ranges.
fn range_bytes(tiles: u64, groups: u64) -> u64 {
    (tiles * TILE_RANGE_ENTRIES + groups) * 8
}

fn regions(tiles: u64, groups: u64) -> u64 {
    tiles + groups * (GROUP_TILES * GROUP_TILES) as u64
}

/// Whether a packed light has a reach (a range or a glTF window).
fn has_reach(l: &PackedLight) -> bool {
    let a = l.attenuation;
    l.position[3] != 0.0 && (a[3] < f32::MAX || (l.models[0] == 2 && a[0] > 0.0))
}

/// `work` on a `width`×`height` image culled on the GPU, when that can pay and stays
/// exact (see the module doc), with tile lists of at most `capacity` entries (lowered
/// by the options); otherwise `work` as it was. `lights_forced`: the options split the
/// lights into chunks, which culling would not.
#[allow(clippy::too_many_arguments)]
pub(super) fn culled<'a>(
    mut work: Work<'a>,
    shading: &super::pipelines::Pipelines,
    culling: &CullPipelines,
    light_loop: impl Fn(&crate::VariantKey, usize) -> LightLoop,
    limits: &DeviceLimits,
    (width, height): (u32, u32),
    capacity: Option<u32>,
    lights_forced: bool,
) -> Result<Work<'a>> {
    let n = work.lights.len() as u64;
    let tiles_x = width.div_ceil(TILE);
    let tiles_y = height.div_ceil(TILE);
    let tiles = tiles_x as u64 * tiles_y as u64;
    let groups = tiles_x.div_ceil(GROUP_TILES) as u64 * tiles_y.div_ceil(GROUP_TILES) as u64;
    let fits = |bytes: u64| bytes <= limits.max_storage_buffer_range;
    let variant = crate::VariantKey {
        culled: true,
        ..work.variant
    };
    let light_loop = light_loop(&variant, n as usize);
    let capacity = capacity
        .map_or_else(
            || default_capacity(n, regions(tiles, groups), limits),
            u64::from,
        )
        .min(n);
    let applies = work.variant.positions
        && n >= 2
        && work.lights.iter().any(|l| has_reach(&l))
        && work.pixel_spans.len() == 1
        && !lights_forced
        && tiles > 0
        && tiles <= limits.max_workgroup_count_x as u64
        // The counts add surface pixels × lights in 32 bits; it also keeps light
        // indices below 2^28, which the assignment packs with 4 cluster bits.
        && n * (TILE * TILE) as u64 <= u32::MAX as u64
        // The group pass takes the lights 64 at a time in one loop (lavapipe ends an
        // invocation's loops after 65535 iterations in all), and the identity list,
        // which a tile may shade with, must fit the shading's loop.
        && n <= MAX_GROUP_PASS_LIGHTS
        && n <= light_loop.longest_list()
        && fits(n * LIGHT_STRIDE)
        && fits(box_bytes(tiles))
        && capacity > 0
        && fits(range_bytes(tiles, groups))
        && fits((n + regions(tiles, groups) * capacity) * 4);
    if !applies {
        return Ok(work);
    }
    let (pipeline, compiled) = shading.get_for(variant, light_loop, work.layout)?;
    let (pipelines, cull_compiled) = culling.get(work.layout)?;
    work.variant = variant;
    work.light_loop = light_loop;
    work.pipeline = pipeline;
    work.compiled |= compiled || cull_compiled;
    work.light_spans = vec![super::passes::Span { start: 0, count: n }];
    work.base.tiles_x = tiles_x;
    work.base.tile_size = TILE;
    work.gpu_cull = Some(GpuCull {
        pipelines,
        tiles: tiles as u32,
        groups: groups as u32,
        capacity: capacity as u32,
    });
    Ok(work)
}

/// A frame slot's culling resources, reused frame after frame; they grow only when a
/// frame needs more than any before.
pub(super) struct CullSlot {
    pub(super) buffers: CullBuffers,
    pub(super) bounds_sets: DescriptorSets,
    pub(super) assign_sets: AssignSets,
}

/// The descriptor sets of the two assignment passes.
pub(super) struct AssignSets {
    groups: DescriptorSets,
    tiles: DescriptorSets,
}

#[derive(Default)]
pub(super) struct CullBuffers {
    /// The counts, then the tile boxes.
    data: Option<Buffer>,
    ranges: Option<Buffer>,
    lists: Option<Buffer>,
    /// Entries at the start of `lists` that hold the identity list.
    identity: u64,
    /// Whether the last frame recorded with the slot culled.
    last_culled: bool,
}

/// `slot` holding at least `bytes`.
fn grown<'s>(
    slot: &'s mut Option<Buffer>,
    device: &Arc<vk::Device>,
    bytes: u64,
) -> Result<&'s mut Buffer> {
    match slot.take().filter(|b| b.size() >= bytes) {
        Some(b) => Ok(slot.insert(b)),
        None => Ok(slot.insert(Buffer::new(device, bytes, MemoryUse::Upload)?)),
    }
}

impl CullSlot {
    pub(super) fn new(device: &Arc<vk::Device>) -> CullSlot {
        CullSlot {
            buffers: CullBuffers::default(),
            bounds_sets: DescriptorSets::new(device),
            assign_sets: AssignSets {
                groups: DescriptorSets::new(device),
                tiles: DescriptorSets::new(device),
            },
        }
    }

    /// Allocates what `work` culls with (nothing when it does not cull).
    pub(super) fn warm(&mut self, device: &Arc<vk::Device>, work: &Work) -> Result<()> {
        let Some(c) = &work.gpu_cull else {
            return Ok(());
        };
        self.buffers.grow(device, c, work.lights.len() as u64)?;
        self.bounds_sets.reserve(&c.pipelines.bounds, 1)?;
        self.assign_sets
            .groups
            .reserve(&c.pipelines.assign_groups, 1)?;
        self.assign_sets.tiles.reserve(&c.pipelines.assign, 1)
    }

    /// The pair counts of the last frame recorded with the slot, when it culled. The
    /// slot's last submission must have completed.
    pub(super) fn pair_counts(&self) -> Option<PairCounts> {
        let counts = self.buffers.data.as_ref()?;
        if !self.buffers.last_culled {
            return None;
        }
        let words: &[u32] = bytemuck::cast_slice(&counts.bytes()[..COUNTS_BYTES as usize]);
        let wide = |k: usize| words[k] as u64 | (words[k + 1] as u64) << 32;
        Some(PairCounts {
            evaluated: wide(2),
            total: wide(4),
            overflowed_tiles: words[1],
            overflowed_groups: words[6],
            capacity: words[0],
        })
    }

    /// Marks that the frame being recorded does not cull.
    pub(super) fn unculled(&mut self) {
        self.buffers.last_culled = false;
    }
}

impl CullBuffers {
    /// Grows the buffers to what `c` with `n` lights needs.
    fn grow(&mut self, device: &Arc<vk::Device>, c: &GpuCull, n: u64) -> Result<()> {
        let tiles = c.tiles as u64;
        grown(&mut self.data, device, box_bytes(tiles))?;
        grown(
            &mut self.ranges,
            device,
            range_bytes(tiles, c.groups as u64),
        )?;
        let needed = (n + c.regions() * c.capacity as u64) * 4;
        if self.lists.as_ref().is_none_or(|b| b.size() < needed) {
            // A new buffer holds no identity list yet.
            self.identity = 0;
        }
        grown(&mut self.lists, device, needed)?;
        Ok(())
    }

    /// Readies the buffers for a frame of `n` lights: the identity list, the counts
    /// zeroed with the capacity the list buffer gives each tile.
    fn frame(&mut self, device: &Arc<vk::Device>, c: &GpuCull, n: u64) -> Result<()> {
        self.grow(device, c, n)?;
        let (Some(lists), Some(counts)) = (self.lists.as_mut(), self.data.as_mut()) else {
            return Err(missing());
        };
        let entries = lists.size() / 4;
        // What the slot's buffer gives each tile, up to what the frame asks for.
        let capacity = ((entries - n) / c.regions()).min(c.capacity as u64) as u32;
        if self.identity < n {
            let words: &mut [u32] =
                bytemuck::cast_slice_mut(&mut lists.bytes_mut()[..n as usize * 4]);
            for (k, w) in words.iter_mut().enumerate() {
                *w = k as u32;
            }
            self.identity = n;
        }
        let header: [u32; 8] = [capacity, 0, 0, 0, 0, 0, 0, 0];
        counts.bytes_mut()[..COUNTS_BYTES as usize].copy_from_slice(bytemuck::bytes_of(&header));
        self.last_culled = true;
        Ok(())
    }
}

/// `grow` always fills every buffer; kept as an error rather than a panic.
fn missing() -> crate::Error {
    crate::Error::GpuInput {
        input: "tile lists",
        message: "a culling buffer is missing".into(),
    }
}

/// Readies the slot's buffers for `work`'s frame (or marks that it does not cull).
pub(super) fn prepare(slot: &mut CullSlot, device: &Arc<vk::Device>, work: &Work) -> Result<()> {
    match &work.gpu_cull {
        Some(c) => slot.buffers.frame(device, c, work.lights.len() as u64),
        None => {
            slot.unculled();
            Ok(())
        }
    }
}

impl CullBuffers {
    /// The tile ranges and lists the shading of `work` binds, when it culls.
    pub(super) fn tiles(&self, work: &Work) -> Option<(&dyn BufferHandle, &dyn BufferHandle)> {
        work.gpu_cull.as_ref()?;
        match (&self.ranges, &self.lists) {
            (Some(r), Some(l)) => Some((r, l)),
            _ => None,
        }
    }
}

/// Records the bounds and the two assignment passes of `work` into `cb`, each followed by its
/// barrier, with the bindings of the shading's (one) pass `shading` (whose ranges and
/// lists are the slot's `buffers`, readied by [`prepare`]).
///
/// # Safety
/// As [`vk::record`]: `cb` is recording, on the device, outside a render pass, from a
/// compute family; the slot's last submission completed; every buffer and image the
/// shading's pass binds stays alive and unwritten by other work until the recorded
/// commands completed.
pub(super) unsafe fn record(
    buffers: &CullBuffers,
    bounds_sets: &mut DescriptorSets,
    assign_sets: &mut AssignSets,
    cb: ash::vk::CommandBuffer,
    work: &Work,
    shading: &Pass,
    unused: &Buffer,
) -> Result<Recorded> {
    let Some(c) = &work.gpu_cull else {
        return Ok(Recorded {
            dispatches: 0,
            barriers: 0,
        });
    };
    let Some(data) = &buffers.data else {
        return Err(missing());
    };
    let mut bindings: Vec<Binding> = shading.bindings.clone();
    bindings[CULL_DATA_BINDING] = Binding::Buffer(BufferRange::whole(data));
    let pass = |groups: u32| Pass {
        bindings: bindings.clone(),
        push: shading.push.clone(),
        groups,
    };
    let device = BufferHandle::device(unused);
    // SAFETY: this function's contract, passed on; the boxes and counts are the slot's.
    let bounds = unsafe { vk::record(cb, &c.pipelines.bounds, &[pass(c.tiles)], bounds_sets) }?;
    // SAFETY: `cb` is recording (this function's contract).
    unsafe { vk::record_barrier(device, cb, vk::Barrier::TileBoxes) };
    let groups = &c.pipelines.assign_groups;
    // SAFETY: as above.
    let assign_groups =
        unsafe { vk::record(cb, groups, &[pass(c.groups)], &mut assign_sets.groups) }?;
    // The tile assignment reads the group lists and writes the same buffers (the lists,
    // ranges and counts), so it waits for the writes with reads and writes.
    // SAFETY: as above.
    unsafe { vk::record_barrier(device, cb, vk::Barrier::BetweenPasses) };
    // SAFETY: as above.
    let assign = unsafe {
        vk::record(
            cb,
            &c.pipelines.assign,
            &[pass(c.tiles)],
            &mut assign_sets.tiles,
        )
    }?;
    // SAFETY: as above.
    unsafe { vk::record_barrier(device, cb, vk::Barrier::TileLists) };
    Ok(Recorded {
        dispatches: bounds.dispatches + assign_groups.dispatches + assign.dispatches,
        barriers: 3,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The culling passes fit in what `requirements()` asks of a device.
    #[test]
    fn the_culling_passes_bind_no_more_than_the_requirements() {
        let r = vk::requirements();
        for layout in [InputLayout::default(), InputLayout::most_images()] {
            let kinds = binding_kinds(&layout);
            let count = |k| kinds.iter().filter(|&&b| b == k).count() as u32;
            assert!(count(BindingKind::Storage) <= r.max_per_stage_descriptor_storage_buffers);
            assert!(count(BindingKind::Uniform) <= r.max_per_stage_descriptor_uniform_buffers);
            assert!(count(BindingKind::SampledImage) <= r.max_per_stage_descriptor_sampled_images);
            assert!(count(BindingKind::StorageImage) <= r.max_per_stage_descriptor_storage_images);
        }
    }

    #[test]
    fn the_default_capacity_grows_with_the_lights_within_the_budget() {
        let limits = DeviceLimits {
            max_workgroup_count_x: 65_535,
            max_storage_buffer_range: 1 << 27,
            min_storage_buffer_offset_alignment: 16,
            max_uniform_buffer_range: 1 << 16,
            min_uniform_buffer_offset_alignment: 16,
            max_push_constants_size: 128,
            subgroup_size: 8,
            subgroup_shuffle: true,
            max_texel_buffer_elements: 1 << 27,
            min_texel_buffer_offset_alignment: 16,
            storage_texel_buffers: true,
        };
        // 960x540: 60 x 34 tiles, 8 x 5 groups.
        let r = regions(2_040, 40);
        assert_eq!(default_capacity(4_096, r, &limits), TILE_CAPACITY as u64);
        assert_eq!(default_capacity(16_384, r, &limits), 1_024);
        let many = default_capacity(100_003, r, &limits);
        assert!(
            many > 3_000 && (100_003 + r * many) * 4 <= LIST_BUDGET,
            "{many}"
        );
        // A frame too large for the budget keeps the floor (and culls only if it fits).
        assert_eq!(
            default_capacity(100_003, 1 << 20, &limits),
            TILE_CAPACITY as u64
        );
    }
}

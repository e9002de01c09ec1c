//! The packed inputs both f32 backends read: host mirrors of the shader's storage
//! and push-constant structs. Their layout is
//! pinned against naga's own layout of `shaders/shade.wgsl` by the tests below
//! (WGSL's `vec3` has a 16-byte alignment, so every vector here is a vec4).

use bytemuck::{Pod, Zeroable};

/// `Light` in the shader: 128 bytes (see the shader for each field's meaning).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PackedLight {
    /// xyz: position relative to the anchor (w = 1) or unit vector towards the light
    /// (w = 0).
    pub position: [f32; 4],
    pub diffuse: [f32; 4],
    pub specular: [f32; 4],
    pub ambient: [f32; 4],
    pub attenuation: [f32; 4],
    pub spot_direction: [f32; 4],
    pub spot: [f32; 4],
    /// x: attenuation model, y: spot model, z: the light's index in the scene (what
    /// blocked sums' blocks are runs of), w: the lights from this one to the end of its
    /// block in the plan's list (where the shader's light loops flush).
    pub models: [u32; 4],
}

impl PackedLight {
    /// The light's index in the scene's light list: its place in a blocked sum, the
    /// same whichever lights a plan leaves out.
    #[inline(always)]
    pub fn scene_index(&self) -> usize {
        self.models[2] as usize
    }
}

/// `Params` in the shader (push constants): 128 bytes, Vulkan's guaranteed minimum,
/// all of them in use; so the eye relative to the positions' anchor travels in the w
/// lanes of `kd`, `ks` and `emission` ([`PackedParams::eye`], the shader's
/// `eye_position`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PackedParams {
    pub ambient: [f32; 4],
    pub k_ambient: [f32; 4],
    /// xyz: kd; w: the eye's x relative to the anchor.
    pub kd: [f32; 4],
    /// xyz: ks; w: the eye's y relative to the anchor.
    pub ks: [f32; 4],
    /// xyz: ke; w: the eye's z relative to the anchor.
    pub emission: [f32; 4],
    pub scale: [f32; 4],
    pub shininess: f32,
    pub pixel_count: u32,
    pub light_count: u32,
    pub first_chunk: u32,
    pub pixel_base: u32,
    pub width: u32,
    pub tiles_x: u32,
    pub tile_size: u32,
}

impl PackedParams {
    /// The eye relative to the positions' anchor (`kernel::pack::anchor`): zero on the
    /// record path, whose anchor is the eye.
    #[inline(always)]
    pub fn eye(&self) -> [f32; 3] {
        [self.kd[3], self.ks[3], self.emission[3]]
    }
}

/// Floats per pixel of each per-pixel channel: `array<vec4<f32>>`, w unused. One
/// 16-byte load per channel and pixel instead of three 4-byte ones (lavapipe runs a
/// per-lane loop for every storage-buffer load).
pub const PIXEL_FLOATS: usize = 4;
/// Bytes per pixel of each per-pixel channel.
pub const PIXEL_STRIDE: u64 = PIXEL_FLOATS as u64 * 4;
/// Bytes per light.
pub const LIGHT_STRIDE: u64 = std::mem::size_of::<PackedLight>() as u64;
/// Bytes per pixel of the shininess layer.
pub const SCALAR_STRIDE: u64 = 4;
/// Lights one uniform binding holds (`UNIFORM_LIGHTS` in the shader): 64 KiB.
pub const UNIFORM_LIGHTS: u64 = 512;
#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    /// (member name, offset) of a struct type in the parsed shader, and its size.
    /// The shading shader and the record path's culling shader, into which
    /// `shader::cull_source` writes the same `Params` and `Light` (every pass of a
    /// frame reads the same bytes).
    fn shader_modules() -> Vec<naga::Module> {
        let cull = crate::shader::InputLayout::default()
            .apply_inputs(&crate::shader::cull_source().unwrap())
            .unwrap();
        vec![
            crate::shader::module().unwrap().clone(),
            naga::front::wgsl::parse_str(&cull).unwrap(),
        ]
    }

    fn struct_layout(module: &naga::Module, name: &str) -> (Vec<(String, u32)>, u32) {
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        let (handle, ty) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("struct {name} not in the shader"));
        let naga::TypeInner::Struct { members, span } = &ty.inner else {
            panic!("{name} is not a struct")
        };
        assert_eq!(layouter[handle].size, *span);
        (
            members
                .iter()
                .map(|m| (m.name.clone().unwrap(), m.offset))
                .collect(),
            *span,
        )
    }

    #[test]
    fn light_layout_matches_the_shaders() {
        for module in shader_modules() {
            light_layout_matches(&module);
        }
    }

    fn light_layout_matches(module: &naga::Module) {
        let (members, size) = struct_layout(module, "Light");
        assert_eq!(size as usize, size_of::<PackedLight>());
        let expected = [
            ("position", offset_of!(PackedLight, position)),
            ("diffuse", offset_of!(PackedLight, diffuse)),
            ("specular", offset_of!(PackedLight, specular)),
            ("ambient", offset_of!(PackedLight, ambient)),
            ("attenuation", offset_of!(PackedLight, attenuation)),
            ("spot_direction", offset_of!(PackedLight, spot_direction)),
            ("spot", offset_of!(PackedLight, spot)),
            ("models", offset_of!(PackedLight, models)),
        ];
        assert_eq!(members.len(), expected.len());
        for ((name, off), (ename, eoff)) in members.iter().zip(expected) {
            assert_eq!((name.as_str(), *off as usize), (ename, eoff));
        }
        assert_eq!(LIGHT_STRIDE, 128);
    }

    #[test]
    fn params_layout_matches_the_shaders() {
        for module in shader_modules() {
            params_layout_matches(&module);
        }
    }

    fn params_layout_matches(module: &naga::Module) {
        let (members, size) = struct_layout(module, "Params");
        assert_eq!(size as usize, size_of::<PackedParams>());
        let expected = [
            ("ambient", offset_of!(PackedParams, ambient)),
            ("k_ambient", offset_of!(PackedParams, k_ambient)),
            ("kd", offset_of!(PackedParams, kd)),
            ("ks", offset_of!(PackedParams, ks)),
            ("emission", offset_of!(PackedParams, emission)),
            ("scale", offset_of!(PackedParams, scale)),
            ("shininess", offset_of!(PackedParams, shininess)),
            ("pixel_count", offset_of!(PackedParams, pixel_count)),
            ("light_count", offset_of!(PackedParams, light_count)),
            ("first_chunk", offset_of!(PackedParams, first_chunk)),
            ("pixel_base", offset_of!(PackedParams, pixel_base)),
            ("width", offset_of!(PackedParams, width)),
            ("tiles_x", offset_of!(PackedParams, tiles_x)),
            ("tile_size", offset_of!(PackedParams, tile_size)),
        ];
        assert_eq!(members.len(), expected.len());
        for ((name, off), (ename, eoff)) in members.iter().zip(expected) {
            assert_eq!((name.as_str(), *off as usize), (ename, eoff));
        }
        assert!(
            size <= 128,
            "push constants must fit Vulkan's guaranteed 128 bytes"
        );
    }

    #[test]
    fn shader_constants_match_the_host() {
        let module = crate::shader::module().unwrap();
        let constant = |name: &str| -> u32 {
            let (_, c) = module
                .constants
                .iter()
                .find(|(_, c)| c.name.as_deref() == Some(name))
                .unwrap_or_else(|| panic!("no constant {name} in the shader"));
            match module.global_expressions[c.init] {
                naga::Expression::Literal(naga::Literal::U32(v)) => v,
                ref other => panic!("{name} = {other:?}"),
            }
        };
        assert_eq!(constant("SUM_BLOCK"), crate::plan::SUM_BLOCK);
        assert_eq!(constant("LIGHT_GROUP"), crate::shader::LIGHT_GROUP);
        assert_eq!(constant("UNIFORM_LIGHTS") as u64, UNIFORM_LIGHTS);
        use crate::gpu::tile_unions::{HOST_TILE_ENTRIES, NO_UNION};
        assert_eq!(
            constant("TILE_CLUSTERS") as usize,
            crate::cull::DEPTH_CLUSTERS
        );
        assert_eq!(constant("HOST_TILE_ENTRIES") as usize, HOST_TILE_ENTRIES);
        assert_eq!(constant("NO_CLUSTER"), NO_UNION);
    }

    #[test]
    fn a_vec3_would_have_been_padded() {
        // Why every host vector is 4 wide: naga gives vec3<f32> a 16-byte alignment.
        let mut module = naga::front::wgsl::parse_str(
            "struct S { a: vec3<f32>, b: f32, c: vec3<f32> }
             @group(0) @binding(0) var<storage> s: S;",
        )
        .unwrap();
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        let (_, ty) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some("S"))
            .unwrap();
        let naga::TypeInner::Struct { members, span } = &ty.inner else {
            unreachable!()
        };
        assert_eq!(
            members.iter().map(|m| m.offset).collect::<Vec<_>>(),
            [0, 12, 16]
        );
        assert_eq!(*span, 32);
        module.types.clear();
    }
}

//! The shader's bindings as the host declares them, pinned against naga's reading of
//! `shaders/shade.wgsl`.

use crate::vk::BindingKind;

/// Bindings, in order: a chunk of lights (uniform), normals, positions, albedo,
/// radiance, the material layers kd, ks, ka, emission, shininess, the tile ranges, the
/// tile light lists, and every light (storage; read only by tiled culling, whose
/// lists index all of them).
pub const BINDING_KINDS: [BindingKind; 13] = {
    use BindingKind::{Storage as S, Uniform as U};
    [U, S, S, S, S, S, S, S, S, S, S, S, S]
};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::layout::{LIGHT_STRIDE, UNIFORM_LIGHTS};

    #[test]
    fn bindings_match_the_shader() {
        let module = crate::shader::module().unwrap();
        let mut seen = 0;
        for (_, var) in module.global_variables.iter() {
            let Some(binding) = &var.binding else {
                continue;
            };
            assert_eq!(binding.group, 0);
            let kind = match var.space {
                naga::AddressSpace::Uniform => BindingKind::Uniform,
                naga::AddressSpace::Storage { .. } => BindingKind::Storage,
                other => panic!("binding {} in {other:?}", binding.binding),
            };
            assert_eq!(
                BINDING_KINDS[binding.binding as usize], kind,
                "binding {}",
                binding.binding
            );
            if kind == BindingKind::Uniform {
                let naga::TypeInner::Array { size, stride, .. } = module.types[var.ty].inner else {
                    panic!("the uniform binding is not an array of lights")
                };
                assert_eq!(stride as u64, LIGHT_STRIDE);
                assert_eq!(
                    size,
                    naga::ArraySize::Constant(
                        std::num::NonZeroU32::new(UNIFORM_LIGHTS as u32).unwrap()
                    )
                );
            }
            seen += 1;
        }
        assert_eq!(seen, BINDING_KINDS.len());
    }

    /// Every input layout's text parses and validates, and declares the bindings the
    /// host's layout for it lists.
    #[test]
    fn image_layouts_match_their_bindings() {
        use crate::shader::{ImageFormat as F, InputLayout, Source};
        let image = Source::Image;
        let layouts = [
            InputLayout {
                normals: image(F::Rgb10A2Unorm),
                positions: image(F::D32Float),
                albedo: image(F::Rgba8Srgb),
                layers: [
                    image(F::Rgba8Unorm),
                    image(F::Rgba16Float),
                    Source::Buffer,
                    image(F::Rgba32Float),
                    image(F::R32Float),
                ],
                output: image(F::Rgba16Float),
            },
            InputLayout {
                normals: image(F::Rgba16Float),
                positions: image(F::Rgba32Float),
                albedo: image(F::Rgba8Unorm),
                output: image(F::Rgba32Float),
                ..Default::default()
            },
        ];
        for layout in layouts {
            let text = layout.apply(crate::shader::SOURCE).unwrap();
            let module = naga::front::wgsl::parse_str(&text)
                .unwrap_or_else(|e| panic!("{}", e.emit_to_string(&text)));
            let kinds = layout.binding_kinds();
            let mut seen = 0;
            for (_, var) in module.global_variables.iter() {
                let Some(binding) = &var.binding else {
                    continue;
                };
                let kind = match (var.space, &module.types[var.ty].inner) {
                    (naga::AddressSpace::Uniform, _) => BindingKind::Uniform,
                    (naga::AddressSpace::Storage { .. }, _) => BindingKind::Storage,
                    (_, naga::TypeInner::Image { class, .. }) => match class {
                        naga::ImageClass::Storage { .. } => BindingKind::StorageImage,
                        _ => BindingKind::SampledImage,
                    },
                    (other, _) => panic!("binding {} in {other:?}", binding.binding),
                };
                assert_eq!(
                    kinds[binding.binding as usize], kind,
                    "{layout:?}: binding {}",
                    binding.binding
                );
                seen += 1;
            }
            assert_eq!(seen, kinds.len(), "{layout:?}");
            let key = crate::plan::VariantKey::all()[0];
            let (each, live) = (
                crate::shader::LightLoop::Each,
                crate::shader::Branches::Live,
            );
            crate::shader::compile_for(&key, each, &layout, None, live)
                .unwrap_or_else(|e| panic!("{layout:?}: {e}"));
        }
    }
}

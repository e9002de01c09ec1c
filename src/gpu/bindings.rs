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
}

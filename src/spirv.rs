//! Post-passes over naga's SPIR-V: [`no_contraction`] marks every float add, subtract
//! and multiply `NoContraction`; [`texel_buffers`] turns 1D storage images into storage
//! texel buffers.
//!
//! naga has no way to ask for it, and without it SPIR-V lets a driver fuse,
//! reassociate or simplify float arithmetic: `(big − t) + small` in a compensated sum
//! may become 0. With the decoration the compiler must evaluate each operation as
//! written, rounding each result. (Measured here: Mesa 22.3's lavapipe gives the same
//! 10,000-light error with or without it, 6.7e-7; the decoration is the guarantee for
//! drivers that do simplify.)

const OP_CAPABILITY: u32 = 17;
const OP_TYPE_IMAGE: u32 = 25;
const DIM_1D: u32 = 0;
const DIM_BUFFER: u32 = 5;
/// OpTypeImage's Sampled operand for an image read without a sampler (storage).
const SAMPLED_STORAGE: u32 = 2;
const CAPABILITY_IMAGE_1D: u32 = 44;
const CAPABILITY_IMAGE_BUFFER: u32 = 47;
const OP_DECORATE: u32 = 71;
const OP_MEMBER_DECORATE: u32 = 72;
const OP_DECORATION_GROUP: u32 = 73;
const OP_GROUP_DECORATE: u32 = 74;
const OP_GROUP_MEMBER_DECORATE: u32 = 75;
const OP_FADD: u32 = 129;
const OP_FSUB: u32 = 131;
const OP_FMUL: u32 = 133;
const OP_VECTOR_TIMES_SCALAR: u32 = 142;
const OP_DOT: u32 = 148;
const DECORATION_NO_CONTRACTION: u32 = 42;
const HEADER_WORDS: usize = 5;

fn is_annotation(op: u32) -> bool {
    matches!(
        op,
        OP_DECORATE
            | OP_MEMBER_DECORATE
            | OP_DECORATION_GROUP
            | OP_GROUP_DECORATE
            | OP_GROUP_MEMBER_DECORATE
    )
}

/// Where each instruction after the header starts, with its opcode and its word
/// count; `None` when one is malformed (a zero count, or one past the end), which the
/// passes leave to the validation layer to report.
fn instructions(words: &[u32]) -> Option<Vec<(usize, u32, usize)>> {
    let mut out = Vec::new();
    let mut i = HEADER_WORDS;
    while i < words.len() {
        let count = (words[i] >> 16) as usize;
        if count == 0 || i + count > words.len() {
            return None;
        }
        out.push((i, words[i] & 0xffff, count));
        i += count;
    }
    Some(out)
}

/// Returns `words` with an `OpDecorate %id NoContraction` for the result of every
/// OpFAdd, OpFSub, OpFMul, OpVectorTimesScalar and OpDot, placed after the existing
/// annotations (where the SPIR-V logical layout requires decorations).
pub fn no_contraction(words: &[u32]) -> Vec<u32> {
    let mut targets = Vec::new();
    let mut last_annotation_end = None;
    let mut first_after_debug = None;
    let Some(list) = instructions(words) else {
        return words.to_vec();
    };
    for (i, op, count) in list {
        if is_annotation(op) {
            last_annotation_end = Some(i + count);
        }
        // OpTypeVoid..=OpTypeForwardPointer and constants start the declarations.
        if first_after_debug.is_none() && (19..=52).contains(&op) {
            first_after_debug = Some(i);
        }
        if matches!(
            op,
            OP_FADD | OP_FSUB | OP_FMUL | OP_VECTOR_TIMES_SCALAR | OP_DOT
        ) {
            // Layout: [opcode, result type, result id, operands…].
            targets.push(words[i + 2]);
        }
    }
    let Some(at) = last_annotation_end.or(first_after_debug) else {
        return words.to_vec();
    };
    let mut out = Vec::with_capacity(words.len() + 3 * targets.len());
    out.extend_from_slice(&words[..at]);
    for id in targets {
        out.extend_from_slice(&[(3 << 16) | OP_DECORATE, id, DECORATION_NO_CONTRACTION]);
    }
    out.extend_from_slice(&words[at..]);
    out
}

/// Returns `words` with every 1D storage image type made a buffer (`Dim Buffer`) and
/// the `Image1D` capability `ImageBuffer`: WGSL has no texel buffers, so
/// `shader::InputLayout` declares a texel-buffer channel as a
/// `texture_storage_1d<F, read>` read with `textureLoad(t, i32(i))`, which is
/// `OpImageRead` of a scalar coordinate, valid as written for either dimension. illum
/// uses 1D images for nothing else. Malformed input is returned as it is, for the
/// validation layer to report.
pub fn texel_buffers(words: &[u32]) -> Vec<u32> {
    let mut out = words.to_vec();
    let Some(list) = instructions(words) else {
        return out;
    };
    for (i, op, count) in list {
        // OpCapability: [opcode, capability].
        if op == OP_CAPABILITY && count == 2 && out[i + 1] == CAPABILITY_IMAGE_1D {
            out[i + 1] = CAPABILITY_IMAGE_BUFFER;
        }
        // OpTypeImage: [opcode, result, sampled type, dim, depth, arrayed, ms, sampled,
        // format, (access)].
        if op == OP_TYPE_IMAGE
            && count >= 9
            && out[i + 3] == DIM_1D
            && out[i + 7] == SAMPLED_STORAGE
        {
            out[i + 3] = DIM_BUFFER;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every 1D storage image of the host path's texel layout becomes a buffer, and
    /// the capability follows; nothing 1D is left.
    #[test]
    fn texel_channels_become_texel_buffers() {
        let layout = crate::shader::InputLayout::texel_buffers();
        let key = crate::plan::VariantKey::all()[63];
        let loops = crate::shader::LightLoop::Each;
        let live = crate::shader::Branches::Live;
        let words = crate::shader::compile_for(&key, loops, &layout, None, live).unwrap();
        let (mut buffers, mut one_d, mut caps) = (0, 0, Vec::new());
        for (i, op, _) in instructions(&words).unwrap() {
            if op == OP_TYPE_IMAGE {
                match words[i + 3] {
                    DIM_BUFFER => buffers += 1,
                    DIM_1D => one_d += 1,
                    _ => {}
                }
            }
            if op == OP_CAPABILITY {
                caps.push(words[i + 1]);
            }
        }
        // One type a format the variant reads (naga declares only those).
        assert!(buffers >= 1, "no texel buffer type");
        assert_eq!(one_d, 0);
        assert!(caps.contains(&CAPABILITY_IMAGE_BUFFER));
        assert!(!caps.contains(&CAPABILITY_IMAGE_1D));
    }

    #[test]
    fn every_float_add_is_decorated_once() {
        let key = crate::plan::VariantKey {
            sums: crate::plan::SumScheme::Compensated,
            ..crate::plan::VariantKey::all()[63]
        };
        let words = crate::shader::compile(&key).unwrap();
        let (mut fadds, mut decorated) = (Vec::new(), Vec::new());
        for (i, op, _) in instructions(&words).unwrap() {
            if op == OP_FADD {
                fadds.push(words[i + 2]);
            }
            if op == OP_DECORATE && words[i + 2] == DECORATION_NO_CONTRACTION {
                decorated.push(words[i + 1]);
            }
        }
        assert!(!fadds.is_empty());
        for id in &fadds {
            assert_eq!(decorated.iter().filter(|d| *d == id).count(), 1, "%{id}");
        }
    }
}

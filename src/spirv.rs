//! A post-pass over naga's SPIR-V: marks every float add, subtract and multiply
//! `NoContraction`.
//!
//! naga has no way to ask for it, and without it SPIR-V lets a driver fuse,
//! reassociate or simplify float arithmetic: `(big − t) + small` in a compensated sum
//! may become 0. With the decoration the compiler must evaluate each operation as
//! written, rounding each result. (Measured here: Mesa 22.3's lavapipe gives the same
//! 10,000-light error with or without it, 6.7e-7; the decoration is the guarantee for
//! drivers that do simplify.)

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

/// Returns `words` with an `OpDecorate %id NoContraction` for the result of every
/// OpFAdd, OpFSub, OpFMul, OpVectorTimesScalar and OpDot, placed after the existing
/// annotations (where the SPIR-V logical layout requires decorations).
pub fn no_contraction(words: &[u32]) -> Vec<u32> {
    let mut targets = Vec::new();
    let mut last_annotation_end = None;
    let mut first_after_debug = None;
    let mut i = HEADER_WORDS;
    while i < words.len() {
        let count = (words[i] >> 16) as usize;
        let op = words[i] & 0xffff;
        if count == 0 || i + count > words.len() {
            // Malformed input: leave it to the validation layer to report.
            return words.to_vec();
        }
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
        i += count;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_float_add_is_decorated_once() {
        let key = crate::plan::VariantKey {
            sums: crate::plan::SumScheme::Compensated,
            ..crate::plan::VariantKey::all()[63]
        };
        let words = crate::shader::compile(&key).unwrap();
        let (mut fadds, mut decorated) = (Vec::new(), Vec::new());
        let mut i = HEADER_WORDS;
        while i < words.len() {
            let count = (words[i] >> 16) as usize;
            let op = words[i] & 0xffff;
            if op == OP_FADD {
                fadds.push(words[i + 2]);
            }
            if op == OP_DECORATE && words[i + 2] == DECORATION_NO_CONTRACTION {
                decorated.push(words[i + 1]);
            }
            i += count;
        }
        assert!(!fadds.is_empty());
        for id in &fadds {
            assert_eq!(decorated.iter().filter(|d| *d == id).count(), 1, "%{id}");
        }
    }
}

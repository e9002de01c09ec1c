//! Deliberate faults that the test suite must catch, for the code that no WGSL
//! mutation reaches: the fast CPU backend and the packing both f32 backends share.
//! The shader's mutants are edits of its source (`GpuOptions::shader_source`); these
//! are switches at the same places in Rust, compiled only with the
//! `mutation-hooks` feature (the tests turn it on; release builds of the library and
//! the CLI have none of it). `tests/mutants.rs` turns each on in turn and expects
//! the suite's checks to fail.

/// One deliberate fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
#[non_exhaustive]
pub enum Mutant {
    /// The δ mask is dropped: lights behind the surface add their terms.
    NoDeltaMask = 1,
    /// R_E = 2(E·N)N + E instead of − E.
    WrongReflection,
    /// The last light of every list is skipped.
    DroppedLight,
    /// The normal is used as stored, not normalised.
    UnnormalisedNormal,
    /// E = −L under Blinn gives H = 0 instead of N.
    BlinnNoFallback,
    /// A pixel at a point light gets L = −N instead of N.
    AtLightNoFallback,
    /// glTF's smooth cone is offset from the inner cone instead of the outer.
    GltfSpotFromInner,
}

impl Mutant {
    /// Every mutant, for the tests that turn each on in turn.
    pub const ALL: [Mutant; 7] = [
        Mutant::NoDeltaMask,
        Mutant::WrongReflection,
        Mutant::DroppedLight,
        Mutant::UnnormalisedNormal,
        Mutant::BlinnNoFallback,
        Mutant::AtLightNoFallback,
        Mutant::GltfSpotFromInner,
    ];
}

#[cfg(feature = "mutation-hooks")]
static ACTIVE: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);

/// Turns `mutant` on (`None`: every mutant off), for the whole process.
#[cfg(feature = "mutation-hooks")]
pub fn set(mutant: Option<Mutant>) {
    ACTIVE.store(
        mutant.map_or(0, |m| m as u32),
        std::sync::atomic::Ordering::SeqCst,
    );
}

/// Whether `mutant` is on: always false without the `mutation-hooks` feature, so
/// the compiler removes every hook.
#[inline(always)]
pub(crate) fn on(mutant: Mutant) -> bool {
    #[cfg(feature = "mutation-hooks")]
    {
        ACTIVE.load(std::sync::atomic::Ordering::Relaxed) == mutant as u32
    }
    #[cfg(not(feature = "mutation-hooks"))]
    {
        let _ = mutant;
        false
    }
}

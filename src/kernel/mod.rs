//! The backend-neutral kernel inputs: what the scene and G-buffer become before an
//! f32 backend reads them. Positions, lights and the eye are made relative to an anchor
//! near the surfaces in f64 (`pack::anchor`),
//! light weights are divided by a power of two (kd and ks multiplied by it), and every
//! per-pixel channel is a 4-wide row. The GPU uploads exactly these structs; the fast
//! CPU backend reads the same structs, so both shade the same numbers.

pub mod layout;
pub mod pack;

pub use layout::{PackedLight, PackedParams};

//! The seeded generators live in the library, shared with `illum conform --suite`.
#[allow(unused_imports)]
pub use illum::suite::random::*;

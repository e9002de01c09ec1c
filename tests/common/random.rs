//! The seeded generators live in the library, shared with `illum conform --suite`.
pub use illum::suite::random::*;

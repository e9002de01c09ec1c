//! The independent formula lives in the library, where the conformance suite checks
//! its cases against it too.
#[allow(unused_imports)]
pub use illum::suite::formula::*;

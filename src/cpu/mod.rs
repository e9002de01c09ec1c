//! CPU backends. `reference` is the f64 definition of the model; until a fast f32
//! path exists, `--backend cpu` runs it too.

pub mod reference;

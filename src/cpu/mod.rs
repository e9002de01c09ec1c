//! CPU backends: `reference`, the f64 definition of the model, and `fast`, the f32
//! SIMD backend that follows the plan like the GPU.

mod combine;
pub mod fast;
pub mod reference;

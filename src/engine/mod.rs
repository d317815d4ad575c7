//! The numerical engine: plain synchronous Rust, no tokio, HTTP or database.
pub mod conformality;
pub mod dome;
pub mod fan;
pub mod measures;
pub mod normalize;
pub mod scmap;
pub mod sphere_index;
pub mod train;
pub mod winner;

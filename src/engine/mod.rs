//! The numerical engine: plain synchronous Rust (glam, rayon), no tokio, HTTP or database.
//!
//! [`reconstruct::reconstruct`] is the entry point; the other modules are its steps, each
//! usable and tested on its own:
//! - [`dome`]: the geodesic network space (SPEC §1);
//! - [`normalize`]: centroid/scale normalization (§2);
//! - [`winner`], [`sphere_index`]: exact nearest-weight search and neighbourhood range queries;
//! - [`point_tree`]: exact nearest-point search over a cloud, 4 bytes a point;
//! - [`fan`]: the winner's fan triangle for an input (§3.4);
//! - [`fastmath`]: vectorizable `acos` and `exp` for the training update;
//! - [`scmap`]: the Schwarz–Christoffel triangle map (§4);
//! - [`train`]: the online CSSM / SSOM (§3); [`coarse`]: its first epochs on a coarser dome;
//! - [`refine`]: the final fitting stage of the default schedule ([`normals`]: vertex normals);
//! - [`conformality`], [`measures`]: the paper's and the geometric measures (§5);
//! - [`cloud_topology`]: the cloud's own genus, estimated without the mesh;
//! - [`warnings`]: stable codes for what a result did not capture (a web, a genus > 0, …).
pub mod cloud_topology;
pub mod coarse;
pub mod conformality;
pub mod dome;
pub mod fan;
pub mod fastmath;
pub mod isosurface;
pub mod measures;
pub mod normalize;
pub mod normals;
pub mod point_tree;
pub mod reconstruct;
pub mod refine;
pub mod scmap;
pub mod solid;
pub mod sphere_conformal;
pub mod sphere_flow;
pub mod sphere_index;
pub mod sphere_locate;
pub mod surface_equalize;
pub mod train;
pub mod warnings;
pub mod winner;
pub mod wrap;

pub use reconstruct::{reconstruct, Event, Params, Preset, Reconstruction, Start};

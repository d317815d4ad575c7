//! `cssm`: the conformal spherical self-organizing map (CSSM) and its baseline,
//! the spherical SOM, turning a point cloud of a genus-zero object into a closed, regular
//! triangle mesh plus a conformal map from the sphere onto it.
//!
//! The crate's major pieces, in the order data flows through them:
//! - [`io::read`]: bytes → cloud (PLY, OBJ, XYZ/CSV, glTF/GLB), with typed, located errors;
//! - [`engine`]: cloud → mesh + sphere map + measures; plain synchronous code, no I/O;
//! - [`io::write`]: mesh → `.glb` / `.ply` / `.obj` bytes;
//! - [`report`]: measures → report JSON and SVG figure;
//! - [`figures`]: numbers and meshes → SVG charts and PNG renderings for the experiments report;
//! - [`service`]: the HTTP service (axum, sqlx/SQLite, rayon workers, SSE) over the engine;
//! - [`cli`], [`bench`], [`experiments`]: the `cssm` command line over all of the above
//!   (`experiments` reruns the paper's section 4 and writes `docs/RESULTS.md`).
// `!(x > 0.0)` is deliberate throughout: it is true for NaN, which is exactly what the
// degenerate-input guards want.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bench;
pub mod cli;
pub mod engine;
pub mod experiments;
pub mod figures;
#[doc(hidden)]
pub mod fuzz_checks;
pub mod gltf_validator;
pub mod io;
pub mod node_tools;
pub mod report;
pub mod service;

//! Figures for the experiments report (`docs/RESULTS.md`): SVG charts and PNG renderings of
//! meshes, drawn by the project itself (no plotting crates).
//!
//! Plain data in (slices of numbers, positions, triangle indices), bytes or strings out; nothing
//! here knows about the engine's types, so any caller with numbers can draw them.
//! - [`chart`]: histograms, grouped bars and line charts as self-contained SVG;
//! - [`render`]: an orthographic z-buffer rasterizer (shaded, heat-mapped, wireframe) to PNG,
//!   and the heat map's colour bar as SVG.

pub mod chart;
pub mod render;

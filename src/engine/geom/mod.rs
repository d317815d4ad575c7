//! Geometry that every stage may use, and that uses no stage: bounding boxes, one triangle's
//! projections, a mesh's per-vertex quantities, its triangle tree and self-intersections.

pub mod bbox;
pub mod intersect;
pub mod mesh;
pub mod triangle;
pub mod triangle_tree;

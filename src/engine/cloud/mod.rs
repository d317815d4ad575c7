//! The input cloud, before any stage: its normalization (SPEC §2), an exact nearest-point
//! index over it, and its own topology and sample spacing, estimated without a mesh.

pub mod normalize;
pub mod point_tree;
pub mod topology;

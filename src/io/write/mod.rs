//! Mesh writers: glTF 2.0 binary (`.glb`, the primary format), PLY and OBJ (SPEC §6 "Out").
//!
//! # What a `.glb` holds
//!
//! One scene with one node that carries one mesh with one primitive (mode `TRIANGLES`) and a
//! default material (`pbrMetallicRoughness`: white base colour, metallic 0, roughness 0.7,
//! `doubleSided` false, so the vertex colours show as they are). The primitive's attributes, each
//! in its own tightly packed buffer view (target `ARRAY_BUFFER`, 4-byte aligned):
//!
//! | attribute | type | meaning |
//! | --- | --- | --- |
//! | `POSITION` | f32 VEC3, with `min`/`max` | the vertex in the cloud's original coordinates |
//! | `NORMAL` | f32 VEC3, unit length | area-weighted vertex normal ([`vertex_normals`]) |
//! | `_SPHERE` | f32 VEC3 | the vertex's position `n_i` on the unit sphere (the conformal sphere map) |
//! | `_QC` | f32 SCALAR | the vertex's mean quasi-conformal distortion `s1/s2` (1 = conformal) |
//! | `_LOG_M` | f32 SCALAR | `log M_i`, the paper's total non-conformality of neuron i (SPEC §5) |
//! | `_SPHERE_CONFORMAL` | f32 VEC3 | the vertex on the unit sphere under the mesh's own conformal map ([`conformal_map`](crate::engine::conformal_map)) |
//! | `_QC_CONFORMAL` | f32 SCALAR | that map's mean quasi-conformal distortion `s1/s2` around the vertex |
//! | `_DISTANCE` | f32 SCALAR | the vertex's distance to the nearest input point, in the cloud's units (the fit's mesh → cloud side) |
//! | `COLOR_0` | f32 VEC3, linear RGB in [0, 1] | heat map of `_QC`: [`qc_color`] |
//!
//! The triangles are `u32` indices (componentType 5125) in their own buffer view (target
//! `ELEMENT_ARRAY_BUFFER`), wound counter-clockwise seen from outside, as glTF expects.
//!
//! `_SPHERE`, `_QC`, `_LOG_M`, `_SPHERE_CONFORMAL`, `_QC_CONFORMAL` and `_DISTANCE` are
//! optional: an
//! [`ExportMesh`] may leave any of those slices empty, and the attribute is then left out
//! (`COLOR_0` goes with `_QC`).
//!
//! **Where the metadata goes.** The caller's [`ExportMesh::extras`] (the job's parameters and
//! summary) is written, unchanged, as the **mesh's** `extras` (`meshes[0].extras`): that is the
//! object that viewers attach to the mesh they show (three.js `mesh.userData`, Blender custom
//! properties of the mesh data). A JSON `null` writes no `extras`. The **asset's** `extras`
//! (`asset.extras.cssm`) describes the file itself: what each custom attribute means, the colour
//! map, and how many non-finite input values were replaced. `asset.generator` is
//! `"cssm <crate version>"`.
//!
//! **Colour map.** `COLOR_0 = heat_color(t)` with `t = clamp(log2(qc), 0, 1)`: conformal
//! vertices (`qc = 1`) are blue, `qc ≥ 2` ([`QC_COLOR_SATURATION`]) is red, through cyan, green
//! and yellow. The map is Google's Turbo (polynomial approximation) on [`TURBO_RANGE`],
//! converted from sRGB to linear RGB because glTF vertex colours are linear.
//!
//! **Non-finite values.** The glTF validator rejects NaN and infinity, and so would most PLY
//! tools: every non-finite number (and every finite `f64` that overflows `f32`) is written as 0,
//! and the count is recorded (`asset.extras.cssm.nonFiniteValuesReplaced`, a PLY and an OBJ
//! comment). [`ExportMesh::non_finite_count`] gives the same count beforehand.
//!
//! **Morph sequences** ([`glb_morph_sequence`]): the base mesh as above plus one morph target
//! per frame (`POSITION` and `NORMAL` displacements from the base, with `min`/`max` on the
//! positions), `mesh.weights` all 0, `meshes[0].extras.targetNames` = `["frame_1", ...]`, and
//! one animation (`"morph"`) on the node's `weights`: keyframe 0 at t = 0 shows the base mesh,
//! keyframe k at `k·seconds_per_frame` shows frame k alone (weight 1 on target k).
//!
//! The JSON is built with the `gltf-json` crate; it could express everything needed here.
//!
//! Every `.glb` this module writes is checked in the tests by the Khronos glTF Validator
//! (`node tools/gltf-validator/validate.mjs FILE.glb`; install once with
//! `npm ci --prefix tools/gltf-validator`).
//!
//! # Files
//!
//! * this file: [`ExportMesh`], [`WriteError`] and the preparation every writer shares
//!   (checks, non-finite values replaced, normals, colours).
//! * `color.rs`: the `COLOR_0` heat map ([`heat_color`], [`qc_color`]).
//! * `glb.rs`: the glTF binary builder, morph sequences included.
//! * `ply_obj.rs`: the PLY and OBJ writers.

mod color;
mod glb;
mod ply_obj;
#[cfg(test)]
mod test_support;

pub use color::{heat_color, qc_color, qc_heat_t, QC_COLOR_SATURATION, TURBO_RANGE};
pub use glb::{
    glb_bytes, glb_morph_sequence, glb_morph_sequence_with, write_glb, MorphInterpolation,
};
pub use ply_obj::{write_obj, write_ply};

use glam::DVec3;
use serde_json::Value;

/// `asset.generator` of every glTF file written here.
pub const GENERATOR: &str = concat!("cssm ", env!("CARGO_PKG_VERSION"));

/// Everything a writer needs; positions in the cloud's original coordinates.
///
/// `sphere`, `log_m` and `qc` have one entry per vertex, or are empty (the attribute, or PLY
/// property, is then left out; an empty `qc` also leaves out `COLOR_0`).
#[derive(Clone, Debug)]
pub struct ExportMesh<'a> {
    pub positions: &'a [DVec3],
    /// CCW seen from outside.
    pub triangles: &'a [[u32; 3]],
    /// Each vertex's position on the unit sphere (the network position n_i).
    pub sphere: &'a [DVec3],
    /// Per-vertex log M_i (SPEC §5).
    pub log_m: &'a [f64],
    /// Per-vertex mean quasi-conformal distortion (>= 1).
    pub qc: &'a [f64],
    /// Each vertex under the mesh's own conformal sphere map, and that map's per-vertex
    /// quasi-conformal distortion.
    pub sphere_conformal: &'a [DVec3],
    pub qc_conformal: &'a [f64],
    /// Each vertex's distance to the nearest input point (original units).
    pub distance: &'a [f64],
    /// Parameters + summary; goes to the glTF mesh's `extras` (and an OBJ comment).
    pub extras: Value,
}

/// Why a mesh could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("I/O error while writing the mesh: {0}")]
    Io(#[from] std::io::Error),
    #[error("cannot serialize the glTF JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("invalid mesh for export: {0}")]
    InvalidMesh(String),
    #[error("mesh too large for the format: {0}")]
    TooLarge(String),
}

impl<'a> ExportMesh<'a> {
    /// Checks the sizes and the indices: every per-vertex slice has `positions.len()` entries
    /// (or none), every index is below `positions.len()`.
    pub fn check(&self) -> Result<(), WriteError> {
        let v = self.positions.len();
        for (name, len) in [
            ("sphere", self.sphere.len()),
            ("log_m", self.log_m.len()),
            ("qc", self.qc.len()),
            ("sphere_conformal", self.sphere_conformal.len()),
            ("qc_conformal", self.qc_conformal.len()),
            ("distance", self.distance.len()),
        ] {
            if len != 0 && len != v {
                return Err(WriteError::InvalidMesh(format!(
                    "{name} has {len} entries but there are {v} vertices"
                )));
            }
        }
        if v > u32::MAX as usize {
            return Err(WriteError::TooLarge(format!("{v} vertices")));
        }
        for (t, tri) in self.triangles.iter().enumerate() {
            if let Some(&i) = tri.iter().find(|&&i| i as usize >= v) {
                return Err(WriteError::InvalidMesh(format!(
                    "triangle {t} uses vertex {i} but there are only {v} vertices"
                )));
            }
        }
        Ok(())
    }

    /// How many numbers the writers will replace by 0 because they are not finite (or
    /// overflow `f32`): positions, sphere positions, `qc` and `log_m`.
    pub fn non_finite_count(&self) -> usize {
        let bad = |x: f64| !(x as f32).is_finite();
        let bad3 = |p: &DVec3| p.to_array().iter().filter(|&&x| bad(x)).count();
        self.positions.iter().map(bad3).sum::<usize>()
            + self.sphere.iter().map(bad3).sum::<usize>()
            + self.log_m.iter().filter(|&&x| bad(x)).count()
            + self.qc.iter().filter(|&&x| bad(x)).count()
            + self.sphere_conformal.iter().map(bad3).sum::<usize>()
            + self.qc_conformal.iter().filter(|&&x| bad(x)).count()
            + self.distance.iter().filter(|&&x| bad(x)).count()
    }
}

// ---------------------------------------------------------------------------------------------
// Shared helpers
// ---------------------------------------------------------------------------------------------

/// Counts and replaces the values that may not reach a file.
#[derive(Default)]
struct Sanitizer {
    replaced: usize,
}

impl Sanitizer {
    fn f64(&mut self, x: f64) -> f64 {
        if (x as f32).is_finite() {
            x
        } else {
            self.replaced += 1;
            0.0
        }
    }
    fn f32(&mut self, x: f64) -> f32 {
        self.f64(x) as f32
    }
    fn dvec3(&mut self, p: DVec3) -> DVec3 {
        DVec3::new(self.f64(p.x), self.f64(p.y), self.f64(p.z))
    }
    fn vec3(&mut self, p: DVec3) -> [f32; 3] {
        [self.f32(p.x), self.f32(p.y), self.f32(p.z)]
    }
}

/// The per-vertex data every writer needs, already free of non-finite values.
struct Prepared {
    /// Positions in f64 (non-finite ones replaced by 0) for OBJ and for the normals.
    pos64: Vec<DVec3>,
    pos: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    sphere: Option<Vec<[f32; 3]>>,
    qc: Option<Vec<f32>>,
    log_m: Option<Vec<f32>>,
    sphere_conformal: Option<Vec<[f32; 3]>>,
    qc_conformal: Option<Vec<f32>>,
    distance: Option<Vec<f32>>,
    colors: Option<Vec<[f32; 3]>>,
    replaced: usize,
}

fn prepare(mesh: &ExportMesh) -> Result<Prepared, WriteError> {
    mesh.check()?;
    let mut s = Sanitizer::default();
    let pos64: Vec<DVec3> = mesh.positions.iter().map(|&p| s.dvec3(p)).collect();
    let pos = pos64.iter().map(|p| p.as_vec3().to_array()).collect();
    let normals = vertex_normals(&pos64, mesh.triangles)
        .into_iter()
        .map(unit_f32)
        .collect();
    let sphere = (!mesh.sphere.is_empty())
        .then(|| mesh.sphere.iter().map(|&p| s.vec3(p)).collect::<Vec<_>>());
    let qc = (!mesh.qc.is_empty()).then(|| mesh.qc.iter().map(|&x| s.f32(x)).collect::<Vec<_>>());
    let log_m =
        (!mesh.log_m.is_empty()).then(|| mesh.log_m.iter().map(|&x| s.f32(x)).collect::<Vec<_>>());
    let sphere_conformal = (!mesh.sphere_conformal.is_empty()).then(|| {
        mesh.sphere_conformal
            .iter()
            .map(|&p| s.vec3(p))
            .collect::<Vec<_>>()
    });
    let qc_conformal = (!mesh.qc_conformal.is_empty()).then(|| {
        mesh.qc_conformal
            .iter()
            .map(|&x| s.f32(x))
            .collect::<Vec<_>>()
    });
    let distance = (!mesh.distance.is_empty())
        .then(|| mesh.distance.iter().map(|&x| s.f32(x)).collect::<Vec<_>>());
    let colors = qc
        .as_ref()
        .map(|qc| qc.iter().map(|&q| qc_color(q as f64)).collect::<Vec<_>>());
    Ok(Prepared {
        pos64,
        pos,
        normals,
        sphere,
        qc,
        log_m,
        sphere_conformal,
        qc_conformal,
        distance,
        colors,
        replaced: s.replaced,
    })
}

/// A unit-length f32 normal (normalized again after rounding, so that the glTF validator's
/// unit-length check holds to f32 precision).
fn unit_f32(n: DVec3) -> [f32; 3] {
    let v = n.as_vec3();
    let len = v.length();
    if len.is_finite() && len > 0.0 {
        (v / len).to_array()
    } else {
        [0.0, 0.0, 1.0]
    }
}

pub use crate::engine::geom::mesh::vertex_normals;

#[cfg(test)]
mod tests {
    use super::test_support::*;
    use super::*;

    #[test]
    fn optional_attributes_can_be_left_out() {
        let fx = Fixture::new(1);
        let mesh = ExportMesh {
            sphere: &[],
            log_m: &[],
            qc: &[],
            sphere_conformal: &[],
            qc_conformal: &[],
            distance: &[],
            extras: Value::Null,
            ..fx.mesh()
        };
        let bytes = glb_bytes(&mesh).unwrap();
        let dir = tempfile::tempdir().unwrap();
        assert_valid(&write_tmp(&dir, "bare.glb", &bytes));
        let doc = gltf::Gltf::from_slice(&bytes).unwrap();
        let m = doc.meshes().next().unwrap();
        assert!(m.extras().is_none());
        let prim = m.primitives().next().unwrap();
        let names: Vec<String> = prim.attributes().map(|(s, _)| s.to_string()).collect();
        assert_eq!(names.len(), 2, "{names:?}");
        let mut ply = Vec::new();
        write_ply(&mesh, &mut ply).unwrap();
        let parsed = parse_ply(&ply);
        assert_eq!(parsed.props, ["x", "y", "z", "nx", "ny", "nz"]);
    }

    #[test]
    fn non_finite_values_never_reach_the_files() {
        let mut fx = Fixture::new(1);
        fx.positions[0] = DVec3::new(f64::NAN, 1.0, 2.0);
        fx.positions[1] = DVec3::new(f64::INFINITY, 1e300, 0.0); // 1e300 overflows f32
        fx.sphere[2] = DVec3::splat(f64::NAN);
        fx.qc[3] = f64::NAN;
        fx.qc[4] = f64::INFINITY;
        fx.log_m[5] = f64::NEG_INFINITY;
        fx.log_m[6] = f64::NAN;
        let mesh = fx.mesh();
        assert_eq!(mesh.non_finite_count(), 3 + 3 + 2 + 2);

        let bytes = glb_bytes(&mesh).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let report = assert_valid(&write_tmp(&dir, "nan.glb", &bytes));
        assert_eq!(report["numErrors"], 0);
        let (doc, buffers, _) = gltf::import_slice(&bytes).unwrap();
        for a in doc.accessors() {
            if a.data_type() == gltf::accessor::DataType::F32 {
                assert!(read_f32s(a.clone(), &buffers).iter().all(|x| x.is_finite()));
            }
        }
        let info: Value =
            serde_json::from_str(doc.as_json().asset.extras.as_ref().unwrap().get()).unwrap();
        assert_eq!(info["cssm"]["nonFiniteValuesReplaced"], 10);
        let json_text = String::from_utf8_lossy(&bytes[20..]).to_string();
        assert!(!json_text.contains("NaN") && !json_text.contains("Infinity"));

        let frames = vec![fx.positions.iter().map(|p| *p * 2.0).collect::<Vec<_>>()];
        let morph = glb_morph_sequence(&mesh, &frames, 1.0).unwrap();
        assert_valid(&write_tmp(&dir, "nan-morph.glb", &morph));
        let (doc, buffers, _) = gltf::import_slice(&morph).unwrap();
        for a in doc.accessors() {
            if a.data_type() == gltf::accessor::DataType::F32 {
                assert!(read_f32s(a.clone(), &buffers).iter().all(|x| x.is_finite()));
            }
        }

        let mut ply = Vec::new();
        write_ply(&mesh, &mut ply).unwrap();
        let parsed = parse_ply(&ply);
        assert!(parsed.vertices.iter().flatten().all(|x| x.is_finite()));
        assert!(parsed
            .comments
            .iter()
            .any(|c| c.ends_with("replaced by 0: 10")));

        let mut obj = Vec::new();
        write_obj(&mesh, &mut obj).unwrap();
        let text = String::from_utf8(obj).unwrap().to_lowercase();
        assert!(!text.contains("nan") && !text.contains("inf"), "{text}");
    }

    #[test]
    fn bad_meshes_are_errors() {
        let fx = Fixture::new(0);
        let bad_tris = vec![[0, 1, 99]];
        let mesh = ExportMesh {
            triangles: &bad_tris,
            ..fx.mesh()
        };
        assert!(matches!(glb_bytes(&mesh), Err(WriteError::InvalidMesh(_))));
        assert!(write_ply(&mesh, &mut Vec::new()).is_err());
        assert!(write_obj(&mesh, &mut Vec::new()).is_err());
        let short_qc = vec![1.0; 3];
        let mesh = ExportMesh {
            qc: &short_qc,
            ..fx.mesh()
        };
        let err = glb_bytes(&mesh).unwrap_err();
        assert!(err.to_string().contains("qc"), "{err}");
        let mesh = ExportMesh {
            triangles: &[],
            ..fx.mesh()
        };
        assert!(glb_bytes(&mesh).is_err());
    }

    #[test]
    fn vertex_normals_are_unit_and_finite() {
        let (v, f) = icosphere(2);
        let n = vertex_normals(&v, &f);
        for (n, p) in n.iter().zip(&v) {
            assert!((n.length() - 1.0).abs() < 1e-12);
            assert!(n.dot(*p) > 0.99, "outward and nearly radial");
        }
        // Zero-area triangles, a lonely vertex, a NaN vertex, an out-of-range index.
        let pts = vec![
            DVec3::ZERO,
            DVec3::ZERO,
            DVec3::ZERO,
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::new(f64::NAN, 0.0, 0.0),
            DVec3::new(1e-150, 0.0, 0.0),
            DVec3::new(0.0, 1e-150, 0.0),
        ];
        let tris = vec![[0, 1, 2], [0, 3, 4], [0, 1, 77], [0, 5, 6]];
        let n = vertex_normals(&pts, &tris);
        assert_eq!(n.len(), pts.len());
        for n in &n {
            assert!(n.is_finite() && (n.length() - 1.0).abs() < 1e-12, "{n}");
        }
        // Tiny but proper triangle: its true normal (+Z), not a fallback.
        assert!((n[5] - DVec3::Z).length() < 1e-12, "{}", n[5]);
        // Area weighting: a big triangle outweighs a small one at the shared vertex.
        let pts = vec![
            DVec3::ZERO,
            DVec3::new(10.0, 0.0, 0.0),
            DVec3::new(0.0, 10.0, 0.0),
            DVec3::new(0.0, 0.0, 1.0),
        ];
        let n = vertex_normals(&pts, &[[0, 1, 2], [0, 3, 1]]);
        assert!(n[0].z > 0.99, "{}", n[0]);
    }
}

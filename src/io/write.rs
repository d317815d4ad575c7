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
//! | `_SPHERE_CONFORMAL` | f32 VEC3 | the vertex on the unit sphere under the mesh's own conformal map ([`sphere_conformal`](crate::engine::sphere_conformal)) |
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

use std::collections::BTreeMap;
use std::io::Write;

use glam::DVec3;
use gltf_json as json;
use json::validation::{Checked::Valid, USize64};
use json::Index;
use serde_json::{json as jsonv, Value};

/// `asset.generator` of every glTF file written here.
pub const GENERATOR: &str = concat!("cssm ", env!("CARGO_PKG_VERSION"));

/// The quasi-conformal distortion that gets the top (red) colour of the `COLOR_0` heat map;
/// `t = clamp(log(qc) / log(QC_COLOR_SATURATION), 0, 1)`.
pub const QC_COLOR_SATURATION: f64 = 2.0;

/// The part of the Turbo colormap that [`heat_color`] spans (t = 0 maps to the first number).
pub const TURBO_RANGE: (f64, f64) = (0.08, 0.90);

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

pub use crate::engine::normals::vertex_normals;

/// Colormap for `t` in 0..1, blue (0) through cyan, green, yellow to red (1): Google's Turbo
/// (A. Mikhailov 2019, polynomial approximation by R. Du), restricted to its part
/// [`TURBO_RANGE`] so that the ends are clearly blue and red (the full map starts near black
/// and ends in dark brown), then converted from sRGB to **linear** RGB (what glTF's `COLOR_0`
/// holds). Values outside 0..1 are clamped, NaN counts as 0. Every channel is in [0, 1].
pub fn heat_color(t: f64) -> [f32; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = TURBO_RANGE.0 + (TURBO_RANGE.1 - TURBO_RANGE.0) * t;
    let (x2, x3) = (x * x, x * x * x);
    let (x4, x5) = (x2 * x2, x2 * x3);
    let poly = |c: [f64; 6]| c[0] + c[1] * x + c[2] * x2 + c[3] * x3 + c[4] * x4 + c[5] * x5;
    let srgb = [
        poly([
            0.13572138,
            4.61539260,
            -42.66032258,
            132.13108234,
            -152.94239396,
            59.28637943,
        ]),
        poly([
            0.09140261,
            2.19418839,
            4.84296658,
            -14.18503333,
            4.27729857,
            2.82956604,
        ]),
        poly([
            0.10667330,
            12.64194608,
            -60.58204836,
            110.36276771,
            -89.90310912,
            27.34824973,
        ]),
    ];
    srgb.map(|c| srgb_to_linear(c.clamp(0.0, 1.0)) as f32)
}

fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// The heat-map parameter of a quasi-conformal distortion: `clamp(log(qc)/log(2), 0, 1)`
/// (0 for NaN or `qc <= 1`).
pub fn qc_heat_t(qc: f64) -> f64 {
    if qc.is_nan() || qc <= 1.0 {
        return 0.0;
    }
    (qc.ln() / QC_COLOR_SATURATION.ln()).clamp(0.0, 1.0)
}

/// `COLOR_0` of a vertex: `heat_color(qc_heat_t(qc))`.
pub fn qc_color(qc: f64) -> [f32; 3] {
    heat_color(qc_heat_t(qc))
}

/// The description of the file written to `asset.extras.cssm`.
fn export_info(replaced: usize, prep: &Prepared, morph_frames: Option<usize>) -> Value {
    let mut attributes = serde_json::Map::new();
    attributes.insert(
        "POSITION".into(),
        "vertex position in the input cloud's original coordinates".into(),
    );
    attributes.insert("NORMAL".into(), "area-weighted unit vertex normal".into());
    if prep.sphere.is_some() {
        attributes.insert(
            "_SPHERE".into(),
            "the vertex's position n_i on the unit sphere (conformal sphere map)".into(),
        );
    }
    if prep.qc.is_some() {
        attributes.insert(
            "_QC".into(),
            "mean quasi-conformal distortion s1/s2 of the vertex's triangles, network to mesh (1 = conformal)"
                .into(),
        );
        attributes.insert(
            "COLOR_0".into(),
            "heat map of _QC (linear RGB): turbo(0.08 + 0.82 * clamp(log2(qc), 0, 1))".into(),
        );
    }
    if prep.log_m.is_some() {
        attributes.insert(
            "_LOG_M".into(),
            "log M_i: sum of log K over the training steps in which the neuron was a relative synapse"
                .into(),
        );
    }
    if prep.sphere_conformal.is_some() {
        attributes.insert(
            "_SPHERE_CONFORMAL".into(),
            "the vertex on the unit sphere under the mesh's own conformal map (cotangent dipole, Möbius area centering, rotated onto _SPHERE)"
                .into(),
        );
    }
    if prep.qc_conformal.is_some() {
        attributes.insert(
            "_QC_CONFORMAL".into(),
            "mean quasi-conformal distortion s1/s2 of the vertex's triangles, mesh to _SPHERE_CONFORMAL (1 = conformal)"
                .into(),
        );
    }
    if prep.distance.is_some() {
        attributes.insert(
            "_DISTANCE".into(),
            "the vertex's distance to the nearest input point, in the cloud's units".into(),
        );
    }
    let mut info = jsonv!({
        "formatVersion": 1,
        "attributes": attributes,
        "colorMap": {
            "name": "turbo",
            "turboRange": [TURBO_RANGE.0, TURBO_RANGE.1],
            "attribute": "_QC",
            "t": "clamp(log(qc) / log(2), 0, 1)",
            "qcAtTop": QC_COLOR_SATURATION,
            "colorSpace": "linear",
        },
        "metadata": "meshes[0].extras holds the job's parameters and summary",
        "nonFiniteValuesReplaced": replaced,
    });
    if let Some(k) = morph_frames {
        info["morphTargets"] = jsonv!({
            "count": k,
            "meaning": "target k = displacement of snapshot frame k from the base mesh; animation 'morph' plays them in order"
        });
    }
    jsonv!({ "cssm": info })
}

fn raw(v: &Value) -> Result<Option<Box<serde_json::value::RawValue>>, WriteError> {
    if v.is_null() {
        return Ok(None);
    }
    Ok(Some(serde_json::value::to_raw_value(v)?))
}

// ---------------------------------------------------------------------------------------------
// glTF binary
// ---------------------------------------------------------------------------------------------

/// How the morph animation moves between keyframes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MorphInterpolation {
    /// Blend linearly from each frame to the next (a smooth morph).
    #[default]
    Linear,
    /// Show each frame for `seconds_per_frame`, then jump to the next.
    Step,
}

struct GlbBuilder {
    root: json::Root,
    bin: Vec<u8>,
}

impl GlbBuilder {
    fn new() -> Self {
        GlbBuilder {
            root: json::Root::default(),
            bin: Vec::new(),
        }
    }

    fn align(&mut self) {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
    }

    fn view(
        &mut self,
        bytes: &[u8],
        target: Option<json::buffer::Target>,
        name: &str,
    ) -> Index<json::buffer::View> {
        self.align();
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.root.push(json::buffer::View {
            buffer: Index::new(0),
            byte_length: USize64(bytes.len() as u64),
            byte_offset: Some(USize64(offset as u64)),
            byte_stride: None,
            name: Some(name.to_string()),
            target: target.map(Valid),
            extensions: None,
            extras: None,
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn accessor(
        &mut self,
        view: Index<json::buffer::View>,
        count: usize,
        component: json::accessor::ComponentType,
        type_: json::accessor::Type,
        min: Option<Value>,
        max: Option<Value>,
        name: &str,
    ) -> Index<json::Accessor> {
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64(count as u64),
            component_type: Valid(json::accessor::GenericComponentType(component)),
            extensions: None,
            extras: None,
            type_: Valid(type_),
            min,
            max,
            name: Some(name.to_string()),
            normalized: false,
            sparse: None,
        })
    }

    fn vec3(
        &mut self,
        data: &[[f32; 3]],
        name: &str,
        bounds: bool,
        target: Option<json::buffer::Target>,
    ) -> Index<json::Accessor> {
        let mut bytes = Vec::with_capacity(data.len() * 12);
        for v in data {
            for c in v {
                bytes.extend_from_slice(&c.to_le_bytes());
            }
        }
        let (min, max) = if bounds {
            let mut lo = [f32::INFINITY; 3];
            let mut hi = [f32::NEG_INFINITY; 3];
            for v in data {
                for k in 0..3 {
                    lo[k] = lo[k].min(v[k]);
                    hi[k] = hi[k].max(v[k]);
                }
            }
            (Some(jsonv!(lo)), Some(jsonv!(hi)))
        } else {
            (None, None)
        };
        let view = self.view(&bytes, target, name);
        self.accessor(
            view,
            data.len(),
            json::accessor::ComponentType::F32,
            json::accessor::Type::Vec3,
            min,
            max,
            name,
        )
    }

    fn scalar(
        &mut self,
        data: &[f32],
        name: &str,
        bounds: bool,
        target: Option<json::buffer::Target>,
    ) -> Index<json::Accessor> {
        let mut bytes = Vec::with_capacity(data.len() * 4);
        for c in data {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
        let (min, max) = if bounds {
            let lo = data.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = data.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            (Some(jsonv!([lo])), Some(jsonv!([hi])))
        } else {
            (None, None)
        };
        let view = self.view(&bytes, target, name);
        self.accessor(
            view,
            data.len(),
            json::accessor::ComponentType::F32,
            json::accessor::Type::Scalar,
            min,
            max,
            name,
        )
    }

    fn indices(&mut self, triangles: &[[u32; 3]]) -> Index<json::Accessor> {
        let mut bytes = Vec::with_capacity(triangles.len() * 12);
        for t in triangles {
            for i in t {
                bytes.extend_from_slice(&i.to_le_bytes());
            }
        }
        let view = self.view(
            &bytes,
            Some(json::buffer::Target::ElementArrayBuffer),
            "indices",
        );
        self.accessor(
            view,
            triangles.len() * 3,
            json::accessor::ComponentType::U32,
            json::accessor::Type::Scalar,
            None,
            None,
            "indices",
        )
    }

    /// Serializes the JSON and assembles the GLB container: 12-byte header, JSON chunk padded
    /// with spaces, BIN chunk padded with zeros, both to 4 bytes.
    fn finish(mut self) -> Result<Vec<u8>, WriteError> {
        self.align();
        if !self.bin.is_empty() {
            self.root.buffers = vec![json::Buffer {
                byte_length: USize64(self.bin.len() as u64),
                name: None,
                uri: None,
                extensions: None,
                extras: None,
            }];
        }
        let mut js = self.root.to_vec()?;
        while !js.len().is_multiple_of(4) {
            js.push(b' ');
        }
        let total = 12
            + 8
            + js.len()
            + if self.bin.is_empty() {
                0
            } else {
                8 + self.bin.len()
            };
        let total32 = u32::try_from(total)
            .map_err(|_| WriteError::TooLarge(format!("a GLB of {total} bytes exceeds 4 GiB")))?;
        let mut out = Vec::with_capacity(total);
        out.extend_from_slice(b"glTF");
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&total32.to_le_bytes());
        out.extend_from_slice(&(js.len() as u32).to_le_bytes());
        out.extend_from_slice(b"JSON");
        out.extend_from_slice(&js);
        if !self.bin.is_empty() {
            out.extend_from_slice(&(self.bin.len() as u32).to_le_bytes());
            out.extend_from_slice(b"BIN\0");
            out.extend_from_slice(&self.bin);
        }
        debug_assert_eq!(out.len(), total);
        Ok(out)
    }
}

struct Morph<'f> {
    frames: &'f [Vec<DVec3>],
    seconds_per_frame: f32,
    interpolation: MorphInterpolation,
}

fn build_glb(mesh: &ExportMesh, morph: Option<Morph>) -> Result<Vec<u8>, WriteError> {
    let prep = prepare(mesh)?;
    if prep.pos.is_empty() || mesh.triangles.is_empty() {
        return Err(WriteError::InvalidMesh(format!(
            "a glTF mesh needs at least one vertex and one triangle ({} vertices, {} triangles)",
            prep.pos.len(),
            mesh.triangles.len()
        )));
    }
    let n = prep.pos.len();
    let mut replaced = prep.replaced;
    let mut b = GlbBuilder::new();
    let array = Some(json::buffer::Target::ArrayBuffer);
    use json::mesh::Semantic;

    let mut attributes = BTreeMap::new();
    attributes.insert(
        Valid(Semantic::Positions),
        b.vec3(&prep.pos, "POSITION", true, array),
    );
    attributes.insert(
        Valid(Semantic::Normals),
        b.vec3(&prep.normals, "NORMAL", false, array),
    );
    if let Some(colors) = &prep.colors {
        attributes.insert(
            Valid(Semantic::Colors(0)),
            b.vec3(colors, "COLOR_0", false, array),
        );
    }
    if let Some(sphere) = &prep.sphere {
        attributes.insert(
            Valid(Semantic::Extras("SPHERE".into())),
            b.vec3(sphere, "_SPHERE", false, array),
        );
    }
    if let Some(qc) = &prep.qc {
        attributes.insert(
            Valid(Semantic::Extras("QC".into())),
            b.scalar(qc, "_QC", false, array),
        );
    }
    if let Some(log_m) = &prep.log_m {
        attributes.insert(
            Valid(Semantic::Extras("LOG_M".into())),
            b.scalar(log_m, "_LOG_M", false, array),
        );
    }
    if let Some(sphere) = &prep.sphere_conformal {
        attributes.insert(
            Valid(Semantic::Extras("SPHERE_CONFORMAL".into())),
            b.vec3(sphere, "_SPHERE_CONFORMAL", false, array),
        );
    }
    if let Some(qc) = &prep.qc_conformal {
        attributes.insert(
            Valid(Semantic::Extras("QC_CONFORMAL".into())),
            b.scalar(qc, "_QC_CONFORMAL", false, array),
        );
    }
    if let Some(d) = &prep.distance {
        attributes.insert(
            Valid(Semantic::Extras("DISTANCE".into())),
            b.scalar(d, "_DISTANCE", false, array),
        );
    }
    let indices = b.indices(mesh.triangles);

    let mut mesh_extras = mesh.extras.clone();
    let mut targets = None;
    let mut weights = None;
    let mut animation = None;
    if let Some(m) = &morph {
        let k = m.frames.len();
        if k == 0 {
            return Err(WriteError::InvalidMesh(
                "a morph sequence needs at least one frame".into(),
            ));
        }
        let spf = m.seconds_per_frame;
        if !(spf.is_finite() && spf > 0.0 && (spf * k as f32).is_finite()) {
            return Err(WriteError::InvalidMesh(format!(
                "seconds_per_frame must be positive and finite, got {spf}"
            )));
        }
        let mut list = Vec::with_capacity(k);
        let mut s = Sanitizer::default();
        for (f, frame) in m.frames.iter().enumerate() {
            if frame.len() != n {
                return Err(WriteError::InvalidMesh(format!(
                    "morph frame {} has {} vertices, the base mesh {n}",
                    f + 1,
                    frame.len()
                )));
            }
            let frame64: Vec<DVec3> = frame.iter().map(|&p| s.dvec3(p)).collect();
            let normals = vertex_normals(&frame64, mesh.triangles);
            let dpos: Vec<[f32; 3]> = frame64
                .iter()
                .zip(&prep.pos)
                .map(|(p, base)| {
                    let p = p.as_vec3().to_array();
                    // f32 difference of the f32 values, so base + delta is the f32 frame.
                    let d = [p[0] - base[0], p[1] - base[1], p[2] - base[2]];
                    d.map(|c| if c.is_finite() { c } else { 0.0 })
                })
                .collect();
            let dnorm: Vec<[f32; 3]> = normals
                .into_iter()
                .zip(&prep.normals)
                .map(|(nf, base)| {
                    let nf = unit_f32(nf);
                    [nf[0] - base[0], nf[1] - base[1], nf[2] - base[2]]
                })
                .collect();
            let name = format!("frame_{}", f + 1);
            let positions = b.vec3(&dpos, &format!("{name}/POSITION"), true, array);
            let normals = b.vec3(&dnorm, &format!("{name}/NORMAL"), false, array);
            list.push(json::mesh::MorphTarget {
                positions: Some(positions),
                normals: Some(normals),
                tangents: None,
            });
        }
        replaced += s.replaced;
        targets = Some(list);
        weights = Some(vec![0.0f32; k]);

        // Keyframe 0 (t = 0): the base mesh; keyframe j (t = j·spf): frame j alone.
        let times: Vec<f32> = (0..=k).map(|j| j as f32 * spf).collect();
        let mut w = vec![0.0f32; (k + 1) * k];
        for j in 1..=k {
            w[j * k + (j - 1)] = 1.0;
        }
        let input = b.scalar(&times, "morph/time", true, None);
        let output = b.scalar(&w, "morph/weights", false, None);
        animation = Some(json::Animation {
            extensions: None,
            extras: None,
            channels: vec![json::animation::Channel {
                sampler: Index::new(0),
                target: json::animation::Target {
                    extensions: None,
                    extras: None,
                    node: Index::new(0),
                    path: Valid(json::animation::Property::MorphTargetWeights),
                },
                extensions: None,
                extras: None,
            }],
            name: Some("morph".into()),
            samplers: vec![json::animation::Sampler {
                extensions: None,
                extras: None,
                input,
                interpolation: Valid(match m.interpolation {
                    MorphInterpolation::Linear => json::animation::Interpolation::Linear,
                    MorphInterpolation::Step => json::animation::Interpolation::Step,
                }),
                output,
            }],
        });

        let names: Vec<Value> = (1..=k).map(|j| Value::from(format!("frame_{j}"))).collect();
        mesh_extras = match mesh_extras {
            Value::Null => jsonv!({ "targetNames": names }),
            Value::Object(mut map) => {
                map.entry("targetNames").or_insert(Value::Array(names));
                Value::Object(map)
            }
            other => jsonv!({ "value": other, "targetNames": names }),
        };
    }

    let material = b.root.push(json::Material {
        name: Some("cssm-default".into()),
        pbr_metallic_roughness: json::material::PbrMetallicRoughness {
            base_color_factor: json::material::PbrBaseColorFactor([1.0, 1.0, 1.0, 1.0]),
            metallic_factor: json::material::StrengthFactor(0.0),
            roughness_factor: json::material::StrengthFactor(0.7),
            ..Default::default()
        },
        double_sided: false,
        ..Default::default()
    });
    let gl_mesh = b.root.push(json::Mesh {
        extensions: None,
        extras: raw(&mesh_extras)?,
        name: Some("cssm".into()),
        primitives: vec![json::mesh::Primitive {
            attributes,
            extensions: None,
            extras: None,
            indices: Some(indices),
            material: Some(material),
            mode: Valid(json::mesh::Mode::Triangles),
            targets,
        }],
        weights,
    });
    let node = b.root.push(json::Node {
        mesh: Some(gl_mesh),
        name: Some("cssm".into()),
        ..Default::default()
    });
    let scene = b.root.push(json::Scene {
        extensions: None,
        extras: None,
        name: Some("cssm".into()),
        nodes: vec![node],
    });
    b.root.scene = Some(scene);
    if let Some(a) = animation {
        b.root.push(a);
    }
    let morph_frames = morph.as_ref().map(|m| m.frames.len());
    b.root.asset = json::Asset {
        copyright: None,
        extensions: None,
        extras: raw(&export_info(replaced, &prep, morph_frames))?,
        generator: Some(GENERATOR.into()),
        min_version: None,
        version: "2.0".into(),
    };
    b.finish()
}

/// The mesh as a glTF 2.0 binary (`.glb`); see the module docs for its content.
pub fn glb_bytes(mesh: &ExportMesh) -> Result<Vec<u8>, WriteError> {
    build_glb(mesh, None)
}

/// Writes [`glb_bytes`] to `out`.
pub fn write_glb(mesh: &ExportMesh, out: &mut impl Write) -> Result<(), WriteError> {
    let bytes = glb_bytes(mesh)?;
    out.write_all(&bytes)?;
    out.flush()?;
    Ok(())
}

/// A morph sequence: `base` plus one morph target per frame (same topology, each frame one
/// position per base vertex, original coordinates) and one animation `"morph"` that plays them
/// in order, blending linearly from keyframe to keyframe (`seconds_per_frame` apart, starting
/// with the base mesh at t = 0).
pub fn glb_morph_sequence(
    base: &ExportMesh,
    frames: &[Vec<DVec3>],
    seconds_per_frame: f32,
) -> Result<Vec<u8>, WriteError> {
    glb_morph_sequence_with(base, frames, seconds_per_frame, MorphInterpolation::Linear)
}

/// [`glb_morph_sequence`] with a choice of keyframe interpolation.
pub fn glb_morph_sequence_with(
    base: &ExportMesh,
    frames: &[Vec<DVec3>],
    seconds_per_frame: f32,
    interpolation: MorphInterpolation,
) -> Result<Vec<u8>, WriteError> {
    build_glb(
        base,
        Some(Morph {
            frames,
            seconds_per_frame,
            interpolation,
        }),
    )
}

// ---------------------------------------------------------------------------------------------
// PLY and OBJ
// ---------------------------------------------------------------------------------------------

/// Binary little-endian PLY: `element vertex` with float properties `x y z nx ny nz`, then
/// `sx sy sz` (sphere position), `qc`, `log_m`, `cx cy cz` (the conformal sphere map) and
/// `qc_conformal` (each only when the mesh has it), and
/// `element face` with `property list uchar int vertex_indices`.
pub fn write_ply(mesh: &ExportMesh, out: &mut impl Write) -> Result<(), WriteError> {
    let prep = prepare(mesh)?;
    let n = prep.pos.len();
    if n > i32::MAX as usize {
        return Err(WriteError::TooLarge(format!(
            "{n} vertices do not fit PLY int indices"
        )));
    }
    let mut h = String::new();
    h.push_str("ply\nformat binary_little_endian 1.0\n");
    h.push_str(&format!("comment generated by {GENERATOR}\n"));
    h.push_str("comment positions in the input cloud's original coordinates, triangles CCW seen from outside\n");
    if prep.sphere.is_some() {
        h.push_str("comment sx sy sz: the vertex's position n_i on the unit sphere (conformal sphere map)\n");
    }
    if prep.qc.is_some() {
        h.push_str("comment qc: mean quasi-conformal distortion of the vertex (1 = conformal)\n");
    }
    if prep.log_m.is_some() {
        h.push_str("comment log_m: log M_i, the total non-conformality of neuron i\n");
    }
    if prep.sphere_conformal.is_some() {
        h.push_str(
            "comment cx cy cz: the vertex on the unit sphere under the mesh's own conformal map\n",
        );
    }
    if prep.qc_conformal.is_some() {
        h.push_str(
            "comment qc_conformal: that map's mean quasi-conformal distortion at the vertex\n",
        );
    }
    if prep.distance.is_some() {
        h.push_str("comment distance: the vertex's distance to the nearest input point\n");
    }
    h.push_str(&format!(
        "comment non-finite values replaced by 0: {}\n",
        prep.replaced
    ));
    h.push_str(&format!("element vertex {n}\n"));
    let mut props = vec!["x", "y", "z", "nx", "ny", "nz"];
    if prep.sphere.is_some() {
        props.extend(["sx", "sy", "sz"]);
    }
    if prep.qc.is_some() {
        props.push("qc");
    }
    if prep.log_m.is_some() {
        props.push("log_m");
    }
    if prep.sphere_conformal.is_some() {
        props.extend(["cx", "cy", "cz"]);
    }
    if prep.qc_conformal.is_some() {
        props.push("qc_conformal");
    }
    if prep.distance.is_some() {
        props.push("distance");
    }
    for p in &props {
        h.push_str(&format!("property float {p}\n"));
    }
    h.push_str(&format!("element face {}\n", mesh.triangles.len()));
    h.push_str("property list uchar int vertex_indices\nend_header\n");

    let mut w = std::io::BufWriter::new(out);
    w.write_all(h.as_bytes())?;
    let mut row: Vec<u8> = Vec::with_capacity(props.len() * 4);
    for i in 0..n {
        row.clear();
        let mut put = |x: f32| row.extend_from_slice(&x.to_le_bytes());
        prep.pos[i].into_iter().for_each(&mut put);
        prep.normals[i].into_iter().for_each(&mut put);
        if let Some(s) = &prep.sphere {
            s[i].into_iter().for_each(&mut put);
        }
        if let Some(q) = &prep.qc {
            put(q[i]);
        }
        if let Some(l) = &prep.log_m {
            put(l[i]);
        }
        if let Some(s) = &prep.sphere_conformal {
            s[i].into_iter().for_each(&mut put);
        }
        if let Some(q) = &prep.qc_conformal {
            put(q[i]);
        }
        if let Some(d) = &prep.distance {
            put(d[i]);
        }
        w.write_all(&row)?;
    }
    for t in mesh.triangles {
        let mut face = [0u8; 13];
        face[0] = 3;
        for (k, &i) in t.iter().enumerate() {
            face[1 + 4 * k..5 + 4 * k].copy_from_slice(&(i as i32).to_le_bytes());
        }
        w.write_all(&face)?;
    }
    w.flush()?;
    Ok(())
}

/// Wavefront OBJ: a comment header (generator, counts, the extras as one line of JSON), `v`
/// lines (full f64 precision, original coordinates), `vn` lines, and `f a//a b//b c//c`.
pub fn write_obj(mesh: &ExportMesh, out: &mut impl Write) -> Result<(), WriteError> {
    let prep = prepare(mesh)?;
    let mut w = std::io::BufWriter::new(out);
    writeln!(w, "# generated by {GENERATOR}")?;
    writeln!(
        w,
        "# {} vertices, {} triangles (counter-clockwise seen from outside), original coordinates",
        prep.pos.len(),
        mesh.triangles.len()
    )?;
    writeln!(w, "# non-finite values replaced by 0: {}", prep.replaced)?;
    if !mesh.extras.is_null() {
        // serde_json's compact form has no raw newlines, so this stays one comment line.
        writeln!(w, "# extras: {}", serde_json::to_string(&mesh.extras)?)?;
    }
    writeln!(w, "o cssm")?;
    for p in &prep.pos64 {
        writeln!(w, "v {} {} {}", p.x, p.y, p.z)?;
    }
    for n in &prep.normals {
        writeln!(w, "vn {} {} {}", n[0], n[1], n[2])?;
    }
    for t in mesh.triangles {
        let [a, b, c] = t.map(|i| i as u64 + 1);
        writeln!(w, "f {a}//{a} {b}//{b} {c}//{c}")?;
    }
    w.flush()?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::{Path, PathBuf};

    /// Runs the Khronos glTF Validator (`node tools/gltf-validator/validate.mjs FILE`) and returns
    /// its one-line JSON summary. Panics, never skips, when node or the npm module is missing.
    /// `CSSM_GLTF_VALIDATOR` may point at another copy of validate.mjs.
    fn validate_with_khronos(path: &Path) -> Value {
        crate::gltf_validator::validate(path).unwrap_or_else(|e| panic!("{e}"))
    }

    fn assert_valid(path: &Path) -> Value {
        let report = validate_with_khronos(path);
        for m in report["messages"].as_array().unwrap() {
            eprintln!("glTF validator on {}: {m}", path.display());
        }
        assert_eq!(report["numErrors"], 0, "glTF validator errors: {report:#}");
        report
    }

    /// An icosphere (subdivided icosahedron, CCW from outside).
    fn icosphere(subdivisions: usize) -> (Vec<DVec3>, Vec<[u32; 3]>) {
        let t = (1.0 + 5f64.sqrt()) / 2.0;
        let mut v: Vec<DVec3> = [
            [-1.0, t, 0.0],
            [1.0, t, 0.0],
            [-1.0, -t, 0.0],
            [1.0, -t, 0.0],
            [0.0, -1.0, t],
            [0.0, 1.0, t],
            [0.0, -1.0, -t],
            [0.0, 1.0, -t],
            [t, 0.0, -1.0],
            [t, 0.0, 1.0],
            [-t, 0.0, -1.0],
            [-t, 0.0, 1.0],
        ]
        .iter()
        .map(|&a| DVec3::from_array(a).normalize())
        .collect();
        let mut f: Vec<[u32; 3]> = vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        for _ in 0..subdivisions {
            let mut mid = std::collections::HashMap::new();
            let mut nf = Vec::with_capacity(f.len() * 4);
            let mut midpoint = |a: u32, b: u32, v: &mut Vec<DVec3>| {
                *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    v.push(((v[a as usize] + v[b as usize]) / 2.0).normalize());
                    (v.len() - 1) as u32
                })
            };
            for &[a, b, c] in &f {
                let ab = midpoint(a, b, &mut v);
                let bc = midpoint(b, c, &mut v);
                let ca = midpoint(c, a, &mut v);
                nf.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            f = nf;
        }
        (v, f)
    }

    struct Fixture {
        positions: Vec<DVec3>,
        triangles: Vec<[u32; 3]>,
        sphere: Vec<DVec3>,
        log_m: Vec<f64>,
        qc: Vec<f64>,
        sphere_conformal: Vec<DVec3>,
        qc_conformal: Vec<f64>,
        distance: Vec<f64>,
        extras: Value,
    }

    impl Fixture {
        fn new(subdivisions: usize) -> Self {
            let (sphere, triangles) = icosphere(subdivisions);
            // An ellipsoid, off-centre, in "original" units: a squashed, bumpy head.
            let positions = sphere
                .iter()
                .map(|n| {
                    let bump = 1.0 + 0.1 * (3.0 * n.x).sin() * (2.0 * n.y).cos();
                    DVec3::new(120.0 * n.x, 80.0 * n.y, 95.0 * n.z) * bump
                        + DVec3::new(10.0, -250.0, 3.5)
                })
                .collect();
            let qc = sphere
                .iter()
                .map(|n| 1.0 + 1.5 * (n.z * 0.5 + 0.5))
                .collect();
            let log_m = sphere.iter().map(|n| -0.25 + n.x * n.y).collect();
            let sphere_conformal = sphere.iter().map(|n| DVec3::new(n.y, n.z, n.x)).collect();
            let qc_conformal = sphere.iter().map(|n| 1.0 + 0.05 * n.x.abs()).collect();
            let distance = sphere.iter().map(|n| 0.01 + 0.002 * n.y.abs()).collect();
            let extras = jsonv!({
                "parameters": {"method": "cssm", "frequency": 4, "epochs": 80,
                               "alpha": [0.01, 0.001], "sigma": [0.3, 0.1], "seed": 7},
                "summary": {"Q_total": 1.0003, "K_total": 1.00001, "qc_mean": 1.12,
                            "unit": "original", "note": "line1\nline2 \"quoted\""},
            });
            Fixture {
                positions,
                triangles,
                sphere,
                log_m,
                qc,
                sphere_conformal,
                qc_conformal,
                distance,
                extras,
            }
        }
        fn mesh(&self) -> ExportMesh<'_> {
            ExportMesh {
                positions: &self.positions,
                triangles: &self.triangles,
                sphere: &self.sphere,
                log_m: &self.log_m,
                qc: &self.qc,
                sphere_conformal: &self.sphere_conformal,
                qc_conformal: &self.qc_conformal,
                distance: &self.distance,
                extras: self.extras.clone(),
            }
        }
    }

    fn write_tmp(dir: &tempfile::TempDir, name: &str, bytes: &[u8]) -> PathBuf {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    }

    fn read_f32s(accessor: gltf::Accessor, buffers: &[gltf::buffer::Data]) -> Vec<f32> {
        let view = accessor.view().unwrap();
        let buf = &buffers[view.buffer().index()];
        let start = view.offset() + accessor.offset();
        let comps = accessor.dimensions().multiplicity();
        let len = accessor.count() * comps * 4;
        buf[start..start + len]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }

    fn attr<'a>(prim: &gltf::Primitive<'a>, name: &str) -> gltf::Accessor<'a> {
        let sem = match name.strip_prefix('_') {
            Some(rest) => gltf::Semantic::Extras(rest.to_string()),
            None => panic!("not custom"),
        };
        prim.get(&sem)
            .unwrap_or_else(|| panic!("missing attribute {name}"))
    }

    #[test]
    fn glb_passes_khronos_validator() {
        let fx = Fixture::new(2);
        assert_eq!(fx.positions.len(), 162);
        let bytes = glb_bytes(&fx.mesh()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = write_tmp(&dir, "mesh.glb", &bytes);
        let report = assert_valid(&path);
        assert_eq!(report["numWarnings"], 0, "{report:#}");
        // write_glb writes the same bytes.
        let mut v = Vec::new();
        write_glb(&fx.mesh(), &mut v).unwrap();
        assert_eq!(v, bytes);
    }

    #[test]
    fn validator_harness_reports_errors() {
        // The harness must see real problems, so a test that passes means something.
        let fx = Fixture::new(1);
        let mut bytes = glb_bytes(&fx.mesh()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        // Break the total length in the header.
        let bad_len = (bytes.len() as u32 + 4).to_le_bytes();
        bytes[8..12].copy_from_slice(&bad_len);
        let path = write_tmp(&dir, "broken.glb", &bytes);
        let report = validate_with_khronos(&path);
        assert!(report["numErrors"].as_u64().unwrap() > 0, "{report:#}");
        // An index out of range, patched into the BIN chunk, is an error too.
        let mut bytes = glb_bytes(&fx.mesh()).unwrap();
        let doc = gltf::Gltf::from_slice(&bytes).unwrap();
        let idx = doc
            .meshes()
            .next()
            .unwrap()
            .primitives()
            .next()
            .unwrap()
            .indices()
            .unwrap();
        let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        let bin_start = 12 + 8 + json_len + 8;
        let at = bin_start + idx.view().unwrap().offset();
        bytes[at..at + 4].copy_from_slice(&100_000u32.to_le_bytes());
        let path = write_tmp(&dir, "bad-index.glb", &bytes);
        let report = validate_with_khronos(&path);
        assert!(report["numErrors"].as_u64().unwrap() > 0, "{report:#}");
    }

    #[test]
    fn glb_layout_is_aligned_and_padded() {
        let fx = Fixture::new(1);
        let bytes = glb_bytes(&fx.mesh()).unwrap();
        assert_eq!(&bytes[0..4], b"glTF");
        assert_eq!(u32::from_le_bytes(bytes[4..8].try_into().unwrap()), 2);
        assert_eq!(
            u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize,
            bytes.len()
        );
        let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        assert_eq!(&bytes[16..20], b"JSON");
        assert_eq!(json_len % 4, 0);
        let js = &bytes[20..20 + json_len];
        let trimmed = std::str::from_utf8(js).unwrap().trim_end_matches(' ');
        assert!(json_len - trimmed.len() < 4);
        let root: Value = serde_json::from_str(trimmed).unwrap();
        let bin_hdr = 20 + json_len;
        let bin_len = u32::from_le_bytes(bytes[bin_hdr..bin_hdr + 4].try_into().unwrap()) as usize;
        assert_eq!(&bytes[bin_hdr + 4..bin_hdr + 8], b"BIN\0");
        assert_eq!(bin_len % 4, 0);
        assert_eq!(bin_hdr + 8 + bin_len, bytes.len());
        assert!(root["buffers"][0]["byteLength"].as_u64().unwrap() as usize <= bin_len);
        for v in root["bufferViews"].as_array().unwrap() {
            assert_eq!(v["byteOffset"].as_u64().unwrap() % 4, 0, "{v}");
        }
        assert_eq!(root["asset"]["version"], "2.0");
        assert_eq!(root["asset"]["generator"], GENERATOR);
        assert!(GENERATOR.starts_with("cssm "));
        let prim = &root["meshes"][0]["primitives"][0];
        assert_eq!(prim["mode"].as_u64().unwrap_or(4), 4);
        let idx = &root["accessors"][prim["indices"].as_u64().unwrap() as usize];
        assert_eq!(idx["componentType"], 5125);
        let idx_view = &root["bufferViews"][idx["bufferView"].as_u64().unwrap() as usize];
        assert_eq!(idx_view["target"], 34963);
        for name in [
            "POSITION",
            "NORMAL",
            "COLOR_0",
            "_SPHERE",
            "_QC",
            "_LOG_M",
            "_SPHERE_CONFORMAL",
            "_QC_CONFORMAL",
            "_DISTANCE",
        ] {
            let a = &root["accessors"][prim["attributes"][name].as_u64().unwrap() as usize];
            assert_eq!(a["componentType"], 5126, "{name}");
            let view = &root["bufferViews"][a["bufferView"].as_u64().unwrap() as usize];
            assert_eq!(view["target"], 34962, "{name}");
            let ty = if name.starts_with("_Q") || name == "_LOG_M" || name == "_DISTANCE" {
                "SCALAR"
            } else {
                "VEC3"
            };
            assert_eq!(a["type"], ty, "{name}");
        }
        let pos = &root["accessors"][prim["attributes"]["POSITION"].as_u64().unwrap() as usize];
        assert!(pos["min"].is_array() && pos["max"].is_array());
        let mat = &root["materials"][prim["material"].as_u64().unwrap() as usize];
        assert!(mat["pbrMetallicRoughness"].is_object());
        assert_ne!(mat["doubleSided"], true);
        assert_eq!(
            root["scenes"][root["scene"].as_u64().unwrap() as usize]["nodes"][0],
            0
        );
        assert_eq!(root["nodes"][0]["mesh"], 0);
        assert_eq!(
            root["asset"]["extras"]["cssm"]["nonFiniteValuesReplaced"],
            0
        );
    }

    #[test]
    fn glb_round_trips_through_the_gltf_crate() {
        let fx = Fixture::new(2);
        let bytes = glb_bytes(&fx.mesh()).unwrap();
        let (doc, buffers, _) = gltf::import_slice(&bytes).unwrap();
        assert_eq!(doc.meshes().count(), 1);
        let gmesh = doc.meshes().next().unwrap();
        let extras: Value = serde_json::from_str(gmesh.extras().as_ref().unwrap().get()).unwrap();
        assert_eq!(extras, fx.extras);
        let prim = gmesh.primitives().next().unwrap();
        assert_eq!(prim.mode(), gltf::mesh::Mode::Triangles);
        let reader = prim.reader(|b| Some(&buffers[b.index()]));
        let pos: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
        assert_eq!(pos.len(), fx.positions.len());
        for (p, q) in pos.iter().zip(&fx.positions) {
            assert_eq!(*p, q.as_vec3().to_array());
        }
        let idx: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
        let want: Vec<u32> = fx.triangles.iter().flatten().copied().collect();
        assert_eq!(idx, want);
        let normals: Vec<[f32; 3]> = reader.read_normals().unwrap().collect();
        for (n, p) in normals.iter().zip(&fx.sphere) {
            let n = glam::Vec3::from_array(*n);
            assert!((n.length() - 1.0).abs() < 1e-6);
            assert!(n.dot(p.as_vec3()) > 0.8, "normal points outwards");
        }
        let colors: Vec<[f32; 3]> = reader.read_colors(0).unwrap().into_rgb_f32().collect();
        for (c, &q) in colors.iter().zip(&fx.qc) {
            assert_eq!(*c, qc_color(q as f32 as f64));
        }
        let sphere = read_f32s(attr(&prim, "_SPHERE"), &buffers);
        for (s, n) in sphere.chunks_exact(3).zip(&fx.sphere) {
            assert_eq!(s, n.as_vec3().to_array());
        }
        let qc = read_f32s(attr(&prim, "_QC"), &buffers);
        assert_eq!(qc, fx.qc.iter().map(|&x| x as f32).collect::<Vec<_>>());
        let log_m = read_f32s(attr(&prim, "_LOG_M"), &buffers);
        assert_eq!(
            log_m,
            fx.log_m.iter().map(|&x| x as f32).collect::<Vec<_>>()
        );
        let gen = doc.as_json().asset.generator.clone().unwrap();
        assert_eq!(gen, GENERATOR);
        let info: Value =
            serde_json::from_str(doc.as_json().asset.extras.as_ref().unwrap().get()).unwrap();
        assert!(info["cssm"]["attributes"]["_SPHERE"].is_string());
    }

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
    fn morph_sequence_passes_validator_and_reads_back() {
        let fx = Fixture::new(2);
        let frames: Vec<Vec<DVec3>> = (1..=3)
            .map(|k| {
                let s = 1.0 + 0.1 * k as f64;
                fx.positions
                    .iter()
                    .map(|p| *p * s + DVec3::X * k as f64)
                    .collect()
            })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        for (name, interp) in [
            ("morph-linear.glb", MorphInterpolation::Linear),
            ("morph-step.glb", MorphInterpolation::Step),
        ] {
            let bytes = glb_morph_sequence_with(&fx.mesh(), &frames, 0.5, interp).unwrap();
            let report = assert_valid(&write_tmp(&dir, name, &bytes));
            assert_eq!(report["numWarnings"], 0, "{report:#}");

            let (doc, buffers, _) = gltf::import_slice(&bytes).unwrap();
            let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
            let reader = prim.reader(|b| Some(&buffers[b.index()]));
            let base: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
            let targets: Vec<_> = reader.read_morph_targets().collect();
            assert_eq!(targets.len(), 3);
            for (k, (dpos, dnorm, _)) in targets.into_iter().enumerate() {
                let dpos: Vec<[f32; 3]> = dpos.unwrap().collect();
                assert!(dnorm.is_some());
                for ((b, d), want) in base.iter().zip(&dpos).zip(&frames[k]) {
                    for c in 0..3 {
                        let got = b[c] + d[c];
                        let w = want.to_array()[c] as f32;
                        assert!((got - w).abs() <= 1e-4 * w.abs().max(1.0), "{got} vs {w}");
                    }
                }
            }
            let anim = doc.animations().next().unwrap();
            let ch = anim.channels().next().unwrap();
            assert_eq!(
                ch.target().property(),
                gltf::animation::Property::MorphTargetWeights
            );
            let want_interp = match interp {
                MorphInterpolation::Linear => gltf::animation::Interpolation::Linear,
                MorphInterpolation::Step => gltf::animation::Interpolation::Step,
            };
            assert_eq!(ch.sampler().interpolation(), want_interp);
            let r = ch.reader(|b| Some(&buffers[b.index()]));
            let times: Vec<f32> = r.read_inputs().unwrap().collect();
            assert_eq!(times, [0.0, 0.5, 1.0, 1.5]);
            let w: Vec<f32> = match r.read_outputs().unwrap() {
                gltf::animation::util::ReadOutputs::MorphTargetWeights(w) => w.into_f32().collect(),
                _ => panic!("not weights"),
            };
            assert_eq!(w.len(), 4 * 3);
            assert_eq!(&w[0..3], [0.0, 0.0, 0.0]);
            assert_eq!(&w[3..6], [1.0, 0.0, 0.0]);
            assert_eq!(&w[9..12], [0.0, 0.0, 1.0]);
            let extras: Value = serde_json::from_str(
                doc.meshes()
                    .next()
                    .unwrap()
                    .extras()
                    .as_ref()
                    .unwrap()
                    .get(),
            )
            .unwrap();
            assert_eq!(
                extras["targetNames"],
                jsonv!(["frame_1", "frame_2", "frame_3"])
            );
            assert_eq!(extras["parameters"], fx.extras["parameters"]);
        }
        // Bad input is an error, not a broken file.
        assert!(glb_morph_sequence(&fx.mesh(), &[], 1.0).is_err());
        assert!(glb_morph_sequence(&fx.mesh(), &frames, 0.0).is_err());
        assert!(glb_morph_sequence(&fx.mesh(), &frames, f32::NAN).is_err());
        let short = vec![fx.positions[..10].to_vec()];
        assert!(glb_morph_sequence(&fx.mesh(), &short, 1.0).is_err());
    }

    struct Ply {
        props: Vec<String>,
        comments: Vec<String>,
        vertices: Vec<Vec<f32>>,
        faces: Vec<Vec<i32>>,
    }

    /// A tiny reader for what write_ply writes (binary little endian, float vertex properties,
    /// uchar/int face lists).
    fn parse_ply(bytes: &[u8]) -> Ply {
        let end = b"end_header\n";
        let hdr_end = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
        let header = std::str::from_utf8(&bytes[..hdr_end]).unwrap();
        let mut lines = header.lines();
        assert_eq!(lines.next(), Some("ply"));
        assert_eq!(lines.next(), Some("format binary_little_endian 1.0"));
        let (mut nv, mut nf) = (0usize, 0usize);
        let mut props = Vec::new();
        let mut comments = Vec::new();
        let mut element = "";
        for line in lines {
            let parts: Vec<&str> = line.split_whitespace().collect();
            match parts[0] {
                "comment" => comments.push(line["comment ".len()..].to_string()),
                "element" => {
                    element = if parts[1] == "vertex" {
                        "vertex"
                    } else {
                        "face"
                    };
                    let n = parts[2].parse().unwrap();
                    if element == "vertex" {
                        nv = n
                    } else {
                        assert_eq!(parts[1], "face");
                        nf = n
                    }
                }
                "property" if element == "vertex" => {
                    assert_eq!(parts[1], "float");
                    props.push(parts[2].to_string());
                }
                "property" => assert_eq!(&parts[1..], ["list", "uchar", "int", "vertex_indices"]),
                "end_header" => {}
                other => panic!("unexpected header line {other}"),
            }
        }
        let mut at = hdr_end;
        let mut vertices = Vec::new();
        for _ in 0..nv {
            let row = (0..props.len())
                .map(|k| {
                    let s = at + 4 * k;
                    f32::from_le_bytes(bytes[s..s + 4].try_into().unwrap())
                })
                .collect();
            at += 4 * props.len();
            vertices.push(row);
        }
        let mut faces = Vec::new();
        for _ in 0..nf {
            let n = bytes[at] as usize;
            at += 1;
            let f = (0..n)
                .map(|k| {
                    let s = at + 4 * k;
                    i32::from_le_bytes(bytes[s..s + 4].try_into().unwrap())
                })
                .collect();
            at += 4 * n;
            faces.push(f);
        }
        assert_eq!(at, bytes.len(), "trailing bytes after the faces");
        Ply {
            props,
            comments,
            vertices,
            faces,
        }
    }

    #[test]
    fn ply_reads_back() {
        let fx = Fixture::new(2);
        let mut bytes = Vec::new();
        write_ply(&fx.mesh(), &mut bytes).unwrap();
        let ply = parse_ply(&bytes);
        assert_eq!(
            ply.props,
            [
                "x",
                "y",
                "z",
                "nx",
                "ny",
                "nz",
                "sx",
                "sy",
                "sz",
                "qc",
                "log_m",
                "cx",
                "cy",
                "cz",
                "qc_conformal",
                "distance"
            ]
        );
        assert!(ply.comments.iter().any(|c| c.contains(GENERATOR)));
        assert_eq!(ply.vertices.len(), fx.positions.len());
        for (i, row) in ply.vertices.iter().enumerate() {
            assert_eq!(&row[0..3], fx.positions[i].as_vec3().to_array());
            let n = glam::Vec3::new(row[3], row[4], row[5]);
            assert!((n.length() - 1.0).abs() < 1e-6);
            assert_eq!(&row[6..9], fx.sphere[i].as_vec3().to_array());
            assert_eq!(row[9], fx.qc[i] as f32);
            assert_eq!(row[10], fx.log_m[i] as f32);
            assert_eq!(&row[11..14], fx.sphere_conformal[i].as_vec3().to_array());
            assert_eq!(row[14], fx.qc_conformal[i] as f32);
            assert_eq!(row[15], fx.distance[i] as f32);
        }
        let want: Vec<Vec<i32>> = fx
            .triangles
            .iter()
            .map(|t| t.iter().map(|&i| i as i32).collect())
            .collect();
        assert_eq!(ply.faces, want);
    }

    #[test]
    fn obj_has_v_vn_and_f_lines() {
        let fx = Fixture::new(2);
        let mut bytes = Vec::new();
        write_obj(&fx.mesh(), &mut bytes).unwrap();
        let text = String::from_utf8(bytes).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert!(lines[0].starts_with("# generated by cssm "));
        let extras_line = lines.iter().find(|l| l.starts_with("# extras: ")).unwrap();
        let extras: Value = serde_json::from_str(&extras_line["# extras: ".len()..]).unwrap();
        assert_eq!(extras, fx.extras);
        let v: Vec<DVec3> = lines
            .iter()
            .filter_map(|l| l.strip_prefix("v "))
            .map(|l| {
                let c: Vec<f64> = l.split(' ').map(|x| x.parse().unwrap()).collect();
                DVec3::new(c[0], c[1], c[2])
            })
            .collect();
        assert_eq!(v, fx.positions, "OBJ keeps full f64 precision");
        assert_eq!(
            lines.iter().filter(|l| l.starts_with("vn ")).count(),
            fx.positions.len()
        );
        let f: Vec<[u32; 3]> = lines
            .iter()
            .filter_map(|l| l.strip_prefix("f "))
            .map(|l| {
                let c: Vec<u32> = l
                    .split(' ')
                    .map(|x| {
                        let (a, b) = x.split_once("//").unwrap();
                        assert_eq!(a, b);
                        a.parse::<u32>().unwrap() - 1
                    })
                    .collect();
                [c[0], c[1], c[2]]
            })
            .collect();
        assert_eq!(f, fx.triangles);
        // Every comment is one line: no line outside the known kinds.
        for l in &lines {
            assert!(
                l.starts_with('#')
                    || l.starts_with("v ")
                    || l.starts_with("vn ")
                    || l.starts_with("f ")
                    || l.starts_with("o "),
                "{l}"
            );
        }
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

    #[test]
    fn heat_color_goes_blue_to_red_in_range() {
        let lo = heat_color(0.0);
        let hi = heat_color(1.0);
        assert!(lo[2] > lo[0] && lo[2] > lo[1], "blue at 0: {lo:?}");
        assert!(hi[0] > hi[1] && hi[0] > hi[2], "red at 1: {hi:?}");
        let mid = heat_color(0.5);
        assert!(mid[1] > mid[2], "greenish in the middle: {mid:?}");
        for k in 0..=1000 {
            for c in heat_color(k as f64 / 1000.0) {
                assert!((0.0..=1.0).contains(&c));
            }
        }
        assert_eq!(heat_color(f64::NAN), heat_color(0.0));
        assert_eq!(heat_color(-3.0), heat_color(0.0));
        assert_eq!(heat_color(7.0), heat_color(1.0));
        assert_eq!(qc_heat_t(1.0), 0.0);
        assert!((qc_heat_t(2f64.sqrt()) - 0.5).abs() < 1e-12);
        assert_eq!(qc_heat_t(2.0), 1.0);
        assert_eq!(qc_heat_t(50.0), 1.0);
        assert_eq!(qc_heat_t(f64::NAN), 0.0);
        assert_eq!(qc_heat_t(0.0), 0.0);
    }
}

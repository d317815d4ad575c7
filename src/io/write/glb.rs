//! The glTF 2.0 binary (`.glb`) builder: buffer views and accessors, the asset's `extras`
//! (`asset.extras.cssm`), and morph sequences (one morph target per frame and the animation
//! that plays them). What a file holds is described in the [parent module](super).

use super::{prepare, unit_f32, ExportMesh, Prepared, Sanitizer, WriteError, GENERATOR};
use super::{vertex_normals, QC_COLOR_SATURATION, TURBO_RANGE};
use std::collections::BTreeMap;
use std::io::Write;

use glam::DVec3;
use gltf_json as json;
use json::validation::{Checked::Valid, USize64};
use json::Index;
use serde_json::{json as jsonv, Value};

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

#[cfg(test)]
mod tests {
    use super::super::qc_color;
    use super::super::test_support::*;
    use super::*;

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
}

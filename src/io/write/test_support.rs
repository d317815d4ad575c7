//! Fixtures and readers shared by the writers' tests (test builds only): the Khronos glTF
//! Validator, an icosphere mesh with every attribute, a tiny PLY reader.

use super::ExportMesh;
use glam::DVec3;
use serde_json::{json as jsonv, Value};
use std::path::{Path, PathBuf};

/// Runs the Khronos glTF Validator (`node tools/gltf-validator/validate.mjs FILE`) and returns
/// its one-line JSON summary. Panics, never skips, when node or the npm module is missing.
/// `CSSM_GLTF_VALIDATOR` may point at another copy of validate.mjs.
pub(super) fn validate_with_khronos(path: &Path) -> Value {
    crate::gltf_validator::validate(path).unwrap_or_else(|e| panic!("{e}"))
}

pub(super) fn assert_valid(path: &Path) -> Value {
    let report = validate_with_khronos(path);
    for m in report["messages"].as_array().unwrap() {
        eprintln!("glTF validator on {}: {m}", path.display());
    }
    assert_eq!(report["numErrors"], 0, "glTF validator errors: {report:#}");
    report
}

/// An icosphere (subdivided icosahedron, CCW from outside).
pub(super) fn icosphere(subdivisions: usize) -> (Vec<DVec3>, Vec<[u32; 3]>) {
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

pub(super) struct Fixture {
    pub(super) positions: Vec<DVec3>,
    pub(super) triangles: Vec<[u32; 3]>,
    pub(super) sphere: Vec<DVec3>,
    pub(super) log_m: Vec<f64>,
    pub(super) qc: Vec<f64>,
    pub(super) sphere_conformal: Vec<DVec3>,
    pub(super) qc_conformal: Vec<f64>,
    pub(super) distance: Vec<f64>,
    pub(super) extras: Value,
}

impl Fixture {
    pub(super) fn new(subdivisions: usize) -> Self {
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
    pub(super) fn mesh(&self) -> ExportMesh<'_> {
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

pub(super) fn write_tmp(dir: &tempfile::TempDir, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.path().join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

pub(super) fn read_f32s(accessor: gltf::Accessor, buffers: &[gltf::buffer::Data]) -> Vec<f32> {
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

pub(super) fn attr<'a>(prim: &gltf::Primitive<'a>, name: &str) -> gltf::Accessor<'a> {
    let sem = match name.strip_prefix('_') {
        Some(rest) => gltf::Semantic::Extras(rest.to_string()),
        None => panic!("not custom"),
    };
    prim.get(&sem)
        .unwrap_or_else(|| panic!("missing attribute {name}"))
}

pub(super) struct Ply {
    pub(super) props: Vec<String>,
    pub(super) comments: Vec<String>,
    pub(super) vertices: Vec<Vec<f32>>,
    pub(super) faces: Vec<Vec<i32>>,
}

/// A tiny reader for what write_ply writes (binary little endian, float vertex properties,
/// uchar/int face lists).
pub(super) fn parse_ply(bytes: &[u8]) -> Ply {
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

use super::*;
use std::collections::HashMap;
use std::time::Instant;

const DATA: &str = "../shared/data";
const FIXTURES: &str = "tests/fixtures/read";

fn data(name: &str) -> Vec<u8> {
    std::fs::read(format!("{DATA}/{name}")).expect("test data file")
}

fn cloud(name: &str) -> (Cloud, Format) {
    read_cloud(&data(name), None).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Deterministic pseudo-random f32-representable points (xorshift).
fn gen_points(n: usize, seed: u64) -> Vec<DVec3> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut r = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        ((s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) as f32 as f64
    };
    (0..n)
        .map(|_| DVec3::new(r(), r(), (r() * 3.0) as f32 as f64))
        .collect()
}

#[derive(Clone, Copy, Debug)]
enum Enc {
    Ascii,
    Le,
    Be,
}

fn put(out: &mut Vec<u8>, ty: &str, v: f64, enc: Enc) {
    macro_rules! bin {
        ($t:ty) => {{
            let x = v as $t;
            match enc {
                Enc::Le => out.extend_from_slice(&x.to_le_bytes()),
                Enc::Be => out.extend_from_slice(&x.to_be_bytes()),
                Enc::Ascii => out.extend_from_slice(format!("{x} ").as_bytes()),
            }
        }};
    }
    match ty {
        "char" | "int8" => bin!(i8),
        "uchar" | "uint8" => bin!(u8),
        "short" | "int16" => bin!(i16),
        "ushort" | "uint16" => bin!(u16),
        "int" | "int32" => bin!(i32),
        "uint" | "uint32" => bin!(u32),
        "float" | "float32" => bin!(f32),
        "double" | "float64" => bin!(f64),
        _ => panic!("type {ty}"),
    }
}

/// Writes a PLY. `vprops`: (name, type) where type is a scalar type or `list <ct> <it>`.
/// Vertex properties other than x, y, z get the value 7 (lists: two items 1, 2).
fn make_ply(
    enc: Enc,
    vprops: &[(&str, &str)],
    pts: &[DVec3],
    face_elem: &str,
    faces: &[Vec<i64>],
) -> Vec<u8> {
    let fmt = match enc {
        Enc::Ascii => "ascii",
        Enc::Le => "binary_little_endian",
        Enc::Be => "binary_big_endian",
    };
    let mut h = format!("ply\nformat {fmt} 1.0\ncomment made by a test\nobj_info nothing\n");
    h += &format!("element vertex {}\n", pts.len());
    for (n, t) in vprops {
        h += &format!("property {t} {n}\n");
    }
    if !faces.is_empty() {
        h += &format!(
            "element {face_elem} {}\nproperty list uchar int vertex_indices\n",
            faces.len()
        );
        h += "property float quality\n";
    }
    h += "end_header\n";
    let mut out = h.into_bytes();
    let nl = |out: &mut Vec<u8>| {
        if let Enc::Ascii = enc {
            out.pop();
            out.push(b'\n');
        }
    };
    for p in pts {
        for (n, t) in vprops {
            match *n {
                "x" => put(&mut out, t, p.x, enc),
                "y" => put(&mut out, t, p.y, enc),
                "z" => put(&mut out, t, p.z, enc),
                _ if t.starts_with("list") => {
                    let w: Vec<&str> = t.split(' ').collect();
                    put(&mut out, w[1], 2.0, enc);
                    put(&mut out, w[2], 1.0, enc);
                    put(&mut out, w[2], 2.0, enc);
                }
                _ => put(&mut out, t, 7.0, enc),
            }
        }
        nl(&mut out);
    }
    for f in faces {
        put(&mut out, "uchar", f.len() as f64, enc);
        for &i in f {
            put(&mut out, "int", i as f64, enc);
        }
        put(&mut out, "float", 0.5, enc);
        nl(&mut out);
    }
    out
}

const XYZ_FLOAT: &[(&str, &str)] = &[("x", "float"), ("y", "float"), ("z", "float")];

fn tetra() -> Vec<DVec3> {
    vec![DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Z]
}

/// Undirected edge -> number of triangles using it.
fn edge_uses(tris: &[[u32; 3]]) -> HashMap<(u32, u32), u32> {
    let mut m = HashMap::new();
    for t in tris {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *m.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    m
}

// ---- real data ----

#[test]
fn igea_50k_binary_ply_has_50000_points() {
    let (c, f) = cloud("igea-50k.ply");
    assert_eq!(f, Format::Ply);
    assert_eq!(c.points.len(), 50_000);
    let (lo, hi) = c
        .points
        .iter()
        .fold((DVec3::MAX, DVec3::MIN), |(l, h), p| (l.min(*p), h.max(*p)));
    assert!((hi - lo).length() > 0.1 && (hi - lo).length() < 100.0);
}

#[test]
fn every_50k_ply_cloud_reads_with_its_documented_size() {
    for (name, n) in [
        ("bunny-50k.ply", 50_000),
        ("rocker-arm-50k.ply", 50_000),
        ("spot-50k.ply", 50_000),
        ("igea-50k-hole.ply", 50_000 - 1_014),
        ("igea-50k-noise1pct.ply", 50_500),
    ] {
        let (c, f) = cloud(name);
        assert_eq!((f, c.points.len()), (Format::Ply, n), "{name}");
    }
}

#[test]
fn spot_xyz_is_the_same_cloud_as_spot_ply_up_to_text_rounding() {
    let (x, fx) = cloud("spot-50k.xyz");
    let (p, _) = cloud("spot-50k.ply");
    assert_eq!(fx, Format::Xyz);
    assert_eq!(x.points.len(), p.points.len());
    for (a, b) in x.points.iter().zip(&p.points) {
        assert!((*a - *b).abs().max_element() <= 1e-6, "{a} vs {b}");
    }
}

#[test]
fn igea_tristrips_decode_to_a_closed_mesh_with_134345_vertices() {
    let m = read_mesh(&data("igea.ply"), None).unwrap();
    assert_eq!(m.points.len(), 134_345);
    assert!(m.triangles.len() > 200_000);
    let uses = edge_uses(&m.triangles);
    let bad = uses.values().filter(|&&u| u != 2).count();
    assert_eq!(bad, 0, "edges not in exactly two triangles");
    // Euler characteristic of a closed genus-0 surface (every vertex used).
    let (v, e, f) = (
        m.points.len() as i64,
        uses.len() as i64,
        m.triangles.len() as i64,
    );
    assert_eq!(v - e + f, 2);
    // Strip parity decoded right: consistently oriented (each directed edge once).
    let mut directed = std::collections::HashSet::new();
    for t in &m.triangles {
        for k in 0..3 {
            assert!(
                directed.insert((t[k], t[(k + 1) % 3])),
                "orientation flips at {t:?}"
            );
        }
    }
}

#[test]
fn igea_mesh_reads_as_a_cloud_of_its_vertices() {
    let (c, _) = cloud("igea.ply");
    assert_eq!(c.points.len(), 134_345);
}

#[test]
fn obj_models_read_as_clouds_and_as_meshes() {
    for name in ["spot.obj", "stanford-bunny.obj", "rocker-arm.obj"] {
        let bytes = data(name);
        assert_eq!(detect_format(&bytes), Some(Format::Obj), "{name}");
        let (c, _) = read_cloud(&bytes, None).unwrap();
        let m = read_mesh(&bytes, None).unwrap();
        assert_eq!(c.points, m.points, "{name}");
        assert!(!m.triangles.is_empty());
    }
    let m = read_mesh(&data("spot.obj"), Some(Format::Obj)).unwrap();
    assert!(
        edge_uses(&m.triangles).values().all(|&u| u == 2),
        "spot is closed"
    );
}

#[test]
fn read_cloud_path_uses_extension_then_content() {
    let (c, f) = read_cloud_path(Path::new(&format!("{DATA}/spot-50k.xyz"))).unwrap();
    assert_eq!((f, c.points.len()), (Format::Xyz, 50_000));
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cloud.dat"); // unknown extension: content decides
    std::fs::write(&p, data("igea-50k.ply")).unwrap();
    assert_eq!(read_cloud_path(&p).unwrap().1, Format::Ply);
    let e = read_cloud_path(&dir.path().join("missing.ply")).unwrap_err();
    assert_eq!(e.kind(), "io");
}

// ---- round trips ----

#[test]
fn ascii_binary_le_and_be_round_trip_float_xyz() {
    let pts = gen_points(1000, 1);
    for enc in [Enc::Ascii, Enc::Le, Enc::Be] {
        let b = make_ply(enc, XYZ_FLOAT, &pts, "face", &[]);
        let (c, f) = read_cloud(&b, None).unwrap();
        assert_eq!(f, Format::Ply);
        assert_eq!(c.points, pts, "{enc:?}");
    }
}

#[test]
fn any_property_layout_and_scalar_type_round_trips_in_all_encodings() {
    let pts = gen_points(300, 2);
    let ipts: Vec<DVec3> = pts.iter().map(|p| (*p * 100.0).round()).collect();
    let layouts: &[(&[(&str, &str)], bool)] = &[
        (
            &[
                ("flags", "uchar"),
                ("x", "double"),
                ("nx", "float32"),
                ("y", "float"),
                ("s", "short"),
                ("z", "float64"),
            ],
            false,
        ),
        (
            &[
                ("z", "float"),
                ("u", "ushort"),
                ("y", "float"),
                ("c", "char"),
                ("x", "float"),
                ("w", "uint"),
            ],
            false,
        ),
        (
            &[
                ("x", "int"),
                ("y", "int16"),
                ("z", "int32"),
                ("k", "int8"),
                ("q", "uint8"),
                ("r", "uint16"),
                ("t", "uint32"),
            ],
            true,
        ),
        (
            &[
                ("x", "float"),
                ("extra", "list uchar float"),
                ("y", "double"),
                ("z", "float"),
            ],
            false,
        ),
        (
            &[
                ("ids", "list int uint"),
                ("x", "double"),
                ("y", "double"),
                ("z", "double"),
            ],
            false,
        ),
    ];
    for (layout, ints) in layouts {
        let src = if *ints { &ipts } else { &pts };
        for enc in [Enc::Ascii, Enc::Le, Enc::Be] {
            let b = make_ply(enc, layout, src, "face", &[]);
            let (c, _) = read_cloud(&b, Some(Format::Ply))
                .unwrap_or_else(|e| panic!("{layout:?} {enc:?}: {e}"));
            assert_eq!(&c.points, src, "{layout:?} {enc:?}");
        }
    }
}

#[test]
fn ply_faces_are_fan_triangulated_in_all_encodings() {
    let pts = vec![
        DVec3::ZERO,
        DVec3::X,
        DVec3::new(1.0, 1.0, 0.0),
        DVec3::Y,
        DVec3::Z,
    ];
    let faces = vec![
        vec![0, 1, 2, 3],
        vec![0, 1, 4],
        vec![1, 2, 4],
        vec![4, 4, 2],
    ];
    for enc in [Enc::Ascii, Enc::Le, Enc::Be] {
        let b = make_ply(enc, XYZ_FLOAT, &pts, "face", &faces);
        let m = read_mesh(&b, None).unwrap();
        assert_eq!(m.points, pts);
        assert_eq!(
            m.triangles,
            vec![[0, 1, 2], [0, 2, 3], [0, 1, 4], [1, 2, 4]],
            "{enc:?}"
        );
        // read_cloud ignores faces
        assert_eq!(read_cloud(&b, None).unwrap().0.points, pts);
    }
}

#[test]
fn tristrips_restart_at_minus_one_alternate_winding_and_drop_degenerates() {
    let pts = gen_points(8, 3);
    let strips = vec![vec![0, 1, 2, 3, -1, 4, 5, 6, 6, 7]];
    for enc in [Enc::Ascii, Enc::Le, Enc::Be] {
        let b = make_ply(enc, XYZ_FLOAT, &pts, "tristrips", &strips);
        let m = read_mesh(&b, None).unwrap();
        // 0 1 2 | 2 1 3 | restart | 4 5 6 | (5 6 6) dropped | (6 6 7) dropped
        assert_eq!(
            m.triangles,
            vec![[0, 1, 2], [2, 1, 3], [4, 5, 6]],
            "{enc:?}"
        );
    }
}

#[test]
fn obj_vertices_with_w_and_colours_and_faces_with_slashes_and_negative_indices() {
    let obj = b"# comment\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0 1.0\nv 0 1 0 0.5 0.2 0.1\nvn 0 0 1\nvt 0 0\n  v 0 0 1\n\
f 1/1/1 2/2/1 3//1\nf -4 -2 -1\nusemtl m\nf 2 3 4 1\nl 1 2\n";
    let (c, f) = read_cloud(obj, None).unwrap();
    assert_eq!(f, Format::Obj);
    assert_eq!(c.points, tetra());
    let m = read_mesh(obj, None).unwrap();
    assert_eq!(
        m.triangles,
        vec![[0, 1, 2], [0, 2, 3], [1, 2, 3], [1, 3, 0]]
    );
}

#[test]
fn xyz_and_csv_with_separators_header_comments_and_extra_columns() {
    let pts = tetra();
    let csv =
        b"x,y,z,intensity\n0,0,0,5\n1;0;0;6\n\n# a comment\n0 , 1 , 0 , 7\n0\t0\t1 # trailing\r\n";
    let (c, f) = read_cloud(csv, None).unwrap();
    assert_eq!(f, Format::Xyz);
    assert_eq!(c.points, pts);
    let counted = b"4\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n";
    assert_eq!(read_cloud(counted, None).unwrap().0.points, pts);
    let b = "0 0 0\n1e0 0 0\n0 1 0\n0 0 1.0\n";
    assert_eq!(
        read_cloud(b.as_bytes(), Some(Format::Xyz))
            .unwrap()
            .0
            .points,
        pts
    );
}

/// A GLB with one mesh: positions (float VEC3) and u32 indices.
fn make_glb(pts: &[DVec3], idx: &[u32]) -> Vec<u8> {
    let mut bin = Vec::new();
    for p in pts {
        for v in p.to_array() {
            bin.extend_from_slice(&(v as f32).to_le_bytes());
        }
    }
    let plen = bin.len();
    for i in idx {
        bin.extend_from_slice(&i.to_le_bytes());
    }
    let json = format!(
        r#"{{"asset":{{"version":"2.0"}},"buffers":[{{"byteLength":{}}}],
        "bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":{plen}}},{{"buffer":0,"byteOffset":{plen},"byteLength":{}}}],
        "accessors":[{{"bufferView":0,"componentType":5126,"count":{},"type":"VEC3","min":[-10,-10,-10],"max":[10,10,10]}},
                     {{"bufferView":1,"componentType":5125,"count":{},"type":"SCALAR"}}],
        "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}}]}}"#,
        bin.len(),
        idx.len() * 4,
        pts.len(),
        idx.len()
    );
    let mut j = json.into_bytes();
    while !j.len().is_multiple_of(4) {
        j.push(b' ');
    }
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let mut out = b"glTF".to_vec();
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&((12 + 8 + j.len() + 8 + bin.len()) as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&j);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    out
}

const TETRA_FACES: [u32; 12] = [0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3];

#[test]
fn glb_positions_and_indices_are_read() {
    let glb = make_glb(&tetra(), &TETRA_FACES);
    assert_eq!(detect_format(&glb), Some(Format::Gltf));
    let (c, f) = read_cloud(&glb, None).unwrap();
    assert_eq!((c.points, f), (tetra(), Format::Gltf));
    let m = read_mesh(&glb, None).unwrap();
    assert_eq!(
        m.triangles,
        vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
    );
}

fn gltf_json(uri: &str) -> Vec<u8> {
    format!(
        r#"{{"asset":{{"version":"2.0"}},"buffers":[{{"byteLength":48,"uri":"{uri}"}}],
        "bufferViews":[{{"buffer":0,"byteLength":48}}],
        "accessors":[{{"bufferView":0,"componentType":5126,"count":4,"type":"VEC3","min":[0,0,0],"max":[1,1,1]}}],
        "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}}}}]}}]}}"#
    )
    .into_bytes()
}

fn b64(bytes: &[u8]) -> String {
    const A: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for ch in bytes.chunks(3) {
        let n = ch
            .iter()
            .enumerate()
            .fold(0u32, |a, (i, &b)| a | (b as u32) << (16 - 8 * i));
        for k in 0..=ch.len() {
            s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
        }
    }
    while !s.len().is_multiple_of(4) {
        s.push('=');
    }
    s
}

fn tetra_f32_bytes() -> Vec<u8> {
    tetra()
        .iter()
        .flat_map(|p| p.to_array())
        .flat_map(|v| (v as f32).to_le_bytes())
        .collect()
}

#[test]
fn gltf_json_with_data_uri_is_read_and_external_uris_are_refused() {
    let uri = format!(
        "data:application/octet-stream;base64,{}",
        b64(&tetra_f32_bytes())
    );
    let j = gltf_json(&uri);
    assert_eq!(detect_format(&j), Some(Format::Gltf));
    assert_eq!(read_cloud(&j, None).unwrap().0.points, tetra());
    let e = read_cloud(&gltf_json("points.bin"), None).unwrap_err();
    assert_eq!(
        e,
        ReadError::ExternalReference {
            uri: "points.bin".into()
        }
    );
    // ... but a file on disk may use a buffer beside it.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("points.bin"), tetra_f32_bytes()).unwrap();
    std::fs::write(dir.path().join("m.gltf"), gltf_json("points.bin")).unwrap();
    assert_eq!(
        read_cloud_path(&dir.path().join("m.gltf"))
            .unwrap()
            .0
            .points,
        tetra()
    );
}

// ---- detection ----

#[test]
fn format_is_detected_from_content() {
    assert_eq!(detect_format(b"ply\nformat ascii 1.0\n"), Some(Format::Ply));
    assert_eq!(
        detect_format(b"ply\r\nformat ascii 1.0\r\n"),
        Some(Format::Ply)
    );
    assert_eq!(detect_format(b"# c\nv 1 2 3\n"), Some(Format::Obj));
    assert_eq!(detect_format(b"1 2 3\n4 5 6\n"), Some(Format::Xyz));
    assert_eq!(detect_format(b"X;Y;Z\n1;2;3\n"), Some(Format::Xyz));
    assert_eq!(
        detect_format(b"  {\"asset\":{\"version\":\"2.0\"}}"),
        Some(Format::Gltf)
    );
    assert_eq!(detect_format(b"{\"foo\":1}"), None);
    assert_eq!(detect_format(b"hello\nworld\n"), None);
    assert_eq!(detect_format(b"\x00\xff\x13binary"), None);
    assert_eq!(detect_format(b""), None);
}

#[test]
fn format_names_parse_and_serialize_lowercase() {
    for (s, f) in [
        ("ply", Format::Ply),
        ("OBJ", Format::Obj),
        ("xyz", Format::Xyz),
        ("csv", Format::Xyz),
        ("glb", Format::Gltf),
        (".gltf", Format::Gltf),
    ] {
        assert_eq!(s.parse::<Format>().unwrap(), f);
    }
    assert_eq!(serde_json::to_string(&Format::Gltf).unwrap(), "\"gltf\"");
    assert_eq!(serde_json::to_string(&Format::Xyz).unwrap(), "\"xyz\"");
    assert_eq!(
        serde_json::from_str::<Format>("\"glb\"").unwrap(),
        Format::Gltf
    );
    let e = "stl".parse::<Format>().unwrap_err();
    assert_eq!(e.kind(), "unknown_format_name");
}

// ---- errors ----

fn ply_header(fmt: &str, n: u64, body: &str) -> String {
    format!("ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\n{body}end_header\n")
}

#[test]
fn unknown_format_for_unrecognised_bytes() {
    assert_eq!(
        read_cloud(b"\x00\x01\x02 not a cloud", None).unwrap_err(),
        ReadError::UnknownFormat
    );
}

#[test]
fn missing_end_header_is_truncated_at_the_line_after_the_header() {
    let e = read_cloud(b"ply\nformat ascii 1.0\nelement vertex 3\n", None).unwrap_err();
    assert_eq!(e.kind(), "truncated");
    assert_eq!(e.position(), Some(Position::Line(4)));
}

#[test]
fn truncated_face_list_reports_the_offset_where_data_ran_out() {
    let mut b = make_ply(
        Enc::Le,
        XYZ_FLOAT,
        &tetra(),
        "face",
        &[vec![0, 1, 2], vec![0, 1, 3]],
    );
    let len = b.len();
    b.truncate(len - 6); // into the second face's index list
    let e = read_mesh(&b, None).unwrap_err();
    match &e {
        ReadError::Truncated { at, expected } => {
            assert_eq!(*at, Position::Offset((len - 6) as u64));
            assert!(expected.contains("face"), "{expected}");
        }
        e => panic!("{e:?}"),
    }
    // read_cloud stops after the vertices
    assert!(read_cloud(&b, None).is_ok());
}

#[test]
fn truncated_binary_fixture_names_the_declared_count_and_where_data_ends() {
    // 4 vertices declared (12 bytes each), 2.5 present.
    let b = std::fs::read(format!("{FIXTURES}/truncated-vertices.ply")).unwrap();
    let header_len = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let e = read_cloud(&b, None).unwrap_err();
    assert_eq!(
        e,
        ReadError::HeaderCountTooLarge {
            element: "vertex".into(),
            declared: 4,
            fits: 2,
            at: Position::Offset(header_len as u64),
            end: Position::Offset(b.len() as u64),
        }
    );
    let msg = e.to_string();
    assert!(
        msg.contains("declares 4") && msg.contains(&format!("byte offset {header_len}")),
        "{msg}"
    );
    assert!(msg.contains(&format!("byte offset {}", b.len())), "{msg}");
}

#[test]
fn truncated_ascii_fixture_reports_the_line() {
    // 4 vertices declared, 3 lines present, the last one cut short.
    let b = std::fs::read(format!("{FIXTURES}/truncated-ascii.ply")).unwrap();
    let e = read_cloud(&b, None).unwrap_err();
    assert_eq!(e.kind(), "header_count_too_large", "{e}");
    let b2 = [&b[..], b"\n\n"].concat(); // enough lines, still too few records
    let e = read_cloud(&b2, None).unwrap_err();
    assert_eq!(e.kind(), "syntax", "{e}");
    assert_eq!(e.position(), Some(Position::Line(10)));
}

#[test]
fn header_claiming_2_pow_40_vertices_over_100_bytes_fails_fast_without_allocating() {
    for fmt in ["binary_little_endian", "binary_big_endian", "ascii"] {
        let mut b = ply_header(fmt, 1 << 40, "").into_bytes();
        b.resize(b.len() + 100, b'1');
        let t = Instant::now();
        let e = read_cloud(&b, None).unwrap_err();
        assert!(t.elapsed().as_millis() < 50);
        match e {
            ReadError::HeaderCountTooLarge { declared, fits, .. } => {
                assert_eq!(declared, 1 << 40);
                assert!(fits <= 100);
            }
            e => panic!("{e:?}"),
        }
    }
    // a huge face list length fails the same way
    let mut b = make_ply(Enc::Le, XYZ_FLOAT, &tetra(), "face", &[vec![0, 1, 2]]);
    let pos = b.windows(4).position(|w| w == b"list").unwrap();
    b.splice(pos..pos + 10, b"list uint ".iter().copied());
    let n = b.len();
    // replace the face record: count u32 = 0xFFFFFFFF
    b.truncate(n - (1 + 12 + 4));
    b.extend_from_slice(&u32::MAX.to_le_bytes());
    b.extend_from_slice(&[0; 16]);
    assert_eq!(read_mesh(&b, None).unwrap_err().kind(), "truncated");
}

#[test]
fn unsupported_ply_format_names_the_format_and_line() {
    let e = read_cloud(b"ply\nformat binary_middle_endian 1.0\nend_header\n", None).unwrap_err();
    assert_eq!(
        e,
        ReadError::UnsupportedPlyFormat {
            name: "binary_middle_endian".into(),
            line: 2
        }
    );
}

#[test]
fn unknown_property_type_names_the_type_and_line() {
    let b =
        b"ply\nformat ascii 1.0\ncomment c\nelement vertex 1\nproperty float128 x\nend_header\n";
    let e = read_cloud(b, None).unwrap_err();
    assert_eq!(
        e,
        ReadError::UnknownPropertyType {
            name: "float128".into(),
            line: 5
        }
    );
    let b = b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar quad vertex_indices\nend_header\n";
    assert_eq!(
        read_cloud(b, None).unwrap_err().position(),
        Some(Position::Line(4))
    );
}

#[test]
fn syntax_errors_report_their_line() {
    let e = read_cloud(b"1 2 3\n4 5 6\n1 2 abc\n", None).unwrap_err();
    assert_eq!(e.kind(), "syntax");
    assert_eq!(e.position(), Some(Position::Line(3)));
    assert!(e.to_string().contains("`abc` is not a number"), "{e}");
    let e = read_cloud(b"v 0 0 0\nv 1 0\n", None).unwrap_err();
    assert_eq!(e.position(), Some(Position::Line(2)));
    let mut p = ply_header("ascii", 2, "");
    let l = p.lines().count() as u64;
    p += "0 0 0\n1 2.5.3 0\n";
    let e = read_cloud(p.as_bytes(), None).unwrap_err();
    assert_eq!(
        (e.kind(), e.position()),
        ("syntax", Some(Position::Line(l + 2)))
    );
    let mut p = ply_header("ascii", 1, "");
    p += "0 0 0 9\n";
    assert_eq!(read_cloud(p.as_bytes(), None).unwrap_err().kind(), "syntax");
    let e = read_cloud(
        b"ply\nformat ascii 1.0\nelement vertex many\nend_header\n",
        None,
    )
    .unwrap_err();
    assert_eq!(
        (e.kind(), e.position()),
        ("syntax", Some(Position::Line(3)))
    );
    let e = read_cloud(b"ply\nformat ascii 1.0\nbogus line\nend_header\n", None).unwrap_err();
    assert_eq!(
        (e.kind(), e.position()),
        ("syntax", Some(Position::Line(3)))
    );
}

#[test]
fn missing_vertex_element_or_coordinate_property_is_named() {
    let b = b"ply\nformat ascii 1.0\nelement point 1\nproperty float x\nend_header\n1\n";
    assert_eq!(
        read_cloud(b, None).unwrap_err(),
        ReadError::MissingElement {
            name: "vertex".into()
        }
    );
    let b = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n";
    assert_eq!(
        read_cloud(b, None).unwrap_err(),
        ReadError::MissingProperty {
            element: "vertex".into(),
            property: "z".into()
        }
    );
}

#[test]
fn out_of_range_face_indices_report_line_or_offset() {
    let obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n";
    let e = read_mesh(obj, None).unwrap_err();
    assert_eq!(
        e,
        ReadError::IndexOutOfRange {
            index: 9,
            vertices: 3,
            at: Position::Line(5)
        }
    );
    let e = read_mesh(b"v 0 0 0\nf -1 -2 -3\n", None).unwrap_err();
    assert_eq!(
        (e.kind(), e.position()),
        ("index_out_of_range", Some(Position::Line(2)))
    );
    let b = make_ply(Enc::Le, XYZ_FLOAT, &tetra(), "face", &[vec![0, 1, 7]]);
    let e = read_mesh(&b, None).unwrap_err();
    // the bad index is the last 4-byte int before the 4-byte quality float
    assert_eq!(
        e,
        ReadError::IndexOutOfRange {
            index: 7,
            vertices: 4,
            at: Position::Offset((b.len() - 8) as u64)
        }
    );
    let b = make_ply(Enc::Ascii, XYZ_FLOAT, &tetra(), "face", &[vec![0, -1, 2]]);
    assert_eq!(
        read_mesh(&b, None).unwrap_err().kind(),
        "index_out_of_range"
    );
}

#[test]
fn non_finite_coordinates_report_point_and_position() {
    let e = read_cloud(b"0 0 0\n1 0 0\n0 1 0\n0 0 nan\n", None).unwrap_err();
    assert_eq!(
        e,
        ReadError::NonFinite {
            index: 3,
            at: Some(Position::Line(4))
        }
    );
    let e = read_cloud(b"v 0 0 0\nv inf 0 0\n", None).unwrap_err();
    assert_eq!(
        e,
        ReadError::NonFinite {
            index: 1,
            at: Some(Position::Line(2))
        }
    );
    let mut pts = tetra();
    pts[2].y = f64::INFINITY;
    for enc in [Enc::Le, Enc::Be] {
        let b = make_ply(enc, XYZ_FLOAT, &pts, "face", &[]);
        let hl = b.len() - 48;
        let e = read_cloud(&b, None).unwrap_err();
        assert_eq!(
            e,
            ReadError::NonFinite {
                index: 2,
                at: Some(Position::Offset((hl + 24 + 4) as u64))
            }
        );
    }
    let b = make_ply(
        Enc::Le,
        &[
            ("x", "double"),
            ("l", "list uchar int"),
            ("y", "float"),
            ("z", "float"),
        ],
        &pts,
        "face",
        &[],
    );
    assert_eq!(read_cloud(&b, None).unwrap_err().kind(), "non_finite");
    let b = make_ply(Enc::Ascii, XYZ_FLOAT, &pts, "face", &[]);
    let lines = b.split(|&c| c == b'\n').count() as u64 - 1;
    assert_eq!(
        read_cloud(&b, None).unwrap_err(),
        ReadError::NonFinite {
            index: 2,
            at: Some(Position::Line(lines - 1))
        }
    );
    assert_eq!(
        validate_cloud(&[DVec3::ZERO, DVec3::NAN]).unwrap_err(),
        ReadError::NonFinite { index: 1, at: None }
    );
}

#[test]
fn fewer_than_four_distinct_points_is_an_error() {
    let pts: Vec<DVec3> = (0..10)
        .map(|i| [DVec3::ZERO, DVec3::X, DVec3::Y][i % 3])
        .collect();
    assert_eq!(
        validate_cloud(&pts).unwrap_err(),
        ReadError::TooFewDistinctPoints { distinct: 3 }
    );
    assert_eq!(
        validate_cloud(&[]).unwrap_err(),
        ReadError::TooFewDistinctPoints { distinct: 0 }
    );
    let e = read_cloud(b"1 1 1\n1 1 1\n-0 0 0\n0 0 0\n", None).unwrap_err();
    assert_eq!(e, ReadError::TooFewDistinctPoints { distinct: 2 });
}

#[test]
fn collinear_and_coplanar_clouds_are_rejected_with_a_scale_relative_tolerance() {
    for scale in [1e-6, 1.0, 1e6] {
        let line: Vec<DVec3> = (0..50)
            .map(|i| DVec3::new(1.0, 2.0, 3.0) * i as f64 * scale)
            .collect();
        assert_eq!(
            validate_cloud(&line).unwrap_err(),
            ReadError::Collinear,
            "{scale}"
        );
        let plane: Vec<DVec3> = (0..50)
            .map(|i| DVec3::new((i % 7) as f64, (i / 7) as f64, 0.5 * (i % 7) as f64) * scale)
            .collect();
        assert_eq!(
            validate_cloud(&plane).unwrap_err(),
            ReadError::Coplanar,
            "{scale}"
        );
        let mut solid = plane.clone();
        solid.push(DVec3::new(0.0, 0.0, 1e-6) * scale); // 1e-7 relative off the plane
        assert!(validate_cloud(&solid).is_ok(), "{scale}");
    }
    let e = read_cloud(b"0 0 0\n1 1 1\n2 2 2\n3 3 3\n", None).unwrap_err();
    assert_eq!(e.kind(), "collinear");
}

#[test]
fn meshes_without_faces_are_reported() {
    let b = make_ply(Enc::Le, XYZ_FLOAT, &tetra(), "face", &[]);
    assert_eq!(
        read_mesh(&b, None).unwrap_err(),
        ReadError::NoFaces {
            format: Format::Ply
        }
    );
    assert_eq!(
        read_mesh(b"0 0 0\n1 0 0\n", None).unwrap_err(),
        ReadError::NoFaces {
            format: Format::Xyz
        }
    );
}

#[test]
fn invalid_gltf_is_reported() {
    assert_eq!(
        read_cloud(br#"{"asset": 5}"#, Some(Format::Gltf))
            .unwrap_err()
            .kind(),
        "gltf"
    );
    let mut glb = make_glb(&tetra(), &TETRA_FACES);
    glb[8..12].copy_from_slice(&4u32.to_le_bytes()); // total length < header
    assert_eq!(read_cloud(&glb, None).unwrap_err().kind(), "gltf");
    let glb = make_glb(&tetra(), &TETRA_FACES);
    assert_eq!(
        read_cloud(&glb[..glb.len() - 8], None).unwrap_err().kind(),
        "truncated"
    );
    assert_eq!(
        read_cloud(b"glTF\x02", None).unwrap_err().kind(),
        "truncated"
    );
    let e = read_mesh(&make_glb(&tetra(), &[0, 1, 9]), None).unwrap_err();
    assert_eq!(
        e.position(),
        Some(Position::Accessor {
            accessor: 1,
            element: 2
        })
    );
}

#[test]
fn error_kinds_are_distinct_snake_case_and_messages_name_positions() {
    let errs = [
        ReadError::UnknownFormat,
        ReadError::UnknownFormatName { name: "x".into() },
        ReadError::Truncated {
            at: Position::Offset(3),
            expected: "x".into(),
        },
        ReadError::HeaderCountTooLarge {
            element: "vertex".into(),
            declared: 9,
            fits: 1,
            at: Position::Offset(5),
            end: Position::Offset(20),
        },
        ReadError::UnsupportedPlyFormat {
            name: "x".into(),
            line: 2,
        },
        ReadError::UnknownPropertyType {
            name: "x".into(),
            line: 2,
        },
        ReadError::Syntax {
            at: Position::Line(7),
            message: "m".into(),
        },
        ReadError::MissingElement {
            name: "vertex".into(),
        },
        ReadError::MissingProperty {
            element: "vertex".into(),
            property: "z".into(),
        },
        ReadError::IndexOutOfRange {
            index: 1,
            vertices: 1,
            at: Position::Line(1),
        },
        ReadError::NonFinite {
            index: 1,
            at: Some(Position::Line(12)),
        },
        ReadError::TooFewDistinctPoints { distinct: 1 },
        ReadError::Collinear,
        ReadError::Coplanar,
        ReadError::NoFaces {
            format: Format::Xyz,
        },
        ReadError::ExternalReference { uri: "a".into() },
        ReadError::Gltf("x".into()),
        ReadError::Io {
            path: "p".into(),
            message: "m".into(),
        },
    ];
    let kinds: std::collections::HashSet<_> = errs.iter().map(|e| e.kind()).collect();
    assert_eq!(kinds.len(), errs.len());
    for e in &errs {
        assert!(e.kind().chars().all(|c| c.is_ascii_lowercase() || c == '_'));
        if let Some(p) = e.position() {
            assert!(e.to_string().contains(&p.to_string()), "{e}");
        }
    }
    assert_eq!(
        ReadError::NonFinite {
            index: 1,
            at: Some(Position::Line(12))
        }
        .to_string(),
        "point 1 has a NaN or infinite coordinate at line 12"
    );
}

// ---- performance ----

#[test]
fn one_million_point_binary_ply_parses_well_under_a_second() {
    let pts = gen_points(1_000_000, 9);
    let b = make_ply(Enc::Le, XYZ_FLOAT, &pts, "face", &[]);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.ply");
    std::fs::write(&path, &b).unwrap();
    let mut best = f64::MAX;
    for _ in 0..3 {
        let t = Instant::now();
        let (c, _) = read_cloud(&b, None).unwrap();
        best = best.min(t.elapsed().as_secs_f64());
        assert_eq!(c.points.len(), 1_000_000);
    }
    let t = Instant::now();
    let (c, _) = read_cloud_path(&path).unwrap();
    let with_file = t.elapsed().as_secs_f64();
    assert!(c.points == pts, "1M points differ");
    let mixed = make_ply(
        Enc::Be,
        &[
            ("nx", "float"),
            ("x", "double"),
            ("y", "double"),
            ("z", "double"),
            ("c", "uchar"),
        ],
        &pts,
        "face",
        &[],
    );
    let t = Instant::now();
    read_cloud(&mixed, None).unwrap();
    let general = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let (c, _) = cloud("igea-50k.ply");
    let igea = t.elapsed().as_secs_f64();
    assert_eq!(c.points.len(), 50_000);
    eprintln!(
        "1M float LE PLY: read_cloud {:.1} ms (best of 3), read_cloud_path {:.1} ms; \
         1M BE double+extras {:.1} ms; igea-50k incl. file read {:.2} ms",
        best * 1e3,
        with_file * 1e3,
        general * 1e3,
        igea * 1e3
    );
    assert!(best < 0.5 && with_file < 1.0);
}

#[test]
fn one_million_point_ascii_ply_and_xyz_parse_times() {
    let pts = gen_points(1_000_000, 10);
    let b = make_ply(Enc::Ascii, XYZ_FLOAT, &pts, "face", &[]);
    let t = Instant::now();
    assert_eq!(read_cloud(&b, None).unwrap().0.points.len(), 1_000_000);
    let ply = t.elapsed().as_secs_f64();
    let x: String = pts
        .iter()
        .map(|p| format!("{} {} {}\n", p.x, p.y, p.z))
        .collect();
    let t = Instant::now();
    assert_eq!(read_cloud(x.as_bytes(), None).unwrap().0.points, pts);
    let xyz = t.elapsed().as_secs_f64();
    eprintln!(
        "1M ascii PLY {:.0} ms, 1M xyz {:.0} ms",
        ply * 1e3,
        xyz * 1e3
    );
}

// ---- robustness ----

mod fuzz {
    use super::super::*;
    use proptest::prelude::*;

    fn no_panic(b: &[u8]) {
        let _ = detect_format(b);
        for f in [
            None,
            Some(Format::Ply),
            Some(Format::Obj),
            Some(Format::Xyz),
            Some(Format::Gltf),
        ] {
            let _ = read_cloud(b, f);
            let _ = read_mesh(b, f);
        }
    }

    fn header_soup() -> impl Strategy<Value = Vec<u8>> {
        let line = prop_oneof![
            Just("format ascii 1.0".to_string()),
            Just("format binary_little_endian 1.0".to_string()),
            Just("format binary_big_endian 1.0".to_string()),
            (0u64..6).prop_map(|n| format!("element vertex {n}")),
            (0u64..4).prop_map(|n| format!("element face {n}")),
            (0u64..3).prop_map(|n| format!("element tristrips {n}")),
            Just("element vertex 1099511627776".to_string()),
            prop::sample::select(vec!["x", "y", "z", "nx", "vertex_indices"]).prop_flat_map(|n| {
                prop::sample::select(vec![
                    "char", "uchar", "short", "int", "uint", "float", "double",
                ])
                .prop_map(move |t| format!("property {t} {n}"))
            }),
            prop::sample::select(vec!["uchar", "int", "uint", "float"])
                .prop_map(|t| format!("property list {t} int vertex_indices")),
            Just("comment x".to_string()),
        ];
        (
            prop::collection::vec(line, 0..10),
            prop::collection::vec(any::<u8>(), 0..200),
        )
            .prop_map(|(ls, tail)| {
                let mut s = String::from("ply\n");
                for l in ls {
                    s += &l;
                    s.push('\n');
                }
                s += "end_header\n";
                let mut b = s.into_bytes();
                b.extend(tail);
                b
            })
    }

    fn text_soup() -> impl Strategy<Value = Vec<u8>> {
        prop::collection::vec(
            prop::sample::select(vec![
                "v", "f", " ", "1", "-1", "0", "/", "nan", "1e309", ",", ";", "\n", "#", "x", "2",
                "-3", "0.5", "\r",
            ]),
            0..80,
        )
        .prop_map(|t| t.concat().into_bytes())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        #[test]
        fn arbitrary_bytes_never_panic(b in prop::collection::vec(any::<u8>(), 0..600)) {
            no_panic(&b);
        }

        #[test]
        fn arbitrary_ply_headers_with_random_data_never_panic(b in header_soup()) {
            no_panic(&b);
        }

        #[test]
        fn arbitrary_text_clouds_never_panic(b in text_soup()) {
            no_panic(&b);
        }

        #[test]
        fn arbitrary_glb_bodies_never_panic(tail in prop::collection::vec(any::<u8>(), 0..300), len in 0u32..400) {
            let mut b = b"glTF\x02\0\0\0".to_vec();
            b.extend_from_slice(&len.to_le_bytes());
            b.extend(tail);
            no_panic(&b);
        }

        #[test]
        fn corrupted_valid_files_never_panic(pos in 0usize..400, byte in any::<u8>(), cut in 0usize..400, which in 0usize..3) {
            let base = match which {
                0 => super::make_glb(&super::tetra(), &super::TETRA_FACES),
                1 => super::make_ply(super::Enc::Le, super::XYZ_FLOAT, &super::tetra(), "face", &[vec![0, 1, 2, 3]]),
                _ => super::make_ply(super::Enc::Ascii, super::XYZ_FLOAT, &super::tetra(), "tristrips", &[vec![0, 1, 2, -1, 3]]),
            };
            let mut b = base.clone();
            let p = pos % b.len();
            b[p] = byte;
            no_panic(&b);
            no_panic(&base[..cut.min(base.len())]);
        }
    }
}

//! End-to-end tests of the `cssm` binary: real files in, real files out, every `.glb` checked
//! by the Khronos glTF Validator. Geometry is checked here with code independent of the
//! engine's own measures (analytic surfaces, signed volumes, edge counting).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use cssm::gltf_validator::assert_valid;
use glam::DVec3;
use rand::{Rng, SeedableRng};

fn cssm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cssm"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run cssm")
}

fn ok(args: &[&str]) -> Output {
    let out = cssm(args);
    assert!(
        out.status.success(),
        "cssm {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// 20k points uniform in direction on the ellipsoid with semi-axes (1, 0.8, 0.6), as binary PLY.
fn write_ellipsoid(path: &Path, n: usize, seed: u64) -> Vec<DVec3> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut pts = Vec::with_capacity(n);
    while pts.len() < n {
        let d = DVec3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        if d.length_squared() > 1e-4 && d.length_squared() <= 1.0 {
            let u = d.normalize();
            pts.push(DVec3::new(u.x, 0.8 * u.y, 0.6 * u.z) * 10.0 + DVec3::new(3.0, -2.0, 1.0));
        }
    }
    let mut bytes = format!("ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\nend_header\n").into_bytes();
    for p in &pts {
        for c in [p.x, p.y, p.z] {
            bytes.extend_from_slice(&(c as f32).to_le_bytes());
        }
    }
    std::fs::write(path, bytes).unwrap();
    pts.iter()
        .map(|p| DVec3::new(p.x as f32 as f64, p.y as f32 as f64, p.z as f32 as f64))
        .collect()
}

/// Positions and triangles of the first primitive of a .glb, read with the `gltf` crate.
fn read_glb(path: &Path) -> (Vec<DVec3>, Vec<[u32; 3]>, serde_json::Value) {
    let (doc, buffers, _) = gltf::import(path).expect("import glb");
    let mesh = doc.meshes().next().expect("a mesh");
    let prim = mesh.primitives().next().expect("a primitive");
    let reader = prim.reader(|b| Some(&buffers[b.index()]));
    let pos: Vec<DVec3> = reader
        .read_positions()
        .unwrap()
        .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
        .collect();
    let idx: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
    let extras: serde_json::Value = mesh
        .extras()
        .as_ref()
        .map(|r| serde_json::from_str(r.get()).unwrap())
        .unwrap_or_default();
    (
        pos,
        idx.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
        extras,
    )
}

/// (V, E, F, every edge in exactly two triangles, consistently oriented).
fn edge_check(v: usize, tris: &[[u32; 3]]) -> (usize, usize, usize, bool, bool) {
    let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
    for t in tris {
        for k in 0..3 {
            *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
        }
    }
    let consistent = directed
        .iter()
        .all(|(&(a, b), &c)| c == 1 && directed.get(&(b, a)) == Some(&1));
    let undirected: std::collections::HashSet<(u32, u32)> = directed
        .keys()
        .map(|&(a, b)| (a.min(b), a.max(b)))
        .collect();
    let closed = undirected.iter().all(|&(a, b)| {
        directed.get(&(a, b)).copied().unwrap_or(0) + directed.get(&(b, a)).copied().unwrap_or(0)
            == 2
    });
    (v, undirected.len(), tris.len(), closed, consistent)
}

#[test]
fn ellipsoid_cloud_gives_a_closed_embedded_genus_zero_mesh_that_fits() {
    let dir = tmp();
    let cloud_path = dir.path().join("ellipsoid.ply");
    let cloud = write_ellipsoid(&cloud_path, 20_000, 1);
    let out = dir.path().join("ellipsoid.glb");
    let report = dir.path().join("report.json");
    ok(&[
        "reconstruct",
        s(&cloud_path),
        "-o",
        s(&out),
        "--frequency",
        "8",
        "--epochs",
        "20",
        "--report",
        s(&report),
        "--quiet",
    ]);
    assert_valid(&out);

    let (pos, tris, _) = read_glb(&out);
    let (v, e, f, closed, consistent) = edge_check(pos.len(), &tris);
    assert_eq!((v, f), (642, 1280));
    assert!(
        closed && consistent,
        "closed {closed}, consistently wound {consistent}"
    );
    assert_eq!(v as i64 - e as i64 + f as i64, 2, "Euler characteristic");

    // Embedded: the ellipsoid is star-shaped about its centre, and every triangle seen from the
    // centre is positively oriented (positive signed volume). A closed mesh with the sphere's
    // connectivity all of whose triangles project radially with positive orientation covers
    // the sphere exactly once, so it cannot intersect itself.
    let centre = DVec3::new(3.0, -2.0, 1.0);
    for t in &tris {
        let [a, b, c] = t.map(|i| pos[i as usize] - centre);
        assert!(
            a.dot(b.cross(c)) > 0.0,
            "triangle {t:?} is folded or inverted"
        );
    }

    // Fit, measured against the analytic surface and the cloud with brute force.
    let diag = (DVec3::new(20.0, 16.0, 12.0)).length();
    let to_surface = |p: DVec3| {
        let q = p - centre;
        let k = (q.x / 10.0).powi(2) + (q.y / 8.0).powi(2) + (q.z / 6.0).powi(2);
        (q - q / k.sqrt()).length() // radial gap: an upper bound on the distance to the surface
    };
    let mean_vertex_gap = pos.iter().map(|&p| to_surface(p)).sum::<f64>() / pos.len() as f64;
    assert!(
        mean_vertex_gap < 0.01 * diag,
        "vertices are {:.4}% of the diagonal off the surface",
        100.0 * mean_vertex_gap / diag
    );
    // Every cloud point is near a mesh vertex (no part of the surface left uncovered).
    let step = cloud.len() / 2000;
    let worst = cloud
        .iter()
        .step_by(step)
        .map(|&p| {
            pos.iter()
                .map(|&q| (q - p).length())
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max);
    assert!(
        worst < 0.05 * diag,
        "a cloud point is {:.3}% of the diagonal from every vertex",
        100.0 * worst / diag
    );

    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    for key in [
        "params",
        "paper",
        "distortion",
        "angles",
        "fit",
        "topology",
        "timing",
    ] {
        assert!(r.get(key).is_some(), "report lacks {key}");
    }
    for key in ["Q_total", "K_total", "E_total"] {
        assert!(r["paper"][key].is_f64(), "report.paper lacks {key}");
    }
    assert_eq!(r["topology"]["self_intersecting_pairs"], 0);
    assert!(r["fit"]["two_sided_mean_rel"].as_f64().unwrap() < 0.01);
    // A closed genus-0 cloud fitted well: nothing to warn about, and the worst region is near.
    assert_eq!(r["warnings"], serde_json::json!([]), "{}", r["warnings"]);
    assert_eq!(r["cloud_topology"]["genus"], 0, "{}", r["cloud_topology"]);
    let worst = &r["fit"]["surface_to_cloud"];
    assert_eq!(worst["far_area_share"], 0.0, "{worst}");
    assert!(worst["p99_rel"].as_f64().unwrap() < 0.01, "{worst}");
    assert!(std::fs::read_to_string(report.with_extension("svg"))
        .unwrap()
        .starts_with("<svg"));
}

#[test]
fn igea_at_frequency_16_gives_a_glb_the_khronos_validator_accepts() {
    let dir = tmp();
    let out = dir.path().join("igea.glb");
    ok(&[
        "reconstruct",
        "../shared/data/igea-50k.ply",
        "-o",
        s(&out),
        "--frequency",
        "16",
        "--epochs",
        "2",
        "--refine-iterations",
        "2",
        "--quiet",
    ]);
    let report = assert_valid(&out);
    assert_eq!(report["numWarnings"], 0, "{report:#}");
    let (pos, tris, extras) = read_glb(&out);
    assert_eq!(pos.len(), 2562);
    assert_eq!(tris.len(), 5120);
    assert_eq!(extras["params"]["frequency"], 16);
    // The mesh lies in the cloud's original coordinates: inside the cloud's bounding box
    // (read here straight from the float32 records), grown by 5% of its diagonal.
    let bytes = std::fs::read("../shared/data/igea-50k.ply").unwrap();
    let start = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    let cloud: Vec<DVec3> = bytes[start..]
        .chunks_exact(12)
        .map(|c| {
            let f = |i: usize| f32::from_le_bytes(c[i..i + 4].try_into().unwrap()) as f64;
            DVec3::new(f(0), f(4), f(8))
        })
        .collect();
    let lo = cloud
        .iter()
        .fold(DVec3::splat(f64::INFINITY), |a, &p| a.min(p));
    let hi = cloud
        .iter()
        .fold(DVec3::splat(f64::NEG_INFINITY), |a, &p| a.max(p));
    let margin = DVec3::splat(0.05 * (hi - lo).length());
    assert!(pos
        .iter()
        .all(|p| p.cmpge(lo - margin).all() && p.cmple(hi + margin).all()));
}

#[test]
fn output_format_follows_the_extension() {
    let dir = tmp();
    let cloud = dir.path().join("e.ply");
    write_ellipsoid(&cloud, 3000, 2);
    for ext in ["ply", "obj", "glb"] {
        let out = dir.path().join(format!("mesh.{ext}"));
        ok(&[
            "reconstruct",
            s(&cloud),
            "-o",
            s(&out),
            "--frequency",
            "4",
            "--epochs",
            "2",
            "--quiet",
        ]);
        let bytes = std::fs::read(&out).unwrap();
        match ext {
            "ply" => {
                assert!(bytes.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
                let mesh = cssm::io::read::read_mesh(&bytes, None).expect("our PLY reads back");
                assert_eq!((mesh.points.len(), mesh.triangles.len()), (162, 320));
            }
            "obj" => {
                let text = String::from_utf8(bytes).unwrap();
                assert_eq!(text.lines().filter(|l| l.starts_with("v ")).count(), 162);
                assert_eq!(text.lines().filter(|l| l.starts_with("f ")).count(), 320);
            }
            _ => {
                assert_valid(&out);
            }
        }
    }
    let bad = cssm(&[
        "reconstruct",
        s(&cloud),
        "-o",
        s(&dir.path().join("mesh.stl")),
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains(".glb, .ply or .obj"));
}

#[test]
fn snapshots_and_morphing_from_a_previous_result() {
    let dir = tmp();
    let cloud = dir.path().join("e.ply");
    write_ellipsoid(&cloud, 3000, 3);
    let first = dir.path().join("first.glb");
    ok(&[
        "reconstruct",
        s(&cloud),
        "-o",
        s(&first),
        "--frequency",
        "5",
        "--epochs",
        "3",
        "--snapshots",
        "1",
        "--quiet",
    ]);
    let snaps: Vec<PathBuf> = (1..=3)
        .map(|e| dir.path().join(format!("first.snapshots/epoch-{e:04}.glb")))
        .collect();
    for p in &snaps {
        assert_valid(p);
    }
    assert_valid(&dir.path().join("first.morph.glb"));

    // Morph: start from the ellipsoid (semi-axes 10, 8, 6) and learn the sphere of radius 8
    // about the same centre; its vertices start up to 2 away from that sphere.
    let sphere = dir.path().join("sphere.xyz");
    let centre = DVec3::new(3.0, -2.0, 1.0);
    let pts: String = cssm::engine::dome::Dome::new(20)
        .positions
        .iter()
        .map(|p| *p * 8.0 + centre)
        .map(|p| format!("{} {} {}\n", p.x, p.y, p.z))
        .collect();
    std::fs::write(&sphere, pts).unwrap();
    let second = dir.path().join("second.glb");
    ok(&[
        "reconstruct",
        s(&sphere),
        "-o",
        s(&second),
        "--frequency",
        "5",
        "--epochs",
        "3",
        "--init",
        s(&first),
        "--quiet",
    ]);
    assert_valid(&second);
    let (pos, _, _) = read_glb(&second);
    let worst = pos
        .iter()
        .map(|p| ((*p - centre).length() - 8.0).abs())
        .fold(0.0, f64::max);
    assert!(worst < 0.5, "morphed mesh is {worst} off the target sphere");

    // A different frequency cannot start from those weights.
    let bad = cssm(&[
        "reconstruct",
        s(&sphere),
        "-o",
        s(&second),
        "--frequency",
        "6",
        "--init",
        s(&first),
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("vertices"));
}

#[test]
fn bad_inputs_fail_with_a_clear_message_and_nonzero_exit() {
    let dir = tmp();
    let out = dir.path().join("x.glb");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "reconstruct".into(),
                "no/such/file.ply".into(),
                "-o".into(),
                s(&out).into(),
            ],
            "no/such/file.ply",
        ),
        (
            vec![
                "reconstruct".into(),
                "tests/fixtures/read/truncated-vertices.ply".into(),
                "-o".into(),
                s(&out).into(),
            ],
            "truncated-vertices.ply",
        ),
        (
            vec![
                "reconstruct".into(),
                "../shared/data/igea-50k.ply".into(),
                "-o".into(),
                s(&out).into(),
                "--frequency".into(),
                "0".into(),
            ],
            "frequency",
        ),
        (
            vec![
                "reconstruct".into(),
                "../shared/data/igea-50k.ply".into(),
                "-o".into(),
                s(&out).into(),
                "--alpha".into(),
                "2:0.1".into(),
            ],
            "alpha",
        ),
        (
            vec![
                "reconstruct".into(),
                "../shared/data/igea-50k.ply".into(),
                "-o".into(),
                s(&out).into(),
                "--sigma".into(),
                "0.3".into(),
            ],
            "A:B",
        ),
    ];
    for (args, needle) in cases {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = cssm(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{a:?} should fail");
        assert!(
            err.contains(needle),
            "{a:?}: message {err:?} should mention {needle:?}"
        );
    }
    assert!(!out.exists(), "no output file after a failure");
    // Collinear points are not a surface.
    let line = dir.path().join("line.xyz");
    std::fs::write(
        &line,
        (0..10)
            .map(|i| format!("{i} {i} {i}\n"))
            .collect::<String>(),
    )
    .unwrap();
    let o = cssm(&["reconstruct", s(&line), "-o", s(&out)]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("one line"));
}

#[test]
fn bench_prints_json_figures() {
    let o = ok(&[
        "bench",
        "--json",
        "--frequency",
        "3",
        "--epochs",
        "1",
        "--refine-iterations",
        "1",
        "--compare",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("bench prints JSON");
    assert!(v["run"]["wall_s"].as_f64().unwrap() > 0.0);
    assert!(v["one_epoch_one_core_s"]["at_sigma_end"].as_f64().unwrap() > 0.0);
    assert!(v["scmap_evaluations_per_s_one_core"].as_f64().unwrap() > 0.0);
    assert_eq!(v["compare"]["method"], "ssom");
    assert_eq!(v["points"], 50_000);
}

#[test]
fn same_seed_and_input_give_byte_identical_meshes_and_another_seed_does_not() {
    let dir = tmp();
    let cloud = dir.path().join("e.ply");
    write_ellipsoid(&cloud, 4000, 5);
    let run = |name: &str, seed: &str| {
        let out = dir.path().join(name);
        ok(&[
            "reconstruct",
            s(&cloud),
            "-o",
            s(&out),
            "--frequency",
            "6",
            "--epochs",
            "3",
            "--seed",
            seed,
            "--quiet",
        ]);
        std::fs::read(out).unwrap()
    };
    let (a, b, c) = (run("a.glb", "7"), run("b.glb", "7"), run("c.glb", "8"));
    assert!(a == b, "same seed, different bytes");
    assert!(a != c, "different seeds, same bytes");
}

#[test]
fn a_mesh_input_is_sampled_by_area_and_reported_against_its_surface() {
    let dir = tmp();
    let out = dir.path().join("spot.glb");
    let report = dir.path().join("spot.json");
    let input = "../shared/data/spot.obj";
    ok(&[
        "reconstruct",
        input,
        "-o",
        s(&out),
        "--frequency",
        "4",
        "--epochs",
        "4",
        "--sample-points",
        "5000",
        "--report",
        s(&report),
        "-q",
    ]);
    assert_valid(&out);
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let text = std::fs::read_to_string(input).unwrap();
    let faces = text.lines().filter(|l| l.starts_with("f ")).count();
    let vertices = text.lines().filter(|l| l.starts_with("v ")).count();
    // The engine saw the samples, not the file's 2930 vertices.
    assert_eq!(r["input"]["points"], 5000, "{}", r["input"]);
    assert_eq!(r["input"]["mesh"]["faces"], faces);
    assert_eq!(r["input"]["mesh"]["vertices"], vertices);
    let fit = &r["input"]["surface_fit"]["mesh_to_surface"];
    // f = 4 (162 vertices) on Spot: within a few percent of the diagonal of its surface.
    let (mean, max) = (
        fit["mean_rel"].as_f64().unwrap(),
        fit["max_rel"].as_f64().unwrap(),
    );
    assert!(mean > 0.0 && mean < 0.03 && mean <= max, "{fit}");
}

/// `deploy/compose.yaml` cannot rot: it is YAML with the cluster's parts (PostgreSQL, MinIO,
/// two API nodes, two workers, the balancer with its configuration), and every `--flag` and
/// `CSSM_*` variable it gives cssm is one `cssm serve --help` lists; its `AWS_*` variables
/// are ones the README's "Blob store" names; the balancer does not buffer event streams.
#[test]
fn deploy_compose_uses_only_settings_cssm_serve_knows() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("deploy/compose.yaml")).unwrap();
    let mut compose: yaml_serde::Value = yaml_serde::from_str(&text).expect("compose.yaml is YAML");
    compose.apply_merge().expect("its merge keys resolve");
    let help = String::from_utf8(ok(&["serve", "--help"]).stdout).unwrap();
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let blob_store = readme
        .split("### Blob store")
        .nth(1)
        .and_then(|s| s.split("\n### ").next())
        .expect("README has a Blob store section");
    let services = compose["services"].as_mapping().expect("services");
    let mut roles = Vec::new();
    for (name, service) in services {
        let name = name.as_str().unwrap();
        if service["image"].as_str() != Some("cssm:local") {
            continue;
        }
        assert_eq!(service["build"]["dockerfile"], "Dockerfile", "{name}");
        let context = root
            .join("deploy")
            .join(service["build"]["context"].as_str().unwrap());
        assert!(
            context.join("Dockerfile").is_file(),
            "{name}: no Dockerfile"
        );
        let args: Vec<&str> = service["command"]
            .as_sequence()
            .unwrap_or_else(|| panic!("{name}: command as a list"))
            .iter()
            .map(|a| a.as_str().expect("arguments as strings"))
            .collect();
        assert_eq!(args[0], "serve", "{name}");
        for flag in args.iter().filter(|a| a.starts_with("--")) {
            let flag = flag.split('=').next().unwrap();
            assert!(
                help.contains(&format!("{flag} ")) || help.contains(&format!("{flag}\n")),
                "{name}: cssm serve has no {flag}"
            );
        }
        let role = args.windows(2).find(|w| w[0] == "--role").map(|w| w[1]);
        roles.push(role.expect("each node names its role").to_string());
        assert!(args.contains(&"--node-id"), "{name}: a node id of its own");
        let env = service["environment"].as_mapping().expect("environment");
        for key in env.keys().map(|k| k.as_str().unwrap()) {
            if key.starts_with("CSSM_") {
                assert!(
                    help.contains(&format!("[env: {key}]"))
                        || help.contains(&format!("[env: {key}=")),
                    "{name}: cssm serve reads no {key}"
                );
            } else {
                assert!(key.starts_with("AWS_"), "{name}: {key}");
                assert!(
                    blob_store.contains(&format!("`{key}")),
                    "{name}: the README's Blob store does not name {key}"
                );
            }
        }
        for key in ["CSSM_DATABASE_URL", "CSSM_BLOB_STORE", "AWS_ENDPOINT_URL"] {
            assert!(env.contains_key(key), "{name}: no {key}");
        }
        assert!(env["CSSM_DATABASE_URL"]
            .as_str()
            .unwrap()
            .starts_with("postgres://"));
        assert!(env["CSSM_BLOB_STORE"]
            .as_str()
            .unwrap()
            .starts_with("s3://"));
    }
    roles.sort();
    assert_eq!(roles, ["api", "api", "worker", "worker"]);
    for part in ["postgres", "minio", "bucket", "lb"] {
        assert!(services.contains_key(part), "no {part}");
        // Every image but the one built here is pinned to a release.
        let image = services[part]["image"].as_str().unwrap();
        let tag = image.rsplit_once(':').map_or("", |(_, t)| t);
        assert!(
            !tag.is_empty() && tag != "latest",
            "{part}: {image} is not pinned"
        );
    }
    let lb = &services["lb"];
    assert!(lb["image"].as_str().unwrap().starts_with("nginx"));
    let conf = lb["volumes"][0]
        .as_str()
        .unwrap()
        .split(':')
        .next()
        .unwrap();
    let conf = std::fs::read_to_string(root.join("deploy").join(conf)).unwrap();
    assert!(conf.contains("proxy_buffering off;"), "{conf}");
    for api in ["api-1:8080", "api-2:8080"] {
        assert!(conf.contains(api), "the balancer does not reach {api}");
    }
}

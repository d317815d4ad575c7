//! Development harness for the mesh's own conformal sphere map (issue 10): reads a closed
//! genus-0 mesh (PLY, OBJ, glTF), maps it and prints the report block as JSON.
//!
//! `cargo run --release --example conformal_lab -- MESH`
use std::time::Instant;

use cssm::engine::conformal_map;
use cssm::io::read;

fn main() {
    let path = std::env::args().nth(1).expect("MESH");
    let mesh = read::read_mesh(&std::fs::read(&path).expect("read"), None).expect("mesh");
    let t = Instant::now();
    let map = conformal_map::conformal_sphere_map(&mesh.points, &mesh.triangles, &[]).expect("map");
    let report = conformal_map::report(
        &mesh.points,
        &mesh.triangles,
        &map,
        t.elapsed().as_secs_f64(),
    );
    println!(
        "{}",
        serde_json::json!({"mesh": path, "vertices": mesh.points.len(), "conformal_map": report})
    );
}

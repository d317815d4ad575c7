//! Development tool: `N` points sampled uniformly by area from a mesh, written as a binary
//! little-endian PLY of float `x y z` (what a scanner hands over), for the large-cloud
//! measurements (issue 13).
//!
//! `cargo run --release --example sample_cloud -- MESH N SEED OUT.ply`

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [mesh, n, seed, out] = &args[..] else {
        panic!("usage: sample_cloud MESH N SEED OUT.ply");
    };
    let (n, seed): (usize, u64) = (n.parse().expect("N"), seed.parse().expect("SEED"));
    let mesh = cssm::io::read::read_mesh(&std::fs::read(mesh).expect("mesh"), None).expect("mesh");
    let points = cssm::io::sample::sample_surface(&mesh.points, &mesh.triangles, n, seed);
    cssm::bench::large::write_cloud_ply(&points, std::path::Path::new(out)).expect("write");
}

//! Profiling harness for the online training loop: runs `train` on a cloud at a fixed or
//! scheduled σ and prints the wall time and a hash of the resulting weights and `log M`
//! (so that two builds can be compared for bit-identity).
//!
//! `cargo run --release --example train_epoch -- [cloud] [epochs] [sigma0] [sigma1] [alpha0] [alpha1]`
//! (defaults: ../shared/data/igea-50k.ply, 1 epoch, σ 0.3 → 0.3, α 0.001 → 0.001, f = 16).

use std::hash::{DefaultHasher, Hash, Hasher};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use cssm::engine::cloud::normalize::Normalization;
use cssm::engine::dome::Dome;
use cssm::engine::train::{self, Checkpoint, Mapping, Method, TrainParams};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = PathBuf::from(
        args.first()
            .map(String::as_str)
            .unwrap_or("../shared/data/igea-50k.ply"),
    );
    let num = |i: usize, d: f64| {
        args.get(i)
            .map(|s| s.parse::<f64>().expect("a number"))
            .unwrap_or(d)
    };
    let epochs = num(1, 1.0) as u32;
    let s0 = num(2, 0.3);
    let s1 = num(3, s0);
    let a0 = num(4, 0.001);
    let a1 = num(5, a0);
    let f = std::env::var("CSSM_F")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(16);
    let (points, _) = cssm::cli::read_input(&path).expect("readable cloud");
    let xs = Normalization::of(&points).normalize_all(&points);
    let dome = Dome::new(f);
    let params = TrainParams {
        method: Method::Cssm,
        mapping: Mapping::Conformal,
        epochs,
        alpha: (a0, a1),
        sigma: (s0, s1),
        seed: 1,
        cutoff: 1e-6,
        snapshot_every: 0,
        steps_per_neuron: 0,
    };
    let ck = Checkpoint {
        epoch: 0,
        weights: dome.positions.clone(),
        log_m: vec![0.0; dome.vertex_count()],
    };
    let t = Instant::now();
    let out = train::train(
        &dome,
        &xs,
        &params,
        ck,
        &AtomicBool::new(false),
        Duration::from_secs(3600),
        &mut |_| {},
    )
    .expect("trained");
    let dt = t.elapsed().as_secs_f64();
    let mut h = DefaultHasher::new();
    for w in &out.weights {
        [w.x, w.y, w.z].map(f64::to_bits).hash(&mut h);
    }
    let mut hm = DefaultHasher::new();
    for m in &out.log_m {
        m.to_bits().hash(&mut hm);
    }
    println!(
        "{epochs} epoch(s) σ {s0}→{s1}: {dt:.3}s ({:.3}s/epoch), weights {:016x}, log_m {:016x}",
        dt / epochs.max(1) as f64,
        h.finish(),
        hm.finish()
    );
}

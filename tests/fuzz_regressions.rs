//! Every input that once failed a fuzz target (`tests/fuzz-regressions/<target>/`) and every
//! seed of its corpus (`fuzz/seeds/<target>/`) goes through that target's own checks
//! (`cssm::fuzz_checks::check`, the function the fuzz binaries call), with the same heap
//! accounting, so a defect the fuzzer once found fails `cargo test` if it comes back.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use cssm::fuzz_checks::{check, counting_installed, CountingAlloc, TARGETS};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn files(dir: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = rd
        .map(|e| e.expect("a directory entry").path())
        .filter(|p| p.is_file() && p.extension().is_none_or(|e| e != "py"))
        .collect();
    v.sort();
    v
}

/// Runs the target's checks on every regression input and seed; reports all failures at once.
fn run(target: &str) {
    let regressions = files(&Path::new("tests/fuzz-regressions").join(target));
    let seeds = files(&Path::new("fuzz/seeds").join(target));
    assert!(!seeds.is_empty(), "no seeds for {target}");
    let mut failed = Vec::new();
    for path in regressions.iter().chain(&seeds) {
        let bytes = std::fs::read(path).expect("readable input");
        if catch_unwind(AssertUnwindSafe(|| check(target, &bytes))).is_err() {
            failed.push(path.display().to_string());
        }
    }
    assert!(counting_installed(), "the counting allocator is not in use");
    assert!(
        failed.is_empty(),
        "{target}: {} of {} inputs fail the fuzz checks: {failed:?}",
        failed.len(),
        regressions.len() + seeds.len()
    );
}

#[test]
fn every_fuzz_target_has_a_regression_test() {
    let here: Vec<&str> = vec!["ply", "obj", "xyz", "gltf", "glb", "detect", "job_json"];
    assert_eq!(TARGETS.to_vec(), here);
    for t in TARGETS {
        assert!(
            Path::new("fuzz/fuzz_targets")
                .join(format!("{t}.rs"))
                .is_file(),
            "fuzz/fuzz_targets/{t}.rs is missing"
        );
    }
}

#[test]
fn ply_inputs_that_once_failed_pass_the_fuzz_checks() {
    run("ply");
}

#[test]
fn obj_inputs_that_once_failed_pass_the_fuzz_checks() {
    run("obj");
}

#[test]
fn xyz_inputs_that_once_failed_pass_the_fuzz_checks() {
    run("xyz");
}

#[test]
fn gltf_inputs_that_once_failed_pass_the_fuzz_checks() {
    run("gltf");
}

#[test]
fn glb_inputs_that_once_failed_pass_the_fuzz_checks() {
    run("glb");
}

#[test]
fn detect_inputs_that_once_failed_pass_the_fuzz_checks() {
    run("detect");
}

#[test]
fn job_json_inputs_that_once_failed_pass_the_fuzz_checks() {
    run("job_json");
}

//! The invariants the fuzz targets (`fuzz/`) check, in one place, so that the fuzz crate and
//! `tests/fuzz_regressions.rs` run exactly the same checks on an input. Not part of the API.
//!
//! Every check panics when an invariant breaks; returning means the input was handled well:
//! - a reader either returns a cloud whose points are all finite, that passes
//!   [`read::validate_cloud`], and that has no more points than the bytes could encode, or a
//!   typed [`ReadError`] with a short message;
//! - a mesh read has only in-range, non-degenerate triangles, no more than the bytes could
//!   encode;
//! - the job-parameter JSON resolves to valid [`Params`] within the limits, or to a 4xx
//!   [`Problem`];
//! - the peak heap growth during a call stays under [`alloc_budget`] of the input's size
//!   (measured by [`CountingAlloc`] when the binary installs it as its global allocator).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::engine::params::{validate, Params};
use crate::io::read::{self, Format, ReadError};
use crate::service::api::job_params;
use crate::service::problem::Problem;
use crate::service::ServeArgs;

/// The fuzz targets, by name (the names of `fuzz/fuzz_targets/*.rs` and of the folders of
/// `tests/fuzz-regressions/`).
pub const TARGETS: [&str; 7] = ["ply", "obj", "xyz", "gltf", "glb", "detect", "job_json"];

/// Runs the check of the target `name` on `data`. Panics on an unknown name.
pub fn check(name: &str, data: &[u8]) {
    match name {
        "ply" => reader(data, Format::Ply),
        "obj" => reader(data, Format::Obj),
        "xyz" => reader(data, Format::Xyz),
        "gltf" => reader(data, Format::Gltf),
        "glb" => reader(&glb_container(data), Format::Gltf),
        "detect" => detect(data),
        "job_json" => job_json(data),
        _ => panic!("unknown fuzz target {name:?}"),
    }
}

// ---------------------------------------------------------------- allocation accounting

thread_local! {
    static CURRENT: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}
static INSTALLED: AtomicBool = AtomicBool::new(false);

/// The system allocator, counting the live heap bytes and their peak per thread (readers are
/// single-threaded, so a thread's count is the call's).
pub struct CountingAlloc;

fn note(delta: isize) {
    let _ = CURRENT.try_with(|c| {
        let now = c.get() + delta;
        c.set(now);
        let _ = PEAK.try_with(|p| {
            if now > p.get() {
                p.set(now);
            }
        });
    });
}

// SAFETY: every call forwards to `System` unchanged; the bookkeeping only touches
// const-initialised thread-locals without destructors, which never allocate.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        INSTALLED.store(true, Ordering::Relaxed);
        let p = System.alloc(layout);
        if !p.is_null() {
            note(layout.size() as isize);
        }
        p
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        INSTALLED.store(true, Ordering::Relaxed);
        let p = System.alloc_zeroed(layout);
        if !p.is_null() {
            note(layout.size() as isize);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout);
        note(-(layout.size() as isize));
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = System.realloc(ptr, layout, new_size);
        if !p.is_null() {
            // Counted as if the old block lived until the new one existed.
            note(new_size as isize);
            note(-(layout.size() as isize));
        }
        p
    }
}

/// Whether [`CountingAlloc`] is this binary's global allocator.
pub fn counting_installed() -> bool {
    INSTALLED.load(Ordering::Relaxed)
}

/// Runs `f` and returns its result and the peak heap growth during it (bytes; `None` when
/// [`CountingAlloc`] is not installed).
pub fn peak_during<R>(f: impl FnOnce() -> R) -> (R, Option<usize>) {
    let base = CURRENT.with(Cell::get);
    PEAK.with(|p| p.set(base));
    let r = f();
    let peak = PEAK.with(Cell::get);
    let grown = (peak - base).max(0) as usize;
    (r, counting_installed().then_some(grown))
}

/// The most heap a reader may use for an input of `len` bytes: a small multiple of it (a
/// binary PLY vertex of three 1-byte coordinates becomes a 24-byte `DVec3`, and a vector may
/// hold twice what it needs while growing) plus a fixed allowance.
pub fn alloc_budget(len: usize) -> usize {
    64 * len + (1 << 20)
}

fn check_alloc(what: &str, len: usize, peak: Option<usize>) {
    if let Some(peak) = peak {
        assert!(
            peak <= alloc_budget(len),
            "{what}: peak heap growth {peak} bytes for a {len}-byte input (budget {})",
            alloc_budget(len)
        );
    }
}

// ---------------------------------------------------------------- readers

/// The fewest input bytes one point can take in a format (a bound on the point count).
fn min_point_bytes(f: Format) -> usize {
    match f {
        Format::Ply => 3,   // binary, three 1-byte coordinates
        Format::Obj => 7,   // `v 0 0 0`
        Format::Xyz => 5,   // `0 0 0`
        Format::Gltf => 12, // float32 VEC3, whatever the container
    }
}

fn check_error(what: &str, e: &ReadError) {
    let kind = e.kind();
    assert!(
        !kind.is_empty() && kind.bytes().all(|c| c.is_ascii_lowercase() || c == b'_'),
        "{what}: error kind {kind:?} is not snake_case"
    );
    let msg = e.to_string();
    assert!(
        msg.len() <= 2048,
        "{what}: error message of {} bytes: {:?}…",
        msg.len(),
        &msg[..msg.floor_char_boundary(200)]
    );
    let p = Problem::unreadable_cloud(e);
    assert_eq!(p.status, 422, "{what}: {e} answers {}", p.status);
}

fn check_cloud(what: &str, len: usize, points: &[glam::DVec3], f: Format) {
    assert!(
        points.iter().all(|p| p.is_finite()),
        "{what}: a non-finite point was returned"
    );
    assert!(
        points.len().saturating_mul(min_point_bytes(f)) <= len,
        "{what}: {} points from {len} bytes of {f}",
        points.len()
    );
}

/// `read_cloud` and `read_mesh` with the format given.
fn reader(data: &[u8], f: Format) {
    let _ = read_cloud_checked(data, Some(f));
    read_mesh_checked(data, Some(f));
}

fn read_cloud_checked(data: &[u8], f: Option<Format>) -> Result<Format, ReadError> {
    let (r, peak) = peak_during(|| read::read_cloud(data, f));
    check_alloc("read_cloud", data.len(), peak);
    match r {
        Ok((cloud, used)) => {
            if let Some(f) = f {
                assert_eq!(used, f, "read_cloud used another format than it was told");
            }
            check_cloud("read_cloud", data.len(), &cloud.points, used);
            if let Err(e) = read::validate_cloud(&cloud.points) {
                panic!("read_cloud returned a cloud that fails validation: {e}");
            }
            Ok(used)
        }
        Err(e) => {
            check_error("read_cloud", &e);
            Err(e)
        }
    }
}

fn read_mesh_checked(data: &[u8], f: Option<Format>) {
    let (r, peak) = peak_during(|| read::read_mesh(data, f));
    check_alloc("read_mesh", data.len(), peak);
    match r {
        Ok(m) => {
            let f = f.or_else(|| read::detect_format(data)).expect("a format");
            check_cloud("read_mesh", data.len(), &m.points, f);
            assert!(!m.triangles.is_empty(), "read_mesh: Ok without triangles");
            assert!(
                m.triangles.len() <= data.len(),
                "read_mesh: {} triangles from {} bytes",
                m.triangles.len(),
                data.len()
            );
            let n = m.points.len();
            for t in &m.triangles {
                assert!(
                    t.iter().all(|&v| (v as usize) < n),
                    "read_mesh: triangle {t:?} out of range ({n} points)"
                );
                assert!(
                    t[0] != t[1] && t[1] != t[2] && t[0] != t[2],
                    "read_mesh: degenerate triangle {t:?}"
                );
            }
        }
        Err(e) => check_error("read_mesh", &e),
    }
}

/// The upload path without `?format=`: detection, then the detected format's reader; the same
/// outcome as naming that format.
fn detect(data: &[u8]) {
    let detected = read::detect_format(data);
    let auto = read_cloud_checked(data, None);
    match detected {
        None => assert!(
            matches!(auto, Err(ReadError::UnknownFormat)),
            "undetected format but read_cloud gave {auto:?}"
        ),
        Some(f) => {
            let named = read::read_cloud(data, Some(f)).map(|(c, _)| c.points.len());
            let auto_n = read::read_cloud(data, None).map(|(c, _)| c.points.len());
            assert_eq!(
                auto_n, named,
                "detected {f} but reading differs from naming it"
            );
        }
    }
    read_mesh_checked(data, None);
}

/// GLB input: raw when it starts with the magic; otherwise the bytes up to the first NUL are
/// the JSON chunk and the rest the BIN chunk of a well-formed container, so the fuzzer's
/// mutations reach the document instead of dying on the container's lengths.
pub fn glb_container(data: &[u8]) -> Vec<u8> {
    if data.starts_with(b"glTF") {
        return data.to_vec();
    }
    let (json, bin) = match data.iter().position(|&c| c == 0) {
        Some(i) => (&data[..i], Some(&data[i + 1..])),
        None => (data, None),
    };
    let pad = |n: usize| (4 - n % 4) % 4;
    let jl = json.len() + pad(json.len());
    let bl = bin.map_or(0, |b| 8 + b.len() + pad(b.len()));
    let total = 12 + 8 + jl + bl;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(jl as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(json);
    out.resize(out.len() + pad(json.len()), b' ');
    if let Some(b) = bin {
        out.extend_from_slice(&((b.len() + pad(b.len())) as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(b);
        out.resize(out.len() + pad(b.len()), 0);
    }
    out
}

// ---------------------------------------------------------------- job parameters

/// The body of `POST /v1/jobs` under the default limits: valid parameters within the limits,
/// or a 4xx problem that serializes.
#[allow(clippy::result_large_err)] // `Problem` is the service's error type as it is
fn job_json(data: &[u8]) {
    let config = ServeArgs::default();
    let (r, peak) = peak_during(|| job_params(data, &config));
    check_alloc("job_params", data.len(), peak);
    match r {
        Ok((_, p)) => check_params(&p, &config),
        Err(p) => {
            assert!(
                (400..500).contains(&p.status),
                "job_params answered {}: {}",
                p.status,
                p.detail
            );
            assert!(p.detail.len() <= 4096, "a {}-byte detail", p.detail.len());
            serde_json::to_vec(&p).expect("a problem serializes");
        }
    }
}

fn check_params(p: &Params, config: &ServeArgs) {
    if let Err(e) = validate(p) {
        panic!("job_params accepted invalid parameters: {e}");
    }
    assert!(
        p.frequency <= config.max_frequency,
        "frequency over the limit"
    );
    assert!(p.train.epochs <= config.max_epochs, "epochs over the limit");
}

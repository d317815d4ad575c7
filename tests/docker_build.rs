//! The image must build (issue 11, item 7). No Docker engine runs here and base images cannot
//! be pulled, so this lays out the Dockerfile's build context as its build stage does (each
//! `COPY` of the stage, with `.dockerignore` applied) in a temporary folder and runs the stage's
//! build there, as `cargo check --locked --bin cssm`: a file that the build needs but that the
//! Dockerfile leaves out fails here.
//!
//! The check uses this test's own target folder, in the dev profile (its lock is not the
//! release profile's, which the running `cargo test --release` holds), so that dependencies
//! already checked there are reused.

use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// A `COPY` of the build stage: sources (relative to the context) and destination (relative
/// to the stage's `WORKDIR`).
#[derive(Debug)]
struct Copy {
    sources: Vec<String>,
    dest: String,
}

/// The build stage (from the first `FROM` to the next): its `COPY`s and its `RUN` lines.
fn build_stage(dockerfile: &str) -> (Vec<Copy>, Vec<String>) {
    let mut copies = Vec::new();
    let mut runs = Vec::new();
    let mut froms = 0;
    for line in dockerfile.lines().map(str::trim) {
        let upper = line.to_ascii_uppercase();
        if upper.starts_with("FROM ") {
            froms += 1;
            continue;
        }
        if froms != 1 {
            continue;
        }
        if upper.starts_with("COPY ") {
            let words: Vec<&str> = line.split_whitespace().skip(1).collect();
            assert!(
                !words.iter().any(|w| w.starts_with("--")),
                "COPY flags are not understood by this test: {line}"
            );
            let (dest, sources) = words.split_last().expect("COPY needs a destination");
            copies.push(Copy {
                sources: sources.iter().map(|s| s.to_string()).collect(),
                dest: dest.to_string(),
            });
        } else if upper.starts_with("RUN ") {
            runs.push(line[4..].trim().to_string());
        }
    }
    (copies, runs)
}

/// `.dockerignore` patterns of the forms this repository uses: `name/` (at the top),
/// `**/name/` (anywhere), `/name/`.
struct Ignore {
    top: Vec<String>,
    anywhere: Vec<String>,
}

impl Ignore {
    fn read(root: &Path) -> Ignore {
        let text = std::fs::read_to_string(root.join(".dockerignore")).unwrap_or_default();
        let mut ignore = Ignore {
            top: Vec::new(),
            anywhere: Vec::new(),
        };
        for p in text.lines().map(str::trim) {
            if p.is_empty() || p.starts_with('#') {
                continue;
            }
            let p = p.trim_end_matches('/');
            if let Some(name) = p.strip_prefix("**/") {
                assert!(!name.contains('/'), "pattern not understood: {p}");
                ignore.anywhere.push(name.to_string());
            } else {
                let name = p.trim_start_matches('/');
                assert!(
                    !name.contains(['/', '*', '?', '!']),
                    "pattern not understood: {p}"
                );
                ignore.top.push(name.to_string());
            }
        }
        ignore
    }

    fn excludes(&self, rel: &Path) -> bool {
        let parts: Vec<String> = rel
            .components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect();
        parts.first().is_some_and(|f| self.top.contains(f))
            || parts.iter().any(|p| self.anywhere.contains(p))
    }
}

/// Copies `rel` (a file or a folder, relative to `root`) to `to`, leaving out what `ignore`
/// excludes.
fn copy_tree(root: &Path, rel: &Path, to: &Path, ignore: &Ignore) {
    if ignore.excludes(rel) {
        return;
    }
    let from = root.join(rel);
    let meta = std::fs::metadata(&from)
        .unwrap_or_else(|e| panic!("the Dockerfile copies {}: {e}", rel.display()));
    if meta.is_dir() {
        std::fs::create_dir_all(to).unwrap();
        for entry in std::fs::read_dir(&from).unwrap() {
            let name = entry.unwrap().file_name();
            copy_tree(root, &rel.join(&name), &to.join(&name), ignore);
        }
    } else {
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::fs::copy(&from, to).unwrap();
    }
}

/// Lays out the build stage's context in `dir`, leaving out the sources in `skip`.
fn lay_out(dir: &Path, copies: &[Copy], skip: &[&str]) {
    let root = Path::new(ROOT);
    let ignore = Ignore::read(root);
    for c in copies {
        let dest = dir.join(c.dest.trim_start_matches("./"));
        for s in c.sources.iter().filter(|s| !skip.contains(&s.as_str())) {
            let src = Path::new(s);
            let is_dir = root.join(src).is_dir();
            // Docker: a folder's contents go into the destination; a file goes into it if it
            // ends with `/` (or there are several sources), else becomes it.
            let to = if is_dir {
                dest.clone()
            } else if c.dest.ends_with('/') || c.sources.len() > 1 {
                dest.join(src.file_name().unwrap())
            } else {
                dest.clone()
            };
            copy_tree(root, src, &to, &ignore);
        }
    }
}

/// This test binary's target folder (`…/target`, above `release/deps`).
fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.ancestors()
        .find(|p| p.join("CACHEDIR.TAG").exists())
        .map(Path::to_path_buf)
        .unwrap_or_else(|| Path::new(ROOT).join("target"))
}

fn check(dir: &Path) -> std::process::Output {
    Command::new(env!("CARGO"))
        .args(["check", "--locked", "--bin", "cssm"])
        .current_dir(dir)
        .env("CARGO_TARGET_DIR", target_dir())
        .output()
        .expect("run cargo")
}

#[test]
fn the_dockerfile_build_stage_reads_the_commands_this_test_runs() {
    let text = std::fs::read_to_string(Path::new(ROOT).join("Dockerfile")).unwrap();
    let (copies, runs) = build_stage(&text);
    assert!(copies
        .iter()
        .any(|c| c.sources.contains(&"src".to_string())));
    // The stage builds the binary with the lockfile; the test checks the same target.
    assert!(
        runs.iter().any(|r| r.starts_with("cargo build")
            && r.contains("--locked")
            && r.contains("--bin cssm")),
        "the build stage's RUN lines changed: {runs:?}; update this test"
    );
}

#[test]
fn the_image_builds_from_what_the_dockerfile_copies() {
    let text = std::fs::read_to_string(Path::new(ROOT).join("Dockerfile")).unwrap();
    let (copies, _) = build_stage(&text);
    let ctx = tempfile::tempdir().unwrap();
    lay_out(ctx.path(), &copies, &[]);
    let out = check(ctx.path());
    assert!(
        out.status.success(),
        "the Dockerfile's build stage does not build from what it copies:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // And the check can fail: the same context without the soak's file, which Cargo.toml
    // declares as a [[test]], does not build.
    let short = tempfile::tempdir().unwrap();
    lay_out(short.path(), &copies, &["tests/soak.rs"]);
    let out = check(short.path());
    assert!(
        !out.status.success(),
        "a context without tests/soak.rs should not build"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("soak"), "{err}");
}

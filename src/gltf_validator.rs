//! Runs the Khronos glTF Validator (npm package `gltf-validator`, pinned in
//! `tools/gltf-validator/package-lock.json`) on `.glb` files: the tests check every mesh they
//! produce with it, and the experiments check theirs.
//!
//! The validator is installed on first use with `npm ci` into `tools/gltf-validator/` (under
//! a file lock, so parallel tests install it once). There is no skip: when node or npm is
//! missing, [`validate`] returns an error that says what to install.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

/// The folder holding `package.json`, `package-lock.json` and `validate.mjs`.
pub fn tool_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/gltf-validator")
}

/// Installs the validator from the lockfile unless it is already there.
pub fn ensure_installed() -> Result<(), String> {
    crate::node_tools::npm_ci_once(&tool_dir(), "gltf-validator")
}

/// The validator's summary for one file: `{numErrors, numWarnings, messages, …}`.
pub fn validate(path: &Path) -> Result<Value, String> {
    ensure_installed()?;
    let script = tool_dir().join("validate.mjs");
    let out = Command::new("node")
        .arg(&script)
        .arg(path)
        .output()
        .map_err(|e| format!("cannot run node ({e}): install Node.js (>= 16)"))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if !matches!(out.status.code(), Some(0) | Some(1)) {
        return Err(format!(
            "validator failed on {} ({}): {}{}",
            path.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr),
            stdout
        ));
    }
    let line = stdout
        .lines()
        .next()
        .ok_or_else(|| format!("validator printed nothing for {}", path.display()))?;
    let report: Value = serde_json::from_str(line)
        .map_err(|e| format!("unreadable validator output ({e}): {line}"))?;
    if !report.get("numErrors").is_some_and(Value::is_u64) {
        return Err(format!("unexpected validator output: {line}"));
    }
    Ok(report)
}

/// Panics unless the validator accepts the file with zero errors (for tests).
pub fn assert_valid(path: &Path) -> Value {
    let report = validate(path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        report["numErrors"],
        0,
        "glTF validator errors in {}: {report:#}",
        path.display()
    );
    report
}

/// Runs the validator once on many files (one `node` start); returns each file's error count
/// and summary, or an error when the validator cannot run or a file cannot be read.
pub fn validate_all(paths: &[PathBuf]) -> Result<Vec<(PathBuf, Value)>, String> {
    if paths.is_empty() {
        return Ok(Vec::new());
    }
    ensure_installed()?;
    let out = Command::new("node")
        .arg(tool_dir().join("validate.mjs"))
        .args(paths)
        .output()
        .map_err(|e| format!("cannot run node ({e}): install Node.js (>= 16)"))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    let reports: Vec<Value> = stdout
        .lines()
        .map(|l| {
            serde_json::from_str(l).map_err(|e| format!("unreadable validator output ({e}): {l}"))
        })
        .collect::<Result<_, _>>()?;
    if reports.len() != paths.len() || reports.iter().any(|r| r.get("numErrors").is_none()) {
        return Err(format!(
            "validator failed ({}): {}{stdout}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    Ok(paths.iter().cloned().zip(reports).collect())
}

/// Panics unless every file passes the validator with zero errors (for tests).
pub fn assert_all_valid(paths: &[PathBuf]) {
    for (path, report) in validate_all(paths).unwrap_or_else(|e| panic!("{e}")) {
        assert_eq!(
            report["numErrors"],
            0,
            "glTF validator errors in {}: {report:#}",
            path.display()
        );
    }
}

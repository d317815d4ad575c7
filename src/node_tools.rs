//! The repository's pinned Node.js tools (`tools/gltf-validator`, `tools/playwright`), each a
//! folder with `package.json` and `package-lock.json`: installed on first use with `npm ci`,
//! under a file lock so that parallel tests install a tool once.

use std::path::Path;
use std::process::Command;

/// Runs `npm ci` in `dir` unless `node_modules/<package>` is already there. There is no
/// skip: when npm is missing or fails, the error says what to install.
pub fn npm_ci_once(dir: &Path, package: &str) -> Result<(), String> {
    let module = dir.join("node_modules").join(package).join("package.json");
    if module.exists() {
        return Ok(());
    }
    let lock_path = dir.join(".install.lock");
    let lock = std::fs::File::create(&lock_path)
        .map_err(|e| format!("cannot create {}: {e}", lock_path.display()))?;
    lock.lock()
        .map_err(|e| format!("cannot lock {}: {e}", lock_path.display()))?;
    if module.exists() {
        return Ok(());
    }
    let out = Command::new("npm")
        .args(["ci", "--no-audit", "--no-fund", "--loglevel=error"])
        .current_dir(dir)
        .output()
        .map_err(|e| format!("cannot run npm ({e}): install Node.js (>= 18) with npm"))?;
    if !out.status.success() || !module.exists() {
        return Err(format!(
            "`npm ci` in {} failed: {}",
            dir.display(),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    Ok(())
}

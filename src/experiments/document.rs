//! The document around the sections: its header (command, commit, machine, load, units,
//! contents) and footer (differences from the paper, validator results, how to reproduce),
//! and the provenance they quote (the git commit, the load average).

use std::fmt::Write as _;

use super::lab::Lab;
use super::ExperimentsArgs;

pub(super) fn git_commit() -> String {
    let run = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match run(&["rev-parse", "--short=12", "HEAD"]) {
        Some(c) => {
            let dirty = run(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty {
                format!("{c} (with uncommitted changes)")
            } else {
                c
            }
        }
        None => "unknown (not a git checkout)".into(),
    }
}

/// The 1-minute load average (Linux), to say how busy the machine was.
pub fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

pub(super) fn header(lab: &Lab, args: &ExperimentsArgs, total_s: f64) -> String {
    let m = crate::bench::machine();
    let mut s = String::from("# Results: the paper's experiments, rerun\n\n");
    if args.quick {
        s.push_str(
            "> **Quick mode**: every experiment at a reduced size (subsampled clouds, small \
             domes, few epochs). These figures check that the pipeline runs; they say \
             nothing about the method.\n\n",
        );
    }
    let _ = writeln!(
        s,
        "Written by `cssm experiments{}` at commit `{}` on {} ({} hardware threads); {} runs, \
         {:.0} s of wall time in all (each run's time is in its table). Every number and \
         figure below comes from that run; only the paper's own values are quoted, and say \
         so. Rerunning gives the same document apart from the times.\n",
        if args.quick { " --quick" } else { "" },
        lab.commit,
        m["cpu"].as_str().unwrap_or("unknown CPU"),
        m["threads"],
        lab.runs.len(),
        total_s
    );
    if let (Some(a), Some(b)) = lab.load {
        let _ = writeln!(
            s,
            "The machine's 1-minute load average was {a:.1} when the runs began and {b:.1} when \
             they ended{}.\n",
            if a.max(b) > 1.5 * m["threads"].as_f64().unwrap_or(1.0) {
                ": it was busy with other work, so the times are longer than on a quiet machine"
            } else {
                ""
            }
        );
    }
    s.push_str(
        "Units: fit and ground-truth distances are relative to the bounding-box diagonal of \
         the cloud (fit) or of the ground-truth mesh, in percent; \"mean / max\" is the mean \
         over both directions pooled (cloud or ground-truth points to the mesh surface, mesh \
         vertices to the cloud or surface) and the larger of the two maxima. Q_total, K_total \
         and E_total are the paper's eqs. 17–21 evaluated in the normalized frame (SPEC §2, \
         §5) at the final α and σ. Angle distortion is |θ_mesh − θ_sphere| per corner; \
         quasi-conformal distortion s1/s2 per triangle (1 = conformal). Both are of the \
         dome map (`_SPHERE`, neuron i at n_i) unless a column says \"conformal map\": the \
         finished mesh's own conformal sphere map (`_SPHERE_CONFORMAL`, README \"Two sphere \
         maps\"), with its count of triangles turned over on the sphere.\n\n",
    );
    s.push_str(
        "Contents: 1. Igea (Tables 1, 2) · 2. Spot (Table 3, Fig. 11) · 3. Mesh angles \
         (Fig. 12) · 4. Morphing (Figs. 13, 14) · 5. Hole recovery (Fig. 15) · 6. Mixed \
         patterns (Fig. 16) · 7. Noise (Fig. 17) · 8. Genus 1 and an open scan · 9. Large \
         clouds · 10. Shapes with limbs · Differences from the paper\n\n",
    );
    s
}

pub(super) fn footer(lab: &Lab) -> String {
    let mut s = String::from("## Differences from the paper\n\n");
    s.push_str(
        "- **Models.** The paper's Venus and male heads are not available; Igea (a Cyberware \
         head of the same family) stands in for them, Spot for its second model, and \
         the clouds have 50,000 points drawn from the ground-truth meshes (see \
         `../shared/data/README.md`). Its mixed-pattern test used two different heads; here \
         the second head is a rotated, scaled copy of the first.\n\
         - **Q, K, E.** The paper does not say in which units its clouds were, and Q_total and \
         E_total depend on the scale of the data and of the step sizes; ours are evaluated in \
         the normalized frame of SPEC §2, so only their closeness to 1 (Q, K) and to 0 (E) and \
         the CSSM-vs-SSOM ordering are comparable with its tables, not the digits.\n\
         - **Schedules.** Where the paper gives no epoch count (hole, mixed, noise) 80 epochs \
         are used, as in its Table 1 run; where it gives a constant α, α is constant. The \
         default's sphere schedule (σ to a smaller final value, then a refine stage) is \
         reported beside the paper's; the service's default starts from the wrapping stage \
         (section 10) and falls back to it.\n\
         - **Ground truth.** The paper shows pictures; the distances to the ground-truth \
         meshes here are this project's addition.\n\n",
    );
    if !lab.validator.is_empty() {
        s.push_str("## Files checked by the Khronos glTF Validator\n\n");
        for (name, r) in &lab.validator {
            let _ = match r {
                Ok((e, w)) => writeln!(s, "- `{name}`: {e} errors, {w} warnings"),
                Err(e) => writeln!(s, "- `{name}`: the validator could not run ({e})"),
            };
        }
        s.push('\n');
    }
    s.push_str(
        "## Reproduce\n\n```sh\ncargo run --release -- experiments --data ../shared/data --out docs\n```\n\n\
         `--quick` runs everything at a reduced size in well under two minutes (CI runs it \
         through `cargo test --release`, test `experiments_quick_mode_writes_every_section`).\n",
    );
    s
}

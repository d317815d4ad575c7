//! The numerical engine: plain synchronous Rust (glam, rayon), no tokio, HTTP or database.
//!
//! [`reconstruct::reconstruct`] is the entry point and runs the pipeline; [`params`] says what
//! a job asks of it. The stages, in data-path order, each in its own module and each usable
//! and tested on its own:
//! 1. [`wrap`]: the wrapping stage (default preset): the dome placed on the cloud's own closed
//!    surface (lattice solid, isosurface, sphere flow, equal-area placement);
//! 2. [`train`]: the online CSSM / SSOM (SPEC §3), with its coarse-to-fine first epochs
//!    ([`train::coarse`]), the winner search, the fan triangle and the Schwarz–Christoffel
//!    map ([`train::scmap`], §4);
//! 3. [`refine`]: the refine stage: the trained mesh pulled onto the data, triangles kept regular;
//! 4. [`remesh`]: the remeshing stage: the refined dome remeshed with free connectivity, each
//!    vertex's sphere point carried along (the map from the sphere stays a bijection);
//! 5. [`measure`]: the paper's and the geometric measures (§5);
//! 6. [`conformal_map`]: the finished mesh's own conformal sphere map;
//! 7. [`warnings`]: stable codes for what a result did not capture (a web, a genus > 0, …).
//!
//! Below the stages, used by any of them and using none: [`cloud`] (normalization, the
//! nearest-point index, the cloud's own topology and spacing), [`dome`] (the geodesic network
//! space, §1, and point location on the sphere) and [`geom`] (bounding boxes, triangles, a
//! mesh's triangle tree, normals and areas). A stage uses only these and the stages before it.
pub mod cloud;
pub mod dome;
pub mod geom;

pub mod conformal_map;
pub mod measure;
pub mod refine;
pub mod remesh;
pub mod train;
pub mod warnings;
pub mod wrap;

pub mod params;
pub mod reconstruct;

pub use params::{Params, Preset};
pub use reconstruct::{reconstruct, Event, Reconstruction, Start};

/// The layering rule above, read off the sources: every `crate::engine::…` path outside a
/// comment names a helper, an earlier stage, or the module itself.
#[cfg(test)]
mod layering {
    use std::path::Path;

    /// Helpers, then stages in data-path order, then the top. A module may use those before it
    /// in its own group's order only where it is a stage; a helper may use helpers only.
    const HELPERS: [&str; 3] = ["geom", "cloud", "dome"];
    const STAGES: [&str; 7] = [
        "wrap",
        "train",
        "refine",
        "remesh",
        "measure",
        "conformal_map",
        "warnings",
    ];
    const TOP: [&str; 2] = ["params", "reconstruct"];

    fn sources(module: &str) -> Vec<(String, String)> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/engine");
        let file = root.join(format!("{module}.rs"));
        let mut out = Vec::new();
        let mut stack = vec![if file.exists() {
            file
        } else {
            root.join(module)
        }];
        while let Some(p) = stack.pop() {
            if p.is_dir() {
                stack.extend(std::fs::read_dir(&p).unwrap().map(|e| e.unwrap().path()));
            } else if p.extension().is_some_and(|e| e == "rs") {
                out.push((
                    p.display().to_string(),
                    std::fs::read_to_string(&p).unwrap(),
                ));
            }
        }
        assert!(!out.is_empty(), "no sources for {module}");
        out
    }

    fn used(source: &str) -> Vec<String> {
        source
            .lines()
            .map(str::trim_start)
            .filter(|l| !l.starts_with("//"))
            .flat_map(|l| {
                l.match_indices("crate::engine::")
                    .map(move |(i, _)| &l[i + 15..])
            })
            .map(|rest| {
                rest.chars()
                    .take_while(|c| c.is_ascii_lowercase() || *c == '_')
            })
            .map(|name| name.collect())
            .filter(|name: &String| !name.is_empty())
            .collect()
    }

    #[test]
    fn stages_use_only_helpers_and_earlier_stages_and_helpers_use_no_stage() {
        let order: Vec<&str> = HELPERS.iter().chain(&STAGES).chain(&TOP).copied().collect();
        let mut broken = Vec::new();
        for (rank, module) in order.iter().enumerate() {
            let allowed = |other: &str| {
                let r = order.iter().position(|m| *m == other);
                match r {
                    None => false,
                    Some(r) if HELPERS.contains(module) => HELPERS.contains(&other) && r <= rank,
                    Some(r) => r <= rank,
                }
            };
            for (path, text) in sources(module) {
                for other in used(&text) {
                    if other != *module && !allowed(&other) {
                        broken.push(format!("{path} uses engine::{other}"));
                    }
                }
            }
        }
        assert!(broken.is_empty(), "layering broken:\n{}", broken.join("\n"));
    }
}

//! `cssm experiments --quick`, the way CI and a reader use it: the real binary writes
//! `RESULTS.md` and its figures into a temporary folder; every linked figure must exist and be
//! a well-formed SVG, PNG or glTF file (the morph sequence through the Khronos validator), every
//! section must be there, and a second run must draw byte-identical figures.

use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;

fn run_quick(out: &Path) {
    let status = Command::new(env!("CARGO_BIN_EXE_cssm"))
        .args([
            "experiments",
            "--quick",
            "--data",
            "../shared/data",
            "--out",
        ])
        .arg(out)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .expect("run cssm experiments");
    assert!(status.success(), "cssm experiments --quick failed");
}

/// Every `figures/...` target of a Markdown link or image in the document.
fn linked_figures(doc: &str) -> BTreeSet<String> {
    doc.split("](")
        .skip(1)
        .filter_map(|rest| rest.split(')').next())
        .filter(|t| t.starts_with("figures/"))
        .map(str::to_string)
        .collect()
}

#[test]
fn experiments_quick_mode_writes_every_section() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    run_quick(a.path());
    run_quick(b.path());

    let doc = std::fs::read_to_string(a.path().join("RESULTS.md")).unwrap();
    for heading in [
        "## 1. Igea",
        "## 2. Spot",
        "## 3. Mesh angles",
        "## 4. Morphing",
        "## 5. Hole recovery",
        "## 6. Mixed patterns",
        "## 7. Noise",
        "## 8. Beyond the paper",
        "## 9. Large clouds",
        "## 10. Shapes with limbs",
        "## Differences from the paper",
    ] {
        assert!(doc.contains(heading), "RESULTS.md lacks {heading}");
    }
    assert!(doc.contains("Quick mode"), "quick mode must say so");
    for bad in ["NaN", "inf%", "-inf"] {
        assert!(!doc.contains(bad), "RESULTS.md shows {bad}");
    }

    let figures = linked_figures(&doc);
    assert!(figures.len() >= 30, "only {} figures linked", figures.len());
    for f in &figures {
        let path = a.path().join(f);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{f}: {e}"));
        if f.ends_with(".svg") {
            let text = String::from_utf8(bytes.clone()).expect("SVG is UTF-8");
            roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{f}: bad XML: {e}"));
            assert!(text.contains("<svg"), "{f} is not an SVG");
        } else if f.ends_with(".png") {
            let decoder = png::Decoder::new(std::io::Cursor::new(&bytes));
            let reader = decoder
                .read_info()
                .unwrap_or_else(|e| panic!("{f}: bad PNG: {e}"));
            let info = reader.info();
            assert!(info.width >= 100 && info.height >= 100, "{f} is tiny");
        } else if f.ends_with(".glb") {
            cssm::gltf_validator::assert_valid(&path);
        } else {
            panic!("unexpected figure type {f}");
        }
        let again = std::fs::read(b.path().join(f)).unwrap();
        assert!(again == bytes, "{f} differs between two runs");
    }
    // Every figure file written is linked from the document.
    let written: BTreeSet<String> = std::fs::read_dir(a.path().join("figures"))
        .unwrap()
        .map(|e| format!("figures/{}", e.unwrap().file_name().to_string_lossy()))
        .collect();
    assert_eq!(
        written, figures,
        "figures written but not linked, or linked but missing"
    );
}

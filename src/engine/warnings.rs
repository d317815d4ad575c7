//! Warnings: what the measures say a reconstruction did not capture, as stable codes a client
//! can reject a result on.
//!
//! Each [`Warning`] has a machine-readable [`Code`], a human message, the measured `value` and
//! the `threshold` it exceeded (a warning is raised exactly when `value > threshold`). The
//! codes, in the order they are listed:
//!
//! | code | value | threshold |
//! | --- | --- | --- |
//! | `genus` | the cloud's estimated genus ([`crate::engine::cloud::topology`]) | 0 |
//! | `web` | [`far_area_share`](crate::engine::measure::SurfaceToCloud::far_area_share): the share of the mesh area far from every input point | [`WEB_AREA_SHARE`] |
//! | `not_closed` | edges not shared by exactly two triangles | 0 |
//! | `self_intersections` | intersecting triangle pairs | 0 |
//! | `folded_edges` | folded edges (adjacent normals with dot < −0.5) | 0 |
//!
//! The detection reads finished measures only; it computes nothing itself.

use serde::Serialize;

use crate::engine::cloud::topology::CloudTopology;
use crate::engine::measure::{Fit, Topology};

/// A `web` warning is raised when more than this share of the mesh's area lies farther than
/// [`far_distance`](crate::engine::measure::SurfaceToCloud::far_distance) from every input point.
pub const WEB_AREA_SHARE: f64 = 0.01;

/// The stable codes (serialized in snake case).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Code {
    Genus,
    Web,
    NotClosed,
    SelfIntersections,
    FoldedEdges,
}

impl Code {
    /// The code as it is serialized.
    pub fn as_str(self) -> &'static str {
        match self {
            Code::Genus => "genus",
            Code::Web => "web",
            Code::NotClosed => "not_closed",
            Code::SelfIntersections => "self_intersections",
            Code::FoldedEdges => "folded_edges",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Warning {
    pub code: Code,
    pub message: String,
    /// What was measured.
    pub value: f64,
    /// The warning is raised when `value > threshold`.
    pub threshold: f64,
}

/// The warnings for a reconstruction's fit and topology and its cloud's estimated topology.
pub fn detect(fit: &Fit, topology: &Topology, cloud: &CloudTopology) -> Vec<Warning> {
    let mut out = Vec::new();
    let mut raise = |code, value: f64, threshold: f64, message: String| {
        if value > threshold {
            out.push(Warning {
                code,
                message,
                value,
                threshold,
            });
        }
    };
    if let Some(g) = cloud.genus {
        raise(
            Code::Genus,
            g as f64,
            0.0,
            format!(
                "the cloud looks like genus {g}: a sphere cannot be mapped onto it without a web"
            ),
        );
    }
    let s = &fit.surface_to_cloud;
    raise(
        Code::Web,
        s.far_area_share,
        WEB_AREA_SHARE,
        format!(
            "{:.1}% of the mesh area is more than {:.2}% of the diagonal from the data",
            100.0 * s.far_area_share,
            100.0 * s.far_distance_rel
        ),
    );
    raise(
        Code::NotClosed,
        topology.boundary_edges as f64,
        0.0,
        format!(
            "the mesh is not closed: {} edges are not shared by exactly two triangles",
            topology.boundary_edges
        ),
    );
    raise(
        Code::SelfIntersections,
        topology.self_intersecting_pairs as f64,
        0.0,
        format!(
            "the mesh intersects itself: {} pairs of triangles cross",
            topology.self_intersecting_pairs
        ),
    );
    raise(
        Code::FoldedEdges,
        topology.folded_edges as f64,
        0.0,
        format!(
            "the mesh folds over at {} edges (their triangles face opposite ways)",
            topology.folded_edges
        ),
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::cloud::topology as cloud_topology;
    use crate::engine::dome::Dome;
    use crate::engine::measure::{fit, topology};
    use glam::DVec3;

    fn codes(w: &[Warning]) -> Vec<Code> {
        w.iter().map(|w| w.code).collect()
    }

    #[test]
    fn a_sphere_on_a_sphere_cloud_has_no_warnings() {
        let mesh = Dome::new(6);
        let cloud = Dome::new(40).positions;
        let w = detect(
            &fit(&cloud, &mesh.positions, &mesh.triangles),
            &topology(&mesh.positions, &mesh.triangles),
            &cloud_topology::estimate(&cloud),
        );
        assert!(w.is_empty(), "{w:?}");
    }

    #[test]
    fn each_defect_raises_its_code_with_value_and_threshold() {
        let mesh = Dome::new(6);
        // Data on the upper half only: the lower half of the mesh is a web.
        let cloud: Vec<DVec3> = Dome::new(40)
            .positions
            .into_iter()
            .filter(|p| p.z > 0.0)
            .collect();
        let t = topology(&mesh.positions, &mesh.triangles);
        let w = detect(
            &fit(&cloud, &mesh.positions, &mesh.triangles),
            &t,
            &cloud_topology::estimate(&cloud),
        );
        assert_eq!(codes(&w), [Code::Web], "{w:?}");
        assert!(w[0].value > 0.4 && w[0].value < 0.5, "{w:?}");
        assert_eq!(w[0].threshold, WEB_AREA_SHARE);
        assert!(w[0].message.contains("% of the mesh area"));
        let json = serde_json::to_value(&w[0]).unwrap();
        assert_eq!(json["code"], "web");
        for c in [
            Code::Genus,
            Code::Web,
            Code::NotClosed,
            Code::SelfIntersections,
            Code::FoldedEdges,
        ] {
            assert_eq!(serde_json::to_value(c).unwrap(), c.as_str());
        }

        // A vertex pulled through the sphere, another dragged past its neighbour (its fan
        // flips over), and an open mesh.
        let full = Dome::new(40).positions;
        let small = Dome::new(3);
        let mut pos = small.positions.clone();
        pos[20] = -pos[20] * 1.5;
        let (c, j) = (30, small.ring[30][0] as usize);
        pos[c] = pos[c] + (pos[j] - pos[c]) * 2.5;
        let mut tris = small.triangles.clone();
        tris.remove(100);
        let t = topology(&pos, &tris);
        let w = detect(
            &fit(&full, &pos, &tris),
            &t,
            &cloud_topology::estimate(&full),
        );
        let c = codes(&w);
        assert!(c.contains(&Code::NotClosed), "{w:?}");
        assert!(c.contains(&Code::SelfIntersections), "{w:?}");
        assert!(c.contains(&Code::FoldedEdges), "{w:?}");
        let open = w.iter().find(|w| w.code == Code::NotClosed).unwrap();
        assert_eq!(open.value, 3.0, "one triangle removed opens three edges");
        let json = serde_json::to_value(&w).unwrap();
        assert!(json
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w["code"] == "self_intersections"));

        // A genus-1 cloud.
        let torus = cloud_topology::tests::torus_cloud(20_000, 2.0, 0.7, 1);
        let g = cloud_topology::estimate(&torus);
        let w = detect(
            &fit(&full, &mesh.positions, &mesh.triangles),
            &topology(&mesh.positions, &mesh.triangles),
            &g,
        );
        assert_eq!(codes(&w), [Code::Genus], "{w:?}");
        assert_eq!((w[0].value, w[0].threshold), (1.0, 0.0));
        assert!(w[0].message.starts_with("the cloud looks like genus 1"));
    }
}

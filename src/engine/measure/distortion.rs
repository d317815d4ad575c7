//! The map's distortion (SPEC §5.2): each triangle's quasi-conformal distortion `s1/s2` and
//! log area ratio against its sphere triangle, and the mesh's angles.

use glam::DVec3;
use serde::Serialize;

use super::Summary;
use crate::engine::geom::triangle::triangle_angles;

/// Coordinates of a triangle in its own plane: `[[|e1|, e2·u], [0, e2·v]]` as columns
/// `(e1, e2)`, with `u = e1/|e1|`, `v = n × u`.
fn planar_frame(a: DVec3, b: DVec3, c: DVec3) -> Option<[[f64; 2]; 2]> {
    let (e1, e2) = (b - a, c - a);
    let l1 = e1.length();
    let n = e1.cross(e2);
    if !(l1 > 0.0) || !(n.length() > 0.0) {
        return None;
    }
    let u = e1 / l1;
    let v = n.normalize().cross(u);
    Some([[l1, 0.0], [e2.dot(u), e2.dot(v)]])
}

/// Singular values `(s1 ≥ s2)` of the linear map taking triangle `src` onto triangle `dst`
/// (each in its own plane), or `None` for a degenerate triangle.
pub fn triangle_singular_values(src: [DVec3; 3], dst: [DVec3; 3]) -> Option<(f64, f64)> {
    let s = planar_frame(src[0], src[1], src[2])?;
    let d = planar_frame(dst[0], dst[1], dst[2])?;
    // Columns: s = [s_e1, s_e2], J s_e = d_e  ⇒  J = D S⁻¹.
    let (sa, sb, sc, sd) = (s[0][0], s[1][0], s[0][1], s[1][1]); // S = [[sa, sb], [sc, sd]]
    let det_s = sa * sd - sb * sc;
    let inv = [[sd / det_s, -sb / det_s], [-sc / det_s, sa / det_s]];
    let (da, db, dc, dd) = (d[0][0], d[1][0], d[0][1], d[1][1]);
    let j00 = da * inv[0][0] + db * inv[1][0];
    let j01 = da * inv[0][1] + db * inv[1][1];
    let j10 = dc * inv[0][0] + dd * inv[1][0];
    let j11 = dc * inv[0][1] + dd * inv[1][1];
    let frob = j00 * j00 + j01 * j01 + j10 * j10 + j11 * j11;
    let det = (j00 * j11 - j01 * j10).abs();
    let disc = (frob * frob - 4.0 * det * det).max(0.0).sqrt();
    let s1 = ((frob + disc) / 2.0).sqrt();
    let s2 = det / s1;
    (s1.is_finite() && s2 > 0.0).then_some((s1, s2))
}

/// Ceiling for the distortion of degenerate triangles, so that reports stay finite JSON.
pub const DEGENERATE_QC: f64 = 1e9;

#[derive(Debug, Clone, Serialize)]
pub struct Distortion {
    /// `s1/s2` per triangle (1 = conformal).
    pub quasi_conformal: Summary,
    /// `ln((A_mesh/ΣA_mesh) / (A_net/ΣA_net))` per triangle: area distortion relative to the
    /// mean, independent of the mesh's scale.
    pub log_area_ratio: Summary,
    pub degenerate_triangles: usize,
    /// Mean `s1/s2` of the triangles around each vertex.
    #[serde(skip)]
    pub per_vertex_qc: Vec<f64>,
}

/// Distortion of the map from the network triangles (`sphere`) to the mesh (`positions`).
pub fn distortion(sphere: &[DVec3], positions: &[DVec3], triangles: &[[u32; 3]]) -> Distortion {
    let area = |p: &[DVec3], t: &[u32; 3]| {
        let [a, b, c] = t.map(|i| p[i as usize]);
        0.5 * (b - a).cross(c - a).length()
    };
    let total_mesh: f64 = triangles.iter().map(|t| area(positions, t)).sum();
    let total_net: f64 = triangles.iter().map(|t| area(sphere, t)).sum();
    let mut qc = Vec::with_capacity(triangles.len());
    let mut lar = Vec::with_capacity(triangles.len());
    let mut degenerate = 0;
    for t in triangles {
        let src = t.map(|i| sphere[i as usize]);
        let dst = t.map(|i| positions[i as usize]);
        match triangle_singular_values(src, dst) {
            Some((s1, s2)) => qc.push((s1 / s2).min(DEGENERATE_QC)),
            None => {
                degenerate += 1;
                qc.push(DEGENERATE_QC);
            }
        }
        let ratio = (area(positions, t) / total_mesh) / (area(sphere, t) / total_net);
        if ratio > 0.0 && ratio.is_finite() {
            lar.push(ratio.ln());
        }
    }
    let mut sum = vec![0.0; positions.len()];
    let mut count = vec![0u32; positions.len()];
    for (t, &q) in triangles.iter().zip(&qc) {
        for &i in t {
            sum[i as usize] += q;
            count[i as usize] += 1;
        }
    }
    let per_vertex_qc = sum
        .iter()
        .zip(&count)
        .map(|(s, &c)| if c > 0 { s / c as f64 } else { 1.0 })
        .collect();
    Distortion {
        quasi_conformal: Summary::of(&qc),
        log_area_ratio: Summary::of(&lar),
        degenerate_triangles: degenerate,
        per_vertex_qc,
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Angles {
    /// Counts of mesh angles in 5° bins: `[0, 5)`, `[5, 10)`, … `[175, 180]`.
    pub histogram_5deg: Vec<u64>,
    pub below_30_share: f64,
    pub min_deg: f64,
    pub mean_abs_dev_from_60_deg: f64,
    /// `|θ_mesh − θ_network|` per corner, degrees.
    pub angle_distortion_deg: Summary,
    pub units: &'static str,
}

pub fn angles(sphere: &[DVec3], positions: &[DVec3], triangles: &[[u32; 3]]) -> Angles {
    let mut hist = vec![0u64; 36];
    let (mut below, mut min, mut dev, mut n) = (0usize, f64::INFINITY, 0.0, 0usize);
    let mut distortion = Vec::with_capacity(triangles.len() * 3);
    for t in triangles {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        let [na, nb, nc] = t.map(|i| sphere[i as usize]);
        let mesh = triangle_angles(a, b, c).map(f64::to_degrees);
        let net = triangle_angles(na, nb, nc).map(f64::to_degrees);
        for k in 0..3 {
            let th = mesh[k];
            hist[((th / 5.0) as usize).min(35)] += 1;
            below += (th < 30.0) as usize;
            min = min.min(th);
            dev += (th - 60.0).abs();
            distortion.push((th - net[k]).abs());
            n += 1;
        }
    }
    Angles {
        histogram_5deg: hist,
        below_30_share: below as f64 / n.max(1) as f64,
        min_deg: if min.is_finite() { min } else { 0.0 },
        mean_abs_dev_from_60_deg: dev / n.max(1) as f64,
        angle_distortion_deg: Summary::of(&distortion),
        units: "degrees",
    }
}

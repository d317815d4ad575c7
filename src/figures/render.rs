//! A small orthographic rasterizer: triangle mesh → shaded PNG, plus the heat-map colours and
//! their legend.
//!
//! Camera: at yaw 0, pitch 0 it looks down −z with +x to the right and +y up (right-handed, not
//! mirrored). Yaw turns the camera about +y (yaw 90 looks down −x), positive pitch raises it
//! (pitch 90 looks down −y, with −z up on the screen). The head light shines along the view.
//!
//! What a caller may rely on:
//! - the nearest surface wins (z-buffer on the view-space depth);
//! - the mesh's projected bounding box is centred and fills the image up to a margin of
//!   [`MARGIN`] of the smaller side on each side, aspect kept;
//! - triangles that cannot be drawn (an index out of range, a non-finite vertex, zero area)
//!   are skipped and take no part in the fit; an empty mesh gives a plain background;
//! - the same input gives the same bytes (the PNG is plain RGB 8-bit with an sRGB chunk).

use glam::DVec3;

use super::chart::{esc, fmt_short, P};
use crate::io::write::heat_color;

/// Orthographic camera direction, in degrees (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    pub yaw_deg: f64,
    pub pitch_deg: f64,
}

/// How to draw one image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Image size in pixels, clamped to 1..=8192.
    pub width: u32,
    pub height: u32,
    pub view: View,
    /// Draw triangle edges (thin, darker) over the shading; meant for meshes whose edges are
    /// several pixels long (a dense mesh turns dark).
    pub wireframe: bool,
    pub background: [u8; 3],
}

/// Empty border on each side, as a share of the image's smaller side.
pub const MARGIN: f64 = 0.05;
/// Surface colour when no per-vertex colours are given.
pub const GREY: [u8; 3] = [205, 205, 205];
/// What [`colormap`] gives a NaN value.
pub const NO_DATA: [u8; 3] = [128, 128, 128];
const AMBIENT: f64 = 0.3;
const DIFFUSE: f64 = 0.7;
/// Back faces are drawn this much darker, so the inside of an open mesh reads as inside.
const BACK: f64 = 0.55;
/// Supersampling factor per axis (2 → 4 samples per pixel).
const SS: usize = 2;
/// Wireframe: half-width of an edge line in samples, and the darkest factor on it.
const EDGE_HALF_WIDTH: f64 = 1.0;
const EDGE_DARK: f64 = 0.35;
const MAX_SIDE: u32 = 8192;

/// Per-vertex colours (sRGB) from scalar values: the project's heat ramp
/// ([`heat_color`], as in the `.glb` files' `COLOR_0`), `lo` blue to `hi` red, clamped; NaN
/// gives [`NO_DATA`]; an empty or inverted range maps everything to the `lo` end.
pub fn colormap(values: &[f64], lo: f64, hi: f64) -> Vec<[u8; 3]> {
    values
        .iter()
        .map(|&v| {
            if v.is_nan() {
                return NO_DATA;
            }
            let t = if hi > lo { (v - lo) / (hi - lo) } else { 0.0 };
            heat_color(t).map(|c| linear_to_srgb8(c as f64))
        })
        .collect()
}

fn linear_to_srgb8(c: f64) -> u8 {
    let s = if c <= 0.0031308 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (255.0 * s).round().clamp(0.0, 255.0) as u8
}

/// Renders a triangle mesh (positions in any units) orthographically with a z-buffer,
/// Gouraud-interpolated Lambert shading from a head light plus ambient, per-vertex colours
/// interpolated (`None`, or a vertex past the end of `colors`, = [`GREY`]), back faces drawn
/// darker, optional wireframe, 2 × 2 supersampling; returns the PNG file bytes.
pub fn render_png(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    colors: Option<&[[u8; 3]]>,
    opts: &RenderOptions,
) -> Vec<u8> {
    let (w, h) = (
        opts.width.clamp(1, MAX_SIDE),
        opts.height.clamp(1, MAX_SIDE),
    );
    let mesh = Projected::new(positions, triangles, opts.view);
    let scale = mesh.fit_scale(w, h);
    let rgb = mesh.draw(colors, w, h, scale, opts.wireframe, opts.background);
    encode_png(w, h, &rgb)
}

/// Several views side by side, each a `tile` × `tile` square on white, all at one scale (the
/// largest at which every view fits its tile), so sizes compare across views.
pub fn render_views_png(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    colors: Option<&[[u8; 3]]>,
    views: &[View],
    tile: u32,
    wireframe: bool,
) -> Vec<u8> {
    let n = views.len().max(1) as u32;
    let tile = tile.clamp(1, (4 * MAX_SIDE / n).clamp(1, MAX_SIDE));
    let meshes: Vec<Projected> = views
        .iter()
        .map(|&v| Projected::new(positions, triangles, v))
        .collect();
    let scale = meshes
        .iter()
        .map(|m| m.fit_scale(tile, tile))
        .fold(f64::INFINITY, f64::min);
    let (w, t) = ((tile * n) as usize, tile as usize);
    let mut rgb = vec![255u8; w * t * 3];
    for (k, m) in meshes.iter().enumerate() {
        let tile_rgb = m.draw(colors, tile, tile, scale, wireframe, [255, 255, 255]);
        for row in 0..t {
            let dst = (row * w + k * t) * 3;
            rgb[dst..dst + t * 3].copy_from_slice(&tile_rgb[row * t * 3..(row + 1) * t * 3]);
        }
    }
    encode_png(tile * n, tile, &rgb)
}

/// A horizontal colour bar (legend) for [`colormap`] as a small SVG (320 × 56), with lo, middle
/// and hi labels and a caption, for placing under a heat-map rendering in Markdown.
pub fn colorbar_svg(caption: &str, lo: f64, hi: f64) -> String {
    let ts: Vec<f64> = (0..=10).map(|k| k as f64 / 10.0).collect();
    let mut stops = String::new();
    for (t, c) in ts.iter().zip(colormap(&ts, 0.0, 1.0)) {
        stops.push_str(&format!(
            r##"<stop offset="{}" stop-color="#{:02x}{:02x}{:02x}"/>"##,
            P(*t),
            c[0],
            c[1],
            c[2]
        ));
    }
    let label = |x: f64, anchor: &str, v: f64| {
        format!(
            r#"<text x="{x}" y="36" text-anchor="{anchor}">{}</text>"#,
            esc(&fmt_short(v))
        )
    };
    format!(
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="320" height="56" viewBox="0 0 320 56" font-family="Helvetica, Arial, sans-serif" font-size="11" fill="#222">
<rect width="100%" height="100%" fill="white"/>
<defs><linearGradient id="ramp" x1="0" x2="1" y1="0" y2="0">{stops}</linearGradient></defs>
<rect x="10" y="6" width="300" height="16" fill="url(#ramp)" stroke="#888"/>
{}{}{}
<text x="160" y="51" text-anchor="middle" font-size="12">{}</text>
</svg>
"##,
        label(10.0, "start", lo),
        label(160.0, "middle", 0.5 * (lo + hi)),
        label(310.0, "end", hi),
        esc(caption)
    )
}

/// A mesh in view space: `(right, up, toward the camera)` per vertex, `None` where not finite,
/// and the drawable triangles.
struct Projected {
    view: Vec<Option<DVec3>>,
    triangles: Vec<[usize; 3]>,
    /// Per-vertex |n · view direction| from area-weighted normals (Gouraud shading).
    facing: Vec<f64>,
    /// Bounding box of the drawable triangles' vertices in (right, up).
    min: (f64, f64),
    max: (f64, f64),
}

impl Projected {
    fn new(positions: &[[f64; 3]], triangles: &[[u32; 3]], v: View) -> Projected {
        let (yaw, pitch) = (v.yaw_deg.to_radians(), v.pitch_deg.to_radians());
        let toward = DVec3::new(
            yaw.sin() * pitch.cos(),
            pitch.sin(),
            yaw.cos() * pitch.cos(),
        );
        let right = DVec3::new(yaw.cos(), 0.0, -yaw.sin());
        let up = toward.cross(right);
        let view: Vec<Option<DVec3>> = positions
            .iter()
            .map(|&p| {
                let p = DVec3::from(p);
                let q = DVec3::new(p.dot(right), p.dot(up), p.dot(toward));
                q.is_finite().then_some(q)
            })
            .collect();
        let mut normals = vec![DVec3::ZERO; view.len()];
        let mut kept = Vec::new();
        let (mut min, mut max) = (
            (f64::INFINITY, f64::INFINITY),
            (f64::NEG_INFINITY, f64::NEG_INFINITY),
        );
        for t in triangles {
            let idx = t.map(|i| i as usize);
            let vertex = |k: usize| view.get(idx[k]).copied().flatten();
            let (Some(a), Some(b), Some(c)) = (vertex(0), vertex(1), vertex(2)) else {
                continue;
            };
            let n = (b - a).cross(c - a);
            if !(n.length_squared() > 0.0) || !n.is_finite() {
                continue;
            }
            for (&i, p) in idx.iter().zip([a, b, c]) {
                normals[i] += n;
                (min, max) = (
                    (min.0.min(p.x), min.1.min(p.y)),
                    (max.0.max(p.x), max.1.max(p.y)),
                );
            }
            kept.push(idx);
        }
        let facing = normals
            .iter()
            .map(|n| n.normalize_or_zero().z.abs())
            .collect();
        Projected {
            view,
            triangles: kept,
            facing,
            min,
            max,
        }
    }

    /// Samples per view unit so that the bounding box fits `w × h` pixels inside the margin.
    fn fit_scale(&self, w: u32, h: u32) -> f64 {
        let (ws, hs) = ((w as usize * SS) as f64, (h as usize * SS) as f64);
        let m = 2.0 * MARGIN * ws.min(hs);
        let (bw, bh) = (self.max.0 - self.min.0, self.max.1 - self.min.1);
        let s = ((ws - m) / bw).min((hs - m) / bh);
        if s.is_finite() && s > 0.0 {
            s
        } else {
            1.0
        }
    }

    /// Rasterizes at `SS ×` the size and averages down; returns RGB rows, top row first.
    fn draw(
        &self,
        colors: Option<&[[u8; 3]]>,
        w: u32,
        h: u32,
        scale: f64,
        wireframe: bool,
        bg: [u8; 3],
    ) -> Vec<u8> {
        let (ws, hs) = (w as usize * SS, h as usize * SS);
        let mut rgb = vec![bg.map(f64::from); ws * hs];
        let mut depth = vec![f64::NEG_INFINITY; ws * hs];
        let centre = (
            0.5 * (self.min.0 + self.max.0),
            0.5 * (self.min.1 + self.max.1),
        );
        let to_screen = |q: DVec3| {
            DVec3::new(
                ws as f64 / 2.0 + (q.x - centre.0) * scale,
                hs as f64 / 2.0 - (q.y - centre.1) * scale,
                q.z,
            )
        };
        let colour = |i: usize| {
            colors
                .and_then(|c| c.get(i))
                .copied()
                .unwrap_or(GREY)
                .map(f64::from)
        };
        for &[ia, ib, ic] in &self.triangles {
            let [a, b, c] = [ia, ib, ic].map(|i| to_screen(self.view[i].unwrap_or_default()));
            // Signed area with y down: negative means counter-clockwise in view space, a front face.
            let area = edge(a, b, c);
            if !(area.abs() > 1e-12) {
                continue;
            }
            let shade = if area < 0.0 { 1.0 } else { BACK };
            let lit = [ia, ib, ic].map(|i| shade * (AMBIENT + DIFFUSE * self.facing[i]));
            let cols = [ia, ib, ic].map(colour);
            let heights = [(b - c), (c - a), (a - b)].map(|e| area.abs() / e.truncate().length());
            let x0 = a.x.min(b.x).min(c.x).floor().max(0.0) as usize;
            let y0 = a.y.min(b.y).min(c.y).floor().max(0.0) as usize;
            let x1 = (a.x.max(b.x).max(c.x).ceil().max(0.0) as usize).min(ws);
            let y1 = (a.y.max(b.y).max(c.y).ceil().max(0.0) as usize).min(hs);
            for py in y0..y1 {
                for px in x0..x1 {
                    let p = DVec3::new(px as f64 + 0.5, py as f64 + 0.5, 0.0);
                    let l = [
                        edge(b, c, p) / area,
                        edge(c, a, p) / area,
                        edge(a, b, p) / area,
                    ];
                    if l.iter().any(|&x| x < -1e-9) {
                        continue;
                    }
                    let z = l[0] * a.z + l[1] * b.z + l[2] * c.z;
                    let k = py * ws + px;
                    if !(z > depth[k]) {
                        continue;
                    }
                    depth[k] = z;
                    let mut f = l[0] * lit[0] + l[1] * lit[1] + l[2] * lit[2];
                    if wireframe {
                        let d = (0..3)
                            .map(|e| l[e] * heights[e])
                            .fold(f64::INFINITY, f64::min);
                        f *= EDGE_DARK + (1.0 - EDGE_DARK) * (d / EDGE_HALF_WIDTH).min(1.0);
                    }
                    rgb[k] = [0, 1, 2].map(|ch| {
                        f * (l[0] * cols[0][ch] + l[1] * cols[1][ch] + l[2] * cols[2][ch])
                    });
                }
            }
        }
        // Box filter down to the output size.
        let (w, h) = (w as usize, h as usize);
        let mut out = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                let mut sum = [0.0; 3];
                for s in 0..SS * SS {
                    let sample = rgb[(y * SS + s / SS) * ws + x * SS + s % SS];
                    (0..3).for_each(|ch| sum[ch] += sample[ch]);
                }
                let mean = sum.map(|v| (v / (SS * SS) as f64).round().clamp(0.0, 255.0) as u8);
                out.extend_from_slice(&mean);
            }
        }
        out
    }
}

/// Twice the signed area of (a, b, p) in the screen plane.
fn edge(a: DVec3, b: DVec3, p: DVec3) -> f64 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

fn encode_png(w: u32, h: u32, rgb: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
    // Writing to a Vec cannot fail, and the size and data length are right by construction.
    let mut writer = enc.write_header().expect("PNG header into a Vec");
    writer.write_image_data(rgb).expect("PNG data into a Vec");
    writer.finish().expect("PNG end into a Vec");
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::dome::Dome;

    const FRONT: View = View {
        yaw_deg: 0.0,
        pitch_deg: 0.0,
    };

    fn opts(width: u32, height: u32, view: View, background: [u8; 3]) -> RenderOptions {
        RenderOptions {
            width,
            height,
            view,
            wireframe: false,
            background,
        }
    }

    /// (width, height, RGB pixels) of a PNG.
    fn decode(bytes: &[u8]) -> (u32, u32, Vec<[u8; 3]>) {
        let mut r = png::Decoder::new(std::io::Cursor::new(bytes))
            .read_info()
            .expect("PNG header");
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).expect("PNG data");
        assert_eq!(
            (info.color_type, info.bit_depth),
            (png::ColorType::Rgb, png::BitDepth::Eight)
        );
        let px = buf[..info.buffer_size()]
            .chunks(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        (info.width, info.height, px)
    }

    fn sphere() -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
        let d = Dome::new(16);
        (
            d.positions.iter().map(|p| p.to_array()).collect(),
            d.triangles,
        )
    }

    #[test]
    fn unit_sphere_covers_pi_r_squared_and_keeps_its_aspect() {
        let (p, t) = sphere();
        let (w, h, px) = decode(&render_png(
            &p,
            &t,
            None,
            &opts(
                300,
                200,
                View {
                    yaw_deg: 30.0,
                    pitch_deg: 20.0,
                },
                [0, 0, 0],
            ),
        ));
        assert_eq!((w, h), (300, 200));
        let covered: Vec<usize> = (0..px.len()).filter(|&i| px[i] != [0, 0, 0]).collect();
        let r = (0.5 - MARGIN) * 200.0;
        let share = covered.len() as f64 / (w * h) as f64;
        let want = std::f64::consts::PI * r * r / (w * h) as f64;
        assert!(
            (share / want - 1.0).abs() < 0.03,
            "share {share:.4}, want {want:.4}"
        );
        let cols = covered
            .iter()
            .map(|i| i % 300)
            .fold((usize::MAX, 0), |(a, b), x| (a.min(x), b.max(x)));
        let rows = covered
            .iter()
            .map(|i| i / 300)
            .fold((usize::MAX, 0), |(a, b), y| (a.min(y), b.max(y)));
        assert!(
            (cols.1 - cols.0).abs_diff(rows.1 - rows.0) <= 2,
            "cols {cols:?} rows {rows:?}"
        );
        assert!(
            (rows.0 as f64 - 200.0 * MARGIN).abs() <= 1.0,
            "top margin {rows:?}"
        );
    }

    #[test]
    fn nearest_triangle_wins_whatever_the_drawing_order() {
        // Red at z = 0.5 (nearer at yaw 0), blue at z = 0; both counter-clockwise seen from +z.
        let p = [
            [-1.0, -1.0, 0.5],
            [1.0, -1.0, 0.5],
            [0.0, 1.0, 0.5],
            [-0.5, -1.0, 0.0],
            [1.5, -1.0, 0.0],
            [0.5, 1.0, 0.0],
        ];
        let c = [
            [255, 0, 0],
            [255, 0, 0],
            [255, 0, 0],
            [0, 0, 255],
            [0, 0, 255],
            [0, 0, 255],
        ];
        for tris in [[[0, 1, 2], [3, 4, 5]], [[3, 4, 5], [0, 1, 2]]] {
            for (view, want) in [
                (FRONT, [255, 0, 0]),
                (
                    View {
                        yaw_deg: 180.0,
                        pitch_deg: 0.0,
                    },
                    [0, 0, 255],
                ),
            ] {
                let (w, h, px) = decode(&render_png(
                    &p,
                    &tris,
                    Some(&c),
                    &opts(64, 64, view, [255, 255, 255]),
                ));
                let centre = px[(h / 2 * w + w / 2) as usize];
                let want = if view == FRONT {
                    want
                } else {
                    want.map(|v: u8| (v as f64 * BACK).round() as u8)
                };
                assert!(
                    centre.iter().zip(want).all(|(&a, b)| a.abs_diff(b) <= 1),
                    "{view:?} {tris:?}: {centre:?}"
                );
            }
        }
    }

    #[test]
    fn image_is_not_mirrored_and_yaw_180_mirrors_it() {
        // Right angle at the bottom right: the top-right corner is covered, the top-left is not.
        let p = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]];
        let t = [[0, 1, 2]];
        let bg = [255, 255, 255];
        let (_, _, front) = decode(&render_png(&p, &t, None, &opts(40, 40, FRONT, bg)));
        let (_, _, back) = decode(&render_png(
            &p,
            &t,
            None,
            &opts(
                40,
                40,
                View {
                    yaw_deg: 180.0,
                    pitch_deg: 0.0,
                },
                bg,
            ),
        ));
        let at = |img: &[[u8; 3]], x: usize, y: usize| img[y * 40 + x] != bg;
        assert!(
            at(&front, 35, 6) && !at(&front, 4, 6) && at(&front, 34, 34),
            "+x right, +y up"
        );
        let mismatched = (0..40 * 40)
            .filter(|&i| at(&front, i % 40, i / 40) != at(&back, 39 - i % 40, i / 40))
            .count();
        assert!(
            mismatched <= 40,
            "{mismatched} pixels differ from the mirror image"
        );
        assert!(at(&back, 4, 6) && !at(&back, 35, 6));
        // Pitch 90 looks down −y from above, with −z up: the same triangle laid in the x-z plane
        // (facing +y) with its third corner at +z shows that corner at the bottom right.
        let p = [[0.0, 0.0, 0.0], [1.0, 0.0, 1.0], [1.0, 0.0, 0.0]];
        let top = View {
            yaw_deg: 0.0,
            pitch_deg: 90.0,
        };
        let (_, _, above) = decode(&render_png(&p, &t, None, &opts(40, 40, top, bg)));
        assert!(at(&above, 35, 6) && at(&above, 35, 34) && !at(&above, 4, 34));
        assert_eq!(
            above[30 * 40 + 35],
            GREY,
            "seen from above, the top (+y) face is in front"
        );
    }

    #[test]
    fn colormap_ends_are_the_heat_ramps_ends() {
        let srgb = |t: f64| heat_color(t).map(|c| linear_to_srgb8(c as f64));
        let c = colormap(&[2.0, 4.0, -1.0, 9.0, f64::NAN, 3.0], 2.0, 4.0);
        assert_eq!(
            &c[..5],
            &[srgb(0.0), srgb(1.0), srgb(0.0), srgb(1.0), NO_DATA]
        );
        assert!(c[0][2] > c[0][0] && c[1][0] > c[1][2], "blue to red: {c:?}");
        assert_ne!(c[5], c[0]);
        let bar = colorbar_svg("quasi-conformal <s1/s2>", 1.0, 2.0);
        let doc = roxmltree::Document::parse(&bar).unwrap();
        let texts: Vec<_> = doc
            .descendants()
            .filter_map(|n| n.has_tag_name("text").then(|| n.text()).flatten())
            .collect();
        assert_eq!(texts, ["1", "1.5", "2", "quasi-conformal <s1/s2>"]);
        assert_eq!(
            doc.descendants().filter(|n| n.has_tag_name("stop")).count(),
            11
        );
    }

    #[test]
    fn degenerate_input_draws_what_it_can() {
        let bg = [10, 20, 30];
        let (w, h, px) = decode(&render_png(&[], &[], None, &opts(0, 5, FRONT, bg)));
        assert_eq!((w, h), (1, 5));
        assert!(px.iter().all(|&p| p == bg));
        // One good triangle among a NaN vertex, a zero-area triangle and bad indices: it alone
        // decides the fit.
        let p = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [f64::NAN, 0.0, 0.0],
            [5.0, 5.0, 0.0],
            [9.0, 9.0, 0.0],
        ];
        let t = [[0, 1, 3], [4, 4, 5], [0, 1, 99], [0, 1, 2]];
        let (_, _, px) = decode(&render_png(
            &p,
            &t,
            Some(&[[255, 0, 0]]),
            &opts(50, 50, FRONT, bg),
        ));
        assert!(
            px[45 * 50 + 5] != bg && px[5 * 50 + 45] == bg,
            "the good triangle fills the tile"
        );
    }

    #[test]
    fn views_sit_side_by_side_and_the_same_input_gives_the_same_bytes() {
        let (p, t) = sphere();
        let heat: Vec<f64> = p.iter().map(|q| q[1]).collect();
        let c = colormap(&heat, -1.0, 1.0);
        let views = [
            FRONT,
            View {
                yaw_deg: 90.0,
                pitch_deg: 30.0,
            },
            View {
                yaw_deg: 200.0,
                pitch_deg: -40.0,
            },
        ];
        let a = render_views_png(&p, &t, Some(&c), &views, 96, true);
        assert_eq!(a, render_views_png(&p, &t, Some(&c), &views, 96, true));
        let (w, h, wire) = decode(&a);
        assert_eq!((w, h), (288, 96));
        let (_, _, plain) = decode(&render_views_png(&p, &t, Some(&c), &views, 96, false));
        let brightness = |img: &[[u8; 3]]| {
            img.iter()
                .map(|p| p.iter().map(|&v| v as u64).sum::<u64>())
                .sum::<u64>()
        };
        assert!(
            brightness(&wire) < brightness(&plain),
            "edges are drawn darker"
        );
        // Heat map: the top (y = +1) is red, the bottom blue, in the front view.
        let (top, bottom) = (plain[20 * 288 + 48], plain[76 * 288 + 48]);
        assert!(
            top[0] > top[2] && bottom[2] > bottom[0],
            "top {top:?} bottom {bottom:?}"
        );
    }
}

//! Draws every kind of figure `cssm::figures` makes, so they can be looked at: Spot (read with
//! the project's mesh reader, or a dome when the file is missing) rendered with a heat map of
//! each vertex's mean |corner angle − 60°|, its colour bar, an angle histogram, a bar chart and
//! a line chart.
//!
//! `cargo run --release --example figures_demo -- [mesh] [out-dir]`
//! (defaults: ../shared/data/spot.obj, the system temp folder's `cssm-figures-demo`).

use std::path::PathBuf;

use cssm::engine::dome::Dome;
use cssm::figures::chart::{bar_chart_svg, histogram_svg, line_chart_svg, Series};
use cssm::figures::render::{
    colorbar_svg, colormap, render_png, render_views_png, RenderOptions, View,
};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .first()
        .map_or("../shared/data/spot.obj", String::as_str);
    let out = args.get(1).map_or_else(
        || std::env::temp_dir().join("cssm-figures-demo"),
        PathBuf::from,
    );
    std::fs::create_dir_all(&out)?;

    let (name, positions, triangles): (String, Vec<[f64; 3]>, Vec<[u32; 3]>) =
        match std::fs::read(path)
            .map_err(anyhow::Error::from)
            .and_then(|b| Ok(cssm::io::read::read_mesh(&b, None)?))
        {
            Ok(m) => (
                path.to_string(),
                m.points.iter().map(|p| p.to_array()).collect(),
                m.triangles,
            ),
            Err(e) => {
                eprintln!("{path}: {e}; drawing a dome instead");
                let d = Dome::new(24);
                (
                    "dome f=24".into(),
                    d.positions.iter().map(|p| p.to_array()).collect(),
                    d.triangles,
                )
            }
        };
    let dome = Dome::new(16);
    let dome_pos: Vec<[f64; 3]> = dome.positions.iter().map(|p| p.to_array()).collect();

    let (angles, deviation) = corner_angles(&positions, &triangles);
    let heat = colormap(&deviation, 0.0, 30.0);
    let write = |file: &str, bytes: &[u8]| std::fs::write(out.join(file), bytes);
    let view = View {
        yaw_deg: 215.0,
        pitch_deg: 20.0,
    };
    let opts = RenderOptions {
        width: 640,
        height: 480,
        view,
        wireframe: true,
        background: [255; 3],
    };
    write(
        "mesh.png",
        &render_png(&positions, &triangles, Some(&heat), &opts),
    )?;
    let views = [
        View {
            yaw_deg: 180.0,
            pitch_deg: 0.0,
        },
        View {
            yaw_deg: 90.0,
            pitch_deg: 0.0,
        },
        View {
            yaw_deg: 0.0,
            pitch_deg: 90.0,
        },
        view,
    ];
    write(
        "mesh-views.png",
        &render_views_png(&positions, &triangles, Some(&heat), &views, 320, false),
    )?;
    write(
        "dome-views.png",
        &render_views_png(&dome_pos, &dome.triangles, None, &views[..2], 320, true),
    )?;
    write(
        "colorbar.svg",
        colorbar_svg("mean |corner angle − 60°| per vertex (°)", 0.0, 30.0).as_bytes(),
    )?;

    let (dome_angles, _) = corner_angles(&dome_pos, &dome.triangles);
    let series = [
        Series {
            label: &name,
            values: &angles,
        },
        Series {
            label: "dome f=16",
            values: &dome_angles,
        },
    ];
    let hist = histogram_svg(
        "Mesh angles",
        "corner angle (°)",
        &series,
        0.0,
        180.0,
        36,
        &[30.0, 60.0],
    );
    write("angles.svg", hist.as_bytes())?;

    let below = |a: &[f64], x: f64| {
        100.0 * a.iter().filter(|&&v| v < x).count() as f64 / a.len().max(1) as f64
    };
    let share = [below(&angles, 30.0), below(&dome_angles, 30.0)];
    let worst = [
        angles.iter().fold(180.0f64, |m, &v| m.min(v)),
        dome_angles.iter().fold(180.0f64, |m, &v| m.min(v)),
    ];
    let bars = [
        Series {
            label: "angles < 30° (%)",
            values: &share,
        },
        Series {
            label: "smallest angle (°)",
            values: &worst,
        },
    ];
    write(
        "bars.svg",
        bar_chart_svg("Angle quality", "value", &[&name, "dome f=16"], &bars, true).as_bytes(),
    )?;

    let x: Vec<f64> = (0..=36).map(|k| 5.0 * k as f64).collect();
    let cdf: Vec<Vec<f64>> = [&angles, &dome_angles]
        .iter()
        .map(|a| x.iter().map(|&t| below(a, t)).collect())
        .collect();
    let lines = [
        Series {
            label: &name,
            values: &cdf[0],
        },
        Series {
            label: "dome f=16",
            values: &cdf[1],
        },
    ];
    write(
        "cdf.svg",
        line_chart_svg("Angles below x", "x (°)", "share (%)", &x, &lines, false).as_bytes(),
    )?;

    println!("{}", out.display());
    Ok(())
}

/// Every triangle corner's angle in degrees, and per vertex the mean |angle − 60°| of its
/// corners.
fn corner_angles(p: &[[f64; 3]], triangles: &[[u32; 3]]) -> (Vec<f64>, Vec<f64>) {
    let v = |i: u32| glam::DVec3::from(p[i as usize]);
    let (mut angles, mut sum, mut n) = (Vec::new(), vec![0.0; p.len()], vec![0u32; p.len()]);
    for t in triangles {
        for k in 0..3 {
            let (a, b, c) = (v(t[k]), v(t[(k + 1) % 3]), v(t[(k + 2) % 3]));
            let deg = (b - a).angle_between(c - a).to_degrees();
            angles.push(deg);
            sum[t[k] as usize] += (deg - 60.0).abs();
            n[t[k] as usize] += 1;
        }
    }
    let mean = sum
        .iter()
        .zip(&n)
        .map(|(s, &k)| if k > 0 { s / k as f64 } else { f64::NAN })
        .collect();
    (angles, mean)
}

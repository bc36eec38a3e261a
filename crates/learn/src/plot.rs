//! PNG figures of the ego model (thesis Fig. 4.2, 4.4, 4.5) with `plotters`.
//!
//! Text uses the DejaVu Sans font bundled in `assets/fonts/` through plotters' `ab_glyph`
//! renderer, so no system font configuration is needed. Images are rendered into memory, encoded
//! as PNG and written atomically.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::atomic::write_atomic;
use crate::data::Episode;
use crate::error::{LearnError, Result};

static FONT_BYTES: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// The font family name the figures use.
const FONT: &str = "sans-serif";

fn register_font() {
    REGISTER.call_once(|| {
        // The bundled font is a valid TTF (checked by the plotting tests); if registration ever
        // failed, plotters would report the missing font as a drawing error.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES);
    });
}

fn plot_err(path: &Path, e: impl std::fmt::Display) -> LearnError {
    LearnError::Io {
        path: path.to_path_buf(),
        cause: std::io::Error::other(format!("plotting failed: {e}")),
    }
}

/// Renders `draw` on a `w × h` canvas and writes it as PNG to `path`.
fn render_png(
    path: &Path,
    (w, h): (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> std::result::Result<(), String>,
) -> Result<()> {
    register_font();
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        draw(&root).map_err(|e| plot_err(path, e))?;
        root.present().map_err(|e| plot_err(path, e))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| plot_err(path, "bad buffer"))?;
    let mut png = std::io::Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageFormat::Png)
        .map_err(|e| plot_err(path, e))?;
    write_atomic(path, &png.into_inner())
}

/// Range of `values` with a margin, never empty.
fn range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() || !hi.is_finite() {
        return 0.0..1.0;
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad)..(hi + pad)
}

/// Square-aspect x/y ranges containing all points.
fn xy_ranges(points: &[(f64, f64)]) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let rx = range(points.iter().map(|p| p.0));
    let ry = range(points.iter().map(|p| p.1));
    let half = ((rx.end - rx.start).max(ry.end - ry.start)) / 2.0;
    let (cx, cy) = ((rx.start + rx.end) / 2.0, (ry.start + ry.end) / 2.0);
    ((cx - half)..(cx + half), (cy - half)..(cy + half))
}

type Series<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

/// One panel with line series.
fn panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    caption: &str,
    (xlabel, ylabel): (&str, &str),
    ranges: Option<(std::ops::Range<f64>, std::ops::Range<f64>)>,
    series: &[Series<'_>],
) -> std::result::Result<(), String> {
    let (rx, ry) = ranges.unwrap_or_else(|| {
        (
            range(series.iter().flat_map(|s| s.2.iter().map(|p| p.0))),
            range(series.iter().flat_map(|s| s.2.iter().map(|p| p.1))),
        )
    });
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, 18))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(52)
        .build_cartesian_2d(rx, ry)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .light_line_style(WHITE)
        .x_desc(xlabel)
        .y_desc(ylabel)
        .label_style((FONT, 13))
        .draw()
        .map_err(|e| e.to_string())?;
    for (name, color, pts) in series {
        let color = *color;
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(*name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    if series.len() > 1 {
        chart
            .configure_series_labels()
            .label_font((FONT, 13))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

const TRUTH: RGBColor = RGBColor(31, 119, 180);
const PRED: RGBColor = RGBColor(214, 39, 40);
const GREEN: RGBColor = RGBColor(44, 160, 44);

/// Fig. 4.2: one collected episode — trajectory, heading, speed and the random actions.
pub fn plot_episode(ep: &Episode, dt: f64, title: &str, path: &Path) -> Result<()> {
    let t = |i: usize| i as f64 * dt;
    let xy: Vec<(f64, f64)> = ep.states.outer_iter().map(|s| (s[0], s[1])).collect();
    let yaw: Vec<(f64, f64)> = unwrap_angles(ep.states.column(2).iter().copied())
        .into_iter()
        .enumerate()
        .map(|(i, v)| (t(i), v.to_degrees()))
        .collect();
    let speed: Vec<(f64, f64)> = ep
        .states
        .column(3)
        .iter()
        .enumerate()
        .map(|(i, &v)| (t(i), v))
        .collect();
    let acc: Vec<(f64, f64)> = ep
        .actions
        .column(0)
        .iter()
        .enumerate()
        .map(|(i, &v)| (t(i), v))
        .collect();
    let steer: Vec<(f64, f64)> = ep
        .actions
        .column(1)
        .iter()
        .enumerate()
        .map(|(i, &v)| (t(i), v))
        .collect();
    render_png(path, (1200, 900), |root| {
        let root = root.titled(title, (FONT, 22)).map_err(|e| e.to_string())?;
        let areas = root.split_evenly((2, 2));
        panel(
            &areas[0],
            "trajectory",
            ("x (m)", "y (m)"),
            Some(xy_ranges(&xy)),
            &[("ego", TRUTH, xy.clone())],
        )?;
        panel(
            &areas[1],
            "heading",
            ("t (s)", "yaw (deg)"),
            None,
            &[("yaw", TRUTH, yaw)],
        )?;
        panel(
            &areas[2],
            "speed",
            ("t (s)", "v (m/s)"),
            None,
            &[("speed", TRUTH, speed)],
        )?;
        panel(
            &areas[3],
            "actions",
            ("t (s)", "action"),
            Some((range(acc.iter().map(|p| p.0)), -1.05..1.05)),
            &[("acc", GREEN, acc), ("steer", PRED, steer)],
        )
    })
}

/// Continuous angles from wrapped ones (for plotting headings without ±π jumps).
fn unwrap_angles(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::new();
    for v in values {
        let next = match out.last() {
            Some(&prev) => {
                let mut d = v - prev;
                while d > std::f64::consts::PI {
                    d -= std::f64::consts::TAU;
                }
                while d < -std::f64::consts::PI {
                    d += std::f64::consts::TAU;
                }
                prev + d
            }
            None => v,
        };
        out.push(next);
    }
    out
}

/// Fig. 4.4 / 4.5: an open-loop rollout of the model against the truth under the same actions —
/// trajectory, heading and speed; `title` should carry the MAE.
pub fn plot_rollout(
    truth: &[[f64; 4]],
    predicted: &[[f64; 4]],
    dt: f64,
    title: &str,
    path: &Path,
) -> Result<()> {
    let xy = |s: &[[f64; 4]]| -> Vec<(f64, f64)> { s.iter().map(|p| (p[0], p[1])).collect() };
    let series_t = |s: &[[f64; 4]], f: &dyn Fn(&[f64; 4]) -> f64| -> Vec<(f64, f64)> {
        s.iter()
            .enumerate()
            .map(|(i, p)| (i as f64 * dt, f(p)))
            .collect()
    };
    let yaw_deg = |s: &[[f64; 4]]| -> Vec<(f64, f64)> {
        unwrap_angles(s.iter().map(|p| p[2]))
            .into_iter()
            .enumerate()
            .map(|(i, v)| (i as f64 * dt, v.to_degrees()))
            .collect()
    };
    let (txy, pxy) = (xy(truth), xy(predicted));
    let all: Vec<(f64, f64)> = txy.iter().chain(&pxy).copied().collect();
    render_png(path, (1500, 520), |root| {
        let root = root.titled(title, (FONT, 20)).map_err(|e| e.to_string())?;
        let areas = root.split_evenly((1, 3));
        panel(
            &areas[0],
            "trajectory",
            ("x (m)", "y (m)"),
            Some(xy_ranges(&all)),
            &[("truth", TRUTH, txy), ("model", PRED, pxy)],
        )?;
        panel(
            &areas[1],
            "heading",
            ("t (s)", "yaw (deg)"),
            None,
            &[
                ("truth", TRUTH, yaw_deg(truth)),
                ("model", PRED, yaw_deg(predicted)),
            ],
        )?;
        panel(
            &areas[2],
            "speed",
            ("t (s)", "v (m/s)"),
            None,
            &[
                ("truth", TRUTH, series_t(truth, &|p| p[3])),
                ("model", PRED, series_t(predicted, &|p| p[3])),
            ],
        )
    })
}

/// Training curves: one panel of line series `(name, points)` against the optimiser step, with a
/// log-scaled y axis when every value is positive (losses span decades).
pub fn plot_curves(
    path: &Path,
    title: &str,
    ylabel: &str,
    series: &[(&str, Vec<(f64, f64)>)],
) -> Result<()> {
    const COLORS: [RGBColor; 4] = [TRUTH, PRED, GREEN, RGBColor(148, 103, 189)];
    let positive = series.iter().all(|s| s.1.iter().all(|p| p.1 > 0.0));
    let lines: Vec<Series<'_>> = series
        .iter()
        .zip(COLORS.iter().cycle())
        .map(|((name, pts), c)| {
            let pts = pts
                .iter()
                .map(|&(x, y)| (x, if positive { y.log10() } else { y }))
                .collect();
            (*name, *c, pts)
        })
        .collect();
    let ylabel = if positive {
        format!("log10 {ylabel}")
    } else {
        ylabel.to_string()
    };
    render_png(path, (900, 500), |root| {
        panel(root, title, ("step", &ylabel), None, &lines)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    #[test]
    fn figures_are_written_as_png() {
        let dir = std::env::temp_dir().join(format!("tarmac-plot-{}", std::process::id()));
        let n = 40;
        let ep = Episode {
            states: Array2::from_shape_fn((n, 4), |(i, j)| match j {
                0 => i as f64 * 0.4,
                1 => (i as f64 * 0.1).sin(),
                2 => 3.1 + i as f64 * 0.01,
                _ => 8.0,
            }),
            actions: Array2::from_shape_fn((n, 2), |(i, j)| {
                if j == 0 { 0.5 } else { (i as f64 * 0.2).sin() }
            }),
            controls: Array2::zeros((n, 3)),
            collided: false,
        };
        let p = dir.join("episode.png");
        plot_episode(&ep, 0.05, "episode 0", &p).unwrap();
        let truth: Vec<[f64; 4]> = (0..20).map(|i| [i as f64, 0.0, 0.0, 5.0]).collect();
        let pred: Vec<[f64; 4]> = (0..20)
            .map(|i| [i as f64, 0.01 * i as f64, 0.01, 5.1])
            .collect();
        let q = dir.join("rollout.png");
        plot_rollout(&truth, &pred, 0.05, "rollout: MAE 1.0 cm", &q).unwrap();
        for f in [p, q] {
            let bytes = std::fs::read(&f).unwrap();
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
            assert!(image::load_from_memory(&bytes).is_ok());
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unwrapping_removes_jumps() {
        let u = unwrap_angles([3.1, -3.1, -3.0].into_iter());
        assert!((u[1] - (std::f64::consts::TAU - 3.1)).abs() < 1e-12);
    }
}

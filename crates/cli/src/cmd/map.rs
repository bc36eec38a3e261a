//! `tarmac map info` and `tarmac map render`: inspect and draw a road network.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use serde_json::{Value, json};
use tarmac_map::{LaneType, RoadMarkColor, RoadMarkType, RoadNetwork, SignalKind};
use tiny_skia::{FillRule, LineCap, LineJoin, Paint, PathBuilder, Pixmap, Stroke, Transform};

use crate::town::resolve_town;

/// `tarmac map …` subcommands.
#[derive(Subcommand, Debug)]
pub enum MapCommand {
    /// Counts of a town: roads, junctions, driving lanes, traffic lights, km of driving lanes, …
    Info {
        /// A bundled town (Town01 … Town10HD) or a path to an .xodr file.
        town: String,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Draws the whole town to a PNG: road surface, sidewalks, junctions, markings, lights,
    /// stop lines, signs and crosswalks (north up).
    Render {
        /// A bundled town (Town01 … Town10HD) or a path to an .xodr file.
        town: String,
        /// Output PNG file (written atomically).
        #[arg(short, long)]
        output: PathBuf,
        /// Pixels per metre (the image is scaled down if a side would exceed --max-side).
        #[arg(long, default_value_t = 10.0)]
        px_per_m: f64,
        /// Largest image side in pixels.
        #[arg(long, default_value_t = 4000)]
        max_side: u32,
    },
}

/// Runs a `map` subcommand.
pub fn run(cmd: MapCommand) -> Result<()> {
    match cmd {
        MapCommand::Info { town, json } => {
            let net = load(&town)?;
            let info = info(&net);
            if json {
                println!("{info}");
            } else {
                print_text(&info);
            }
            Ok(())
        }
        MapCommand::Render {
            town,
            output,
            px_per_m,
            max_side,
        } => {
            if !(px_per_m.is_finite() && px_per_m > 0.0) {
                bail!("--px-per-m must be a positive number, not {px_per_m}");
            }
            if max_side < 16 {
                bail!("--max-side must be at least 16 pixels, not {max_side}");
            }
            let max = tarmac_bev::legend::MAX_IMAGE_SIDE;
            if u64::from(max_side) > max {
                bail!("--max-side must be at most {max} pixels, not {max_side}");
            }
            let net = load(&town)?;
            let png = render(&net, px_per_m, max_side)?;
            write_atomically(&output, &png)?;
            eprintln!("wrote {}", output.display());
            Ok(())
        }
    }
}

fn load(town: &str) -> Result<RoadNetwork> {
    let path = resolve_town(town)?;
    Ok(RoadNetwork::from_file(&path)?)
}

/// The `map info` object (SPEC §9 keys first, then extras).
fn info(net: &RoadNetwork) -> Value {
    let km = |kind: &LaneType| {
        net.lane_ids()
            .filter(|&l| net.lane(l).kind == *kind)
            .map(|l| net.lane(l).length)
            .sum::<f64>()
            / 1000.0
    };
    let count_signals = |k: SignalKind| net.signals().iter().filter(|s| s.kind == k).count();
    let mut geometry = serde_json::Map::new();
    for road in net.roads() {
        for g in &road.geometries {
            let name = match g.kind {
                tarmac_map::model::GeometryKind::Line => "line",
                tarmac_map::model::GeometryKind::Arc { .. } => "arc",
                tarmac_map::model::GeometryKind::Spiral { .. } => "spiral",
                tarmac_map::model::GeometryKind::Poly3 { .. } => "poly3",
                tarmac_map::model::GeometryKind::ParamPoly3 { .. } => "paramPoly3",
            };
            let e = geometry.entry(name).or_insert(json!(0));
            *e = json!(e.as_u64().unwrap_or(0) + 1);
        }
    }
    let (lo, hi) = bounds(net);
    let header = &net.opendrive().header;
    json!({
        "roads": net.roads().len(),
        "junctions": net.junctions().len(),
        "driving_lanes": net.driving_lanes().count(),
        "traffic_lights": count_signals(SignalKind::TrafficLight),
        "lane_km": round3(km(&LaneType::Driving)),
        "file": net.file_name(),
        "opendrive_rev": format!("{}.{}", header.rev_major, header.rev_minor),
        "lanes": net.num_lanes(),
        "sidewalk_km": round3(km(&LaneType::Sidewalk)),
        "road_km": round3(net.roads().iter().map(|r| r.length).sum::<f64>() / 1000.0),
        "lane_links": net.driving_lanes().map(|l| net.successors(l).len()).sum::<usize>(),
        "stop_signs": count_signals(SignalKind::Stop),
        "yield_signs": count_signals(SignalKind::Yield),
        "controllers": net.opendrive().controllers.len(),
        "crosswalks": net.crosswalks().len(),
        "geometry": geometry,
        "bounds": {"min": [round3(lo[0]), round3(lo[1])], "max": [round3(hi[0]), round3(hi[1])]},
    })
}

fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// Key order of the text output (SPEC §9 keys first).
const TEXT_KEYS: [&str; 17] = [
    "file",
    "roads",
    "junctions",
    "driving_lanes",
    "traffic_lights",
    "lane_km",
    "lanes",
    "sidewalk_km",
    "road_km",
    "lane_links",
    "stop_signs",
    "yield_signs",
    "controllers",
    "crosswalks",
    "geometry",
    "bounds",
    "opendrive_rev",
];

fn print_text(info: &Value) {
    for k in TEXT_KEYS {
        let v = &info[k];
        match v.as_str() {
            Some(s) => println!("{k:>15}: {s}"),
            None => println!("{k:>15}: {v}"),
        }
    }
}

/// World bounding box of every lane border.
fn bounds(net: &RoadNetwork) -> ([f64; 2], [f64; 2]) {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for id in net.lane_ids() {
        let (l, r) = net.lane_border_polylines(id);
        for p in l.iter().chain(r) {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    if !lo[0].is_finite() {
        return ([0.0; 2], [1.0; 2]);
    }
    (lo, hi)
}

/// World → pixel mapping: north up, `scale` px/m, `margin` metres around the network.
struct View {
    x0: f64,
    y1: f64,
    scale: f64,
}

impl View {
    fn px(&self, p: [f64; 2]) -> (f32, f32) {
        (
            ((p[0] - self.x0) * self.scale) as f32,
            ((self.y1 - p[1]) * self.scale) as f32,
        )
    }
}

fn paint(rgba: [u8; 4]) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(rgba[0], rgba[1], rgba[2], rgba[3]);
    p.anti_alias = true;
    p
}

/// Fills a polygon without anti-aliasing, so adjacent lane polygons leave no seams.
fn fill_polygon(pix: &mut Pixmap, view: &View, ring: &[[f64; 2]], rgba: [u8; 4]) {
    let mut pb = PathBuilder::new();
    for (i, p) in ring.iter().enumerate() {
        let (x, y) = view.px(*p);
        if i == 0 {
            pb.move_to(x, y)
        } else {
            pb.line_to(x, y)
        }
    }
    pb.close();
    if let Some(path) = pb.finish() {
        let mut p = paint(rgba);
        p.anti_alias = false;
        pix.fill_path(&path, &p, FillRule::Winding, Transform::identity(), None);
    }
}

fn stroke_line(pix: &mut Pixmap, view: &View, pts: &[[f64; 2]], width_px: f32, rgba: [u8; 4]) {
    let mut pb = PathBuilder::new();
    for (i, p) in pts.iter().enumerate() {
        let (x, y) = view.px(*p);
        if i == 0 {
            pb.move_to(x, y)
        } else {
            pb.line_to(x, y)
        }
    }
    if let Some(path) = pb.finish() {
        let stroke = Stroke {
            width: width_px,
            line_cap: LineCap::Butt,
            line_join: LineJoin::Round,
            ..Stroke::default()
        };
        pix.stroke_path(&path, &paint(rgba), &stroke, Transform::identity(), None);
    }
}

fn dot(pix: &mut Pixmap, view: &View, p: [f64; 2], r_px: f32, fill: [u8; 4], outline: [u8; 4]) {
    let (x, y) = view.px(p);
    if let Some(path) = PathBuilder::from_circle(x, y, r_px) {
        pix.fill_path(
            &path,
            &paint(fill),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
        let stroke = Stroke {
            width: (r_px * 0.3).max(1.0),
            ..Stroke::default()
        };
        pix.stroke_path(&path, &paint(outline), &stroke, Transform::identity(), None);
    }
}

/// Colours of the town render.
const OFFROAD: [u8; 4] = [46, 56, 44, 255];
const OTHER_LANE: [u8; 4] = [88, 92, 86, 255];
const SIDEWALK: [u8; 4] = [170, 170, 165, 255];
const ROAD: [u8; 4] = [92, 92, 96, 255];
const JUNCTION_ROAD: [u8; 4] = [112, 100, 84, 255];
const CROSSWALK: [u8; 4] = [235, 235, 235, 150];
const WHITE: [u8; 4] = [245, 245, 245, 255];
const YELLOW: [u8; 4] = [240, 200, 40, 255];
const CURB: [u8; 4] = [60, 60, 60, 255];
const STOP_LINE: [u8; 4] = [230, 40, 40, 255];

/// Which lanes a render layer paints: by lane type and whether the lane is inside a junction.
type LaneFilter<'a> = &'a dyn Fn(&LaneType, bool) -> bool;

/// Renders the whole network to PNG bytes.
fn render(net: &RoadNetwork, px_per_m: f64, max_side: u32) -> Result<Vec<u8>> {
    let margin = 10.0;
    let (lo, hi) = bounds(net);
    let (w_m, h_m) = (hi[0] - lo[0] + 2.0 * margin, hi[1] - lo[1] + 2.0 * margin);
    let scale = px_per_m.min(f64::from(max_side) / w_m.max(h_m));
    let (w, h) = (
        (w_m * scale).ceil().max(1.0) as u32,
        (h_m * scale).ceil().max(1.0) as u32,
    );
    tarmac_bev::legend::check_image_size(u64::from(w), u64::from(h))?;
    let mut pix = Pixmap::new(w, h).with_context(|| format!("cannot allocate a {w}×{h} image"))?;
    let c = OFFROAD;
    pix.fill(tiny_skia::Color::from_rgba8(c[0], c[1], c[2], c[3]));
    let view = View {
        x0: lo[0] - margin,
        y1: hi[1] + margin,
        scale,
    };

    // Surfaces: other lane types, then sidewalks, then roads (junction roads tinted) on top.
    let layers: [(LaneFilter<'_>, [u8; 4]); 4] = [
        (
            &|k, _| !matches!(k, LaneType::Driving | LaneType::Sidewalk | LaneType::None),
            OTHER_LANE,
        ),
        (&|k, _| *k == LaneType::Sidewalk, SIDEWALK),
        (&|k, j| *k == LaneType::Driving && !j, ROAD),
        (&|k, j| *k == LaneType::Driving && j, JUNCTION_ROAD),
    ];
    for (select, colour) in layers {
        for id in net.lane_ids() {
            let info = net.lane(id);
            if select(&info.kind, info.junction.is_some()) {
                fill_polygon(&mut pix, &view, &net.lane_polygon(id), colour);
            }
        }
    }
    for cw in net.crosswalks() {
        fill_polygon(&mut pix, &view, &cw.polygon, CROSSWALK);
    }
    let px = |m: f64| ((m * scale) as f32).max(1.0);
    for m in net.road_marks() {
        let (colour, width) = match (m.kind, m.color) {
            (RoadMarkType::Curb, _) => (CURB, px(0.1)),
            (_, RoadMarkColor::Yellow) => (YELLOW, px(m.width)),
            _ => (WHITE, px(m.width)),
        };
        stroke_line(&mut pix, &view, &m.points, width, colour);
    }
    for sig in net.signals() {
        for stop in &sig.stops {
            let (l, r) = stop.ends();
            stroke_line(&mut pix, &view, &[l, r], px(0.4), STOP_LINE);
        }
    }
    for sig in net.signals() {
        let p = [sig.pose.x, sig.pose.y];
        match sig.kind {
            SignalKind::TrafficLight => dot(
                &mut pix,
                &view,
                p,
                px(1.2).max(3.0),
                [250, 170, 20, 255],
                [0, 0, 0, 255],
            ),
            SignalKind::Stop => dot(
                &mut pix,
                &view,
                p,
                px(1.0).max(3.0),
                [220, 30, 30, 255],
                [255, 255, 255, 255],
            ),
            SignalKind::Yield => dot(
                &mut pix,
                &view,
                p,
                px(1.0).max(3.0),
                [255, 255, 255, 255],
                [220, 30, 30, 255],
            ),
        }
    }
    pix.encode_png().context("encoding the PNG")
}

/// Writes `bytes` to `path` atomically (see [`tarmac_fs::AtomicFile`]), so an existing file is
/// never left half-written.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    tarmac_fs::write_atomic(path, bytes).with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::town::BUNDLED_TOWNS;

    #[test]
    fn info_counts_match_the_files_elements() {
        for town in BUNDLED_TOWNS {
            let path = resolve_town(town).unwrap();
            let text = std::fs::read_to_string(&path).unwrap();
            let net = RoadNetwork::from_file(&path).unwrap();
            let v = info(&net);
            assert_eq!(v["roads"], json!(text.matches("<road ").count()), "{town}");
            assert_eq!(
                v["junctions"],
                json!(text.matches("<junction ").count()),
                "{town}"
            );
            assert_eq!(
                v["traffic_lights"],
                json!(text.matches(r#"type="1000001""#).count()),
                "{town}"
            );
            assert!(v["driving_lanes"].as_u64().unwrap() > 50);
            assert!(v["lane_km"].as_f64().unwrap() > 1.0);
            for k in TEXT_KEYS {
                assert!(!v[k].is_null(), "{town}: key {k}");
            }
        }
    }

    #[test]
    fn render_writes_a_png() {
        let net = load("Town01").unwrap();
        let png = render(&net, 1.0, 500).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let dir = std::env::temp_dir().join(format!("tarmac-map-render-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("town.png");
        write_atomically(&out, &png).unwrap();
        assert_eq!(std::fs::read(&out).unwrap(), png);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_town_is_an_error() {
        assert!(load("Town99").is_err());
        let dir = std::env::temp_dir().join(format!("tarmac-map-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("bad.xodr");
        std::fs::write(&f, "<OpenDRIVE><road id=\"1\"").unwrap();
        let e = load(f.to_str().unwrap()).unwrap_err().to_string();
        assert!(e.contains("bad.xodr") && e.contains("malformed XML"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

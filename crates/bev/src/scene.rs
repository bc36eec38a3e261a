//! The dynamic scene a frame shows: ego pose, other actors, light states, route.
//!
//! Two forms:
//! - [`FrameInput`], borrowed slices the simulator refills every step (no allocation, lights
//!   addressed by the renderer's dense light index, see [`crate::MapLayers::light_index`]);
//! - [`Scene`], the SPEC §9 scene JSON (`tarmac bev render --scene`), documented in
//!   `crates/bev/SCENE.md`, with lights addressed by the map's signal id.
//!
//! All coordinates are world (OpenDRIVE) frame metres and radians.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{BevError, Result};

/// Default ego length (m): SPEC §1's mid-size sedan.
pub const EGO_LENGTH: f64 = 4.9;
/// Default ego width (m).
pub const EGO_WIDTH: f64 = 2.1;
/// Default pedestrian radius (m) when a scene omits it.
pub const PEDESTRIAN_RADIUS: f64 = 0.3;

/// The ego: its reference point (the box centre, which sits at the middle of the BEV's bottom
/// edge), heading, speed and box size.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ego {
    /// World x of the reference point (m).
    pub x: f64,
    /// World y of the reference point (m).
    pub y: f64,
    /// Heading (rad, counter-clockwise from +x).
    pub yaw: f64,
    /// Speed (m/s); carried for completeness, not drawn.
    #[serde(default)]
    pub v: f64,
    /// Box length along the heading (m).
    #[serde(default = "ego_length")]
    pub length: f64,
    /// Box width (m).
    #[serde(default = "ego_width")]
    pub width: f64,
}

fn ego_length() -> f64 {
    EGO_LENGTH
}
fn ego_width() -> f64 {
    EGO_WIDTH
}
fn pedestrian_radius() -> f64 {
    PEDESTRIAN_RADIUS
}

impl Ego {
    /// An ego of the default size at `(x, y)` heading `yaw`, at rest.
    pub fn new(x: f64, y: f64, yaw: f64) -> Ego {
        Ego {
            x,
            y,
            yaw,
            v: 0.0,
            length: EGO_LENGTH,
            width: EGO_WIDTH,
        }
    }
}

/// Another vehicle: an oriented box around its centre.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VehicleBox {
    /// World x of the box centre (m).
    pub x: f64,
    /// World y of the box centre (m).
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
    /// Length along the heading (m).
    pub length: f64,
    /// Width (m).
    pub width: f64,
}

/// A pedestrian, drawn as a disc.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pedestrian {
    /// World x (m).
    pub x: f64,
    /// World y (m).
    pub y: f64,
    /// Radius (m).
    #[serde(default = "pedestrian_radius")]
    pub radius: f64,
}

/// The state of a traffic light.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LightState {
    /// Red: its lanes go to channel 3, its stop line to channel 9.
    Red,
    /// Yellow: drawn like red (channels 3 and 9).
    Yellow,
    /// Green: channels 4 and 8.
    Green,
    /// Off or unknown: not drawn.
    #[default]
    Off,
}

/// One frame's dynamic input, borrowed: what the simulator fills each step.
#[derive(Clone, Copy, Debug)]
pub struct FrameInput<'a> {
    /// The ego.
    pub ego: Ego,
    /// Other vehicles (the ego must not be among them).
    pub vehicles: &'a [VehicleBox],
    /// Pedestrians.
    pub pedestrians: &'a [Pedestrian],
    /// Light states by dense light index ([`crate::MapLayers::lights`] order); lights past the
    /// end of the slice are [`LightState::Off`].
    pub lights: &'a [LightState],
}

/// The SPEC §9 scene JSON (see `crates/bev/SCENE.md`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Town name (`Town01` …) or a path to an `.xodr` file.
    pub town: String,
    /// The ego.
    pub ego: Ego,
    /// Other vehicles.
    #[serde(default)]
    pub vehicles: Vec<VehicleBox>,
    /// Pedestrians.
    #[serde(default)]
    pub pedestrians: Vec<Pedestrian>,
    /// Light states by the map's signal id; lights not listed are off.
    #[serde(default)]
    pub lights: BTreeMap<String, LightState>,
    /// The planned route as a world polyline `[[x, y], …]`; its lanes (and same-direction
    /// neighbours) become route lanes. Empty: every driving lane is an "other lane".
    #[serde(default)]
    pub route: Vec<[f64; 2]>,
}

impl Scene {
    /// Parses and validates scene JSON; `path` names the source in errors.
    pub fn from_json(text: &str, path: &Path) -> Result<Scene> {
        let scene: Scene = serde_json::from_str(text).map_err(|e| BevError::Scene {
            path: path.to_path_buf(),
            place: format!("line {} column {}", e.line(), e.column()),
            reason: e.to_string(),
        })?;
        scene.validate(path)?;
        Ok(scene)
    }

    /// Reads a scene file.
    pub fn from_file(path: &Path) -> Result<Scene> {
        let text = tarmac_fs::read_text(path).map_err(|error| BevError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        Scene::from_json(&text, path)
    }

    /// Checks every number is finite and every size positive, naming the first offender.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let err = |place: String, reason: &str| BevError::Scene {
            path: path.to_path_buf(),
            place,
            reason: reason.to_string(),
        };
        let finite = |place: String, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(err(place, "must be a finite number"))
            }
        };
        let positive = |place: String, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(err(place, "must be a positive number"))
            }
        };
        let e = &self.ego;
        finite("ego.x".into(), e.x)?;
        finite("ego.y".into(), e.y)?;
        finite("ego.yaw".into(), e.yaw)?;
        finite("ego.v".into(), e.v)?;
        positive("ego.length".into(), e.length)?;
        positive("ego.width".into(), e.width)?;
        for (k, v) in self.vehicles.iter().enumerate() {
            finite(format!("vehicles[{k}].x"), v.x)?;
            finite(format!("vehicles[{k}].y"), v.y)?;
            finite(format!("vehicles[{k}].yaw"), v.yaw)?;
            positive(format!("vehicles[{k}].length"), v.length)?;
            positive(format!("vehicles[{k}].width"), v.width)?;
        }
        for (k, p) in self.pedestrians.iter().enumerate() {
            finite(format!("pedestrians[{k}].x"), p.x)?;
            finite(format!("pedestrians[{k}].y"), p.y)?;
            positive(format!("pedestrians[{k}].radius"), p.radius)?;
        }
        for (k, p) in self.route.iter().enumerate() {
            finite(format!("route[{k}][0]"), p[0])?;
            finite(format!("route[{k}][1]"), p[1])?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_spec_shape_with_defaults() {
        let s = Scene::from_json(
            r#"{"town": "Town01", "ego": {"x": 1, "y": 2, "yaw": 0.5, "v": 3},
                "vehicles": [{"x": 5, "y": 6, "yaw": 0, "length": 4, "width": 2}],
                "pedestrians": [{"x": 1, "y": 1, "radius": 0.4}, {"x": 2, "y": 2}],
                "lights": {"371": "red", "372": "green"},
                "route": [[0, 0], [10, 0]]}"#,
            Path::new("s.json"),
        )
        .unwrap();
        assert_eq!(s.ego.length, EGO_LENGTH);
        assert_eq!(s.pedestrians[1].radius, PEDESTRIAN_RADIUS);
        assert_eq!(s.lights["371"], LightState::Red);
        assert_eq!(s.route.len(), 2);
    }

    #[test]
    fn errors_name_file_and_place() {
        let e = Scene::from_json(
            r#"{"town": "Town01", "ego": {"x": 1}}"#,
            Path::new("a.json"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("a.json") && e.contains("line 1"), "{e}");
        let e = Scene::from_json(
            r#"{"town": "T", "ego": {"x": 1, "y": 2, "yaw": 0},
                "vehicles": [{"x": 5, "y": 6, "yaw": 0, "length": 4, "width": 2},
                             {"x": 5, "y": 6, "yaw": 0, "length": -4, "width": 2}]}"#,
            Path::new("b.json"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("b.json") && e.contains("vehicles[1].length"),
            "{e}"
        );
        let e = Scene::from_json(
            r#"{"town": "T", "ego": {"x": 1, "y": 2, "yaw": 0}, "lights": {"1": "blue"}}"#,
            Path::new("c.json"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("c.json") && e.contains("blue"), "{e}");
    }
}

//! Synthetic scenes for planner tests: oriented rectangles per channel in a world frame, rasterised
//! into the ego frame of SPEC §1 at any ego pose, and a closed loop with the kinematic bicycle as the
//! world's ego dynamics.

#![allow(dead_code)] // each test binary uses a subset of the helpers

use tarmac_cost::{Bev, EgoModel, KinematicBicycle, State, Target, World, channel};
use tarmac_plan::Planner;

/// An oriented rectangle: centre, heading, full length (along heading) and width.
#[derive(Debug, Clone, Copy)]
pub struct Rect {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    pub length: f64,
    pub width: f64,
}

impl Rect {
    /// Axis-aligned box from corner bounds.
    pub fn aabb(x0: f64, x1: f64, y0: f64, y1: f64) -> Self {
        Self {
            x: (x0 + x1) / 2.0,
            y: (y0 + y1) / 2.0,
            yaw: 0.0,
            length: x1 - x0,
            width: y1 - y0,
        }
    }

    pub fn contains(&self, px: f64, py: f64) -> bool {
        let (dx, dy) = (px - self.x, py - self.y);
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
        u.abs() <= self.length / 2.0 && v.abs() <= self.width / 2.0
    }

    fn corners(&self) -> [(f64, f64); 4] {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        let (hl, hw) = (self.length / 2.0, self.width / 2.0);
        [(hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw)]
            .map(|(u, v)| (self.x + c * u - s * v, self.y + s * u + c * v))
    }

    /// Separating-axis overlap test of two oriented rectangles.
    pub fn overlaps(&self, o: &Rect) -> bool {
        let (a, b) = (self.corners(), o.corners());
        for r in [self, o] {
            for axis in [(r.yaw.cos(), r.yaw.sin()), (-r.yaw.sin(), r.yaw.cos())] {
                let proj = |p: &(f64, f64)| p.0 * axis.0 + p.1 * axis.1;
                let (amin, amax) = a
                    .iter()
                    .map(proj)
                    .fold((f64::MAX, f64::MIN), |m, v| (m.0.min(v), m.1.max(v)));
                let (bmin, bmax) = b
                    .iter()
                    .map(proj)
                    .fold((f64::MAX, f64::MIN), |m, v| (m.0.min(v), m.1.max(v)));
                if amax < bmin || bmax < amin {
                    return false;
                }
            }
        }
        true
    }
}

/// A scene: rectangles per channel; offroad is the complement of road.
#[derive(Debug, Clone, Default)]
pub struct Scene {
    pub shapes: Vec<(usize, Rect)>,
}

impl Scene {
    pub fn add(&mut self, ch: usize, r: Rect) -> &mut Self {
        self.shapes.push((ch, r));
        self
    }

    /// Renders the 12 × 192 × 192, 0.2 m/px BEV for an ego at `pose = (x, y, yaw)` (world frame).
    pub fn render(&self, pose: [f64; 3], out: &mut Bev) {
        let (h, w, res) = (192usize, 192usize, 0.2);
        let data = out.data_mut();
        data.fill(0);
        let (c, s) = (pose[2].cos(), pose[2].sin());
        for i in 0..h {
            for j in 0..w {
                let fwd = (h as f64 - 0.5 - i as f64) * res;
                let left = (w as f64 / 2.0 - 0.5 - j as f64) * res;
                let (wx, wy) = (pose[0] + c * fwd - s * left, pose[1] + s * fwd + c * left);
                let mut road = false;
                for (ch, r) in &self.shapes {
                    if r.contains(wx, wy) {
                        data[(ch * h + i) * w + j] = 1;
                        road |= *ch == channel::ROAD;
                    }
                }
                if !road {
                    data[(channel::OFFROAD * h + i) * w + j] = 1;
                }
            }
        }
    }
}

/// World-frame target into the ego frame of `pose`.
pub fn to_ego(pose: &State, x: f64, y: f64, yaw: Option<f64>) -> Target {
    let (c, s) = (pose[2].cos(), pose[2].sin());
    let (dx, dy) = (x - pose[0], y - pose[1]);
    Target {
        x: c * dx + s * dy,
        y: -s * dx + c * dy,
        yaw: yaw.map(|a| a - pose[2]),
    }
}

/// One closed-loop step record.
#[derive(Debug, Clone, Copy)]
pub struct Step {
    pub state: State,
    pub action: [f64; 2],
}

/// Drives `steps` control steps: render at the ego pose, plan in the ego frame, apply the first action
/// with `truth` (world frame). Returns the visited states (after each step) and actions.
pub fn closed_loop(
    planner: &mut dyn Planner,
    scene: &Scene,
    start: State,
    target_world: (f64, f64, Option<f64>),
    steps: usize,
) -> Vec<Step> {
    let truth = KinematicBicycle::default();
    let mut bev = Bev::zeros(12, 192, 192, 0.2).unwrap();
    let mut s = start;
    let mut out = Vec::with_capacity(steps);
    for _ in 0..steps {
        scene.render([s[0], s[1], s[2]], &mut bev);
        let target = to_ego(&s, target_world.0, target_world.1, target_world.2);
        let plan = planner
            .plan(
                &[0.0, 0.0, 0.0, s[3]],
                &World::Repeated(bev.view()),
                &target,
            )
            .unwrap();
        let a = plan.first_action;
        s = truth.step(&s, &a);
        out.push(Step {
            state: s,
            action: a,
        });
    }
    out
}

/// The ego's box at a state.
pub fn ego_box(s: &State) -> Rect {
    Rect {
        x: s[0],
        y: s[1],
        yaw: s[2],
        length: 4.9,
        width: 2.1,
    }
}

/// A straight road along +x: the ego lane `|y| ≤ 1.75` (route lane), an oncoming lane
/// `1.75 < y ≤ 5.25` (other lane), a marking between them; road from x = −20 to `end`.
pub fn straight_road(end: f64) -> Scene {
    let mut sc = Scene::default();
    sc.add(channel::ROAD, Rect::aabb(-20.0, end, -1.75, 5.25))
        .add(channel::ROUTE_LANES, Rect::aabb(-20.0, end, -1.75, 1.75))
        .add(channel::OTHER_LANES, Rect::aabb(-20.0, end, 1.75, 5.25))
        .add(channel::LANE_MARKINGS, Rect::aabb(-20.0, end, 1.67, 1.83));
    sc
}

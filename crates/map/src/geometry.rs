//! Analytic f64 evaluation of reference lines and lane borders.
//!
//! * Line and arc: closed forms.
//! * Spiral (clothoid): the heading is quadratic in s; position is its cos/sin integrated with
//!   8-point Gauss–Legendre on sub-intervals over which the heading turns by at most 0.25 rad
//!   (error far below 1 µm for any CARLA-sized road).
//! * poly3 and paramPoly3: the local curve is reparameterised by true arc length (as libOpenDRIVE
//!   does): the parameter for a given s is found by a safeguarded Newton iteration on the
//!   Gauss–Legendre arc-length integral. For `pRange="arcLength"` p runs over [0, length], for
//!   `normalized` over [0, 1]; either way, s − s_geometry is the distance along the curve.
//!
//! Lane borders follow OpenDRIVE: the lane offset shifts the centre lane; lane `±i`'s outer border
//! is lane `±(i−1)`'s outer border plus (left) / minus (right) its width. A lane with `<border>`
//! records instead of widths has its outer border at `offset + border(ds)`.

use crate::model::{Geometry, GeometryKind, LaneSection, PRange, Road, eval_piecewise_at};

/// A position and heading in the world frame (OpenDRIVE inertial frame: x east, y north,
/// yaw counter-clockwise from +x, radians).
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize)]
pub struct Pose2 {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading (rad, CCW from +x).
    pub yaw: f64,
}

/// A point of a reference line: pose plus signed curvature (1/m, positive turning left).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefPoint {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading of the reference line (rad).
    pub hdg: f64,
    /// Curvature (1/m).
    pub curvature: f64,
}

impl RefPoint {
    /// The world point at lateral offset `t` (positive to the left of the reference line).
    pub fn offset(&self, t: f64) -> [f64; 2] {
        let (sn, cs) = self.hdg.sin_cos();
        [self.x - t * sn, self.y + t * cs]
    }

    /// The pose at lateral offset `t` whose lateral offset changes at rate `dt_ds`: the heading
    /// of the curve `s ↦ offset(t(s))`, i.e. `hdg + atan2(t', 1 − κ t)`.
    pub fn offset_pose(&self, t: f64, dt_ds: f64) -> Pose2 {
        let [x, y] = self.offset(t);
        Pose2 {
            x,
            y,
            yaw: self.hdg + dt_ds.atan2(1.0 - self.curvature * t),
        }
    }
}

const GL_X: [f64; 4] = [
    0.183_434_642_495_649_8,
    0.525_532_409_916_329,
    0.796_666_477_413_626_7,
    0.960_289_856_497_536_3,
];
const GL_W: [f64; 4] = [
    0.362_683_783_378_362,
    0.313_706_645_877_887_3,
    0.222_381_034_453_374_5,
    0.101_228_536_290_376_3,
];

/// ∫ₐᵇ f with 8-point Gauss–Legendre on `n` equal sub-intervals.
fn integrate(a: f64, b: f64, n: usize, mut f: impl FnMut(f64) -> f64) -> f64 {
    let h = (b - a) / n as f64;
    let mut sum = 0.0;
    for k in 0..n {
        let mid = a + (k as f64 + 0.5) * h;
        let half = 0.5 * h;
        for i in 0..4 {
            sum += GL_W[i] * (f(mid - half * GL_X[i]) + f(mid + half * GL_X[i]));
        }
    }
    sum * 0.5 * h
}

/// The pose at distance `ds` along one geometry (not clamped to its length for line, arc and
/// spiral, which extend naturally; poly3/paramPoly3 stop at their parameter range end).
pub fn geometry_at(g: &Geometry, ds: f64) -> RefPoint {
    let (sh, ch) = g.hdg.sin_cos();
    let local = |u: f64, v: f64| (g.x + u * ch - v * sh, g.y + u * sh + v * ch);
    match g.kind {
        GeometryKind::Line => RefPoint {
            x: g.x + ds * ch,
            y: g.y + ds * sh,
            hdg: g.hdg,
            curvature: 0.0,
        },
        GeometryKind::Arc { curvature: k } => {
            let a = k * ds;
            let (u, v) = if k.abs() < 1e-15 {
                (ds, 0.0)
            } else {
                (a.sin() / k, 2.0 * (0.5 * a).sin().powi(2) / k)
            };
            let (x, y) = local(u, v);
            RefPoint {
                x,
                y,
                hdg: g.hdg + a,
                curvature: k,
            }
        }
        GeometryKind::Spiral {
            curv_start,
            curv_end,
        } => {
            let c = if g.length > 0.0 {
                (curv_end - curv_start) / g.length
            } else {
                0.0
            };
            let theta = |t: f64| t * (curv_start + 0.5 * c * t);
            let turn = curv_start.abs() * ds + 0.5 * c.abs() * ds * ds;
            // Capped: only absurd curvatures (radius below a millimetre over a road) reach the cap.
            let n = ((turn / 0.25).ceil() as usize).clamp(1, 10_000);
            let u = integrate(0.0, ds, n, |t| theta(t).cos());
            let v = integrate(0.0, ds, n, |t| theta(t).sin());
            let (x, y) = local(u, v);
            RefPoint {
                x,
                y,
                hdg: g.hdg + theta(ds),
                curvature: curv_start + c * ds,
            }
        }
        GeometryKind::Poly3 { a, b, c, d } => {
            let dv = |u: f64| b + u * (2.0 * c + u * 3.0 * d);
            let speed = |u: f64| (1.0 + dv(u).powi(2)).sqrt();
            // |curve'(u)| >= 1, so the parameter for arc length ds lies in [0, ds].
            let u = solve_arclength(ds, ds.max(0.0), speed);
            let v = a + u * (b + u * (c + u * d));
            let (x, y) = local(u, v);
            let (d1, d2) = (dv(u), 2.0 * c + 6.0 * d * u);
            RefPoint {
                x,
                y,
                hdg: g.hdg + d1.atan(),
                curvature: d2 / (1.0 + d1 * d1).powf(1.5),
            }
        }
        GeometryKind::ParamPoly3 {
            u: cu,
            v: cv,
            p_range,
        } => {
            let p_end = match p_range {
                PRange::ArcLength => g.length,
                PRange::Normalized => 1.0,
            };
            let d1 = |c: &[f64; 4], p: f64| c[1] + p * (2.0 * c[2] + p * 3.0 * c[3]);
            let d2 = |c: &[f64; 4], p: f64| 2.0 * c[2] + 6.0 * c[3] * p;
            let speed = |p: f64| d1(&cu, p).hypot(d1(&cv, p));
            let p = solve_arclength(ds, p_end, speed);
            let val = |c: &[f64; 4]| c[0] + p * (c[1] + p * (c[2] + p * c[3]));
            let (x, y) = local(val(&cu), val(&cv));
            let (du, dv) = (d1(&cu, p), d1(&cv, p));
            let (ddu, ddv) = (d2(&cu, p), d2(&cv, p));
            let sp = du.hypot(dv);
            let curvature = if sp > 0.0 {
                (du * ddv - dv * ddu) / sp.powi(3)
            } else {
                0.0
            };
            RefPoint {
                x,
                y,
                hdg: g.hdg + dv.atan2(du),
                curvature,
            }
        }
    }
}

/// The parameter p in [0, p_max] at which the arc length ∫₀ᵖ speed equals `target`
/// (p_max when the curve is shorter). Newton steps, kept inside a shrinking bracket.
fn solve_arclength(target: f64, p_max: f64, speed: impl Fn(f64) -> f64) -> f64 {
    if target <= 0.0 || p_max <= 0.0 {
        return 0.0;
    }
    let len = |p: f64| integrate(0.0, p, 8, &speed);
    if len(p_max) <= target {
        return p_max;
    }
    let (mut lo, mut hi) = (0.0, p_max);
    let mut p = (target / len(p_max) * p_max).clamp(0.0, p_max);
    for _ in 0..60 {
        let f = len(p) - target;
        if f.abs() < 1e-12 {
            break;
        }
        if f > 0.0 {
            hi = p;
        } else {
            lo = p;
        }
        let sp = speed(p);
        let next = if sp > 0.0 { p - f / sp } else { f64::NAN };
        p = if next.is_finite() && next > lo && next < hi {
            next
        } else {
            0.5 * (lo + hi)
        };
        if hi - lo < 1e-13 {
            break;
        }
    }
    p
}

/// The reference line of `road` at road coordinate `s` (clamped to [0, length]).
pub fn ref_point(road: &Road, s: f64) -> RefPoint {
    let s = s.clamp(0.0, road.length);
    let i = road
        .geometries
        .partition_point(|g| g.s <= s)
        .saturating_sub(1);
    let g = &road.geometries[i];
    geometry_at(g, (s - g.s).max(0.0))
}

/// Lateral outer-border offsets `t` (and their s-derivatives) of every lane of a section at road
/// coordinate `s`: `out_left[i-1]` for lane `i`, `out_right[i-1]` for lane `-i`; also returns the
/// lane offset (the centre lane's t) and its derivative.
///
/// `section_end` is the road s where the section ends: at that s (for a section of positive
/// length) records starting exactly there are ignored, so the section's lanes end where they were
/// heading even when the next lane offset record jumps (old CARLA Town03 does this).
pub fn section_borders(
    road: &Road,
    section: &LaneSection,
    s: f64,
    section_end: f64,
    out_left: &mut Vec<(f64, f64)>,
    out_right: &mut Vec<(f64, f64)>,
) -> (f64, f64) {
    let at_end = s >= section_end && section_end > section.s;
    let offset = eval_piecewise_at(&road.lane_offsets, s, at_end);
    let ds = s - section.s;
    for (lanes, sign, out) in [
        (&section.left, 1.0, &mut *out_left),
        (&section.right, -1.0, &mut *out_right),
    ] {
        out.clear();
        let mut cur = offset;
        for lane in lanes {
            cur = if lane.widths.is_empty() && !lane.borders.is_empty() {
                let (b, db) = eval_piecewise_at(&lane.borders, ds, at_end);
                (offset.0 + b, offset.1 + db)
            } else {
                let (w, dw) = eval_piecewise_at(&lane.widths, ds, at_end);
                (cur.0 + sign * w, cur.1 + sign * dw)
            };
            out.push(cur);
        }
    }
    offset
}

/// Inner and outer border offsets `((t, dt/ds), (t, dt/ds))` of one lane (`lane_id != 0`, and the
/// lane must exist in the section), without allocating. Same rules as [`section_borders`].
pub fn lane_inner_outer(
    road: &Road,
    section: &LaneSection,
    lane_id: i32,
    s: f64,
    section_end: f64,
) -> ((f64, f64), (f64, f64)) {
    let at_end = s >= section_end && section_end > section.s;
    let offset = eval_piecewise_at(&road.lane_offsets, s, at_end);
    let ds = s - section.s;
    let (lanes, sign) = if lane_id > 0 {
        (&section.left, 1.0)
    } else {
        (&section.right, -1.0)
    };
    let n = (lane_id.unsigned_abs() as usize).min(lanes.len());
    let (mut inner, mut cur) = (offset, offset);
    for lane in &lanes[..n] {
        inner = cur;
        cur = if lane.widths.is_empty() && !lane.borders.is_empty() {
            let (b, db) = eval_piecewise_at(&lane.borders, ds, at_end);
            (offset.0 + b, offset.1 + db)
        } else {
            let (w, dw) = eval_piecewise_at(&lane.widths, ds, at_end);
            (cur.0 + sign * w, cur.1 + sign * dw)
        };
    }
    (inner, cur)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geom(kind: GeometryKind, length: f64) -> Geometry {
        Geometry {
            s: 0.0,
            x: 10.0,
            y: -5.0,
            hdg: 0.7,
            length,
            kind,
        }
    }

    /// Reference integration by a fine midpoint rule of the heading function.
    fn midpoint(theta: impl Fn(f64) -> f64, ds: f64) -> (f64, f64) {
        let n = 200_000;
        let h = ds / n as f64;
        let (mut x, mut y) = (0.0, 0.0);
        for k in 0..n {
            let t = theta((k as f64 + 0.5) * h);
            x += h * t.cos();
            y += h * t.sin();
        }
        (x, y)
    }

    #[test]
    fn line_closed_form() {
        let g = geom(GeometryKind::Line, 20.0);
        let p = geometry_at(&g, 12.5);
        assert!((p.x - (10.0 + 12.5 * 0.7f64.cos())).abs() < 1e-12);
        assert!((p.y - (-5.0 + 12.5 * 0.7f64.sin())).abs() < 1e-12);
        assert_eq!(p.hdg, 0.7);
    }

    #[test]
    fn arc_closed_form_circle() {
        for k in [0.05, -0.1, 1e-9] {
            let g = geom(GeometryKind::Arc { curvature: k }, 30.0);
            // Centre of the circle is at distance 1/k to the left of the start.
            let (cx, cy) = (10.0 - 0.7f64.sin() / k, -5.0 + 0.7f64.cos() / k);
            for ds in [0.0, 3.0, 17.0, 30.0] {
                let p = geometry_at(&g, ds);
                if k.abs() > 1e-6 {
                    let r = ((p.x - cx).powi(2) + (p.y - cy).powi(2)).sqrt();
                    assert!((r - 1.0 / k.abs()).abs() < 1e-9, "radius {r}");
                }
                assert!((p.hdg - (0.7 + k * ds)).abs() < 1e-12);
                let (mx, my) = midpoint(|t| 0.7 + k * t, ds);
                assert!((p.x - 10.0 - mx).abs() < 1e-6 && (p.y + 5.0 - my).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn spiral_matches_numerical_integration() {
        let (k0, k1, len) = (-0.01, 0.08, 60.0);
        let g = geom(
            GeometryKind::Spiral {
                curv_start: k0,
                curv_end: k1,
            },
            len,
        );
        let c = (k1 - k0) / len;
        for ds in [0.0, 7.3, 31.0, 60.0] {
            let p = geometry_at(&g, ds);
            let (mx, my) = midpoint(|t| 0.7 + k0 * t + 0.5 * c * t * t, ds);
            assert!(
                (p.x - 10.0 - mx).abs() < 1e-6,
                "x at {ds}: {} vs {}",
                p.x - 10.0,
                mx
            );
            assert!((p.y + 5.0 - my).abs() < 1e-6);
            assert!((p.curvature - (k0 + c * ds)).abs() < 1e-12);
        }
        // A spiral with equal end curvatures is an arc.
        let s = geometry_at(
            &geom(
                GeometryKind::Spiral {
                    curv_start: 0.04,
                    curv_end: 0.04,
                },
                50.0,
            ),
            40.0,
        );
        let a = geometry_at(&geom(GeometryKind::Arc { curvature: 0.04 }, 50.0), 40.0);
        assert!(
            (s.x - a.x).abs() < 1e-9 && (s.y - a.y).abs() < 1e-9 && (s.hdg - a.hdg).abs() < 1e-12
        );
    }

    /// Unit speed (arc-length parameterisation) and heading = direction of motion, by finite differences.
    fn check_arclength(g: &Geometry, upto: f64) {
        let h = 1e-4;
        let mut ds = 0.5;
        while ds < upto - 0.5 {
            let a = geometry_at(g, ds - h);
            let b = geometry_at(g, ds + h);
            let p = geometry_at(g, ds);
            let speed = (b.x - a.x).hypot(b.y - a.y) / (2.0 * h);
            assert!((speed - 1.0).abs() < 1e-6, "speed {speed} at {ds}");
            let dir = (b.y - a.y).atan2(b.x - a.x);
            let dh = (dir - p.hdg).sin().abs();
            assert!(dh < 1e-6, "heading off by {dh} at {ds}");
            let kfd = (b.hdg - a.hdg) / (2.0 * h);
            assert!(
                (kfd - p.curvature).abs() < 1e-5,
                "curvature {} vs {kfd}",
                p.curvature
            );
            ds += 1.7;
        }
    }

    #[test]
    fn poly3_is_arclength_parameterised() {
        let g = geom(
            GeometryKind::Poly3 {
                a: 0.3,
                b: 0.1,
                c: 0.01,
                d: -0.0004,
            },
            40.0,
        );
        check_arclength(&g, 40.0);
        let p0 = geometry_at(&g, 0.0);
        let (sh, ch) = 0.7f64.sin_cos();
        assert!(
            (p0.x - (10.0 - 0.3 * sh)).abs() < 1e-12 && (p0.y - (-5.0 + 0.3 * ch)).abs() < 1e-12
        );
    }

    #[test]
    fn param_poly3_both_ranges() {
        // The same curve written with p in [0, L] and with p in [0, 1].
        let len = 30.0;
        let u = [0.0, 1.0, 0.002, -0.0001];
        let v = [0.0, 0.05, 0.01, -0.0002];
        let scale = |c: [f64; 4]| [c[0], c[1] * len, c[2] * len * len, c[3] * len * len * len];
        let ga = geom(
            GeometryKind::ParamPoly3 {
                u,
                v,
                p_range: PRange::ArcLength,
            },
            len,
        );
        let gn = geom(
            GeometryKind::ParamPoly3 {
                u: scale(u),
                v: scale(v),
                p_range: PRange::Normalized,
            },
            len,
        );
        check_arclength(&ga, 25.0);
        check_arclength(&gn, 25.0);
        for ds in [0.0, 4.0, 19.5] {
            let a = geometry_at(&ga, ds);
            let n = geometry_at(&gn, ds);
            assert!(
                (a.x - n.x).abs() < 1e-9
                    && (a.y - n.y).abs() < 1e-9
                    && (a.hdg - n.hdg).abs() < 1e-9
            );
        }
        // Straight paramPoly3 along u is a line.
        let straight = geom(
            GeometryKind::ParamPoly3 {
                u: [0.0, 1.0, 0.0, 0.0],
                v: [0.0; 4],
                p_range: PRange::ArcLength,
            },
            10.0,
        );
        let l = geometry_at(&geom(GeometryKind::Line, 10.0), 6.0);
        let p = geometry_at(&straight, 6.0);
        assert!((p.x - l.x).abs() < 1e-12 && (p.y - l.y).abs() < 1e-12);
    }

    #[test]
    fn offset_pose_heading_is_derivative() {
        let g = geom(GeometryKind::Arc { curvature: 0.05 }, 30.0);
        let t = |s: f64| -2.0 - 0.1 * s + 0.003 * s * s;
        let dt = |s: f64| -0.1 + 0.006 * s;
        let pt = |s: f64| geometry_at(&g, s).offset(t(s));
        let h = 1e-5;
        for s in [1.0, 10.0, 25.0] {
            let pose = geometry_at(&g, s).offset_pose(t(s), dt(s));
            let (a, b) = (pt(s - h), pt(s + h));
            let dir = (b[1] - a[1]).atan2(b[0] - a[0]);
            assert!((dir - pose.yaw).sin().abs() < 1e-7);
        }
    }
}

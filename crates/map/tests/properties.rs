//! Property tests: arc-length parameterisation of every curve type, and lane-centre headings that
//! are the derivative of lane-centre positions (finite differences) on a real town.

use std::sync::LazyLock;

use proptest::prelude::*;
use tarmac_map::geometry::geometry_at;
use tarmac_map::model::{Geometry, GeometryKind, PRange};
use tarmac_map::{LaneId, RoadNetwork};

static TOWN03: LazyLock<RoadNetwork> = LazyLock::new(|| {
    RoadNetwork::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/maps/Town03.xodr"
    ))
    .unwrap()
});

fn unit_speed(g: &Geometry, ds: f64) -> Result<(), TestCaseError> {
    let h = 1e-4;
    let (a, b, p) = (
        geometry_at(g, ds - h),
        geometry_at(g, ds + h),
        geometry_at(g, ds),
    );
    let speed = (b.x - a.x).hypot(b.y - a.y) / (2.0 * h);
    prop_assert!((speed - 1.0).abs() < 1e-5, "speed {}", speed);
    let dir = (b.y - a.y).atan2(b.x - a.x);
    prop_assert!((dir - p.hdg).sin().abs() < 1e-5);
    Ok(())
}

proptest! {
    #[test]
    fn poly3_unit_speed(c in -0.02f64..0.02, d in -0.0005f64..0.0005, b in -0.3f64..0.3, frac in 0.05f64..0.95) {
        let g = Geometry { s: 0.0, x: 1.0, y: 2.0, hdg: 0.3, length: 40.0, kind: GeometryKind::Poly3 { a: 0.5, b, c, d } };
        unit_speed(&g, frac * 40.0)?;
    }

    #[test]
    fn param_poly3_unit_speed(cu in -0.005f64..0.005, cv in -0.02f64..0.02, dv in -0.0005f64..0.0005,
                              normalized in any::<bool>(), frac in 0.05f64..0.95) {
        let len = 30.0;
        let (u, v) = ([0.0, 1.0, cu, 0.0], [0.0, 0.0, cv, dv]);
        let g = if normalized {
            let sc = |c: [f64; 4]| [c[0], c[1] * len, c[2] * len * len, c[3] * len * len * len];
            Geometry { s: 0.0, x: 0.0, y: 0.0, hdg: -1.0, length: len, kind: GeometryKind::ParamPoly3 { u: sc(u), v: sc(v), p_range: PRange::Normalized } }
        } else {
            Geometry { s: 0.0, x: 0.0, y: 0.0, hdg: -1.0, length: len, kind: GeometryKind::ParamPoly3 { u, v, p_range: PRange::ArcLength } }
        };
        unit_speed(&g, frac * 20.0)?;
    }

    #[test]
    fn spiral_unit_speed(k0 in -0.1f64..0.1, k1 in -0.1f64..0.1, frac in 0.05f64..0.95) {
        let g = Geometry { s: 0.0, x: 0.0, y: 0.0, hdg: 2.0, length: 50.0, kind: GeometryKind::Spiral { curv_start: k0, curv_end: k1 } };
        unit_speed(&g, frac * 50.0)?;
        let p = geometry_at(&g, frac * 50.0);
        prop_assert!((p.curvature - (k0 + (k1 - k0) * frac)).abs() < 1e-12);
    }

    #[test]
    fn lane_centre_heading_is_position_derivative(lane in 0usize..1912, frac in 0.02f64..0.98) {
        let net = &*TOWN03;
        let id = LaneId((lane % net.num_lanes()) as u32);
        let info = net.lane(id);
        prop_assume!(info.s_end - info.s_start > 1.0);
        let s = info.s_start + frac * (info.s_end - info.s_start);
        let h = 1e-4;
        let p = net.lane_center(info.lane_ref, s).unwrap();
        let (a, b) = (net.lane_center(info.lane_ref, s - h).unwrap(), net.lane_center(info.lane_ref, s + h).unwrap());
        prop_assume!((b.x - a.x).hypot(b.y - a.y) > 1e-6);
        let dir = (b.y - a.y).atan2(b.x - a.x);
        prop_assert!((dir - p.yaw).sin().abs() < 1e-5 && (dir - p.yaw).cos() > 0.0);
        // The centre point projects back onto a lane that contains it, with ~zero offset when it
        // is this lane (lanes of type `none` are not in the index).
        prop_assume!(info.kind != tarmac_map::LaneType::None);
        let q = net.nearest_lane(p.x, p.y).unwrap();
        prop_assert!(q.inside);
        if q.lane == id {
            prop_assert!(q.offset.abs() < 1e-3 && (q.s - s).abs() < 1e-3, "offset {} s {} vs {}", q.offset, q.s, s);
        }
    }
}

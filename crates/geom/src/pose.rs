//! A 2-D pose and the transform between the world frame and the frame it defines.

use crate::wrap_angle;

/// A position and heading in the world frame: the origin and orientation of a local frame
/// (x forward along `yaw`, y to the left), used for the ego ↔ world transform.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose2 {
    /// World x (m).
    pub x: f64,
    /// World y (m).
    pub y: f64,
    /// Heading (rad, counter-clockwise from world x).
    pub yaw: f64,
}

impl Pose2 {
    /// The pose at `(x, y)` heading `yaw`.
    pub fn new(x: f64, y: f64, yaw: f64) -> Pose2 {
        Pose2 { x, y, yaw }
    }

    /// World point `p` in this pose's frame, `R(−ψ)·(p − o)`: `[forward, left]`.
    pub fn to_local(&self, p: [f64; 2]) -> [f64; 2] {
        self.frame().to_local(p)
    }

    /// Local point `q = [forward, left]` of this pose's frame in the world, `o + R(ψ)·q`.
    pub fn to_world(&self, q: [f64; 2]) -> [f64; 2] {
        self.frame().to_world(q)
    }

    /// The same transform with the heading's sine and cosine computed once, for loops that map
    /// many points through one pose (a raster's pixels).
    pub fn frame(&self) -> Frame2 {
        let (sin, cos) = self.yaw.sin_cos();
        Frame2 {
            x: self.x,
            y: self.y,
            sin,
            cos,
        }
    }

    /// World heading `yaw` relative to this pose's, wrapped into (−π, π].
    pub fn relative_yaw(&self, yaw: f64) -> f64 {
        wrap_angle(yaw - self.yaw)
    }
}

/// A [`Pose2`] with its heading's sine and cosine precomputed: the world ↔ local transform
/// itself. Built by [`Pose2::frame`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame2 {
    x: f64,
    y: f64,
    sin: f64,
    cos: f64,
}

impl Frame2 {
    /// World point `p` in this frame, `R(−ψ)·(p − o)`: `[forward, left]`.
    pub fn to_local(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = (self.sin, self.cos);
        let (dx, dy) = (p[0] - self.x, p[1] - self.y);
        [c * dx + s * dy, -s * dx + c * dy]
    }

    /// Local point `q = [forward, left]` of this frame in the world, `o + R(ψ)·q`.
    pub fn to_world(&self, q: [f64; 2]) -> [f64; 2] {
        let (s, c) = (self.sin, self.cos);
        [self.x + c * q[0] - s * q[1], self.y + s * q[0] + c * q[1]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn local_and_world_invert() {
        let pose = Pose2::new(10.0, -3.0, FRAC_PI_2);
        // One metre along the heading (world +y) is one metre forward.
        let [f, l] = pose.to_local([10.0, -2.0]);
        assert!((f - 1.0).abs() < 1e-12 && l.abs() < 1e-12);
        // One metre along world −x is one metre to the left.
        let [f, l] = pose.to_local([9.0, -3.0]);
        assert!(f.abs() < 1e-12 && (l - 1.0).abs() < 1e-12);
        for p in [[0.0, 0.0], [12.5, 7.25], [-4.0, 100.0]] {
            let back = pose.to_world(pose.to_local(p));
            assert!((back[0] - p[0]).abs() < 1e-9 && (back[1] - p[1]).abs() < 1e-9);
        }
    }

    #[test]
    fn relative_yaw_wraps() {
        let pose = Pose2::new(0.0, 0.0, 3.0);
        assert!((pose.relative_yaw(-3.0) - (std::f64::consts::TAU - 6.0)).abs() < 1e-12);
        assert_eq!(pose.relative_yaw(3.5), 3.5 - 3.0);
    }
}

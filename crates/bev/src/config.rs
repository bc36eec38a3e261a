//! What a BEV frame covers: size, resolution, and which semantic channels in which order.
//!
//! The semantic classes and their indices are SPEC §1 / thesis §3.3 (the thesis code's order). A
//! [`BevConfig`] may select any subset of them in any order (the world model uses 6 or 8 classes at
//! 64² or 96²); the renderer fills exactly the configured channels, frame channel `k` holding
//! `config.channels[k]`.

use serde::{Deserialize, Serialize};

use crate::error::{BevError, Result};

/// One semantic class of the BEV: the workspace's one channel table, defined in `tarmac-geom`.
pub use tarmac_geom::Channel;

/// The SPEC §1 frame height and width (pixels).
pub const DEFAULT_SIZE: usize = 192;
/// The SPEC §1 resolution (metres per pixel).
pub const DEFAULT_METERS_PER_PIXEL: f64 = 0.2;
/// Largest accepted height or width; bigger frames are almost certainly a unit mistake.
pub const MAX_SIZE: usize = 4096;

/// The geometry and channel layout of a BEV frame.
///
/// Pixel `(i, j)` (row `i` from the top, column `j` from the left) has its centre at
/// `fwd = (H − 0.5 − i)·res`, `left = (W/2 − 0.5 − j)·res` in the ego frame (SPEC §1): the ego
/// reference point is the midpoint of the bottom edge, the ego heads up the image, and the ego's
/// left is the image's left. The frame covers `H·res` metres ahead and `W·res/2` to each side.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BevConfig {
    /// Rows `H`.
    pub height: usize,
    /// Columns `W`.
    pub width: usize,
    /// Metres per pixel `res` (the same along both axes).
    pub meters_per_pixel: f64,
    /// The semantic class of each frame channel, in frame order; no duplicates.
    pub channels: Vec<Channel>,
}

impl Default for BevConfig {
    /// The SPEC §1 frame: all 12 classes, 192 × 192 at 0.2 m/px.
    fn default() -> Self {
        BevConfig {
            height: DEFAULT_SIZE,
            width: DEFAULT_SIZE,
            meters_per_pixel: DEFAULT_METERS_PER_PIXEL,
            channels: Channel::ALL.to_vec(),
        }
    }
}

impl BevConfig {
    /// A validated configuration (see [`BevConfig::validate`]).
    pub fn new(
        height: usize,
        width: usize,
        meters_per_pixel: f64,
        channels: Vec<Channel>,
    ) -> Result<BevConfig> {
        let config = BevConfig {
            height,
            width,
            meters_per_pixel,
            channels,
        };
        config.validate()?;
        Ok(config)
    }

    /// All 12 classes at `size × size`, keeping the SPEC coverage of 38.4 m (so 96² is 0.4 m/px
    /// and 64² is 0.6 m/px: lower resolutions come from the same renderer, not from resampling).
    pub fn full_at(size: usize) -> Result<BevConfig> {
        let res = DEFAULT_METERS_PER_PIXEL * (DEFAULT_SIZE as f64 / size.max(1) as f64);
        BevConfig::new(size, size, res, Channel::ALL.to_vec())
    }

    /// The world model's *simple* case (SPEC §3): road, lane markings, vehicles, green lights,
    /// red/yellow lights, offroad — 6 classes at `size × size` covering 38.4 m.
    pub fn world_model_simple(size: usize) -> Result<BevConfig> {
        let mut c = BevConfig::full_at(size)?;
        c.channels = vec![
            Channel::Road,
            Channel::LaneMarkings,
            Channel::Vehicles,
            Channel::GreenLights,
            Channel::RedYellowLights,
            Channel::Offroad,
        ];
        Ok(c)
    }

    /// The world model's *hard* case (SPEC §3): road, route lanes, other lanes, red/yellow lanes,
    /// green lanes, lane markings, vehicles, offroad — 8 classes at `size × size` covering 38.4 m.
    pub fn world_model_hard(size: usize) -> Result<BevConfig> {
        let mut c = BevConfig::full_at(size)?;
        c.channels = vec![
            Channel::Road,
            Channel::RouteLanes,
            Channel::OtherLanes,
            Channel::RedYellowLanes,
            Channel::GreenLanes,
            Channel::LaneMarkings,
            Channel::Vehicles,
            Channel::Offroad,
        ];
        Ok(c)
    }

    /// Checks sizes (1 ..= [`MAX_SIZE`]), the resolution (finite, > 0) and the channel list
    /// (non-empty, no duplicates).
    pub fn validate(&self) -> Result<()> {
        if self.height == 0 || self.width == 0 || self.height > MAX_SIZE || self.width > MAX_SIZE {
            return Err(BevError::Config(format!(
                "size {}×{} outside 1..={MAX_SIZE}",
                self.height, self.width
            )));
        }
        if !(self.meters_per_pixel.is_finite() && self.meters_per_pixel > 0.0) {
            return Err(BevError::Config(format!(
                "meters_per_pixel must be finite and > 0, got {}",
                self.meters_per_pixel
            )));
        }
        if self.channels.is_empty() {
            return Err(BevError::Config("no channels selected".into()));
        }
        let mut seen = [false; Channel::COUNT];
        for c in &self.channels {
            if std::mem::replace(&mut seen[c.index()], true) {
                return Err(BevError::Config(format!(
                    "channel '{}' listed twice",
                    c.name()
                )));
            }
        }
        Ok(())
    }

    /// Number of frame channels `C`.
    pub fn num_channels(&self) -> usize {
        self.channels.len()
    }

    /// The frame channel that holds class `channel`, if it is configured.
    pub fn slot(&self, channel: Channel) -> Option<usize> {
        self.channels.iter().position(|&c| c == channel)
    }

    /// For each class (by [`Channel::index`]), its frame channel if configured.
    pub fn slots(&self) -> [Option<usize>; Channel::COUNT] {
        let mut s = [None; Channel::COUNT];
        for (k, c) in self.channels.iter().enumerate() {
            s[c.index()] = Some(k);
        }
        s
    }

    /// Ego-frame coordinates `(fwd, left)` in metres of the centre of pixel `(i, j)` (SPEC §1).
    pub fn pixel_center(&self, i: usize, j: usize) -> (f64, f64) {
        tarmac_geom::pixel_center(self.height, self.width, self.meters_per_pixel, i, j)
    }

    /// Continuous pixel coordinates `(u, v)` of the ego-frame point `(fwd, left)`: `u` grows to the
    /// right (columns), `v` downwards (rows), and the centre of pixel `(i, j)` is `(j + 0.5, i + 0.5)`.
    pub fn ego_to_pixel(&self, fwd: f64, left: f64) -> (f64, f64) {
        tarmac_geom::ego_to_pixel(self.height, self.width, self.meters_per_pixel, fwd, left)
    }

    /// Metres covered ahead of the ego reference point (`H·res`).
    pub fn range_ahead(&self) -> f64 {
        self.height as f64 * self.meters_per_pixel
    }

    /// Metres covered to each side of the ego (`W·res/2`).
    pub fn half_width_m(&self) -> f64 {
        self.width as f64 * self.meters_per_pixel / 2.0
    }

    /// Radius around the ego reference point (m) that contains the whole frame: anything farther
    /// cannot touch a pixel, which the renderer uses to cull actors and map elements.
    pub fn bounding_radius(&self) -> f64 {
        self.range_ahead().hypot(self.half_width_m())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_spec() {
        let c = BevConfig::default();
        assert_eq!((c.height, c.width, c.num_channels()), (192, 192, 12));
        assert_eq!(c.meters_per_pixel, 0.2);
        assert!((c.range_ahead() - 38.4).abs() < 1e-12);
        for (k, ch) in Channel::ALL.iter().enumerate() {
            assert_eq!(ch.index(), k);
            assert_eq!(Channel::from_name(ch.name()), Some(*ch));
        }
    }

    #[test]
    fn pixel_center_follows_spec_and_inverts() {
        let c = BevConfig::default();
        // Bottom-centre pixels straddle the reference point.
        let (f, l) = c.pixel_center(191, 95);
        assert!((f - 0.1).abs() < 1e-12 && (l - 0.1).abs() < 1e-12);
        let (f, l) = c.pixel_center(191, 96);
        assert!((f - 0.1).abs() < 1e-12 && (l + 0.1).abs() < 1e-12);
        let (f, l) = c.pixel_center(0, 0);
        assert!((f - 38.3).abs() < 1e-9 && (l - 19.1).abs() < 1e-9);
        for (i, j) in [(0, 0), (10, 150), (191, 191)] {
            let (f, l) = c.pixel_center(i, j);
            let (u, v) = c.ego_to_pixel(f, l);
            assert!((u - (j as f64 + 0.5)).abs() < 1e-9 && (v - (i as f64 + 0.5)).abs() < 1e-9);
        }
    }

    #[test]
    fn world_model_layouts() {
        let s = BevConfig::world_model_simple(64).unwrap();
        assert_eq!(s.num_channels(), 6);
        assert!((s.range_ahead() - 38.4).abs() < 1e-9);
        let h = BevConfig::world_model_hard(96).unwrap();
        assert_eq!(h.num_channels(), 8);
        assert_eq!(h.meters_per_pixel, 0.4);
        assert_eq!(h.slot(Channel::Offroad), Some(7));
        assert_eq!(h.slot(Channel::Agent), None);
    }

    #[test]
    fn rejects_bad_configs() {
        assert!(BevConfig::new(0, 10, 0.2, vec![Channel::Road]).is_err());
        assert!(BevConfig::new(10, 10, f64::NAN, vec![Channel::Road]).is_err());
        assert!(BevConfig::new(10, 10, -1.0, vec![Channel::Road]).is_err());
        assert!(BevConfig::new(10, 10, 0.2, vec![]).is_err());
        assert!(BevConfig::new(10, 10, 0.2, vec![Channel::Road, Channel::Road]).is_err());
    }
}

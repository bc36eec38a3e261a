//! The world model's view of a running drive: every control step it takes the model's own
//! low-resolution frame from the driver's percept and keeps the last `N` with the ego poses they
//! were seen from, so that the model's context (re-projected into the current ego frame for an
//! ego-motion-compensated model) can be built at any step. The world predictor of the planners
//! ([`super::predict`]) and the policy network's world features ([`crate::policy`]) both read it.

use std::collections::VecDeque;

use burn::tensor::{Device, Tensor, TensorData};
use tarmac_bev::BevConfig;
use tarmac_cost::BevView;
use tarmac_drive::{DriveError, Percept};

use crate::world::data::reproject;

/// The last `N` frames of a drive at a world model's resolution and channels.
pub struct FrameHistory {
    config: BevConfig,
    context: usize,
    compensate: bool,
    /// The frames `[C, S, S]` (0/1) with the ego pose `(x, y, yaw)` each was rendered from,
    /// oldest first.
    frames: VecDeque<([f64; 3], Vec<f32>)>,
    scratch: Vec<f32>,
}

impl std::fmt::Debug for FrameHistory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameHistory")
            .field("context", &self.context)
            .field("frames", &self.frames.len())
            .finish_non_exhaustive()
    }
}

impl FrameHistory {
    /// A history of `context` frames rendered with `config`; with `compensate`, the context is
    /// re-projected into the newest frame's ego frame.
    pub fn new(config: BevConfig, context: usize, compensate: bool) -> Self {
        Self {
            config,
            context: context.max(1),
            compensate,
            frames: VecDeque::new(),
            scratch: Vec::new(),
        }
    }

    /// The frame configuration the history reads from the percept (the model's size, resolution
    /// and channels).
    pub fn config(&self) -> &BevConfig {
        &self.config
    }

    /// Appends the percept's frame of this history's configuration (dropping the oldest beyond
    /// `N`); the first percept of a new town clears the history. `false` when the percept has no
    /// such frame (the driver did not ask for it).
    pub fn observe(&mut self, percept: &Percept<'_>) -> Result<bool, DriveError> {
        if percept.new_map {
            self.frames.clear();
        }
        let Some(frame) = percept.frame(&self.config) else {
            return Ok(false);
        };
        let dense = frame.dense()?;
        let ego = percept.ego;
        self.push(
            [ego.x, ego.y, ego.yaw],
            dense.data().iter().map(|&b| f32::from(b != 0)).collect(),
        );
        Ok(true)
    }

    /// Appends a frame of another configuration (dropping the oldest beyond `N`): channels
    /// `channels` of `frame` (which must have this history's size and resolution), in model
    /// order, seen from `pose`. Saves a second render when the caller reads a frame with more
    /// channels anyway.
    pub fn push_from(&mut self, pose: [f64; 3], frame: &BevView<'_>, channels: &[usize]) {
        let plane = frame.height() * frame.width();
        let mut data = Vec::with_capacity(channels.len() * plane);
        for &c in channels {
            data.extend(frame.channel(c).iter().map(|&b| f32::from(b != 0)));
        }
        self.push(pose, data);
    }

    /// Appends `frame` seen from `pose`, dropping the oldest beyond `N`.
    fn push(&mut self, pose: [f64; 3], frame: Vec<f32>) {
        if self.frames.len() == self.context {
            self.frames.pop_front();
        }
        self.frames.push_back((pose, frame));
    }

    /// Forgets every frame (a new drive or map).
    pub fn clear(&mut self) {
        self.frames.clear();
    }

    /// The ego pose of the newest frame.
    pub fn newest_pose(&self) -> Option<[f64; 3]> {
        self.frames.back().map(|(p, _)| *p)
    }

    /// The model's context: `N` tensors `[1, C, S, S]`, oldest first, re-projected into the
    /// newest frame's ego frame when compensating. Too short a history at the start of an
    /// episode is filled with its oldest frame (the thesis's "fill the buffer with the same
    /// frame"). Empty before the first [`FrameHistory::observe`].
    pub fn context_tensors(&mut self, device: &Device) -> Vec<Tensor<4>> {
        let Some(now) = self.newest_pose() else {
            return Vec::new();
        };
        let (c, h, w) = (
            self.config.num_channels(),
            self.config.height,
            self.config.width,
        );
        let missing = self.context - self.frames.len();
        let mut out = Vec::with_capacity(self.context);
        for k in 0..self.context {
            let (pose, frame) = &self.frames[k.saturating_sub(missing)];
            let data = if self.compensate {
                self.scratch.resize(c * h * w, 0.0);
                reproject(
                    frame,
                    *pose,
                    now,
                    h,
                    w,
                    self.config.meters_per_pixel,
                    &mut self.scratch,
                );
                self.scratch.clone()
            } else {
                frame.clone()
            };
            out.push(Tensor::<4>::from_data(
                TensorData::new(data, [1, c, h, w]),
                device,
            ));
        }
        out
    }
}

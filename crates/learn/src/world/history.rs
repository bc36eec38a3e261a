//! The world model's view of a running simulation: every control step it renders the model's own
//! low-resolution frame of the simulator world and keeps the last `N` with the ego poses they were
//! seen from, so that the model's context (re-projected into the current ego frame for an
//! ego-motion-compensated model) can be built at any step. The world predictor of the planners
//! ([`super::predict`]) and the policy network's world features ([`crate::policy`]) both read it.

use std::collections::VecDeque;

use burn::tensor::{Device, Tensor, TensorData};
use tarmac_agents::AgentError;
use tarmac_agents::view::SimView;
use tarmac_bev::BevConfig;
use tarmac_cost::BevView;
use tarmac_sim::world::World as SimWorld;

use crate::world::data::reproject;

/// The last `N` frames of a drive at a world model's resolution and channels.
pub struct FrameHistory {
    config: BevConfig,
    context: usize,
    compensate: bool,
    view: Option<SimView>,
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
            view: None,
            frames: VecDeque::new(),
            scratch: Vec::new(),
        }
    }

    /// Renders the model's view of `world` and appends it (dropping the oldest beyond `N`); a
    /// new map clears the history. `false` without an ego.
    pub fn observe(&mut self, world: &SimWorld) -> Result<bool, AgentError> {
        let Some(ego) = world.ego_state() else {
            return Ok(false);
        };
        if !self.view.as_ref().is_some_and(|v| v.is_for(world.roads())) {
            self.view = Some(SimView::new(world.roads(), self.config.clone())?);
            self.frames.clear();
        }
        let Some(view) = self.view.as_mut() else {
            return Ok(false);
        };
        if !view.render(world, None)? {
            return Ok(false);
        }
        let dense = view.dense()?;
        let frame: Vec<f32> = dense.data().iter().map(|&b| f32::from(b != 0)).collect();
        if self.frames.len() == self.context {
            self.frames.pop_front();
        }
        self.frames.push_back(([ego.x, ego.y, ego.yaw], frame));
        Ok(true)
    }

    /// Appends a frame rendered elsewhere (dropping the oldest beyond `N`): channels
    /// `channels` of `frame` (which must have this history's size and resolution), in model
    /// order, seen from `pose`. Saves a second render when the caller draws a frame with more
    /// channels anyway.
    pub fn push_from(&mut self, pose: [f64; 3], frame: &BevView<'_>, channels: &[usize]) {
        let plane = frame.height() * frame.width();
        let mut data = Vec::with_capacity(channels.len() * plane);
        for &c in channels {
            data.extend(frame.channel(c).iter().map(|&b| f32::from(b != 0)));
        }
        if self.frames.len() == self.context {
            self.frames.pop_front();
        }
        self.frames.push_back((pose, data));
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

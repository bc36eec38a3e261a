//! The trained world model as the planners' world predictor (SPEC §5): every control step it
//! takes its own low-resolution frame from the planner's percept, keeps the last `N` frames with the
//! ego poses they were seen from, re-projects them into the current ego frame (the model must be
//! an ego-motion-compensated one, so its predictions are in the frame the cost places the
//! predicted ego poses in), rolls the model out over the planner's horizon drawing `z` from the
//! prior, and writes the cost's frames: the agent's current full-resolution frame with its
//! vehicles channel replaced by the upsampled predicted vehicles. Everything else stays the
//! current frame's exact 0.2 m raster: in the compensated frame the static world does not move
//! (the model's 0.6 m copy would only blur it), and the lights' state over the 0.5 s horizon is
//! better taken as it is now than from a prediction that may miss a red light (a first closed-loop
//! drive that also took the predicted light channels ran three red lights).
//!
//! A cost pixel is a vehicle where the model's output is above 0.5. For a model trained with the
//! vehicles' BCE positive weight `w` (10 in the shipped configurations) that is where the
//! probability the output stands for is above `1 / (1 + w)`: the planner keeps clear of vehicles
//! the model gives one chance in eleven, a margin on the safe side (`tarmac eval-world` scores the
//! outputs at the threshold where that probability is 0.5, see [`crate::world::eval`]).

use std::path::Path;

use burn::tensor::Device;
use tarmac_agents::{AgentError, WorldPredictor};
use tarmac_bev::{BevConfig, Channel};
use tarmac_cost::BevView;
use tarmac_drive::Percept;

use crate::error::{LearnError, Result};
use crate::world::data::reproject;
use crate::world::eval::rollout;
use crate::world::history::FrameHistory;
use crate::world::model::WorldModel;
use crate::world::train::WorldModelFile;

/// The channels taken from the model's prediction.
const DYNAMIC: [Channel; 1] = [Channel::Vehicles];

/// A world-model predictor for [`tarmac_agents::PlannerAgent::with_predictor`].
pub struct WorldModelPredictor {
    file: WorldModelFile,
    model: WorldModel,
    device: Device,
    /// The model's view of the drive.
    history: FrameHistory,
    /// `(model channel, cost channel)` of the dynamic channels the model predicts.
    replace: Vec<(usize, usize)>,
    /// Control steps so far (seeds the prior draws).
    steps: u64,
    seed: u64,
    scratch: Vec<f32>,
    /// Run the model every this many control steps (see [`WorldModelPredictor::with_refresh`]).
    refresh: usize,
    /// The last rollout: the ego pose it was made from, the control step, and its predicted
    /// frames `[C, S, S]` (probabilities), step 1 first.
    last: Option<([f64; 3], u64, Vec<Vec<f32>>)>,
}

impl std::fmt::Debug for WorldModelPredictor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorldModelPredictor")
            .field("model", &self.file.model)
            .finish_non_exhaustive()
    }
}

impl WorldModelPredictor {
    /// Loads the model in `dir` (see [`WorldModelFile::load`]); it must be ego-motion compensated
    /// and trained at the planner's rate (stride 1, 20 Hz). `seed` seeds the prior's draws.
    pub fn load(dir: &Path, seed: u64) -> Result<Self> {
        let device = crate::inference_device();
        let (file, model) = WorldModelFile::load(dir, &device)?;
        let bad = |message: String| LearnError::Model {
            path: dir.join("world.json"),
            message,
        };
        if !file.compensate {
            return Err(bad(
                "the planners need an ego-motion-compensated world model \
                 (predictions in the current ego frame); this one predicts in future ego frames"
                    .into(),
            ));
        }
        if file.stride != 1 {
            return Err(bad(format!(
                "the planners step at 20 Hz; this model predicts every {} frames",
                file.stride
            )));
        }
        let channels = file
            .model
            .channels
            .iter()
            .map(|n| Channel::from_name(n).ok_or_else(|| bad(format!("unknown channel `{n}`"))))
            .collect::<Result<Vec<_>>>()?;
        let replace = channels
            .iter()
            .enumerate()
            .filter(|(_, c)| DYNAMIC.contains(c))
            .map(|(k, c)| (k, c.index()))
            .collect();
        let s = file.model.size;
        let config = BevConfig::new(s, s, file.model.meters_per_pixel, channels)
            .map_err(|e| bad(e.to_string()))?;
        let history = FrameHistory::new(config, file.model.context, true);
        Ok(Self {
            file,
            model,
            device,
            history,
            replace,
            steps: 0,
            seed,
            scratch: Vec::new(),
            refresh: 1,
            last: None,
        })
    }

    /// Runs the model only every `refresh` control steps (≥ 1); in between, the last rollout is
    /// reused, advanced by the steps since it was made (its last frame held) and re-projected from
    /// the pose it was made at into the current ego frame. The planners step at 20 Hz, so
    /// `refresh = 2` predicts at 10 Hz and halves the predictor's cost.
    pub fn with_refresh(mut self, refresh: usize) -> Self {
        self.refresh = refresh.max(1);
        self
    }
}

impl WorldPredictor for WorldModelPredictor {
    fn frame(&self) -> Option<BevConfig> {
        Some(self.history.config().clone())
    }

    fn predict(
        &mut self,
        percept: &Percept<'_>,
        current: &BevView<'_>,
        horizon: usize,
        out: &mut Vec<u8>,
    ) -> std::result::Result<bool, AgentError> {
        if !self.history.observe(percept)? {
            return Ok(false);
        }
        let s = self.file.model.size;
        let c = self.file.model.num_channels();
        let Some(now) = self.history.newest_pose() else {
            return Ok(false);
        };
        let step = self.steps;
        self.steps += 1;
        let stale = self.last.as_ref().is_none_or(|(_, made, preds)| {
            step - made >= self.refresh as u64 || preds.len() < horizon
        });
        self.scratch.resize(c * s * s, 0.0);
        if stale {
            let frames = self.history.context_tensors(&self.device);
            let seed = self.seed ^ step.wrapping_mul(0x9e37_79b9_7f4a_7c15);
            let preds = rollout(&self.model, &frames, horizon, seed)
                .into_iter()
                .map(|p| p.to_data().try_to_vec::<f32>())
                .collect::<std::result::Result<Vec<_>, _>>()
                .map_err(|e| AgentError::Predictor(format!("prediction tensor: {e:?}")))?;
            self.last = Some((now, step, preds));
        }
        let Some((made_at, made, preds)) = self.last.as_ref() else {
            return Ok(false);
        };
        let age = (step - made) as usize;
        let (ch, h, w) = (current.channels(), current.height(), current.width());
        let plane = h * w;
        out.clear();
        for k in 0..horizon {
            let src = &preds[(k + age).min(preds.len() - 1)];
            let p: &[f32] = if age == 0 {
                src
            } else {
                reproject(
                    src,
                    *made_at,
                    now,
                    s,
                    s,
                    self.file.model.meters_per_pixel,
                    &mut self.scratch,
                );
                &self.scratch
            };
            let start = out.len();
            out.extend_from_slice(current.data());
            let frame = &mut out[start..start + ch * plane];
            for &(mk, ck) in &self.replace {
                if ck >= ch {
                    continue;
                }
                let dst = &mut frame[ck * plane..(ck + 1) * plane];
                // Both rasters cover the same ground (SPEC §1 geometry), so cost pixel (i, j)
                // lies in model pixel (i·S/H, j·S/W).
                for i in 0..h {
                    let mi = i * s / h;
                    for j in 0..w {
                        let mj = j * s / w;
                        dst[i * w + j] = u8::from(p[(mk * s + mi) * s + mj] > 0.5);
                    }
                }
            }
        }
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::data::WindowSpec;
    use crate::world::model::WorldModelConfig;
    use crate::world::train::{WORLD_MODEL_FORMAT, WorldTrainConfig};
    use std::sync::Arc;
    use tarmac_drive::{Perceiver, PerceptConfig};
    use tarmac_sim::agent::{Agent, Observation};
    use tarmac_sim::scenario::Scenario;
    use tarmac_sim::world::World as SimWorld;

    /// Writes an untrained model of `config` as a model directory.
    fn model_dir(tag: &str, compensate: bool) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("tarmac-predict-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = WorldModelConfig {
            channels: crate::world::train::Case::Simple.channels(),
            size: 64,
            meters_per_pixel: 0.6,
            context: 3,
            width: 4,
            latent: 2,
            persistence_logit: 0.0,
            transport: 0,
            motion_lag: 0,
            velocity_anchor: None,
        };
        let model = WorldModel::new(&cfg, &crate::inference_device(), 1).unwrap();
        let bytes = crate::train::model_to_safetensors_tagged(&model, WORLD_MODEL_FORMAT).unwrap();
        let spec = WindowSpec {
            context: 3,
            horizon: 10,
            stride: 1,
            channels: vec![],
            compensate,
        };
        crate::world::train::write_model_dir(
            &dir,
            &cfg,
            &WorldTrainConfig::default(),
            &spec,
            &bytes,
        )
        .unwrap();
        dir
    }

    /// The predictor writes `horizon` frames of the agent's frame shape, equal to the current frame
    /// except in the vehicles channel, for every step of a short drive (the first steps with a
    /// history shorter than N; every other step reusing the last rollout); a model that predicts
    /// in future ego frames is refused.
    #[test]
    fn predicts_full_frames_from_a_drive() {
        let xodr = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/maps/Town01.xodr");
        let town = crate::world::collect::TownMap::load("Town01", Path::new(xodr)).unwrap();
        let route = town.planner.sample_route(3, 100.0, 300.0).unwrap();
        let mut world = SimWorld::new(
            Arc::clone(&town.roads),
            &Scenario::default(),
            5,
            Some(route),
        )
        .unwrap();
        let dir = model_dir("ok", true);
        let mut predictor = WorldModelPredictor::load(&dir, 0).unwrap().with_refresh(2);
        let mut config = PerceptConfig::default();
        config.request(predictor.frame().expect("the model's frame"));
        let mut perceiver = Perceiver::new(config).unwrap();
        let mut out = Vec::new();
        let mut expert = tarmac_sim::expert::Expert::new();
        for _ in 0..5 {
            let obs = Observation::of(&world).unwrap();
            let percept = perceiver.perceive(&obs).unwrap().expect("an ego");
            let current = percept.main().dense().unwrap();
            assert!(predictor.predict(&percept, &current, 10, &mut out).unwrap());
            let n = current.data().len();
            assert_eq!(out.len(), 10 * n);
            let plane = current.height() * current.width();
            let vehicles = Channel::Vehicles.index();
            for f in out.chunks_exact(n) {
                for c in 0..current.channels() {
                    if c != vehicles {
                        assert!(
                            f[c * plane..(c + 1) * plane]
                                == current.data()[c * plane..(c + 1) * plane]
                        );
                    }
                }
                assert!(f.iter().all(|&b| b <= 1));
            }
            let control = expert.act(&obs);
            world.step(control);
        }
        let plain = model_dir("plain", false);
        let err = WorldModelPredictor::load(&plain, 0)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("compensated") && err.contains("world.json"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).ok();
        std::fs::remove_dir_all(&plain).ok();
    }
}

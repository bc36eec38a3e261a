//! The policy's training samples: expert frames of a world dataset (`tarmac collect world`) with
//! what the *frozen* world model makes of them (thesis §5.2.3: "the ego forward model and the world
//! forward model are frozen").
//!
//! A sample is frame `t` of an episode with `N` context frames before it and `T` frames after it:
//! - the world model's past-encoder features over the `N` context frames (ego-motion compensated,
//!   the model's channels), pooled over a coarse grid of cells — the policy's `f_world`;
//! - the world model's predicted vehicles for steps `1..T` (its prior rollout, thresholded at 0.5
//!   like the planners' world predictor), the world the cost is evaluated against;
//! - the cost's weighted map of everything else, from frame `t`'s 12 channels: `Σ_k W_k·M_k` over
//!   the classes other than vehicles, with the planner agents' situational weight set for the
//!   frame (`tarmac_drive::RouteSituationalWeights`, classified on the frame and the recorded
//!   target), and the set's vehicle, target and jerk weights;
//! - ego speed, the recorded route target in the ego frame with its desired speed, the radar
//!   proximities, and the expert's actions `a_t … a_{t+T−1}` (the BC term of eq. 5.16).
//!
//! **Pixel area.** The cost's class weights are per pixel of SPEC §1's 0.2 m raster; a dataset
//! at `r` m/px has `(r/0.2)²` times fewer pixels under the same heatmap, so its maps are scaled by
//! that factor and the cost is the same function of the world at any resolution.
//!
//! Building runs the world model over every sample (a few minutes for a 30k-frame set on one
//! core), so the result is cached beside the dataset (`policy-cache/`), keyed on the dataset's
//! manifest, the world model's weights and the sample settings.

use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use ndarray::{Array1, Array2, Array3};
use ndarray_npy::NpzWriter;
use serde::{Deserialize, Serialize};
use tarmac_agents::AgentConfig;
use tarmac_bev::{BevConfig, Channel};
use tarmac_cost::{BevView, Situation, WeightContext};
use tarmac_drive::{RouteSituationalWeights, target_in_ego_frame};
use tarmac_sim::world::EgoState;

use crate::atomic::write_atomic;
use crate::data::Split;
use crate::error::{LearnError, Result};
use crate::policy::net::radar_proximity;
use crate::train::fnv1a;
use crate::world::data::{
    RADAR_BEAMS, WindowSpec, WorldDataset, WorldEpisode, WorldWindow, fill_window,
};
use crate::world::eval::rollout;
use crate::world::model::WorldModel;
use crate::world::train::{WorldModelFile, channel_indices};

/// Format tag of a cached sample file.
const CACHE_FORMAT: &str = "tarmac.policy-samples.v1";

/// Samples evaluated by the world model at once.
const BATCH: usize = 16;

/// What samples are taken and how (part of the policy's training configuration).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SampleConfig {
    /// Unroll horizon `T` (10, the planners' 0.5 s).
    pub horizon: usize,
    /// A sample every this many frames of an episode (neighbouring frames are nearly the same).
    pub every: usize,
    /// Seed of the world model's prior draws.
    pub seed: u64,
    /// The world features are the past encoder's map averaged over a `feature_grid²` grid of
    /// cells (2: quadrants of 19.2 m on a 38.4 m frame; 1: one global average). A 4 × 4 grid
    /// (1,024 features from 4.5k samples) overfitted: validation BC error 0.70 against 0.47.
    pub feature_grid: usize,
}

impl Default for SampleConfig {
    fn default() -> Self {
        Self {
            horizon: 10,
            every: 4,
            seed: 0,
            feature_grid: 2,
        }
    }
}

/// The samples of one split, in flat arrays (see the module docs; `n` samples, `T` steps, `P`
/// pixels, `F` features).
#[derive(Debug, Clone, PartialEq)]
pub struct PolicySamples {
    /// Frame rows and columns.
    pub size: [usize; 2],
    /// Metres per pixel.
    pub meters_per_pixel: f64,
    /// Horizon `T`.
    pub horizon: usize,
    /// Number of world features `F`.
    pub features_dim: usize,
    /// `[n, F]` world features.
    pub features: Vec<f32>,
    /// `[n, 8]` radar proximities.
    pub radar: Vec<f32>,
    /// `[n]` ego speed (m/s).
    pub speed: Vec<f32>,
    /// `[n, 4]` target `x, y, yaw` in the ego frame and `v_des`.
    pub target: Vec<f32>,
    /// `[n, T, 2]` the expert's actions.
    pub expert: Vec<f32>,
    /// `[n, P]` the weighted map without vehicles (area-scaled).
    pub static_map: Vec<f32>,
    /// `[n, T, P]` the predicted vehicles (0/1).
    pub vehicles: Vec<u8>,
    /// `[n, 5]` weights: vehicles (area-scaled), target location, target yaw, acc jerk, steer
    /// jerk.
    pub weights: Vec<f32>,
    /// `[n]` situation (0 drive, 1 stop at red, 2 turn).
    pub situation: Vec<u8>,
    /// `[n]` whether the ego turns at the frame.
    pub turning: Vec<bool>,
}

impl PolicySamples {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.speed.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Pixels per frame.
    pub fn pixels(&self) -> usize {
        self.size[0] * self.size[1]
    }

    fn empty(size: [usize; 2], res: f64, horizon: usize, features_dim: usize) -> Self {
        Self {
            size,
            meters_per_pixel: res,
            horizon,
            features_dim,
            features: Vec::new(),
            radar: Vec::new(),
            speed: Vec::new(),
            target: Vec::new(),
            expert: Vec::new(),
            static_map: Vec::new(),
            vehicles: Vec::new(),
            weights: Vec::new(),
            situation: Vec::new(),
            turning: Vec::new(),
        }
    }

    /// Writes the samples as `.npz` (arrays named as the fields), atomically.
    pub fn write_npz(&self, path: &Path) -> Result<()> {
        let err = |e: ndarray_npy::WriteNpzError| LearnError::NpzWrite {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let shape_err = |e: ndarray::ShapeError| LearnError::NpzWrite {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let (n, t, p, f) = (self.len(), self.horizon, self.pixels(), self.features_dim);
        let mut w = NpzWriter::new(std::io::Cursor::new(Vec::new()));
        let meta: Array1<f64> = Array1::from(vec![
            self.size[0] as f64,
            self.size[1] as f64,
            self.meters_per_pixel,
            t as f64,
            f as f64,
        ]);
        w.add_array("meta", &meta).map_err(err)?;
        let a2 = |v: &[f32], c: usize| Array2::from_shape_vec((n, c), v.to_vec());
        w.add_array("features", &a2(&self.features, f).map_err(shape_err)?)
            .map_err(err)?;
        w.add_array("radar", &a2(&self.radar, RADAR_BEAMS).map_err(shape_err)?)
            .map_err(err)?;
        w.add_array("speed", &Array1::from(self.speed.clone()))
            .map_err(err)?;
        w.add_array("target", &a2(&self.target, 4).map_err(shape_err)?)
            .map_err(err)?;
        w.add_array(
            "expert",
            &Array3::from_shape_vec((n, t, 2), self.expert.clone()).map_err(shape_err)?,
        )
        .map_err(err)?;
        w.add_array("static_map", &a2(&self.static_map, p).map_err(shape_err)?)
            .map_err(err)?;
        w.add_array(
            "vehicles",
            &Array3::from_shape_vec((n, t, p), self.vehicles.clone()).map_err(shape_err)?,
        )
        .map_err(err)?;
        w.add_array("weights", &a2(&self.weights, 5).map_err(shape_err)?)
            .map_err(err)?;
        w.add_array("situation", &Array1::from(self.situation.clone()))
            .map_err(err)?;
        let turning: Array1<u8> = self.turning.iter().map(|&b| u8::from(b)).collect();
        w.add_array("turning", &turning).map_err(err)?;
        let bytes = w.finish().map_err(err)?.into_inner();
        write_atomic(path, &bytes)
    }

    /// Reads samples written by [`PolicySamples::write_npz`], checking every shape.
    pub fn read_npz(path: &Path) -> Result<Self> {
        let mut npz = crate::npz::open(path)?;
        let read_err = |name: &str, e: ndarray_npy::ReadNpzError| LearnError::NpzRead {
            path: path.to_path_buf(),
            what: format!("npz array `{name}`"),
            message: e.to_string(),
        };
        macro_rules! read {
            ($name:literal, $t:ty, $d:ty) => {
                npz.by_name::<ndarray::OwnedRepr<$t>, $d>($name)
                    .map_err(|e| read_err($name, e))?
            };
        }
        let meta = read!("meta", f64, ndarray::Ix1);
        let bad = |array: &str, message: String| LearnError::BadShape {
            path: path.to_path_buf(),
            array: array.into(),
            message,
        };
        if meta.len() != 5 {
            return Err(bad(
                "meta",
                format!("expected 5 numbers, found {}", meta.len()),
            ));
        }
        let mut s = Self::empty(
            [meta[0] as usize, meta[1] as usize],
            meta[2],
            meta[3] as usize,
            meta[4] as usize,
        );
        let flat2 = |a: Array2<f32>| a.into_raw_vec_and_offset().0;
        s.features = flat2(read!("features", f32, ndarray::Ix2));
        s.radar = flat2(read!("radar", f32, ndarray::Ix2));
        s.speed = read!("speed", f32, ndarray::Ix1).to_vec();
        s.target = flat2(read!("target", f32, ndarray::Ix2));
        s.expert = read!("expert", f32, ndarray::Ix3)
            .into_raw_vec_and_offset()
            .0;
        s.static_map = flat2(read!("static_map", f32, ndarray::Ix2));
        s.vehicles = read!("vehicles", u8, ndarray::Ix3)
            .into_raw_vec_and_offset()
            .0;
        s.weights = flat2(read!("weights", f32, ndarray::Ix2));
        s.situation = read!("situation", u8, ndarray::Ix1).to_vec();
        s.turning = read!("turning", u8, ndarray::Ix1)
            .iter()
            .map(|&b| b != 0)
            .collect();
        let (n, t, p, f) = (s.len(), s.horizon, s.pixels(), s.features_dim);
        for (name, len, want) in [
            ("features", s.features.len(), n * f),
            ("radar", s.radar.len(), n * RADAR_BEAMS),
            ("target", s.target.len(), n * 4),
            ("expert", s.expert.len(), n * t * 2),
            ("static_map", s.static_map.len(), n * p),
            ("vehicles", s.vehicles.len(), n * t * p),
            ("weights", s.weights.len(), n * 5),
            ("situation", s.situation.len(), n),
            ("turning", s.turning.len(), n),
        ] {
            if len != want {
                return Err(bad(name, format!("expected {want} values, found {len}")));
            }
        }
        Ok(s)
    }

    /// The samples at `idx` as tensors on `device` (one batch).
    pub fn batch(&self, idx: &[usize], device: &Device) -> SampleBatch {
        let (t, p, f) = (self.horizon, self.pixels(), self.features_dim);
        let b = idx.len();
        let gather = |v: &[f32], w: usize| -> Vec<f32> {
            let mut out = Vec::with_capacity(b * w);
            for &i in idx {
                out.extend_from_slice(&v[i * w..(i + 1) * w]);
            }
            out
        };
        let t2 = |v: Vec<f32>, w: usize| Tensor::<2>::from_data(TensorData::new(v, [b, w]), device);
        let speed = gather(&self.speed, 1);
        let start: Vec<f32> = speed.iter().flat_map(|&v| [0.0, 0.0, 0.0, v]).collect();
        let mut maps = Vec::with_capacity(t);
        let statics = gather(&self.static_map, p);
        for k in 0..t {
            let mut m = statics.clone();
            for (row, &i) in idx.iter().enumerate() {
                let w_veh = self.weights[i * 5];
                let veh = &self.vehicles[(i * t + k) * p..(i * t + k + 1) * p];
                for (dst, &v) in m[row * p..(row + 1) * p].iter_mut().zip(veh) {
                    if v != 0 {
                        *dst += w_veh;
                    }
                }
            }
            maps.push(t2(m, p));
        }
        let situation: Vec<f32> = idx
            .iter()
            .flat_map(|&i| {
                let mut one = [0.0f32; 3];
                one[usize::from(self.situation[i].min(2))] = 1.0;
                one
            })
            .collect();
        SampleBatch {
            start: t2(start, 4),
            target: t2(gather(&self.target, 4), 4),
            situation: t2(situation, 3),
            radar: t2(gather(&self.radar, RADAR_BEAMS), RADAR_BEAMS),
            features: t2(gather(&self.features, f), f),
            expert: Tensor::<3>::from_data(
                TensorData::new(gather(&self.expert, t * 2), [b, t, 2]),
                device,
            ),
            maps,
            weights: t2(gather(&self.weights, 5), 5),
        }
    }
}

/// One batch of samples as tensors.
#[derive(Debug, Clone)]
pub struct SampleBatch {
    /// `[B, 4]` start states `(0, 0, 0, v)`.
    pub start: Tensor<2>,
    /// `[B, 4]` targets (`x, y, yaw, v_des`).
    pub target: Tensor<2>,
    /// `[B, 3]` the situation one-hot (drive, stop at red, turn).
    pub situation: Tensor<2>,
    /// `[B, 8]` radar proximities.
    pub radar: Tensor<2>,
    /// `[B, F]` world features.
    pub features: Tensor<2>,
    /// `[B, T, 2]` expert actions.
    pub expert: Tensor<3>,
    /// `T` weighted maps `[B, P]` (static part plus weighted predicted vehicles).
    pub maps: Vec<Tensor<2>>,
    /// `[B, 5]` weights (vehicles, location, yaw, acc jerk, steer jerk).
    pub weights: Tensor<2>,
}

/// Checks that `ds` can give policy samples with the world model of `file`: targets recorded,
/// the cost's 12 channels in SPEC order, frames of the model's size and resolution, a
/// compensated 20 Hz model.
fn check_inputs(
    ds: &WorldDataset,
    dir: &Path,
    file: &WorldModelFile,
    model_dir: &Path,
) -> Result<()> {
    let cfg = |message: String| LearnError::Config {
        path: dir.to_path_buf(),
        message,
    };
    if let Some(i) = ds.episodes.iter().position(|e| e.target.is_none()) {
        return Err(cfg(format!(
            "episode {} (`{}`) has no `target` array (collected before the policy network \
             existed): collect the data again with `tarmac collect world`",
            i, ds.manifest.episodes[i].file
        )));
    }
    let want: Vec<&str> = Channel::ALL.iter().map(|c| c.name()).collect();
    if ds.channel_names() != want.as_slice() {
        return Err(cfg(format!(
            "the cost needs the 12 BEV channels in SPEC order ({}), the dataset has {}",
            want.join(", "),
            ds.channel_names().join(", ")
        )));
    }
    let f = &ds.manifest.frame;
    let m = &file.model;
    if f.height != m.size
        || f.width != m.size
        || (f.meters_per_pixel - m.meters_per_pixel).abs() > 1e-9
    {
        return Err(LearnError::Model {
            path: model_dir.join("world.json"),
            message: format!(
                "the world model sees {}×{} at {} m/px, the dataset's frames are {}×{} at {} m/px",
                m.size, m.size, m.meters_per_pixel, f.height, f.width, f.meters_per_pixel
            ),
        });
    }
    if !file.compensate || file.stride != 1 {
        return Err(LearnError::Model {
            path: model_dir.join("world.json"),
            message: "the policy needs an ego-motion-compensated 20 Hz world model (stride 1), \
                      like the planners' world predictor"
                .into(),
        });
    }
    Ok(())
}

/// The cache file of the samples of `split` of the dataset in `dir` for the world model in
/// `model_dir` and `config`.
fn cache_path(
    ds: &WorldDataset,
    dir: &Path,
    file: &WorldModelFile,
    split: Split,
    config: &SampleConfig,
) -> Result<PathBuf> {
    // Keyed by content, not by the manifest alone: an episode whose actions or frames changed
    // under an unchanged manifest must not reuse samples built from its old content.
    let episodes: Vec<String> = ds
        .episodes
        .iter()
        .map(WorldEpisode::content_fnv1a)
        .collect();
    let key = serde_json::json!({
        "format": CACHE_FORMAT,
        "manifest": ds.manifest,
        "episodes_fnv1a": episodes,
        "world_model": file.weights_fnv1a,
        "samples": config,
        "split": split,
    });
    let bytes = serde_json::to_vec(&key).map_err(|e| LearnError::Json {
        path: dir.join("manifest.json"),
        cause: e,
    })?;
    Ok(dir
        .join("policy-cache")
        .join(format!("{split:?}-{}.npz", fnv1a(&bytes)).to_lowercase()))
}

/// The samples of `split`: read from the cache when present, else built (reporting `done`,
/// `total` to `progress`) and cached.
pub fn load_or_build(
    ds: &WorldDataset,
    dir: &Path,
    model_dir: &Path,
    split: Split,
    config: &SampleConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<PolicySamples> {
    let device = crate::inference_device();
    let (file, model) = WorldModelFile::load(model_dir, &device)?;
    check_inputs(ds, dir, &file, model_dir)?;
    let path = cache_path(ds, dir, &file, split, config)?;
    if path.is_file() {
        return PolicySamples::read_npz(&path);
    }
    let samples = build(ds, dir, &file, &model, split, config, &device, progress)?;
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| LearnError::io(parent, e))?;
    }
    samples.write_npz(&path)?;
    Ok(samples)
}

/// The sample frames of `split`: `(episode, t)` with `N − 1 ≤ t` and `t + T ≤ len − 1`, every
/// `config.every` frames.
fn sample_frames(
    ds: &WorldDataset,
    split: Split,
    n: usize,
    config: &SampleConfig,
) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for e in ds.split(split) {
        let len = ds.episodes[e].len();
        if len < n + config.horizon {
            continue;
        }
        let mut t = n - 1;
        while t + config.horizon < len {
            out.push((e, t));
            t += config.every.max(1);
        }
    }
    out
}

#[allow(clippy::too_many_arguments)]
fn build(
    ds: &WorldDataset,
    dir: &Path,
    file: &WorldModelFile,
    model: &WorldModel,
    split: Split,
    config: &SampleConfig,
    device: &Device,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<PolicySamples> {
    let m = &file.model;
    let (n, s, c) = (m.context, m.size, m.num_channels());
    let t_max = config.horizon;
    let res = m.meters_per_pixel;
    let p = s * s;
    let spec = WindowSpec {
        context: n,
        horizon: 0,
        stride: 1,
        channels: channel_indices(ds, &m.channels, dir)?,
        compensate: true,
    };
    let vehicles_slot = m
        .channels
        .iter()
        .position(|name| name == Channel::Vehicles.name())
        .ok_or_else(|| LearnError::Model {
            path: dir.join("world.json"),
            message: "the world model does not predict the vehicles channel".into(),
        })?;
    let rule = RouteSituationalWeights {
        sets: AgentConfig::default_weights(),
    };
    let area = (res / BevConfig::default().meters_per_pixel).powi(2);
    let frames = sample_frames(ds, split, n, config);
    let g = config.feature_grid.max(1);
    let mut out = PolicySamples::empty([s, s], res, t_max, 4 * m.width * g * g);
    let mut window = vec![0.0f32; n * c * p];
    let mut dense = vec![0u8; Channel::ALL.len() * p];
    let mut plane = vec![0.0f32; p];
    for (chunk_no, chunk) in frames.chunks(BATCH).enumerate() {
        let b = chunk.len();
        // Context tensors: per context frame, the batch's frames.
        let mut per_frame = vec![Vec::with_capacity(b * c * p); n];
        for &(e, t) in chunk {
            let w = WorldWindow {
                episode: e,
                start: t + 1 - n,
                turning: false,
            };
            fill_window(ds, &w, &spec, &mut window);
            for (k, f) in window.chunks_exact(c * p).enumerate() {
                per_frame[k].extend_from_slice(f);
            }
        }
        let context: Vec<Tensor<4>> = per_frame
            .into_iter()
            .map(|v| Tensor::<4>::from_data(TensorData::new(v, [b, c, s, s]), device))
            .collect();
        let features = model
            .past_features(&model.context(&context), config.feature_grid)
            .to_data()
            .try_to_vec::<f32>()
            .map_err(|e| LearnError::Model {
                path: dir.join("world.json"),
                message: format!("feature tensor: {e:?}"),
            })?;
        out.features.extend_from_slice(&features);
        let seed = config.seed ^ (chunk_no as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        let preds: Vec<Vec<f32>> = rollout(model, &context, t_max, seed)
            .into_iter()
            .map(|t| t.to_data().try_to_vec::<f32>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| LearnError::Model {
                path: dir.join("world.json"),
                message: format!("prediction tensor: {e:?}"),
            })?;
        for (row, &(e, t)) in chunk.iter().enumerate() {
            let ep = &ds.episodes[e];
            let slot = (row * c + vehicles_slot) * p;
            for pred in &preds {
                let src = &pred[slot..slot + p];
                out.vehicles.extend(src.iter().map(|&q| u8::from(q > 0.5)));
            }
            for ch in 0..Channel::ALL.len() {
                ep.unpack_channel(t, ch, &mut plane);
                for (d, &v) in dense[ch * p..(ch + 1) * p].iter_mut().zip(&plane) {
                    *d = u8::from(v != 0.0);
                }
            }
            let [x, y, yaw, v] = [0, 1, 2, 3].map(|j| ep.ego[[t, j]]);
            let tw = ep.target.as_ref().expect("checked by check_inputs");
            let [tx, ty, tyaw, v_des] = [0, 1, 2, 3].map(|j| tw[[t, j]]);
            let ego = EgoState { x, y, yaw, v };
            let target = target_in_ego_frame(&ego, [tx, ty, tyaw]);
            let state = [0.0, 0.0, 0.0, v.max(0.0)];
            let view = BevView::new(&dense, Channel::ALL.len(), s, s, res).map_err(|e| {
                LearnError::Config {
                    path: dir.to_path_buf(),
                    message: e.to_string(),
                }
            })?;
            let situation = rule.classify(&WeightContext {
                state: &state,
                frame: &view,
                target: &target,
            });
            let set = rule.sets.set(situation);
            let start = out.static_map.len();
            out.static_map.resize(start + p, 0.0);
            let map = &mut out.static_map[start..];
            for (k, &wk) in set.class.iter().enumerate() {
                if k == Channel::Vehicles.index() || wk == 0.0 {
                    continue;
                }
                for (px, &b) in map.iter_mut().zip(view.channel(k)) {
                    if b != 0 {
                        *px += (wk * area) as f32;
                    }
                }
            }
            out.weights.extend_from_slice(&[
                (set.class[Channel::Vehicles.index()] * area) as f32,
                set.location as f32,
                set.yaw as f32,
                set.acc_jerk as f32,
                set.steer_jerk as f32,
            ]);
            out.situation.push(match situation {
                Situation::Drive => 0,
                Situation::StopAtRed => 1,
                Situation::Turn => 2,
            });
            out.speed.push(v as f32);
            out.target.extend_from_slice(&[
                target.x as f32,
                target.y as f32,
                target.yaw.unwrap_or(0.0) as f32,
                v_des as f32,
            ]);
            out.radar
                .extend((0..RADAR_BEAMS).map(|j| radar_proximity(f64::from(ep.radar[[t, j]]))));
            for k in 0..t_max {
                out.expert.push(ep.actions[[t + k, 0]] as f32);
                out.expert.push(ep.actions[[t + k, 1]] as f32);
            }
            out.turning.push(ep.turning[t]);
        }
        progress(out.len(), frames.len());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::train::tests::{dataset, tiny_world_model, tmpdir};

    /// An episode whose actions changed under an unchanged manifest gets another cache file, so
    /// `train policy` rebuilds its samples instead of reusing stale ones.
    #[test]
    fn the_cache_is_keyed_by_episode_content_not_the_manifest() {
        let root = tmpdir("cache-key");
        tiny_world_model(&root);
        let (file, _) = WorldModelFile::load(&root, &crate::inference_device()).unwrap();
        let config = SampleConfig::default();
        let key = |ds: &WorldDataset| cache_path(ds, &root, &file, Split::Train, &config).unwrap();
        let mut changed = dataset(true);
        changed.episodes[0].actions[[3, 0]] = -0.9;
        assert_eq!(changed.manifest, dataset(true).manifest);
        assert_eq!(key(&dataset(true)), key(&dataset(true)));
        assert_ne!(key(&changed), key(&dataset(true)));
        std::fs::remove_dir_all(&root).ok();
    }
}

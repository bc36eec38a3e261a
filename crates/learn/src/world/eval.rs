//! Evaluating a world model the thesis's way (§4.3.2, Appendix A.1): per-class IoU, precision,
//! recall and F1 over a prediction horizon, the model running on its own predictions and drawing
//! `z` from its prior, split into straight and turning windows; and the picture of Fig. 4.6.
//!
//! A predicted pixel is on when the model's output is above 0.5, as in the thesis
//! ([`Threshold::Half`]), or, with [`Threshold::Calibrated`], when the probability it stands for
//! is: a channel trained with a positive weight `w` in its BCE learns the odds of the weighted
//! likelihood, `w` times the true odds, so its output `p` stands for `p / (w − (w − 1)·p)` and the
//! threshold on `p` is `w / (1 + w)` ([`decision_thresholds`]). For each class and horizon step the
//! true/false positives and false negatives are summed over all evaluated windows; a step's IoU is
//! `TP / (TP + FP + FN)` and the reported IoU is its mean over the horizon's steps (thesis eq. 4.23);
//! precision, recall and F1 likewise.
//!
//! In the ego-motion-compensated mode a future frame re-projected into the current ego frame does
//! not cover all of it (where the future ego did not look, every channel is 0); those pixels are
//! left out of the counts (a covered pixel is road or offroad, so coverage is read off those two
//! channels of the true frame when the model has both).

use std::path::Path;

use burn::tensor::{Device, Tensor};
use image::RgbImage;
use serde::{Deserialize, Serialize};
use tarmac_bev::Channel;
use tarmac_bev::legend::{PAINT_ORDER, color, upscale};

use crate::data::Split;
use crate::error::{LearnError, Result};
use crate::world::data::{WindowSpec, WorldDataset, WorldWindow, coverage_channels, world_windows};
use crate::world::model::{WorldModel, probabilities};
use crate::world::motion::ConstantVelocity;
use crate::world::train::{WorldModelFile, batch_frames, channel_indices, normal_eps, spread};

/// Metrics of one class.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ClassMetrics {
    /// Mean IoU over the horizon.
    pub iou: f64,
    /// Mean precision over the horizon.
    pub precision: f64,
    /// Mean recall over the horizon.
    pub recall: f64,
    /// Mean F1 over the horizon.
    pub f1: f64,
}

/// The metrics of one model on one group of windows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupMetrics {
    /// `all`, `straight` or `turning`.
    pub group: String,
    /// Windows evaluated.
    pub windows: usize,
    /// Per class, in the model's channel order.
    pub classes: Vec<(String, ClassMetrics)>,
}

/// What produces the predicted frames of an evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Predictor {
    /// The world model, rolled out on its own predictions with `z` from its prior.
    Model,
    /// The persistence baseline: the newest context frame repeated over the horizon, on the model's
    /// own windows (channels, N, rate, mode), so the two rows compare like for like.
    LastFrame,
    /// The constant-velocity baseline ([`crate::world::motion`]): every vehicle blob of the
    /// newest context frame tracked back frame by frame (up to 0.95 s) and moved on at that
    /// velocity, the rest of the newest frame repeated; on the model's own windows like
    /// [`Predictor::LastFrame`].
    ConstantVelocity,
}

/// Where a predicted pixel is on (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Threshold {
    /// The output above 0.5 (the thesis's reading).
    Half,
    /// The output above `w / (1 + w)` for the channel's BCE positive weight `w`.
    Calibrated,
}

impl Threshold {
    /// The per-channel thresholds on the outputs of a model of `channels` trained with
    /// `pos_weight`.
    pub fn per_channel(
        self,
        channels: &[String],
        pos_weight: &std::collections::BTreeMap<String, f32>,
    ) -> Vec<f32> {
        match self {
            Threshold::Half => vec![0.5; channels.len()],
            Threshold::Calibrated => decision_thresholds(channels, pos_weight),
        }
    }
}

/// The evaluation of one model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldEvalReport {
    /// The model's directory.
    pub model: String,
    /// The model itself or the persistence baseline on its windows.
    pub predictor: Predictor,
    /// How its outputs were read.
    pub threshold: Threshold,
    /// `simple` or `hard` (from the model's channels), for the table.
    pub case: String,
    /// Context horizon N.
    pub context: usize,
    /// Training horizon T.
    pub train_horizon: usize,
    /// Evaluated horizon.
    pub horizon: usize,
    /// Whether the model predicts ego-motion compensated frames.
    pub compensate: bool,
    /// The model's decoder: [`crate::world::model::WorldModelConfig::persistence_logit`] (0: the
    /// thesis's decoder) …
    pub persistence_logit: f64,
    /// … [`crate::world::model::WorldModelConfig::transport`] (0: none) …
    pub transport: usize,
    /// … [`crate::world::model::WorldModelConfig::motion_lag`] (0: none) …
    pub motion_lag: usize,
    /// … and whether it is anchored at the constant-velocity extrapolation
    /// ([`crate::world::model::WorldModelConfig::velocity_anchor`]).
    #[serde(default)]
    pub velocity_anchor: bool,
    /// Frame side and resolution.
    pub size: usize,
    /// Metres per pixel.
    pub meters_per_pixel: f64,
    /// All windows, straight ones, turning ones.
    pub groups: Vec<GroupMetrics>,
}

/// Per class and step: TP, FP, FN.
#[derive(Clone)]
struct Counts {
    c: usize,
    t: usize,
    v: Vec<[u64; 3]>,
}

impl Counts {
    fn new(c: usize, t: usize) -> Self {
        Self {
            c,
            t,
            v: vec![[0; 3]; c * t],
        }
    }

    fn metrics(&self) -> Vec<ClassMetrics> {
        (0..self.c)
            .map(|k| {
                let mut m = ClassMetrics::default();
                for s in 0..self.t {
                    let [tp, fp, fn_] = self.v[k * self.t + s].map(|x| x as f64);
                    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };
                    let p = ratio(tp, tp + fp);
                    let r = ratio(tp, tp + fn_);
                    m.iou += ratio(tp, tp + fp + fn_);
                    m.precision += p;
                    m.recall += r;
                    m.f1 += ratio(2.0 * p * r, p + r);
                }
                let n = self.t as f64;
                ClassMetrics {
                    iou: m.iou / n,
                    precision: m.precision / n,
                    recall: m.recall / n,
                    f1: m.f1 / n,
                }
            })
            .collect()
    }
}

fn to_vec(t: Tensor<4>) -> Vec<f32> {
    t.to_data().try_to_vec::<f32>().unwrap_or_default()
}

/// Rolls `model` out over a batch: context frames in, `horizon` predicted frames (probabilities)
/// out, `z` from the prior with draws from a generator seeded by `seed`.
pub fn rollout(
    model: &WorldModel,
    context: &[Tensor<4>],
    horizon: usize,
    seed: u64,
) -> Vec<Tensor<4>> {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let device = context[0].device();
    let mut ctx = model.context(context);
    let mut out = Vec::with_capacity(horizon);
    for _ in 0..horizon {
        let past = model.past(&ctx);
        let prior = model.prior(&past);
        let eps = normal_eps(&mut rng, prior.mean.dims(), &device);
        let z = prior.sample(eps);
        let p = probabilities(model.decode(past, z, &ctx));
        model.push(&mut ctx, p.clone());
        out.push(p);
    }
    out
}

/// Per channel of `channels`, the output above which a pixel is predicted on: `w / (1 + w)` for
/// the channel's BCE positive weight `w` (absent: 1, threshold 0.5), where the probability the
/// output stands for, `p / (w − (w − 1)·p)`, crosses 0.5 (see the module docs).
pub fn decision_thresholds(
    channels: &[String],
    pos_weight: &std::collections::BTreeMap<String, f32>,
) -> Vec<f32> {
    channels
        .iter()
        .map(|c| {
            let w = pos_weight.get(c).copied().unwrap_or(1.0);
            w / (1.0 + w)
        })
        .collect()
}

/// The case name of a model's channel list.
fn case_name(channels: &[String]) -> String {
    use crate::world::train::Case;
    if channels == Case::Simple.channels().as_slice() {
        "simple".into()
    } else if channels == Case::Hard.channels().as_slice() {
        "hard".into()
    } else {
        "custom".into()
    }
}

/// Evaluates the model in `model_dir` (or, with [`Predictor::LastFrame`], the persistence baseline
/// on the model's windows) on `ds`'s `split` over `horizon` steps, on at most `max_windows` windows
/// (evenly spaced), batch by batch on `device` (no autodiff needed).
#[allow(clippy::too_many_arguments)] // data, model, predictor, threshold and the settings
pub fn eval_world(
    ds: &WorldDataset,
    data_dir: &Path,
    model_dir: &Path,
    predictor: Predictor,
    threshold: Threshold,
    split: Split,
    horizon: usize,
    max_windows: usize,
    device: &Device,
) -> Result<WorldEvalReport> {
    let (file, model) = WorldModelFile::load(model_dir, device)?;
    let spec = spec_for(&file, ds, data_dir, horizon)?;
    let windows = spread(world_windows(ds, split, &spec), max_windows);
    if windows.is_empty() {
        // The dataset, not a training config, is what lacks them: name its manifest and split.
        let episodes = ds.split(split).len();
        return Err(LearnError::Manifest {
            path: data_dir.join("manifest.json"),
            message: format!(
                "the {} split ({episodes} episodes) has no window of {} + {horizon} frames at \
                 stride {}{}",
                split.name(),
                spec.context,
                spec.stride,
                if max_windows == 0 {
                    " (at most 0 windows were asked for)"
                } else {
                    ""
                }
            ),
        });
    }
    let c = spec.channels.len();
    let names = &file.model.channels;
    let thresholds = threshold.per_channel(names, &file.train.pos_weight);
    let coverage = if file.compensate {
        coverage_channels(names)
    } else {
        None
    };
    let mut counts = [
        Counts::new(c, horizon),
        Counts::new(c, horizon),
        Counts::new(c, horizon),
    ];
    let mut n = [0usize; 3];
    let velocity = match predictor {
        Predictor::ConstantVelocity => Some(velocity_baseline(&file, data_dir)?),
        _ => None,
    };
    for (bi, chunk) in windows.chunks(8).enumerate() {
        let refs: Vec<&WorldWindow> = chunk.iter().collect();
        let frames = batch_frames(ds, &refs, &spec, device);
        let preds = match predictor {
            Predictor::Model => rollout(&model, &frames[..spec.context], horizon, bi as u64),
            Predictor::LastFrame => vec![frames[spec.context - 1].clone(); horizon],
            Predictor::ConstantVelocity => {
                let (cv, vehicles) = velocity.expect("set for this predictor");
                cv.extrapolated_frames(&frames[..spec.context], vehicles, horizon)
            }
        };
        for (s, (pred, truth)) in preds.into_iter().zip(&frames[spec.context..]).enumerate() {
            let (p, t) = (to_vec(pred), to_vec(truth.clone()));
            let px = p.len() / (chunk.len() * c);
            for (wi, win) in chunk.iter().enumerate() {
                let groups = [0, if win.turning { 2 } else { 1 }];
                let covered: Vec<bool> = match coverage {
                    Some((road, off)) => (0..px)
                        .map(|q| {
                            t[(wi * c + road) * px + q] > 0.5 || t[(wi * c + off) * px + q] > 0.5
                        })
                        .collect(),
                    None => vec![true; px],
                };
                for (k, &threshold) in thresholds.iter().enumerate() {
                    let base = (wi * c + k) * px;
                    let mut tally = [0u64; 3];
                    for (q, (&pv, &tv)) in p[base..base + px]
                        .iter()
                        .zip(&t[base..base + px])
                        .enumerate()
                    {
                        if !covered[q] {
                            continue;
                        }
                        let (on, truth_on) = (pv > threshold, tv > 0.5);
                        tally[0] += u64::from(on && truth_on);
                        tally[1] += u64::from(on && !truth_on);
                        tally[2] += u64::from(!on && truth_on);
                    }
                    for g in groups {
                        let cell = &mut counts[g].v[k * horizon + s];
                        for (a, b) in cell.iter_mut().zip(tally) {
                            *a += b;
                        }
                    }
                }
            }
        }
        for win in chunk {
            n[0] += 1;
            n[if win.turning { 2 } else { 1 }] += 1;
        }
    }
    let groups = ["all", "straight", "turning"]
        .iter()
        .enumerate()
        .map(|(g, name)| GroupMetrics {
            group: name.to_string(),
            windows: n[g],
            classes: names.iter().cloned().zip(counts[g].metrics()).collect(),
        })
        .collect();
    Ok(WorldEvalReport {
        model: model_dir.display().to_string(),
        predictor,
        threshold,
        case: case_name(names),
        context: file.model.context,
        train_horizon: file.train.horizon,
        horizon,
        compensate: file.compensate,
        persistence_logit: file.model.persistence_logit,
        transport: file.model.transport,
        motion_lag: file.model.motion_lag,
        velocity_anchor: file.model.velocity_anchor.is_some() && predictor == Predictor::Model,
        size: file.model.size,
        meters_per_pixel: file.model.meters_per_pixel,
        groups,
    })
}

/// The constant-velocity baseline at a model's rate and resolution, and its vehicle channel.
fn velocity_baseline(file: &WorldModelFile, data_dir: &Path) -> Result<(ConstantVelocity, usize)> {
    let vehicles = file
        .model
        .channels
        .iter()
        .position(|c| c == "vehicles")
        .ok_or_else(|| LearnError::Config {
            path: data_dir.to_path_buf(),
            message: "the constant-velocity baseline needs a `vehicles` channel".into(),
        })?;
    let cv =
        ConstantVelocity::for_rate(file.stride as f64 * crate::DT, file.model.meters_per_pixel);
    Ok((cv, vehicles))
}

/// The window spec a model needs on `ds`: its channels (by name), context, stride and mode.
pub fn spec_for(
    file: &WorldModelFile,
    ds: &WorldDataset,
    data_dir: &Path,
    horizon: usize,
) -> Result<WindowSpec> {
    let [_, _, h, w] = ds.episodes.first().map_or([0; 4], |e| e.shape);
    if h != file.model.size || w != file.model.size {
        return Err(LearnError::Config {
            path: data_dir.to_path_buf(),
            message: format!(
                "the dataset's frames are {h}×{w}, the model was trained on {}×{}",
                file.model.size, file.model.size
            ),
        });
    }
    let channels = channel_indices(ds, &file.model.channels, data_dir)?;
    Ok(WindowSpec {
        context: file.model.context,
        horizon,
        stride: file.stride,
        channels,
        compensate: file.compensate,
    })
}

/// The thesis's table (Appendix A.1/A.2 layout) for several models, one group of windows.
pub fn markdown_table(reports: &[WorldEvalReport], group: &str) -> String {
    let mut s = String::from(
        "| case | N | T | mode | class | IoU | precision | recall | F1 |\n|---|---:|---:|---|---|---:|---:|---:|---:|\n",
    );
    for r in reports {
        let Some(g) = r.groups.iter().find(|g| g.group == group) else {
            continue;
        };
        for (k, (name, m)) in g.classes.iter().enumerate() {
            let lead = if k == 0 {
                let decoder = match (r.predictor, r.persistence_logit, r.transport) {
                    (Predictor::LastFrame | Predictor::ConstantVelocity, ..) => String::new(),
                    (_, k, 0) if k > 0.0 => format!(", persistence offset {k}"),
                    (_, k, t) if k > 0.0 => {
                        let motion = match r.motion_lag {
                            0 => String::new(),
                            lag => format!(", motion lag {lag}"),
                        };
                        format!(", persistence offset {k}, transport {t}×{t}{motion}")
                    }
                    _ => String::new(),
                };
                let anchor = if r.velocity_anchor {
                    ", velocity anchor"
                } else {
                    ""
                };
                format!(
                    "{} | {} | {} | {}{decoder}{anchor}{} ({} windows)",
                    r.case,
                    r.context,
                    r.train_horizon,
                    if r.compensate { "compensated" } else { "plain" },
                    match (r.predictor, r.threshold) {
                        (Predictor::LastFrame, _) => ", last frame repeated",
                        (Predictor::ConstantVelocity, _) => ", constant velocity",
                        (Predictor::Model, Threshold::Half) => "",
                        (Predictor::Model, Threshold::Calibrated) => ", calibrated threshold",
                    },
                    g.windows
                )
            } else {
                " | | | ".into()
            };
            s.push_str(&format!(
                "| {lead} | {name} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
                m.iou, m.precision, m.recall, m.f1
            ));
        }
    }
    s
}

/// Paints a `[C, S, S]` probability frame (channels named `names`, each on above its threshold)
/// like the BEV pictures.
fn paint(frame: &[f32], names: &[String], thresholds: &[f32], size: usize) -> RgbImage {
    let px = size * size;
    let mut img = RgbImage::from_pixel(size as u32, size as u32, image::Rgb([0, 0, 0]));
    let classes: Vec<Option<Channel>> = names.iter().map(|n| Channel::from_name(n)).collect();
    for class in PAINT_ORDER {
        let Some(k) = classes.iter().position(|c| *c == Some(class)) else {
            continue;
        };
        let rgb = image::Rgb(color(class));
        for (p, &v) in frame[k * px..(k + 1) * px].iter().enumerate() {
            if v > thresholds[k] {
                img.put_pixel((p % size) as u32, (p / size) as u32, rgb);
            }
        }
    }
    img
}

/// Thesis Fig. 4.6: for each example window, one row with `shown` context frames then `shown`
/// true future frames, and under it a row with the predicted futures (under the true ones).
pub fn save_prediction_figure(
    ds: &WorldDataset,
    data_dir: &Path,
    (file, model): (&WorldModelFile, &WorldModel),
    windows: &[WorldWindow],
    (horizon, threshold): (usize, Threshold),
    shown: usize,
    out: &Path,
) -> Result<()> {
    let device = crate::inference_device();
    let spec = spec_for(file, ds, data_dir, horizon)?;
    let size = file.model.size;
    let names = &file.model.channels;
    let thresholds = threshold.per_channel(names, &file.train.pos_weight);
    let scale = (192 / size).max(1) as u32;
    let blank = RgbImage::from_pixel(
        size as u32 * scale,
        size as u32 * scale,
        image::Rgb([255; 3]),
    );
    // `k` of `0..n`, evenly spaced, ending with the last.
    let pick = |n: usize, k: usize| -> Vec<usize> {
        let k = k.clamp(1, n);
        (1..=k).map(|i| i * n / k - 1).collect::<Vec<_>>()
    };
    let mut tiles = Vec::new();
    for (wi, win) in windows.iter().enumerate() {
        let frames = batch_frames(ds, &[win], &spec, &device);
        let preds = rollout(model, &frames[..spec.context], horizon, wi as u64);
        let ctx_idx = pick(spec.context, shown);
        let fut_idx = pick(horizon, shown);
        for &i in &ctx_idx {
            tiles.push(upscale(
                &paint(&to_vec(frames[i].clone()), names, &thresholds, size),
                scale,
            ));
        }
        for &i in &fut_idx {
            tiles.push(upscale(
                &paint(
                    &to_vec(frames[spec.context + i].clone()),
                    names,
                    &thresholds,
                    size,
                ),
                scale,
            ));
        }
        for _ in &ctx_idx {
            tiles.push(blank.clone());
        }
        for &i in &fut_idx {
            tiles.push(upscale(
                &paint(&to_vec(preds[i].clone()), names, &thresholds, size),
                scale,
            ));
        }
    }
    tarmac_bev::timelapse::save_png_strip(&tiles, 2 * shown, 4, out).map_err(|e| LearnError::Io {
        path: out.to_path_buf(),
        cause: std::io::Error::other(e.to_string()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// IoU, precision, recall and F1 per step from the counts, averaged over the horizon; a class
    /// absent from both truth and prediction scores 0 (as in the thesis's green-light rows).
    /// The threshold where the true probability crosses 0.5: with positive weight `w` the
    /// weighted-likelihood odds `p / (1 − p)` are `w` times the true odds, so at `p = w / (1 + w)`
    /// the true odds are 1.
    #[test]
    fn thresholds_undo_the_positive_weights() {
        let names: Vec<String> = ["road", "vehicles"].iter().map(|s| s.to_string()).collect();
        let weights = [("vehicles".to_string(), 10.0f32)].into_iter().collect();
        let t = decision_thresholds(&names, &weights);
        assert_eq!(t, Threshold::Calibrated.per_channel(&names, &weights));
        assert_eq!(Threshold::Half.per_channel(&names, &weights), vec![0.5; 2]);
        assert_eq!(t[0], 0.5);
        let (p, w) = (t[1], 10.0f32);
        let true_odds = p / (1.0 - p) / w;
        assert!((true_odds - 1.0).abs() < 1e-5, "{true_odds}");
        assert!((p / (w - (w - 1.0) * p) - 0.5).abs() < 1e-6);
    }

    #[test]
    fn metrics_from_counts_by_hand() {
        let mut counts = Counts::new(2, 2);
        // Class 0: step 1 TP 2, FP 1, FN 1; step 2 TP 1, FP 0, FN 0.
        counts.v[0] = [2, 1, 1];
        counts.v[1] = [1, 0, 0];
        let m = counts.metrics();
        assert!((m[0].iou - (0.5 + 1.0) / 2.0).abs() < 1e-12);
        assert!((m[0].precision - (2.0 / 3.0 + 1.0) / 2.0).abs() < 1e-12);
        assert!((m[0].recall - (2.0 / 3.0 + 1.0) / 2.0).abs() < 1e-12);
        assert!((m[0].f1 - (2.0 / 3.0 + 1.0) / 2.0).abs() < 1e-12);
        assert_eq!(m[1], ClassMetrics::default());
        let table = markdown_table(&[], "all");
        assert!(table.starts_with("| case | N | T |"));
    }

    /// A split with no windows names the dataset's manifest and the split, not "invalid training
    /// config" (the fixture dataset has train and val episodes only).
    #[test]
    fn a_split_without_windows_names_the_manifest_and_the_split() {
        use crate::policy::train::tests::{dataset, tiny_world_model, tmpdir};
        let root = tmpdir("eval-no-test");
        tiny_world_model(&root);
        let err = eval_world(
            &dataset(true),
            &root,
            &root,
            Predictor::LastFrame,
            Threshold::Half,
            Split::Test,
            2,
            400,
            &crate::inference_device(),
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("manifest.json")
                && err.contains("the test split (0 episodes) has no window"),
            "{err}"
        );
        std::fs::remove_dir_all(&root).ok();
    }
}

//! Evaluating an ego model against recorded truth (thesis eq. 4.18; SPEC §3 and §9).
//!
//! Every window of `h` transitions is unrolled open-loop from its first true state under the
//! recorded actions, in `f64` through [`Predictor::rollout`] (for the bicycle
//! [`EgoModel::step`], exactly what the planners execute).
//! Per predicted step the errors are
//! - **location**: the Euclidean distance `‖(x, y) − (x̂, ŷ)‖` in metres (`location_mae_m`), and,
//!   for comparison with the thesis code's `F.l1_loss` on locations, the mean absolute error per
//!   coordinate `(|Δx| + |Δy|) / 2` (`location_mae_xy_m`, at most `1/√2` of the Euclidean one);
//! - **rotation**: the thesis's unitless measure on `(cos ψ, sin ψ)`, averaged per component:
//!   `(|Δcos ψ| + |Δsin ψ|) / 2` (`rotation_mae`);
//! - **speed**: `|v − v̂|` in m/s (`speed_mae_mps`).
//!
//! An MAE is the mean over all windows and all `h` steps of the window (eq. 4.18 with `N = h`).

use serde::{Deserialize, Serialize};
use tarmac_cost::ego::{EgoModel, KinematicBicycle};

use crate::data::{Dataset, Split, Window, windows};
use crate::residual::{HIDDEN, ResidualBicycle};
use crate::train::LoadedModel;

/// An open-loop ego predictor in plain Rust (`f64`): what the evaluation unrolls.
pub trait Predictor {
    /// The states after each of `actions`, from `start`, the actions before it being `past`
    /// (oldest first; models without action memory ignore them).
    fn rollout(&self, start: [f64; 4], past: &[[f64; 2]], actions: &[[f64; 2]]) -> Vec<[f64; 4]>;
    /// Named parameters for the report.
    fn describe(&self) -> Vec<(String, f64)>;
}

impl Predictor for KinematicBicycle {
    fn rollout(&self, start: [f64; 4], _past: &[[f64; 2]], actions: &[[f64; 2]]) -> Vec<[f64; 4]> {
        let mut s = start;
        actions
            .iter()
            .map(|a| {
                s = EgoModel::step(self, &s, a);
                s
            })
            .collect()
    }
    fn describe(&self) -> Vec<(String, f64)> {
        self.param_names()
            .iter()
            .map(|n| n.to_string())
            .zip(self.params())
            .collect()
    }
}

impl Predictor for ResidualBicycle {
    fn rollout(&self, start: [f64; 4], past: &[[f64; 2]], actions: &[[f64; 2]]) -> Vec<[f64; 4]> {
        ResidualBicycle::rollout(self, start, past, actions)
    }
    fn describe(&self) -> Vec<(String, f64)> {
        let mut d = self.bicycle.describe();
        d.push(("residual_mlp_hidden".into(), HIDDEN as f64));
        d
    }
}

impl Predictor for LoadedModel {
    fn rollout(&self, start: [f64; 4], past: &[[f64; 2]], actions: &[[f64; 2]]) -> Vec<[f64; 4]> {
        match self {
            LoadedModel::Bicycle(m) => Predictor::rollout(m, start, past, actions),
            LoadedModel::Residual(m) => Predictor::rollout(m, start, past, actions),
        }
    }
    fn describe(&self) -> Vec<(String, f64)> {
        match self {
            LoadedModel::Bicycle(m) => m.describe(),
            LoadedModel::Residual(m) => m.describe(),
        }
    }
}

/// Mean errors over a set of windows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Metrics {
    /// Mean Euclidean location error over the horizon (m).
    pub location_mae_m: f64,
    /// Mean per-coordinate absolute location error over the horizon (m).
    pub location_mae_xy_m: f64,
    /// Mean of `(|Δcos ψ| + |Δsin ψ|) / 2` over the horizon.
    pub rotation_mae: f64,
    /// Mean absolute speed error over the horizon (m/s).
    pub speed_mae_mps: f64,
    /// Mean Euclidean location error at the last step of the horizon (m).
    pub final_location_error_m: f64,
    /// Number of windows.
    pub windows: usize,
}

/// Accumulates [`Metrics`].
#[derive(Debug, Clone, Copy, Default)]
struct Acc {
    loc: f64,
    loc_xy: f64,
    rot: f64,
    speed: f64,
    last: f64,
    steps: usize,
    windows: usize,
}

impl Acc {
    fn add<M: Predictor>(&mut self, model: &M, w: &Window) {
        let pred = model.rollout(w.start, &w.past, &w.actions);
        for (s, y) in pred.iter().zip(&w.targets) {
            let (dx, dy) = (s[0] - y[0], s[1] - y[1]);
            let d = dx.hypot(dy);
            self.loc += d;
            self.loc_xy += 0.5 * (dx.abs() + dy.abs());
            self.rot += 0.5 * ((s[2].cos() - y[2].cos()).abs() + (s[2].sin() - y[2].sin()).abs());
            self.speed += (s[3] - y[3]).abs();
            self.steps += 1;
        }
        if let (Some(s), Some(y)) = (pred.last(), w.targets.last()) {
            self.last += (s[0] - y[0]).hypot(s[1] - y[1]);
        }
        self.windows += 1;
    }

    fn metrics(&self) -> Metrics {
        let n = self.steps.max(1) as f64;
        Metrics {
            location_mae_m: self.loc / n,
            location_mae_xy_m: self.loc_xy / n,
            rotation_mae: self.rot / n,
            speed_mae_mps: self.speed / n,
            final_location_error_m: self.last / self.windows.max(1) as f64,
            windows: self.windows,
        }
    }
}

/// Metrics of `model` over `ws`.
pub fn metrics<M: Predictor>(model: &M, ws: &[Window]) -> Metrics {
    let mut acc = Acc::default();
    for w in ws {
        acc.add(model, w);
    }
    acc.metrics()
}

/// An open-loop rollout of `model` over `steps` transitions of `ep` from step `t0` under the
/// recorded actions: `(truth, predicted)`, each `steps + 1` states starting with the true state at
/// `t0`, in the world frame. `steps` is cut to what the episode has.
pub fn rollout<M: Predictor>(
    model: &M,
    ep: &crate::data::Episode,
    t0: usize,
    steps: usize,
) -> (Vec<[f64; 4]>, Vec<[f64; 4]>) {
    if t0 >= ep.len() {
        return (Vec::new(), Vec::new());
    }
    let steps = steps.min(ep.transitions().saturating_sub(t0));
    let row = |t: usize| {
        let s = ep.states.row(t);
        [s[0], s[1], s[2], s[3]]
    };
    let action = |t: isize| {
        if t < 0 {
            [0.0, 0.0]
        } else {
            [ep.actions[[t as usize, 0]], ep.actions[[t as usize, 1]]]
        }
    };
    let t0i = t0 as isize;
    let past: Vec<[f64; 2]> = (t0i - crate::data::PAST_ACTIONS as isize..t0i)
        .map(action)
        .collect();
    let actions: Vec<[f64; 2]> = (t0i..t0i + steps as isize).map(action).collect();
    let start = row(t0);
    let truth: Vec<[f64; 4]> = (t0..=t0 + steps).map(row).collect();
    let mut pred = vec![start];
    pred.extend(model.rollout(start, &past, &actions));
    (truth, pred)
}

/// The start step of the `steps`-long stretch of `ep` with the most turning, and that turning
/// (sum of absolute heading changes, rad), for rollout figures that show more than a straight
/// line.
pub fn most_turning_start(ep: &crate::data::Episode, steps: usize) -> (usize, f64) {
    let yaw = ep.states.column(2);
    let turn: Vec<f64> = (1..ep.len())
        .map(|t| {
            let d = yaw[t] - yaw[t - 1];
            d.sin().atan2(d.cos()).abs()
        })
        .collect();
    if turn.len() <= steps {
        return (0, turn.iter().sum());
    }
    let mut window: f64 = turn[..steps].iter().sum();
    let (mut best, mut best_t) = (window, 0);
    for t in 1..=turn.len() - steps {
        window += turn[t + steps - 1] - turn[t - 1];
        if window > best {
            best = window;
            best_t = t;
        }
    }
    (best_t, best)
}

/// Location and rotation MAE (as in [`Metrics`]) between two equally long state sequences,
/// skipping the shared first state.
pub fn sequence_mae(truth: &[[f64; 4]], pred: &[[f64; 4]]) -> (f64, f64) {
    let n = truth.len().min(pred.len());
    if n < 2 {
        return (0.0, 0.0);
    }
    let (mut loc, mut rot) = (0.0, 0.0);
    for (y, s) in truth[1..n].iter().zip(&pred[1..n]) {
        loc += (s[0] - y[0]).hypot(s[1] - y[1]);
        rot += 0.5 * ((s[2].cos() - y[2].cos()).abs() + (s[2].sin() - y[2].sin()).abs());
    }
    let m = (n - 1) as f64;
    (loc / m, rot / m)
}

/// One row of a breakdown: a horizon, or a band of a window property.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// What the row covers (`"h=5"`, `"2-5 m/s"`, `"0.25-0.5"` of mean |steer|).
    pub label: String,
    /// On the training split.
    pub train: Metrics,
    /// On the test split.
    pub test: Metrics,
}

/// The whole evaluation (`tarmac eval-ego --json`). The top-level `location_mae_m`,
/// `rotation_mae`, `horizon` and `samples` (SPEC §9) are the test split at the main horizon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Test location MAE at the main horizon (m).
    pub location_mae_m: f64,
    /// Test rotation MAE at the main horizon.
    pub rotation_mae: f64,
    /// The main horizon (steps).
    pub horizon: usize,
    /// Test windows at the main horizon.
    pub samples: usize,
    /// Train and test at the main horizon.
    pub main: Row,
    /// Validation split at the main horizon.
    pub val: Metrics,
    /// By horizon (1, 5, 10, 20 steps).
    pub by_horizon: Vec<Row>,
    /// By the window's initial speed, at the main horizon.
    pub by_speed: Vec<Row>,
    /// By the window's mean `|steer|` action, at the main horizon.
    pub by_steer: Vec<Row>,
    /// Names and values of the evaluated model's parameters.
    pub params: Vec<(String, f64)>,
    /// At the main horizon on episodes of the simulator's expert (realistic actions), when
    /// requested.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expert: Option<Metrics>,
    /// Who drove the episodes of [`EvalReport::expert`] (`expert`, or a planner agent's name).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub driver: Option<String>,
}

/// Speed bands (m/s) of the breakdown: lower bounds, the last open-ended.
pub const SPEED_BANDS: [f64; 5] = [0.0, 2.0, 5.0, 8.0, 12.0];
/// Mean-|steer| bands of the breakdown: lower bounds, the last up to 1.
pub const STEER_BANDS: [f64; 4] = [0.0, 0.25, 0.5, 0.75];
/// Horizons of the breakdown (steps).
pub const HORIZONS: [usize; 4] = [1, 5, 10, 20];

fn band_label(bounds: &[f64], i: usize, unit: &str) -> String {
    match bounds.get(i + 1) {
        Some(hi) => format!("{}-{}{unit}", bounds[i], hi),
        None => format!("≥{}{unit}", bounds[i]),
    }
}

fn band_of(bounds: &[f64], value: f64) -> usize {
    bounds.iter().rposition(|&lo| value >= lo).unwrap_or(0)
}

fn banded<M: Predictor>(
    model: &M,
    train: &[Window],
    test: &[Window],
    bounds: &[f64],
    key: impl Fn(&Window) -> f64,
    unit: &str,
) -> Vec<Row> {
    let split = |ws: &[Window]| {
        let mut accs = vec![Acc::default(); bounds.len()];
        for w in ws {
            accs[band_of(bounds, key(w))].add(model, w);
        }
        accs
    };
    let (tr, te) = (split(train), split(test));
    (0..bounds.len())
        .map(|i| Row {
            label: band_label(bounds, i, unit),
            train: tr[i].metrics(),
            test: te[i].metrics(),
        })
        .collect()
}

/// Evaluates `model` on `data` with main horizon `horizon`.
pub fn evaluate<M: Predictor>(model: &M, data: &Dataset, horizon: usize) -> EvalReport {
    let (train_eps, val_eps, test_eps) = (
        data.split(Split::Train),
        data.split(Split::Val),
        data.split(Split::Test),
    );
    let (train, val, test) = (
        windows(&train_eps, horizon),
        windows(&val_eps, horizon),
        windows(&test_eps, horizon),
    );
    let main = Row {
        label: format!("h={horizon}"),
        train: metrics(model, &train),
        test: metrics(model, &test),
    };
    let by_horizon = HORIZONS
        .iter()
        .map(|&h| Row {
            label: format!("h={h}"),
            train: metrics(model, &windows(&train_eps, h)),
            test: metrics(model, &windows(&test_eps, h)),
        })
        .collect();
    let mean_steer =
        |w: &Window| w.actions.iter().map(|a| a[1].abs()).sum::<f64>() / w.actions.len() as f64;
    EvalReport {
        location_mae_m: main.test.location_mae_m,
        rotation_mae: main.test.rotation_mae,
        horizon,
        samples: main.test.windows,
        val: metrics(model, &val),
        by_speed: banded(model, &train, &test, &SPEED_BANDS, |w| w.start[3], " m/s"),
        by_steer: banded(model, &train, &test, &STEER_BANDS, mean_steer, ""),
        main,
        by_horizon,
        params: model.describe(),
        expert: None,
        driver: None,
    }
}

impl EvalReport {
    /// The report as Markdown tables (location in cm for readability).
    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        s.push_str(&format!(
            "Ego model: {}\n\n",
            self.params
                .iter()
                .map(|(n, v)| format!("{n} = {v:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
        s.push_str(&format!(
            "Test, {}-step horizon: location MAE {:.2} cm, rotation MAE {:.4} ({} windows)\n\n",
            self.horizon,
            self.location_mae_m * 100.0,
            self.rotation_mae,
            self.samples
        ));
        let table = |title: &str, rows: &[Row]| {
            let mut t = format!(
                "| {title} | train loc (cm) | test loc (cm) | test loc per-coord (cm) | train rot | test rot | test speed (m/s) | test final loc (cm) | test windows |\n|---|---|---|---|---|---|---|---|---|\n"
            );
            for r in rows {
                let cm = |m: &Metrics, v: f64| {
                    if m.windows == 0 {
                        "–".to_string()
                    } else {
                        format!("{:.2}", v * 100.0)
                    }
                };
                let rot = |m: &Metrics| {
                    if m.windows == 0 {
                        "–".to_string()
                    } else {
                        format!("{:.4}", m.rotation_mae)
                    }
                };
                let speed = if r.test.windows == 0 {
                    "–".to_string()
                } else {
                    format!("{:.3}", r.test.speed_mae_mps)
                };
                t.push_str(&format!(
                    "| {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                    r.label,
                    cm(&r.train, r.train.location_mae_m),
                    cm(&r.test, r.test.location_mae_m),
                    cm(&r.test, r.test.location_mae_xy_m),
                    rot(&r.train),
                    rot(&r.test),
                    speed,
                    cm(&r.test, r.test.final_location_error_m),
                    r.test.windows
                ));
            }
            t.push('\n');
            t
        };
        s.push_str(&table("horizon", std::slice::from_ref(&self.main)));
        if let Some(e) = &self.expert {
            s.push_str(&format!(
                "Actions of `{}` (its closed loop), {}-step horizon: location MAE {:.2} cm (per-coord {:.2} cm), rotation MAE {:.4}, speed MAE {:.3} m/s ({} windows)\n\n",
                self.driver.as_deref().unwrap_or("expert"),
                self.horizon,
                e.location_mae_m * 100.0,
                e.location_mae_xy_m * 100.0,
                e.rotation_mae,
                e.speed_mae_mps,
                e.windows
            ));
        }
        s.push_str(&table("by horizon", &self.by_horizon));
        s.push_str(&table(
            &format!("speed (h={})", self.horizon),
            &self.by_speed,
        ));
        s.push_str(&table(
            &format!("mean abs(steer) (h={})", self.horizon),
            &self.by_steer,
        ));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tarmac_cost::ego::KinematicBicycle;

    #[test]
    fn perfect_model_has_zero_error_and_bands_partition() {
        let m = KinematicBicycle::default();
        let mut s = [0.0, 0.0, 0.3, 4.0];
        let mut w = Window {
            start: s,
            past: vec![],
            actions: vec![],
            targets: vec![],
        };
        for k in 0..10 {
            let a = [0.3, 0.1 * k as f64 - 0.5];
            s = EgoModel::step(&m, &s, &a);
            w.actions.push(a);
            w.targets.push(s);
        }
        w.past = vec![[0.0, 0.0]; crate::data::PAST_ACTIONS];
        let r = metrics(&m, std::slice::from_ref(&w));
        assert!(r.location_mae_m < 1e-12 && r.rotation_mae < 1e-12 && r.windows == 1);
        let off = KinematicBicycle {
            accel_gain: 3.0,
            ..m
        };
        let r = metrics(&off, &[w]);
        assert!(r.location_mae_m > 1e-3 && r.location_mae_xy_m <= r.location_mae_m);
        assert_eq!(band_of(&SPEED_BANDS, 0.0), 0);
        assert_eq!(band_of(&SPEED_BANDS, 3.0), 1);
        assert_eq!(band_of(&SPEED_BANDS, 30.0), 4);
        assert_eq!(band_label(&SPEED_BANDS, 4, " m/s"), "≥12 m/s");
        let ep = crate::data::Episode {
            states: ndarray::Array2::from_shape_fn((30, 4), |(i, j)| {
                if j == 2 && (10..15).contains(&i) {
                    0.1 * (i - 9) as f64
                } else if j == 2 && i >= 15 {
                    0.6
                } else {
                    0.0
                }
            }),
            actions: ndarray::Array2::zeros((30, 2)),
            controls: ndarray::Array2::zeros((30, 3)),
            collided: false,
        };
        assert_eq!(most_turning_start(&ep, 5).0, 9);
    }
}

//! Ego data collection with random actions (thesis §4.2.1, following World on Rails).
//!
//! Each episode starts from a random spawn of the [`EgoTruth`] and drives random model actions
//! `(acc, steer)`, each held for a random number of steps (uniform in
//! `[hold_min, hold_max]`, default 2–10 steps = 0.1–0.5 s, so that transitions are distinct and the
//! actuator lags of the truth show), until the truth reports the end (a collision, leaving the
//! road) or `max_steps`. Actions: with probability `brake_prob` a brake `acc ∈ U(−1, 0)`, else
//! throttle `acc ∈ U(0, 1)` (throttle-biased so the car keeps moving through the speed range);
//! `steer ∈ U(−1, 1)`. One seed per episode (derived from the collection seed) reproduces it.

use std::path::Path;

use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tarmac_sim::Control;

use crate::data::{Episode, EpisodeEntry, MANIFEST_FILE, MANIFEST_FORMAT, Manifest, assign_splits};
use crate::error::{LearnError, Result};

/// The ego "truth" that data collection drives: the simulator (or, in tests, a known model).
pub trait EgoTruth {
    /// Name of the map episodes run on (recorded in the manifest).
    fn town(&self) -> String;
    /// Starts a new episode from a random spawn drawn from `rng`; returns the ego state
    /// `(x, y, yaw, v)`.
    fn reset(&mut self, rng: &mut ChaCha8Rng) -> Result<[f64; 4]>;
    /// Applies `control` for one time step.
    fn step(&mut self, control: Control) -> TruthStep;
    /// A description of the truth for the manifest (model and parameters).
    fn describe(&self) -> serde_json::Value;
}

/// What one [`EgoTruth::step`] reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthStep {
    /// The ego state after the step.
    pub state: [f64; 4],
    /// The ego collided during the step.
    pub collided: bool,
    /// The episode must end (collision, off the road, ...).
    pub done: bool,
}

/// Settings of random-action collection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CollectConfig {
    /// Number of episodes.
    pub episodes: usize,
    /// Collection seed.
    pub seed: u64,
    /// Step limit per episode.
    pub max_steps: usize,
    /// Shortest hold of one random action (steps).
    pub hold_min: usize,
    /// Longest hold of one random action (steps).
    pub hold_max: usize,
    /// Probability that a held action brakes rather than accelerates.
    pub brake_prob: f64,
    /// Simulation time step (s).
    pub dt: f64,
}

impl Default for CollectConfig {
    fn default() -> Self {
        Self {
            episodes: 120,
            seed: 0,
            max_steps: 200,
            hold_min: 2,
            hold_max: 10,
            brake_prob: 0.2,
            dt: tarmac_sim::DT,
        }
    }
}

impl CollectConfig {
    /// Checks the counts against [`crate::limits`] and the probabilities and step against their
    /// ranges, naming the field.
    pub fn validate(&self) -> std::result::Result<(), String> {
        use crate::limits::*;
        if self.episodes == 0 || self.max_steps == 0 {
            return Err("`episodes` and `max_steps` must be positive".into());
        }
        at_most("episodes", self.episodes, MAX_EPISODES)?;
        at_most("max_steps", self.max_steps, MAX_EPISODE_STEPS)?;
        at_most("hold_max", self.hold_max, MAX_EPISODE_STEPS)?;
        if self.hold_min > self.hold_max {
            return Err(format!(
                "`hold_min` ({}) is above `hold_max` ({})",
                self.hold_min, self.hold_max
            ));
        }
        if !(0.0..=1.0).contains(&self.brake_prob) {
            return Err(format!("`brake_prob` {} is not in [0, 1]", self.brake_prob));
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(format!("`dt` {} must be positive", self.dt));
        }
        Ok(())
    }
}

/// Seed of episode `i` of a collection seeded with `seed`.
pub fn episode_seed(seed: u64, i: usize) -> u64 {
    seed.wrapping_mul(0x9e37_79b9_7f4a_7c15)
        .wrapping_add(i as u64)
        .rotate_left(17)
}

/// Drives one random-action episode on `truth`, seeded by `seed`.
pub fn collect_episode<T: EgoTruth>(
    truth: &mut T,
    config: &CollectConfig,
    seed: u64,
) -> Result<Episode> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut state = truth.reset(&mut rng)?;
    let (mut states, mut actions, mut controls) = (Vec::new(), Vec::new(), Vec::new());
    let mut collided = false;
    let mut held = 0usize;
    let mut action = [0.0, 0.0];
    let (lo, hi) = (
        config.hold_min.max(1),
        config.hold_max.max(config.hold_min.max(1)),
    );
    for _ in 0..config.max_steps {
        if held == 0 {
            held = rng.random_range(lo..=hi);
            let acc = if rng.random_bool(config.brake_prob.clamp(0.0, 1.0)) {
                -rng.random_range(0.0..=1.0)
            } else {
                rng.random_range(0.0..=1.0)
            };
            action = [acc, rng.random_range(-1.0..=1.0)];
        }
        held -= 1;
        let control = Control::from_action(action[0], action[1]);
        states.push(state);
        actions.push(action);
        controls.push([control.throttle, control.brake, control.steer]);
        let step = truth.step(control);
        state = step.state;
        if step.collided {
            collided = true;
        }
        if step.done {
            break;
        }
    }
    Ok(Episode {
        states: Array2::from_shape_fn((states.len(), 4), |(i, j)| states[i][j]),
        actions: Array2::from_shape_fn((actions.len(), 2), |(i, j)| actions[i][j]),
        controls: Array2::from_shape_fn((controls.len(), 3), |(i, j)| controls[i][j]),
        collided,
    })
}

/// Collects `config.episodes` episodes into `out` (`episode_NNNN.npz` + `manifest.json`, all
/// written atomically, the manifest last), calling `progress(done, total)` after each. Refuses a
/// directory that already holds a dataset, so an earlier set is never overwritten.
pub fn collect<T: EgoTruth>(
    truth: &mut T,
    config: &CollectConfig,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Manifest> {
    config.validate().map_err(|message| LearnError::Config {
        path: out.to_path_buf(),
        message,
    })?;
    if out.join(MANIFEST_FILE).exists() {
        return Err(LearnError::WouldOverwrite {
            path: out.to_path_buf(),
            message: "already holds a dataset (manifest.json); choose another output directory"
                .into(),
        });
    }
    std::fs::create_dir_all(out).map_err(|e| LearnError::io(out, e))?;
    let splits = assign_splits(config.episodes, config.seed);
    let mut entries = Vec::with_capacity(config.episodes);
    for (i, split) in splits.iter().enumerate() {
        let seed = episode_seed(config.seed, i);
        let ep = collect_episode(truth, config, seed)?;
        let file = format!("episode_{i:04}.npz");
        ep.write_npz(&out.join(&file))?;
        entries.push(EpisodeEntry {
            file,
            seed,
            split: *split,
            steps: ep.len(),
            collided: ep.collided,
            town: truth.town(),
        });
        progress(i + 1, config.episodes);
    }
    let manifest = Manifest {
        format: MANIFEST_FORMAT.to_string(),
        dt: config.dt,
        seed: config.seed,
        collection: serde_json::json!({
            "method": "random actions held for a random number of steps",
            "settings": config,
            "truth": truth.describe(),
        }),
        episodes: entries,
    };
    manifest.write(out)?;
    Ok(manifest)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::truth::PlaneTruth;

    fn tmp(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("tarmac-collect-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// One seed reproduces the whole set bit for bit; a second collection into the same
    /// directory is refused; actions are held within the configured range.
    #[test]
    fn collection_is_reproducible_and_never_overwrites() {
        let (a, b) = (tmp("a"), tmp("b"));
        let config = CollectConfig {
            episodes: 3,
            seed: 11,
            max_steps: 60,
            ..CollectConfig::default()
        };
        collect(&mut PlaneTruth::default(), &config, &a, &mut |_, _| {}).unwrap();
        collect(&mut PlaneTruth::default(), &config, &b, &mut |_, _| {}).unwrap();
        for f in ["manifest.json", "episode_0000.npz", "episode_0002.npz"] {
            assert_eq!(
                std::fs::read(a.join(f)).unwrap(),
                std::fs::read(b.join(f)).unwrap(),
                "{f}"
            );
        }
        let err = collect(&mut PlaneTruth::default(), &config, &a, &mut |_, _| {}).unwrap_err();
        assert!(err.to_string().contains("already holds a dataset"), "{err}");
        let ep = Episode::read_npz(&a.join("episode_0001.npz")).unwrap();
        assert_eq!(ep.len(), 60);
        // Runs of equal actions are between hold_min and hold_max long (the last may be cut).
        let mut run = 1;
        let mut runs = Vec::new();
        for t in 1..ep.len() {
            if ep.actions.row(t) == ep.actions.row(t - 1) {
                run += 1;
            } else {
                runs.push(run);
                run = 1;
            }
        }
        assert!(!runs.is_empty());
        assert!(
            runs.iter()
                .all(|&r| (config.hold_min..=config.hold_max).contains(&r)),
            "{runs:?}"
        );
        std::fs::remove_dir_all(&a).unwrap();
        std::fs::remove_dir_all(&b).unwrap();
    }
}

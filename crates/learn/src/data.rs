//! The ego dataset on disk: one `.npz` per episode plus a `manifest.json`.
//!
//! Layout of a dataset directory (readable from Python with `numpy.load` and `json`):
//!
//! - `manifest.json` — [`Manifest`]: format tag, time step, the collection seed and settings, and
//!   one entry per episode (file, seed, split, steps, collided).
//! - `episode_NNNN.npz`, one per episode, with the arrays
//!   - `states`   `float64 [N, 4]` — ego state `(x, y, yaw, v)` observed *before* step `t`
//!     (world frame, SI units, SPEC §1);
//!   - `actions`  `float64 [N, 2]` — model action `(acc, steer) ∈ [-1, 1]²` applied at step `t`;
//!   - `controls` `float64 [N, 3]` — the same action as the simulator's control
//!     `(throttle, brake, steer)` (thesis eq. 4.11);
//!   - `collision` `uint8 []` — 1 when the episode ended in a collision.
//!
//!   Transition `t` is `(states[t], actions[t]) → states[t + 1]` for `t < N − 1`; the last action
//!   was being executed when the episode ended and has no recorded outcome.
//!
//! Splits are by episode (never by sample, so train and test share no trajectory): the thesis's
//! 80/20/20 of 120 episodes (thesis §4.2.1), i.e. 4 : 1 : 1 train/val/test, assigned by a seeded
//! shuffle (see [`assign_splits`]).

use std::path::{Path, PathBuf};

use ndarray::{Array0, Array2, ArrayView2, Ix0, Ix2, OwnedRepr};
use ndarray_npy::NpzWriter;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use crate::atomic::{read_json, write_atomic, write_json_atomic};
use crate::error::{LearnError, Result};

/// The manifest's format tag; bumped when the layout changes incompatibly.
pub const MANIFEST_FORMAT: &str = "tarmac.ego-dataset.v1";

/// Name of the manifest file inside a dataset directory.
pub const MANIFEST_FILE: &str = "manifest.json";

/// One recorded episode: equally long arrays of states, model actions and simulator controls.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// `[N, 4]`: `(x, y, yaw, v)` before each step.
    pub states: Array2<f64>,
    /// `[N, 2]`: `(acc, steer)` applied at each step.
    pub actions: Array2<f64>,
    /// `[N, 3]`: `(throttle, brake, steer)` applied at each step.
    pub controls: Array2<f64>,
    /// Whether the episode ended in a collision.
    pub collided: bool,
}

impl Episode {
    /// Number of recorded steps `N`.
    pub fn len(&self) -> usize {
        self.states.nrows()
    }

    /// Whether the episode has no steps.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of complete transitions `(s_t, a_t) → s_{t+1}`.
    pub fn transitions(&self) -> usize {
        self.len().saturating_sub(1)
    }

    /// Writes the episode as `.npz` to `path`, atomically.
    pub fn write_npz(&self, path: &Path) -> Result<()> {
        let err = |e: ndarray_npy::WriteNpzError| LearnError::NpzWrite {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let mut writer = NpzWriter::new(std::io::Cursor::new(Vec::new()));
        writer.add_array("states", &self.states).map_err(err)?;
        writer.add_array("actions", &self.actions).map_err(err)?;
        writer.add_array("controls", &self.controls).map_err(err)?;
        writer
            .add_array("collision", &Array0::from_elem((), u8::from(self.collided)))
            .map_err(err)?;
        let bytes = writer.finish().map_err(err)?.into_inner();
        write_atomic(path, &bytes)
    }

    /// Reads and validates an episode `.npz`: shapes, equal lengths, finite values, and actions
    /// within `[-1, 1]`. Every error names the file and the array (and row for bad values).
    pub fn read_npz(path: &Path) -> Result<Self> {
        let mut npz = crate::npz::open(path)?;
        let mut read2 = |name: &str, cols: usize| -> Result<Array2<f64>> {
            let a: Array2<f64> =
                npz.by_name::<OwnedRepr<f64>, Ix2>(name)
                    .map_err(|e| LearnError::NpzRead {
                        path: path.to_path_buf(),
                        what: format!("npz array `{name}`"),
                        message: e.to_string(),
                    })?;
            if a.ncols() != cols {
                return Err(LearnError::BadShape {
                    path: path.to_path_buf(),
                    array: name.to_string(),
                    message: format!("expected [N, {cols}], found {:?}", a.shape()),
                });
            }
            check_finite(path, name, a.view())?;
            Ok(a)
        };
        let states = read2("states", 4)?;
        let actions = read2("actions", 2)?;
        let controls = read2("controls", 3)?;
        let collision: Array0<u8> =
            npz.by_name::<OwnedRepr<u8>, Ix0>("collision")
                .map_err(|e| LearnError::NpzRead {
                    path: path.to_path_buf(),
                    what: "npz array `collision`".into(),
                    message: e.to_string(),
                })?;
        for (name, rows) in [("actions", actions.nrows()), ("controls", controls.nrows())] {
            if rows != states.nrows() {
                return Err(LearnError::BadShape {
                    path: path.to_path_buf(),
                    array: name.to_string(),
                    message: format!("{rows} rows but `states` has {}", states.nrows()),
                });
            }
        }
        for (row, a) in actions.outer_iter().enumerate() {
            for (column, &value) in a.iter().enumerate() {
                if !(-1.0..=1.0).contains(&value) {
                    return Err(LearnError::BadShape {
                        path: path.to_path_buf(),
                        array: "actions".to_string(),
                        message: format!("row {row} column {column} is {value}, outside [-1, 1]"),
                    });
                }
            }
        }
        Ok(Self {
            states,
            actions,
            controls,
            collided: collision.into_scalar() != 0,
        })
    }
}

fn check_finite(path: &Path, name: &str, a: ArrayView2<f64>) -> Result<()> {
    for ((row, column), &value) in a.indexed_iter() {
        if !value.is_finite() {
            return Err(LearnError::NonFinite {
                path: path.to_path_buf(),
                array: name.to_string(),
                row,
                column,
                value,
            });
        }
    }
    Ok(())
}

/// Which part of the data an episode belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Fitting data.
    Train,
    /// Held out for model selection / early stopping.
    Val,
    /// Held out for the reported figures.
    Test,
}

impl Split {
    /// The lowercase name used in the manifest and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

/// Assigns `n` episodes to train/val/test in the thesis's 80 : 20 : 20 proportion (4 : 1 : 1;
/// 120 episodes → 80/20/20), by a shuffle seeded with `seed`, so the split is reproducible and
/// independent of episode order. With fewer than 3 episodes, everything is training data.
pub fn assign_splits(n: usize, seed: u64) -> Vec<Split> {
    let mut splits = vec![Split::Train; n];
    if n < 3 {
        return splits;
    }
    let n_val = (n as f64 / 6.0).round().max(1.0) as usize;
    let n_test = n_val;
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ SPLIT_SALT);
    order.shuffle(&mut rng);
    for &i in &order[..n_val] {
        splits[i] = Split::Val;
    }
    for &i in &order[n_val..n_val + n_test] {
        splits[i] = Split::Test;
    }
    splits
}

/// Salt mixed into the split seed so the split shuffle differs from the collection RNG stream.
const SPLIT_SALT: u64 = 0x5eed_5e1d;

/// One episode's entry in the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeEntry {
    /// File name relative to the dataset directory.
    pub file: String,
    /// Seed that reproduces this episode (spawn and actions).
    pub seed: u64,
    /// Which split it belongs to.
    pub split: Split,
    /// Number of recorded steps.
    pub steps: usize,
    /// Whether it ended in a collision.
    pub collided: bool,
    /// Map the episode was driven on.
    pub town: String,
}

/// The dataset's `manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always [`MANIFEST_FORMAT`].
    pub format: String,
    /// Simulation time step (s).
    pub dt: f64,
    /// Collection seed; with the settings below it reproduces the whole set.
    pub seed: u64,
    /// How the data was made (random-action settings, truth model), for the record.
    pub collection: serde_json::Value,
    /// The episodes, in collection order.
    pub episodes: Vec<EpisodeEntry>,
}

impl Manifest {
    /// Writes the manifest atomically into `dir`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        write_json_atomic(&dir.join(MANIFEST_FILE), self)
    }

    /// Reads `dir/manifest.json` and checks it: format tag, positive `dt`, and that every episode
    /// file it names exists.
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join(MANIFEST_FILE);
        let manifest: Manifest = read_json(&path)?;
        let bad = |message: String| LearnError::Manifest {
            path: path.clone(),
            message,
        };
        if manifest.format != MANIFEST_FORMAT {
            return Err(bad(format!(
                "format is `{}`, expected `{MANIFEST_FORMAT}`",
                manifest.format
            )));
        }
        if !(manifest.dt.is_finite() && manifest.dt > 0.0) {
            return Err(bad(format!("dt must be positive, found {}", manifest.dt)));
        }
        for (i, e) in manifest.episodes.iter().enumerate() {
            if !dir.join(&e.file).is_file() {
                return Err(bad(format!(
                    "episode {i} names `{}`, which does not exist in {}",
                    e.file,
                    dir.display()
                )));
            }
        }
        Ok(manifest)
    }
}

/// A dataset loaded into memory: the manifest and its episodes, validated.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// Directory it was read from.
    pub dir: PathBuf,
    /// Its manifest.
    pub manifest: Manifest,
    /// The episodes, in manifest order.
    pub episodes: Vec<Episode>,
}

impl Dataset {
    /// Reads and validates a whole dataset directory (manifest and every episode).
    pub fn load(dir: &Path) -> Result<Self> {
        let manifest = Manifest::read(dir)?;
        let mut episodes = Vec::with_capacity(manifest.episodes.len());
        for e in &manifest.episodes {
            let path = dir.join(&e.file);
            let ep = Episode::read_npz(&path)?;
            if ep.len() != e.steps {
                return Err(LearnError::Manifest {
                    path: dir.join(MANIFEST_FILE),
                    message: format!(
                        "`{}` has {} steps but the manifest says {}",
                        e.file,
                        ep.len(),
                        e.steps
                    ),
                });
            }
            episodes.push(ep);
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            manifest,
            episodes,
        })
    }

    /// The episodes of one split.
    pub fn split(&self, split: Split) -> Vec<&Episode> {
        self.manifest
            .episodes
            .iter()
            .zip(&self.episodes)
            .filter(|(e, _)| e.split == split)
            .map(|(_, ep)| ep)
            .collect()
    }

    /// Total number of recorded steps (samples).
    pub fn samples(&self) -> usize {
        self.episodes.iter().map(Episode::len).sum()
    }
}

/// Actions before a window's start that it carries (for models with action memory, such as the
/// residual correction): the residual model's memory.
pub use tarmac_cost::residual::PAST_ACTIONS;

/// A training/evaluation window: `horizon` transitions starting at one step of one episode,
/// translated so that the first state is at the origin (the model is translation invariant, and
/// local coordinates keep `f32` precise far from the map origin).
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// `(0, 0, yaw_0, v_0)`.
    pub start: [f64; 4],
    /// The [`PAST_ACTIONS`] actions before the start, oldest first; before the episode's first
    /// step they are `(0, 0)` (the car spawned at rest with released pedals and straight wheels).
    pub past: Vec<[f64; 2]>,
    /// `horizon` actions `(acc, steer)`.
    pub actions: Vec<[f64; 2]>,
    /// `horizon` true states after each action, in the same translated frame.
    pub targets: Vec<[f64; 4]>,
}

/// All sliding windows of `horizon` transitions (stride 1) in `episodes`.
pub fn windows(episodes: &[&Episode], horizon: usize) -> Vec<Window> {
    let mut out = Vec::new();
    for ep in episodes {
        if horizon == 0 || ep.transitions() < horizon {
            continue;
        }
        for t0 in 0..=ep.transitions() - horizon {
            let s0 = ep.states.row(t0);
            let (x0, y0) = (s0[0], s0[1]);
            let local = |t: usize| {
                let s = ep.states.row(t);
                [s[0] - x0, s[1] - y0, s[2], s[3]]
            };
            let past = (t0 as isize - PAST_ACTIONS as isize..t0 as isize)
                .map(|t| {
                    if t < 0 {
                        [0.0, 0.0]
                    } else {
                        [ep.actions[[t as usize, 0]], ep.actions[[t as usize, 1]]]
                    }
                })
                .collect();
            out.push(Window {
                start: local(t0),
                past,
                actions: (t0..t0 + horizon)
                    .map(|t| [ep.actions[[t, 0]], ep.actions[[t, 1]]])
                    .collect(),
                targets: (t0 + 1..=t0 + horizon).map(local).collect(),
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("tarmac-data-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn episode(n: usize) -> Episode {
        Episode {
            states: Array2::from_shape_fn((n, 4), |(i, j)| (i * 4 + j) as f64 * 0.1),
            actions: Array2::from_shape_fn((n, 2), |(i, j)| {
                if j == 0 { 0.5 } else { -0.1 * (i % 3) as f64 }
            }),
            controls: Array2::from_shape_fn((n, 3), |(_, j)| [0.5, 0.0, 0.0][j]),
            collided: true,
        }
    }

    fn write_set(dir: &Path, n_ep: usize) -> Manifest {
        let splits = assign_splits(n_ep, 1);
        let episodes = (0..n_ep)
            .map(|i| {
                let file = format!("episode_{i:04}.npz");
                let ep = episode(12);
                ep.write_npz(&dir.join(&file)).unwrap();
                EpisodeEntry {
                    file,
                    seed: i as u64,
                    split: splits[i],
                    steps: 12,
                    collided: true,
                    town: "Town01".into(),
                }
            })
            .collect();
        let m = Manifest {
            format: MANIFEST_FORMAT.into(),
            dt: 0.05,
            seed: 1,
            collection: serde_json::json!({}),
            episodes,
        };
        m.write(dir).unwrap();
        m
    }

    #[test]
    fn npz_round_trip() {
        let dir = tmpdir("rt");
        let ep = episode(7);
        let p = dir.join("e.npz");
        ep.write_npz(&p).unwrap();
        assert_eq!(Episode::read_npz(&p).unwrap(), ep);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn truncated_and_corrupted_npz_name_the_file() {
        let dir = tmpdir("bad");
        let p = dir.join("e.npz");
        episode(30).write_npz(&p).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        let trunc = dir.join("truncated.npz");
        std::fs::write(&trunc, &bytes[..bytes.len() / 2]).unwrap();
        let err = Episode::read_npz(&trunc).unwrap_err().to_string();
        assert!(err.contains("truncated.npz"), "{err}");
        let mut garbled = bytes.clone();
        for b in garbled.iter_mut().skip(100).take(400) {
            *b ^= 0xa5;
        }
        let corrupt = dir.join("corrupt.npz");
        std::fs::write(&corrupt, &garbled).unwrap();
        let err = Episode::read_npz(&corrupt).unwrap_err().to_string();
        assert!(err.contains("corrupt.npz"), "{err}");
        let junk = dir.join("junk.npz");
        std::fs::write(&junk, b"not a zip at all").unwrap();
        assert!(
            Episode::read_npz(&junk)
                .unwrap_err()
                .to_string()
                .contains("junk.npz")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn nan_samples_are_rejected_with_place() {
        let dir = tmpdir("nan");
        let mut ep = episode(9);
        ep.states[[5, 3]] = f64::NAN;
        let p = dir.join("nan.npz");
        ep.write_npz(&p).unwrap();
        let err = Episode::read_npz(&p).unwrap_err();
        assert!(
            matches!(&err, LearnError::NonFinite { row: 5, column: 3, array, .. } if array == "states"),
            "{err}"
        );
        assert!(err.to_string().contains("nan.npz"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn manifest_naming_a_missing_file_is_an_error() {
        let dir = tmpdir("missing");
        write_set(&dir, 6);
        std::fs::remove_file(dir.join("episode_0003.npz")).unwrap();
        let err = Dataset::load(&dir).unwrap_err().to_string();
        assert!(
            err.contains("manifest.json") && err.contains("episode_0003.npz"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn dataset_loads_and_splits_4_1_1() {
        let dir = tmpdir("ok");
        write_set(&dir, 12);
        let ds = Dataset::load(&dir).unwrap();
        assert_eq!(ds.split(Split::Train).len(), 8);
        assert_eq!(ds.split(Split::Val).len(), 2);
        assert_eq!(ds.split(Split::Test).len(), 2);
        assert_eq!(ds.samples(), 144);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn splits_are_80_20_20_for_120_episodes_and_reproducible() {
        let s = assign_splits(120, 7);
        let count = |k| s.iter().filter(|&&x| x == k).count();
        assert_eq!(
            (count(Split::Train), count(Split::Val), count(Split::Test)),
            (80, 20, 20)
        );
        assert_eq!(s, assign_splits(120, 7));
        assert_ne!(s, assign_splits(120, 8));
    }

    #[test]
    fn windows_are_local_and_aligned() {
        let ep = episode(12);
        let w = windows(&[&ep], 10);
        assert_eq!(w.len(), 2);
        assert_eq!(w[1].start[0], 0.0);
        assert_eq!(w[1].start[2], ep.states[[1, 2]]);
        assert!((w[1].targets[0][0] - (ep.states[[2, 0]] - ep.states[[1, 0]])).abs() < 1e-12);
        assert_eq!(w[1].actions[9], [ep.actions[[10, 0]], ep.actions[[10, 1]]]);
        assert_eq!(w[1].past.len(), PAST_ACTIONS);
        assert_eq!(
            w[1].past[PAST_ACTIONS - 1],
            [ep.actions[[0, 0]], ep.actions[[0, 1]]]
        );
        assert_eq!(w[1].past[0], [0.0, 0.0]);
        assert!(windows(&[&ep], 12).is_empty());
    }
}

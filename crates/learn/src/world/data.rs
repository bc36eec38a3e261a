//! The world-model dataset on disk and the windows the model trains on (SPEC §3; thesis §4.2.2).
//!
//! A dataset directory holds a `manifest.json` ([`WorldManifest`]) and one `episode_NNNN.npz`
//! (deflate-compressed) per episode, readable with numpy alone:
//!
//! - `frames`  `uint8 [N, C, ⌈H·W/8⌉]` — each frame's channels bit-packed in numpy's order: bit 7
//!   of byte 0 is pixel `(0, 0)`, pixels row-major. Unpack with
//!   `np.unpackbits(frames, axis=-1, count=H*W).reshape(N, C, H, W)`.
//! - `shape`   `int64 [4]` = `(N, C, H, W)`.
//! - `ego`     `float64 [N, 4]` — ego `(x, y, yaw, v)` (world frame, centre of gravity) when frame
//!   `t` was rendered.
//! - `actions` `float64 [N, 2]` — the expert's model action `(acc, steer) ∈ [-1, 1]²` applied
//!   after frame `t` (`acc = throttle`, or `−brake` when braking: thesis eq. 4.11, the convention
//!   of the ego data in [`crate::data`]).
//! - `light`   `uint8 [N]` — the light governing the ego's lane: the one of the first junction
//!   lane of the route within [`LIGHT_LOOKAHEAD_M`] ahead (0 none, 1 green, 2 yellow, 3 red).
//! - `turning` `uint8 [N]` — 1 where the ego is turning at frame `t` (`|yaw rate| ≥`
//!   [`TURN_YAW_RATE`], the yaw rate a central difference over ±[`YAW_RATE_HALF_SPAN`] frames).
//! - `radar`   `float32 [N, 8]` — the simulator's eight radar readings (m, 0 = nothing).
//! - `target`  `float64 [N, 4]` (optional; datasets collected before the policy issue lack it) —
//!   the planner agents' target at frame `t`: the route point `(x, y, yaw)` (world frame) their
//!   look-ahead rule picks, and the desired speed `v_des` (m/s) of their speed governor
//!   (`tarmac_agents::route_target`). The policy network trains towards it.
//!
//! An episode is a contiguous piece of one drive; a drive cut into several pieces (see
//! [`crate::world::collect`]) gives several episodes, so no window ever spans a cut. Splits are by
//! drive (all pieces of one drive share its split), 4 : 1 : 1 by [`crate::data::assign_splits`].
//!
//! Windows ([`world_windows`], [`fill_window`]) take `context` past and `horizon` future frames
//! `stride` frames apart, a channel subset in model order, optionally re-projected into the ego
//! frame of the last context frame ([`reproject`]) so that only the world's own motion remains.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use ndarray::{Array, Array1, Array2, Array3, Dimension, Ix1, Ix2, Ix3, OwnedRepr};
use ndarray_npy::{NpzReader, NpzWriter, ReadableElement};
use serde::{Deserialize, Serialize};
use tarmac_geom::{Pose2, ego_to_pixel, pixel_center};

use crate::atomic::{read_json, write_atomic, write_json_atomic};
use crate::data::{MANIFEST_FILE, Split};
use crate::error::{LearnError, Result};

/// The manifest's format tag; bumped when the layout changes incompatibly.
pub const WORLD_FORMAT: &str = "tarmac.world-dataset.v1";

/// Yaw rate (rad/s, ≈ 8.6°/s) from which a frame is a turning frame: over one second the scene
/// rotates by more than 8°, which moves a pixel at the frame's far edge by more than 5 m. Curves
/// of a radius below ≈ 50 m at the expert's 8 m/s, and every junction turn, are turning.
pub const TURN_YAW_RATE: f64 = 0.15;

/// Half span (frames) of the central difference that gives the yaw rate of a frame (±0.25 s).
pub const YAW_RATE_HALF_SPAN: usize = 5;

/// How far ahead along the route (m) the governing light is looked for.
pub const LIGHT_LOOKAHEAD_M: f64 = 50.0;

/// Number of radar readings per frame.
pub const RADAR_BEAMS: usize = 8;

/// Frame rate of the recordings (Hz), SPEC §1 (`1 / DT`).
pub const RATE_HZ: f64 = 20.0;

/// Bytes of one bit-packed `H × W` channel: `⌈H·W/8⌉`.
pub fn packed_len(height: usize, width: usize) -> usize {
    (height * width).div_ceil(8)
}

/// Packs a dense `[C, H, W]` raster (any non-zero value is set) into `C` channels of
/// [`packed_len`] bytes each, in numpy's `packbits` order (see the module docs).
pub fn pack_dense(dense: &[u8], channels: usize, height: usize, width: usize) -> Vec<u8> {
    let n = height * width;
    let per = packed_len(height, width);
    let mut out = vec![0u8; channels * per];
    for c in 0..channels {
        let src = &dense[c * n..(c + 1) * n];
        let dst = &mut out[c * per..(c + 1) * per];
        for (p, &v) in src.iter().enumerate() {
            if v != 0 {
                dst[p / 8] |= 0x80 >> (p % 8);
            }
        }
    }
    out
}

/// The geometry and channel names of a dataset's frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameSpec {
    /// Rows `H`.
    pub height: usize,
    /// Columns `W`.
    pub width: usize,
    /// Metres per pixel.
    pub meters_per_pixel: f64,
    /// Channel names in frame order (`tarmac_bev::Channel::name`).
    pub channels: Vec<String>,
    /// Frames per second (20).
    pub rate_hz: f64,
}

/// One episode's entry in the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldEpisodeEntry {
    /// File name relative to the dataset directory.
    pub file: String,
    /// Seed of the drive this episode comes from (route choice, traffic).
    pub seed: u64,
    /// Map it was driven on.
    pub town: String,
    /// Which split it belongs to (that of its drive).
    pub split: Split,
    /// Number of frames `N`.
    pub frames: usize,
    /// Number of turning frames among them.
    pub turning_frames: usize,
    /// Index of the drive it was cut from.
    pub drive: usize,
    /// Its first frame's step within the drive.
    pub start: usize,
}

/// The dataset's `manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldManifest {
    /// Always [`WORLD_FORMAT`].
    pub format: String,
    /// The BEV channel-table version its channel names follow
    /// ([`tarmac_geom::CHANNEL_TABLE_VERSION`]; 1 when the file predates the field).
    #[serde(default = "crate::channels::unrecorded_channel_table")]
    pub channel_table: u32,
    /// Collection seed; with the settings it reproduces the whole set.
    pub seed: u64,
    /// Towns driven, in the round-robin order of the drives.
    pub towns: Vec<String>,
    /// Traffic level (`empty`, `regular`, `dense`).
    pub traffic: String,
    /// Step budget of one drive.
    pub steps_per_episode: usize,
    /// Frame geometry and channels.
    pub frame: FrameSpec,
    /// Yaw-rate threshold of the turning flags (rad/s).
    pub turn_yaw_rate: f64,
    /// The remaining collection settings and statistics, for the record.
    pub collection: serde_json::Value,
    /// The episodes, in order.
    pub episodes: Vec<WorldEpisodeEntry>,
    /// Total frames.
    pub frames: usize,
    /// Total turning frames.
    pub turning_frames: usize,
    /// `turning_frames / frames`.
    pub turning_share: f64,
}

impl WorldManifest {
    /// Writes the manifest atomically into `dir`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        write_json_atomic(&dir.join(MANIFEST_FILE), self)
    }

    /// Reads `dir/manifest.json` and checks its format tag, frame spec, totals and that every
    /// episode file exists.
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join(MANIFEST_FILE);
        let m: WorldManifest = read_json(&path)?;
        let bad = |message: String| LearnError::Manifest {
            path: path.clone(),
            message,
        };
        if m.format != WORLD_FORMAT {
            return Err(bad(format!(
                "format is `{}`, expected `{WORLD_FORMAT}`",
                m.format
            )));
        }
        crate::channels::check_channel_table(
            &path,
            m.channel_table,
            "re-collect the dataset with this build",
        )?;
        let f = &m.frame;
        if f.height == 0 || f.width == 0 || f.channels.is_empty() {
            return Err(bad(format!(
                "frame must have a positive size and channels, found {}×{} with {} channels",
                f.height,
                f.width,
                f.channels.len()
            )));
        }
        if !(f.meters_per_pixel.is_finite() && f.meters_per_pixel > 0.0) {
            return Err(bad(format!(
                "frame.meters_per_pixel must be positive, found {}",
                f.meters_per_pixel
            )));
        }
        if !(f.rate_hz.is_finite() && f.rate_hz > 0.0) {
            return Err(bad(format!(
                "frame.rate_hz must be positive, found {}",
                f.rate_hz
            )));
        }
        for (i, e) in m.episodes.iter().enumerate() {
            if !dir.join(&e.file).is_file() {
                return Err(bad(format!(
                    "episode {i} names `{}`, which does not exist in {}",
                    e.file,
                    dir.display()
                )));
            }
            if e.turning_frames > e.frames {
                return Err(bad(format!(
                    "episode {i} (`{}`) has {} turning frames of {}",
                    e.file, e.turning_frames, e.frames
                )));
            }
        }
        let frames: usize = m.episodes.iter().map(|e| e.frames).sum();
        let turning: usize = m.episodes.iter().map(|e| e.turning_frames).sum();
        if frames != m.frames || turning != m.turning_frames {
            return Err(bad(format!(
                "totals say {} frames ({} turning) but the episodes add up to {frames} ({turning})",
                m.frames, m.turning_frames
            )));
        }
        Ok(m)
    }
}

/// The turning share `turning / frames` (0 for no frames).
pub fn turning_share(turning: usize, frames: usize) -> f64 {
    if frames == 0 {
        0.0
    } else {
        turning as f64 / frames as f64
    }
}

/// One episode in memory, frames still bit-packed.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldEpisode {
    /// `(N, C, H, W)`.
    pub shape: [usize; 4],
    /// `[N, 4]`: ego `(x, y, yaw, v)` at each frame.
    pub ego: Array2<f64>,
    /// `[N, 2]`: expert action `(acc, steer)` after each frame.
    pub actions: Array2<f64>,
    /// `[N]`: governing light (0 none, 1 green, 2 yellow, 3 red).
    pub light: Vec<u8>,
    /// `[N]`: turning flags.
    pub turning: Vec<bool>,
    /// `[N, 8]`: radar readings (m).
    pub radar: Array2<f32>,
    /// `[N, 4]`: the planner agents' target `(x, y, yaw, v_des)` at each frame, when recorded.
    pub target: Option<Array2<f64>>,
    /// `[N, C, ⌈H·W/8⌉]` packed frames.
    frames: Array3<u8>,
}

/// Where in-memory episodes are "from" in error messages.
const IN_MEMORY: &str = "(in memory)";

impl WorldEpisode {
    /// An FNV-1a checksum of everything the episode holds (frames, ego states, actions, lights,
    /// turning flags, radars, targets): what a cache built from it is keyed by, so a changed
    /// episode never reuses results built from its old content.
    pub fn content_fnv1a(&self) -> String {
        let mut h = tarmac_sim::hash::Fnv1a::new();
        for d in self.shape {
            h.u64(d as u64);
        }
        for a in [&self.ego, &self.actions] {
            h.u64(a.len() as u64);
            a.iter().for_each(|&v| h.f64(v));
        }
        h.bytes(&self.light);
        h.bytes(
            &self
                .turning
                .iter()
                .map(|&t| u8::from(t))
                .collect::<Vec<_>>(),
        );
        h.u64(self.radar.len() as u64);
        self.radar.iter().for_each(|&v| h.f64(f64::from(v)));
        match &self.target {
            None => h.u64(0),
            Some(t) => {
                h.u64(1 + t.len() as u64);
                t.iter().for_each(|&v| h.f64(v));
            }
        }
        h.u64(self.frames.len() as u64);
        match self.frames.as_slice() {
            Some(bytes) => h.bytes(bytes),
            None => self.frames.iter().for_each(|&b| h.bytes(&[b])),
        }
        format!("{:016x}", h.finish())
    }

    /// An episode from its parts; `frames` holds `N · C · ⌈H·W/8⌉` packed bytes ([`pack_dense`]
    /// per frame). Checks every shape and value as [`WorldEpisode::read_npz`] does.
    pub fn from_packed(
        shape: [usize; 4],
        frames: Vec<u8>,
        ego: Array2<f64>,
        actions: Array2<f64>,
        light: Vec<u8>,
        turning: Vec<bool>,
        radar: Array2<f32>,
    ) -> Result<Self> {
        let path = Path::new(IN_MEMORY);
        let [n, c, h, w] = shape;
        let frames = Array3::from_shape_vec((n, c, packed_len(h, w)), frames).map_err(|e| {
            LearnError::BadShape {
                path: path.to_path_buf(),
                array: "frames".into(),
                message: format!("for shape {shape:?}: {e}"),
            }
        })?;
        let ep = WorldEpisode {
            shape,
            ego,
            actions,
            light,
            turning,
            radar,
            target: None,
            frames,
        };
        ep.validate(path)?;
        Ok(ep)
    }

    /// Adds the planner agents' targets `[N, 4]` (`x, y, yaw, v_des`), checked like a read one.
    pub fn with_target(mut self, target: Array2<f64>) -> Result<Self> {
        self.target = Some(target);
        self.validate(Path::new(IN_MEMORY))?;
        Ok(self)
    }

    /// Number of frames `N`.
    pub fn len(&self) -> usize {
        self.shape[0]
    }

    /// Whether the episode has no frames.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of turning frames.
    pub fn turning_frames(&self) -> usize {
        self.turning.iter().filter(|&&t| t).count()
    }

    /// All frames bit-packed, `[N, C, ⌈H·W/8⌉]` (the `.npz`'s `frames` array).
    pub fn packed_frames(&self) -> &Array3<u8> {
        &self.frames
    }

    /// The packed bytes of channel `c` of frame `t`.
    pub fn packed_channel(&self, t: usize, c: usize) -> &[u8] {
        let row = self.frames.slice(ndarray::s![t, c, ..]);
        row.to_slice().expect("standard layout")
    }

    /// Channel `c` of frame `t` into `out[H*W]` as 0.0 / 1.0. Panics when `t`, `c` or the length
    /// of `out` are out of range (a programming error, not bad data).
    pub fn unpack_channel(&self, t: usize, c: usize, out: &mut [f32]) {
        let n = self.shape[2] * self.shape[3];
        assert_eq!(out.len(), n, "unpack_channel: out must hold H*W values");
        let bytes = self.packed_channel(t, c);
        for (p, o) in out.iter_mut().enumerate() {
            *o = f32::from((bytes[p / 8] >> (7 - p % 8)) & 1);
        }
    }

    /// Ego pose `(x, y, yaw)` at frame `t`.
    pub fn pose(&self, t: usize) -> [f64; 3] {
        [self.ego[[t, 0]], self.ego[[t, 1]], self.ego[[t, 2]]]
    }

    /// Writes the episode as `.npz` to `path`, atomically.
    pub fn write_npz(&self, path: &Path) -> Result<()> {
        let err = |e: ndarray_npy::WriteNpzError| LearnError::NpzWrite {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let mut w = NpzWriter::new_compressed(std::io::Cursor::new(Vec::new()));
        w.add_array("frames", &self.frames).map_err(err)?;
        let shape: Array1<i64> = self.shape.iter().map(|&s| s as i64).collect();
        w.add_array("shape", &shape).map_err(err)?;
        w.add_array("ego", &self.ego).map_err(err)?;
        w.add_array("actions", &self.actions).map_err(err)?;
        w.add_array("light", &Array1::from(self.light.clone()))
            .map_err(err)?;
        let turning: Array1<u8> = self.turning.iter().map(|&t| u8::from(t)).collect();
        w.add_array("turning", &turning).map_err(err)?;
        w.add_array("radar", &self.radar).map_err(err)?;
        if let Some(target) = &self.target {
            w.add_array("target", target).map_err(err)?;
        }
        let bytes = w.finish().map_err(err)?.into_inner();
        write_atomic(path, &bytes)
    }

    /// Reads and validates an episode `.npz` (shapes consistent with `shape`, finite values,
    /// actions in `[-1, 1]`, light codes ≤ 3, flags 0/1). Errors name the file and the array.
    pub fn read_npz(path: &Path) -> Result<Self> {
        let mut npz = crate::npz::open(path)?;
        let shape_arr: Array1<i64> = read_array::<i64, Ix1>(&mut npz, path, "shape")?;
        if shape_arr.len() != 4 || shape_arr.iter().any(|&s| s < 0) {
            return Err(LearnError::BadShape {
                path: path.to_path_buf(),
                array: "shape".into(),
                message: format!("expected 4 non-negative sizes (N, C, H, W), found {shape_arr}"),
            });
        }
        let shape = [0, 1, 2, 3].map(|i| shape_arr[i] as usize);
        let frames = read_array::<u8, Ix3>(&mut npz, path, "frames")?;
        let ego = read_array::<f64, Ix2>(&mut npz, path, "ego")?;
        let actions = read_array::<f64, Ix2>(&mut npz, path, "actions")?;
        let light = read_array::<u8, Ix1>(&mut npz, path, "light")?.to_vec();
        let turning_raw = read_array::<u8, Ix1>(&mut npz, path, "turning")?;
        let radar = read_array::<f32, Ix2>(&mut npz, path, "radar")?;
        let has_target = npz
            .names()
            .map_err(|e| LearnError::NpzRead {
                path: path.to_path_buf(),
                what: "npz archive".into(),
                message: e.to_string(),
            })?
            .iter()
            .any(|n| n == "target" || n == "target.npy");
        let target = if has_target {
            Some(read_array::<f64, Ix2>(&mut npz, path, "target")?)
        } else {
            None
        };
        if let Some((i, &v)) = turning_raw.iter().enumerate().find(|(_, v)| **v > 1) {
            return Err(LearnError::BadValue {
                path: path.to_path_buf(),
                array: "turning".into(),
                index: format!("row {i}"),
                message: format!("{v} is not a flag (0 or 1)"),
            });
        }
        let ep = WorldEpisode {
            shape,
            ego,
            actions,
            light,
            turning: turning_raw.iter().map(|&v| v == 1).collect(),
            radar,
            target,
            frames,
        };
        ep.validate(path)?;
        Ok(ep)
    }

    /// Checks shapes and values; errors name `path`.
    fn validate(&self, path: &Path) -> Result<()> {
        let [n, c, h, w] = self.shape;
        let shape_err = |array: &str, message: String| LearnError::BadShape {
            path: path.to_path_buf(),
            array: array.into(),
            message,
        };
        let want = [n, c, packed_len(h, w)];
        if self.frames.shape() != want {
            return Err(shape_err(
                "frames",
                format!(
                    "expected {want:?} for shape (N, C, H, W) = {:?}, found {:?}",
                    self.shape,
                    self.frames.shape()
                ),
            ));
        }
        let no_target = [n, 4];
        let target_shape = self.target.as_ref().map_or(&no_target[..], |t| t.shape());
        for (name, found, cols) in [
            ("ego", self.ego.shape(), 4),
            ("actions", self.actions.shape(), 2),
            ("radar", self.radar.shape(), RADAR_BEAMS),
            ("target", target_shape, 4),
        ] {
            if found != [n, cols] {
                return Err(shape_err(
                    name,
                    format!("expected [{n}, {cols}], found {found:?}"),
                ));
            }
        }
        for (name, len) in [("light", self.light.len()), ("turning", self.turning.len())] {
            if len != n {
                return Err(shape_err(name, format!("expected [{n}], found [{len}]")));
            }
        }
        let non_finite = |array: &str, a: &Array2<f64>| {
            a.indexed_iter()
                .find(|(_, v)| !v.is_finite())
                .map(|((row, column), &value)| LearnError::NonFinite {
                    path: path.to_path_buf(),
                    array: array.into(),
                    row,
                    column,
                    value,
                })
        };
        if let Some(e) = non_finite("ego", &self.ego) {
            return Err(e);
        }
        if let Some(e) = non_finite("actions", &self.actions) {
            return Err(e);
        }
        if let Some(e) = non_finite("radar", &self.radar.mapv(f64::from)) {
            return Err(e);
        }
        if let Some(e) = self.target.as_ref().and_then(|t| non_finite("target", t)) {
            return Err(e);
        }
        if let Some(((row, column), v)) = self
            .actions
            .indexed_iter()
            .find(|(_, v)| !(-1.0..=1.0).contains(*v))
        {
            return Err(LearnError::BadValue {
                path: path.to_path_buf(),
                array: "actions".into(),
                index: format!("row {row} column {column}"),
                message: format!("{v} is outside [-1, 1]"),
            });
        }
        if let Some((i, v)) = self.light.iter().enumerate().find(|(_, v)| **v > 3) {
            return Err(LearnError::BadValue {
                path: path.to_path_buf(),
                array: "light".into(),
                index: format!("row {i}"),
                message: format!("{v} is not a light code (0 none, 1 green, 2 yellow, 3 red)"),
            });
        }
        Ok(())
    }
}

/// Reads array `name` of element type `T` and dimension `D`, naming file and array on failure.
fn read_array<T: ReadableElement, D: Dimension>(
    npz: &mut NpzReader<BufReader<File>>,
    path: &Path,
    name: &str,
) -> Result<Array<T, D>> {
    npz.by_name::<OwnedRepr<T>, D>(name)
        .map_err(|e| LearnError::NpzRead {
            path: path.to_path_buf(),
            what: format!("npz array `{name}`"),
            message: e.to_string(),
        })
}

/// A world dataset in memory: its manifest and every episode, validated against each other.
#[derive(Debug, Clone)]
pub struct WorldDataset {
    /// The manifest.
    pub manifest: WorldManifest,
    /// The episodes, in manifest order.
    pub episodes: Vec<WorldEpisode>,
}

impl WorldDataset {
    /// Reads and validates a dataset directory: the manifest, then every episode, whose frame
    /// shape, frame count and turning count must match the manifest.
    pub fn load(dir: &Path) -> Result<Self> {
        let manifest = WorldManifest::read(dir)?;
        let mpath = dir.join(MANIFEST_FILE);
        let f = &manifest.frame;
        let mut episodes = Vec::with_capacity(manifest.episodes.len());
        for e in &manifest.episodes {
            let path = dir.join(&e.file);
            let ep = WorldEpisode::read_npz(&path)?;
            let [n, c, h, w] = ep.shape;
            if [c, h, w] != [f.channels.len(), f.height, f.width] {
                return Err(LearnError::BadShape {
                    path,
                    array: "shape".into(),
                    message: format!(
                        "frames are {c}×{h}×{w} but the manifest says {}×{}×{}",
                        f.channels.len(),
                        f.height,
                        f.width
                    ),
                });
            }
            if n != e.frames || ep.turning_frames() != e.turning_frames {
                return Err(LearnError::Manifest {
                    path: mpath,
                    message: format!(
                        "`{}` has {n} frames ({} turning) but the manifest says {} ({})",
                        e.file,
                        ep.turning_frames(),
                        e.frames,
                        e.turning_frames
                    ),
                });
            }
            episodes.push(ep);
        }
        Ok(Self { manifest, episodes })
    }

    /// A dataset of in-memory episodes (tests, synthetic data): a manifest is made for them, with
    /// `frame`'s geometry, seed 0 and no towns. Episodes must match `frame`'s shape.
    pub fn in_memory(frame: FrameSpec, episodes: Vec<(WorldEpisode, Split)>) -> Result<Self> {
        let mut entries = Vec::with_capacity(episodes.len());
        for (i, (ep, split)) in episodes.iter().enumerate() {
            let [_, c, h, w] = ep.shape;
            if [c, h, w] != [frame.channels.len(), frame.height, frame.width] {
                return Err(LearnError::BadShape {
                    path: PathBuf::from(IN_MEMORY),
                    array: "shape".into(),
                    message: format!("episode {i} is {c}×{h}×{w}, the frame spec differs"),
                });
            }
            entries.push(WorldEpisodeEntry {
                file: format!("episode_{i:04}.npz"),
                seed: 0,
                town: String::new(),
                split: *split,
                frames: ep.len(),
                turning_frames: ep.turning_frames(),
                drive: i,
                start: 0,
            });
        }
        let frames = entries.iter().map(|e| e.frames).sum();
        let turning = entries.iter().map(|e| e.turning_frames).sum();
        Ok(Self {
            manifest: WorldManifest {
                format: WORLD_FORMAT.into(),
                channel_table: crate::channels::current_channel_table(),
                seed: 0,
                towns: Vec::new(),
                traffic: String::new(),
                steps_per_episode: 0,
                frame,
                turn_yaw_rate: TURN_YAW_RATE,
                collection: serde_json::Value::Null,
                episodes: entries,
                frames,
                turning_frames: turning,
                turning_share: turning_share(turning, frames),
            },
            episodes: episodes.into_iter().map(|(e, _)| e).collect(),
        })
    }

    /// Indices of the episodes in `split`.
    pub fn split(&self, split: Split) -> Vec<usize> {
        self.manifest
            .episodes
            .iter()
            .enumerate()
            .filter(|(_, e)| e.split == split)
            .map(|(i, _)| i)
            .collect()
    }

    /// The channel names in frame order.
    pub fn channel_names(&self) -> &[String] {
        &self.manifest.frame.channels
    }

    /// The frame channel named `name` (`tarmac_bev::Channel::name` spelling), if present.
    pub fn channel_index(&self, name: &str) -> Option<usize> {
        self.channel_names().iter().position(|c| c == name)
    }
}

/// What a training/evaluation window is made of.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WindowSpec {
    /// `N` past frames (the last one is "now").
    pub context: usize,
    /// `T` future frames.
    pub horizon: usize,
    /// Frames between samples: 1 = 20 Hz (simple case), 4 = 5 Hz (hard case).
    pub stride: usize,
    /// Dataset channel indices, in model order.
    pub channels: Vec<usize>,
    /// Re-project every frame into the ego frame of the last context frame.
    pub compensate: bool,
}

impl WindowSpec {
    /// Frames in a window, `N + T`.
    pub fn frames(&self) -> usize {
        self.context + self.horizon
    }

    /// Episode frames a window spans, `(N + T − 1) · stride + 1` (0 for an empty window).
    pub fn span(&self) -> usize {
        match self.frames() {
            0 => 0,
            k => (k - 1) * self.stride.max(1) + 1,
        }
    }

    /// Episode frame of window frame `k` for a window starting at `start`.
    pub fn frame_at(&self, start: usize, k: usize) -> usize {
        start + k * self.stride.max(1)
    }
}

/// One window: an episode and its first frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WorldWindow {
    /// Index into [`WorldDataset::episodes`].
    pub episode: usize,
    /// Episode frame of the window's first context frame.
    pub start: usize,
    /// Whether the majority of the window's future frames are turning frames.
    pub turning: bool,
}

/// Every window of `spec` in the episodes of `split`, sliding by one frame; `turning` when the
/// majority (more than half) of the window's future frames are turning frames. Empty when the
/// spec has no context frame.
pub fn world_windows(ds: &WorldDataset, split: Split, spec: &WindowSpec) -> Vec<WorldWindow> {
    let mut out = Vec::new();
    if spec.context == 0 {
        return out;
    }
    let span = spec.span();
    for e in ds.split(split) {
        let ep = &ds.episodes[e];
        if ep.len() < span {
            continue;
        }
        for start in 0..=ep.len() - span {
            let turns = (spec.context..spec.frames())
                .filter(|&k| ep.turning[spec.frame_at(start, k)])
                .count();
            out.push(WorldWindow {
                episode: e,
                start,
                turning: 2 * turns > spec.horizon,
            });
        }
    }
    out
}

/// Writes window `w`'s `N + T` frames, channels `spec.channels`, as `f32` 0/1 into
/// `out[(N+T) · C' · H · W]` (frame-major, then channel, row, column). With `spec.compensate`,
/// every frame is re-projected into the ego frame of the last context frame ([`reproject`]).
/// Panics when the window, a channel or `out`'s length do not fit the dataset (programming
/// errors: windows come from [`world_windows`]).
pub fn fill_window(ds: &WorldDataset, w: &WorldWindow, spec: &WindowSpec, out: &mut [f32]) {
    let ep = &ds.episodes[w.episode];
    let [_, _, h, wd] = ep.shape;
    let hw = h * wd;
    let cs = spec.channels.len();
    assert_eq!(
        out.len(),
        spec.frames() * cs * hw,
        "fill_window: out must hold (N+T)*C'*H*W values"
    );
    let now = ep.pose(spec.frame_at(w.start, spec.context.saturating_sub(1)));
    let mut scratch = if spec.compensate {
        vec![0.0f32; cs * hw]
    } else {
        Vec::new()
    };
    let res = ds.manifest.frame.meters_per_pixel;
    for (k, dst) in out.chunks_exact_mut(cs * hw).enumerate() {
        let t = spec.frame_at(w.start, k);
        let target: &mut [f32] = if spec.compensate { &mut scratch } else { dst };
        for (slot, &c) in spec.channels.iter().enumerate() {
            ep.unpack_channel(t, c, &mut target[slot * hw..(slot + 1) * hw]);
        }
        if spec.compensate {
            reproject(&scratch, ep.pose(t), now, h, wd, res, dst);
        }
    }
}

/// Where `channels` (a model's channel names) hold `road` and `offroad`: in a re-projected frame
/// a pixel the ego saw is one or the other, and every channel is 0 elsewhere ([`reproject`]), so
/// the two give the pixels a compensated frame covers. `None` when either is missing.
pub fn coverage_channels<S: AsRef<str>>(channels: &[S]) -> Option<(usize, usize)> {
    let find = |name: &str| channels.iter().position(|c| c.as_ref() == name);
    find("road").zip(find("offroad"))
}

/// Re-projects a `[C, H, W]` frame rendered at world pose `src_pose = (x, y, yaw)` into the ego
/// frame at `dst_pose`, nearest neighbour: every output pixel takes the source pixel that covers
/// the same world point, or 0 where that point is outside the source frame. Frame geometry as
/// SPEC §1 / `tarmac_bev::BevConfig`: the pose's point is the midpoint of the bottom edge, the
/// heading points up, `res` metres per pixel. Panics when `src` or `out` is not `C·H·W` long.
pub fn reproject(
    src: &[f32],
    src_pose: [f64; 3],
    dst_pose: [f64; 3],
    h: usize,
    w: usize,
    res: f64,
    out: &mut [f32],
) {
    let hw = h * w;
    assert!(
        hw > 0 && src.len().is_multiple_of(hw) && out.len() == src.len(),
        "reproject: src and out must both be C*H*W long"
    );
    let c = src.len() / hw;
    let dst = Pose2::new(dst_pose[0], dst_pose[1], dst_pose[2]).frame();
    let src_frame = Pose2::new(src_pose[0], src_pose[1], src_pose[2]).frame();
    for i in 0..h {
        for j in 0..w {
            // Destination pixel centre in the destination ego frame, then in the world; the same
            // world point in the source ego frame, then in source pixels.
            let (fwd, left) = pixel_center(h, w, res, i, j);
            let world = dst.to_world([fwd, left]);
            let [fwd_s, left_s] = src_frame.to_local(world);
            let (u, v) = ego_to_pixel(h, w, res, fwd_s, left_s);
            let inside = u >= 0.0 && v >= 0.0 && u < w as f64 && v < h as f64;
            let p = i * w + j;
            if inside {
                let q = (v.floor() as usize) * w + u.floor() as usize;
                for ch in 0..c {
                    out[ch * hw + p] = src[ch * hw + q];
                }
            } else {
                for ch in 0..c {
                    out[ch * hw + p] = 0.0;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;

//! Constant-velocity extrapolation of the vehicles in a window of BEV frames: a hand-made
//! predictor that tracks every vehicle blob of the newest frame back to where it was in earlier
//! frames (block matching) and moves it on at that velocity.
//!
//! It serves twice. In the evaluation it is a second baseline beside the repeated last frame: how
//! much of the vehicles' future a model that knows nothing but "cars keep going" gets, so a world
//! model's score can be read against both. And it can be the world model's anchor
//! ([`crate::world::model::WorldModelConfig::velocity_anchor`]): the decoder then starts from the
//! extrapolated frame and learns what constant velocity gets wrong (braking, turning, cars
//! entering the frame). Written by hand: labelling and matching a few small blobs on a 64 × 64
//! plane is a few dozen lines, and no crate does the matching.
//!
//! In the ego-motion-compensated mode every context frame is in the newest frame's ego frame, so
//! a blob's displacement is the vehicle's own motion; in the plain mode it is the motion relative
//! to the ego.

use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// One vehicle blob of the newest frame and its velocity in pixels per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// The blob's pixels `(row, col)`.
    pixels: Vec<(i32, i32)>,
    /// Velocity along rows, pixels per frame.
    v_row: f64,
    /// Velocity along columns, pixels per frame.
    v_col: f64,
}

impl Track {
    /// Velocity `(rows, cols)` in pixels per frame.
    pub fn velocity(&self) -> (f64, f64) {
        (self.v_row, self.v_col)
    }

    /// Number of pixels of the blob.
    pub fn len(&self) -> usize {
        self.pixels.len()
    }

    /// Whether the blob is empty (never, for a tracked blob).
    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }
}

/// The 4-connected components of the pixels above 0.5 of a `size × size` plane (row-major).
fn blobs(plane: &[f32], size: usize) -> Vec<Vec<(i32, i32)>> {
    let mut seen = vec![false; plane.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..plane.len() {
        if seen[start] || plane[start] <= 0.5 {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut blob = Vec::new();
        while let Some(p) = stack.pop() {
            let (r, c) = (p / size, p % size);
            blob.push((r as i32, c as i32));
            let mut visit = |q: usize| {
                if !seen[q] && plane[q] > 0.5 {
                    seen[q] = true;
                    stack.push(q);
                }
            };
            if r > 0 {
                visit(p - size);
            }
            if r + 1 < size {
                visit(p + size);
            }
            if c > 0 {
                visit(p - 1);
            }
            if c + 1 < size {
                visit(p + 1);
            }
        }
        out.push(blob);
    }
    out
}

/// Where `blob` was in `earlier`: the offset within `±max_shift` pixels of `around` that lands
/// the most of its pixels on pixels of `earlier` (ties: the one nearest `around`), or `None` if
/// none lands any.
fn displacement(
    blob: &[(i32, i32)],
    earlier: &[f32],
    size: usize,
    around: (i32, i32),
    max_shift: usize,
) -> Option<(i32, i32)> {
    let s = size as i32;
    let m = max_shift as i32;
    let on =
        |r: i32, c: i32| r >= 0 && r < s && c >= 0 && c < s && earlier[(r * s + c) as usize] > 0.5;
    let mut best = (0usize, 0i32, 0i32, 0i32);
    for dr in -m..=m {
        for dc in -m..=m {
            let (or, oc) = (around.0 + dr, around.1 + dc);
            let overlap = blob.iter().filter(|&&(r, c)| on(r + or, c + oc)).count();
            let dist = dr * dr + dc * dc;
            if overlap > best.0 || (overlap == best.0 && dist < best.1) {
                best = (overlap, dist, or, oc);
            }
        }
    }
    (best.0 > 0).then_some((best.2, best.3))
}

/// Tracks every blob of `newest` back through the planes of `earlier` (with their lags in
/// frames, shortest first; all planes `size × size`): in each plane it is searched within
/// `reach` pixels per frame of lag of where it was found in the plane before, so a track follows
/// one car back frame by frame and cannot jump to another car a long lag's search would also
/// reach; the track ends at the first plane the blob is not found in (it left the view). The
/// velocity is minus the summed offsets over the summed lags of the planes it was found in (the
/// lag-weighted mean of `−offset / lag`: short lags react to braking, long ones resolve slow
/// motion below a pixel per frame); found in none, it stands still.
pub fn track(newest: &[f32], earlier: &[(&[f32], usize)], size: usize, reach: f64) -> Vec<Track> {
    blobs(newest, size)
        .into_iter()
        .map(|pixels| {
            let (mut dr, mut dc, mut lags) = (0i32, 0i32, 0usize);
            let (mut at, mut at_lag) = ((0i32, 0i32), 0usize);
            for &(plane, lag) in earlier {
                let step = lag.saturating_sub(at_lag);
                let max_shift = ((reach * step as f64).ceil() as usize).max(1);
                let Some(found) = displacement(&pixels, plane, size, at, max_shift) else {
                    break;
                };
                (at, at_lag) = (found, lag);
                (dr, dc, lags) = (dr + found.0, dc + found.1, lags + lag);
            }
            let per_frame = |d: i32| {
                if lags == 0 {
                    0.0
                } else {
                    -f64::from(d) / lags as f64
                }
            };
            Track {
                v_row: per_frame(dr),
                v_col: per_frame(dc),
                pixels,
            }
        })
        .collect()
}

/// The plane of `tracks` moved on for `steps` frames at their velocities (each blob shifted by
/// its displacement rounded to whole pixels; what leaves the frame is dropped): 0/1 values.
pub fn extrapolate(tracks: &[Track], size: usize, steps: usize) -> Vec<f32> {
    let s = size as i32;
    let mut out = vec![0.0; size * size];
    for t in tracks {
        let dr = (t.v_row * steps as f64).round() as i32;
        let dc = (t.v_col * steps as f64).round() as i32;
        for &(r, c) in &t.pixels {
            let (r, c) = (r + dr, c + dc);
            if r >= 0 && r < s && c >= 0 && c < s {
                out[(r * s + c) as usize] = 1.0;
            }
        }
    }
    out
}

/// The longest lag of the tracking by default, seconds: the whole context of N = 20 frames at
/// 20 Hz, so a car at 2 m/s still moves several pixels at 0.6 m/px.
pub const DEFAULT_LAG_SECONDS: f64 = 0.95;

/// The spacing of the tracking's lags by default, seconds: every frame at 20 Hz.
pub const DEFAULT_EVERY_SECONDS: f64 = 0.05;

/// The fastest motion searched for by default, m/s.
pub const DEFAULT_MAX_SPEED: f64 = 15.0;

/// The settings of the extrapolation: blobs are tracked back `every`, `2·every`, … up to `lag`
/// frames. At 20 Hz the defaults are every frame back to lag 19 (the whole N = 20 context),
/// chosen on 100 validation windows of the shipped data (pooled vehicle IoU over 10 steps, 0.757
/// with `eval-world --baseline --split val --max-windows 100`); shorter lag sets tracked worse
/// (BENCHMARKS.md, "How the tracker was chosen").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstantVelocity {
    /// The longest lag, frames.
    pub lag: usize,
    /// The spacing of the lags, frames.
    pub every: usize,
    /// The search per frame of lag, pixels per axis.
    pub reach: f64,
}

impl ConstantVelocity {
    /// The defaults for frames `dt` seconds apart at `meters_per_pixel` (at least one frame of
    /// lag, spaced at least one frame apart).
    pub fn for_rate(dt: f64, meters_per_pixel: f64) -> Self {
        let frames = |seconds: f64| ((seconds / dt).round() as usize).max(1);
        Self {
            lag: frames(DEFAULT_LAG_SECONDS),
            every: frames(DEFAULT_EVERY_SECONDS),
            reach: DEFAULT_MAX_SPEED * dt / meters_per_pixel,
        }
    }

    /// The lags tracked in a context of `n` frames: as configured, the longest cut to the
    /// context and the spacing to the longest.
    fn lags(&self, n: usize) -> impl Iterator<Item = usize> {
        let longest = self.lag.min(n.saturating_sub(1));
        let every = self.every.clamp(1, longest.max(1));
        (every..=longest).step_by(every)
    }

    /// Whether the settings can track anything (positive lag, spacing and search).
    pub fn is_valid(&self) -> bool {
        self.lag > 0
            && self.every > 0
            && self.every <= self.lag
            && self.reach > 0.0
            && self.reach.is_finite()
    }

    /// The frames after a batch's `context` (`N` tensors `[B, C, S, S]`, oldest first) for steps
    /// `1..=horizon`: the newest frame with channel `channel` extrapolated, every other channel
    /// as it is (in the compensated mode, the static scene stays where it is).
    pub fn extrapolated_frames(
        &self,
        context: &[Tensor<4>],
        channel: usize,
        horizon: usize,
    ) -> Vec<Tensor<4>> {
        let extrapolation = Extrapolation::of(self, context, channel);
        (1..=horizon).map(|s| extrapolation.frame(s)).collect()
    }
}

/// The tracks of one batch's context, ready to give the extrapolated frame of any step: built once
/// per context, so a rollout tracks the real context frames, not its own predictions.
#[derive(Debug, Clone)]
pub struct Extrapolation {
    /// The newest context frame, `[B, C, S, S]` flattened.
    newest: Vec<f32>,
    dims: [usize; 4],
    channel: usize,
    /// Per sample, its tracks.
    tracks: Vec<Vec<Track>>,
    device: Device,
}

impl Extrapolation {
    /// Tracks channel `channel` of a batch's `context` (`N` tensors `[B, C, S, S]`, oldest first).
    pub fn of(cv: &ConstantVelocity, context: &[Tensor<4>], channel: usize) -> Self {
        let dims = context[0].dims();
        let [b, c, h, w] = dims;
        let px = h * w;
        let plane = |f: &Tensor<4>| f.to_data().try_to_vec::<f32>().unwrap_or_default();
        let n = context.len();
        let newest = plane(&context[n - 1]);
        let earlier: Vec<(Vec<f32>, usize)> = cv
            .lags(n)
            .map(|lag| (plane(&context[n - 1 - lag]), lag))
            .collect();
        let tracks = (0..b)
            .map(|sample| {
                let range = (sample * c + channel) * px..(sample * c + channel + 1) * px;
                let planes: Vec<(&[f32], usize)> = earlier
                    .iter()
                    .map(|(p, lag)| (&p[range.clone()], *lag))
                    .collect();
                track(&newest[range.clone()], &planes, h, cv.reach)
            })
            .collect();
        Self {
            newest,
            dims,
            channel,
            tracks,
            device: context[0].device(),
        }
    }

    /// The newest frame with the tracked channel moved on by `steps` frames.
    pub fn frame(&self, steps: usize) -> Tensor<4> {
        let [_, c, h, w] = self.dims;
        let px = h * w;
        let mut out = self.newest.clone();
        for (sample, tracks) in self.tracks.iter().enumerate() {
            let base = (sample * c + self.channel) * px;
            out[base..base + px].copy_from_slice(&extrapolate(tracks, h, steps));
        }
        Tensor::from_data(TensorData::new(out, self.dims), &self.device)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `size × size` plane with the given boxes (row, col, height, width) on.
    fn plane(size: usize, boxes: &[(usize, usize, usize, usize)]) -> Vec<f32> {
        let mut p = vec![0.0; size * size];
        for &(r0, c0, h, w) in boxes {
            for r in r0..r0 + h {
                for c in c0..c0 + w {
                    p[r * size + c] = 1.0;
                }
            }
        }
        p
    }

    /// Two cars, one driving right at 0.5 px/frame and one parked, are tracked and moved on
    /// exactly; a blob with nothing near it in the earlier frame stays where it is.
    #[test]
    fn moves_each_blob_at_its_own_velocity() {
        let size = 32;
        let earlier = plane(size, &[(4, 2, 3, 6), (20, 20, 3, 6)]);
        let newest = plane(size, &[(4, 6, 3, 6), (20, 20, 3, 6), (12, 28, 2, 2)]);
        let tracks = track(&newest, &[(&earlier, 8)], size, 0.75);
        let mut v: Vec<(f64, f64)> = tracks.iter().map(Track::velocity).collect();
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_eq!(v, vec![(0.0, 0.0), (0.0, 0.0), (0.0, 0.5)]);
        assert_eq!(
            extrapolate(&tracks, size, 4),
            plane(size, &[(4, 8, 3, 6), (20, 20, 3, 6), (12, 28, 2, 2)])
        );
        // Step 1 moves the first car by 0.5 px, rounded away from zero.
        assert_eq!(
            extrapolate(&tracks, size, 1),
            plane(size, &[(4, 7, 3, 6), (20, 20, 3, 6), (12, 28, 2, 2)])
        );
        // Far enough on, the moving car leaves the frame (clipped), the others stay.
        let far = extrapolate(&tracks, size, 60);
        assert_eq!(far, plane(size, &[(20, 20, 3, 6), (12, 28, 2, 2)]));
    }

    /// Estimates at several lags combine as the summed displacement over the summed lags; a lag
    /// the blob is not found at is left out.
    #[test]
    fn lags_combine_by_their_length() {
        let size = 32;
        let now = plane(size, &[(4, 6, 3, 6)]);
        let (two, eight) = (plane(size, &[(4, 5, 3, 6)]), plane(size, &[(4, 2, 3, 6)]));
        let empty = plane(size, &[]);
        let v = |earlier: &[(&[f32], usize)]| track(&now, earlier, size, 0.75)[0].velocity();
        assert_eq!(v(&[(&two, 2), (&eight, 8)]), (0.0, 0.5));
        assert_eq!(v(&[(&two, 2), (&empty, 4)]), (0.0, 0.5));
        assert_eq!(v(&[(&empty, 4)]), (0.0, 0.0));
    }

    /// A track ends where the car is lost: a car that was out of view two frames ago is not
    /// matched to another car that a long lag's search would reach, and stands still.
    #[test]
    fn a_lost_track_does_not_jump_to_another_car() {
        let size = 32;
        let now = plane(size, &[(4, 6, 3, 6)]);
        let (empty, other) = (plane(size, &[]), plane(size, &[(4, 12, 3, 6)]));
        let v = track(&now, &[(&empty, 2), (&other, 8)], size, 0.75)[0].velocity();
        assert_eq!(v, (0.0, 0.0));
        // Each search is centred where the car was found a frame later: at 0.5 px per frame of
        // lag, a car moving a pixel per frame is followed to lag 4 (4 px back), beyond the 2 px
        // one search from the newest place would reach.
        let steps: Vec<Vec<f32>> = (1..=4).map(|k| plane(size, &[(4, 6 - k, 3, 6)])).collect();
        let earlier: Vec<(&[f32], usize)> = steps
            .iter()
            .enumerate()
            .map(|(k, p)| (&p[..], k + 1))
            .collect();
        assert_eq!(track(&now, &earlier, size, 0.5)[0].velocity(), (0.0, 1.0));
    }

    /// Blobs are 4-connected: a diagonal neighbour is a separate blob.
    #[test]
    fn blobs_are_four_connected() {
        let size = 8;
        let p = plane(size, &[(1, 1, 2, 2), (3, 3, 1, 1), (3, 4, 1, 2)]);
        let mut sizes: Vec<usize> = blobs(&p, size).iter().map(Vec::len).collect();
        sizes.sort_unstable();
        assert_eq!(sizes, vec![3, 4]);
    }

    /// A batch's frames: the tracked channel moves, the other stays; a context shorter than the
    /// lag falls back to the longest lag it has, and a single frame is repeated.
    #[test]
    fn extrapolated_frames_move_one_channel_of_each_sample() {
        let size = 16;
        let device = crate::inference_device();
        let frame = |planes: [&[f32]; 4]| {
            let data: Vec<f32> = planes.iter().flat_map(|p| p.iter().copied()).collect();
            Tensor::<4>::from_data(TensorData::new(data, [2, 2, size, size]), &device)
        };
        let road = plane(size, &[(0, 0, 16, 8)]);
        let (a, b) = (plane(size, &[(2, 2, 2, 3)]), plane(size, &[(2, 3, 2, 3)]));
        let (c, d) = (plane(size, &[(9, 9, 2, 2)]), plane(size, &[(10, 9, 2, 2)]));
        let context = [frame([&road, &a, &road, &c]), frame([&road, &b, &road, &d])];
        let cv = ConstantVelocity::for_rate(0.05, 0.6);
        assert_eq!((cv.lag, cv.every), (19, 1));
        let out = cv.extrapolated_frames(&context, 1, 2);
        let got = out[1].to_data().try_to_vec::<f32>().unwrap();
        let px = size * size;
        assert_eq!(&got[..px], &road[..]);
        assert_eq!(&got[px..2 * px], &plane(size, &[(2, 5, 2, 3)])[..]);
        assert_eq!(&got[3 * px..], &plane(size, &[(12, 9, 2, 2)])[..]);
        let single = cv.extrapolated_frames(&context[1..], 1, 3);
        for f in single {
            assert_eq!(f.to_data(), context[1].to_data());
        }
    }
}

//! The thesis's pictures of a planning agent: the timelapse of Fig. 5.7 (one column per chosen
//! step: the BEV with the predicted ego positions as yellow dots on top, the heatmaps of the
//! predicted poses below) and the frames of a drive GIF (the same column, one per recorded step).
//!
//! Colours: the BEV uses the fixed legend of thesis Table 3.1 (`tarmac_bev::legend`); a heatmap
//! panel shows the BEV dimmed to a third with `max_t H_t` (the heatmaps of all predicted poses,
//! thesis eq. 5.3) on top in a black-red-yellow-white ramp quantised to 16 levels, so every panel
//! has fewer than 256 colours and GIF frames keep an exact palette.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::rc::Rc;

use image::{Rgb, RgbImage};
use tarmac_bev::timelapse::GifWriter;
use tarmac_bev::{BevConfig, BevFrame, legend, timelapse};
use tarmac_cost::{CostParams, State, Target, channel};

use crate::agent::{PlannerAgent, Snapshot};
use crate::error::AgentError;

/// Colour of the predicted ego positions (the thesis figures' yellow dots).
pub const DOT_COLOR: [u8; 3] = [255, 230, 0];
/// Colour of the target marker.
pub const TARGET_COLOR: [u8; 3] = [0, 255, 255];
/// Heatmap levels.
const LEVELS: f64 = 16.0;

/// One picture column: what a snapshot holds that a picture needs, owned.
#[derive(Debug, Clone)]
pub struct Column {
    /// Simulation time, s.
    pub t: f64,
    /// The BEV frame.
    pub frame: BevFrame,
    /// Its configuration.
    pub config: BevConfig,
    /// The predicted ego states, BEV ego frame.
    pub trajectory: Vec<State>,
    /// The target, ego frame.
    pub target: Target,
    /// Heatmap parameters.
    pub cost: CostParams,
    /// The executed action `(acc, steer)`.
    pub action: [f64; 2],
    /// The ego's speed, m/s.
    pub speed: f64,
}

impl Column {
    /// Copies what a picture needs out of a snapshot (allocates: call it for chosen steps only).
    pub fn of(s: &Snapshot<'_>) -> Column {
        Column {
            t: s.t,
            frame: s.frame.clone(),
            config: s.config.clone(),
            trajectory: s.plan.trajectory.clone(),
            target: s.target,
            cost: *s.cost,
            action: s.plan.first_action,
            speed: s.ego.v,
        }
    }

    /// The BEV in legend colours with the predicted positions as 3 × 3 dots and the target (when in
    /// view) as a cyan cross.
    pub fn bev_image(&self) -> Result<RgbImage, AgentError> {
        let mut img = legend::to_rgb(&self.frame, &self.config.channels)?;
        if let Some((u, v)) = self.pixel_of(self.target.x, self.target.y) {
            for d in -3..=3 {
                put(&mut img, u + d, v, TARGET_COLOR);
                put(&mut img, u, v + d, TARGET_COLOR);
            }
        }
        for s in &self.trajectory {
            if let Some((u, v)) = self.pixel_of(s[0], s[1]) {
                for du in -1..=1 {
                    for dv in -1..=1 {
                        put(&mut img, u + du, v + dv, DOT_COLOR);
                    }
                }
            }
        }
        Ok(img)
    }

    /// The heatmap panel (module docs).
    pub fn heatmap_image(&self) -> Result<RgbImage, AgentError> {
        let base = legend::to_rgb(&self.frame, &self.config.channels)?;
        let (w, h) = (self.config.width, self.config.height);
        let hm = &self.cost.heatmap;
        let mut img = RgbImage::new(w as u32, h as u32);
        // Per pose: position, rotation and the support radius, so far pixels are skipped.
        let poses: Vec<[f64; 6]> = self
            .trajectory
            .iter()
            .map(|s| {
                let (dl, dg) = hm.margins(s[3]);
                let (sn, cs) = s[2].sin_cos();
                [s[0], s[1], sn, cs, s[3], dl.hypot(dg)]
            })
            .collect();
        for i in 0..h {
            for j in 0..w {
                let (fwd, left) = self.config.pixel_center(i, j);
                let mut best: f64 = 0.0;
                for p in &poses {
                    let (dx, dy) = (fwd - p[0], left - p[1]);
                    if dx.abs() > p[5] || dy.abs() > p[5] {
                        continue;
                    }
                    let a_long = p[3] * dx + p[2] * dy;
                    let a_lat = -p[2] * dx + p[3] * dy;
                    best = best.max(hm.value(a_long, a_lat, p[4]));
                }
                let q = (best.clamp(0.0, 1.0) * LEVELS).floor().min(LEVELS - 1.0) / (LEVELS - 1.0);
                let px = if best > 0.0 {
                    ramp(q)
                } else {
                    let b = base.get_pixel(j as u32, i as u32).0;
                    [b[0] / 3, b[1] / 3, b[2] / 3]
                };
                img.put_pixel(j as u32, i as u32, Rgb(px));
            }
        }
        Ok(img)
    }

    /// The BEV above its heatmap panel, with a white gap of `gap` pixels.
    pub fn stacked(&self, gap: u32) -> Result<RgbImage, AgentError> {
        Ok(timelapse::grid(
            &[self.bev_image()?, self.heatmap_image()?],
            1,
            gap,
        )?)
    }

    fn pixel_of(&self, fwd: f64, left: f64) -> Option<(i64, i64)> {
        let (u, v) = self.config.ego_to_pixel(fwd, left);
        let (u, v) = (u.floor() as i64, v.floor() as i64);
        let inside = (0..self.config.width as i64).contains(&u)
            && (0..self.config.height as i64).contains(&v);
        inside.then_some((u, v))
    }
}

fn put(img: &mut RgbImage, u: i64, v: i64, c: [u8; 3]) {
    if u >= 0 && v >= 0 && (u as u32) < img.width() && (v as u32) < img.height() {
        img.put_pixel(u as u32, v as u32, Rgb(c));
    }
}

/// Black → red → yellow → white for `q ∈ [0, 1]`.
fn ramp(q: f64) -> [u8; 3] {
    let c = |x: f64| (255.0 * x.clamp(0.0, 1.0)).round() as u8;
    [c(3.0 * q), c(3.0 * q - 1.0), c(3.0 * q - 2.0)]
}

/// Writes the Fig. 5.7 timelapse of `columns` as one PNG (BEVs on the top row, heatmaps below,
/// one column per step), atomically.
pub fn save_timelapse(columns: &[Column], path: &Path) -> Result<(), AgentError> {
    if columns.is_empty() {
        return Err(AgentError::Picture(format!(
            "{}: no steps to show",
            path.display()
        )));
    }
    let mut frames = Vec::with_capacity(2 * columns.len());
    for c in columns {
        frames.push(c.bev_image()?);
    }
    for c in columns {
        frames.push(c.heatmap_image()?);
    }
    timelapse::save_png_strip(&frames, columns.len(), 4, path)?;
    Ok(())
}

/// Records a planning agent's drive: a GIF of [`Column::stacked`] frames every `gif_every` control
/// steps, and the Fig. 5.7 timelapse: `columns` candidates `spacing` apart (one candidate every
/// `column_every` steps) centred on the most "interesting" one — the largest vehicle, pedestrian
/// and red-light share of the plan's cost. Memory stays bounded: only the sliding window of the
/// last `(columns − 1)·spacing + 1` candidates and the best window so far are kept.
pub struct DriveRecording {
    gif: Option<(GifWriter, PathBuf)>,
    error: Option<String>,
    steps: u64,
    gif_every: u64,
    column_every: u64,
    columns: usize,
    spacing: usize,
    window: VecDeque<(f64, Column)>,
    best: Vec<(f64, Column)>,
    best_interest: f64,
}

impl std::fmt::Debug for DriveRecording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DriveRecording")
            .field("steps", &self.steps)
            .field("best_interest", &self.best_interest)
            .finish_non_exhaustive()
    }
}

/// How often a recording samples, and the timelapse's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordingPlan {
    /// A GIF frame every this many control steps (4: 5 frames per simulated second).
    pub gif_every: u64,
    /// A timelapse candidate every this many control steps (5).
    pub column_every: u64,
    /// Timelapse columns (7, as Fig. 5.7).
    pub columns: usize,
    /// Candidates between columns (2: 10 steps, 0.5 s).
    pub spacing: usize,
}

impl Default for RecordingPlan {
    fn default() -> Self {
        RecordingPlan {
            gif_every: 4,
            column_every: 5,
            columns: 7,
            spacing: 2,
        }
    }
}

impl DriveRecording {
    /// A recording of `config` frames; with `gif`, a GIF there (written atomically by
    /// [`DriveRecording::finish`]), each frame shown for `5 · gif_every` hundredths of a second
    /// (real time at 20 Hz).
    pub fn new(
        config: &BevConfig,
        gif: Option<&Path>,
        plan: RecordingPlan,
    ) -> Result<DriveRecording, AgentError> {
        let gif_every = plan.gif_every.max(1);
        let gif = match gif {
            Some(path) => {
                let (w, h) = (config.width as u32, 2 * config.height as u32 + 4);
                let delay = u16::try_from(5 * gif_every).unwrap_or(u16::MAX);
                Some((GifWriter::create(path, w, h, delay)?, path.to_path_buf()))
            }
            None => None,
        };
        Ok(DriveRecording {
            gif,
            error: None,
            steps: 0,
            gif_every,
            column_every: plan.column_every.max(1),
            columns: plan.columns.max(1),
            spacing: plan.spacing.max(1),
            window: VecDeque::new(),
            best: Vec::new(),
            best_interest: f64::NEG_INFINITY,
        })
    }

    /// Makes `agent` record into a new shared recording (see [`DriveRecording::new`]); after the
    /// episode, call [`PlannerAgent::clear_recorder`], take the recording out of the `Rc` and
    /// [`DriveRecording::finish`] it.
    pub fn attach(
        agent: &mut PlannerAgent,
        gif: Option<&Path>,
        plan: RecordingPlan,
    ) -> Result<Rc<RefCell<DriveRecording>>, AgentError> {
        let rec = Rc::new(RefCell::new(DriveRecording::new(
            &agent.config().bev,
            gif,
            plan,
        )?));
        let sink = Rc::clone(&rec);
        agent.set_recorder(Box::new(move |s| sink.borrow_mut().record(s)));
        Ok(rec)
    }

    /// Control steps seen.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    fn span(&self) -> usize {
        (self.columns - 1) * self.spacing + 1
    }

    /// Records one step (the first encoder error stops the GIF and is reported by `finish`).
    pub fn record(&mut self, s: &Snapshot<'_>) {
        self.steps += 1;
        if (self.steps - 1).is_multiple_of(self.gif_every)
            && let Some((gif, _)) = self.gif.as_mut()
        {
            let pushed = Column::of(s).stacked(4).and_then(|img| Ok(gif.push(&img)?));
            if let Err(e) = pushed {
                self.error = Some(e.to_string());
                self.gif = None;
            }
        }
        if !(self.steps - 1).is_multiple_of(self.column_every) {
            return;
        }
        let pc = &s.plan.breakdown.per_class;
        let interest: f64 = [
            channel::VEHICLES,
            channel::PEDESTRIANS,
            channel::RED_YELLOW_LANES,
        ]
        .iter()
        .filter_map(|&k| pc.get(k))
        .map(|c| c.abs())
        .sum();
        if self.window.len() == self.span() {
            self.window.pop_front();
        }
        self.window.push_back((interest, Column::of(s)));
        if self.window.len() == self.span() {
            let centre = self.window[self.span() / 2].0;
            if centre > self.best_interest {
                self.best_interest = centre;
                self.best.clear();
                self.best.extend(self.window.iter().cloned());
            }
        }
    }

    /// The timelapse's columns: the best window (module docs), or the last one when a later
    /// candidate beats it or the drive was shorter than a window.
    pub fn timelapse_columns(&self) -> Vec<Column> {
        let tail_best = self
            .window
            .iter()
            .skip(self.span() / 2)
            .map(|c| c.0)
            .fold(f64::NEG_INFINITY, f64::max);
        let pick: Vec<&Column> = if self.best.is_empty() || tail_best > self.best_interest {
            self.window.iter().map(|c| &c.1).collect()
        } else {
            self.best.iter().map(|c| &c.1).collect()
        };
        pick.into_iter().step_by(self.spacing).cloned().collect()
    }

    /// Finishes the GIF (atomic rename) and, with `timelapse`, writes the timelapse PNG there.
    pub fn finish(mut self, timelapse: Option<&Path>) -> Result<(), AgentError> {
        if let Some(e) = self.error.take() {
            return Err(AgentError::Picture(format!("GIF: {e}")));
        }
        if let Some((gif, _)) = self.gif.take() {
            gif.finish()?;
        }
        if let Some(path) = timelapse {
            save_timelapse(&self.timelapse_columns(), path)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_ends() {
        assert_eq!(ramp(0.0), [0, 0, 0]);
        assert_eq!(ramp(1.0), [255, 255, 255]);
        assert_eq!(ramp(1.0 / 3.0), [255, 0, 0]);
    }

    #[test]
    fn column_pictures_show_dots_and_heat() {
        let config = BevConfig::default();
        let col = Column {
            t: 0.0,
            frame: BevFrame::for_config(&config),
            config: config.clone(),
            trajectory: (1..=10).map(|k| [0.5 * k as f64, 0.0, 0.0, 5.0]).collect(),
            target: Target {
                x: 20.0,
                y: 0.0,
                yaw: None,
            },
            cost: CostParams::default(),
            action: [0.5, 0.0],
            speed: 5.0,
        };
        let bev = col.bev_image().unwrap();
        // The dot of the 10th pose, 5 m ahead on the centre line.
        let (u, v) = col.pixel_of(5.0, 0.0).unwrap();
        assert_eq!(bev.get_pixel(u as u32, v as u32).0, DOT_COLOR);
        let heat = col.heatmap_image().unwrap();
        // Under the ego the heatmap is at its peak (white-ish); far ahead it is zero (dimmed BEV).
        let hot = heat.get_pixel(u as u32, v as u32).0;
        assert!(hot[0] == 255 && hot[1] > 200, "{hot:?}");
        assert_eq!(heat.get_pixel(5, 5).0, [0, 0, 0]);
        let both = col.stacked(4).unwrap();
        assert_eq!(both.height(), 2 * 192 + 4);
    }

    #[test]
    fn recording_centres_the_timelapse_on_the_most_interesting_step() {
        let config = BevConfig::default();
        let frame = BevFrame::for_config(&config);
        let cost = CostParams::default();
        let plan_rec = RecordingPlan {
            gif_every: 1,
            column_every: 1,
            columns: 3,
            spacing: 2,
        };
        let mut rec = DriveRecording::new(&config, None, plan_rec).unwrap();
        let mut plan = tarmac_plan::Plan::default();
        plan.breakdown.per_class = vec![0.0; 12];
        plan.trajectory = vec![[1.0, 0.0, 0.0, 1.0]];
        for k in 0..30 {
            plan.breakdown.per_class[channel::VEHICLES] =
                if k == 12 { 50.0 } else { k as f64 * 0.1 };
            rec.record(&Snapshot {
                t: k as f64,
                ego: tarmac_sim::world::EgoState {
                    x: 0.0,
                    y: 0.0,
                    yaw: 0.0,
                    v: 1.0,
                },
                frame: &frame,
                config: &config,
                plan: &plan,
                target: Target {
                    x: 5.0,
                    y: 0.0,
                    yaw: None,
                },
                control: tarmac_sim::Control::default(),
                desired_speed: 5.0,
                situation: tarmac_cost::Situation::Drive,
                cost: &cost,
            });
        }
        let times: Vec<f64> = rec.timelapse_columns().iter().map(|c| c.t).collect();
        assert_eq!(times, vec![10.0, 12.0, 14.0]);
        assert_eq!(rec.steps(), 30);
    }
}

//! Single-threaded timings of the cost and the planners on a representative synthetic frame, for
//! `tarmac bench cost|mpc` (SPEC §9 `bench --json` records) and the ignored timing test.

use crate::{GradCem, GradientMpc, PlanError, Planner};
use std::time::Instant;
use tarmac_cost::{
    Bev, CostEngine, CostParams, CostWeights, EgoModel, KinematicBicycle, ResidualBicycle,
    ResidualEgo, State, Target, World, channel,
};

/// One benchmark result.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchResult {
    /// SPEC name (`cost.eval`, `mpc.control_step`, …).
    pub name: &'static str,
    /// Median wall-clock time per operation.
    pub value: f64,
    /// Mean on-CPU time of the benchmarking thread per operation over all repetitions (same unit;
    /// Linux only, from `/proc/thread-self/schedstat`), which discounts time the thread waited for a
    /// core on a loaded machine.
    pub cpu_value: Option<f64>,
    /// `us` or `ms`.
    pub unit: &'static str,
    /// Gradient evaluations per operation.
    pub gradient_evaluations: usize,
    /// Horizon T.
    pub horizon: usize,
    /// `[C, H, W]` of the frames.
    pub resolution: [usize; 3],
    /// Repetitions the median is over.
    pub repetitions: usize,
}

/// A 12 × 192 × 192, 0.2 m/px frame: a two-lane road (ego lane and oncoming lane) with markings,
/// a lead vehicle `lead_offset` metres ahead plus two oncoming vehicles, a pedestrian on the verge,
/// and offroad elsewhere. Shifting `lead_offset` gives distinct "predicted" frames.
pub fn synthetic_frame(lead_offset: f64) -> Bev {
    let (h, w, res) = (192usize, 192usize, 0.2);
    let mut bev = Bev::zeros(channel::COUNT, h, w, res).expect("valid fixed shape");
    let data = bev.data_mut();
    let boxes = [
        (channel::VEHICLES, lead_offset, 0.0, 2.45, 1.05),
        (channel::VEHICLES, 25.0, 3.5, 2.45, 1.05),
        (channel::VEHICLES, 33.0, 3.5, 2.45, 1.05),
        (channel::PEDESTRIANS, 18.0, -3.0, 0.3, 0.3),
    ];
    for i in 0..h {
        for j in 0..w {
            let fwd = (h as f64 - 0.5 - i as f64) * res;
            let left = (w as f64 / 2.0 - 0.5 - j as f64) * res;
            let mut set = |c: usize| data[(c * h + i) * w + j] = 1;
            if (-1.75..=5.25).contains(&left) {
                set(channel::ROAD);
                set(if left <= 1.75 {
                    channel::ROUTE_LANES
                } else {
                    channel::OTHER_LANES
                });
                if (left - 1.75).abs() < 0.08 {
                    set(channel::LANE_MARKINGS);
                }
            } else {
                set(channel::OFFROAD);
            }
            for &(c, x, y, hl, hw) in &boxes {
                if (fwd - x).abs() <= hl && (left - y).abs() <= hw {
                    set(c);
                }
            }
        }
    }
    bev
}

/// The benchmarks' start: the ego at the origin at 6 m/s heading `yaw`, its target 40 m ahead.
pub fn bench_start(yaw: f64) -> (State, Target) {
    let target = Target {
        x: 40.0 * yaw.cos(),
        y: 40.0 * yaw.sin(),
        yaw: None,
    };
    ([0.0, 0.0, yaw, 6.0], target)
}

/// The action sequence `cost.eval` evaluates: T = 10, braking and steering harder step by step.
pub fn bench_actions() -> Vec<[f64; 2]> {
    (0..10)
        .map(|t| [0.5 - 0.1 * t as f64, 0.05 * t as f64])
        .collect()
}

/// Nanoseconds this thread has run on a CPU, where the OS reports it.
fn thread_cpu_ns() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

/// Times `reps` runs of `f` (each `inner` operations), returning the median wall time and the mean
/// CPU time per operation, scaled by `unit` (1e6 for µs, 1e3 for ms). The CPU clock advances only at
/// scheduler events, so it is averaged over the whole run rather than taken per repetition.
fn time<E>(
    reps: usize,
    inner: usize,
    unit: f64,
    mut f: impl FnMut() -> Result<(), E>,
) -> Result<(f64, Option<f64>), E> {
    let mut wall = Vec::with_capacity(reps);
    let c0 = thread_cpu_ns();
    for _ in 0..reps {
        let t0 = Instant::now();
        for _ in 0..inner {
            f()?;
        }
        wall.push(t0.elapsed().as_secs_f64() * unit / inner as f64);
    }
    let ops = (reps * inner) as f64;
    let cpu = match (c0, thread_cpu_ns()) {
        (Some(a), Some(b)) => Some(b.saturating_sub(a) as f64 * 1e-9 * unit / ops),
        _ => None,
    };
    Ok((median(wall), cpu))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs the five benchmarks (`cost.eval`, `mpc.control_step`, `mpc.control_step.oblique`,
/// `gradcem.control_step`, `mpc.control_step.predicted_frames`) on the calling thread, and
/// `mpc.control_step.residual_ego` (the first one planning with `residual_ego`, after ten
/// executed actions) when given.
pub fn run(residual_ego: Option<&ResidualBicycle>) -> Result<Vec<BenchResult>, PlanError> {
    let model = KinematicBicycle::default();
    let frame = synthetic_frame(20.0);
    let res = [channel::COUNT, 192, 192];
    let (state, target) = bench_start(0.0);
    let world = World::Repeated(frame.view());
    let mut out = Vec::new();

    let mut engine = CostEngine::<f32>::new(CostParams::default())?;
    engine.prepare(&world, &CostWeights::thesis_mpc(), target)?;
    let actions = bench_actions();
    let mut grad = vec![[0.0; 2]; 10];
    let reps = 200;
    let (value, cpu_value) = time(reps, 10, 1e6, || {
        std::hint::black_box(engine.cost_and_grad(&model, &state, &actions, &mut grad)?);
        Ok::<(), PlanError>(())
    })?;
    out.push(BenchResult {
        name: "cost.eval",
        value,
        cpu_value,
        unit: "us",
        gradient_evaluations: 1,
        horizon: 10,
        resolution: res,
        repetitions: reps * 10,
    });

    // Repetitions per planner: enough for a stable median on a shared machine (~0.2 s each).
    let (mpc_reps, cem_reps) = (200, 30);
    // Times `reps` control steps of `planner` (after three to warm up) as the record `name`.
    let control = |name: &'static str,
                   planner: &mut dyn Planner,
                   world: &World<'_>,
                   (state, target): (&State, &Target),
                   (reps, gradient_evaluations): (usize, usize)|
     -> Result<BenchResult, PlanError> {
        for _ in 0..3 {
            planner.plan(state, world, target)?;
        }
        let (value, cpu_value) = time(reps, 1, 1e3, || {
            std::hint::black_box(planner.plan(state, world, target)?);
            Ok::<(), PlanError>(())
        })?;
        Ok(BenchResult {
            name,
            value,
            cpu_value,
            unit: "ms",
            gradient_evaluations,
            horizon: 10,
            resolution: res,
            repetitions: reps,
        })
    };
    let ahead = (&state, &target);
    let mpc_run = (mpc_reps, 40);
    let mut mpc = GradientMpc::thesis(model)?;
    out.push(control(
        "mpc.control_step",
        &mut mpc,
        &world,
        ahead,
        mpc_run,
    )?);
    // The ego heading 0.4 rad off the raster's axes (as in a turn), its target 40 m ahead: the
    // heatmap's support then crosses the rows at an angle, in ~3 times as many shorter spans.
    let (oblique_state, oblique_target) = bench_start(0.4);
    let oblique = (&oblique_state, &oblique_target);
    let mut mpc = GradientMpc::thesis(model)?;
    out.push(control(
        "mpc.control_step.oblique",
        &mut mpc,
        &world,
        oblique,
        mpc_run,
    )?);
    let mut cem = GradCem::thesis(model)?;
    let cem_run = (cem_reps, 10 * 5 * 8);
    out.push(control(
        "gradcem.control_step",
        &mut cem,
        &world,
        ahead,
        cem_run,
    )?);
    let frames: Vec<Bev> = (0..10)
        .map(|t| synthetic_frame(20.0 - 0.2 * t as f64))
        .collect();
    let views: Vec<_> = frames.iter().map(Bev::view).collect();
    let predicted = World::Predicted(&views);
    let mut mpc = GradientMpc::thesis(model)?;
    out.push(control(
        "mpc.control_step.predicted_frames",
        &mut mpc,
        &predicted,
        ahead,
        mpc_run,
    )?);
    if let Some(residual) = residual_ego {
        let mut ego = ResidualEgo::fast(residual.clone()).map_err(|e| PlanError::Config {
            field: "residual_ego",
            message: e.to_string(),
        })?;
        ego.set_executed(&[[0.3, 0.0]; tarmac_cost::residual::PAST_ACTIONS]);
        let mut mpc = GradientMpc::thesis(ego)?;
        out.push(control(
            "mpc.control_step.residual_ego",
            &mut mpc,
            &world,
            ahead,
            mpc_run,
        )?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tarmac_cost::Kernel;

    /// On the benchmarks' frame and action sequences, every `f32` build's action gradient matches
    /// the `f64` engine's to 1e-4 of its largest component, heading along the raster and across
    /// it. (At yaw 0 the frame puts rows of pixel centres on the support's lateral edge at some
    /// steps, where an `f32` edge that rounds the other way than `f64`'s changes the gradient.)
    #[test]
    fn fast_builds_match_f64_on_the_benchmark_frame() {
        let model = KinematicBicycle::default();
        let frame = synthetic_frame(20.0);
        let world = World::Repeated(frame.view());
        let actions = bench_actions();
        for yaw in [0.0, 0.4] {
            let (state, target) = bench_start(yaw);
            let weights = CostWeights::thesis_mpc();
            let mut exact = CostEngine::<f64>::new(CostParams::default()).unwrap();
            exact.prepare(&world, &weights, target).unwrap();
            let mut want = vec![[0.0; 2]; 10];
            let c64 = exact
                .cost_and_grad(&model, &state, &actions, &mut want)
                .unwrap();
            let scale = want.iter().flatten().fold(0.0f64, |m, g| m.max(g.abs()));
            for kernel in Kernel::supported() {
                let mut fast =
                    CostEngine::<f32>::with_kernel(CostParams::default(), kernel).unwrap();
                fast.prepare(&world, &weights, target).unwrap();
                let mut got = vec![[0.0; 2]; 10];
                let c32 = fast
                    .cost_and_grad(&model, &state, &actions, &mut got)
                    .unwrap();
                assert!(
                    (c32 - c64).abs() <= 1e-6 * c64.abs(),
                    "{kernel:?} yaw {yaw}"
                );
                for (t, (g, w)) in got.iter().zip(&want).enumerate() {
                    for (a, b) in g.iter().zip(w) {
                        assert!(
                            (a - b).abs() <= 1e-4 * scale,
                            "{kernel:?} yaw {yaw} step {t}: {g:?} vs {w:?}"
                        );
                    }
                }
            }
        }
    }
}

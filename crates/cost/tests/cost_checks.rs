//! Checks of the total cost and its gradient: analytic gradient vs central finite differences, the
//! fused support-restricted kernel vs a naive all-pixel reference written independently here, f32 vs
//! f64 paths, the breakdown, and hand-computed discount / target / jerk cases.

use proptest::prelude::*;
use tarmac_cost::{
    Bev, CostBreakdown, CostEngine, CostParams, CostWeights, EgoModel, HeatmapParams,
    KinematicBicycle, ResidualBicycle, ResidualEgo, State, Target, World, channel,
    residual::{HIDDEN, MlpWeights, PAST_ACTIONS},
};

/// The naive reference: every pixel of every channel, SPEC §1/§4 formulas spelled out.
fn naive_cost(
    bev: &Bev,
    params: &CostParams,
    w: &CostWeights,
    model: &KinematicBicycle,
    s0: &State,
    actions: &[[f64; 2]],
    target: &Target,
) -> f64 {
    let v = bev.view();
    let (c, h, wd, res) = (v.channels(), v.height(), v.width(), v.meters_per_pixel());
    let hp = &params.heatmap;
    let mut s = *s0;
    let mut total = 0.0;
    for (t, a) in actions.iter().enumerate() {
        s = model.step(&s, a);
        let [x, y, yaw, sp] = s;
        let d_lat = hp.k_lat * hp.width + hp.b_lat + hp.k_lat_v * sp + hp.b_lat_v;
        let d_long = hp.k_long * hp.length + hp.b_long + hp.k_long_v * sp + hp.b_long_v;
        let mut map = 0.0;
        for i in 0..h {
            for j in 0..wd {
                let (a_long, a_lat) = pixel_offsets((h, wd, res), (i, j), &s);
                let lat = ((d_lat - a_lat.abs()) / (d_lat - hp.width / 2.0)).max(0.0);
                let long = ((d_long - a_long.abs()) / (d_long - hp.length / 2.0)).clamp(0.0, 1.0);
                let heat = (lat * long).powf(hp.alpha);
                for k in 0..c {
                    if v.channel(k)[i * wd + j] != 0 {
                        map += w.class[k] * heat;
                    }
                }
            }
        }
        let mut step = map + w.location * ((x - target.x).abs() + (y - target.y).abs());
        if let Some(ty) = target.yaw {
            let e = (yaw - ty).sin().atan2((yaw - ty).cos());
            step += w.yaw * e.abs();
        }
        total += params.discount.powi(t as i32) * step;
    }
    for t in 1..actions.len() {
        total += w.acc_jerk * (actions[t][0] - actions[t - 1][0]).powi(2)
            + w.steer_jerk * (actions[t][1] - actions[t - 1][1]).powi(2);
    }
    total
}

/// `(a_long, a_lat)` of pixel `(i, j)` of an `h × w` raster at `res` m/px (SPEC §1: row 0 ahead,
/// column 0 on the left) in the frame of pose `s`.
fn pixel_offsets(
    (h, w, res): (usize, usize, f64),
    (i, j): (usize, usize),
    s: &State,
) -> (f64, f64) {
    let fwd = (h as f64 - 0.5 - i as f64) * res;
    let left = (w as f64 / 2.0 - 0.5 - j as f64) * res;
    let (dx, dy) = (fwd - s[0], left - s[1]);
    let (sin, cos) = s[2].sin_cos();
    (cos * dx + sin * dy, -sin * dx + cos * dy)
}

/// A random BEV: a few random rectangles per channel plus salt noise, so that every channel and the
/// heatmap's edges are exercised.
fn random_bev(seed: u64, c: usize, h: usize, w: usize) -> Bev {
    let mut rng = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    let mut bev = Bev::zeros(c, h, w, 0.2).unwrap();
    for k in 0..c {
        for _ in 0..3 {
            let (i0, j0) = ((next() % h as u64) as usize, (next() % w as u64) as usize);
            let (di, dj) = ((next() % 30) as usize + 1, (next() % 30) as usize + 1);
            for i in i0..(i0 + di).min(h) {
                for j in j0..(j0 + dj).min(w) {
                    bev.set(k, i, j, 1);
                }
            }
        }
        for _ in 0..200 {
            let (i, j) = ((next() % h as u64) as usize, (next() % w as u64) as usize);
            bev.set(k, i, j, 1);
        }
    }
    bev
}

fn weights(scale: f64) -> CostWeights {
    let mut w = CostWeights::thesis_mpc();
    // Make the map part comparable to the target part so both are tested.
    for (k, x) in w.class.iter_mut().enumerate() {
        *x = (*x + 0.3 * ((k as f64) - 5.0).sin()) * scale;
    }
    w
}

/// Finite differences of the cost w.r.t. each action component, step `1e-6`: per component the
/// central difference, or a one-sided one where that agrees better with `analytic`.
///
/// The cost has kinks: `G = clamp(·, 0, 1)` saturates at `|a_long| = l/2`, where `H`'s slope
/// jumps (its other kinks are smoothed by `α > 1`), and the target's L1 terms. When a pixel's kink
/// falls inside `±h` of the evaluation point, the central difference mixes the slopes of both
/// sides, but the one-sided difference away from the kink is still the slope the analytic
/// gradient takes. A wrong gradient matches none of the three.
fn fd_grad<M: EgoModel>(
    engine: &mut CostEngine<f64>,
    m: &M,
    s0: &State,
    actions: &[[f64; 2]],
    analytic: &[[f64; 2]],
) -> Vec<[f64; 2]> {
    let h = 1e-6;
    let base = engine.cost(m, s0, actions).unwrap();
    let mut out = vec![[0.0; 2]; actions.len()];
    let mut a = actions.to_vec();
    for t in 0..actions.len() {
        for c in 0..2 {
            a[t][c] = actions[t][c] + h;
            let cp = engine.cost(m, s0, &a).unwrap();
            a[t][c] = actions[t][c] - h;
            let cm = engine.cost(m, s0, &a).unwrap();
            a[t][c] = actions[t][c];
            let candidates = [(cp - cm) / (2.0 * h), (cp - base) / h, (base - cm) / h];
            out[t][c] = candidates
                .into_iter()
                .min_by(|x, y| {
                    (x - analytic[t][c])
                        .abs()
                        .total_cmp(&(y - analytic[t][c]).abs())
                })
                .expect("three candidates");
        }
    }
    out
}

/// How close, in the units the `f32` kernels step (offsets scaled by the heatmap's slopes,
/// `a_lat/(d_lat − w/2)` and `a_long/(d_long − l/2)`), a weighted support pixel of some step comes
/// to a kink whose side decides its slope: an offset's sign (`|a| = 0`) or `G`'s saturation
/// (`|a_long| = l/2`). An offset exactly 0 is not counted: every kernel takes `sign(0) = 0` there.
///
/// Within rounding of a kink the `f32` kernels may take the other side's slope, and then their
/// gradient differs from `f64`'s by that pixel's jump; a correct kernel agrees everywhere else.
fn kink_gap(
    bev: &Bev,
    params: &CostParams,
    w: &CostWeights,
    model: &KinematicBicycle,
    s0: &State,
    actions: &[[f64; 2]],
) -> f64 {
    let v = bev.view();
    let (c, h, wd, res) = (v.channels(), v.height(), v.width(), v.meters_per_pixel());
    let hp = &params.heatmap;
    let mut s = *s0;
    let mut gap = f64::INFINITY;
    for a in actions {
        s = model.step(&s, a);
        let sp = s[3];
        let (d_lat, d_long) = hp.margins(sp);
        let (slope_lat, slope_long) = (d_lat - hp.width / 2.0, d_long - hp.length / 2.0);
        for i in 0..h {
            for j in 0..wd {
                let weighted: f64 = (0..c)
                    .filter(|&k| v.channel(k)[i * wd + j] != 0)
                    .map(|k| w.class[k])
                    .sum();
                let (a_long, a_lat) = pixel_offsets((h, wd, res), (i, j), &s);
                if weighted == 0.0 || a_lat.abs() >= d_lat || a_long.abs() >= d_long {
                    continue;
                }
                let (t, l) = (a_lat / slope_lat, a_long / slope_long);
                for near in [t.abs(), l.abs()].into_iter().filter(|&d| d > 0.0) {
                    gap = gap.min(near);
                }
                gap = gap.min((a_long.abs() - hp.length / 2.0).abs() / slope_long);
            }
        }
    }
    gap
}

fn rel_err(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let d: f64 = a
        .iter()
        .flatten()
        .zip(b.iter().flatten())
        .map(|(x, y)| (x - y).powi(2))
        .sum();
    let n: f64 = b.iter().flatten().map(|y| y * y).sum();
    d.sqrt() / n.sqrt().max(1e-12)
}

fn case_strategy() -> impl Strategy<Value = (u64, State, Vec<[f64; 2]>, Target, f64)> {
    (
        any::<u64>(),
        (-3.0f64..25.0, -8.0f64..8.0, -1.0f64..1.0, 0.0f64..12.0),
        prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0), 1..=10),
        (
            -10.0f64..40.0,
            -20.0f64..20.0,
            prop::option::of(-4.0f64..4.0),
        ),
        prop::sample::select(vec![0.1, 1.0, 30.0]),
    )
        .prop_map(|(seed, (x, y, yaw, v), acts, (tx, ty, tyaw), scale)| {
            (
                seed,
                [x, y, yaw, v],
                acts.into_iter().map(|(a, b)| [a, b]).collect(),
                Target {
                    x: tx,
                    y: ty,
                    yaw: tyaw,
                },
                scale,
            )
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn gradient_matches_finite_differences((seed, s0, actions, target, scale) in case_strategy()) {
        let bev = random_bev(seed, 12, 96, 96);
        let model = KinematicBicycle::default();
        let w = weights(scale);
        let mut engine = CostEngine::<f64>::new(CostParams::default()).unwrap();
        engine.prepare(&World::Repeated(bev.view()), &w, target).unwrap();
        let mut g = vec![[0.0; 2]; actions.len()];
        engine.cost_and_grad(&model, &s0, &actions, &mut g).unwrap();
        let fd = fd_grad(&mut engine, &model, &s0, &actions, &g);
        let e = rel_err(&g, &fd);
        prop_assert!(e < 1e-4, "relative error {e}: analytic {g:?} fd {fd:?}");
    }

    #[test]
    fn fast_kernel_agrees_with_naive_reference((seed, s0, actions, target, scale) in case_strategy()) {
        let bev = random_bev(seed, 12, 64, 80);
        let model = KinematicBicycle { l_r: 1.2, wheelbase: 2.7, accel_gain: 4.0, steer_gain: 0.7, dt: 0.05 };
        let params = CostParams {
            heatmap: HeatmapParams { alpha: 1.3, k_lat_v: 0.05, ..HeatmapParams::default() },
            discount: 0.9,
        };
        let w = weights(scale);
        let naive = naive_cost(&bev, &params, &w, &model, &s0, &actions, &target);
        let world = World::Repeated(bev.view());
        let mut e64 = CostEngine::<f64>::new(params).unwrap();
        e64.prepare(&world, &w, target).unwrap();
        let mut g64 = vec![[0.0; 2]; actions.len()];
        let c64 = e64.cost_and_grad(&model, &s0, &actions, &mut g64).unwrap();
        prop_assert!((c64 - naive).abs() <= 1e-9 * (1.0 + naive.abs()), "f64 {c64} vs naive {naive}");
        let mut e32 = CostEngine::<f32>::new(params).unwrap();
        e32.prepare(&world, &w, target).unwrap();
        let mut g32 = vec![[0.0; 2]; actions.len()];
        let c32 = e32.cost_and_grad(&model, &s0, &actions, &mut g32).unwrap();
        prop_assert!((c32 - naive).abs() <= 1e-5 * (1.0 + naive.abs()), "f32 {c32} vs naive {naive}");
        // The breakdown's terms add up to the total, its classes to the map part.
        let mut b = CostBreakdown::default();
        e64.breakdown(&model, &s0, &actions, &world, &mut b).unwrap();
        prop_assert!((b.total - c64).abs() <= 1e-9 * (1.0 + c64.abs()));
        // The fast (f32) breakdown's overlaps agree with the exact ones.
        let mut b32 = CostBreakdown::default();
        e32.breakdown(&model, &s0, &actions, &world, &mut b32).unwrap();
        for (fast, exact) in b32.overlap.iter().zip(&b.overlap) {
            prop_assert!((fast - exact).abs() <= 1e-5 * (1.0 + exact.abs()), "{fast} vs {exact}");
        }
        let sum: f64 = b.per_class.iter().sum();
        prop_assert!((sum - b.map).abs() <= 1e-9 * (1.0 + b.map.abs()));
        // The unweighted target distances and jerk sums, weighted, are the target and jerk parts.
        let mut disc = 1.0;
        let mut tgt = 0.0;
        for (l, y) in b.location_per_step.iter().zip(&b.yaw_per_step) {
            tgt += disc * (w.location * l + w.yaw * y);
            disc *= params.discount;
        }
        prop_assert!((tgt - b.target).abs() <= 1e-9 * (1.0 + b.target.abs()));
        let jerk = w.acc_jerk * b.jerk_sums[0] + w.steer_jerk * b.jerk_sums[1];
        prop_assert!((jerk - b.jerk).abs() <= 1e-9 * (1.0 + b.jerk.abs()));
        let mut w_map = w.clone();
        w_map.location = 0.0;
        w_map.yaw = 0.0;
        w_map.acc_jerk = 0.0;
        w_map.steer_jerk = 0.0;
        e64.prepare(&world, &w_map, target).unwrap();
        let map_only = e64.cost(&model, &s0, &actions).unwrap();
        prop_assert!((map_only - b.map).abs() <= 1e-9 * (1.0 + map_only.abs()));
        // The f32 kernels round a scaled offset by up to a few 2^-18 (one rounding per vector
        // stepped along a row), so a pixel that close to a kink may take the other side's slope.
        // Such cases are left out of this last check (about one in a hundred); the exact zeros
        // (poses on a row of pixel centres) stay in it.
        prop_assume!(kink_gap(&bev, &params, &w, &model, &s0, &actions) > 2.0 / 262_144.0);
        let e = rel_err(&g32, &g64);
        prop_assert!(e < 1e-4, "f32 grad rel error {e}: {g32:?} vs {g64:?}");
    }
}

#[test]
fn predicted_frames_are_used_per_step() {
    let model = KinematicBicycle::default();
    let w = weights(1.0);
    let target = Target {
        x: 20.0,
        y: 1.0,
        yaw: Some(0.1),
    };
    let frames: Vec<Bev> = (0..4).map(|k| random_bev(100 + k, 12, 64, 64)).collect();
    let views: Vec<_> = frames.iter().map(Bev::view).collect();
    let s0 = [1.0, 0.5, 0.1, 6.0];
    let actions = [[0.3, 0.2], [0.1, -0.4], [-0.5, 0.0], [0.9, 0.9]];
    let mut engine = CostEngine::<f64>::new(CostParams::default()).unwrap();
    engine
        .prepare(&World::Predicted(&views), &w, target)
        .unwrap();
    let mut g = vec![[0.0; 2]; 4];
    let c = engine.cost_and_grad(&model, &s0, &actions, &mut g).unwrap();
    // Reference: sum of single-step contributions, each against its own frame.
    let mut expect = 0.0;
    let mut s = s0;
    let params = CostParams::default();
    for t in 0..4 {
        let mut wt = w.clone();
        wt.acc_jerk = 0.0;
        wt.steer_jerk = 0.0;
        // naive_cost over one step from s with this frame, then discounted.
        expect += params.discount.powi(t as i32)
            * naive_cost(
                &frames[t],
                &params,
                &wt,
                &model,
                &s,
                &actions[t..t + 1],
                &target,
            );
        s = model.step(&s, &actions[t]);
    }
    for t in 1..4 {
        expect += w.acc_jerk * (actions[t][0] - actions[t - 1][0]).powi(2)
            + w.steer_jerk * (actions[t][1] - actions[t - 1][1]).powi(2);
    }
    assert!((c - expect).abs() < 1e-9 * expect.abs(), "{c} vs {expect}");
    let fd = fd_grad(&mut engine, &model, &s0, &actions, &g);
    assert!(rel_err(&g, &fd) < 1e-4);
    // Too few frames for the horizon is an error, not a panic.
    assert!(engine.cost(&model, &s0, &[[0.0; 2]; 5]).is_err());
}

#[test]
fn discount_target_and_jerk_by_hand() {
    // Empty BEV, ego at rest with no throttle: it stays at the origin whatever the steering.
    let bev = Bev::zeros(12, 32, 32, 0.2).unwrap();
    let model = KinematicBicycle::default();
    let w = CostWeights::thesis_mpc();
    let target = Target {
        x: 10.0,
        y: -2.0,
        yaw: Some(3.0),
    };
    let s0 = [0.0, 0.0, -3.0, 0.0];
    let actions = [[0.0, 0.0], [0.0, 0.5], [0.0, -0.5]];
    let mut engine = CostEngine::<f64>::new(CostParams::default()).unwrap();
    engine
        .prepare(&World::Repeated(bev.view()), &w, target)
        .unwrap();
    let c = engine.cost(&model, &s0, &actions).unwrap();
    // Per step: 300·(10 + 2) + 100·|wrap(−3 − 3)| = 3600 + 100·(2π − 6).
    let step = 3600.0 + 100.0 * (std::f64::consts::TAU - 6.0);
    let discounted = step * (1.0 + 0.97 + 0.97 * 0.97);
    let jerk = 10.0 * (0.25 + 1.0);
    assert!(
        (c - (discounted + jerk)).abs() < 1e-9,
        "{c} vs {}",
        discounted + jerk
    );
}

#[test]
fn discount_of_the_map_part_by_hand() {
    // One all-ones channel with weight 1: every step sees the same overlap S at rest.
    let mut bev = Bev::zeros(12, 60, 60, 0.2).unwrap();
    bev.data_mut()[channel::OFFROAD * 3600..].fill(1);
    let model = KinematicBicycle::default();
    let mut w = CostWeights {
        class: vec![0.0; 12],
        location: 0.0,
        yaw: 0.0,
        acc_jerk: 0.0,
        steer_jerk: 0.0,
    };
    w.class[channel::OFFROAD] = 1.0;
    let params = CostParams {
        discount: 0.5,
        ..CostParams::default()
    };
    let mut engine = CostEngine::<f64>::new(params).unwrap();
    let s0 = [6.0, 0.0, 0.0, 0.0];
    let target = Target {
        x: 0.0,
        y: 0.0,
        yaw: None,
    };
    engine
        .prepare(&World::Repeated(bev.view()), &w, target)
        .unwrap();
    let one = engine.cost(&model, &s0, &[[0.0, 0.0]]).unwrap();
    let three = engine.cost(&model, &s0, &[[0.0, 0.0]; 3]).unwrap();
    assert!(one > 0.0);
    assert!((three - one * 1.75).abs() < 1e-9 * three);
    // At rest the heatmap is the body plus 2.7 m margins; fully inside the raster here, its integral
    // over the plane is 4·∫∫ (L·G)^α, computed by a fine midpoint rule.
    let hp = HeatmapParams::default();
    let (d_lat, d_long) = hp.margins(0.0);
    let n = 2000;
    let mut integral = 0.0;
    for a in 0..n {
        for b in 0..n {
            let (u, v) = (
                (a as f64 + 0.5) / n as f64 * d_long,
                (b as f64 + 0.5) / n as f64 * d_lat,
            );
            integral += hp.value(u, v, 0.0);
        }
    }
    integral *= 4.0 * d_long * d_lat / (n * n) as f64;
    // Pixel sum ≈ integral / pixel area.
    assert!(
        (one - integral / 0.04).abs() < 0.01 * one,
        "{one} vs {}",
        integral / 0.04
    );
}

/// A planner's model with memory (the residual ego model, random output layer): the engine
/// unrolls it after the executed actions, as its plain rollout does, and its gradient — which
/// reaches each action also through the later steps that read it — matches finite differences,
/// in `f64` and to the fast kernel's precision in `f32`.
#[test]
fn gradient_through_a_model_with_memory() {
    let mut residual = MlpWeights::init(4);
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut uniform = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    residual.w3 = (0..HIDDEN * 4).map(|_| uniform()).collect();
    residual.b3 = vec![0.4, -0.3, 0.2, -0.5];
    let plain = ResidualBicycle {
        bicycle: KinematicBicycle::default(),
        residual,
    };
    let mut model = ResidualEgo::new(plain.clone()).expect("valid model");
    // Executed actions, oldest first as the plain rollout takes them.
    let executed: Vec<[f64; 2]> = (0..PAST_ACTIONS)
        .map(|k| [0.6 - 0.1 * k as f64, 0.3 * (k as f64).sin()])
        .collect();
    let newest_first: Vec<[f64; 2]> = executed.iter().rev().copied().collect();
    model.set_executed(&newest_first);
    let bev = random_bev(77, 12, 96, 96);
    let w = weights(1.0);
    let target = Target {
        x: 12.0,
        y: 1.5,
        yaw: Some(0.2),
    };
    let s0 = [0.0, 0.0, 0.0, 6.0];
    let actions: Vec<[f64; 2]> = (0..12)
        .map(|t| [0.5 * (t as f64 * 0.7).cos(), 0.4 * (t as f64 * 0.45).sin()])
        .collect();
    let mut engine = CostEngine::<f64>::new(CostParams::default()).unwrap();
    engine
        .prepare(&World::Repeated(bev.view()), &w, target)
        .unwrap();
    let mut g = vec![[0.0; 2]; actions.len()];
    let c = engine.cost_and_grad(&model, &s0, &actions, &mut g).unwrap();
    let rollout = plain.rollout(s0, &executed, &actions);
    assert_eq!(engine.trajectory(), &rollout[..]);
    assert_eq!(c, engine.cost(&model, &s0, &actions).unwrap());
    let fd = fd_grad(&mut engine, &model, &s0, &actions, &g);
    let e = rel_err(&g, &fd);
    assert!(e < 1e-4, "relative error {e}: analytic {g:?} fd {fd:?}");
    // The memory matters: the bicycle's gradient is another one.
    let mut gb = vec![[0.0; 2]; actions.len()];
    engine
        .cost_and_grad(&plain.bicycle, &s0, &actions, &mut gb)
        .unwrap();
    assert!(rel_err(&gb, &g) > 1e-3);
    let mut e32 = CostEngine::<f32>::new(CostParams::default()).unwrap();
    e32.prepare(&World::Repeated(bev.view()), &w, target)
        .unwrap();
    let mut g32 = vec![[0.0; 2]; actions.len()];
    let c32 = e32.cost_and_grad(&model, &s0, &actions, &mut g32).unwrap();
    assert!((c32 - c).abs() <= 1e-5 * (1.0 + c.abs()), "{c32} vs {c}");
    assert!(rel_err(&g32, &g) < 1e-3, "f32 {g32:?} vs f64 {g:?}");
    // The planners' fast model takes its gradient by one vector–Jacobian product per step: the
    // exact model's gradient to the MLP's `f32` precision, in both engines.
    let mut fast = ResidualEgo::fast(plain.clone()).expect("valid model");
    fast.set_executed(&newest_first);
    assert!(fast.record_len() > 0 && model.record_len() == 0);
    let mut gf = vec![[0.0; 2]; actions.len()];
    let cf = engine.cost_and_grad(&fast, &s0, &actions, &mut gf).unwrap();
    assert!((cf - c).abs() <= 1e-5 * (1.0 + c.abs()), "{cf} vs {c}");
    assert!(rel_err(&gf, &g) < 1e-4, "fast {gf:?} vs exact {g:?}");
    let mut gf32 = vec![[0.0; 2]; actions.len()];
    e32.cost_and_grad(&fast, &s0, &actions, &mut gf32).unwrap();
    assert!(rel_err(&gf32, &g) < 1e-3, "fast f32 {gf32:?} vs f64 {g:?}");
    // The breakdown unrolls the same trajectory.
    let mut b = CostBreakdown::default();
    engine
        .breakdown(&model, &s0, &actions, &World::Repeated(bev.view()), &mut b)
        .unwrap();
    assert!((b.total - c).abs() <= 1e-9 * (1.0 + c.abs()));
}

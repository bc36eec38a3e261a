//! Maximum-entropy inverse optimal control of the cost's weights over sampled alternatives.
//!
//! The total cost is linear in its weights (SPEC §4): `C(a) = θ·φ(a)` with `φ` the discounted
//! per-class overlaps, the discounted target L1 terms and the jerk sums of an action sequence `a`
//! ([`Features`]). Under the maximum-entropy model a demonstrator picks `a` with probability
//! `∝ exp(−θ·φ(a))`. Over a finite candidate set per state (the expert's sequence first, then
//! alternatives), the negative log-likelihood of the expert's choices
//!
//! `L(θ) = mean_i log Σ_j exp(−θ·(φ_ij − φ_i0))`
//!
//! is convex in `θ`, its gradient is `mean_i (φ_i0 − E_p[φ_i])` and its Hessian the mean of the
//! candidates' feature covariances, so a projected Newton method finds the optimum in a few
//! steps. The fit ([`fit`]) works in units of each feature's spread over the candidates (a weight
//! times its feature's standard deviation: nats per standard deviation), first fits the scale `c`
//! of the hand weights' direction alone, then the full vector under a Gaussian prior centred on
//! `c` times the hand weights (strength [`FitConfig::prior`]): a feature the candidates never
//! exercise (a pedestrian nobody drives into) keeps its hand weight instead of falling to zero.
//! The fitted vector is then scaled so that its target-location weight is the hand set's: the
//! likelihood fixes the weights' ratios and their temperature, and the planners' step sizes and
//! MPPI's temperature are tuned to the hand sets' magnitudes. Where the hand direction explains
//! the expert worse than chance (`c` → 0, as for the hand sets, which need the throttle cut to
//! hold a speed) the prior is a plain ridge toward zero.
//!
//! Optionally ([`FitConfig::anchor`]) the target pull and the jerks ([`ANCHOR`]) are fitted as
//! one feature, the hand set's `w_loc·φ_loc + w_jerk·φ_jerk` with one learned weight, so that
//! they keep the hand set's ratio. Fitted freely, the jerks carry most of the signal: perturbed
//! sequences and the planner's optima are rougher than the expert's, so the likelihood weights
//! the jerks by orders of magnitude over the overlaps; anchored, the remaining features barely
//! separate the expert from its alternatives.
//!
//! The hazards ([`HAZARDS`]: vehicles, red/yellow lanes and lights, pedestrians) have a floor: their
//! learned weight is at least the hand set's ([`FitConfig::hazard_floors`], a constrained
//! maximum-likelihood fit, not a clamp afterwards). The expert keeps a shorter gap to its leader
//! than the vehicle heatmap's margin, and a pedestrian is rarely near any candidate, so the
//! likelihood alone would teach the planner to ignore both.
//!
//! Hand-written: the problem has 16 unknowns, and its Cholesky solve and line search are a few
//! dozen lines; no crate of the workspace offers a bound-constrained Newton method.

use tarmac_cost::{
    Action, BevView, CostBreakdown, CostEngine, CostError, CostParams, CostWeights, EgoModel,
    State, Target, World, channel,
};

/// Number of features (and weights): one per BEV channel, then target location, target yaw,
/// acceleration jerk and steer jerk.
pub const FEATURES: usize = channel::COUNT + 4;

/// Index of the target-location feature.
pub const LOCATION: usize = channel::COUNT;
/// Index of the target-yaw feature.
pub const YAW: usize = channel::COUNT + 1;
/// Index of the acceleration-jerk feature.
pub const ACC_JERK: usize = channel::COUNT + 2;
/// Index of the steer-jerk feature.
pub const STEER_JERK: usize = channel::COUNT + 3;

/// One feature vector `φ(a)`.
pub type Features = [f64; FEATURES];

/// The names of the features, for reports.
pub fn feature_names() -> [&'static str; FEATURES] {
    let mut names = ["location"; FEATURES];
    for (k, c) in tarmac_geom::Channel::ALL.iter().enumerate() {
        names[k] = c.name();
    }
    names[LOCATION] = "location";
    names[YAW] = "yaw";
    names[ACC_JERK] = "acc_jerk";
    names[STEER_JERK] = "steer_jerk";
    names
}

/// The weights as a vector in feature order.
pub fn to_vector(w: &CostWeights) -> Features {
    let mut v = [0.0; FEATURES];
    v[..channel::COUNT].copy_from_slice(&w.class[..channel::COUNT]);
    v[LOCATION] = w.location;
    v[YAW] = w.yaw;
    v[ACC_JERK] = w.acc_jerk;
    v[STEER_JERK] = w.steer_jerk;
    v
}

/// The weights of a vector in feature order.
pub fn from_vector(v: &Features) -> CostWeights {
    CostWeights {
        class: v[..channel::COUNT].to_vec(),
        location: v[LOCATION],
        yaw: v[YAW],
        acc_jerk: v[ACC_JERK],
        steer_jerk: v[STEER_JERK],
    }
}

/// The hazards (vehicles, a red or yellow light's lanes and stop line, pedestrians): with
/// [`FitConfig::hazard_floors`] their learned weights are at least the hand set's.
pub const HAZARDS: [usize; 4] = [
    channel::VEHICLES,
    channel::RED_YELLOW_LANES,
    channel::RED_YELLOW_LIGHTS,
    channel::PEDESTRIANS,
];

/// The anchor: the target location and the two jerks, kept at the hand set's ratio with
/// [`FitConfig::anchor`].
pub const ANCHOR: [usize; 3] = [LOCATION, ACC_JERK, STEER_JERK];

/// The light channels (red/yellow and green lanes and stop lines).
pub const LIGHTS: [usize; 4] = [
    channel::RED_YELLOW_LANES,
    channel::GREEN_LANES,
    channel::GREEN_LIGHTS,
    channel::RED_YELLOW_LIGHTS,
];

/// What a weight may do in the fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bound {
    /// Any sign.
    Free,
    /// Non-negative (a physical penalty: vehicles, pedestrians, offroad, the target pulls, the
    /// jerks).
    NonNegative,
    /// Kept at the hand value (the agent's own box, which every candidate overlaps alike).
    Fixed,
}

/// The bound of every weight: non-negative where the sign is physical (vehicles, red/yellow
/// lanes and lights, pedestrians, offroad, the target and jerk terms) and on the thin features
/// (lane markings, green stop lines), fixed for the agent channel, free for the lane and road
/// classes (the thesis rewards road and route lanes with negative weights). A reward on a thin
/// feature is an attractor: the expert crosses green stop lines and markings on its way, so an
/// unbounded likelihood rewards them, and a planner with that reward parks on the line.
pub fn bounds() -> [Bound; FEATURES] {
    let mut b = [Bound::Free; FEATURES];
    for k in [
        channel::VEHICLES,
        channel::RED_YELLOW_LANES,
        channel::RED_YELLOW_LIGHTS,
        channel::LANE_MARKINGS,
        channel::GREEN_LIGHTS,
        channel::PEDESTRIANS,
        channel::OFFROAD,
        LOCATION,
        YAW,
        ACC_JERK,
        STEER_JERK,
    ] {
        b[k] = Bound::NonNegative;
    }
    b[channel::AGENT] = Bound::Fixed;
    b
}

/// Computes `φ(a)` for one state from the cost crate's `f64` breakdown (its unweighted overlaps,
/// target distances and jerk sums, discounted as the cost discounts them), so that `θ·φ(a)` is
/// the cost of `a` under weights `θ` (checked against [`CostEngine::cost`] in the tests).
pub struct FeatureEngine {
    engine: CostEngine<f64>,
    breakdown: CostBreakdown,
}

impl FeatureEngine {
    /// An engine with the heatmap and discount `params`.
    pub fn new(params: CostParams) -> Result<Self, CostError> {
        Ok(Self {
            engine: CostEngine::new(params)?,
            breakdown: CostBreakdown::default(),
        })
    }

    /// Sets the frame (repeated over the horizon) and target of the following evaluations.
    pub fn prepare(&mut self, frame: &BevView<'_>, target: Target) -> Result<(), CostError> {
        let mut w = CostWeights::thesis_mpc();
        w.class.resize(frame.channels(), 0.0);
        self.engine.prepare(&World::Repeated(*frame), &w, target)
    }

    /// `φ(actions)` from `s0` under `model`, on the prepared frame.
    pub fn features<M: EgoModel>(
        &mut self,
        model: &M,
        s0: &State,
        actions: &[Action],
        frame: &BevView<'_>,
    ) -> Result<Features, CostError> {
        let b = &mut self.breakdown;
        self.engine
            .breakdown(model, s0, actions, &World::Repeated(*frame), b)?;
        let gamma = self.engine.params().discount;
        let c = b.channels.min(channel::COUNT);
        let mut phi = [0.0; FEATURES];
        let mut disc = 1.0;
        for t in 0..b.steps {
            let row = &b.overlap[t * b.channels..];
            for k in 0..c {
                phi[k] += disc * row[k];
            }
            phi[LOCATION] += disc * b.location_per_step[t];
            phi[YAW] += disc * b.yaw_per_step[t];
            disc *= gamma;
        }
        [phi[ACC_JERK], phi[STEER_JERK]] = b.jerk_sums;
        Ok(phi)
    }
}

/// `θ·φ`.
pub fn dot(theta: &Features, phi: &Features) -> f64 {
    theta.iter().zip(phi).map(|(a, b)| a * b).sum()
}

/// `L(θ)` of the expert among its candidates (`sets[i][0]` the expert's features) for raw
/// weights `theta` (not divided by a scale): the mean over the sets with an alternative; 0 when
/// there are none.
pub fn nll(sets: &[Vec<Features>], theta: &Features) -> f64 {
    let mut total = 0.0;
    let mut n = 0usize;
    for set in sets.iter().filter(|s| s.len() > 1) {
        let e = dot(theta, &set[0]);
        let costs: Vec<f64> = set.iter().map(|phi| e - dot(theta, phi)).collect();
        let m = costs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        total += m + costs.iter().map(|c| (c - m).exp()).sum::<f64>().ln();
        n += 1;
    }
    if n == 0 { 0.0 } else { total / n as f64 }
}

/// Settings of [`fit`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitConfig {
    /// Strength of the Gaussian prior around the scaled hand weights, in nats per squared
    /// standard deviation of each feature.
    pub prior: f64,
    /// Newton iterations at most (per pass).
    pub iterations: usize,
    /// Learn the target pull and the jerks ([`ANCHOR`]) as one feature at the hand set's ratio
    /// (module docs).
    pub anchor: bool,
    /// Weights kept at the hand value (not fitted).
    pub keep: [bool; FEATURES],
    /// Keep every hazard weight ([`HAZARDS`]) at least the hand set's (module docs).
    pub hazard_floors: bool,
}

impl Default for FitConfig {
    fn default() -> Self {
        Self {
            prior: 0.02,
            iterations: 60,
            anchor: false,
            keep: [false; FEATURES],
            hazard_floors: true,
        }
    }
}

/// The result of [`fit`].
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    /// The learned weights in the hand weights' units: scaled so that the target-location weight
    /// is the hand set's.
    pub weights: Features,
    /// The maximum-likelihood weights themselves (their temperature the expert's): what
    /// [`nll`] of held-out sets is evaluated at.
    pub raw: Features,
    /// `c`: the maximum-likelihood scale of the hand weights' direction (their inverse
    /// temperature as a model of the expert).
    pub scale: f64,
    /// `L` of the hand weights at scale `c`.
    pub nll_hand: f64,
    /// `L` of the learned weights (at their fitted scale, without the prior term).
    pub nll: f64,
    /// Newton iterations run.
    pub iterations: usize,
}

/// The candidate sets of one situation in the fit's units: `Δ_ij = (φ_ij − φ_i0)/σ` for the
/// alternatives `j ≥ 1` of state `i`, all states' rows in one flat array.
struct Problem {
    rows: Vec<Features>,
    /// `rows[starts[i]..starts[i + 1]]` are state `i`'s.
    starts: Vec<usize>,
}

impl Problem {
    fn states(&self) -> usize {
        self.starts.len() - 1
    }

    /// `L(θ)`, and its gradient and Hessian when asked (θ in the fit's units).
    fn eval(&self, theta: &Features, mut grad: Option<(&mut Features, &mut Hessian)>) -> f64 {
        let n = self.states().max(1) as f64;
        let mut total = 0.0;
        if let Some((g, h)) = grad.as_mut() {
            **g = [0.0; FEATURES];
            **h = [[0.0; FEATURES]; FEATURES];
        }
        let mut p = Vec::new();
        for i in 0..self.states() {
            let rows = &self.rows[self.starts[i]..self.starts[i + 1]];
            // The expert's own row (Δ = 0) is term exp(0) of the sum.
            let m = rows.iter().map(|r| -dot(theta, r)).fold(0.0f64, f64::max);
            p.clear();
            p.extend(rows.iter().map(|r| (-dot(theta, r) - m).exp()));
            let z = (-m).exp() + p.iter().sum::<f64>();
            total += m + z.ln();
            if let Some((g, h)) = grad.as_mut() {
                // ∂/∂θ log Σ exp(−θ·Δ) = −E_p[Δ]; ∂² = Cov_p[Δ] (expert row: Δ = 0).
                let mut mean = [0.0; FEATURES];
                for (r, &w) in rows.iter().zip(&p) {
                    for d in 0..FEATURES {
                        mean[d] += w / z * r[d];
                    }
                }
                for d in 0..FEATURES {
                    g[d] -= mean[d] / n;
                }
                for (r, &w) in rows.iter().zip(&p) {
                    let q = w / z;
                    for a in 0..FEATURES {
                        for b in a..FEATURES {
                            h[a][b] += q * r[a] * r[b] / n;
                        }
                    }
                }
                for a in 0..FEATURES {
                    for b in a..FEATURES {
                        h[a][b] -= mean[a] * mean[b] / n;
                    }
                }
            }
        }
        if let Some((_, h)) = grad.as_mut() {
            for a in 0..FEATURES {
                for b in 0..a {
                    h[a][b] = h[b][a];
                }
            }
        }
        total / n
    }
}

type Hessian = [[f64; FEATURES]; FEATURES];

/// Solves `H x = b` for the unknowns in `free` (Cholesky; the others are 0), `None` when the
/// reduced matrix is not positive definite.
fn solve(h: &Hessian, b: &Features, free: &[usize]) -> Option<Features> {
    let n = free.len();
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = h[free[i]][free[j]];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if s <= 0.0 {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    let mut y = vec![0.0; n];
    for i in 0..n {
        let mut s = b[free[i]];
        for k in 0..i {
            s -= l[i * n + k] * y[k];
        }
        y[i] = s / l[i * n + i];
    }
    let mut x = [0.0; FEATURES];
    for i in (0..n).rev() {
        let mut s = y[i];
        for k in i + 1..n {
            s -= l[k * n + i] * x[free[k]];
        }
        x[free[i]] = s / l[i * n + i];
    }
    Some(x)
}

/// Fits the weights of one situation to candidate sets (`sets[i][0]` the expert's features,
/// the rest alternatives; sets with no alternative carry no information and are skipped),
/// starting from and regularised toward the direction of `hand` (module docs). `None` when no
/// set has an alternative.
pub fn fit(sets: &[Vec<Features>], hand: &Features, config: &FitConfig) -> Option<Fit> {
    // With the anchor, the target pull and the jerks are one feature at the hand set's ratio,
    // in the location slot (its weight `hand[LOCATION]` at the hand set's unit).
    let anchored = config.anchor && hand[LOCATION] > 0.0;
    let anchor = |phi: &Features| {
        let mut p = *phi;
        if anchored {
            p[LOCATION] = ANCHOR.iter().map(|&d| hand[d] * phi[d]).sum::<f64>() / hand[LOCATION];
            for d in ANCHOR.into_iter().filter(|&d| d != LOCATION) {
                p[d] = 0.0;
            }
        }
        p
    };
    let anchored_sets: Vec<Vec<Features>> = sets
        .iter()
        .filter(|s| s.len() > 1)
        .map(|s| s.iter().map(anchor).collect())
        .collect();
    let sets = &anchored_sets[..];
    // Spread of every feature over all candidates (the fit's units).
    let all = sets.iter().flat_map(|s| s.iter());
    let (mut sum, mut sum2, mut count) = ([0.0; FEATURES], [0.0; FEATURES], 0.0);
    for phi in all {
        for d in 0..FEATURES {
            sum[d] += phi[d];
            sum2[d] += phi[d] * phi[d];
        }
        count += 1.0;
    }
    if count == 0.0 {
        return None;
    }
    let mut sigma = [0.0; FEATURES];
    let mut bound = bounds();
    for d in 0..FEATURES {
        let var = (sum2[d] / count - (sum[d] / count).powi(2)).max(0.0);
        sigma[d] = var.sqrt();
        if sigma[d] < 1e-9 {
            // A feature no candidate changes carries no information: keep the hand weight.
            sigma[d] = 1.0;
            bound[d] = Bound::Fixed;
        }
        if config.keep[d] {
            bound[d] = Bound::Fixed;
        }
    }
    let mut problem = Problem {
        rows: Vec::new(),
        starts: vec![0],
    };
    for set in sets {
        let e = &set[0];
        for phi in &set[1..] {
            let mut r = [0.0; FEATURES];
            for d in 0..FEATURES {
                r[d] = (phi[d] - e[d]) / sigma[d];
            }
            problem.rows.push(r);
        }
        problem.starts.push(problem.rows.len());
    }
    // θ' = θ·σ (a weight in nats per standard deviation of its feature), so θ'·Δ' = θ·(φ − φ_0).
    let h_dir: Features = std::array::from_fn(|d| hand[d] * sigma[d]);
    let scaled = |c: f64| h_dir.map(|x| c * x);
    // Stage 1: the scale of the hand direction (1-D Newton on c ≥ 0 with backtracking).
    let mut c = 1.0 / dot(&h_dir, &h_dir).sqrt().max(1e-12);
    let (mut g, mut h) = ([0.0; FEATURES], [[0.0; FEATURES]; FEATURES]);
    let mut f1 = problem.eval(&scaled(c), None);
    for _ in 0..50 {
        problem.eval(&scaled(c), Some((&mut g, &mut h)));
        let g1 = dot(&g, &h_dir);
        let mut h1 = 0.0;
        for a in 0..FEATURES {
            for b in 0..FEATURES {
                h1 += h_dir[a] * h[a][b] * h_dir[b];
            }
        }
        let mut step = if h1 > 1e-15 { -g1 / h1 } else { -g1 * c };
        let mut moved = false;
        for _ in 0..30 {
            let next = (c + step).max(0.0);
            let fn_ = problem.eval(&scaled(next), None);
            if fn_ < f1 {
                moved = (next - c).abs() > 1e-9 * c.max(1e-12);
                c = next;
                f1 = fn_;
                break;
            }
            step *= 0.5;
        }
        if !moved {
            break;
        }
    }
    let c = c.max(1e-12);
    let prior_mean = scaled(c);
    let nll_hand = problem.eval(&prior_mean, None);
    // Stage 2: projected Newton on L(θ') + prior/2·|θ' − c·h'|² under the bounds.
    let objective = |p: &Problem, t: &Features| {
        let mut r = 0.0;
        for d in 0..FEATURES {
            r += (t[d] - prior_mean[d]).powi(2);
        }
        p.eval(t, None) + 0.5 * config.prior * r
    };
    // The hazard floors in the fit's units, set once the unit of the output is known.
    let mut floor = [0.0; FEATURES];
    let project = |t: &mut Features, floor: &Features| {
        for d in 0..FEATURES {
            match bound[d] {
                Bound::Free => {}
                Bound::NonNegative => t[d] = t[d].max(floor[d]),
                Bound::Fixed => t[d] = prior_mean[d],
            }
        }
    };
    let newton = |theta: &mut Features, floor: &Features| -> usize {
        let (mut g, mut h) = ([0.0; FEATURES], [[0.0; FEATURES]; FEATURES]);
        project(theta, floor);
        let mut f = objective(&problem, theta);
        let mut iterations = 0;
        for _ in 0..config.iterations {
            iterations += 1;
            problem.eval(theta, Some((&mut g, &mut h)));
            for d in 0..FEATURES {
                g[d] += config.prior * (theta[d] - prior_mean[d]);
                h[d][d] += config.prior;
            }
            let free: Vec<usize> = (0..FEATURES)
                .filter(|&d| match bound[d] {
                    Bound::Free => true,
                    Bound::NonNegative => theta[d] > floor[d] + 1e-12 || g[d] < 0.0,
                    Bound::Fixed => false,
                })
                .collect();
            let neg: Features = g.map(|x| -x);
            let Some(step) = solve(&h, &neg, &free) else {
                break;
            };
            let mut alpha = 1.0;
            let mut improved = false;
            for _ in 0..30 {
                let mut next = *theta;
                for d in 0..FEATURES {
                    next[d] += alpha * step[d];
                }
                project(&mut next, floor);
                let fn_ = objective(&problem, &next);
                if fn_ < f {
                    improved = f - fn_ > 1e-12 * (1.0 + f.abs());
                    *theta = next;
                    f = fn_;
                    break;
                }
                alpha *= 0.5;
            }
            if !improved {
                break;
            }
        }
        iterations
    };
    // Back to raw weights, then to the hand weights' units: the target-location weight is the
    // hand set's (the planners' step sizes and the MPPI temperature are tuned to that pull).
    let norm = |v: &Features| dot(v, v).sqrt();
    let unit_of = |theta: &Features| {
        let raw: Features = std::array::from_fn(|d| theta[d] / sigma[d]);
        if hand[LOCATION] > 0.0 && raw[LOCATION] > 1e-9 * norm(&raw) {
            hand[LOCATION] / raw[LOCATION]
        } else {
            norm(&h_dir) / norm(theta).max(1e-300)
        }
    };
    let mut theta = prior_mean;
    let mut iterations = newton(&mut theta, &floor);
    if config.hazard_floors {
        // A floor moves the location weight and with it the unit: two passes settle it.
        for _ in 0..2 {
            let unit = unit_of(&theta);
            for d in HAZARDS {
                if bound[d] == Bound::NonNegative {
                    floor[d] = hand[d].max(0.0) * sigma[d] / unit;
                }
            }
            iterations += newton(&mut theta, &floor);
        }
    }
    let nll = problem.eval(&theta, None);
    let mut raw: Features = std::array::from_fn(|d| theta[d] / sigma[d]);
    if anchored {
        let pull = raw[LOCATION] / hand[LOCATION];
        for d in ANCHOR {
            raw[d] = pull * hand[d];
        }
    }
    let unit = unit_of(&theta);
    let weights: Features = std::array::from_fn(|d| {
        if bound[d] == Bound::Fixed || (anchored && ANCHOR.contains(&d)) {
            hand[d]
        } else if config.hazard_floors && HAZARDS.contains(&d) {
            (raw[d] * unit).max(hand[d])
        } else {
            raw[d] * unit
        }
    });
    Some(Fit {
        weights,
        raw,
        scale: c,
        nll_hand,
        nll,
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use tarmac_cost::{Bev, KinematicBicycle};

    /// A 12-channel frame of seeded random bits (about a third set) on 48 × 64 px at 0.25 m/px.
    fn random_frame(seed: u64) -> Bev {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut bev = Bev::zeros(channel::COUNT, 48, 64, 0.25).expect("frame");
        for b in bev.data_mut() {
            *b = u8::from(rng.random_range(0..3) == 0) * 255;
        }
        bev
    }

    /// `θ·φ(a)` is the cost engine's `C(a)` under weights `θ`, for random weights (lanes
    /// negative as the thesis has them), targets with and without a yaw, and random actions.
    #[test]
    fn weights_dot_features_is_the_engines_cost() {
        let model = KinematicBicycle::default();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for seed in 0..4 {
            let bev = random_frame(seed);
            let frame = bev.view();
            let target = Target {
                x: 9.0,
                y: 4.0,
                yaw: (seed % 2 == 0).then_some(0.4),
            };
            let mut features = FeatureEngine::new(CostParams::default()).expect("engine");
            features.prepare(&frame, target).expect("prepare");
            let theta: Features = std::array::from_fn(|_| rng.random_range(-1.0..2.0));
            let weights = from_vector(&theta);
            let mut engine = CostEngine::<f64>::new(CostParams::default()).expect("engine");
            engine
                .prepare(&World::Repeated(frame), &weights, target)
                .expect("prepare");
            let s0: State = [4.0, 6.0, 0.2, 3.0];
            let actions: Vec<Action> = (0..10)
                .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-0.5..0.5)])
                .collect();
            let phi = features
                .features(&model, &s0, &actions, &frame)
                .expect("features");
            let cost = engine.cost(&model, &s0, &actions).expect("cost");
            assert!(phi[..channel::COUNT].iter().any(|&o| o > 0.0));
            assert!(
                (dot(&theta, &phi) - cost).abs() <= 1e-9 * (1.0 + cost.abs()),
                "seed {seed}: θ·φ {} vs C {cost}",
                dot(&theta, &phi)
            );
        }
    }

    /// Candidate sets of `states` states with `alternatives` alternatives each, whose features
    /// are standard normal (the agent channel constant), the demonstrator's choice drawn from
    /// the maximum-entropy model of `theta` and put first.
    fn synthetic_sets(theta: &Features, states: usize, alternatives: usize) -> Vec<Vec<Features>> {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let normal = |rng: &mut ChaCha8Rng| {
            // Box–Muller.
            let (u, v): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        };
        (0..states)
            .map(|_| {
                let mut set: Vec<Features> = (0..=alternatives)
                    .map(|_| {
                        let mut phi: Features = std::array::from_fn(|_| normal(&mut rng));
                        phi[channel::AGENT] = 1.0;
                        phi
                    })
                    .collect();
                let costs: Vec<f64> = set.iter().map(|phi| dot(theta, phi)).collect();
                let m = costs.iter().copied().fold(f64::INFINITY, f64::min);
                let p: Vec<f64> = costs.iter().map(|c| (m - c).exp()).collect();
                let mut u = rng.random::<f64>() * p.iter().sum::<f64>();
                let chosen = p
                    .iter()
                    .position(|&q| {
                        u -= q;
                        u <= 0.0
                    })
                    .unwrap_or(p.len() - 1);
                set.swap(0, chosen);
                set
            })
            .collect()
    }

    /// The analytic gradient and Hessian of `L` match central finite differences.
    #[test]
    fn nll_gradient_and_hessian_match_finite_differences() {
        let truth: Features = std::array::from_fn(|d| 0.5 - 0.07 * d as f64);
        let sets = synthetic_sets(&truth, 40, 5);
        let problem = Problem {
            rows: sets
                .iter()
                .flat_map(|s| {
                    s[1..]
                        .iter()
                        .map(|phi| std::array::from_fn(|d| phi[d] - s[0][d]))
                })
                .collect(),
            starts: (0..=sets.len()).map(|i| 5 * i).collect(),
        };
        let theta: Features = std::array::from_fn(|d| 0.3 * ((d as f64) * 0.7).sin());
        let (mut g, mut h) = ([0.0; FEATURES], [[0.0; FEATURES]; FEATURES]);
        let f = problem.eval(&theta, Some((&mut g, &mut h)));
        assert!(
            (f - nll(&sets, &theta)).abs() < 1e-12,
            "L by rows and by sets"
        );
        let eps = 1e-5;
        for d in 0..FEATURES {
            let (mut up, mut down) = (theta, theta);
            up[d] += eps;
            down[d] -= eps;
            let fd = (problem.eval(&up, None) - problem.eval(&down, None)) / (2.0 * eps);
            assert!((fd - g[d]).abs() < 1e-7, "∂L/∂θ_{d}: {fd} vs {}", g[d]);
            let (mut gu, mut gd) = ([0.0; FEATURES], [0.0; FEATURES]);
            let mut scratch = [[0.0; FEATURES]; FEATURES];
            problem.eval(&up, Some((&mut gu, &mut scratch)));
            problem.eval(&down, Some((&mut gd, &mut scratch)));
            for e in 0..FEATURES {
                let fd2 = (gu[e] - gd[e]) / (2.0 * eps);
                assert!(
                    (fd2 - h[d][e]).abs() < 1e-6,
                    "H[{d}][{e}]: {fd2} vs {}",
                    h[d][e]
                );
            }
        }
    }

    /// Choices drawn from a known weight vector give it back: its direction, the hand set's
    /// location weight as the unit, a better likelihood than the hand direction's; with the
    /// anchor (the truth's jerks at the hand set's ratio to its pull) and without.
    #[test]
    fn fit_recovers_the_weights_that_made_the_choices() {
        let mut truth: Features = std::array::from_fn(|d| 0.2 + 0.1 * (d % 5) as f64);
        truth[channel::ROAD] = -0.4;
        truth[channel::AGENT] = 0.0;
        truth[ACC_JERK] = 0.2;
        truth[STEER_JERK] = 0.2;
        let sets = synthetic_sets(&truth, 3000, 7);
        let mut hand = [1.0; FEATURES];
        hand[LOCATION] = 2.0;
        for anchor in [true, false] {
            let config = FitConfig {
                prior: 1e-4,
                anchor,
                ..FitConfig::default()
            };
            let fit = fit(&sets, &hand, &config).expect("fit");
            assert_eq!(fit.weights[LOCATION], hand[LOCATION]);
            assert_eq!(fit.weights[channel::AGENT], hand[channel::AGENT]);
            if anchor {
                assert_eq!(fit.weights[ACC_JERK], hand[ACC_JERK]);
                assert_eq!(fit.weights[STEER_JERK], hand[STEER_JERK]);
            }
            let scale = truth[LOCATION] / hand[LOCATION];
            for d in (0..FEATURES).filter(|&d| d != channel::AGENT) {
                let got = fit.weights[d] * scale;
                assert!(
                    (got - truth[d]).abs() < 0.1,
                    "anchor {anchor}, weight {d} ({}): {got} vs {}",
                    feature_names()[d],
                    truth[d]
                );
                assert!((fit.raw[d] - truth[d]).abs() < 0.1, "raw {d}");
            }
            assert!(fit.nll < fit.nll_hand, "{} vs {}", fit.nll, fit.nll_hand);
            assert!((fit.nll - nll(&sets, &fit.raw)).abs() < 1e-9);
        }
    }

    /// A physical penalty whose data would make it a reward stays at zero, or at the hand
    /// weight for a hazard with the floors on; a lane class may go negative.
    #[test]
    fn fit_keeps_physical_penalties_non_negative() {
        let mut truth: Features = [0.3; FEATURES];
        truth[channel::VEHICLES] = -0.8;
        truth[channel::PEDESTRIANS] = -0.8;
        truth[channel::ROUTE_LANES] = -0.8;
        truth[channel::AGENT] = 0.0;
        let sets = synthetic_sets(&truth, 2000, 7);
        let mut hand = [1.0; FEATURES];
        hand[channel::VEHICLES] = 0.5;
        let floors = FitConfig {
            anchor: false,
            ..FitConfig::default()
        };
        let no_floors = FitConfig {
            hazard_floors: false,
            ..floors
        };
        let floored = super::fit(&sets, &hand, &floors).expect("fit");
        let fit = super::fit(&sets, &hand, &no_floors).expect("fit");
        assert_eq!(fit.weights[channel::VEHICLES], 0.0);
        assert_eq!(fit.weights[channel::PEDESTRIANS], 0.0);
        assert!((floored.weights[channel::VEHICLES] - 0.5).abs() < 1e-9);
        assert!((floored.weights[channel::PEDESTRIANS] - 1.0).abs() < 1e-9);
        assert!(floored.nll >= fit.nll - 1e-12, "a floor cannot fit better");
        assert!(
            fit.weights[channel::ROUTE_LANES] < -0.5,
            "{}",
            fit.weights[channel::ROUTE_LANES]
        );
        for (d, b) in bounds().iter().enumerate() {
            if *b == Bound::NonNegative {
                assert!(fit.weights[d] >= 0.0, "{}", feature_names()[d]);
            }
        }
        assert!(
            super::fit(
                &[vec![[0.0; FEATURES]]],
                &[1.0; FEATURES],
                &FitConfig::default()
            )
            .is_none()
        );
    }
}

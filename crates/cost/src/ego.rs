//! Ego forward models: the reference kinematic bicycle of SPEC §3 (thesis eq. 4.4–4.12) behind the
//! [`EgoModel`] trait, with the Jacobians the cost's adjoint pass and a parameter learner need.

use serde::{Deserialize, Serialize};

/// Ego state `(x, y, yaw, v)` in metres, radians and m/s (SPEC §1). In the cost it lives in the BEV's
/// ego frame: the current ego at the origin, x forward, y left.
pub type State = [f64; 4];

/// Model action `(acc, steer)`, each nominally in `[-1, 1]`: `acc > 0` is throttle, `acc < 0` brake,
/// `steer > 0` turns left (counter-clockwise), SPEC §1.
pub type Action = [f64; 2];

/// Jacobians of one model step `s' = f(s, a)`; row `r` is the output component `s'_r`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepJacobian {
    /// `∂s'_r / ∂s_c`.
    pub ds: [[f64; 4]; 4],
    /// `∂s'_r / ∂a_c`.
    pub da: [[f64; 2]; 4],
}

/// Errors of an ego model's parameter vector.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EgoModelError {
    /// The parameter vector has the wrong length.
    #[error("ego model: expected {expected} parameters, got {got}")]
    ParamCount {
        /// Number of parameters the model has.
        expected: usize,
        /// Number given.
        got: usize,
    },
    /// A parameter is out of its valid range.
    #[error("ego model: parameter `{name}` = {value} is invalid ({why})")]
    InvalidParam {
        /// The parameter's name.
        name: &'static str,
        /// The rejected value.
        value: f64,
        /// Why it is rejected.
        why: &'static str,
    },
}

/// A differentiable one-step ego forward model `s_{t+1} = f(s_t, a_t; θ)`.
///
/// The cost's gradient reaches the actions through [`EgoModel::step_with_jacobian`] (reverse pass over
/// the unroll); a learner fits `θ` through [`EgoModel::param_jacobian`]. Implementations must be pure
/// (no interior state) so that planners may unroll them freely; a model with memory of earlier
/// actions ([`EgoModel::memory`]) holds only the executed ones, set between plans.
pub trait EgoModel {
    /// One explicit step.
    fn step(&self, s: &State, a: &Action) -> State;
    /// One step with the Jacobians of the next state w.r.t. the state and the action.
    fn step_with_jacobian(&self, s: &State, a: &Action) -> (State, StepJacobian);
    /// Number of learnable parameters.
    fn num_params(&self) -> usize;
    /// The learnable parameters, in the order of [`EgoModel::param_names`].
    fn params(&self) -> Vec<f64>;
    /// Names of the learnable parameters.
    fn param_names(&self) -> &'static [&'static str];
    /// Replaces the learnable parameters (validated).
    fn set_params(&mut self, p: &[f64]) -> Result<(), EgoModelError>;
    /// `out[p][r] = ∂s'_r / ∂θ_p` for one step; `out.len()` must be at least [`EgoModel::num_params`].
    fn param_jacobian(&self, s: &State, a: &Action, out: &mut [[f64; 4]]);

    /// How many earlier actions a step reads besides its own (0, the default: a Markov model).
    /// The cost engine feeds a model with memory the plan's own earlier actions and, before the
    /// plan's first step, the executed ones ([`EgoModel::executed`]).
    fn memory(&self) -> usize {
        0
    }

    /// The actions executed before the plan's first step, newest first ([`EgoModel::memory`] of
    /// them; empty for a Markov model).
    fn executed(&self) -> &[Action] {
        &[]
    }

    /// Replaces the executed actions (newest first; missing ones count as `(0, 0)`). A planner
    /// calls it between plans, never during an unroll; a Markov model ignores it.
    fn set_executed(&mut self, _executed: &[Action]) {}

    /// One step after the earlier actions `past` (newest first, [`EgoModel::memory`] of them).
    fn step_after(&self, s: &State, a: &Action, _past: &[Action]) -> State {
        self.step(s, a)
    }

    /// [`EgoModel::step_after`] with the Jacobians w.r.t. the state and the action, and
    /// `dpast[k][r][c] = ∂s'_r / ∂past[k]_c` written for `k < past.len()`.
    fn step_after_with_jacobian(
        &self,
        s: &State,
        a: &Action,
        _past: &[Action],
        _dpast: &mut [[[f64; 2]; 4]],
    ) -> (State, StepJacobian) {
        self.step_with_jacobian(s, a)
    }

    /// Floats a step keeps for its reverse pass ([`EgoModel::step_after_recorded`]); 0, the
    /// default, has the cost engine keep each step's full Jacobians instead. A model with many
    /// inputs (a network reading earlier actions) records its activations and takes one
    /// vector–Jacobian product per step, where full Jacobians would take one reverse pass per
    /// output.
    fn record_len(&self) -> usize {
        0
    }

    /// [`EgoModel::step_after`] that also writes what [`EgoModel::step_vjp`] needs of the step
    /// into `record` ([`EgoModel::record_len`] floats).
    fn step_after_recorded(
        &self,
        s: &State,
        a: &Action,
        past: &[Action],
        _record: &mut [f32],
    ) -> State {
        self.step_after(s, a, past)
    }

    /// The vector–Jacobian products of the step from `s` under `a` after `past` (recorded in
    /// `record` by [`EgoModel::step_after_recorded`]) with `lam = ∂C/∂s'`: returns `λᵀ·∂s'/∂s`
    /// and `λᵀ·∂s'/∂a`, and writes `dpast[k] = λᵀ·∂s'/∂past[k]` for `k < past.len()`. The
    /// default takes them from [`EgoModel::step_after_with_jacobian`].
    fn step_vjp(
        &self,
        s: &State,
        a: &Action,
        past: &[Action],
        _record: &[f32],
        lam: &State,
        dpast: &mut [Action],
    ) -> (State, Action) {
        vjp_from_jacobians(self, s, a, past, lam, dpast)
    }
}

/// [`EgoModel::step_vjp`] from the full Jacobians of [`EgoModel::step_after_with_jacobian`].
pub(crate) fn vjp_from_jacobians<M: EgoModel + ?Sized>(
    model: &M,
    s: &State,
    a: &Action,
    past: &[Action],
    lam: &State,
    dpast: &mut [Action],
) -> (State, Action) {
    let mut jac_past = vec![[[0.0; 2]; 4]; past.len()];
    let (_, j) = model.step_after_with_jacobian(s, a, past, &mut jac_past);
    jacobian_products(&j, &jac_past, lam, dpast)
}

/// `λᵀ·∂s'/∂s` and `λᵀ·∂s'/∂a` of a step's Jacobians `j`, writing `dpast[k] = λᵀ·jac_past[k]` (the
/// earlier actions' Jacobians).
pub(crate) fn jacobian_products(
    j: &StepJacobian,
    jac_past: &[[[f64; 2]; 4]],
    lam: &State,
    dpast: &mut [Action],
) -> (State, Action) {
    let times = |rows: &[[f64; 2]; 4]| -> Action {
        std::array::from_fn(|c| (0..4).map(|r| rows[r][c] * lam[r]).sum())
    };
    for (out, rows) in dpast.iter_mut().zip(jac_past) {
        *out = times(rows);
    }
    let ds = std::array::from_fn(|c| (0..4).map(|r| j.ds[r][c] * lam[r]).sum());
    (ds, times(&j.da))
}

/// The reference kinematic bicycle of SPEC §3 with learnable `θ = (l_r, wheelbase, accel_gain,
/// steer_gain)` (thesis `(l_r, L, α1, α2)`).
///
/// `a = accel_gain·acc`, `δ = steer_gain·steer`, `β = atan(l_r·tan δ / wheelbase)`, then explicit Euler
/// from the old state: `x += v·cos(yaw+β)·dt`, `y += v·sin(yaw+β)·dt`,
/// `yaw += v·cos β·tan δ / wheelbase·dt`, `v = max(0, v + a·dt)`.
///
/// Defaults, for the 4.9 m × 2.1 m sedan of SPEC §1 until a fitted model replaces them:
/// - `wheelbase = 2.9 m`: mid-size sedans of that length have 2.8–2.9 m (CARLA's Lincoln MKZ 2.85 m,
///   Tesla Model 3 2.875 m);
/// - `l_r = 1.45 m`: the centre of mass about half-way between the axles, as World on Rails' ego model
///   initialises its front and rear wheelbases equal;
/// - `accel_gain = 5 m/s²`: between a sedan's full-throttle launch (~3–4 m/s²) and full braking
///   (~7–8 m/s²), since the thesis model has a single gain for both (eq. 4.9);
/// - `steer_gain = 0.6 rad` (≈ 34°): a typical maximum road-wheel angle, giving a minimum turning radius
///   `wheelbase / tan(0.6) ≈ 4.2 m` at the rear axle;
/// - `dt = 0.05 s` (20 Hz, SPEC §1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KinematicBicycle {
    /// Distance from the rear axle to the reference point (m).
    pub l_r: f64,
    /// Distance between the axles (m).
    pub wheelbase: f64,
    /// Longitudinal acceleration at `acc = ±1` (m/s²).
    pub accel_gain: f64,
    /// Road-wheel angle at `steer = ±1` (rad).
    pub steer_gain: f64,
    /// Integration step (s); not learnable.
    pub dt: f64,
}

impl Default for KinematicBicycle {
    fn default() -> Self {
        Self {
            l_r: 1.45,
            wheelbase: 2.9,
            accel_gain: 5.0,
            steer_gain: 0.6,
            dt: 0.05,
        }
    }
}

const BICYCLE_PARAMS: [&str; 4] = ["l_r", "wheelbase", "accel_gain", "steer_gain"];

/// Shared intermediate values of one bicycle step.
struct BicycleTerms {
    tan_d: f64,
    sec2_d: f64,
    beta: f64,
    /// `∂β/∂δ`
    db_dd: f64,
    /// `∂β/∂l_r`
    db_dlr: f64,
    /// `∂β/∂wheelbase`
    db_dwb: f64,
    delta: f64,
}

impl KinematicBicycle {
    /// Checks that every field is finite and physically meaningful.
    pub fn validate(&self) -> Result<(), EgoModelError> {
        let checks = [
            ("l_r", self.l_r, self.l_r.is_finite(), "must be finite"),
            (
                "wheelbase",
                self.wheelbase,
                self.wheelbase.is_finite() && self.wheelbase > 0.0,
                "must be positive",
            ),
            (
                "accel_gain",
                self.accel_gain,
                self.accel_gain.is_finite(),
                "must be finite",
            ),
            (
                "steer_gain",
                self.steer_gain,
                self.steer_gain.is_finite(),
                "must be finite",
            ),
            (
                "dt",
                self.dt,
                self.dt.is_finite() && self.dt > 0.0,
                "must be positive",
            ),
        ];
        for (name, value, ok, why) in checks {
            if !ok {
                return Err(EgoModelError::InvalidParam { name, value, why });
            }
        }
        Ok(())
    }

    fn terms(&self, steer: f64) -> BicycleTerms {
        let delta = self.steer_gain * steer;
        let tan_d = delta.tan();
        let sec2_d = 1.0 + tan_d * tan_d;
        let r = self.l_r * tan_d / self.wheelbase;
        let beta = r.atan();
        let inv = 1.0 / (1.0 + r * r);
        BicycleTerms {
            tan_d,
            sec2_d,
            beta,
            db_dd: self.l_r / self.wheelbase * sec2_d * inv,
            db_dlr: tan_d / self.wheelbase * inv,
            db_dwb: -r / self.wheelbase * inv,
            delta,
        }
    }

    /// Subgradient of `max(0, u)` used for the speed: 1 for `u ≥ 0` (so that a car at rest with zero
    /// acceleration still "feels" throttle, as PyTorch's `clamp(min=0)` does), 0 below.
    fn speed_gate(&self, v: f64, acc: f64) -> (f64, f64) {
        let u = v + self.accel_gain * acc * self.dt;
        if u >= 0.0 { (u, 1.0) } else { (0.0, 0.0) }
    }
}

impl EgoModel for KinematicBicycle {
    fn step(&self, s: &State, a: &Action) -> State {
        let t = self.terms(a[1]);
        let [x, y, yaw, v] = *s;
        let h = yaw + t.beta;
        let (vn, _) = self.speed_gate(v, a[0]);
        [
            x + v * h.cos() * self.dt,
            y + v * h.sin() * self.dt,
            yaw + v * t.beta.cos() * t.tan_d / self.wheelbase * self.dt,
            vn,
        ]
    }

    fn step_with_jacobian(&self, s: &State, a: &Action) -> (State, StepJacobian) {
        let t = self.terms(a[1]);
        let [x, y, yaw, v] = *s;
        let dt = self.dt;
        let h = yaw + t.beta;
        let (ch, sh) = (h.cos(), h.sin());
        let (cb, sb) = (t.beta.cos(), t.beta.sin());
        let (vn, gate) = self.speed_gate(v, a[0]);
        let next = [
            x + v * ch * dt,
            y + v * sh * dt,
            yaw + v * cb * t.tan_d / self.wheelbase * dt,
            vn,
        ];
        let db_ds = t.db_dd * self.steer_gain;
        let dyaw_dd = v * dt / self.wheelbase * (cb * t.sec2_d - sb * t.tan_d * t.db_dd);
        let j = StepJacobian {
            ds: [
                [1.0, 0.0, -v * sh * dt, ch * dt],
                [0.0, 1.0, v * ch * dt, sh * dt],
                [0.0, 0.0, 1.0, cb * t.tan_d / self.wheelbase * dt],
                [0.0, 0.0, 0.0, gate],
            ],
            da: [
                [0.0, -v * sh * dt * db_ds],
                [0.0, v * ch * dt * db_ds],
                [0.0, dyaw_dd * self.steer_gain],
                [gate * self.accel_gain * dt, 0.0],
            ],
        };
        (next, j)
    }

    fn num_params(&self) -> usize {
        BICYCLE_PARAMS.len()
    }

    fn params(&self) -> Vec<f64> {
        vec![self.l_r, self.wheelbase, self.accel_gain, self.steer_gain]
    }

    fn param_names(&self) -> &'static [&'static str] {
        &BICYCLE_PARAMS
    }

    fn set_params(&mut self, p: &[f64]) -> Result<(), EgoModelError> {
        let &[l_r, wheelbase, accel_gain, steer_gain] = p else {
            return Err(EgoModelError::ParamCount {
                expected: BICYCLE_PARAMS.len(),
                got: p.len(),
            });
        };
        let candidate = Self {
            l_r,
            wheelbase,
            accel_gain,
            steer_gain,
            dt: self.dt,
        };
        candidate.validate()?;
        *self = candidate;
        Ok(())
    }

    fn param_jacobian(&self, s: &State, a: &Action, out: &mut [[f64; 4]]) {
        let t = self.terms(a[1]);
        let [_, _, yaw, v] = *s;
        let dt = self.dt;
        let h = yaw + t.beta;
        let (ch, sh) = (h.cos(), h.sin());
        let (cb, sb) = (t.beta.cos(), t.beta.sin());
        let (_, gate) = self.speed_gate(v, a[0]);
        let wb = self.wheelbase;
        // Sensitivities of (x, y, yaw) to β, and of yaw to δ and wheelbase directly.
        let dx_db = -v * sh * dt;
        let dy_db = v * ch * dt;
        let dyaw_db = -v * sb * t.tan_d / wb * dt;
        let dyaw_dd_direct = v * cb * t.sec2_d / wb * dt;
        let dyaw_dwb_direct = -v * cb * t.tan_d / (wb * wb) * dt;
        let through_beta = |db: f64| [dx_db * db, dy_db * db, dyaw_db * db, 0.0];
        out[0] = through_beta(t.db_dlr);
        let mut d_wb = through_beta(t.db_dwb);
        d_wb[2] += dyaw_dwb_direct;
        out[1] = d_wb;
        out[2] = [0.0, 0.0, 0.0, gate * a[0] * dt];
        // δ = steer_gain · steer, so ∂δ/∂steer_gain = steer.
        let dd = if self.steer_gain != 0.0 {
            t.delta / self.steer_gain
        } else {
            a[1]
        };
        let mut d_sg = through_beta(t.db_dd * dd);
        d_sg[2] += dyaw_dd_direct * dd;
        out[3] = d_sg;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd_check(m: &KinematicBicycle, s: State, a: Action) {
        let (_, j) = m.step_with_jacobian(&s, &a);
        let h = 1e-6;
        for c in 0..4 {
            let (mut sp, mut sm) = (s, s);
            sp[c] += h;
            sm[c] -= h;
            let (fp, fm) = (m.step(&sp, &a), m.step(&sm, &a));
            for r in 0..4 {
                let fd = (fp[r] - fm[r]) / (2.0 * h);
                assert!(
                    (fd - j.ds[r][c]).abs() < 1e-6,
                    "ds[{r}][{c}] {fd} vs {}",
                    j.ds[r][c]
                );
            }
        }
        for c in 0..2 {
            let (mut ap, mut am) = (a, a);
            ap[c] += h;
            am[c] -= h;
            let (fp, fm) = (m.step(&s, &ap), m.step(&s, &am));
            for r in 0..4 {
                let fd = (fp[r] - fm[r]) / (2.0 * h);
                assert!(
                    (fd - j.da[r][c]).abs() < 1e-6,
                    "da[{r}][{c}] {fd} vs {}",
                    j.da[r][c]
                );
            }
        }
        let mut pj = [[0.0; 4]; 4];
        m.param_jacobian(&s, &a, &mut pj);
        let p0 = m.params();
        for p in 0..4 {
            let (mut mp, mut mm) = (*m, *m);
            let mut pp = p0.clone();
            pp[p] += h;
            mp.set_params(&pp).unwrap();
            pp[p] -= 2.0 * h;
            mm.set_params(&pp).unwrap();
            let (fp, fm) = (mp.step(&s, &a), mm.step(&s, &a));
            for r in 0..4 {
                let fd = (fp[r] - fm[r]) / (2.0 * h);
                assert!(
                    (fd - pj[p][r]).abs() < 1e-6,
                    "dθ[{p}][{r}] {fd} vs {}",
                    pj[p][r]
                );
            }
        }
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let m = KinematicBicycle::default();
        fd_check(&m, [1.0, -2.0, 0.3, 6.0], [0.4, -0.7]);
        fd_check(&m, [0.0, 0.0, -2.0, 12.0], [-0.2, 0.9]);
        let m2 = KinematicBicycle {
            l_r: 1.1,
            wheelbase: 2.5,
            accel_gain: 3.0,
            steer_gain: 0.9,
            dt: 0.1,
        };
        fd_check(&m2, [3.0, 1.0, 1.0, 2.0], [1.0, 0.3]);
    }

    #[test]
    fn straight_line_and_braking_to_rest() {
        let m = KinematicBicycle::default();
        let s = m.step(&[0.0, 0.0, 0.0, 10.0], &[1.0, 0.0]);
        assert!((s[0] - 0.5).abs() < 1e-12 && s[1] == 0.0 && s[2] == 0.0);
        assert!((s[3] - 10.25).abs() < 1e-12);
        // Speed never goes negative, and the gate kills the speed gradient once clamped.
        let (s, j) = m.step_with_jacobian(&[0.0, 0.0, 0.0, 0.1], &[-1.0, 0.0]);
        assert_eq!(s[3], 0.0);
        assert_eq!(j.ds[3][3], 0.0);
        // At rest with zero acceleration the throttle still has a gradient (subgradient 1 at the kink).
        let (_, j) = m.step_with_jacobian(&[0.0, 0.0, 0.0, 0.0], &[0.0, 0.0]);
        assert!((j.da[3][0] - 0.25).abs() < 1e-12);
    }

    #[test]
    fn positive_steer_turns_left() {
        let m = KinematicBicycle::default();
        let s = m.step(&[0.0, 0.0, 0.0, 5.0], &[0.0, 0.5]);
        let s = m.step(&s, &[0.0, 0.5]);
        assert!(s[1] > 0.0 && s[2] > 0.0);
    }

    #[test]
    fn set_params_validates() {
        let mut m = KinematicBicycle::default();
        assert!(matches!(
            m.set_params(&[1.0]),
            Err(EgoModelError::ParamCount { .. })
        ));
        assert!(matches!(
            m.set_params(&[1.0, -1.0, 5.0, 0.6]),
            Err(EgoModelError::InvalidParam {
                name: "wheelbase",
                ..
            })
        ));
        assert_eq!(m, KinematicBicycle::default());
        m.set_params(&[1.0, 2.5, 4.0, 0.5]).unwrap();
        assert_eq!(m.params(), vec![1.0, 2.5, 4.0, 0.5]);
    }
}

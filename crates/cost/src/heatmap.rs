//! The ego heatmap of SPEC §4 (thesis eq. 5.1–5.5, the thesis code's form) and the fused kernel that
//! dots it with a weighted map and returns the gradient w.r.t. the predicted pose.
//!
//! For a pixel at offset `(a_long, a_lat)` in the frame of the predicted pose `(x, y, yaw, v)`:
//! `d_lat = k_lat·w + b_lat + k_lat_v·v + b_lat_v`, `d_long = k_long·l + b_long + k_long_v·v + b_long_v`,
//! `L = relu((d_lat − |a_lat|)/(d_lat − w/2))`, `G = clamp((d_long − |a_long|)/(d_long − l/2), 0, 1)`,
//! `H = (L·G)^α`.
//!
//! Subgradients (used consistently by the fast kernel, the `f64` path and the breakdown):
//! `d|a|/da = sign(a)` with `sign(0) = 0`; `relu'` and `clamp'` are 0 at and beyond their kinks
//! (`L ≤ 0`, `G ≤ 0`, `G ≥ 1`) and 1 strictly inside. Where `L·G = 0`, `H = 0` and its gradient is taken
//! as 0 (exact for `α > 1`, where `H` is C¹ there). Pixels outside the support `|a_lat| < d_lat`,
//! `|a_long| < d_long` therefore contribute nothing, and the kernel visits only the support's rows and,
//! per row, the exact column interval inside it.

use crate::kernel::Kernel;
use serde::{Deserialize, Serialize};
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

mod portable;
pub(crate) use portable::{combine as combine_portable, overlaps as overlaps_portable};
#[cfg(target_arch = "x86_64")]
pub(crate) mod simd;

/// A scaled offset (the fast builds step the offsets scaled by the heatmap's slopes) below this,
/// 2⁻¹⁸ or a few micrometres, counts as 0 in the subgradient's `sign(0) = 0`: stepped to a pixel
/// centre on the pose's axis, a scaled offset comes out a few `f32` ulps off 0 where `f64`'s is
/// exactly 0.
pub(crate) const ZERO_OFFSET: f32 = 1.0 / 262_144.0;

/// The seven lane sums of the kernel's `Sums` in registers of vector type `V` (`cost`
/// carries the factor `α`): shared by the vector builds (AVX-512, AVX2, portable), which differ only
/// in `V`.
#[derive(Clone, Copy)]
pub(crate) struct Acc<V> {
    cost: V,
    ql_sl: V,
    ql_dm: V,
    qg_sg: V,
    qg_dm: V,
    qg_sg_at: V,
    ql_sl_al: V,
}

impl<V: Copy> Acc<V> {
    /// Every sum set to `v` (the build's zero vector).
    #[inline(always)]
    pub(crate) fn filled(v: V) -> Self {
        Self {
            cost: v,
            ql_sl: v,
            ql_dm: v,
            qg_sg: v,
            qg_dm: v,
            qg_sg_at: v,
            ql_sl_al: v,
        }
    }

    /// The sums in `Sums`' order: `cost`, then the six gradient sums; with `GRAD` false only
    /// the first is wanted.
    #[inline(always)]
    pub(crate) fn lanes(&self) -> [V; 7] {
        [
            self.cost,
            self.ql_sl,
            self.ql_dm,
            self.qg_sg,
            self.qg_dm,
            self.qg_sg_at,
            self.ql_sl_al,
        ]
    }

    /// How many of [`Acc::lanes`] a kernel with or without the gradient uses.
    pub(crate) const fn used<const GRAD: bool>() -> usize {
        if GRAD { 7 } else { 1 }
    }
}

/// A pose's support in the scaled offsets the vector builds step, broadcast to vectors `V`: the
/// offsets are scaled by the heatmap's slopes (`t = a_lat/(d_lat − w/2)`, `l = a_long/(d_long −
/// l/2)`), so that `L = relu(c_lat − |t|)` and `G = min(c_long − |l|, 1)` are one subtraction
/// each, and the kernels scale the sums weighed by an offset back. Scaled, an offset on the
/// support's edge (`|a_lat| = d_lat` to `f64` rounding) rounds to the same `f32` as `c_lat`
/// (each one `f64` product rounded once), so `L` is 0 there as in `f64`. (Unscaled,
/// `|a_lat|·inv_lat` rounded both factors first and left `L` a rounding-sized value of either
/// sign; a positive one counted the edge's pixels in, with `α·L^(α−1)`, not small at `α = 1.1`,
/// in their gradient terms.)
#[derive(Clone, Copy)]
pub(crate) struct ScaledSupport<V> {
    /// `d_lat/(d_lat − w/2)`.
    pub(crate) c_lat: V,
    /// `d_long/(d_long − l/2)`.
    pub(crate) c_long: V,
    /// The half-extents `w/2`, `l/2` in the scaled offsets' units.
    pub(crate) half_w: V,
    pub(crate) half_l: V,
    /// The change of the scaled offsets `l`, `t` per column.
    pub(crate) k_long: V,
    pub(crate) k_lat: V,
}

impl<V> ScaledSupport<V> {
    /// The support of the pose `setup` on a raster of `res` m/px, each value broadcast by `set`.
    #[inline(always)]
    pub(crate) fn new(
        hp: &HeatmapParams,
        setup: &PoseSetup,
        res: f64,
        set: impl Fn(f64) -> V,
    ) -> Self {
        Self {
            c_lat: set(setup.d_lat * setup.inv_lat),
            c_long: set(setup.d_long * setup.inv_long),
            half_w: set(hp.width / 2.0 * setup.inv_lat),
            half_l: set(hp.length / 2.0 * setup.inv_long),
            k_long: set(setup.sin * res * setup.inv_long),
            k_lat: set(setup.cos * res * setup.inv_lat),
        }
    }
}

/// The half-width of the interval `ε` lies in for the 8-part power tables of the AVX2 and portable
/// builds (`|ε| ≤ 1/17`, with margin), for [`economised_cubic`].
pub(crate) const ECON_H: f64 = 1.0 / 16.0;

/// Coefficients `c0 … c3` of `(1 + ε)^β ≈ c0 + c1·ε + c2·ε² + c3·ε³` on `|ε| ≤ ECON_H`: the
/// Taylor series to `ε⁴` (`C(β, n)`), its last term economised (Chebyshev: `ε⁴ ≈ H²·ε² − H⁴/8`
/// there), which cuts that term's error eightfold.
pub(crate) fn economised_cubic(beta: f64) -> [f64; 4] {
    let binomial = |n: i32| {
        (0..n)
            .map(|i| (beta - i as f64) / (i + 1) as f64)
            .product::<f64>()
    };
    [
        1.0 - binomial(4) * ECON_H.powi(4) / 8.0,
        binomial(1),
        binomial(2) + binomial(4) * ECON_H * ECON_H,
        binomial(3),
    ]
}

/// Parameters of the heatmap (SPEC §4; defaults are the thesis code's).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HeatmapParams {
    /// Lateral margin scale on the ego width.
    pub k_lat: f64,
    /// Lateral margin offset (m).
    pub b_lat: f64,
    /// Lateral margin growth with speed (s).
    pub k_lat_v: f64,
    /// Lateral speed-margin offset (m).
    pub b_lat_v: f64,
    /// Longitudinal margin scale on the ego length.
    pub k_long: f64,
    /// Longitudinal margin offset (m).
    pub b_long: f64,
    /// Longitudinal margin growth with speed (s): the look-ahead.
    pub k_long_v: f64,
    /// Longitudinal speed-margin offset (m).
    pub b_long_v: f64,
    /// Sharpness exponent α.
    pub alpha: f64,
    /// Ego length `l` (m).
    pub length: f64,
    /// Ego width `w` (m).
    pub width: f64,
}

impl Default for HeatmapParams {
    fn default() -> Self {
        Self {
            k_lat: 0.5,
            b_lat: 1.0,
            k_lat_v: 0.01,
            b_lat_v: 0.0,
            k_long: 1.0,
            b_long: 0.125,
            k_long_v: 2.0,
            b_long_v: 0.125,
            alpha: 1.1,
            length: 4.9,
            width: 2.1,
        }
    }
}

/// Errors of heatmap parameters.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum HeatmapError {
    /// A parameter is not finite.
    #[error("heatmap parameter `{0}` must be finite")]
    NotFinite(&'static str),
    /// `α` must be positive.
    #[error("heatmap alpha must be positive, got {0}")]
    Alpha(f64),
    /// The margins must exceed the half-extents, or the heatmap's normalisation divides by ≤ 0.
    #[error(
        "heatmap margin {name} = {margin} m at v = {v} m/s must exceed the half-extent {half} m"
    )]
    Margin {
        /// `d_lat` or `d_long`.
        name: &'static str,
        /// The margin's value.
        margin: f64,
        /// Half the ego width or length.
        half: f64,
        /// Speed at which it failed.
        v: f64,
    },
}

impl HeatmapParams {
    /// Checks finiteness, `α > 0` and `d_lat > w/2`, `d_long > l/2` at rest (the margins only grow with
    /// speed when `k_*_v ≥ 0`, which is also required).
    pub fn validate(&self) -> Result<(), HeatmapError> {
        let fields = [
            ("k_lat", self.k_lat),
            ("b_lat", self.b_lat),
            ("k_lat_v", self.k_lat_v),
            ("b_lat_v", self.b_lat_v),
            ("k_long", self.k_long),
            ("b_long", self.b_long),
            ("k_long_v", self.k_long_v),
            ("b_long_v", self.b_long_v),
            ("alpha", self.alpha),
            ("length", self.length),
            ("width", self.width),
        ];
        for (name, v) in fields {
            if !v.is_finite() {
                return Err(HeatmapError::NotFinite(name));
            }
        }
        if self.alpha <= 0.0 {
            return Err(HeatmapError::Alpha(self.alpha));
        }
        let (dl, dg) = self.margins(0.0);
        if dl <= self.width / 2.0 || self.k_lat_v < 0.0 {
            return Err(HeatmapError::Margin {
                name: "d_lat",
                margin: dl,
                half: self.width / 2.0,
                v: 0.0,
            });
        }
        if dg <= self.length / 2.0 || self.k_long_v < 0.0 {
            return Err(HeatmapError::Margin {
                name: "d_long",
                margin: dg,
                half: self.length / 2.0,
                v: 0.0,
            });
        }
        Ok(())
    }

    /// `(d_lat, d_long)` at speed `v`.
    pub fn margins(&self, v: f64) -> (f64, f64) {
        (
            self.k_lat * self.width + self.b_lat + self.k_lat_v * v + self.b_lat_v,
            self.k_long * self.length + self.b_long + self.k_long_v * v + self.b_long_v,
        )
    }

    /// The heatmap value at offset `(a_long, a_lat)` from a pose moving at `v` (exact, `f64`).
    pub fn value(&self, a_long: f64, a_lat: f64, v: f64) -> f64 {
        let (dl, dg) = self.margins(v);
        let l = ((dl - a_lat.abs()) / (dl - self.width / 2.0)).max(0.0);
        let g = ((dg - a_long.abs()) / (dg - self.length / 2.0)).clamp(0.0, 1.0);
        let p = l * g;
        if p > 0.0 { p.powf(self.alpha) } else { 0.0 }
    }
}

/// Floating-point type of the fused kernel: `f32` (fast path, vectorised, with an exact-to-~3e-7
/// `powf`) or `f64` (checking path with `std`'s `powf`). Sums leave the kernel as `f64` per row.
pub trait Real:
    Copy
    + Default
    + PartialOrd
    + Send
    + Sync
    + std::fmt::Debug
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// Smallest `L·G` treated as inside the support (avoids denormals in the fast `ln`).
    const TINY: Self;
    /// Conversion from `f64` (rounding).
    fn from_f64(x: f64) -> Self;
    /// Conversion to `f64` (exact).
    fn to_f64(self) -> f64;
    /// `|self|`.
    fn abs(self) -> Self;
    /// `self^alpha` for `self ≥ TINY`.
    fn pow_pos(self, alpha: Self) -> Self;
    /// `(self^alpha, self^(alpha−1))` for `self ≥ TINY`: the heatmap value and, times `alpha`, its
    /// derivative. The default divides; the `f32` kernel overrides it with one `exp` and no division.
    #[inline(always)]
    fn pow_and_ratio(self, alpha: Self) -> (Self, Self) {
        let h = self.pow_pos(alpha);
        (h, h / self)
    }
    /// `Some` when `Self` is `f32` (the slice itself): lets the kernel hand `f32` maps to its
    /// hand-vectorised build without a cast.
    #[inline(always)]
    fn as_f32_slice(s: &[Self]) -> Option<&[f32]> {
        let _ = s;
        None
    }
    /// [`Real::as_f32_slice`] for a buffer to fill.
    #[inline(always)]
    fn as_f32_mut(s: &mut [Self]) -> Option<&mut [f32]> {
        let _ = s;
        None
    }
    /// [`Real::as_f32_slice`] for a growable buffer.
    #[inline(always)]
    fn as_f32_vec(v: &mut Vec<Self>) -> Option<&mut Vec<f32>> {
        let _ = v;
        None
    }
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const TINY: Self = 0.0;
    #[inline(always)]
    fn from_f64(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn pow_pos(self, alpha: Self) -> Self {
        self.powf(alpha)
    }
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const TINY: Self = 1e-30;
    #[inline(always)]
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f32::abs(self)
    }
    #[inline(always)]
    fn pow_pos(self, alpha: Self) -> Self {
        fast_exp_f32(alpha * fast_ln_f32(self))
    }
    #[inline(always)]
    fn pow_and_ratio(self, alpha: Self) -> (Self, Self) {
        // self^(α−1) from one exp; self^α = self·self^(α−1) (one rounding more, no division).
        // The kernel's shorter polynomials: its sums need ~1e-6, not the last ulp.
        let r = kernel_exp_f32((alpha - 1.0) * kernel_ln_f32(self));
        (self * r, r)
    }
    #[inline(always)]
    fn as_f32_slice(s: &[Self]) -> Option<&[f32]> {
        Some(s)
    }
    #[inline(always)]
    fn as_f32_mut(s: &mut [Self]) -> Option<&mut [f32]> {
        Some(s)
    }
    #[inline(always)]
    fn as_f32_vec(v: &mut Vec<Self>) -> Option<&mut Vec<f32>> {
        Some(v)
    }
}

/// Branch-free natural log for normal positive `f32` (written by hand so the kernel's loop
/// vectorises; `std`'s `ln` is a scalar libm call). `x = m·2^e` with `m ∈ (√½, √2]`, then
/// `ln m = ln(1 + u)`, `u = m − 1`, by the Cephes `logf` minimax polynomial `u − u²/2 + u³·P(u)`
/// (no division). Relative error a few f32 ulps.
#[inline(always)]
pub fn fast_ln_f32(x: f32) -> f32 {
    const SQRT2: f32 = std::f32::consts::SQRT_2;
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xff) as i32 - 127;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    let big = m > SQRT2;
    let m = if big { m * 0.5 } else { m };
    let e = (e + big as i32) as f32;
    let u = m - 1.0;
    let u2 = u * u;
    let p = 7.037_683_6e-2;
    let p = p * u - 1.151_461e-1;
    let p = p * u + 1.167_699_9e-1;
    let p = p * u - 1.242_014_1e-1;
    let p = p * u + 1.424_932_3e-1;
    let p = p * u - 1.666_805_8e-1;
    let p = p * u + 2.000_071_5e-1;
    let p = p * u - 2.499_999_4e-1;
    let p = p * u + 3.333_333e-1;
    // Two-part ln 2 (as in `fast_exp_f32`) keeps `e·ln 2` exact to f32 rounding.
    let y = u * u2 * p + e * -2.121_944_4e-4 - 0.5 * u2;
    u + y + e * 0.693_359_4
}

/// Branch-free `exp` for `f32` arguments in `[-87, 88]` (the kernel's range): `exp(y) = 2^n·exp(r)`,
/// `n = round(y/ln 2)` by the 1.5·2²³ rounding trick, `r = y − n·ln 2` with a two-part `ln 2`
/// (Cody–Waite), `exp(r)` by the Cephes `expf` minimax polynomial of degree 7 on `|r| ≤ 0.347`.
#[inline(always)]
pub fn fast_exp_f32(y: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5·2^23
    const LN2_HI: f32 = 0.693_359_4; // exactly representable with few bits
    const LN2_LO: f32 = -2.121_944_4e-4; // ln 2 − LN2_HI
    let y = y.clamp(-87.0, 88.0);
    let t = y * std::f32::consts::LOG2_E + MAGIC;
    let n = t - MAGIC;
    let ni = (t.to_bits() as i32) - (MAGIC.to_bits() as i32);
    let r = (y - n * LN2_HI) - n * LN2_LO;
    // Cephes `expf` minimax polynomial: exp(r) ≈ 1 + r + r²·P(r).
    let q = 1.987_569_1e-4;
    let q = q * r + 1.398_199_9e-3;
    let q = q * r + 8.333_452e-3;
    let q = q * r + 4.166_579_6e-2;
    let q = q * r + 1.666_666_5e-1;
    let q = q * r + 5e-1;
    let p = q * (r * r) + r + 1.0;
    let scale = f32::from_bits(((ni + 127) as u32) << 23);
    p * scale
}

/// `ln x` for normal positive `f32` with the shorter polynomial the generic body's power uses
/// ([`fast_ln_f32`]'s reduction, then `u − u²/2 + u³·P(u)` with `P` a least-squares fit of
/// degree 4): absolute error < 1e-6, in about two thirds of the operations.
#[inline(always)]
fn kernel_ln_f32(x: f32) -> f32 {
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xff) as i32 - 127;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    let big = m > std::f32::consts::SQRT_2;
    let m = if big { m * 0.5 } else { m };
    let e = (e + big as i32) as f32;
    let u = m - 1.0;
    let u2 = u * u;
    let p = 0.111_671_05 * u - 0.182_494_45;
    let p = p * u + 0.205_381_26;
    let p = p * u - 0.249_557_8;
    let p = p * u + 0.333_162_2;
    let y = u * u2 * p + e * -2.121_944_4e-4 - 0.5 * u2;
    u + y + e * 0.693_359_4
}

/// `exp y` for `f32` in `[-87, 88]` (clamped) with the shorter polynomial the generic body's
/// power uses ([`fast_exp_f32`]'s reduction, then a least-squares fit of degree 5): relative
/// error < 5e-7.
#[inline(always)]
fn kernel_exp_f32(y: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5·2^23
    let y = y.clamp(-87.0, 88.0);
    let t = y * std::f32::consts::LOG2_E + MAGIC;
    let n = t - MAGIC;
    let ni = (t.to_bits() as i32) - (MAGIC.to_bits() as i32);
    let r = (y - n * 0.693_359_4) - n * -2.121_944_4e-4;
    let q = 8.366_396e-3 * r + 4.187_948_3e-2;
    let q = q * r + 0.166_665_4;
    let q = q * r + 0.499_992_9;
    let p = q * (r * r) + r + 1.0;
    p * f32::from_bits(((ni + 127) as u32) << 23)
}

/// The heatmap dot a weighted map, and its gradient w.r.t. the pose, for one predicted step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepTerm {
    /// `Σ_px H·M_w`.
    pub value: f64,
    /// `∂/∂(x, y, yaw, v)` of `value`.
    pub grad: [f64; 4],
}

/// Per-pose quantities of the kernel, in the kernel's precision.
#[derive(Clone, Copy)]
pub(crate) struct PoseSetup {
    pub d_lat: f64,
    pub d_long: f64,
    pub inv_lat: f64,
    pub inv_long: f64,
    pub cos: f64,
    pub sin: f64,
}

impl PoseSetup {
    pub(crate) fn new(p: &HeatmapParams, yaw: f64, v: f64) -> Self {
        let (sin, cos) = yaw.sin_cos();
        Self::from_sin_cos(p, sin, cos, v)
    }

    /// The setup of a pose whose yaw's sine and cosine are already known.
    pub(crate) fn from_sin_cos(p: &HeatmapParams, sin: f64, cos: f64, v: f64) -> Self {
        let (d_lat, d_long) = p.margins(v);
        Self {
            d_lat,
            d_long,
            inv_lat: 1.0 / (d_lat - p.width / 2.0),
            inv_long: 1.0 / (d_long - p.length / 2.0),
            cos,
            sin,
        }
    }
}

/// One row of a pose's support: row `i`, columns `j0..j1` (exclusive), and the offsets
/// `(a_long, a_lat)` of its first pixel `(i, j0)` in the pose frame; along the row, pixel `j0 + d`
/// has `a_long − d·sin(yaw)·res`, `a_lat − d·cos(yaw)·res`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RowSpan {
    pub i: usize,
    pub j0: usize,
    pub j1: usize,
    pub a_long: f64,
    pub a_lat: f64,
}

/// The rows of an `H × W` raster at `res` m/px that a pose's support can touch, each with a column
/// interval that holds every support pixel of the row: the exact crossings of the support's edges,
/// rounded outwards (up to about one pixel outside each end, where the heatmap is exactly 0
/// anyway). (An iterator rather than a callback so the kernel's body stays in the caller and is
/// compiled with its target features.)
///
/// Per row it is a handful of fused multiply-adds and plain `max`/`min`s: the kernels call it for
/// every row of every pose, and with short rows (a pose at an angle to the layout's rows) its
/// set-up is a large share of a row's time.
pub(crate) struct SupportRows {
    i: usize,
    i_end: usize,
    /// `i` as `f64`.
    fi: f64,
    /// The last column, `W − 1`.
    last: f64,
    /// `dx = c0 − i·res`: the row's forward offset from the pose.
    c0: f64,
    res: f64,
    cos: f64,
    sin: f64,
    /// `sin·left0` and `cos·left0`, `left0` the left offset of column 0 from the pose.
    sin_left: f64,
    cos_left: f64,
    long: Edge,
    lat: Edge,
    /// `sin·res`, `cos·res`: the change of `a_long`, `a_lat` per column.
    k_long: f64,
    k_lat: f64,
}

/// One of the support's two constraints `|f0 − j·k| < d` along a row (`f0` the offset of column
/// 0): the crossings `(f0 ∓ d)/k` in column units, as `f0·inv_k − d·inv_k`, ordered by the sign of
/// `k`; or, where `k ≈ 0`, a test on `f0` alone.
#[derive(Clone, Copy)]
struct Edge {
    /// `1/k`, or 0 where `|k| < 1e-12` (the offset does not vary along the row).
    inv_k: f64,
    /// `d·|1/k|`.
    half: f64,
    d: f64,
}

impl Edge {
    fn new(k: f64, d: f64) -> Self {
        let inv_k = inv_or_zero(k);
        Self {
            inv_k,
            half: d * inv_k.abs(),
            d,
        }
    }

    /// `(lo, hi)` in column units with every column of the row inside the constraint in
    /// `[lo, hi]`, or `None` when no column is.
    #[inline(always)]
    fn bounds(&self, f0: f64) -> Option<(f64, f64)> {
        if self.inv_k == 0.0 {
            return (f0.abs() < self.d).then_some((f64::NEG_INFINITY, f64::INFINITY));
        }
        let mid = f0 * self.inv_k;
        Some((mid - self.half, mid + self.half))
    }
}

/// `a > b ? a : b` without `f64::max`'s NaN handling (the operands are finite).
#[inline(always)]
fn max2(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

/// `a < b ? a : b` without `f64::min`'s NaN handling.
#[inline(always)]
fn min2(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

impl SupportRows {
    #[inline(always)]
    pub(crate) fn new(
        height: usize,
        width: usize,
        res: f64,
        pose: &[f64; 4],
        s: &PoseSetup,
    ) -> Self {
        let [x, y, ..] = *pose;
        // Half-extent of the rotated support rectangle along the image's forward axis.
        let ext_f = s.d_long * s.cos.abs() + s.d_lat * s.sin.abs();
        let h = height as f64;
        // fwd_i = (H − 0.5 − i)·res ∈ [x − ext_f, x + ext_f]
        let i_min = (h - 0.5 - (x + ext_f) / res).floor().max(0.0);
        let i_max = (h - 0.5 - (x - ext_f) / res).ceil().min(h - 1.0);
        let (i, i_end) = if i_min <= i_max && width > 0 {
            (i_min as usize, i_max as usize + 1)
        } else {
            (0, 0)
        };
        let left0 = (width as f64 / 2.0 - 0.5) * res - y;
        Self {
            i,
            i_end,
            fi: i as f64,
            last: width as f64 - 1.0,
            c0: (h - 0.5) * res - x,
            res,
            cos: s.cos,
            sin: s.sin,
            sin_left: s.sin * left0,
            cos_left: s.cos * left0,
            long: Edge::new(s.sin * res, s.d_long),
            lat: Edge::new(s.cos * res, s.d_lat),
            k_long: s.sin * res,
            k_lat: s.cos * res,
        }
    }
}

/// `1/k`, or 0 for `|k| < 1e-12` (a span constraint that does not vary along the row).
#[inline(always)]
fn inv_or_zero(k: f64) -> f64 {
    if k.abs() < 1e-12 { 0.0 } else { 1.0 / k }
}

impl Iterator for SupportRows {
    type Item = RowSpan;

    #[inline(always)]
    fn next(&mut self) -> Option<RowSpan> {
        while self.i < self.i_end {
            let i = self.i;
            let dx = self.c0 - self.fi * self.res;
            self.i += 1;
            self.fi += 1.0;
            let a_long0 = self.cos * dx + self.sin_left;
            let a_lat0 = -self.sin * dx + self.cos_left;
            let (Some((l0, l1)), Some((t0, t1))) =
                (self.long.bounds(a_long0), self.lat.bounds(a_lat0))
            else {
                continue;
            };
            // A support column j has lo < j < hi for both edges and 0 ≤ j ≤ W − 1.
            let lo = max2(max2(l0, t0), 0.0);
            let hi = min2(min2(l1, t1), self.last);
            if lo <= hi {
                // Outwards: truncation is the floor for lo ≥ 0; hi's ceiling is at most one
                // past its truncation, and the next column is clamped to the row.
                let j0 = lo as usize;
                let j_hi = min2(hi + 1.0, self.last) as usize;
                let d = j0 as f64;
                return Some(RowSpan {
                    i,
                    j0,
                    j1: j_hi + 1,
                    a_long: a_long0 - d * self.k_long,
                    a_lat: a_lat0 - d * self.k_lat,
                });
            }
        }
        None
    }
}

/// Lanes of the generic body's partial sums: the per-pixel terms are added `BLOCK` pixels at a
/// time into one lane each, and flushed to `f64` every `FLUSH_ROWS` rows.
const BLOCK: usize = 16;

/// Pixels of a row the generic body computes per pass (a multiple of [`BLOCK`]).
const PIECE: usize = 64;

/// The seven per-pixel terms of up to [`PIECE`] pixels, in the order of [`Block`]'s sums.
type Terms<R> = [[R; PIECE]; 7];

/// Per-lane partial sums of the kernel (structure of arrays, one lane per block position), flushed
/// to `f64` every few rows.
struct Block<R> {
    cost: [R; BLOCK],
    ql_sl: [R; BLOCK],
    ql_dm: [R; BLOCK],
    qg_sg: [R; BLOCK],
    qg_dm: [R; BLOCK],
    qg_sg_at: [R; BLOCK],
    ql_sl_al: [R; BLOCK],
}

impl<R: Real> Block<R> {
    fn new() -> Self {
        let z = [R::ZERO; BLOCK];
        Self {
            cost: z,
            ql_sl: z,
            ql_dm: z,
            qg_sg: z,
            qg_dm: z,
            qg_sg_at: z,
            ql_sl_al: z,
        }
    }
}

/// `sign(a)` with `sign(0) = 0`, as selects.
#[inline(always)]
fn sign<R: Real>(a: R) -> R {
    let p = if a > R::ZERO { R::ONE } else { R::ZERO };
    let n = if a < R::ZERO { R::ONE } else { R::ZERO };
    p - n
}

/// Constants of one pose in precision `R`.
#[derive(Clone, Copy)]
struct K<R> {
    d_lat: R,
    d_long: R,
    inv_lat: R,
    inv_long: R,
    alpha: R,
    k_long: R,
    k_lat: R,
    half_w: R,
    half_l: R,
}

/// The seven per-pixel terms (cost, then the six gradient sums in [`Block`]'s order) of the
/// first `n` pixels of a piece: pixel `d` has weighted-map value `m[d]` and offsets
/// `al0 − idx[d]·k_long`, `at0 − idx[d]·k_lat`. A map over the pixels, element-wise and
/// branch-free (selects only), so that the compiler vectorises it for whatever the target has
/// (SSE2, NEON, AVX2); the sums are taken afterwards in lanes ([`add_terms`]). (Written as one
/// loop over a fixed-size block, the same code was unrolled and left scalar.)
#[inline(always)]
fn pixel_terms<R: Real, const GRAD: bool>(
    out: &mut Terms<R>,
    m: &[R; PIECE],
    idx: &[R; PIECE],
    n: usize,
    (al0, at0): (R, R),
    k: &K<R>,
) {
    let [
        cost,
        ql_sl_out,
        ql_dm_out,
        qg_sg_out,
        qg_dm_out,
        qg_sg_at_out,
        ql_sl_al_out,
    ] = out;
    for d in 0..n.min(PIECE) {
        let al = al0 - idx[d] * k.k_long;
        let at = at0 - idx[d] * k.k_lat;
        let abs_l = al.abs();
        let abs_t = at.abs();
        let lv = (k.d_lat - abs_t) * k.inv_lat;
        let lv = if lv > R::ZERO { lv } else { R::ZERO };
        let gv = (k.d_long - abs_l) * k.inv_long;
        let g_sat = gv >= R::ONE;
        let gv = if gv > R::ZERO { gv } else { R::ZERO };
        let gv = if g_sat { R::ONE } else { gv };
        let p = lv * gv;
        let valid = p > R::TINY;
        let ps = if valid { p } else { R::ONE };
        let (h, ratio) = ps.pow_and_ratio(k.alpha);
        let h = if valid { h } else { R::ZERO };
        cost[d] = m[d] * h;
        if GRAD {
            let ratio = if valid { ratio } else { R::ZERO };
            let q = k.alpha * ratio * m[d];
            let ql = q * gv;
            let qg = if g_sat { R::ZERO } else { q * lv };
            let ql_sl = ql * sign(at);
            let qg_sg = qg * sign(al);
            ql_sl_out[d] = ql_sl;
            ql_dm_out[d] = ql * (abs_t - k.half_w);
            qg_sg_out[d] = qg_sg;
            qg_dm_out[d] = qg * (abs_l - k.half_l);
            qg_sg_at_out[d] = qg_sg * at;
            ql_sl_al_out[d] = ql_sl * al;
        }
    }
}

/// Adds the first `n` (a multiple of [`BLOCK`]) per-pixel terms of `terms` into the lane sums.
#[inline(always)]
fn add_terms<R: Real, const GRAD: bool>(sums: &mut Block<R>, terms: &Terms<R>, n: usize) {
    let add = |lanes: &mut [R; BLOCK], terms: &[R; PIECE]| {
        for chunk in terms[..n].chunks_exact(BLOCK) {
            for (a, &t) in lanes.iter_mut().zip(chunk) {
                *a += t;
            }
        }
    };
    add(&mut sums.cost, &terms[0]);
    if GRAD {
        add(&mut sums.ql_sl, &terms[1]);
        add(&mut sums.ql_dm, &terms[2]);
        add(&mut sums.qg_sg, &terms[3]);
        add(&mut sums.qg_dm, &terms[4]);
        add(&mut sums.qg_sg_at, &terms[5]);
        add(&mut sums.ql_sl_al, &terms[6]);
    }
}

/// Sum of a lane array in `f64`.
#[inline(always)]
fn block_sum<R: Real>(v: &[R; BLOCK]) -> f64 {
    v.iter().map(|x| x.to_f64()).sum()
}

/// Rows accumulated in the kernel's precision before the lane sums are flushed to `f64` (bounds the
/// `f32` rounding error of long sums).
const FLUSH_ROWS: usize = 8;

/// Sums of the kernel in `f64`.
#[derive(Default, Clone, Copy)]
struct Sums {
    cost: f64,
    ql_sl: f64,
    /// `Σ q_L·(|a_lat| − w/2)`
    ql_dm: f64,
    qg_sg: f64,
    /// `Σ q_G·(|a_long| − l/2)`
    qg_dm: f64,
    qg_sg_at: f64,
    ql_sl_al: f64,
}

impl Sums {
    #[inline(always)]
    fn flush<R: Real, const GRAD: bool>(&mut self, b: &mut Block<R>) {
        self.cost += block_sum(&b.cost);
        if GRAD {
            self.ql_sl += block_sum(&b.ql_sl);
            self.ql_dm += block_sum(&b.ql_dm);
            self.qg_sg += block_sum(&b.qg_sg);
            self.qg_dm += block_sum(&b.qg_dm);
            self.qg_sg_at += block_sum(&b.qg_sg_at);
            self.ql_sl_al += block_sum(&b.ql_sl_al);
        }
        *b = Block::new();
    }
}

/// Geometry of a weighted map.
#[derive(Clone, Copy)]
pub(crate) struct MapGeom {
    pub height: usize,
    pub width: usize,
    pub res: f64,
}

#[inline(always)]
fn kernel_body<R: Real, const GRAD: bool>(
    map: &[R],
    geom: MapGeom,
    hp: &HeatmapParams,
    pose: &[f64; 4],
    setup: &PoseSetup,
) -> StepTerm {
    let setup = *setup;
    let k = K {
        d_lat: R::from_f64(setup.d_lat),
        d_long: R::from_f64(setup.d_long),
        inv_lat: R::from_f64(setup.inv_lat),
        inv_long: R::from_f64(setup.inv_long),
        alpha: R::from_f64(hp.alpha),
        k_long: R::from_f64(setup.sin * geom.res),
        k_lat: R::from_f64(setup.cos * geom.res),
        half_w: R::from_f64(hp.width / 2.0),
        half_l: R::from_f64(hp.length / 2.0),
    };
    let mut sums = Sums::default();
    let w = geom.width;
    let mut blk = Block::<R>::new();
    let mut rows = 0usize;
    let mut idx = [R::ZERO; PIECE];
    for (d, x) in idx.iter_mut().enumerate() {
        *x = R::from_f64(d as f64);
    }
    let mut m = [R::ZERO; PIECE];
    let mut terms: Terms<R> = [[R::ZERO; PIECE]; 7];
    for span in SupportRows::new(geom.height, w, geom.res, pose, &setup) {
        let RowSpan {
            i,
            j0,
            j1,
            a_long,
            a_lat,
        } = span;
        let row = &map[i * w + j0..i * w + j1];
        for (p, piece) in row.chunks(PIECE).enumerate() {
            // Offsets relative to the piece's first pixel, so that R = f32 keeps precision; the
            // last block padded with zero map values, whose terms are exactly 0.
            let start = (p * PIECE) as f64;
            let offsets = (
                R::from_f64(a_long - start * setup.sin * geom.res),
                R::from_f64(a_lat - start * setup.cos * geom.res),
            );
            let n = piece.len().div_ceil(BLOCK) * BLOCK;
            m[..piece.len()].copy_from_slice(piece);
            m[piece.len()..n].fill(R::ZERO);
            pixel_terms::<R, GRAD>(&mut terms, &m, &idx, n, offsets, &k);
            add_terms::<R, GRAD>(&mut blk, &terms, n);
        }
        rows += 1;
        if rows.is_multiple_of(FLUSH_ROWS) {
            sums.flush::<R, GRAD>(&mut blk);
        }
    }
    sums.flush::<R, GRAD>(&mut blk);
    finish::<GRAD>(&sums, &setup, hp)
}

/// The step term from the kernel's `f64` sums: the chain rule through the pose frame and margins.
#[inline(always)]
fn finish<const GRAD: bool>(sums: &Sums, setup: &PoseSetup, hp: &HeatmapParams) -> StepTerm {
    let mut out = StepTerm {
        value: sums.cost,
        grad: [0.0; 4],
    };
    if GRAD {
        let (c, s) = (setup.cos, setup.sin);
        let g_long = -setup.inv_long * sums.qg_sg;
        let g_lat = -setup.inv_lat * sums.ql_sl;
        let g_yaw = -setup.inv_long * sums.qg_sg_at + setup.inv_lat * sums.ql_sl_al;
        let g_dlat = setup.inv_lat * setup.inv_lat * sums.ql_dm;
        let g_dlong = setup.inv_long * setup.inv_long * sums.qg_dm;
        out.grad = [
            -c * g_long + s * g_lat,
            -s * g_long - c * g_lat,
            g_yaw,
            hp.k_lat_v * g_dlat + hp.k_long_v * g_dlong,
        ];
    }
    out
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn kernel_avx2<R: Real, const GRAD: bool>(
    map: &[R],
    geom: MapGeom,
    hp: &HeatmapParams,
    pose: &[f64; 4],
    setup: &PoseSetup,
) -> StepTerm {
    kernel_body::<R, GRAD>(map, geom, hp, pose, setup)
}

/// `Σ_px H·M_w` (and with `GRAD` its pose gradient) for one pose over an `H × W` weighted map, in
/// its row layout whatever the pose's heading (the tests' reference for [`step_term_best`]).
#[cfg(test)]
pub(crate) fn step_term<R: Real, const GRAD: bool>(
    map: &[R],
    geom: MapGeom,
    hp: &HeatmapParams,
    pose: &[f64; 4],
    kernel: Kernel,
) -> StepTerm {
    let setup = PoseSetup::new(hp, pose[2], pose[3]);
    step_term_with::<R, GRAD>(map, geom, hp, pose, &setup, kernel)
}

/// `Σ_px H·M_w` (and with `GRAD` its pose gradient) for one pose over an `H × W` weighted map, with
/// the pose's setup given, by the build `kernel` names (which the CPU must support: the engine
/// checks it once). `f32` maps take the kernel's hand-vectorised or portable build; `f64` maps take
/// the generic body, compiled for AVX2 where that is chosen.
fn step_term_with<R: Real, const GRAD: bool>(
    map: &[R],
    geom: MapGeom,
    hp: &HeatmapParams,
    pose: &[f64; 4],
    setup: &PoseSetup,
    kernel: Kernel,
) -> StepTerm {
    match (kernel, R::as_f32_slice(map)) {
        #[cfg(target_arch = "x86_64")]
        (Kernel::Avx512, Some(map)) => {
            // SAFETY: the kernel was checked to be supported by this CPU.
            let sums = unsafe { simd::avx512::sums::<GRAD>(map, geom, hp, pose, setup) };
            finish::<GRAD>(&sums, setup, hp)
        }
        #[cfg(target_arch = "x86_64")]
        (Kernel::Avx2, Some(map)) => {
            // SAFETY: the kernel was checked to be supported by this CPU.
            let sums = unsafe { simd::avx2::sums::<GRAD>(map, geom, hp, pose, setup) };
            finish::<GRAD>(&sums, setup, hp)
        }
        #[cfg(target_arch = "x86_64")]
        (Kernel::Avx2 | Kernel::Avx512, None) => {
            // SAFETY: both kernels imply AVX2 and FMA, checked to be supported by this CPU.
            unsafe { kernel_avx2::<R, GRAD>(map, geom, hp, pose, setup) }
        }
        (Kernel::Generic, Some(map)) => {
            let sums = portable::sums::<GRAD>(map, geom, hp, pose, setup);
            finish::<GRAD>(&sums, setup, hp)
        }
        _ => kernel_body::<R, GRAD>(map, geom, hp, pose, setup),
    }
}

/// `map` transposed: `out[j·H + i] = map[i·W + j]` for an `H × W` map, in cache-sized tiles, by
/// the build `kernel` names (AVX-512: one 16-row gather per output vector; AVX2: 8 × 8 blocks
/// transposed in registers) for `f32` maps.
pub(crate) fn transpose_into<R: Real>(
    map: &[R],
    height: usize,
    width: usize,
    out: &mut Vec<R>,
    kernel: Kernel,
) {
    const TILE: usize = 16;
    // Every element is written below, so the old contents need not be cleared.
    out.resize(height * width, R::ZERO);
    #[cfg(target_arch = "x86_64")]
    if let (Some(src), Some(dst)) = (R::as_f32_slice(map), R::as_f32_mut(out)) {
        match kernel {
            // SAFETY (both): the kernel was checked to be supported by this CPU.
            Kernel::Avx512 => return unsafe { simd::avx512::transpose(src, height, width, dst) },
            Kernel::Avx2 => return unsafe { simd::avx2::transpose(src, height, width, dst) },
            Kernel::Generic => {}
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = kernel;
    if let (Some(src), Some(dst)) = (R::as_f32_slice(map), R::as_f32_mut(out)) {
        return portable::transpose(src, height, width, dst);
    }
    for i0 in (0..height).step_by(TILE) {
        for j0 in (0..width).step_by(TILE) {
            for i in i0..(i0 + TILE).min(height) {
                for j in j0..(j0 + TILE).min(width) {
                    out[j * height + i] = map[i * width + j];
                }
            }
        }
    }
}

/// The step term (see [`step_term_with`]) over whichever layout of the weighted map gives the
/// pose's support the longer row spans: `map` (`H × W`) when the pose heads across the image
/// (`|sin yaw| ≥ |cos yaw|`), otherwise its transpose `map_t` (`W × H`, from [`transpose_into`]).
///
/// The kernel's cost per row is about that of a vector of pixels, and a pose heading along the
/// image's forward axis has a support ~21 px wide and ~100 rows tall at 0.2 m/px, so walking the
/// transpose halves the kernel's time. In the transposed raster (rows = image columns) a pose
/// `(x, y, yaw)` sits at `(y + W·res/2, x − H·res/2, π/2 − yaw)`: a reflection plus a shift, under
/// which every pixel keeps its `a_long` and negates its `a_lat`. The heatmap is even in `a_lat`,
/// so the term's value is the same, and its gradient comes back by the chain rule of that map.
pub(crate) fn step_term_best<R: Real, const GRAD: bool>(
    map: &[R],
    map_t: &[R],
    geom: MapGeom,
    hp: &HeatmapParams,
    pose: &[f64; 4],
    kernel: Kernel,
) -> StepTerm {
    let (sin, cos) = pose[2].sin_cos();
    if sin.abs() >= cos.abs() {
        let setup = PoseSetup::from_sin_cos(hp, sin, cos, pose[3]);
        return step_term_with::<R, GRAD>(map, geom, hp, pose, &setup, kernel);
    }
    let geom_t = MapGeom {
        height: geom.width,
        width: geom.height,
        res: geom.res,
    };
    let pose_t = [
        pose[1] + geom.width as f64 * geom.res / 2.0,
        pose[0] - geom.height as f64 * geom.res / 2.0,
        std::f64::consts::FRAC_PI_2 - pose[2],
        pose[3],
    ];
    // sin(π/2 − yaw) = cos yaw and cos(π/2 − yaw) = sin yaw.
    let setup_t = PoseSetup::from_sin_cos(hp, cos, sin, pose[3]);
    let term = step_term_with::<R, GRAD>(map_t, geom_t, hp, &pose_t, &setup_t, kernel);
    let g = term.grad;
    StepTerm {
        value: term.value,
        grad: [g[1], g[0], -g[2], g[3]],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A non-square 64 × 48 map at 0.25 m/px with values in [-0.3, 0.71], in both precisions.
    fn ramp_map() -> (MapGeom, Vec<f64>, Vec<f32>) {
        let geom = MapGeom {
            height: 64,
            width: 48,
            res: 0.25,
        };
        let map64: Vec<f64> = (0..geom.height * geom.width)
            .map(|k| ((k * 37 % 101) as f64 - 30.0) * 0.01)
            .collect();
        let map32 = map64.iter().map(|&x| x as f32).collect();
        (geom, map64, map32)
    }

    #[test]
    fn fast_ln_exp_are_accurate() {
        let mut worst_ln = 0.0f64;
        let mut worst_pow = 0.0f64;
        let mut worst_pow_small = 0.0f64;
        let mut worst_pow_big = 0.0f64;
        let mut x = 1e-12f64;
        while x < 3.0 {
            let xf = x as f32;
            let ln = fast_ln_f32(xf) as f64;
            let exact = (xf as f64).ln();
            worst_ln = worst_ln.max((ln - exact).abs() / exact.abs().max(1.0));
            let p = xf.pow_pos(1.1) as f64;
            let pe = (xf as f64).powf(1.1);
            if x >= 1e-2 {
                worst_pow_big = worst_pow_big.max((p - pe).abs() / pe);
            }
            if x >= 1e-4 {
                worst_pow = worst_pow.max((p - pe).abs() / pe);
            } else {
                worst_pow_small = worst_pow_small.max((p - pe).abs() / pe);
            }
            x *= 1.0007;
        }
        assert!(worst_ln < 3e-7, "ln worst {worst_ln}");
        // f32 rounding of `α·ln x` limits the relative error to ~|ln x|·6e-8.
        assert!(
            worst_pow_big < 8e-7,
            "pow worst above 1e-2: {worst_pow_big}"
        );
        assert!(worst_pow < 1.5e-6, "pow worst above 1e-4: {worst_pow}");
        assert!(
            worst_pow_small < 5e-6,
            "pow worst below 1e-4: {worst_pow_small}"
        );
        for y in [-80.0f32, -10.0, -0.3, 0.0, 0.2, 1.0, 5.0] {
            let rel = (fast_exp_f32(y) as f64 - (y as f64).exp()).abs() / (y as f64).exp();
            assert!(rel < 5e-7, "exp({y}) rel {rel}");
        }
    }

    /// Every build of the kernel this CPU runs (generic `f32`, AVX2, AVX-512) agrees with the `f64`
    /// kernel on a ramp-valued map, over poses at several yaws, speeds and image edges.
    #[test]
    fn kernel_builds_agree() {
        let (geom, map64, map32) = ramp_map();
        let hp = HeatmapParams::default();
        let close = |a: &StepTerm, b: &StepTerm, what: &str| {
            let tol = |x: f64| 2e-5 * (1.0 + x.abs());
            assert!(
                (a.value - b.value).abs() <= tol(b.value),
                "{what}: {a:?} vs {b:?}"
            );
            for (x, y) in a.grad.iter().zip(&b.grad) {
                assert!((x - y).abs() <= tol(*y) * 10.0, "{what}: {a:?} vs {b:?}");
            }
        };
        for pose in [
            [5.0, 0.0, 0.0, 2.0],
            [8.0, 1.3, 0.4, 0.0],
            [3.0, -5.5, -1.2, 4.0],
            [14.0, 2.0, 2.9, 1.0],
            [10.0, 0.7, std::f64::consts::FRAC_PI_2, 3.0],
            // On a row and a column of pixel centres: a_long = 0 and a_lat = 0 exactly there,
            // where the subgradient takes sign(0) = 0.
            [5.875, 0.125, 0.0, 2.0],
        ] {
            let setup = PoseSetup::new(&hp, pose[2], pose[3]);
            let exact = kernel_body::<f64, true>(&map64, geom, &hp, &pose, &setup);
            assert!(exact.value.abs() > 1e-3, "pose {pose:?} misses the map");
            close(
                &kernel_body::<f32, true>(&map32, geom, &hp, &pose, &setup),
                &exact,
                "generic body",
            );
            for kernel in Kernel::supported() {
                let what = kernel.name();
                close(
                    &step_term::<f32, true>(&map32, geom, &hp, &pose, kernel),
                    &exact,
                    what,
                );
                let value_only = step_term::<f32, false>(&map32, geom, &hp, &pose, kernel);
                assert!(
                    (value_only.value - exact.value).abs() <= 2e-5 * (1.0 + exact.value.abs()),
                    "{what}: {value_only:?} vs {exact:?}"
                );
                // The f64 path of every build is the generic code, to f64 rounding.
                let f64_term = step_term::<f64, true>(&map64, geom, &hp, &pose, kernel);
                assert!((f64_term.value - exact.value).abs() <= 1e-9 * (1.0 + exact.value.abs()));
            }
        }
    }

    /// The transposed layout gives the same term as the row layout (to f64 rounding in `f64`,
    /// to the fast kernel's precision in `f32`), on a non-square map, at yaws on both sides of
    /// the layout switch and near the image's edges.
    #[test]
    fn transposed_layout_gives_the_same_term() {
        let (geom, map64, map32) = ramp_map();
        let (h, w) = (geom.height, geom.width);
        let (mut t64, mut t32) = (Vec::new(), Vec::new());
        for kernel in Kernel::supported() {
            let what = kernel.name();
            transpose_into(&map64, h, w, &mut t64, kernel);
            transpose_into(&map32, h, w, &mut t32, kernel);
            assert_eq!(t64[5 * h + 7], map64[7 * w + 5]);
            // Every element, on this map and on ones whose sides are not multiples of 8 or 16
            // (the fast builds' vector widths), into a buffer holding stale values.
            for (hh, ww) in [(h, w), (37, 53), (5, 3), (8, 16), (17, 9)] {
                let odd: Vec<f32> = (0..hh * ww).map(|x| x as f32).collect();
                let mut odd_t = vec![-1.0; 7];
                transpose_into(&odd, hh, ww, &mut odd_t, kernel);
                assert_eq!(odd_t.len(), hh * ww);
                for i in 0..hh {
                    for j in 0..ww {
                        assert_eq!(odd_t[j * hh + i], odd[i * ww + j], "{what} {hh}x{ww}");
                    }
                }
            }
            let hp = HeatmapParams::default();
            for pose in [
                [5.0, 0.0, 0.0, 2.0],
                [8.0, 1.3, 0.4, 0.0],
                [3.0, -5.5, -0.7, 4.0],
                [14.0, 2.0, 2.9, 1.0],
                [10.0, 0.7, 0.9, 3.0],
                [1.0, 5.0, -3.0, 6.0],
            ] {
                let rows = step_term::<f64, true>(&map64, geom, &hp, &pose, kernel);
                let best = step_term_best::<f64, true>(&map64, &t64, geom, &hp, &pose, kernel);
                assert!(rows.value.abs() > 1e-3, "pose {pose:?} misses the map");
                let tol = |x: f64| 1e-9 * (1.0 + x.abs());
                assert!(
                    (rows.value - best.value).abs() <= tol(rows.value),
                    "{what}: {rows:?} vs {best:?}"
                );
                for (a, b) in rows.grad.iter().zip(&best.grad) {
                    assert!(
                        (a - b).abs() <= tol(*a) * 10.0,
                        "{what}: {rows:?} vs {best:?}"
                    );
                }
                let fast = step_term_best::<f32, true>(&map32, &t32, geom, &hp, &pose, kernel);
                assert!((fast.value - rows.value).abs() <= 2e-5 * (1.0 + rows.value.abs()));
                for (a, b) in fast.grad.iter().zip(&rows.grad) {
                    assert!(
                        (a - b).abs() <= 2e-4 * (1.0 + b.abs()),
                        "{what}: {fast:?} vs {rows:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn heatmap_shape() {
        let p = HeatmapParams::default();
        // Inside the body: L > 1 laterally near the centre line, G = 1 longitudinally.
        assert!(p.value(0.0, 0.0, 0.0) > 1.0);
        assert_eq!(p.value(5.2, 0.0, 0.0), 0.0);
        assert_eq!(p.value(0.0, 2.06, 0.0), 0.0);
        // Look-ahead grows with speed.
        assert_eq!(p.value(10.0, 0.0, 1.0), 0.0);
        assert!(p.value(10.0, 0.0, 5.0) > 0.0);
        assert!(HeatmapParams { b_lat: -1.0, ..p }.validate().is_err());
        assert!(p.validate().is_ok());
    }
}

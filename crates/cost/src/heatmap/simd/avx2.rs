//! The AVX2 + FMA build of the fused kernel (8 lanes per `__m256`): the generic kernel's
//! formulas, subgradients and row spans, with the AVX-512 build's factorisation of the power in
//! a form that fits AVX2's 8-entry permutes.
//!
//! - `p^(α−1)` by tables instead of `exp((α−1)·ln p)`: `p = 2^e·m`, `m ∈ [1, 2)`, and
//!   `p^(α−1) = T1[e]·T2[k]·(1 + ε)^(α−1)` where `k` is the top three bits of `m`'s mantissa,
//!   `ε = m/x_k − 1` for the midpoint `x_k` of that eighth of `[1, 2)` (`|ε| ≤ 1/17`), and the
//!   last factor is its Taylor polynomial of degree 4 economised to degree 3 (its accuracy
//!   against `f64` is `table_power_matches_f64`'s bound), evaluated by Estrin's scheme.
//!   `T1` covers the 16 exponents below `L`'s maximum in two registers (two `vpermps` and a
//!   blend on the exponent's fourth bit), `T2` and `1/x_k` one register each. Lanes below the
//!   exponent range (`p < 2^-14` at the thesis's margins: pixels within ~1e-4 m of the
//!   support's edge) are scaled into it by powers of 2^16 on a rarely taken branch. The tables
//!   are built per pose with a vector `exp`/`ln`.
//! - `α` folded into `T1`, so `α·p^(α−1)·M` is one product and the cost sum `Σ α·H·M` is
//!   divided by `α` once at the end.
//! - The offsets, scaled by the heatmap's slopes (so `L` and `G` are one subtraction each),
//!   step by one subtraction per vector, the lane sums stay in registers and are
//!   flushed to `f64` every [`FLUSH_VECTORS`] vectors.
//!
//! Rows are walked as full vectors plus one masked tail: `step_term_best` picks the layout whose
//! rows run along the support's long axis, so a tail is a small share of a row.

use super::super::ZERO_OFFSET;
use super::super::{
    Edge, HeatmapParams, MapGeom, PoseSetup, Real, RowSpan, ScaledSupport, Sums, SupportRows,
};
use super::OVERLAP_GROUP;
use std::arch::x86_64::*;

type V = __m256;
type I = __m256i;

/// Lanes per vector.
const LANES: usize = 8;

/// Vectors accumulated in `f32` lanes before they are added to the `f64` sums (bounds the
/// rounding error of long sums: at most 64 products per lane, a relative 4e-6).
const FLUSH_VECTORS: usize = 64;

/// Vectors of a row per piece of [`sums`]' two passes.
const CHUNK: usize = 32;

/// Rows summed in `f32` lanes by [`overlaps`] before they are added to the `f64` sums.
const OVERLAP_FLUSH_ROWS: usize = 8;

type Acc = super::super::Acc<V>;

impl Acc {
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn zero() -> Self {
        Self::filled(_mm256_setzero_ps())
    }

    /// Adds the lanes into `wide` (each half of the `f32` lanes into `f64` lanes) and zeroes
    /// them.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn flush_into<const GRAD: bool>(&mut self, wide: &mut [__m256d; 7]) {
        let add = |w: &mut __m256d, v: V| {
            let lo = _mm256_cvtps_pd(_mm256_castps256_ps128(v));
            let hi = _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(v));
            *w = _mm256_add_pd(*w, _mm256_add_pd(lo, hi));
        };
        for (w, v) in wide.iter_mut().zip(self.lanes()).take(Self::used::<GRAD>()) {
            add(w, v);
        }
        *self = Self::zero();
    }
}

/// Per-pose constants, broadcast, and the power tables.
#[derive(Clone, Copy)]
struct K {
    /// The support in the scaled offsets the kernel steps.
    s: ScaledSupport<V>,
    /// `α·2^((α−1)·e)` for the biased exponent `b` with `b mod 16` = slot, slots 0–7 and 8–15.
    t1_lo: V,
    t1_hi: V,
    /// `x_k^(α−1)` and `1/x_k`, `x_k = 1 + (k + ½)/8`.
    t2: V,
    t3: V,
    /// Coefficients of `(1 + ε)^(α−1) ≈ c0 + c1·ε + c2·ε² + c3·ε³` (`economised_cubic`).
    c0: V,
    c1: V,
    c2: V,
    c3: V,
    /// The smallest `p` the tables cover.
    p_lo: V,
    /// `2^(−16·(α−1))`: the power's factor for `p` scaled up by `2^16`.
    down: V,
}

impl K {
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn new(hp: &HeatmapParams, setup: &PoseSetup, res: f64) -> Self {
        let set = |x: f64| _mm256_set1_ps(x as f32);
        let c_lat = (setup.d_lat * setup.inv_lat) as f32;
        let alpha = hp.alpha as f32;
        let beta = alpha - 1.0;
        // p = L·G ≤ c_lat < 2^(e_top + 1): the table covers biased exponents b_top − 15 ..= b_top.
        let b_top = (c_lat.to_bits() >> 23) as i32;
        let slots = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let t1 = |slots: I| {
            // The biased exponent b in (b_top − 16, b_top] with b mod 16 = slot.
            let top = _mm256_set1_epi32(b_top);
            let back = _mm256_and_si256(_mm256_sub_epi32(top, slots), _mm256_set1_epi32(15));
            let e = _mm256_sub_epi32(_mm256_sub_epi32(top, back), _mm256_set1_epi32(127));
            let y = _mm256_mul_ps(
                _mm256_cvtepi32_ps(e),
                _mm256_set1_ps(beta * std::f32::consts::LN_2),
            );
            _mm256_mul_ps(exp(y), _mm256_set1_ps(alpha))
        };
        // Midpoints of the eight sub-intervals of [1, 2).
        let x = _mm256_fmadd_ps(
            _mm256_add_ps(_mm256_cvtepi32_ps(slots), _mm256_set1_ps(0.5)),
            _mm256_set1_ps(1.0 / 8.0),
            _mm256_set1_ps(1.0),
        );
        let b = beta as f64;
        let [c0, c1, c2, c3] = super::super::economised_cubic(b);
        let e_lo = b_top - 127 - 15;
        Self {
            s: ScaledSupport::new(hp, setup, res, set),
            t1_lo: t1(slots),
            t1_hi: t1(_mm256_add_epi32(slots, _mm256_set1_epi32(8))),
            t2: exp(_mm256_mul_ps(_mm256_set1_ps(beta), ln(x))),
            t3: _mm256_div_ps(_mm256_set1_ps(1.0), x),
            c0: set(c0),
            c1: set(c1),
            c2: set(c2),
            c3: set(c3),
            p_lo: _mm256_set1_ps(f32::from_bits(((e_lo + 127) as u32) << 23)),
            down: _mm256_set1_ps((-16.0 * b).exp2() as f32),
        }
    }
}

/// `α·p^(α−1)·m` from the tables, for `p` in `[p_lo, 2^(e_top + 1))` (other lanes get
/// garbage). The factor `m` joins the table values while the polynomial is evaluated (Estrin's
/// scheme), so that the power's dependency chain, the kernel's longest, ends in one product.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn pow_table(p: V, m: V, k: &K) -> V {
    let one = _mm256_set1_ps(1.0);
    let bits = _mm256_castps_si256(p);
    // `vpermps` reads the low three bits of each index: the exponent's for T1 (its fourth bit,
    // moved to the sign, picks the half), the mantissa's top three for T2 and T3.
    let e = _mm256_srli_epi32::<23>(bits);
    let t1 = _mm256_blendv_ps(
        _mm256_permutevar8x32_ps(k.t1_lo, e),
        _mm256_permutevar8x32_ps(k.t1_hi, e),
        _mm256_castsi256_ps(_mm256_slli_epi32::<5>(bits)),
    );
    let part = _mm256_srli_epi32::<20>(bits);
    let t2m = _mm256_mul_ps(_mm256_permutevar8x32_ps(k.t2, part), m);
    let t3 = _mm256_permutevar8x32_ps(k.t3, part);
    let mant = _mm256_or_ps(
        _mm256_and_ps(p, _mm256_castsi256_ps(_mm256_set1_epi32(0x007f_ffff))),
        one,
    );
    let eps = _mm256_fmsub_ps(mant, t3, one);
    let eps2 = _mm256_mul_ps(eps, eps);
    let low = _mm256_fmadd_ps(k.c1, eps, k.c0);
    let high = _mm256_fmadd_ps(k.c3, eps, k.c2);
    let poly = _mm256_fmadd_ps(high, eps2, low);
    _mm256_mul_ps(poly, _mm256_mul_ps(t1, t2m))
}

/// `α·p^(α−1)·m` in the `valid` lanes (all-ones masks), 0 in the others.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn alpha_pow(p: V, m: V, valid: V, k: &K) -> V {
    let ra = _mm256_and_ps(pow_table(p, m, k), valid);
    let mut below = _mm256_and_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(p, k.p_lo), valid);
    if _mm256_movemask_ps(below) == 0 {
        return ra;
    }
    // Rare (a pixel within ~1e-4 m of the support's edge): scale `p` into the tables' range by
    // factors 2^16, each worth 2^(−16·(α−1)) on the power. Inline, not a call, so the hot path
    // keeps its registers.
    let (mut ps, mut scale) = (p, m);
    let lanes = below;
    while _mm256_movemask_ps(below) != 0 {
        ps = _mm256_blendv_ps(ps, _mm256_mul_ps(ps, _mm256_set1_ps(65_536.0)), below);
        scale = _mm256_blendv_ps(scale, _mm256_mul_ps(scale, k.down), below);
        below = _mm256_and_ps(below, _mm256_cmp_ps::<_CMP_LT_OQ>(ps, k.p_lo));
    }
    _mm256_blendv_ps(ra, pow_table(ps, scale, k), lanes)
}

/// `(L, G, G < 1, L·G)` of one vector of pixels at offsets with magnitudes `abs_l`, `abs_t`:
/// the generic kernel's clamps, except that `G` is not clamped at 0. Where it would be,
/// `L·G ≤ 0` (as `L ≥ 0`), so the pixel is off the support (`L·G ≤ TINY`) and every term that
/// uses `G` is multiplied by 0.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn lat_long(abs_l: V, abs_t: V, k: &K) -> (V, V, V, V) {
    let one = _mm256_set1_ps(1.0);
    let lv = _mm256_max_ps(_mm256_sub_ps(k.s.c_lat, abs_t), _mm256_setzero_ps());
    let graw = _mm256_sub_ps(k.s.c_long, abs_l);
    let g_inside = _mm256_cmp_ps::<_CMP_LT_OQ>(graw, one);
    let gv = _mm256_min_ps(graw, one);
    (lv, gv, g_inside, _mm256_mul_ps(lv, gv))
}

/// `q·sign(a)` lane-wise with `sign(0) = 0`: `q` with `a`'s sign bit moved onto it, 0 where
/// `|a|` is within rounding of 0 ([`ZERO_OFFSET`]).
#[inline]
#[target_feature(enable = "avx2,fma")]
fn times_sign(q: V, a: V) -> V {
    let sign = _mm256_set1_ps(-0.0);
    let flipped = _mm256_xor_ps(q, _mm256_and_ps(a, sign));
    let nonzero =
        _mm256_cmp_ps::<_CMP_GT_OQ>(_mm256_andnot_ps(sign, a), _mm256_set1_ps(ZERO_OFFSET));
    _mm256_and_ps(flipped, nonzero)
}

/// The value part of one vector of pixels (map values `m`, offsets `al`, `at`): adds
/// `α·H·M` into `cost` and returns `(ql, qg)`, the products of `α·p^(α−1)·M` with `G` and (inside
/// `G`'s slope) `L` that the gradient sums of [`grad_block`] weigh; the generic `block`'s formulas
/// and selects.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn value_block(cost: &mut V, m: V, al: V, at: V, k: &K) -> (V, V) {
    let sign = _mm256_set1_ps(-0.0);
    let abs_l = _mm256_andnot_ps(sign, al);
    let abs_t = _mm256_andnot_ps(sign, at);
    let (lv, gv, g_inside, p) = lat_long(abs_l, abs_t, k);
    let valid = _mm256_cmp_ps::<_CMP_GT_OQ>(p, _mm256_set1_ps(<f32 as Real>::TINY));
    let q = alpha_pow(p, m, valid, k);
    *cost = _mm256_fmadd_ps(q, p, *cost);
    let ql = _mm256_mul_ps(q, gv);
    let qg = _mm256_and_ps(_mm256_mul_ps(q, lv), g_inside);
    (ql, qg)
}

/// The gradient part of one vector of pixels: adds `ql`, `qg` (from [`value_block`]) with their
/// sign transfers and lever arms at offsets `al`, `at` into the six gradient sums of `acc`.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn grad_block(acc: &mut Acc, ql: V, qg: V, al: V, at: V, k: &K) {
    let sign = _mm256_set1_ps(-0.0);
    let abs_l = _mm256_andnot_ps(sign, al);
    let abs_t = _mm256_andnot_ps(sign, at);
    let ql_sl = times_sign(ql, at);
    let qg_sg = times_sign(qg, al);
    acc.ql_sl = _mm256_add_ps(acc.ql_sl, ql_sl);
    acc.ql_sl_al = _mm256_fmadd_ps(ql_sl, al, acc.ql_sl_al);
    acc.qg_sg = _mm256_add_ps(acc.qg_sg, qg_sg);
    acc.qg_sg_at = _mm256_fmadd_ps(qg_sg, at, acc.qg_sg_at);
    acc.ql_dm = _mm256_fmadd_ps(ql, _mm256_sub_ps(abs_t, k.s.half_w), acc.ql_dm);
    acc.qg_dm = _mm256_fmadd_ps(qg, _mm256_sub_ps(abs_l, k.s.half_l), acc.qg_dm);
}

/// The lane indices `0, 1, …, 7`.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn lane_index() -> V {
    _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0)
}

/// All-ones in the first `count ≤ 8` lanes, zeros in the others.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn first_lanes(count: usize) -> I {
    _mm256_cmpgt_epi32(
        _mm256_set1_epi32(count as i32),
        _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
    )
}

/// Adds the whole vectors of `piece` (a multiple of 8 pixels, at most `CHUNK` vectors) to `acc`,
/// their offsets starting at `al`, `at`, in the two passes of [`sums`]; returns the offsets of
/// the vector after the piece.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn piece_sums<const GRAD: bool>(
    acc: &mut Acc,
    kept: &mut [(V, V); CHUNK],
    piece: &[f32],
    al: V,
    at: V,
    k: &K,
) -> (V, V) {
    let step_long = _mm256_mul_ps(k.s.k_long, _mm256_set1_ps(LANES as f32));
    let step_lat = _mm256_mul_ps(k.s.k_lat, _mm256_set1_ps(LANES as f32));
    let vectors = piece.len() / LANES;
    debug_assert!(vectors <= CHUNK && piece.len().is_multiple_of(LANES));
    let (mut al_v, mut at_v) = (al, at);
    let mut cost = acc.cost;
    for (chunk, slot) in piece.chunks_exact(LANES).zip(kept.iter_mut()) {
        // SAFETY: `chunk` holds exactly 8 f32s; the load is unaligned.
        let m = unsafe { _mm256_loadu_ps(chunk.as_ptr()) };
        let pair = value_block(&mut cost, m, al_v, at_v, k);
        if GRAD {
            *slot = pair;
        }
        al_v = _mm256_sub_ps(al_v, step_long);
        at_v = _mm256_sub_ps(at_v, step_lat);
    }
    acc.cost = cost;
    if GRAD {
        let (mut al_g, mut at_g) = (al, at);
        let mut sums = *acc;
        for &(ql, qg) in &kept[..vectors.min(CHUNK)] {
            grad_block(&mut sums, ql, qg, al_g, at_g, k);
            al_g = _mm256_sub_ps(al_g, step_long);
            at_g = _mm256_sub_ps(at_g, step_lat);
        }
        *acc = sums;
    }
    (al_v, at_v)
}

/// A placeholder span (never read: [`next_spans`] says how many are filled).
const EMPTY_SPAN: RowSpan = RowSpan {
    i: 0,
    j0: 0,
    j1: 0,
    a_long: 0.0,
    a_lat: 0.0,
};

/// The next spans of `rows`, four rows at a time in `f64` vectors: [`SupportRows`]'s formulas
/// (the same operations in the same order, so the same spans), written to the front of `out`
/// with their count, 0 when the rows are done. (The scalar set-up's chain of
/// dependent `f64` operations, row after row, was a large share of short-row poses.)
#[inline]
#[target_feature(enable = "avx2,fma")]
fn next_spans(rows: &mut SupportRows, out: &mut [RowSpan; 4]) -> usize {
    loop {
        if rows.i >= rows.i_end {
            return 0;
        }
        let set = _mm256_set1_pd;
        let fi = _mm256_add_pd(set(rows.fi), _mm256_setr_pd(0.0, 1.0, 2.0, 3.0));
        let dx = _mm256_sub_pd(set(rows.c0), _mm256_mul_pd(fi, set(rows.res)));
        let a_long0 = _mm256_add_pd(_mm256_mul_pd(set(rows.cos), dx), set(rows.sin_left));
        let a_lat0 = _mm256_add_pd(_mm256_mul_pd(set(-rows.sin), dx), set(rows.cos_left));
        let (l0, l1, l_ok) = edge_bounds(&rows.long, a_long0);
        let (t0, t1, t_ok) = edge_bounds(&rows.lat, a_lat0);
        let last = set(rows.last);
        let lo = _mm256_max_pd(_mm256_max_pd(l0, t0), _mm256_setzero_pd());
        let hi = _mm256_min_pd(_mm256_min_pd(l1, t1), last);
        let in_rows = _mm256_cmp_pd::<_CMP_LT_OQ>(fi, set(rows.i_end as f64));
        let valid = _mm256_and_pd(
            _mm256_and_pd(l_ok, t_ok),
            _mm256_and_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(lo, hi), in_rows),
        );
        let mask = _mm256_movemask_pd(valid);
        // Truncation is the floor here (lo ≥ 0, and hi + 1 clamped to the row, ≥ 0).
        let j0 = _mm256_cvttpd_epi32(lo);
        let j_hi = _mm256_cvttpd_epi32(_mm256_min_pd(_mm256_add_pd(hi, set(1.0)), last));
        let d = _mm256_cvtepi32_pd(j0);
        let a_long = _mm256_sub_pd(a_long0, _mm256_mul_pd(d, set(rows.k_long)));
        let a_lat = _mm256_sub_pd(a_lat0, _mm256_mul_pd(d, set(rows.k_lat)));
        let (mut j0s, mut j_his) = ([0i32; 4], [0i32; 4]);
        let (mut longs, mut lats) = ([0f64; 4], [0f64; 4]);
        // SAFETY: each array holds exactly the four lanes stored; the stores are unaligned.
        unsafe {
            _mm_storeu_si128(j0s.as_mut_ptr().cast(), j0);
            _mm_storeu_si128(j_his.as_mut_ptr().cast(), j_hi);
            _mm256_storeu_pd(longs.as_mut_ptr(), a_long);
            _mm256_storeu_pd(lats.as_mut_ptr(), a_lat);
        }
        let first = rows.i;
        let rows_here = (rows.i_end - first).min(4);
        rows.i += rows_here;
        rows.fi += rows_here as f64;
        let mut count = 0;
        for lane in 0..4 {
            if mask & (1 << lane) != 0 {
                out[count] = RowSpan {
                    i: first + lane,
                    j0: j0s[lane] as usize,
                    j1: j_his[lane] as usize + 1,
                    a_long: longs[lane],
                    a_lat: lats[lane],
                };
                count += 1;
            }
        }
        if count > 0 {
            return count;
        }
    }
}

/// [`Edge::bounds`] for four rows: `(lo, hi, inside)`, `inside` the lanes with any column in the
/// constraint.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn edge_bounds(edge: &Edge, f0: __m256d) -> (__m256d, __m256d, __m256d) {
    if edge.inv_k == 0.0 {
        let abs = _mm256_andnot_pd(_mm256_set1_pd(-0.0), f0);
        let inside = _mm256_cmp_pd::<_CMP_LT_OQ>(abs, _mm256_set1_pd(edge.d));
        let inf = _mm256_set1_pd(f64::INFINITY);
        return (_mm256_sub_pd(_mm256_setzero_pd(), inf), inf, inside);
    }
    let mid = _mm256_mul_pd(f0, _mm256_set1_pd(edge.inv_k));
    let half = _mm256_set1_pd(edge.half);
    let all = _mm256_castsi256_pd(_mm256_set1_epi32(-1));
    (_mm256_sub_pd(mid, half), _mm256_add_pd(mid, half), all)
}

/// The raw sums of the kernel over one pose's support (the caller turns them into a `StepTerm`):
/// each row span in whole vectors, its remainder in one masked vector.
#[target_feature(enable = "avx2,fma")]
pub(in super::super) fn sums<const GRAD: bool>(
    map: &[f32],
    geom: MapGeom,
    hp: &HeatmapParams,
    pose: &[f64; 4],
    setup: &PoseSetup,
) -> Sums {
    let k = K::new(hp, setup, geom.res);
    let (inv_lat, inv_long) = (setup.inv_lat, setup.inv_long);
    let w = geom.width;
    let mut acc = Acc::zero();
    let mut wide = [_mm256_setzero_pd(); 7];
    let mut pending = 0usize;
    // `(ql, qg)` of up to CHUNK vectors of a row, between its two passes.
    let mut kept = [(_mm256_setzero_ps(), _mm256_setzero_ps()); CHUNK];
    let mut rows = SupportRows::new(geom.height, w, geom.res, pose, setup);
    let mut batch = [EMPTY_SPAN; 4];
    loop {
        let count = next_spans(&mut rows, &mut batch);
        if count == 0 {
            break;
        }
        for &span in &batch[..count] {
            let RowSpan {
                i,
                j0,
                j1,
                a_long,
                a_lat,
            } = span;
            let row = &map[i * w + j0..i * w + j1];
            // The offsets step by 8 pixels from vector to vector (one rounding per step; a row is
            // at most a few dozen vectors).
            let (l0, t0) = ((a_long * inv_long) as f32, (a_lat * inv_lat) as f32);
            let mut al = _mm256_fnmadd_ps(lane_index(), k.s.k_long, _mm256_set1_ps(l0));
            let mut at = _mm256_fnmadd_ps(lane_index(), k.s.k_lat, _mm256_set1_ps(t0));
            // The row's whole vectors in pieces of up to CHUNK, each in two passes: the value part
            // (the power and `cost`), keeping `(ql, qg)` per vector, then the six gradient sums
            // over them. Split, each loop keeps its sums in AVX2's sixteen registers; fused, the
            // sums were spilled and every vector waited on their store-to-load round trips.
            let mut pieces = row.chunks_exact(LANES * CHUNK);
            for piece in &mut pieces {
                (al, at) = piece_sums::<GRAD>(&mut acc, &mut kept, piece, al, at, &k);
            }
            let piece = pieces.remainder();
            let whole = piece.len() / LANES * LANES;
            (al, at) = piece_sums::<GRAD>(&mut acc, &mut kept, &piece[..whole], al, at, &k);
            let tail = &piece[whole..];
            if !tail.is_empty() {
                // SAFETY: only the first `tail.len()` lanes are enabled, and `tail` holds that many
                // f32s; masked-off lanes are neither read nor able to fault. They load as 0, so
                // their contributions are exactly 0.
                let m = unsafe { _mm256_maskload_ps(tail.as_ptr(), first_lanes(tail.len())) };
                let (ql, qg) = value_block(&mut acc.cost, m, al, at, &k);
                if GRAD {
                    grad_block(&mut acc, ql, qg, al, at, &k);
                }
            }
            pending += row.len().div_ceil(LANES);
            if pending >= FLUSH_VECTORS {
                acc.flush_into::<GRAD>(&mut wide);
                pending = 0;
            }
        }
    }
    acc.flush_into::<GRAD>(&mut wide);
    let [cost, ql_sl, ql_dm, qg_sg, qg_dm, qg_sg_at, ql_sl_al] = wide.map(|w| hsum_pd(w));
    // The sums weighed by a scaled offset, back in metres.
    Sums {
        cost: cost / hp.alpha as f32 as f64,
        ql_sl,
        ql_dm: ql_dm / inv_lat,
        qg_sg,
        qg_dm: qg_dm / inv_long,
        qg_sg_at: qg_sg_at / inv_lat,
        ql_sl_al: ql_sl_al / inv_long,
    }
}

/// Adds the raw overlaps `Σ_px H·[M_k ≠ 0]` of one pose with each of the first `out.len()`
/// channels of `data` (channel-major `u8` planes of `geom`'s size) to `out`: the AVX-512
/// build's pass with 8 lanes (channels in passes of up to [`OVERLAP_GROUP`], the heatmap once
/// per vector, one byte-mask and add per channel, sums in `f32` for up to
/// [`OVERLAP_FLUSH_ROWS`] rows).
#[target_feature(enable = "avx2,fma")]
pub(crate) fn overlaps(
    data: &[u8],
    geom: MapGeom,
    hp: &HeatmapParams,
    pose: &[f64; 4],
    setup: &PoseSetup,
    out: &mut [f64],
) {
    let n = geom.height * geom.width;
    assert!(data.len() >= out.len() * n, "fewer planes than channels");
    let k = K::new(hp, setup, geom.res);
    for (first, width) in super::channel_passes(out.len()) {
        let (planes, sums) = (&data[first * n..], &mut out[first..first + width]);
        match width {
            OVERLAP_GROUP => overlap_pass::<OVERLAP_GROUP>(planes, geom, pose, setup, &k, sums),
            4 => overlap_pass::<4>(planes, geom, pose, setup, &k, sums),
            _ => overlap_pass::<1>(planes, geom, pose, setup, &k, sums),
        }
    }
    let inv_alpha = 1.0 / hp.alpha as f32 as f64;
    for o in out.iter_mut() {
        *o *= inv_alpha;
    }
}

/// One pass of [`overlaps`] over the first `C` planes of `data`: adds `α·Σ_px H·[M_k ≠ 0]` to
/// `out[k]` for `k < C`.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn overlap_pass<const C: usize>(
    data: &[u8],
    geom: MapGeom,
    pose: &[f64; 4],
    setup: &PoseSetup,
    k: &K,
    out: &mut [f64],
) {
    let (w, n) = (geom.width, geom.height * geom.width);
    let planes: [&[u8]; C] = std::array::from_fn(|c| &data[c * n..(c + 1) * n]);
    let sign = _mm256_set1_ps(-0.0);
    let mut acc = [_mm256_setzero_ps(); C];
    let mut rows = 0usize;
    for span in SupportRows::new(geom.height, w, geom.res, pose, setup) {
        let RowSpan {
            i,
            j0,
            j1,
            a_long,
            a_lat,
        } = span;
        let (al0, at0) = (
            _mm256_set1_ps((a_long * setup.inv_long) as f32),
            _mm256_set1_ps((a_lat * setup.inv_lat) as f32),
        );
        let mut j = lane_index();
        for start in (i * w + j0..i * w + j1).step_by(LANES) {
            let count = (i * w + j1 - start).min(LANES);
            let inside = _mm256_castsi256_ps(first_lanes(count));
            let abs_l = _mm256_andnot_ps(sign, _mm256_fnmadd_ps(j, k.s.k_long, al0));
            let abs_t = _mm256_andnot_ps(sign, _mm256_fnmadd_ps(j, k.s.k_lat, at0));
            let (_, _, _, p) = lat_long(abs_l, abs_t, k);
            let valid = _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_GT_OQ>(p, _mm256_set1_ps(<f32 as Real>::TINY)),
                inside,
            );
            // α·H = α·p^(α−1)·p (the factor α comes off in `overlaps`), 0 past the span.
            let h = _mm256_mul_ps(alpha_pow(p, _mm256_set1_ps(1.0), valid, k), p);
            for (a, plane) in acc.iter_mut().zip(&planes) {
                // Eight bytes from `start` (past the span they meet H = 0); the plane's last
                // few pixels through a copy.
                let bytes = match plane.get(start..start + LANES) {
                    Some(b) => u64::from_le_bytes(b.try_into().expect("eight bytes")),
                    None => {
                        let mut b = [0u8; LANES];
                        b[..n - start].copy_from_slice(&plane[start..]);
                        u64::from_le_bytes(b)
                    }
                };
                let wide = _mm256_cvtepu8_epi32(_mm_cvtsi64_si128(bytes as i64));
                let on = _mm256_castsi256_ps(_mm256_cmpgt_epi32(wide, _mm256_setzero_si256()));
                *a = _mm256_add_ps(*a, _mm256_and_ps(h, on));
            }
            j = _mm256_add_ps(j, _mm256_set1_ps(LANES as f32));
        }
        rows += 1;
        if rows.is_multiple_of(OVERLAP_FLUSH_ROWS) {
            for (a, o) in acc.iter_mut().zip(out.iter_mut()) {
                *o += hsum(*a);
                *a = _mm256_setzero_ps();
            }
        }
    }
    for (a, o) in acc.iter().zip(out.iter_mut()) {
        *o += hsum(*a);
    }
}

/// `out[j·H + i] = src[i·W + j]` for an `H × W` map: 8 × 8 blocks loaded as rows and transposed
/// in registers (unpack, shuffle, 128-bit permute), the edges past the last whole block element
/// by element.
#[target_feature(enable = "avx2,fma")]
pub(in super::super) fn transpose(src: &[f32], height: usize, width: usize, out: &mut [f32]) {
    let n = height * width;
    assert!(
        src.len() >= n && out.len() >= n,
        "transpose of a {height} × {width} map"
    );
    let (h8, w8) = (height / LANES * LANES, width / LANES * LANES);
    for i0 in (0..h8).step_by(LANES) {
        for j0 in (0..w8).step_by(LANES) {
            let r: [V; LANES] = std::array::from_fn(|k| {
                let row = &src[(i0 + k) * width + j0..(i0 + k) * width + j0 + LANES];
                // SAFETY: `row` holds exactly 8 f32s; the load is unaligned.
                unsafe { _mm256_loadu_ps(row.as_ptr()) }
            });
            let unpack = |a: V, b: V| (_mm256_unpacklo_ps(a, b), _mm256_unpackhi_ps(a, b));
            let (t0, t1) = unpack(r[0], r[1]);
            let (t2, t3) = unpack(r[2], r[3]);
            let (t4, t5) = unpack(r[4], r[5]);
            let (t6, t7) = unpack(r[6], r[7]);
            let shuffle = |a: V, b: V| {
                (
                    _mm256_shuffle_ps::<0x44>(a, b),
                    _mm256_shuffle_ps::<0xEE>(a, b),
                )
            };
            // Column j0 + c of rows i0 … i0 + 3 in the low half, column j0 + c + 4 in the high.
            let (c0, c1) = shuffle(t0, t2);
            let (c2, c3) = shuffle(t1, t3);
            let (c4, c5) = shuffle(t4, t6);
            let (c6, c7) = shuffle(t5, t7);
            let cols = [
                _mm256_permute2f128_ps::<0x20>(c0, c4),
                _mm256_permute2f128_ps::<0x20>(c1, c5),
                _mm256_permute2f128_ps::<0x20>(c2, c6),
                _mm256_permute2f128_ps::<0x20>(c3, c7),
                _mm256_permute2f128_ps::<0x31>(c0, c4),
                _mm256_permute2f128_ps::<0x31>(c1, c5),
                _mm256_permute2f128_ps::<0x31>(c2, c6),
                _mm256_permute2f128_ps::<0x31>(c3, c7),
            ];
            for (c, col) in cols.into_iter().enumerate() {
                let dst = &mut out[(j0 + c) * height + i0..(j0 + c) * height + i0 + LANES];
                // SAFETY: `dst` holds exactly 8 f32s; the store is unaligned.
                unsafe { _mm256_storeu_ps(dst.as_mut_ptr(), col) };
            }
        }
        for i in i0..i0 + LANES {
            for j in w8..width {
                out[j * height + i] = src[i * width + j];
            }
        }
    }
    for i in h8..height {
        for j in 0..width {
            out[j * height + i] = src[i * width + j];
        }
    }
}

/// `ln x` lane-wise for normal positive `x`: the vector form of
/// [`super::super::fast_ln_f32`] with a shorter polynomial (a least-squares fit of degree 7 in
/// all), absolute error < 1e-6 (used for the per-pose tables).
#[inline]
#[target_feature(enable = "avx2,fma")]
fn ln(x: V) -> V {
    let one = _mm256_set1_ps(1.0);
    let bits = _mm256_castps_si256(x);
    let e = _mm256_sub_epi32(_mm256_srli_epi32::<23>(bits), _mm256_set1_epi32(127));
    let m = _mm256_castsi256_ps(_mm256_or_si256(
        _mm256_and_si256(bits, _mm256_set1_epi32(0x007f_ffff)),
        _mm256_set1_epi32(0x3f80_0000),
    ));
    let big = _mm256_cmp_ps::<_CMP_GT_OQ>(m, _mm256_set1_ps(std::f32::consts::SQRT_2));
    let m = _mm256_blendv_ps(m, _mm256_mul_ps(m, _mm256_set1_ps(0.5)), big);
    let e = _mm256_add_ps(_mm256_cvtepi32_ps(e), _mm256_and_ps(one, big));
    let u = _mm256_sub_ps(m, one);
    let u2 = _mm256_mul_ps(u, u);
    let mut p = _mm256_set1_ps(0.111_671_05);
    for c in [-0.182_494_45, 0.205_381_26, -0.249_557_8, 0.333_162_2] {
        p = _mm256_fmadd_ps(p, u, _mm256_set1_ps(c));
    }
    let y = _mm256_fmadd_ps(
        _mm256_mul_ps(u, u2),
        p,
        _mm256_mul_ps(e, _mm256_set1_ps(-2.121_944_4e-4)),
    );
    let y = _mm256_fnmadd_ps(_mm256_set1_ps(0.5), u2, y);
    _mm256_fmadd_ps(e, _mm256_set1_ps(0.693_359_4), _mm256_add_ps(u, y))
}

/// `exp y` lane-wise for `y` in `[-87, 88]` (clamped): the vector form of
/// [`super::super::fast_exp_f32`] with a shorter polynomial (a least-squares fit of degree 5),
/// relative error < 5e-7 (used for the per-pose tables).
#[inline]
#[target_feature(enable = "avx2,fma")]
fn exp(y: V) -> V {
    const MAGIC: f32 = 12_582_912.0;
    let y = _mm256_min_ps(
        _mm256_max_ps(y, _mm256_set1_ps(-87.0)),
        _mm256_set1_ps(88.0),
    );
    let t = _mm256_fmadd_ps(
        y,
        _mm256_set1_ps(std::f32::consts::LOG2_E),
        _mm256_set1_ps(MAGIC),
    );
    let n = _mm256_sub_ps(t, _mm256_set1_ps(MAGIC));
    let ni = _mm256_sub_epi32(
        _mm256_castps_si256(t),
        _mm256_set1_epi32(MAGIC.to_bits() as i32),
    );
    let r = _mm256_fnmadd_ps(n, _mm256_set1_ps(0.693_359_4), y);
    let r = _mm256_fnmadd_ps(n, _mm256_set1_ps(-2.121_944_4e-4), r);
    let mut q = _mm256_set1_ps(8.366_396e-3);
    for c in [4.187_948_3e-2, 0.166_665_4, 0.499_992_9] {
        q = _mm256_fmadd_ps(q, r, _mm256_set1_ps(c));
    }
    let p = _mm256_fmadd_ps(
        q,
        _mm256_mul_ps(r, r),
        _mm256_add_ps(r, _mm256_set1_ps(1.0)),
    );
    let scale = _mm256_slli_epi32::<23>(_mm256_add_epi32(ni, _mm256_set1_epi32(127)));
    _mm256_mul_ps(p, _mm256_castsi256_ps(scale))
}

/// `f64` sum of the lanes.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn hsum(v: V) -> f64 {
    let lo = _mm256_cvtps_pd(_mm256_castps256_ps128(v));
    let hi = _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(v));
    hsum_pd(_mm256_add_pd(lo, hi))
}

/// Sum of the four `f64` lanes.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn hsum_pd(v: __m256d) -> f64 {
    let s2 = _mm_add_pd(_mm256_castpd256_pd128(v), _mm256_extractf128_pd::<1>(v));
    _mm_cvtsd_f64(_mm_add_sd(s2, _mm_unpackhi_pd(s2, s2)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The four-row span set-up gives exactly the scalar iterator's spans, on rasters of several
    /// shapes, at yaws on and off the axes (where one edge does not vary along a row) and poses
    /// in and outside the raster.
    #[test]
    fn batched_spans_match_the_iterator() {
        if !crate::kernel::Kernel::Avx2.is_supported() {
            return;
        }
        let hp = HeatmapParams::default();
        let mut checked = 0;
        for (h, w, res) in [(192, 192, 0.2), (37, 53, 0.25), (5, 3, 1.0)] {
            for yaw in [0.0, 0.4, -1.2, std::f64::consts::FRAC_PI_2, 2.9, -3.0] {
                for (x, y, v) in [(4.0, 0.5, 6.0), (-3.0, 7.0, 0.0), (40.0, 0.0, 2.0)] {
                    let pose = [x, y, yaw, v];
                    let setup = PoseSetup::new(&hp, yaw, v);
                    let want: Vec<_> = SupportRows::new(h, w, res, &pose, &setup).collect();
                    let mut rows = SupportRows::new(h, w, res, &pose, &setup);
                    let (mut got, mut batch) = (Vec::new(), [EMPTY_SPAN; 4]);
                    // SAFETY: the CPU has AVX2 and FMA (checked above).
                    while let n @ 1.. = unsafe { next_spans(&mut rows, &mut batch) } {
                        got.extend_from_slice(&batch[..n]);
                    }
                    assert_eq!(got.len(), want.len(), "pose {pose:?} on {h} x {w}");
                    for (a, b) in got.iter().zip(&want) {
                        assert_eq!((a.i, a.j0, a.j1), (b.i, b.j0, b.j1), "pose {pose:?}");
                        assert_eq!(a.a_long.to_bits(), b.a_long.to_bits(), "pose {pose:?}");
                        assert_eq!(a.a_lat.to_bits(), b.a_lat.to_bits(), "pose {pose:?}");
                    }
                    checked += want.len();
                }
            }
        }
        assert!(checked > 500, "only {checked} spans compared");
    }

    /// `α·p^(α−1)` from the tables (with the below-range scaling) matches `f64` (at the `f32` `α`)
    /// to a few `f32` ulps over the whole range of `p`, for exponents below, at and above 1 and
    /// supports whose `L` peaks below and above 2.
    #[test]
    fn table_power_matches_f64() {
        if !crate::kernel::Kernel::Avx2.is_supported() {
            return;
        }
        for (alpha, b_lat) in [(1.1, 1.0), (1.3, 0.2), (0.6, 3.0), (2.5, 1.0), (0.5, 1.0)] {
            let hp = HeatmapParams {
                alpha,
                b_lat,
                ..HeatmapParams::default()
            };
            let setup = PoseSetup::new(&hp, 0.3, 4.0);
            let c_lat = (setup.d_lat * setup.inv_lat) as f32;
            // log-spaced p from 1e-30 up to L's peak, plus the peak itself.
            let ps: Vec<f32> = (0..=4000)
                .map(|i| (1e-30f64 * (c_lat as f64 / 1e-30).powf(i as f64 / 4000.0)) as f32)
                .map(|p| p.min(c_lat))
                .collect();
            for chunk in ps.chunks(LANES) {
                let mut lanes = [c_lat; LANES];
                lanes[..chunk.len()].copy_from_slice(chunk);
                // SAFETY: the CPU has AVX2 and FMA (checked above); the arrays hold 8 f32s.
                let got = unsafe {
                    let k = K::new(&hp, &setup, 0.2);
                    let p = _mm256_loadu_ps(lanes.as_ptr());
                    let all = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
                    let mut out = [0f32; LANES];
                    let one = _mm256_set1_ps(1.0);
                    _mm256_storeu_ps(out.as_mut_ptr(), alpha_pow(p, one, all, &k));
                    out
                };
                // The kernel's α is the f32 one.
                let a32 = alpha as f32 as f64;
                for (p, g) in lanes.iter().zip(got) {
                    let want = a32 * (*p as f64).powf(a32 - 1.0);
                    // Below f32's normal range any f32 result is subnormal: absolute error then.
                    let err = (g as f64 - want).abs() / want.max(1e-30);
                    assert!(
                        err < 2e-6,
                        "alpha {alpha}, p {p}: {g} vs {want} (rel {err})"
                    );
                }
            }
        }
    }
}

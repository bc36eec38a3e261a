//! The AVX-512 build of the fused kernel (16 lanes per `__m512`): the generic kernel's formulas,
//! subgradients and row spans, with changes that cut its instruction count per pixel to about a
//! third.
//!
//! - `p^(α−1)` by tables instead of `exp((α−1)·ln p)`: `p = 2^e·m`, `m ∈ [1, 2)`, and
//!   `p^(α−1) = T1[e]·T2[k]·(1 + ε)^(α−1)` where `k` is the top five bits of `m`'s mantissa,
//!   `ε = m/x_k − 1` for the midpoint `x_k` of that 32nd of `[1, 2)` (`|ε| ≤ 1/65`), and the last
//!   factor is its Taylor polynomial of degree 2 (error ~1e-7 for α = 1.1). `T1` covers the 32
//!   exponents below `L`'s maximum, `T2` and `1/x_k` the 32 sub-intervals, each in two registers
//!   (`vpermt2ps`); lanes below the exponent range (`p < 2^-31` at the thesis's margins, pixels
//!   within ~1e-9 of the support's edge) are scaled into it by powers of 2^32 on a rarely taken
//!   branch. The tables are built per pose with a vector `exp`/`ln` (a few dozen instructions).
//! - `α` folded into `T1`, so `α·p^(α−1)·M` is one product and the cost sum `Σ α·H·M` is
//!   divided by `α` once at the end.
//! - Sign transfers and masks as single `vpternlogd`/masked instructions.
//!
//! Rows are walked as full vectors plus one masked tail: `step_term_best` picks the layout whose
//! rows run along the support's long axis, so a tail is a small share of a row.

use super::super::ZERO_OFFSET;
use super::super::{
    HeatmapParams, MapGeom, PoseSetup, Real, RowSpan, ScaledSupport, Sums, SupportRows,
};
use super::OVERLAP_GROUP;
use std::arch::x86_64::*;

type V = __m512;
type M = __mmask16;

/// Vectors accumulated in `f32` lanes before they are added to the `f64` sums (bounds the
/// rounding error of long sums: at most about 32 products per lane, a relative 2e-6).
const FLUSH_VECTORS: usize = 32;

/// `vpternlogd` truth table of `a ^ (b & c)` (a sign transfer with `c` the sign mask).
const XOR_AND: i32 = 0x78;
/// `vpternlogd` truth table of `(a & b) | c` (a mantissa with `b` its mask and `c` the bits of 1.0).
const AND_OR: i32 = 0xEA;

type Acc = super::super::Acc<V>;

impl Acc {
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn zero() -> Self {
        Self::filled(_mm512_setzero_ps())
    }

    /// Adds the lanes into `wide` (pairs of `f32` lanes into `f64` lanes) and zeroes them.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn flush_into<const GRAD: bool>(&mut self, wide: &mut [__m512d; 7]) {
        let add = |w: &mut __m512d, v: V| {
            let lo = _mm512_cvtps_pd(_mm512_castps512_ps256(v));
            let hi = _mm512_cvtps_pd(_mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(
                _mm512_castps_pd(v),
            )));
            *w = _mm512_add_pd(*w, _mm512_add_pd(lo, hi));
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
    /// `α·2^((α−1)·e)` at slot `(e + 127) mod 32`, slots 0–15 and 16–31.
    t1_lo: V,
    t1_hi: V,
    /// `x_k^(α−1)` and `1/x_k`, `x_k = 1 + (k + ½)/32`, slots 0–15 and 16–31.
    t2_lo: V,
    t2_hi: V,
    t3_lo: V,
    t3_hi: V,
    /// Taylor coefficients of `(1 + ε)^(α−1)`: `β` and `β(β−1)/2`, `β = α − 1`.
    c1: V,
    c2: V,
    /// The smallest `p` the tables cover.
    p_lo: V,
    /// `2^(−32·(α−1))`: the power's factor for `p` scaled up by `2^32`.
    down: V,
}

impl K {
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn new(hp: &HeatmapParams, setup: &PoseSetup, res: f64) -> Self {
        let set = |x: f64| _mm512_set1_ps(x as f32);
        let c_lat = (setup.d_lat * setup.inv_lat) as f32;
        let alpha = hp.alpha as f32;
        let beta = alpha - 1.0;
        // p = L·G ≤ c_lat < 2^(e_top + 1): the table covers exponents e_top − 31 ..= e_top.
        let b_top = (c_lat.to_bits() >> 23) as i32;
        let slots = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
        let exponent_at = |slots: __m512i| {
            // The biased exponent b in (b_top − 32, b_top] with b mod 32 = slot.
            let top = _mm512_set1_epi32(b_top);
            let back = _mm512_and_si512(_mm512_sub_epi32(top, slots), _mm512_set1_epi32(31));
            let e = _mm512_sub_epi32(_mm512_sub_epi32(top, back), _mm512_set1_epi32(127));
            _mm512_cvtepi32_ps(e)
        };
        let t1 = |slots: __m512i| {
            let y = _mm512_mul_ps(
                exponent_at(slots),
                _mm512_set1_ps(beta * std::f32::consts::LN_2),
            );
            _mm512_mul_ps(exp(y), _mm512_set1_ps(alpha))
        };
        // Midpoints of the 32 sub-intervals of [1, 2), slots 0–15 and 16–31.
        let x = |slots: __m512i| {
            _mm512_fmadd_ps(
                _mm512_add_ps(_mm512_cvtepi32_ps(slots), _mm512_set1_ps(0.5)),
                _mm512_set1_ps(1.0 / 32.0),
                _mm512_set1_ps(1.0),
            )
        };
        let (x_lo, x_hi) = (x(slots), x(_mm512_add_epi32(slots, _mm512_set1_epi32(16))));
        let pow_beta = |x: V| exp(_mm512_mul_ps(_mm512_set1_ps(beta), ln(x)));
        let (b, b1) = (beta as f64, beta as f64 - 1.0);
        let e_lo = b_top - 127 - 31;
        Self {
            s: ScaledSupport::new(hp, setup, res, set),
            t1_lo: t1(slots),
            t1_hi: t1(_mm512_add_epi32(slots, _mm512_set1_epi32(16))),
            t2_lo: pow_beta(x_lo),
            t2_hi: pow_beta(x_hi),
            t3_lo: _mm512_div_ps(_mm512_set1_ps(1.0), x_lo),
            t3_hi: _mm512_div_ps(_mm512_set1_ps(1.0), x_hi),
            c1: set(b),
            c2: set(b * b1 / 2.0),
            p_lo: _mm512_set1_ps(f32::from_bits(((e_lo + 127) as u32) << 23)),
            down: _mm512_set1_ps((-32.0 * b).exp2() as f32),
        }
    }
}

/// `α·p^(α−1)` from the tables, for `p` in `[p_lo, 2^(e_top + 1))` (other lanes get garbage).
#[inline]
#[target_feature(enable = "avx512f")]
fn pow_table(p: V, k: &K) -> V {
    let one = _mm512_set1_ps(1.0);
    let bits = _mm512_castps_si512(p);
    let t1 = _mm512_permutex2var_ps(k.t1_lo, _mm512_srli_epi32::<23>(bits), k.t1_hi);
    let part = _mm512_srli_epi32::<18>(bits);
    let t2 = _mm512_permutex2var_ps(k.t2_lo, part, k.t2_hi);
    let t3 = _mm512_permutex2var_ps(k.t3_lo, part, k.t3_hi);
    let mant = _mm512_castsi512_ps(_mm512_ternarylogic_epi32::<AND_OR>(
        bits,
        _mm512_set1_epi32(0x007f_ffff),
        _mm512_set1_epi32(0x3f80_0000),
    ));
    let eps = _mm512_fmsub_ps(mant, t3, one);
    let poly = _mm512_fmadd_ps(_mm512_fmadd_ps(k.c2, eps, k.c1), eps, one);
    _mm512_mul_ps(_mm512_mul_ps(t1, t2), poly)
}

/// `α·p^(α−1)` in the `valid` lanes, 0 in the others.
#[inline]
#[target_feature(enable = "avx512f")]
fn alpha_pow(p: V, valid: M, k: &K) -> V {
    let mut ra = _mm512_maskz_mov_ps(valid, pow_table(p, k));
    let mut below: M = _mm512_mask_cmp_ps_mask::<_CMP_LT_OQ>(valid, p, k.p_lo);
    if below != 0 {
        // Rare (a pixel within ~1e-9 of the support's edge): scale `p` into the tables' range
        // by factors 2^32, each worth 2^(−32·(α−1)) on the power. Inline, not a call, so the
        // hot path keeps its registers.
        let (mut ps, mut scale) = (p, _mm512_set1_ps(1.0));
        let lanes = below;
        while below != 0 {
            ps = _mm512_mask_mul_ps(ps, below, ps, _mm512_set1_ps(4_294_967_296.0));
            scale = _mm512_mask_mul_ps(scale, below, scale, k.down);
            below = _mm512_mask_cmp_ps_mask::<_CMP_LT_OQ>(below, ps, k.p_lo);
        }
        ra = _mm512_mask_mul_ps(ra, lanes, pow_table(ps, k), scale);
    }
    ra
}

/// `(L, G, G < 1, L·G)` of one vector of pixels at offsets `al`, `at`: the generic kernel's
/// clamps, except that `G` is not clamped at 0. Where it would be, `L·G ≤ 0` (as `L ≥ 0`), so
/// the pixel is off the support (`L·G ≤ TINY`) and every term that uses `G` is multiplied by 0.
#[inline]
#[target_feature(enable = "avx512f")]
fn lat_long(abs_l: V, abs_t: V, k: &K) -> (V, V, M, V) {
    let one = _mm512_set1_ps(1.0);
    let lv = _mm512_max_ps(_mm512_sub_ps(k.s.c_lat, abs_t), _mm512_setzero_ps());
    let graw = _mm512_sub_ps(k.s.c_long, abs_l);
    let g_inside: M = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(graw, one);
    let gv = _mm512_min_ps(graw, one);
    (lv, gv, g_inside, _mm512_mul_ps(lv, gv))
}

/// Adds one vector of pixels (map values `m`, offsets `al`, `at`) into `acc`; the generic
/// `block`'s formulas and selects.
#[inline]
#[target_feature(enable = "avx512f")]
fn block<const GRAD: bool>(acc: &mut Acc, m: V, al: V, at: V, k: &K) {
    let abs_l = _mm512_abs_ps(al);
    let abs_t = _mm512_abs_ps(at);
    let (lv, gv, g_inside, p) = lat_long(abs_l, abs_t, k);
    let valid: M = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(p, _mm512_set1_ps(<f32 as Real>::TINY));
    let ra = alpha_pow(p, valid, k);
    let q = _mm512_mul_ps(ra, m);
    acc.cost = _mm512_fmadd_ps(q, p, acc.cost);
    if GRAD {
        let sign = _mm512_set1_epi32(i32::MIN);
        let ql = _mm512_mul_ps(q, gv);
        let qg = _mm512_maskz_mul_ps(g_inside, q, lv);
        // q·sign(a) with sign(0) = 0: the sign bit of `a` moved onto `q`, and the sums that use
        // it left alone where a = 0.
        let ql_sl = _mm512_castsi512_ps(_mm512_ternarylogic_epi32::<XOR_AND>(
            _mm512_castps_si512(ql),
            _mm512_castps_si512(at),
            sign,
        ));
        let qg_sg = _mm512_castsi512_ps(_mm512_ternarylogic_epi32::<XOR_AND>(
            _mm512_castps_si512(qg),
            _mm512_castps_si512(al),
            sign,
        ));
        // An offset within rounding of 0 is 0 (see `ZERO_OFFSET`).
        let eps = _mm512_set1_ps(ZERO_OFFSET);
        let at_nz: M = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(abs_t, eps);
        let al_nz: M = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(abs_l, eps);
        acc.ql_sl = _mm512_mask_add_ps(acc.ql_sl, at_nz, acc.ql_sl, ql_sl);
        acc.ql_sl_al = _mm512_mask3_fmadd_ps(ql_sl, al, acc.ql_sl_al, at_nz);
        acc.qg_sg = _mm512_mask_add_ps(acc.qg_sg, al_nz, acc.qg_sg, qg_sg);
        acc.qg_sg_at = _mm512_mask3_fmadd_ps(qg_sg, at, acc.qg_sg_at, al_nz);
        acc.ql_dm = _mm512_fmadd_ps(ql, _mm512_sub_ps(abs_t, k.s.half_w), acc.ql_dm);
        acc.qg_dm = _mm512_fmadd_ps(qg, _mm512_sub_ps(abs_l, k.s.half_l), acc.qg_dm);
    }
}

/// The raw sums of the kernel over one pose's support (the caller turns them into a `StepTerm`):
/// each row span in whole vectors, its remainder in one masked vector.
#[target_feature(enable = "avx512f")]
pub(in super::super) fn sums<const GRAD: bool>(
    map: &[f32],
    geom: MapGeom,
    hp: &HeatmapParams,
    pose: &[f64; 4],
    setup: &PoseSetup,
) -> Sums {
    let k = K::new(hp, setup, geom.res);
    let w = geom.width;
    let lanes = _mm512_setr_ps(
        0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0,
    );
    let step_long = _mm512_mul_ps(k.s.k_long, _mm512_set1_ps(16.0));
    let step_lat = _mm512_mul_ps(k.s.k_lat, _mm512_set1_ps(16.0));
    let mut acc = Acc::zero();
    let mut wide = [_mm512_setzero_pd(); 7];
    let mut pending = 0usize;
    let mut rows = SupportRows::new(geom.height, w, geom.res, pose, setup);
    let mut upcoming = rows.next();
    while let Some(span) = upcoming {
        // The next span's set-up is independent of this row's pixels: started first, it
        // overlaps them instead of waiting behind the inner loop's exit.
        upcoming = rows.next();
        let RowSpan {
            i,
            j0,
            j1,
            a_long,
            a_lat,
        } = span;
        let row = &map[i * w + j0..i * w + j1];
        let al0 = _mm512_set1_ps((a_long * setup.inv_long) as f32);
        let at0 = _mm512_set1_ps((a_lat * setup.inv_lat) as f32);
        // The offsets step by 16 pixels from vector to vector (one rounding per step; a row
        // is at most a few dozen vectors).
        let mut al = _mm512_fnmadd_ps(lanes, k.s.k_long, al0);
        let mut at = _mm512_fnmadd_ps(lanes, k.s.k_lat, at0);
        let mut chunks = row.chunks_exact(16);
        for chunk in &mut chunks {
            // SAFETY: `chunk` holds exactly 16 f32s; the load is unaligned.
            let m = unsafe { _mm512_loadu_ps(chunk.as_ptr()) };
            block::<GRAD>(&mut acc, m, al, at, &k);
            al = _mm512_sub_ps(al, step_long);
            at = _mm512_sub_ps(at, step_lat);
        }
        let rest = chunks.remainder();
        if !rest.is_empty() {
            let mask = ((1u32 << rest.len()) - 1) as M;
            // SAFETY: only the first `rest.len()` lanes are enabled in `mask`, and `rest` holds
            // that many f32s; masked-off lanes are neither read nor able to fault. They load as
            // 0, so their contributions are exactly 0.
            let m = unsafe { _mm512_maskz_loadu_ps(mask, rest.as_ptr()) };
            block::<GRAD>(&mut acc, m, al, at, &k);
        }
        pending += row.len().div_ceil(16);
        if pending >= FLUSH_VECTORS {
            acc.flush_into::<GRAD>(&mut wide);
            pending = 0;
        }
    }
    acc.flush_into::<GRAD>(&mut wide);
    let [cost, ql_sl, ql_dm, qg_sg, qg_dm, qg_sg_at, ql_sl_al] =
        wide.map(|w| _mm512_reduce_add_pd(w));
    // The sums weighed by a scaled offset, back in metres.
    let (inv_lat, inv_long) = (setup.inv_lat, setup.inv_long);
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
/// channels of `data` (channel-major `u8` planes of `geom`'s size) to `out`. Channels go in
/// passes of up to [`OVERLAP_GROUP`], each with its lane sums in registers; a pass computes the
/// heatmap once per vector of pixels and adds it, masked by each plane's bytes (`vptestmb`), into
/// that plane's sum. Sums are in `f32` for up to [`OVERLAP_FLUSH_ROWS`] rows, then in `f64`.
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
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

/// Rows summed in `f32` lanes by [`overlaps`] before they are added to the `f64` sums.
const OVERLAP_FLUSH_ROWS: usize = 8;

/// One pass of [`overlaps`] over the first `C` planes of `data`: adds `α·Σ_px H·[M_k ≠ 0]` to
/// `out[k]` for `k < C`.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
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
    let lanes = _mm512_setr_ps(
        0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0,
    );
    let mut acc = [_mm512_setzero_ps(); C];
    let mut rows = 0usize;
    for span in SupportRows::new(geom.height, w, geom.res, pose, setup) {
        let RowSpan {
            i,
            j0,
            j1,
            a_long,
            a_lat,
        } = span;
        let al0 = _mm512_set1_ps((a_long * setup.inv_long) as f32);
        let at0 = _mm512_set1_ps((a_lat * setup.inv_lat) as f32);
        let mut j = lanes;
        for start in (i * w + j0..i * w + j1).step_by(16) {
            let count = (i * w + j1 - start).min(16);
            let inside = ((1u32 << count) - 1) as M;
            let abs_l = _mm512_abs_ps(_mm512_fnmadd_ps(j, k.s.k_long, al0));
            let abs_t = _mm512_abs_ps(_mm512_fnmadd_ps(j, k.s.k_lat, at0));
            let (_, _, _, p) = lat_long(abs_l, abs_t, k);
            let valid = _mm512_mask_cmp_ps_mask::<_CMP_GT_OQ>(
                inside,
                p,
                _mm512_set1_ps(<f32 as Real>::TINY),
            );
            // α·H = α·p^(α−1)·p (the factor α comes off in `overlaps`), 0 past the span.
            let h = _mm512_mul_ps(alpha_pow(p, valid, k), p);
            for (a, plane) in acc.iter_mut().zip(&planes) {
                let bytes = &plane[start..start + count];
                // SAFETY: only the first `count` lanes are enabled, and `bytes` holds `count`
                // bytes; masked-off lanes are neither read nor able to fault.
                let b = unsafe { _mm_maskz_loadu_epi8(inside, bytes.as_ptr().cast()) };
                *a = _mm512_mask_add_ps(*a, _mm_test_epi8_mask(b, b), *a, h);
            }
            j = _mm512_add_ps(j, _mm512_set1_ps(16.0));
        }
        rows += 1;
        if rows.is_multiple_of(OVERLAP_FLUSH_ROWS) {
            for (a, o) in acc.iter_mut().zip(out.iter_mut()) {
                *o += hsum(*a);
                *a = _mm512_setzero_ps();
            }
        }
    }
    for (a, o) in acc.iter().zip(out.iter_mut()) {
        *o += hsum(*a);
    }
}

/// `out[j·H + i] = map[i·W + j]` for an `H × W` map: each output vector gathers 16 rows of one
/// input column (`vgatherdps`).
#[target_feature(enable = "avx512f")]
pub(in super::super) fn transpose(map: &[f32], height: usize, width: usize, out: &mut [f32]) {
    let n = height * width;
    assert!(
        map.len() == n && out.len() == n && i32::try_from(n).is_ok(),
        "transpose of a {height} × {width} map"
    );
    if n == 0 {
        return;
    }
    let rows = _mm512_mullo_epi32(
        _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
        _mm512_set1_epi32(width as i32),
    );
    for (j, column) in out.chunks_exact_mut(height).enumerate() {
        for (i0, dst) in (0..height).step_by(16).zip(column.chunks_mut(16)) {
            let lanes = ((1u32 << dst.len()) - 1) as M;
            let index = _mm512_add_epi32(rows, _mm512_set1_epi32((i0 * width + j) as i32));
            // SAFETY: enabled lane `l` reads `map[(i0 + l)·W + j]` with `i0 + l < H` and
            // `j < W`, inside `map` (`H·W` elements, indexable by i32: checked above);
            // disabled lanes read nothing. `dst` holds `popcount(lanes)` f32s.
            unsafe {
                let v =
                    _mm512_mask_i32gather_ps::<4>(_mm512_setzero_ps(), lanes, index, map.as_ptr());
                _mm512_mask_storeu_ps(dst.as_mut_ptr(), lanes, v);
            }
        }
    }
}

/// `ln x` lane-wise for normal positive `x`: `x = m·2^e` with `m ∈ [0.75, 1.5)` from
/// `getmant`/`getexp`, then `ln(1 + u)`, `u = m − 1`, as `u − u²/2 + u³·P(u)` with `P` a
/// least-squares fit of degree 4 on that range: absolute error < 1e-6.
#[inline]
#[target_feature(enable = "avx512f")]
fn ln(x: V) -> V {
    let m = _mm512_getmant_ps::<_MM_MANT_NORM_P75_1P5, _MM_MANT_SIGN_ZERO>(x);
    let e = _mm512_getexp_ps(x);
    let one = _mm512_set1_ps(1.0);
    // getmant halved mantissas ≥ 1.5 into [0.75, 1): one more power of two.
    let e = _mm512_mask_add_ps(e, _mm512_cmp_ps_mask::<_CMP_LT_OQ>(m, one), e, one);
    let u = _mm512_sub_ps(m, one);
    let u2 = _mm512_mul_ps(u, u);
    let mut p = _mm512_set1_ps(0.083_143_53);
    for c in [-0.166_770_47, 0.205_501_36, -0.250_423_97, 0.333_214_73] {
        p = _mm512_fmadd_ps(p, u, _mm512_set1_ps(c));
    }
    let y = _mm512_fmadd_ps(
        _mm512_mul_ps(u, u2),
        p,
        _mm512_mul_ps(e, _mm512_set1_ps(-2.121_944_4e-4)),
    );
    let y = _mm512_fnmadd_ps(_mm512_set1_ps(0.5), u2, y);
    _mm512_fmadd_ps(e, _mm512_set1_ps(0.693_359_4), _mm512_add_ps(u, y))
}

/// `exp y` lane-wise: `n = round(y/ln 2)`, `r = y − n·ln 2` (two-part `ln 2`), `exp r` by a
/// least-squares polynomial of degree 5 (relative error < 5e-7), scaled by `2^n` with `scalef`
/// (which under- and overflows cleanly, so no clamp).
#[inline]
#[target_feature(enable = "avx512f")]
fn exp(y: V) -> V {
    let n = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
        _mm512_mul_ps(y, _mm512_set1_ps(std::f32::consts::LOG2_E)),
    );
    let r = _mm512_fnmadd_ps(n, _mm512_set1_ps(0.693_359_4), y);
    let r = _mm512_fnmadd_ps(n, _mm512_set1_ps(-2.121_944_4e-4), r);
    let mut q = _mm512_set1_ps(8.366_396e-3);
    for c in [4.187_948_3e-2, 0.166_665_4, 0.499_992_9] {
        q = _mm512_fmadd_ps(q, r, _mm512_set1_ps(c));
    }
    let p = _mm512_fmadd_ps(
        q,
        _mm512_mul_ps(r, r),
        _mm512_add_ps(r, _mm512_set1_ps(1.0)),
    );
    _mm512_scalef_ps(p, n)
}

/// `f64` sum of the lanes.
#[inline]
#[target_feature(enable = "avx512f")]
fn hsum(v: V) -> f64 {
    let lo = _mm512_cvtps_pd(_mm512_castps512_ps256(v));
    let hi = _mm512_cvtps_pd(_mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(
        _mm512_castps_pd(v),
    )));
    _mm512_reduce_add_pd(_mm512_add_pd(lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `α·p^(α−1)` from the tables (with the below-range scaling) matches `f64` (at the `f32` `α`)
    /// to a few `f32` ulps over the whole range of `p`, for exponents below, at and above 1 and supports whose
    /// `L` peaks below and above 2.
    #[test]
    fn table_power_matches_f64() {
        if !crate::kernel::Kernel::Avx512.is_supported() {
            return;
        }
        for (alpha, b_lat) in [(1.1, 1.0), (1.3, 0.2), (0.6, 3.0), (2.5, 1.0)] {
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
            for chunk in ps.chunks(16) {
                let mut lanes = [c_lat; 16];
                lanes[..chunk.len()].copy_from_slice(chunk);
                // SAFETY: the CPU has AVX-512F (checked above); the arrays hold 16 f32s.
                let got = unsafe {
                    let k = K::new(&hp, &setup, 0.2);
                    let p = _mm512_loadu_ps(lanes.as_ptr());
                    let mut out = [0f32; 16];
                    _mm512_storeu_ps(out.as_mut_ptr(), alpha_pow(p, 0xffff, &k));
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

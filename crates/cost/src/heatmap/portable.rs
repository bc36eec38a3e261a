//! The portable build of the fused kernel for `f32` maps, the generic kernel's fast path: the
//! x86 builds' design written over `wide`'s 4-lane `f32x4`, which compiles to SSE2 on x86-64,
//! to NEON on aarch64 and to plain scalar code elsewhere. (The element-wise generic body over
//! [`Real`] stays the `f64` checking path; for `f32` it kept its lane sums in memory and took
//! the power through a full `ln` and `exp`.)
//!
//! - The offsets are stepped scaled by the heatmap's slopes, so `L` and `G` are one subtraction
//!   each, and the sums weighed by an offset are scaled back once per pose.
//! - `α·p^(α−1)` comes from one table of 128 entries per pose: `p = 2^e·m`, `m ∈ [1, 2)`, the
//!   entry of `e` (one of the 16 exponents below `L`'s maximum) and of `k`, the top three bits of
//!   `m`'s mantissa, holds `α·2^((α−1)·e)·x_k^(α−1)` (`x_k` the midpoint of that eighth of
//!   `[1, 2)`, exact from `m`'s bits), and `(1 + ε)^(α−1)`, `ε = m/x_k − 1` (one division per
//!   vector), is the AVX2 build's economised cubic. Neither SSE2 nor NEON can gather, so the four
//!   lanes' entries are fetched one by one; that is still fewer operations than the power's `ln`
//!   and `exp` polynomials, and a second table for `1/x_k` in place of the division was slower.
//!   Lanes below the table's range (pixels within ~1e-4 m of the support's edge) are scaled into
//!   it by powers of 2^16 on a rarely taken branch.
//! - Each row piece is walked in two passes, the value part (the power and the cost sum) and
//!   then the six gradient sums over the kept `(ql, qg)`, so that each loop's sums stay in the
//!   target's vector registers; they are flushed to `f64` every [`FLUSH_VECTORS`] vectors.

use super::{
    HeatmapParams, MapGeom, PoseSetup, Real, RowSpan, ScaledSupport, Sums, SupportRows,
    ZERO_OFFSET, economised_cubic,
};
use wide::bytemuck::cast;
use wide::{f32x4, u8x16, u32x4};

type V = f32x4;

/// Lanes per vector.
const LANES: usize = 4;

/// Vectors accumulated in `f32` lanes before they are added to the `f64` sums (bounds the
/// rounding error of long sums: at most 64 products per lane).
const FLUSH_VECTORS: usize = 64;

/// Vectors of a row per piece of [`sums`]' two passes.
const CHUNK: usize = 32;

/// Exponents the power table covers (below and at the top one of `L`'s maximum).
const EXPONENTS: usize = 16;

/// Mantissa parts per exponent: the top three bits of the mantissa.
const PARTS: usize = 8;

/// Per-pose constants and the power table.
struct K {
    /// The support in the scaled offsets the kernel steps.
    s: ScaledSupport<V>,
    /// `α·2^((α−1)·e)·x_k^(α−1)` at index `(b − b_lo)·8 + k` for the biased exponent `b` of `p`
    /// and its mantissa part `k` (`x_k` the midpoint of that eighth of `[1, 2)`).
    table: [f32; EXPONENTS * PARTS],
    /// `b_lo·8`: subtracted from `p`'s bits shifted right by 20 to index [`K::table`].
    base: u32x4,
    /// Coefficients of `(1 + ε)^(α−1) ≈ c0 + c1·ε + c2·ε² + c3·ε³` ([`economised_cubic`]).
    c0: V,
    c1: V,
    c2: V,
    c3: V,
    /// The smallest `p` the table covers.
    p_lo: V,
    /// `2^(−16·(α−1))`: the power's factor for `p` scaled up by `2^16`.
    down: V,
}

impl K {
    fn new(hp: &HeatmapParams, setup: &PoseSetup, res: f64) -> Self {
        let set = |x: f64| V::splat(x as f32);
        let c_lat = (setup.d_lat * setup.inv_lat) as f32;
        let alpha = hp.alpha as f32;
        let beta = (alpha - 1.0) as f64;
        // p = L·G ≤ c_lat < 2^(e_top + 1): the table covers biased exponents b_lo ..= b_top.
        let b_top = (c_lat.to_bits() >> 23) as i32;
        let b_lo = b_top - (EXPONENTS as i32 - 1);
        // α·2^((α−1)·e) for the table's exponents, by steps of 2^(α−1) in `f64` (16 roundings of
        // 1e-16 each), then times each part's `x_k^(α−1)`.
        let mut table = [0.0; EXPONENTS * PARTS];
        let parts: [f64; PARTS] =
            std::array::from_fn(|part| (1.0 + (part as f64 + 0.5) / PARTS as f64).powf(beta));
        let step = beta.exp2();
        let mut scale = alpha as f64 * (beta * (b_lo - 127) as f64).exp2();
        for entries in table.chunks_exact_mut(PARTS) {
            for (entry, &x_pow) in entries.iter_mut().zip(&parts) {
                *entry = (scale * x_pow) as f32;
            }
            scale *= step;
        }
        let [c0, c1, c2, c3] = economised_cubic(beta);
        Self {
            s: ScaledSupport::new(hp, setup, res, set),
            table,
            base: u32x4::splat((b_lo as u32) << 3),
            c0: set(c0),
            c1: set(c1),
            c2: set(c2),
            c3: set(c3),
            p_lo: V::splat(f32::from_bits((b_lo as u32) << 23)),
            down: set((-16.0 * beta).exp2()),
        }
    }
}

/// `α·p^(α−1)·m` from the table, for `p` in `[p_lo, 2^(e_top + 1))` (other lanes get a value
/// of some other entry: finite, and masked off by the caller).
#[inline(always)]
fn pow_table(p: V, m: V, k: &K) -> V {
    let one = V::splat(1.0);
    let bits = p.to_bits();
    // Masked to the table's size, so that lanes outside its range read some entry.
    let shifted: u32x4 = bits >> 20;
    let index = (shifted - k.base) & u32x4::splat((EXPONENTS * PARTS - 1) as u32);
    let t = V::from(index.to_array().map(|i| k.table[i as usize]));
    let mant_bits = (bits & u32x4::splat(0x007f_ffff)) | u32x4::splat(0x3f80_0000);
    let mant = V::from_bits(mant_bits);
    // The midpoint x_k = 1 + k/8 + 1/16 of the mantissa's eighth, exact.
    let mid = V::from_bits(mant_bits & u32x4::splat(0xfff0_0000)) + V::splat(1.0 / 16.0);
    let eps = mant / mid - one;
    let eps2 = eps * eps;
    let low = k.c1.mul_add(eps, k.c0);
    let high = k.c3.mul_add(eps, k.c2);
    let poly = high.mul_add(eps2, low);
    poly * (t * m)
}

/// `α·p^(α−1)·m` in the `valid` lanes (all-ones masks), 0 in the others.
#[inline(always)]
fn alpha_pow(p: V, m: V, valid: V, k: &K) -> V {
    let ra = pow_table(p, m, k) & valid;
    let mut below = p.simd_lt(k.p_lo) & valid;
    if !below.any() {
        return ra;
    }
    // Rare: scale `p` into the table's range by factors 2^16, each worth 2^(−16·(α−1)).
    let (mut ps, mut scale) = (p, m);
    let lanes = below;
    while below.any() {
        ps = below.select(ps * V::splat(65_536.0), ps);
        scale = below.select(scale * k.down, scale);
        below &= ps.simd_lt(k.p_lo);
    }
    lanes.select(pow_table(ps, scale, k), ra)
}

/// `q·sign(a)` lane-wise with `sign(0) = 0`: `q` with `a`'s sign bit moved onto it, 0 where
/// `|a|` is within rounding of 0 ([`ZERO_OFFSET`]).
#[inline(always)]
fn times_sign(q: V, a: V) -> V {
    let sign = V::splat(-0.0);
    let flipped = q ^ (a & sign);
    flipped & a.abs().simd_gt(V::splat(ZERO_OFFSET))
}

type Acc = super::Acc<V>;

impl Acc {
    fn zero() -> Self {
        Self::filled(V::ZERO)
    }

    /// Adds the lanes into the `f64` sums and zeroes them.
    fn flush_into<const GRAD: bool>(&mut self, wide: &mut [f64; 7]) {
        for (w, v) in wide.iter_mut().zip(self.lanes()).take(Self::used::<GRAD>()) {
            *w += v.to_array().iter().map(|&x| x as f64).sum::<f64>();
        }
        *self = Self::zero();
    }
}

/// `(L, G, G < 1, L·G)` of one vector of pixels at scaled offsets `al`, `at`, `G` not clamped at
/// 0: where it would be, `L·G ≤ 0` (as `L ≥ 0`) and the pixel is off the support.
#[inline(always)]
fn lat_long(al: V, at: V, k: &K) -> (V, V, V, V) {
    let one = V::splat(1.0);
    let lv = (k.s.c_lat - at.abs()).fast_max(V::ZERO);
    let graw = k.s.c_long - al.abs();
    let gv = graw.fast_min(one);
    (lv, gv, graw.simd_lt(one), lv * gv)
}

/// The value part of one vector of pixels (map values `m`, scaled offsets `al`, `at`): adds
/// `α·H·M` into `cost` and returns `(ql, qg)`, the products of `α·p^(α−1)·M` with `G` and
/// (inside `G`'s slope) `L` that the gradient sums weigh.
#[inline(always)]
fn value_block(cost: &mut V, m: V, al: V, at: V, k: &K) -> (V, V) {
    let (lv, gv, g_inside, p) = lat_long(al, at, k);
    let valid = p.simd_gt(V::splat(<f32 as Real>::TINY));
    let q = alpha_pow(p, m, valid, k);
    *cost = q.mul_add(p, *cost);
    (q * gv, (q * lv) & g_inside)
}

/// The gradient part of one vector of pixels: adds `ql`, `qg` (from [`value_block`]) with their
/// sign transfers and lever arms at scaled offsets `al`, `at` into the six gradient sums.
#[inline(always)]
fn grad_block(acc: &mut Acc, ql: V, qg: V, al: V, at: V, k: &K) {
    let ql_sl = times_sign(ql, at);
    let qg_sg = times_sign(qg, al);
    acc.ql_sl += ql_sl;
    acc.ql_sl_al = ql_sl.mul_add(al, acc.ql_sl_al);
    acc.qg_sg += qg_sg;
    acc.qg_sg_at = qg_sg.mul_add(at, acc.qg_sg_at);
    acc.ql_dm = ql.mul_add(at.abs() - k.s.half_w, acc.ql_dm);
    acc.qg_dm = qg.mul_add(al.abs() - k.s.half_l, acc.qg_dm);
}

/// The lane indices `0, 1, 2, 3`.
#[inline(always)]
fn lane_index() -> V {
    V::from([0.0, 1.0, 2.0, 3.0])
}

/// The scaled offsets of the first vector of a row span whose first pixel has offsets `(a_long,
/// a_lat)`.
#[inline(always)]
fn span_offsets((a_long, a_lat): (f64, f64), setup: &PoseSetup, k: &K) -> (V, V) {
    let (l0, t0) = (
        (a_long * setup.inv_long) as f32,
        (a_lat * setup.inv_lat) as f32,
    );
    (
        lane_index().mul_neg_add(k.s.k_long, V::splat(l0)),
        lane_index().mul_neg_add(k.s.k_lat, V::splat(t0)),
    )
}

/// Adds the whole vectors of `piece` (a multiple of 4 pixels, at most `CHUNK` vectors) to `acc`,
/// their offsets starting at `al`, `at`, in two passes; returns the offsets of the vector after
/// the piece.
#[inline(always)]
fn piece_sums<const GRAD: bool>(
    acc: &mut Acc,
    kept: &mut [(V, V); CHUNK],
    piece: &[f32],
    (al, at): (V, V),
    k: &K,
) -> (V, V) {
    let step_long = k.s.k_long * V::splat(LANES as f32);
    let step_lat = k.s.k_lat * V::splat(LANES as f32);
    let (mut al_v, mut at_v) = (al, at);
    let mut cost = acc.cost;
    for (chunk, slot) in piece.chunks_exact(LANES).zip(kept.iter_mut()) {
        let m = V::from(<[f32; LANES]>::try_from(chunk).expect("a whole vector"));
        let pair = value_block(&mut cost, m, al_v, at_v, k);
        if GRAD {
            *slot = pair;
        }
        al_v -= step_long;
        at_v -= step_lat;
    }
    acc.cost = cost;
    if GRAD {
        let vectors = piece.len() / LANES;
        let (mut al_g, mut at_g) = (al, at);
        let mut sums = *acc;
        for &(ql, qg) in &kept[..vectors.min(CHUNK)] {
            grad_block(&mut sums, ql, qg, al_g, at_g, k);
            al_g -= step_long;
            at_g -= step_lat;
        }
        *acc = sums;
    }
    (al_v, at_v)
}

/// The raw sums of the kernel over one pose's support (the caller turns them into a
/// `StepTerm`): each row span in whole vectors, its remainder in one zero-padded vector.
pub(super) fn sums<const GRAD: bool>(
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
    let mut wide = [0.0; 7];
    let mut pending = 0usize;
    let mut kept = [(V::ZERO, V::ZERO); CHUNK];
    for span in SupportRows::new(geom.height, w, geom.res, pose, setup) {
        let RowSpan {
            i,
            j0,
            j1,
            a_long,
            a_lat,
        } = span;
        let row = &map[i * w + j0..i * w + j1];
        let mut offsets = span_offsets((a_long, a_lat), setup, &k);
        let mut pieces = row.chunks_exact(LANES * CHUNK);
        for piece in &mut pieces {
            offsets = piece_sums::<GRAD>(&mut acc, &mut kept, piece, offsets, &k);
        }
        let piece = pieces.remainder();
        let whole = piece.len() / LANES * LANES;
        offsets = piece_sums::<GRAD>(&mut acc, &mut kept, &piece[..whole], offsets, &k);
        let tail = &piece[whole..];
        if !tail.is_empty() {
            // Padded with zero map values, whose terms are exactly 0.
            let mut m = [0.0; LANES];
            m[..tail.len()].copy_from_slice(tail);
            let (al, at) = offsets;
            let (ql, qg) = value_block(&mut acc.cost, V::from(m), al, at, &k);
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
    acc.flush_into::<GRAD>(&mut wide);
    let [cost, ql_sl, ql_dm, qg_sg, qg_dm, qg_sg_at, ql_sl_al] = wide;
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
/// channels of `data` (channel-major `u8` planes of `geom`'s size) to `out`: per row span, `α·H`
/// of its pixels into `heat` with the kernel's power, then one masked sum per channel (in `f32`
/// per row, in `f64` across rows).
pub(crate) fn overlaps(
    data: &[u8],
    geom: MapGeom,
    hp: &HeatmapParams,
    pose: &[f64; 4],
    setup: &PoseSetup,
    out: &mut [f64],
    heat: &mut Vec<f32>,
) {
    let (w, n) = (geom.width, geom.height * geom.width);
    assert!(data.len() >= out.len() * n, "fewer planes than channels");
    let k = K::new(hp, setup, geom.res);
    let one = V::splat(1.0);
    let step_long = k.s.k_long * V::splat(LANES as f32);
    let step_lat = k.s.k_lat * V::splat(LANES as f32);
    let inv_alpha = 1.0 / hp.alpha as f32 as f64;
    for span in SupportRows::new(geom.height, w, geom.res, pose, setup) {
        let RowSpan {
            i,
            j0,
            j1,
            a_long,
            a_lat,
        } = span;
        let len = j1 - j0;
        let (mut al, mut at) = span_offsets((a_long, a_lat), setup, &k);
        heat.clear();
        heat.resize(len.div_ceil(LANES) * LANES, 0.0);
        for (c, lanes) in heat.chunks_exact_mut(LANES).enumerate() {
            let inside = lane_index().simd_lt(V::splat((len - c * LANES) as f32));
            let (_, _, _, p) = lat_long(al, at, &k);
            let valid = p.simd_gt(V::splat(<f32 as Real>::TINY)) & inside;
            // α·H = α·p^(α−1)·p (the factor α comes off below), 0 past the span.
            let h = alpha_pow(p, one, valid, &k) * p;
            lanes.copy_from_slice(&h.to_array());
            al -= step_long;
            at -= step_lat;
        }
        let base = i * w + j0;
        for (plane, o) in data.chunks_exact(n).zip(out.iter_mut()) {
            let mut acc = V::ZERO;
            for (c, h) in heat.chunks_exact(LANES).enumerate() {
                let start = base + c * LANES;
                // Four bytes from `start` (past the span they meet H = 0); the plane's last few
                // pixels through a copy.
                let bytes: [u8; LANES] = match plane.get(start..start + LANES) {
                    Some(b) => b.try_into().expect("four bytes"),
                    None => {
                        let mut b = [0u8; LANES];
                        b[..n - start].copy_from_slice(&plane[start..]);
                        b
                    }
                };
                let on = u32x4::from(bytes.map(u32::from)).simd_ne(u32x4::ZERO);
                acc += V::from(<[f32; LANES]>::try_from(h).expect("a whole vector"))
                    & V::from_bits(on);
            }
            *o += acc.to_array().iter().map(|&x| x as f64).sum::<f64>() * inv_alpha;
        }
    }
}

/// Pixels of [`combine`]'s vectors: one vector of bytes per channel.
const COMBINE_PIXELS: usize = 16;

/// `map[px] = Σ_k w_k·[plane_k(px) ≠ 0]` for `f32` maps, 16 pixels at a time: every channel's
/// weight is added into four vectors of sums under its bytes' mask before they are stored, in the
/// channels' order (so the sums round as the generic code's do).
pub(crate) fn combine(planes: &[&[u8]], weights: &[f32], map: &mut [f32]) {
    let n = map.len();
    for (start, out) in (0..n)
        .step_by(COMBINE_PIXELS)
        .zip(map.chunks_mut(COMBINE_PIXELS))
    {
        let mut acc = [V::ZERO; 4];
        for (plane, &wk) in planes.iter().zip(weights) {
            let bytes = &plane[start..start + out.len()];
            let mut block = [0u8; COMBINE_PIXELS];
            block[..bytes.len()].copy_from_slice(bytes);
            let on = !u8x16::from(block).simd_eq(u8x16::ZERO);
            // Each byte's mask widened to its pixel's 32-bit lane by two self-interleavings.
            let (lo, hi) = (u8x16::unpack_low(on, on), u8x16::unpack_high(on, on));
            let lanes = [
                u8x16::unpack_low(lo, lo),
                u8x16::unpack_high(lo, lo),
                u8x16::unpack_low(hi, hi),
                u8x16::unpack_high(hi, hi),
            ];
            let w = V::splat(wk);
            for (a, mask) in acc.iter_mut().zip(lanes) {
                *a += V::from_bits(cast::<u8x16, u32x4>(mask)) & w;
            }
        }
        let sums: [f32; COMBINE_PIXELS] = cast(acc);
        out.copy_from_slice(&sums[..out.len()]);
    }
}

/// `out[j·H + i] = src[i·W + j]` for an `H × W` `f32` map: 4 × 4 blocks transposed in
/// registers, the edges past the last whole block element by element.
pub(crate) fn transpose(src: &[f32], height: usize, width: usize, out: &mut [f32]) {
    let n = height * width;
    assert!(
        src.len() >= n && out.len() >= n,
        "transpose of a {height} × {width} map"
    );
    let (h4, w4) = (height / LANES * LANES, width / LANES * LANES);
    for i0 in (0..h4).step_by(LANES) {
        for j0 in (0..w4).step_by(LANES) {
            let rows: [V; LANES] = std::array::from_fn(|r| {
                let at = (i0 + r) * width + j0;
                V::from(<[f32; LANES]>::try_from(&src[at..at + LANES]).expect("four values"))
            });
            for (c, col) in V::transpose(rows).into_iter().enumerate() {
                let at = (j0 + c) * height + i0;
                out[at..at + LANES].copy_from_slice(&col.to_array());
            }
        }
        for i in i0..i0 + LANES {
            for j in w4..width {
                out[j * height + i] = src[i * width + j];
            }
        }
    }
    for i in h4..height {
        for j in 0..width {
            out[j * height + i] = src[i * width + j];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `α·p^(α−1)` from the table (with the below-range scaling) matches `f64` (at the `f32` `α`)
    /// to a few `f32` ulps over the whole range of `p`, for exponents below, at and above 1 and
    /// supports whose `L` peaks below and above 2.
    #[test]
    fn table_power_matches_f64() {
        for (alpha, b_lat) in [(1.1, 1.0), (1.3, 0.2), (0.6, 3.0), (2.5, 1.0), (0.5, 1.0)] {
            let hp = HeatmapParams {
                alpha,
                b_lat,
                ..HeatmapParams::default()
            };
            let setup = PoseSetup::new(&hp, 0.3, 4.0);
            let k = K::new(&hp, &setup, 0.2);
            let c_lat = (setup.d_lat * setup.inv_lat) as f32;
            let ps: Vec<f32> = (0..=4000)
                .map(|i| (1e-30f64 * (c_lat as f64 / 1e-30).powf(i as f64 / 4000.0)) as f32)
                .map(|p| p.min(c_lat))
                .collect();
            let a32 = alpha as f32 as f64;
            for chunk in ps.chunks(LANES) {
                let mut lanes = [c_lat; LANES];
                lanes[..chunk.len()].copy_from_slice(chunk);
                let all = V::from_bits(u32x4::splat(u32::MAX));
                let got = alpha_pow(V::from(lanes), V::splat(1.0), all, &k).to_array();
                for (p, g) in lanes.iter().zip(got) {
                    let want = a32 * (*p as f64).powf(a32 - 1.0);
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

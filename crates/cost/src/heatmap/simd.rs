//! Hand-vectorised `f32` builds of the fused kernel for x86-64: AVX2 + FMA (8 lanes per `__m256`,
//! here) and AVX-512 (16 lanes per `__m512`, in [`avx512`], with a table-driven power). Both use
//! the generic kernel's formulas, subgradients and row spans, and walk each span in whole vectors
//! plus one partial one. The seven lane sums stay in registers and are flushed to `f64` every few
//! rows. (The auto-vectorised generic code kept its lane sums in memory, behind masked stores.)

/// Channels per pass of the breakdown's passes (`overlaps`): the BEV's twelve, so a frame takes
/// one pass, each pass keeping one lane sum per channel in registers.
const OVERLAP_GROUP: usize = 12;

/// The breakdown's passes over `channels` channels, as `(first channel, width)`: passes of
/// [`OVERLAP_GROUP`], then of 4, then of 1 (the widths the passes are compiled for).
fn channel_passes(channels: usize) -> impl Iterator<Item = (usize, usize)> {
    let mut first = 0;
    std::iter::from_fn(move || {
        let left = channels - first;
        let width = [OVERLAP_GROUP, 4, 1].into_iter().find(|&w| w <= left)?;
        first += width;
        Some((first - width, width))
    })
}

/// The kernel body over the primitives of the enclosing module: `V` (vector), `M` (lane mask),
/// `I` (integer vector), `LANES`, and the `#[target_feature]` string `$feat` (written over
/// primitives; the AVX2 build is its one user since AVX-512 got its own body).
macro_rules! simd_kernel {
    ($feat:tt) => {
        use super::super::{
            FLUSH_ROWS, HeatmapParams, MapGeom, PoseSetup, Real, RowSpan, Sums, SupportRows,
        };

        /// `q·sign(a)` lane-wise with `sign(0) = 0`: `q` with its sign flipped where `a < 0`.
        #[inline]
        #[target_feature(enable = $feat)]
        fn times_sign(q: V, a: V) -> V {
            let flipped = from_bits(xor_i(to_bits(q), and_i(to_bits(a), splat_i(i32::MIN))));
            and_m(flipped, ne(a, zero()))
        }

        /// The seven lane sums of [`Sums`], in registers.
        #[derive(Clone, Copy)]
        struct Acc {
            cost: V,
            ql_sl: V,
            ql_dm: V,
            qg_sg: V,
            qg_dm: V,
            qg_sg_at: V,
            ql_sl_al: V,
        }

        impl Acc {
            #[inline]
            #[target_feature(enable = $feat)]
            fn zero() -> Self {
                let z = zero();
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

            #[inline]
            #[target_feature(enable = $feat)]
            fn flush_into<const GRAD: bool>(&mut self, s: &mut Sums) {
                s.cost += hsum(self.cost);
                if GRAD {
                    s.ql_sl += hsum(self.ql_sl);
                    s.ql_dm += hsum(self.ql_dm);
                    s.qg_sg += hsum(self.qg_sg);
                    s.qg_dm += hsum(self.qg_dm);
                    s.qg_sg_at += hsum(self.qg_sg_at);
                    s.ql_sl_al += hsum(self.ql_sl_al);
                }
                *self = Self::zero();
            }
        }

        /// Per-pose constants, broadcast.
        #[derive(Clone, Copy)]
        struct K {
            d_lat: V,
            d_long: V,
            inv_lat: V,
            inv_long: V,
            alpha: V,
            alpha_m1: V,
            k_long: V,
            k_lat: V,
            half_w: V,
            half_l: V,
        }

        /// Adds one vector of pixels (map values `m`, offsets `j` from the span start) into `acc`;
        /// the same formulas and selects as the generic `block`.
        #[inline]
        #[target_feature(enable = $feat)]
        fn block<const GRAD: bool>(acc: &mut Acc, m: V, j: V, al0: V, at0: V, k: &K) {
            let one = splat(1.0);
            let al = fnmadd(j, k.k_long, al0);
            let at = fnmadd(j, k.k_lat, at0);
            let abs_l = abs(al);
            let abs_t = abs(at);
            let lv = max(mul(sub(k.d_lat, abs_t), k.inv_lat), zero());
            let graw = mul(sub(k.d_long, abs_l), k.inv_long);
            let g_sat = ge(graw, one);
            let gv = min(max(graw, zero()), one);
            let p = mul(lv, gv);
            let valid = gt(p, splat(<f32 as Real>::TINY));
            let ps = select(valid, p, one);
            // r = p^(α−1), H = p·r, both 0 off the support.
            let r = and_m(exp(mul(k.alpha_m1, ln(ps))), valid);
            let h = mul(ps, r);
            acc.cost = fmadd(m, h, acc.cost);
            if GRAD {
                let q = mul(mul(k.alpha, r), m);
                let ql = mul(q, gv);
                let qg = andnot_m(mul(q, lv), g_sat);
                let ql_sl = times_sign(ql, at);
                let qg_sg = times_sign(qg, al);
                acc.ql_sl = add(acc.ql_sl, ql_sl);
                acc.ql_dm = fmadd(ql, sub(abs_t, k.half_w), acc.ql_dm);
                acc.qg_sg = add(acc.qg_sg, qg_sg);
                acc.qg_dm = fmadd(qg, sub(abs_l, k.half_l), acc.qg_dm);
                acc.qg_sg_at = fmadd(qg_sg, at, acc.qg_sg_at);
                acc.ql_sl_al = fmadd(ql_sl, al, acc.ql_sl_al);
            }
        }

        impl K {
            #[inline]
            #[target_feature(enable = $feat)]
            fn new(hp: &HeatmapParams, setup: &PoseSetup, res: f64) -> Self {
                let set = |x: f64| splat(x as f32);
                Self {
                    d_lat: set(setup.d_lat),
                    d_long: set(setup.d_long),
                    inv_lat: set(setup.inv_lat),
                    inv_long: set(setup.inv_long),
                    alpha: set(hp.alpha),
                    alpha_m1: splat(hp.alpha as f32 - 1.0),
                    k_long: set(setup.sin * res),
                    k_lat: set(setup.cos * res),
                    half_w: set(hp.width / 2.0),
                    half_l: set(hp.length / 2.0),
                }
            }
        }
    };
}

/// The row-by-row driver over `simd_kernel`'s `block`: each row span in whole vectors, its
/// remainder in one partially loaded vector.
macro_rules! simd_rows {
    ($feat:tt) => {
        /// The raw sums of the kernel over one pose's support (the caller turns them into a
        /// `StepTerm`).
        #[target_feature(enable = $feat)]
        pub(in super::super) fn sums<const GRAD: bool>(
            map: &[f32],
            geom: MapGeom,
            hp: &HeatmapParams,
            pose: &[f64; 4],
            setup: &PoseSetup,
        ) -> Sums {
            let set = |x: f64| splat(x as f32);
            let k = K::new(hp, setup, geom.res);
            let w = geom.width;
            let mut sums = Sums::default();
            let mut acc = Acc::zero();
            let mut rows = 0usize;
            let step = splat(LANES as f32);
            let mut spans = SupportRows::new(geom.height, w, geom.res, pose, setup);
            let mut upcoming = spans.next();
            while let Some(span) = upcoming {
                // The next span's set-up first, so that it overlaps this row's pixels.
                upcoming = spans.next();
                let RowSpan {
                    i,
                    j0,
                    j1,
                    a_long,
                    a_lat,
                } = span;
                let row = &map[i * w + j0..i * w + j1];
                let al0 = set(a_long);
                let at0 = set(a_lat);
                let mut chunks = row.chunks_exact(LANES);
                let mut j = lane_index();
                for chunk in &mut chunks {
                    block::<GRAD>(&mut acc, load(chunk), j, al0, at0, &k);
                    j = add(j, step);
                }
                let rest = chunks.remainder();
                if !rest.is_empty() {
                    // Zero map values past the span: their contributions are exactly 0.
                    block::<GRAD>(&mut acc, load_partial(rest), j, al0, at0, &k);
                }
                rows += 1;
                if rows.is_multiple_of(FLUSH_ROWS) {
                    acc.flush_into::<GRAD>(&mut sums);
                }
            }
            acc.flush_into::<GRAD>(&mut sums);
            sums
        }
    };
}

/// AVX2 + FMA primitives (8 lanes; masks are all-ones/all-zeros lanes of a `__m256`).
pub(crate) mod avx2 {
    use std::arch::x86_64::*;

    type V = __m256;
    type M = __m256;
    type I = __m256i;
    const LANES: usize = 8;

    simd_kernel!("avx2,fma");
    simd_rows!("avx2,fma");

    /// Adds the raw overlaps `Σ_px H·[M_k ≠ 0]` of one pose with each of the first `out.len()`
    /// channels of `data` (channel-major `u8` planes of `geom`'s size) to `out`: the AVX2 form
    /// of the AVX-512 build's pass (channels in passes of up to 12, the heatmap once per vector,
    /// one byte-mask and add per channel, sums in `f32` for up to `FLUSH_ROWS` rows).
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
                super::OVERLAP_GROUP => {
                    overlap_pass::<{ super::OVERLAP_GROUP }>(planes, geom, pose, setup, &k, sums)
                }
                4 => overlap_pass::<4>(planes, geom, pose, setup, &k, sums),
                _ => overlap_pass::<1>(planes, geom, pose, setup, &k, sums),
            }
        }
    }

    /// One pass of [`overlaps`] over the first `C` planes of `data`.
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
        let one = splat(1.0);
        let mut acc = [zero(); C];
        let mut rows = 0usize;
        for span in SupportRows::new(geom.height, w, geom.res, pose, setup) {
            let RowSpan {
                i,
                j0,
                j1,
                a_long,
                a_lat,
            } = span;
            let (al0, at0) = (splat(a_long as f32), splat(a_lat as f32));
            let mut j = lane_index();
            for start in (i * w + j0..i * w + j1).step_by(LANES) {
                let count = (i * w + j1 - start).min(LANES);
                let inside = gt(splat(count as f32), lane_index());
                let abs_l = abs(fnmadd(j, k.k_long, al0));
                let abs_t = abs(fnmadd(j, k.k_lat, at0));
                let lv = max(mul(sub(k.d_lat, abs_t), k.inv_lat), zero());
                let gv = min(max(mul(sub(k.d_long, abs_l), k.inv_long), zero()), one);
                let p = mul(lv, gv);
                let valid = gt(p, splat(<f32 as Real>::TINY));
                let ps = select(valid, p, one);
                // H = p·p^(α−1), 0 off the support and past the span.
                let h = and_m(
                    mul(ps, exp(mul(k.alpha_m1, ln(ps)))),
                    _mm256_and_ps(valid, inside),
                );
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
                    *a = add(*a, _mm256_and_ps(h, on));
                }
                j = add(j, splat(LANES as f32));
            }
            rows += 1;
            if rows.is_multiple_of(FLUSH_ROWS) {
                for (a, o) in acc.iter_mut().zip(out.iter_mut()) {
                    *o += hsum(*a);
                    *a = zero();
                }
            }
        }
        for (a, o) in acc.iter().zip(out.iter_mut()) {
            *o += hsum(*a);
        }
    }

    /// `ln x` lane-wise for normal positive `x`: the vector form of
    /// [`super::super::fast_ln_f32`] with a shorter polynomial (a least-squares fit of degree
    /// 7 in all), absolute error < 1e-6. The kernel only needs `(α − 1)·ln p`, whose error then
    /// stays near `(α − 1)·1e-6` relative in `p^(α−1)`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn ln(x: V) -> V {
        let bits = to_bits(x);
        let e = sub_i(srli23(bits), splat_i(127));
        let m = from_bits(or_i(
            and_i(bits, splat_i(0x007f_ffff)),
            splat_i(0x3f80_0000),
        ));
        let big = gt(m, splat(std::f32::consts::SQRT_2));
        let m = select(big, mul(m, splat(0.5)), m);
        let e = add(cvt(e), and_m(splat(1.0), big));
        let u = sub(m, splat(1.0));
        let u2 = mul(u, u);
        let mut p = splat(0.111_671_05);
        for c in [-0.182_494_45, 0.205_381_26, -0.249_557_8, 0.333_162_2] {
            p = fmadd(p, u, splat(c));
        }
        let y = fmadd(mul(u, u2), p, mul(e, splat(-2.121_944_4e-4)));
        let y = fnmadd(splat(0.5), u2, y);
        fmadd(e, splat(0.693_359_4), add(u, y))
    }

    /// `exp y` lane-wise for `y` in `[-87, 88]` (clamped): the vector form of
    /// [`super::super::fast_exp_f32`] with a shorter polynomial (a least-squares fit of degree
    /// 5), relative error < 5e-7.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn exp(y: V) -> V {
        const MAGIC: f32 = 12_582_912.0;
        let y = min(max(y, splat(-87.0)), splat(88.0));
        let t = fmadd(y, splat(std::f32::consts::LOG2_E), splat(MAGIC));
        let n = sub(t, splat(MAGIC));
        let ni = sub_i(to_bits(t), splat_i(MAGIC.to_bits() as i32));
        let r = fnmadd(n, splat(0.693_359_4), y);
        let r = fnmadd(n, splat(-2.121_944_4e-4), r);
        let mut q = splat(8.366_396e-3);
        for c in [4.187_948_3e-2, 0.166_665_4, 0.499_992_9] {
            q = fmadd(q, r, splat(c));
        }
        let p = fmadd(q, mul(r, r), add(r, splat(1.0)));
        mul(p, from_bits(slli23(add_i(ni, splat_i(127)))))
    }

    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn splat(x: f32) -> V {
        _mm256_set1_ps(x)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn splat_i(x: i32) -> I {
        _mm256_set1_epi32(x)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn zero() -> V {
        _mm256_setzero_ps()
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn lane_index() -> V {
        _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn load(s: &[f32]) -> V {
        assert!(s.len() >= LANES, "vector load past the slice");
        // SAFETY: `s` holds at least `LANES` f32s (checked); the load is unaligned.
        unsafe { _mm256_loadu_ps(s.as_ptr()) }
    }
    /// The first `s.len() < LANES` lanes from `s`, the rest 0.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn load_partial(s: &[f32]) -> V {
        assert!(s.len() < LANES, "partial load of a full vector");
        let n = s.len() as i32;
        let mask = _mm256_cmpgt_epi32(
            _mm256_set1_epi32(n),
            _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
        );
        // SAFETY: only lanes `< s.len()` are enabled in `mask`; the others are neither read nor
        // able to fault.
        unsafe { _mm256_maskload_ps(s.as_ptr(), mask) }
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn add(a: V, b: V) -> V {
        _mm256_add_ps(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn sub(a: V, b: V) -> V {
        _mm256_sub_ps(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn mul(a: V, b: V) -> V {
        _mm256_mul_ps(a, b)
    }
    /// `a·b + c`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn fmadd(a: V, b: V, c: V) -> V {
        _mm256_fmadd_ps(a, b, c)
    }
    /// `c − a·b`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn fnmadd(a: V, b: V, c: V) -> V {
        _mm256_fnmadd_ps(a, b, c)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn min(a: V, b: V) -> V {
        _mm256_min_ps(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn max(a: V, b: V) -> V {
        _mm256_max_ps(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn abs(a: V) -> V {
        _mm256_and_ps(a, _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff)))
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn gt(a: V, b: V) -> M {
        _mm256_cmp_ps::<_CMP_GT_OQ>(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn ge(a: V, b: V) -> M {
        _mm256_cmp_ps::<_CMP_GE_OQ>(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn ne(a: V, b: V) -> M {
        _mm256_cmp_ps::<_CMP_NEQ_OQ>(a, b)
    }
    /// `m ? a : b` per lane.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn select(m: M, a: V, b: V) -> V {
        _mm256_blendv_ps(b, a, m)
    }
    /// `m ? a : 0` per lane.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn and_m(a: V, m: M) -> V {
        _mm256_and_ps(a, m)
    }
    /// `m ? 0 : a` per lane.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn andnot_m(a: V, m: M) -> V {
        _mm256_andnot_ps(m, a)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn to_bits(a: V) -> I {
        _mm256_castps_si256(a)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn from_bits(a: I) -> V {
        _mm256_castsi256_ps(a)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn cvt(a: I) -> V {
        _mm256_cvtepi32_ps(a)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn and_i(a: I, b: I) -> I {
        _mm256_and_si256(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn xor_i(a: I, b: I) -> I {
        _mm256_xor_si256(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn or_i(a: I, b: I) -> I {
        _mm256_or_si256(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn add_i(a: I, b: I) -> I {
        _mm256_add_epi32(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn sub_i(a: I, b: I) -> I {
        _mm256_sub_epi32(a, b)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn srli23(a: I) -> I {
        _mm256_srli_epi32::<23>(a)
    }
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn slli23(a: I) -> I {
        _mm256_slli_epi32::<23>(a)
    }
    /// `f64` sum of the lanes.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn hsum(v: V) -> f64 {
        let s = _mm256_add_pd(
            _mm256_cvtps_pd(_mm256_castps256_ps128(v)),
            _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(v)),
        );
        let s2 = _mm_add_pd(_mm256_castpd256_pd128(s), _mm256_extractf128_pd::<1>(s));
        _mm_cvtsd_f64(_mm_add_sd(s2, _mm_unpackhi_pd(s2, s2)))
    }
}

/// AVX-512 build (16 lanes), with its own per-pixel body: a table-driven `p^(α−1)` and masked ops.
pub(crate) mod avx512;

//! Hand-vectorised `f32` builds of the fused kernel for x86-64: AVX2 + FMA (8 lanes per
//! `__m256`, in [`avx2`]) and AVX-512 (16 lanes per `__m512`, in [`avx512`]), both with a
//! table-driven power. Both use the generic kernel's formulas, subgradients and row spans, and
//! walk each span in whole vectors plus one partial one. The seven lane sums stay in registers
//! and are flushed to `f64` every few dozen vectors; the portable build (`super::portable`) is the
//! same design over 4-lane vectors. [`crate::kernel::Kernel`] picks the build.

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

/// The seven lane sums of the kernel's `Sums` in registers of vector type `V` (`cost`
/// carries the factor `α`): shared by the builds, which differ only in `V`.
#[derive(Clone, Copy)]
struct Acc<V> {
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
    fn filled(v: V) -> Self {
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
    fn lanes(&self) -> [V; 7] {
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
    const fn used<const GRAD: bool>() -> usize {
        if GRAD { 7 } else { 1 }
    }
}

/// AVX2 + FMA build (8 lanes), with a table-driven power.
pub(crate) mod avx2;

/// AVX-512 build (16 lanes), with its own per-pixel body: a table-driven `p^(α−1)` and masked ops.
pub(crate) mod avx512;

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

/// AVX2 + FMA build (8 lanes), with a table-driven power.
pub(crate) mod avx2;

/// AVX-512 build (16 lanes), with its own per-pixel body: a table-driven `p^(α−1)` and masked ops.
pub(crate) mod avx512;

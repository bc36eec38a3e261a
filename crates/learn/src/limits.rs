//! The largest sizes and counts a training configuration or a model file (`world.json`,
//! `policy.json`) may ask for, checked before anything is allocated.
//!
//! Every architecture and batch size is user input (a TOML file, or a model directory's JSON,
//! whose checksum covers the weights, not the architecture), and each multiplies into tensor
//! allocations: `batch_size = 100000` or `width = 100000` used to end in "memory allocation of
//! … bytes failed" (an abort) rather than an error. The maxima are generous, an order of
//! magnitude or more above every shipped configuration, and the README's "Bad input" section
//! lists them.

/// The most windows or samples per Adam step (`batch_size`).
pub const MAX_BATCH_SIZE: usize = 4096;
/// The widest world-model base width (`width`; shipped models use 16, the thesis 32).
pub const MAX_WORLD_WIDTH: usize = 256;
/// The largest world-model latent (`latent`; shipped: 16).
pub const MAX_LATENT: usize = 1024;
/// The longest context or prediction horizon, in frames or steps (`context`, `horizon`).
pub const MAX_HORIZON: usize = 128;
/// The largest world-model frame side in pixels (`size`; shipped 64, the thesis 192).
pub const MAX_FRAME_SIZE: usize = 1024;
/// The most BEV channels a world model may predict.
pub const MAX_CHANNELS: usize = 64;
/// The widest policy hidden layer (`hidden`; default 256).
pub const MAX_HIDDEN: usize = 16_384;
/// The most policy hidden layers (`layers`; default 2).
pub const MAX_LAYERS: usize = 64;
/// The most policy input features (the world model's features; shipped: 64).
pub const MAX_FEATURES: usize = 1 << 20;
/// The most validation windows or samples (`val_windows`, `val_samples`).
pub const MAX_VALIDATION: usize = 1_000_000;
/// The most episodes or drives one collection (or `eval-ego --expert-episodes`) may ask for.
pub const MAX_EPISODES: usize = 100_000;
/// The longest episode or drive in steps (one hour at 20 Hz).
pub const MAX_EPISODE_STEPS: usize = 72_000;
/// The most worker threads a collection may start (as `eval --jobs`).
pub const MAX_THREADS: usize = 1024;
/// The most random routes sampled per drive (`route_candidates`).
pub const MAX_ROUTE_CANDIDATES: usize = 1_000;

/// The memory a configuration may plan on: the machine's physical memory (`MemTotal` of
/// `/proc/meminfo`), or [`FALLBACK_MEMORY_BYTES`] where that cannot be read. Each size is bounded
/// on its own above; this bounds their products (a `batch_size` of 4,096 at `width` 256 fits
/// neither limit's spirit).
pub fn machine_memory_bytes() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|text| {
            let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
            let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
            kib.checked_mul(1024)
        })
        .unwrap_or(FALLBACK_MEMORY_BYTES)
}

/// The memory assumed where the machine's cannot be read (64 GiB).
pub const FALLBACK_MEMORY_BYTES: u64 = 64 << 30;

/// `Err` naming `what` when `bytes` (a lower bound of what it allocates; `None` when the product
/// overflowed) is more than `memory`: the run could not succeed, so it is refused before it
/// starts rather than aborted by the allocator partway.
pub fn fits_in(what: &str, bytes: Option<u64>, memory: u64) -> std::result::Result<(), String> {
    match bytes {
        Some(b) if b <= memory => Ok(()),
        Some(b) => Err(format!(
            "{what} needs at least {:.1} GiB, more than this machine's {:.1} GiB of memory",
            b as f64 / GIB,
            memory as f64 / GIB
        )),
        None => Err(format!(
            "{what} needs more memory than any machine has ({:.1} GiB here)",
            memory as f64 / GIB
        )),
    }
}

/// [`fits_in`] against [`machine_memory_bytes`].
pub fn fits_in_memory(what: &str, bytes: Option<u64>) -> std::result::Result<(), String> {
    fits_in(what, bytes, machine_memory_bytes())
}

/// The product of `factors` as bytes, `None` on overflow.
pub fn product(factors: &[usize]) -> Option<u64> {
    factors
        .iter()
        .try_fold(1u64, |acc, &f| acc.checked_mul(u64::try_from(f).ok()?))
}

const GIB: f64 = (1u64 << 30) as f64;

/// `Err` naming `field` and the limit when `value` is above `max`.
pub fn at_most(field: &str, value: usize, max: usize) -> std::result::Result<(), String> {
    if value > max {
        Err(format!("`{field}` is {value}; at most {max} is allowed"))
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_most_names_the_field_and_the_limit() {
        assert!(at_most("width", 256, MAX_WORLD_WIDTH).is_ok());
        let e = at_most("width", 100_000, MAX_WORLD_WIDTH).unwrap_err();
        assert_eq!(e, "`width` is 100000; at most 256 is allowed");
    }

    #[test]
    fn products_over_memory_are_refused_naming_what_and_how_much() {
        let gib = 1u64 << 30;
        assert!(fits_in("x", Some(gib), 2 * gib).is_ok());
        let e = fits_in("policy weights", product(&[1 << 20, 1 << 14]), 2 * gib).unwrap_err();
        assert!(
            e.starts_with("policy weights needs at least 16.0 GiB"),
            "{e}"
        );
        assert!(e.contains("2.0 GiB of memory"), "{e}");
        assert_eq!(product(&[usize::MAX, 2]), None);
        assert!(
            fits_in("x", None, gib)
                .unwrap_err()
                .contains("more memory than any")
        );
        assert!(machine_memory_bytes() > 0);
    }
}

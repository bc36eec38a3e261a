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
}

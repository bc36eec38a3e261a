//! Fuzzes the training configurations (`train ego|world|policy --config FILE.toml`) and the
//! architectures a model directory declares (`world.json`'s and `policy.json`'s `model`): any text
//! must parse and validate or give an error, never panic; a configuration that validates is within
//! the documented limits (so nothing it sizes can abort the allocator) and survives a round trip
//! through its own TOML.
//!
//! Run: `cd fuzz && cargo +nightly fuzz run train_config corpus/train_config seeds/train_config`
#![no_main]

use libfuzzer_sys::fuzz_target;
use serde::Serialize;
use serde::de::DeserializeOwned;
use tarmac_learn::limits::{MAX_BATCH_SIZE, MAX_HIDDEN, MAX_LAYERS, MAX_WORLD_WIDTH};
use tarmac_learn::policy::net::PolicyNetConfig;
use tarmac_learn::policy::train::PolicyTrainConfig;
use tarmac_learn::train::TrainConfig;
use tarmac_learn::world::model::WorldModelConfig;
use tarmac_learn::world::train::WorldTrainConfig;

/// Parses `text` as `T`, validates it, and checks that a valid one round-trips through TOML.
fn check<T>(text: &str, validate: impl Fn(&T) -> Result<(), String>) -> Option<T>
where
    T: DeserializeOwned + Serialize + PartialEq + std::fmt::Debug,
{
    let config: T = toml::from_str(text).ok()?;
    validate(&config).ok()?;
    let again: T = toml::from_str(&toml::to_string(&config).expect("a valid config serialises"))
        .expect("a serialised config parses");
    assert_eq!(again, config);
    Some(config)
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Some(c) = check(text, TrainConfig::validate) {
        assert!(c.batch_size <= MAX_BATCH_SIZE);
    }
    if let Some(c) = check(text, WorldTrainConfig::validate) {
        assert!(c.batch_size <= MAX_BATCH_SIZE && c.width <= MAX_WORLD_WIDTH);
    }
    if let Some(c) = check(text, PolicyTrainConfig::validate) {
        assert!(c.hidden <= MAX_HIDDEN && c.layers <= MAX_LAYERS);
    }
    // The architectures are JSON in a model directory; the same text is tried as JSON.
    if let Ok(c) = serde_json::from_str::<WorldModelConfig>(text) {
        if c.validate().is_ok() {
            assert!(c.width <= MAX_WORLD_WIDTH && c.frame_activation_bytes().is_some());
        }
    }
    if let Ok(c) = serde_json::from_str::<PolicyNetConfig>(text) {
        if c.validate().is_ok() {
            assert!(c.parameters().is_some());
        }
    }
});

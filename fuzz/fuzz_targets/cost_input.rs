//! Fuzzes `cost eval`'s JSON request: any bytes must give a request or a `CostIoError` naming the
//! field, and a request that validates must evaluate to finite numbers or an error, never a panic,
//! a NaN printed as `null`, or a hang (T and the BEV are bounded). Requests naming a `.npy` path are
//! skipped (the `npy` target covers that reader; a fuzzer must not read the file system).
//!
//! Run: `cd fuzz && cargo +nightly fuzz run cost_input corpus/cost_input seeds/cost_input`
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use tarmac_cost::io::{BevSource, CostEvalInput, CostEvalRequest};

fuzz_target!(|data: &[u8]| {
    let Ok(input) = serde_json::from_slice::<CostEvalInput>(data) else {
        return;
    };
    if matches!(input.bev, BevSource::Path(_)) {
        return;
    }
    let path = Path::new("fuzz.json");
    let Ok(request) = CostEvalRequest::from_input(input, path) else {
        return;
    };
    if let Ok(out) = request.evaluate(path) {
        assert!(out.cost.is_finite(), "cost {}", out.cost);
        assert!(out.grad.iter().flatten().all(|g| g.is_finite()));
    }
});

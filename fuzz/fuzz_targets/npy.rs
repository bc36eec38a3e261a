//! Fuzzes the project's one `.npy` reader (`bev render` output, `cost eval` input): any bytes must
//! give a frame or a message naming the header field or element, never a panic or an allocation
//! the file's own bytes do not back (a 200-byte header claiming shape (12, 1e5, 1e5) once aborted);
//! a frame that reads must write back to the same bytes' frame.
//!
//! Run: `cd fuzz && cargo +nightly fuzz run npy corpus/npy seeds/npy`
#![no_main]

use libfuzzer_sys::fuzz_target;
use tarmac_bev::BevFrame;

fuzz_target!(|data: &[u8]| {
    let Ok(frame) = BevFrame::from_npy_bytes(data) else {
        return;
    };
    let again = BevFrame::from_npy_bytes(&frame.to_npy_bytes()).expect("written .npy reads");
    assert_eq!(again, frame);
});

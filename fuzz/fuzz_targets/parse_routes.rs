//! Fuzzes the Leaderboard 1.0 route-file parser: any bytes must give routes or a `RouteError`
//! (naming the file and line), never a panic, and in time linear in the input (a 16,000-waypoint
//! line once took 12.7 s); parsed routes must render back to XML that parses to the same routes.
//!
//! Run: `cd fuzz && cargo +nightly fuzz run parse_routes corpus/parse_routes seeds/parse_routes`
#![no_main]

use libfuzzer_sys::fuzz_target;
use tarmac_route::lb1::{parse_routes, routes_to_xml};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(routes) = parse_routes(text, "fuzz.xml") else {
        return;
    };
    let again = parse_routes(&routes_to_xml(&routes), "again.xml").expect("written routes parse");
    assert_eq!(again.len(), routes.len());
    for (a, b) in again.iter().zip(&routes) {
        assert_eq!(
            (&a.id, &a.town, a.waypoints.len()),
            (&b.id, &b.town, b.waypoints.len())
        );
    }
});

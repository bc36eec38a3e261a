//! The hot path allocates nothing after warm-up: a full 12 × 192 × 192 frame with ~40 vehicles,
//! pedestrians and cycling traffic lights on Town03, counted by a counting global allocator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use tarmac_bev::bench::FrameBench;
use tarmac_bev::{BevConfig, MapLayers};
use tarmac_map::RoadNetwork;

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn rendering_allocates_nothing_after_warm_up() {
    let net = RoadNetwork::from_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/maps/Town03.xodr"
    ))
    .expect("Town03 loads");
    let layers = Arc::new(MapLayers::build(&net, 0.2).unwrap());
    let mut bench = FrameBench::new(&net, layers, BevConfig::default(), 40, 10).unwrap();
    assert!(bench.len() > 500, "a long route: {} frames", bench.len());
    let r = bench
        .run(0.0, &|| ALLOCATIONS.load(Ordering::Relaxed))
        .unwrap();
    assert!(r.frames >= bench.len());
    assert!(
        r.vehicles_in_view > 30.0,
        "{} vehicles in view",
        r.vehicles_in_view
    );
    assert_eq!(r.allocations, 0, "allocations in {} frames", r.frames);
}

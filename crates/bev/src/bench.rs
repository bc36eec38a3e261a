//! The frame-rate benchmark scenario behind `tarmac bench bev` (and the allocation test).
//!
//! An ego drives a route of about 500 m through a town; every frame has the `vehicles` nearest
//! vehicle slots around it (slots every 7 m on every driving lane, the ones within 6 m of the ego
//! left out, each slot's box creeping along its lane frame by frame) and the `pedestrians` nearest
//! sidewalk points; all traffic lights cycle green → yellow → red every 100 frames (so the light
//! table is rebuilt regularly, as in a simulation). Scenario data is prepared before timing; the
//! timed loop only renders. One thread.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;
use std::time::Instant;

use tarmac_map::{LaneId, LaneType, RoadNetwork};

use crate::config::BevConfig;
use crate::error::Result;
use crate::frame::BevFrame;
use crate::map_layers::MapLayers;
use crate::renderer::BevRenderer;
use crate::scene::{Ego, FrameInput, LightState, Pedestrian, VehicleBox};

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count_allocation() {
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

/// The system allocator, counting allocations per thread, so a benchmark or test can check that
/// the rendering hot path allocates nothing after warm-up. A binary opts in with
/// `#[global_allocator] static GLOBAL: CountingAllocator = CountingAllocator;` and reads
/// [`thread_allocations`]; a per-thread counter means no contention in multi-threaded programs.
pub struct CountingAllocator;

// SAFETY: every call is forwarded unchanged to the system allocator; counting touches only a
// const-initialised thread-local `Cell`, which never allocates.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_allocation();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations made so far by the calling thread (0 unless [`CountingAllocator`] is the global
/// allocator).
pub fn thread_allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

/// Spacing of ego poses along the route (m): 10 m/s at the simulator's 20 Hz.
const EGO_STEP: f64 = 0.5;
/// Spacing of vehicle slots along lanes (m).
const SLOT_SPACING: f64 = 7.0;
/// Route length (m).
const ROUTE_LENGTH: f64 = 500.0;

/// One prepared frame.
struct BenchFrame {
    ego: Ego,
    vehicles: Vec<VehicleBox>,
    pedestrians: Vec<Pedestrian>,
    lights: Vec<LightState>,
}

/// A prepared benchmark (see the module docs).
pub struct FrameBench {
    renderer: BevRenderer,
    frames: Vec<BenchFrame>,
    frame: BevFrame,
}

/// What [`FrameBench::run`] measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameBenchResult {
    /// Frames rendered in the timed loop.
    pub frames: usize,
    /// Wall time of the timed loop (s).
    pub seconds: f64,
    /// Allocations during the timed loop, as counted by the caller's counter.
    pub allocations: u64,
    /// Mean number of vehicles per frame within the frame's bounding radius.
    pub vehicles_in_view: f64,
    /// CPU time the rendering thread actually ran during the timed loop (s), from Linux's
    /// `/proc/thread-self/schedstat`; `None` elsewhere. On a busy machine this, not `seconds`,
    /// is the one-core cost.
    pub cpu_seconds: Option<f64>,
}

impl FrameBenchResult {
    /// Frames per second of wall time.
    pub fn frames_per_second(&self) -> f64 {
        self.frames as f64 / self.seconds
    }

    /// Frames per second of the thread's CPU time, when known.
    pub fn frames_per_cpu_second(&self) -> Option<f64> {
        self.cpu_seconds.map(|c| self.frames as f64 / c)
    }
}

impl FrameBench {
    /// Prepares the scenario on `net` (layers built from it) for `config` frames with `vehicles`
    /// vehicles and `pedestrians` pedestrians around the ego.
    pub fn new(
        net: &RoadNetwork,
        layers: Arc<MapLayers>,
        config: BevConfig,
        vehicles: usize,
        pedestrians: usize,
    ) -> Result<FrameBench> {
        let route = long_route(net);
        let mut renderer = BevRenderer::new(layers.clone(), config.clone())?;
        renderer.set_route_lanes(net, &route);
        let path: Vec<[f64; 3]> = resample(
            &route
                .iter()
                .flat_map(|&l| net.centerline(l).iter().map(|c| [c.x, c.y, c.yaw]))
                .collect::<Vec<_>>(),
            EGO_STEP,
        );
        let mut slots = Vec::new();
        let mut walkers = Vec::new();
        for lane in net.lane_ids() {
            let kind = &net.lane(lane).kind;
            let (driving, sidewalk) = (*kind == LaneType::Driving, *kind == LaneType::Sidewalk);
            if !(driving || sidewalk) {
                continue;
            }
            let mut next = 0.0;
            for c in net.centerline(lane) {
                if c.dist >= next {
                    if driving {
                        slots.push([c.x, c.y, c.yaw]);
                    } else {
                        walkers.push([c.x, c.y]);
                    }
                    next = c.dist + SLOT_SPACING;
                }
            }
        }
        let n_lights = layers.lights().len();
        let frames = path
            .iter()
            .enumerate()
            .map(|(t, p)| {
                let near = |q: &[f64]| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
                let mut vs: Vec<&[f64; 3]> = slots.iter().filter(|s| near(&s[..]) > 36.0).collect();
                vs.sort_by(|a, b| near(&a[..]).total_cmp(&near(&b[..])));
                let creep = (t % 40) as f64 * 0.25;
                let vehicles = vs
                    .iter()
                    .take(vehicles)
                    .map(|s| VehicleBox {
                        x: s[0] + creep * s[2].cos(),
                        y: s[1] + creep * s[2].sin(),
                        yaw: s[2],
                        length: 4.6,
                        width: 2.0,
                    })
                    .collect();
                let mut ws: Vec<&[f64; 2]> = walkers.iter().collect();
                ws.sort_by(|a, b| near(&a[..]).total_cmp(&near(&b[..])));
                let pedestrians = ws
                    .iter()
                    .take(pedestrians)
                    .map(|w| Pedestrian {
                        x: w[0],
                        y: w[1],
                        radius: 0.3,
                    })
                    .collect();
                let lights = (0..n_lights)
                    .map(|k| match (t / 100 + k) % 3 {
                        0 => LightState::Green,
                        1 => LightState::Yellow,
                        _ => LightState::Red,
                    })
                    .collect();
                BenchFrame {
                    ego: Ego::new(p[0], p[1], p[2]),
                    vehicles,
                    pedestrians,
                    lights,
                }
            })
            .collect::<Vec<_>>();
        Ok(FrameBench {
            frame: BevFrame::for_config(&config),
            renderer,
            frames,
        })
    }

    /// Number of prepared frames (one pass over the route).
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether no frames could be prepared (a network without a long enough lane chain).
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Renders one warm-up pass, then passes over the route until `min_seconds` have elapsed;
    /// `allocations()` is read before and after the timed loop.
    pub fn run(
        &mut self,
        min_seconds: f64,
        allocations: &dyn Fn() -> u64,
    ) -> Result<FrameBenchResult> {
        for f in &self.frames {
            self.renderer.render(&input(f), &mut self.frame)?;
        }
        let reach = self.renderer.config().bounding_radius();
        let in_view: usize = self
            .frames
            .iter()
            .map(|f| {
                f.vehicles
                    .iter()
                    .filter(|v| (v.x - f.ego.x).hypot(v.y - f.ego.y) <= reach)
                    .count()
            })
            .sum();
        let cpu0 = thread_cpu_ns();
        let a0 = allocations();
        let start = Instant::now();
        let mut n = 0;
        loop {
            for f in &self.frames {
                self.renderer.render(&input(f), &mut self.frame)?;
            }
            n += self.frames.len();
            if start.elapsed().as_secs_f64() >= min_seconds || self.frames.is_empty() {
                break;
            }
        }
        let seconds = start.elapsed().as_secs_f64();
        let allocations = allocations() - a0;
        let cpu_seconds = match (cpu0, thread_cpu_ns()) {
            (Some(a), Some(b)) => Some((b - a) as f64 * 1e-9),
            _ => None,
        };
        Ok(FrameBenchResult {
            frames: n,
            seconds,
            allocations,
            vehicles_in_view: in_view as f64 / self.frames.len().max(1) as f64,
            cpu_seconds,
        })
    }
}

/// Nanoseconds the calling thread has run on a CPU (first field of
/// `/proc/thread-self/schedstat`), if the file exists.
fn thread_cpu_ns() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

fn input(f: &BenchFrame) -> FrameInput<'_> {
    FrameInput {
        ego: f.ego,
        vehicles: &f.vehicles,
        pedestrians: &f.pedestrians,
        lights: &f.lights,
    }
}

/// A chain of driving lanes of about [`ROUTE_LENGTH`] metres: starting from the longest
/// non-junction driving lane, always taking the first successor not yet visited.
fn long_route(net: &RoadNetwork) -> Vec<LaneId> {
    let Some(start) = net
        .driving_lanes()
        .filter(|&l| net.lane(l).junction.is_none())
        .max_by(|&a, &b| net.lane(a).length.total_cmp(&net.lane(b).length))
    else {
        return Vec::new();
    };
    let mut route = vec![start];
    let mut length = net.lane(start).length;
    while length < ROUTE_LENGTH {
        let last = *route.last().expect("non-empty");
        let Some(&next) = net.successors(last).iter().find(|l| !route.contains(l)) else {
            break;
        };
        route.push(next);
        length += net.lane(next).length;
    }
    route
}

/// Points every `step` metres along the polyline of `(x, y, yaw)` samples.
fn resample(pts: &[[f64; 3]], step: f64) -> Vec<[f64; 3]> {
    let mut out = Vec::new();
    let mut carry = 0.0;
    for seg in pts.windows(2) {
        let (a, b) = (seg[0], seg[1]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if len <= 0.0 {
            continue;
        }
        let mut d = carry;
        while d < len {
            let t = d / len;
            out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2]]);
            d += step;
        }
        carry = d - len;
    }
    out
}

//! The junction manager: before entering a junction a vehicle (NPC or ego) requests its run of
//! junction lanes; requests are granted first come, first served when no conflicting lane is
//! held or wanted by an earlier waiting request and the exit lane has room. This is what keeps
//! NPCs from colliding inside junctions (see the [`crate::world`] docs).

use tarmac_route::Route;

use super::driving::{Npc, YELLOW_STOP_DECEL};
use super::ego::Ego;
use super::occupancy::Occupancy;
use super::{EGO_SLOT, LaneRun, MAX_RUN, NONE, StepCtx};
use crate::lights::LightState;
use crate::roads::{LaneIx, Roads};

/// A waiting request: who asks since when, for the junction run starting at `first` on its path.
#[derive(Debug, Clone, Copy)]
struct Request {
    since: f64,
    who: u32,
    first: usize,
}

/// Reservations per lane and the requests of the current step.
#[derive(Debug, Clone)]
pub(crate) struct Intersections {
    /// Per lane: how many vehicles hold it.
    held: Vec<u16>,
    /// Per lane: how many vehicles have claimed room at its start as their exit.
    exit_claims: Vec<u16>,
    requests: Vec<Request>,
    /// Lanes wanted by a request still waiting (sorted).
    pending: Vec<LaneIx>,
}

impl Intersections {
    /// No reservations on `n_lanes` lanes.
    pub(crate) fn new(n_lanes: usize) -> Intersections {
        Intersections {
            held: vec![0; n_lanes],
            exit_claims: vec![0; n_lanes],
            requests: Vec::new(),
            pending: Vec::new(),
        }
    }

    /// Gives back one reservation of junction lane `lane`.
    pub(crate) fn release_lane(&mut self, lane: LaneIx) {
        self.held[lane as usize] = self.held[lane as usize].saturating_sub(1);
    }

    /// Gives back one exit claim on lane `exit`.
    pub(crate) fn release_exit(&mut self, exit: LaneIx) {
        self.exit_claims[exit as usize] = self.exit_claims[exit as usize].saturating_sub(1);
    }

    /// Gives back a whole reservation: `lanes` and the claim on `exit` (if any).
    pub(crate) fn release(&mut self, lanes: &[LaneIx], exit: LaneIx) {
        for &l in lanes {
            self.release_lane(l);
        }
        if exit != NONE {
            self.release_exit(exit);
        }
    }

    /// Collects junction requests (NPCs and the ego approaching their next junction and allowed
    /// by its light) and grants them first come, first served.
    pub(crate) fn process_requests(
        &mut self,
        ctx: &StepCtx<'_>,
        occ: &Occupancy,
        npcs: &mut [Npc],
        mut ego: Option<&mut Ego>,
    ) {
        self.requests.clear();
        self.pending.clear();
        for (i, n) in npcs.iter_mut().enumerate() {
            if !n.active {
                continue;
            }
            self.give_back_if_stopping(ctx, n);
            self.request_for_npc(ctx, occ, i, n);
        }
        if let Some(e) = ego.as_deref_mut() {
            self.request_for_ego(ctx, occ, e);
        }
        self.grant(ctx.roads, occ, npcs, ego);
    }

    /// Stopping for the light at a junction already reserved (it can still stop comfortably):
    /// give that junction back. One that cannot stop any more keeps its reservation and clears
    /// the junction during the all-red time.
    fn give_back_if_stopping(&mut self, ctx: &StepCtx<'_>, n: &mut Npc) {
        let roads = ctx.roads;
        if let Some((k, d)) = next_entry(roads, &n.path[..n.n_path], n.s)
            && n.held[..n.n_held].contains(&n.path[k])
            && roads.lanes[n.path[k] as usize]
                .light
                .is_some_and(|l| ctx.lights[l as usize].is_stop())
            && can_stop(n, d)
        {
            let (run, len, exit) = junction_run_of(roads, &n.path[..n.n_path], k);
            for &l in &run[..len] {
                if let Some(pos) = n.held[..n.n_held].iter().position(|&h| h == l) {
                    self.release_lane(l);
                    n.held.copy_within(pos + 1..n.n_held, pos);
                    n.n_held -= 1;
                }
            }
            if let Some(pos) = n.exits[..n.n_exits].iter().position(|&x| x == exit) {
                self.release_exit(exit);
                n.exits.copy_within(pos + 1..n.n_exits, pos);
                n.n_exits -= 1;
            }
        }
    }

    /// NPC `i` asks for its next junction lanes not yet held once near enough, not made to stop
    /// by a light or stop sign, and first of its queue.
    fn request_for_npc(&mut self, ctx: &StepCtx<'_>, occ: &Occupancy, i: usize, n: &mut Npc) {
        let roads = ctx.roads;
        let Some((k, d)) =
            next_unheld_junction(roads, &n.path[..n.n_path], n.s, &n.held[..n.n_held])
        else {
            n.request_since = -1.0;
            return;
        };
        let is_entry = k > 0 && roads.lanes[n.path[k - 1] as usize].junction.is_none();
        let light = if is_entry {
            roads.lanes[n.path[k] as usize]
                .light
                .map(|l| ctx.lights[l as usize])
        } else {
            None
        };
        let sign = is_entry && roads.lanes[n.path[k] as usize].stop_sign.is_some();
        let stop_needed = match light {
            Some(LightState::Red) => true,
            Some(LightState::Yellow) => can_stop(n, d),
            _ => false,
        } || (sign && !n.sign_ok);
        let reach = (2.5 * n.v + 10.0).max(15.0);
        // Only the first vehicle of a queue asks: a reservation held by someone stuck
        // behind a waiting leader would block that leader forever.
        let front = occ.clear_ahead(&n.path[..k], n.s, i as u32);
        if d > reach || stop_needed || !front || n.n_held + 1 > MAX_RUN || n.n_exits >= 2 {
            n.request_since = -1.0;
            return;
        }
        if n.request_since < 0.0 {
            n.request_since = ctx.t;
        }
        self.requests.push(Request {
            since: n.request_since,
            who: i as u32,
            first: k,
        });
    }

    /// The ego asks for the junction ahead on its route once it is within braking distance (plus
    /// 12 m), the light is not red and nobody is ahead of it before the junction.
    fn request_for_ego(&mut self, ctx: &StepCtx<'_>, occ: &Occupancy, e: &mut Ego) {
        let roads = ctx.roads;
        if e.n_held != 0 {
            return;
        }
        let Some(route) = &e.route else { return };
        let Some((lane, d)) = ego_next_junction(roads, route, e.progress) else {
            return;
        };
        let light = roads.lanes[lane as usize]
            .light
            .map(|l| ctx.lights[l as usize]);
        let v = e.vehicle.state.speed();
        let mut before = [NONE; 4];
        let mut nb = 0;
        for p in route.points.iter().skip(e.progress) {
            let Some(ix) = roads.index_of(p.lane) else {
                continue;
            };
            if ix == lane || nb == before.len() {
                break;
            }
            if nb == 0 || before[nb - 1] != ix {
                before[nb] = ix;
                nb += 1;
            }
        }
        let s_first = e.occupancy[..e.n_occ]
            .iter()
            .find(|o| nb > 0 && o.0 == before[0])
            .map_or(0.0, |o| o.1);
        let front = occ.clear_ahead(&before[..nb], s_first, EGO_SLOT);
        if d < (v * v / (2.0 * 3.0) + 12.0) && light != Some(LightState::Red) && front {
            if e.request_since < 0.0 {
                e.request_since = ctx.t;
            }
            self.requests.push(Request {
                since: e.request_since,
                who: EGO_SLOT,
                first: 0,
            });
        } else {
            e.request_since = -1.0;
        }
    }

    /// Grants this step's requests, oldest first: a run is reserved when none of its lanes is
    /// busy and its exit has room; otherwise its lanes become pending for later requests.
    fn grant(
        &mut self,
        roads: &Roads,
        occ: &Occupancy,
        npcs: &mut [Npc],
        mut ego: Option<&mut Ego>,
    ) {
        let mut requests = std::mem::take(&mut self.requests);
        requests.sort_unstable_by(|a, b| a.since.total_cmp(&b.since).then(a.who.cmp(&b.who)));
        for r in &requests {
            let (run, n, exit) = if r.who == EGO_SLOT {
                let Some(e) = ego.as_deref() else { continue };
                let Some(route) = &e.route else { continue };
                ego_junction_run(roads, route, e.progress)
            } else {
                let npc = &npcs[r.who as usize];
                let (run, n, exit) = junction_run_of(roads, &npc.path[..npc.n_path], r.first);
                let last = npc.path[npc.n_path - 1];
                let dead_end = roads.lanes[last as usize].successors.is_empty();
                if npc.n_held + n > MAX_RUN || (exit == NONE && !dead_end) {
                    continue;
                }
                (run, n, exit)
            };
            if n == 0 {
                continue;
            }
            let busy = run[..n]
                .iter()
                .any(|&l| self.conflict_busy(roads, ego.as_deref(), l, r.who == EGO_SLOT));
            let room = r.who == EGO_SLOT || self.exit_has_room(roads, occ, exit);
            if busy || !room {
                for &l in &run[..n] {
                    if let Err(pos) = self.pending.binary_search(&l) {
                        self.pending.insert(pos, l);
                    }
                }
                continue;
            }
            for &l in &run[..n] {
                self.held[l as usize] += 1;
            }
            if exit != NONE {
                self.exit_claims[exit as usize] += 1;
            }
            if r.who == EGO_SLOT {
                if let Some(e) = ego.as_deref_mut() {
                    e.held = run;
                    e.n_held = n;
                    e.exit = exit;
                    e.request_since = -1.0;
                }
            } else {
                let npc = &mut npcs[r.who as usize];
                npc.held[npc.n_held..npc.n_held + n].copy_from_slice(&run[..n]);
                npc.n_held += n;
                if exit != NONE {
                    npc.exits[npc.n_exits] = exit;
                    npc.n_exits += 1;
                }
                npc.request_since = -1.0;
            }
        }
        self.requests = requests;
    }

    /// Whether any lane conflicting with `lane` is held by someone, wanted by an earlier
    /// waiting request, or (unless the ego is asking) covered by the ego.
    fn conflict_busy(&self, roads: &Roads, ego: Option<&Ego>, lane: LaneIx, for_ego: bool) -> bool {
        let conflicts = &roads.lanes[lane as usize].conflicts;
        conflicts.iter().any(|&c| {
            self.held[c as usize] > 0
                || self.pending.binary_search(&c).is_ok()
                || (!for_ego
                    && ego.is_some_and(|e| e.occupancy[..e.n_occ].iter().any(|o| o.0 == c)))
        })
    }

    /// Room at the start of `exit` for one more vehicle (no blocking the box).
    fn exit_has_room(&self, roads: &Roads, occ: &Occupancy, exit: LaneIx) -> bool {
        if exit == NONE {
            return true;
        }
        let need = 7.5 * (f64::from(self.exit_claims[exit as usize]) + 1.0);
        let first = occ
            .occupants(exit)
            .iter()
            .map(|o| o.s - o.half)
            .fold(f64::INFINITY, f64::min);
        first >= need.min(roads.lanes[exit as usize].length)
    }
}

/// Whether NPC `n`, `d` m from a stop line (centre to line), can still stop comfortably for a
/// yellow light.
fn can_stop(n: &Npc, d: f64) -> bool {
    let half = 0.5 * n.length;
    d - half > n.v * n.v / (2.0 * YELLOW_STOP_DECEL)
}

/// The run of junction lanes starting at `path[first]` and the exit lane after it.
fn junction_run_of(roads: &Roads, path: &[LaneIx], first: usize) -> (LaneRun, usize, LaneIx) {
    let mut run = [NONE; MAX_RUN];
    let mut n = 0;
    let mut exit = NONE;
    for &lane in &path[first..] {
        if roads.lanes[lane as usize].junction.is_some() {
            if n < MAX_RUN {
                run[n] = lane;
                n += 1;
            }
        } else {
            exit = lane;
            break;
        }
    }
    (run, n, exit)
}

/// The first junction lane on a path that `held` does not contain, and the distance from the
/// vehicle's centre (at `s` on `path[0]`) to its start.
fn next_unheld_junction(
    roads: &Roads,
    path: &[LaneIx],
    s: f64,
    held: &[LaneIx],
) -> Option<(usize, f64)> {
    let mut base = -s;
    for (k, &lane) in path.iter().enumerate() {
        if roads.lanes[lane as usize].junction.is_some() && !held.contains(&lane) {
            return Some((k, base));
        }
        base += roads.lanes[lane as usize].length;
    }
    None
}

/// The next junction entry ahead (a junction lane after an ordinary one) and its distance.
pub(crate) fn next_entry(roads: &Roads, path: &[LaneIx], s: f64) -> Option<(usize, f64)> {
    let mut base = -s;
    for (k, &lane) in path.iter().enumerate() {
        if k > 0
            && roads.lanes[lane as usize].junction.is_some()
            && roads.lanes[path[k - 1] as usize].junction.is_none()
        {
            return Some((k, base));
        }
        base += roads.lanes[lane as usize].length;
    }
    None
}

/// The ego route's next junction lane within 40 m after `progress`, and the distance to it.
fn ego_next_junction(roads: &Roads, route: &Route, progress: usize) -> Option<(LaneIx, f64)> {
    let start = route.points.get(progress)?;
    for p in &route.points[progress..] {
        let d = p.dist - start.dist;
        if d > 40.0 {
            return None;
        }
        let ix = roads.index_of(p.lane)?;
        if roads.lanes[ix as usize].junction.is_some() {
            if d < 0.5 {
                return None;
            }
            return Some((ix, d));
        }
    }
    None
}

/// The run of junction lanes on the ego's route ahead and the exit lane after it.
fn ego_junction_run(roads: &Roads, route: &Route, progress: usize) -> (LaneRun, usize, LaneIx) {
    let mut run = [NONE; MAX_RUN];
    let mut n = 0;
    let mut exit = NONE;
    let mut started = false;
    for p in route.points.iter().skip(progress) {
        let Some(ix) = roads.index_of(p.lane) else {
            continue;
        };
        if roads.lanes[ix as usize].junction.is_some() {
            started = true;
            if !run[..n].contains(&ix) && n < MAX_RUN {
                run[n] = ix;
                n += 1;
            }
        } else if started {
            exit = ix;
            break;
        }
    }
    (run, n, exit)
}

//! The junction manager: before entering a junction a vehicle (NPC or ego) requests its run of
//! junction lanes; requests are granted first come, first served when no conflicting lane is
//! held or wanted by an earlier waiting request and the exit lane has room. This is what keeps
//! NPCs from colliding inside junctions (see the [`crate::world`] docs). An NPC holding a lane
//! stops keeping out the lanes whose conflict zones its rear has passed: it cannot meet them
//! again, and a vehicle stopped just past a crossing (its tail in the junction, its front at the
//! next junction's line) would otherwise hold every crossing lane until it moves.

use tarmac_route::Route;

use super::driving::{HoldCause, Npc, YELLOW_STOP_DECEL};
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
    /// From the asker's centre to the start of its run (m); `NAN` for the ego.
    dist: f64,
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
    /// The junction lanes NPCs hold, with the holder and its distance (centre) to the lane's
    /// end (`−∞` once it is past), sorted: taken once a step, after the give-backs at lights
    /// and before the requests (which change no reservation until the grants).
    holders: Vec<(LaneIx, u32, f64)>,
}

impl Intersections {
    /// No reservations on `n_lanes` lanes.
    pub(crate) fn new(n_lanes: usize) -> Intersections {
        Intersections {
            held: vec![0; n_lanes],
            exit_claims: vec![0; n_lanes],
            requests: Vec::new(),
            pending: Vec::new(),
            holders: Vec::new(),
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

    /// Collects junction requests (NPCs and the ego approaching their next junction and allowed
    /// by its light) and grants them first come, first served. `holds` is what each NPC
    /// adjusted its speed to in the last step.
    pub(crate) fn process_requests(
        &mut self,
        ctx: &StepCtx<'_>,
        occ: &Occupancy,
        npcs: &mut [Npc],
        holds: &[(f64, HoldCause)],
        mut ego: Option<&mut Ego>,
    ) {
        self.requests.clear();
        self.pending.clear();
        for n in npcs.iter_mut().filter(|n| n.active) {
            self.give_back_if_stopping(ctx, n);
        }
        self.take_holders(ctx.roads, npcs);
        for (i, n) in npcs.iter_mut().enumerate() {
            if n.active {
                self.request_for_npc(ctx, occ, i, n);
            }
        }
        if let Some(e) = ego.as_deref_mut() {
            self.request_for_ego(ctx, occ, e);
        }
        self.grant(ctx.roads, ctx.t, occ, npcs, holds, ego);
    }

    /// Takes [`Intersections::holders`] from the NPCs' reservations.
    fn take_holders(&mut self, roads: &Roads, npcs: &[Npc]) {
        self.holders.clear();
        for (i, n) in npcs.iter().enumerate() {
            if n.active {
                self.holders.extend(n.held[..n.n_held].iter().map(|&l| {
                    let to_end = to_end_of(roads, n, l).unwrap_or(f64::NEG_INFINITY);
                    (l, i as u32, to_end)
                }));
            }
        }
        self.holders
            .sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.cmp(&b.1)));
    }

    /// Whether NPC `me`, at `s` on `lanes[0]`, has someone ahead of it where a junction lane of
    /// `lanes` merges with another: an NPC holding that other lane, nearer the merge. It is not
    /// the first of its queue then and does not ask. (A follower that asked had reserved the
    /// junction after the merge that the vehicle ahead of it waited for, and the two waited for
    /// each other: issue 19, Town04 and Town07.)
    fn behind_at_merge(&self, roads: &Roads, lanes: &[LaneIx], s: f64, me: u32) -> bool {
        let mut to_end = -s;
        lanes.iter().any(|&l| {
            to_end += roads.lanes[l as usize].length;
            let lane = &roads.lanes[l as usize];
            lane.junction.is_some()
                && lane.merges_with.iter().any(|&m| {
                    let from = self.holders.partition_point(|h| h.0 < m);
                    self.holders[from..]
                        .iter()
                        .take_while(|h| h.0 == m)
                        .any(|h| h.1 != me && h.2 < to_end)
                })
        })
    }

    /// Stopping for the light at a junction already reserved (it can still stop comfortably):
    /// give that junction back, with every run reserved beyond it. One that cannot stop any
    /// more keeps its reservation and clears the junction during the all-red time.
    ///
    /// The later runs go back too because an NPC's reservations must stay in the order of its
    /// path: lanes are counted as driven through in that order. Giving back only the first run
    /// and asking for it again put it after the later ones, so it was never counted as driven:
    /// it stayed held, with its exit claim, for good (issue 19: Town07's long cycles).
    fn give_back_if_stopping(&mut self, ctx: &StepCtx<'_>, n: &mut Npc) {
        let roads = ctx.roads;
        let path = &n.path[..n.n_path];
        let Some((k, d)) = next_entry(roads, path, n.s) else {
            return;
        };
        let Some(cut) = n.held[n.n_passed..n.n_held]
            .iter()
            .position(|&h| h == path[k])
            .map(|p| p + n.n_passed)
        else {
            return;
        };
        let stop = roads.lanes[path[k] as usize]
            .light
            .is_some_and(|l| ctx.lights[l as usize].is_stop());
        if !stop || !can_stop(n, d) {
            return;
        }
        for &l in &n.held[cut..n.n_held] {
            self.release_lane(l);
        }
        n.n_held = cut;
        let keep = n.exits[..n.n_exits]
            .iter()
            .take_while(|e| path[..k].contains(e))
            .count();
        for &x in &n.exits[keep..n.n_exits] {
            self.release_exit(x);
        }
        n.n_exits = keep;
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
        let front = occ.clear_ahead(&n.path[..k], n.s, i as u32)
            && !self.behind_at_merge(roads, &n.path[..k], n.s, i as u32);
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
            dist: d,
        });
    }

    /// The ego asks for the junction ahead on its route once it is within braking distance (plus
    /// 12 m), the light is not red and nobody is ahead of it before the junction.
    fn request_for_ego(&mut self, ctx: &StepCtx<'_>, occ: &Occupancy, e: &mut Ego) {
        match ego_request_check(ctx.roads, ctx.lights, occ, e) {
            Ok(()) => {
                if e.request_since < 0.0 {
                    e.request_since = ctx.t;
                }
                self.requests.push(Request {
                    since: e.request_since,
                    who: EGO_SLOT,
                    first: 0,
                    dist: f64::NAN,
                });
            }
            Err(EgoNotAsking::HoldsRun | EgoNotAsking::NoJunctionAhead) => {}
            Err(_) => e.request_since = -1.0,
        }
    }

    /// Grants this step's requests, oldest first: a run is reserved when none of its lanes is
    /// busy and its exit has room; otherwise its lanes become pending for later requests.
    fn grant(
        &mut self,
        roads: &Roads,
        t: f64,
        occ: &Occupancy,
        npcs: &mut [Npc],
        holds: &[(f64, HoldCause)],
        mut ego: Option<&mut Ego>,
    ) {
        let mut requests = std::mem::take(&mut self.requests);
        // An ego whose box already covers a lane of the run it asks for is committed: it goes
        // first. Otherwise a request that waits because the ego covers a conflicting lane would
        // keep the ego out by wanting that lane first, and the two would wait for each other
        // for ever (issue 19: a Town03 junction).
        let ego_inside = ego.as_deref().is_some_and(|e| {
            e.route.as_ref().is_some_and(|route| {
                let (run, n, _) = ego_junction_run(roads, route, e.progress);
                e.occupancy[..e.n_occ]
                    .iter()
                    .any(|o| run[..n].contains(&o.0))
            })
        });
        let rank = |r: &Request| u8::from(!(ego_inside && r.who == EGO_SLOT));
        requests.sort_unstable_by(|a, b| {
            rank(a)
                .cmp(&rank(b))
                .then(a.since.total_cmp(&b.since))
                .then(a.who.cmp(&b.who))
        });
        for r in &requests {
            let (run, n, exit) = if r.who == EGO_SLOT {
                let Some(e) = ego.as_deref() else { continue };
                let Some(route) = &e.route else { continue };
                let (run, n, exit) = ego_junction_run(roads, route, e.progress);
                if e.n_held + n > MAX_RUN {
                    continue;
                }
                (run, n, exit)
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
            let for_ego = r.who == EGO_SLOT;
            let ego_ref = ego.as_deref();
            let asker = Asker {
                for_ego,
                length: if for_ego {
                    0.0
                } else {
                    npcs[r.who as usize].length
                },
            };
            let held = || {
                let mut to_end = r.dist;
                run[..n].iter().any(|&l| {
                    to_end += roads.lanes[l as usize].length;
                    self.conflict_busy(roads, npcs, holds, ego_ref, l, asker, to_end)
                })
            };
            let pending = || {
                run[..n].iter().any(|&l| {
                    roads.lanes[l as usize]
                        .conflicts
                        .iter()
                        .any(|c| self.pending.binary_search(c).is_ok())
                })
            };
            // Kept out only by earlier requests that wait themselves: first come, first served
            // until PENDING_PATIENCE, then it goes. Those requests wait for someone else, who
            // may in turn wait for this one (issue 19: Town07's 1.8 m link between two
            // junctions, where a car waiting at the second stands in the first).
            let patient = t - r.since < PENDING_PATIENCE;
            let busy = held() || (patient && pending());
            // No blocking the box, for the ego too, unless it is in the junction already: an
            // ego that queued with its tail in a junction kept a lane that the vehicle at the
            // head of its own queue waited for (issue 19: Town03).
            let room = (for_ego && ego_inside) || self.exit_has_room(roads, occ, exit);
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
                    // Added to a run left behind (see `ego_request_check`), which goes back
                    // with it once the box is clear of both; the old exit's claim is the lane
                    // the ego is on, so it goes back now.
                    let base = e.n_held;
                    e.held[base..base + n].copy_from_slice(&run[..n]);
                    e.n_held = base + n;
                    if e.exit != NONE && e.exit != exit {
                        self.release_exit(e.exit);
                    }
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

    /// Whether any lane conflicting with `lane` is held by someone who keeps it out (see
    /// [`Intersections::held_against`]) or (unless the ego is asking) covered by the ego. (Lanes
    /// wanted by earlier waiting requests are checked apart, in [`Intersections::grant`].)
    #[allow(clippy::too_many_arguments)]
    fn conflict_busy(
        &self,
        roads: &Roads,
        npcs: &[Npc],
        holds: &[(f64, HoldCause)],
        ego: Option<&Ego>,
        lane: LaneIx,
        asker: Asker,
        to_end: f64,
    ) -> bool {
        let conflicts = &roads.lanes[lane as usize].conflicts;
        conflicts.iter().any(|&c| {
            (!asker.for_ego && ego.is_some_and(|e| e.occupancy[..e.n_occ].iter().any(|o| o.0 == c)))
                || (self.held[c as usize] > 0
                    && self.held_against(roads, npcs, holds, (c, lane), asker, to_end))
        })
    }

    /// Whether the holders of junction lane `c` keep a request for the conflicting `lane` out
    /// (the asker `to_end` m from the end of `lane`): any holder does but an NPC whose rear has
    /// passed the zone where `c` conflicts with `lane` ([`past_conflict`]); an NPC ahead of an
    /// NPC asker where the two lanes merge ([`ahead_at_merge`]), which the asker follows there;
    /// and, for the ego's request, an NPC queued behind the ego (it waits for the ego to move,
    /// and the ego waited for it: issue 19, Town03). Holders granted in this step are not in
    /// `holders` yet, and keep it out.
    fn held_against(
        &self,
        roads: &Roads,
        npcs: &[Npc],
        holds: &[(f64, HoldCause)],
        (c, lane): (LaneIx, LaneIx),
        asker: Asker,
        to_end: f64,
    ) -> bool {
        let from = self.holders.partition_point(|h| h.0 < c);
        let mut harmless = 0usize;
        for &(l, who, holder_to_end) in &self.holders[from..] {
            if l != c {
                break;
            }
            let holder = &npcs[who as usize];
            let behind_ego = asker.for_ego && holds[who as usize].1 == HoldCause::Vehicle(EGO_SLOT);
            let ahead = !asker.for_ego
                && merges(roads, c, lane)
                && ahead_at_merge(holder_to_end, holder.length, to_end - 0.5 * asker.length);
            if behind_ego || ahead || past_conflict(roads, holder, c, lane) {
                harmless += 1;
            } else {
                return true;
            }
        }
        usize::from(self.held[c as usize]) > harmless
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

/// How a vehicle keeps another from being granted its junction run (a diagnosis, see
/// [`crate::world::Why`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Blocking {
    /// It holds a junction lane that conflicts with the run.
    Holds(LaneIx),
    /// Its earlier waiting request wants a conflicting lane.
    AskedFirst(LaneIx),
    /// The ego's box covers a conflicting lane.
    Covers(LaneIx),
    /// It stands at the start of the run's exit lane (or has claimed room there).
    ExitFull(LaneIx),
}

/// Why a vehicle waits at a junction's line, by the rules of [`Intersections::grant`] (a
/// diagnosis, see [`crate::world::Why`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Holdup {
    /// Whether it is asking for its run this step.
    pub asking: bool,
    /// The ego not asking: why not.
    pub not_asking: Option<EgoNotAsking>,
    /// The vehicle (slot) ahead of it before the junction: only the first of a queue asks.
    pub queue_ahead: Option<u32>,
    /// Who keeps its run from being granted (slot, how).
    pub blockers: Vec<(u32, Blocking)>,
}

impl Intersections {
    /// Why vehicle `who` (an NPC index or [`EGO_SLOT`]) is not in its next junction run: reads
    /// this step's requests and reservations; changes nothing.
    pub(crate) fn holdup(
        &self,
        ctx: (&Roads, &[LightState], f64),
        occ: &Occupancy,
        npcs: &[Npc],
        ego: Option<&Ego>,
        who: u32,
    ) -> Holdup {
        let (roads, lights, t) = ctx;
        // From the asker's front to the start of its run (NPCs; the merge rule).
        let mut front_to_start = f64::NAN;
        let (run, n, exit, since, queue_ahead, not_asking) = if who == EGO_SLOT {
            let Some(e) = ego else {
                return Holdup::default();
            };
            let Some(route) = &e.route else {
                return Holdup::default();
            };
            let (run, n, exit) = ego_junction_run(roads, route, e.progress);
            let check = ego_request_check(roads, lights, occ, e).err();
            let queue = match check {
                Some(EgoNotAsking::QueueAhead(slot)) => Some(slot),
                _ => None,
            };
            (run, n, exit, e.request_since, queue, check)
        } else {
            let npc = &npcs[who as usize];
            let path = &npc.path[..npc.n_path];
            let Some((k, d)) = next_unheld_junction(roads, path, npc.s, &npc.held[..npc.n_held])
            else {
                return Holdup::default();
            };
            let (run, n, exit) = junction_run_of(roads, path, k);
            let queue = occ.first_ahead(&path[..k], npc.s, who);
            front_to_start = d - 0.5 * npc.length;
            (run, n, exit, npc.request_since, queue, None)
        };
        let mut out: Vec<(u32, Blocking)> = Vec::new();
        let mut push = |slot: u32, how: Blocking| {
            if slot != who && !out.contains(&(slot, how)) {
                out.push((slot, how));
            }
        };
        let earlier =
            |r: &Request| r.who != who && (r.since, r.who) < (since, who) && r.since >= 0.0;
        let mut front_to_end = front_to_start;
        for &lane in &run[..n] {
            front_to_end += roads.lanes[lane as usize].length;
            for &c in &roads.lanes[lane as usize].conflicts {
                if self.held[c as usize] > 0 {
                    for (j, m) in npcs.iter().enumerate() {
                        if m.active
                            && m.held[..m.n_held].contains(&c)
                            && !past_conflict(roads, m, c, lane)
                            && !(who != EGO_SLOT
                                && merges(roads, c, lane)
                                && ahead_at_merge(
                                    to_end_of(roads, m, c).unwrap_or(f64::NEG_INFINITY),
                                    m.length,
                                    front_to_end,
                                ))
                        {
                            push(j as u32, Blocking::Holds(c));
                        }
                    }
                    if ego.is_some_and(|e| e.held[..e.n_held].contains(&c)) {
                        push(EGO_SLOT, Blocking::Holds(c));
                    }
                }
                let patient = since >= 0.0 && t - since < PENDING_PATIENCE;
                if patient && self.pending.binary_search(&c).is_ok() {
                    for r in self.requests.iter().filter(|r| earlier(r)) {
                        let wants = if r.who == EGO_SLOT {
                            ego.and_then(|e| e.route.as_ref().map(|rt| (e, rt)))
                                .is_some_and(|(e, rt)| {
                                    let (run, n, _) = ego_junction_run(roads, rt, e.progress);
                                    run[..n].contains(&c)
                                })
                        } else {
                            let m = &npcs[r.who as usize];
                            let (run, n, _) = junction_run_of(roads, &m.path[..m.n_path], r.first);
                            run[..n].contains(&c)
                        };
                        if wants {
                            push(r.who, Blocking::AskedFirst(c));
                        }
                    }
                }
                if who != EGO_SLOT
                    && ego.is_some_and(|e| e.occupancy[..e.n_occ].iter().any(|o| o.0 == c))
                {
                    push(EGO_SLOT, Blocking::Covers(c));
                }
            }
        }
        if !self.exit_has_room(roads, occ, exit) {
            for o in occ.occupants(exit) {
                push(o.who, Blocking::ExitFull(exit));
            }
            for (j, m) in npcs.iter().enumerate() {
                if m.active && m.exits[..m.n_exits].contains(&exit) {
                    push(j as u32, Blocking::ExitFull(exit));
                }
            }
        }
        Holdup {
            asking: since >= 0.0,
            not_asking,
            queue_ahead,
            blockers: out,
        }
    }
}

/// Why the ego does not ask for the junction ahead (see [`ego_request_check`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum EgoNotAsking {
    /// It still holds a junction run (it asks for one run at a time).
    HoldsRun,
    /// No junction lane within 40 m on its route.
    NoJunctionAhead,
    /// The junction is farther than its braking distance plus 12 m (the distance, m).
    TooFar(f64),
    /// The junction's light is red.
    RedLight,
    /// Someone (an occupancy slot) is ahead of it before the junction.
    QueueAhead(u32),
}

/// Whether the ego asks for its next junction run this step: once it is within braking
/// distance (plus 12 m), the light is not red and nobody is ahead of it before the junction,
/// while it holds no run or only one its route has left behind.
pub(crate) fn ego_request_check(
    roads: &Roads,
    lights: &[LightState],
    occ: &Occupancy,
    e: &Ego,
) -> Result<(), EgoNotAsking> {
    let Some(route) = &e.route else {
        return Err(EgoNotAsking::NoJunctionAhead);
    };
    // A run is given back once the box is clear of it; until then the ego asks for no other,
    // except when its route has passed the run and its box only still overlaps it (the lane
    // between two junctions is shorter than the car): it would otherwise wait at the next
    // junction's line for ever, holding the last one.
    if e.n_held != 0 {
        let lane_here = route
            .points
            .get(e.progress)
            .and_then(|p| roads.index_of(p.lane));
        let left_behind = lane_here.is_some_and(|l| roads.lanes[l as usize].junction.is_none())
            && super::ego::route_passed(roads, route, e.progress, &e.held[..e.n_held]);
        if !left_behind {
            return Err(EgoNotAsking::HoldsRun);
        }
    }
    let Some((lane, d)) = ego_next_junction(roads, route, e.progress) else {
        return Err(EgoNotAsking::NoJunctionAhead);
    };
    let v = e.vehicle.state.speed();
    if d >= v * v / (2.0 * 3.0) + 12.0 {
        return Err(EgoNotAsking::TooFar(d));
    }
    if roads.lanes[lane as usize].light.map(|l| lights[l as usize]) == Some(LightState::Red) {
        return Err(EgoNotAsking::RedLight);
    }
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
    // Ahead of the ego: on a lane its box is on, beyond the box's place on it; on the others,
    // anywhere. (Only the first lane's place was used before, so a vehicle queued behind the
    // ego on the next route lane, which the box already covers after a lane change or a
    // merge, kept it from asking for ever while that vehicle waited for it.)
    let mut lanes = [(NONE, 0.0); 4];
    for (k, &lane) in before[..nb].iter().enumerate() {
        let at = e.occupancy[..e.n_occ].iter().find(|o| o.0 == lane);
        let from = match at {
            Some(o) => o.1,
            None if k == 0 => 0.0,
            None => f64::NEG_INFINITY,
        };
        lanes[k] = (lane, from);
    }
    match occ.first_beyond(&lanes[..nb], EGO_SLOT) {
        Some(who) => Err(EgoNotAsking::QueueAhead(who)),
        None => Ok(()),
    }
}

/// Who asks for a junction run, as the grant rules need it.
#[derive(Debug, Clone, Copy)]
struct Asker {
    for_ego: bool,
    /// Its length (m; 0 for the ego, to whom the merge rule does not apply).
    length: f64,
}

/// The gap (m) an NPC asking for a lane that merges with a held one keeps behind the holder at
/// the merge, beyond IDM's own: it is let in only with that much room.
const MERGE_ROOM: f64 = 4.0;

/// Whether lanes `a` and `b` merge (`a` is among [`crate::roads::Lane::merges_with`] of `b`).
pub(crate) fn merges(roads: &Roads, a: LaneIx, b: LaneIx) -> bool {
    roads.lanes[b as usize].merges_with.contains(&a)
}

/// Whether a holder whose centre is `holder_to_end` m from the end of its lane (`−∞`: not known,
/// its lane behind it), `holder_length` long, is ahead of an asker whose front is `front_to_end`
/// m from the end of a lane merging with it: its rear reaches the merge at least [`MERGE_ROOM`]
/// before that front does. The asker then follows it there as its leader (the NPC autopilot
/// looks at the other lanes into a merge, [`Occupancy::merge_leader`]), as in a zip merge:
/// Town04's centre, where two 51 m junction lanes merge, was one vehicle at a time before
/// (issue 19).
fn ahead_at_merge(holder_to_end: f64, holder_length: f64, front_to_end: f64) -> bool {
    holder_to_end.is_finite() && holder_to_end + 0.5 * holder_length + MERGE_ROOM < front_to_end
}

/// From NPC `n`'s centre to the end of lane `c`, which is its current lane or on its path ahead
/// (`None` otherwise).
fn to_end_of(roads: &Roads, n: &Npc, c: LaneIx) -> Option<f64> {
    let mut base = -n.s;
    for &l in &n.path[..n.n_path] {
        base += roads.lanes[l as usize].length;
        if l == c {
            return Some(base);
        }
        if base > 200.0 {
            break;
        }
    }
    None
}

/// How long (s) a request kept out only by earlier waiting requests defers to them.
const PENDING_PATIENCE: f64 = 15.0;

/// How far (m) past the end of a conflict zone an NPC's rear must be before it stops keeping the
/// other lane out: room for its box's corners, which stand off the centreline on a curve.
const PAST_ZONE_MARGIN: f64 = 1.0;

/// Whether NPC `n`, holding junction lane `c`, has its rear more than [`PAST_ZONE_MARGIN`] past
/// the end of `c`'s conflict zone with `lane` ([`crate::roads::Lane::conflict_ends`]). Its place
/// on `c` is known while `c` is its current lane or among the held lanes it has driven off, all
/// of them since `c`; otherwise it has not passed.
fn past_conflict(roads: &Roads, n: &Npc, c: LaneIx, lane: LaneIx) -> bool {
    let lc = &roads.lanes[c as usize];
    let Ok(k) = lc.conflicts.binary_search(&lane) else {
        return true;
    };
    let along = if n.path[0] == c {
        n.s
    } else {
        let passed = &n.held[..n.n_passed];
        let Some(pos) = passed.iter().rposition(|&h| h == c) else {
            return false;
        };
        let between: f64 = passed[pos + 1..]
            .iter()
            .map(|&l| roads.lanes[l as usize].length)
            .sum();
        lc.length + between + n.s
    };
    along - 0.5 * n.length > lc.conflict_ends[k] + PAST_ZONE_MARGIN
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

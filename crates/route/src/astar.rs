//! A* over the lane graph between two lane positions.
//!
//! A search label is "arrived on lane L at distance p along it, having paid g metres". Edges:
//! - successor: drive the rest of L (`len − p`), arrive at the start of a successor;
//! - lane change: drive along L from `p` to the first legal stretch, change over
//!   [`LANE_CHANGE_LENGTH`] (shorter down to [`MIN_LANE_CHANGE_LENGTH`] where the stretch, the
//!   lane or the goal leave less room), pay [`LANE_CHANGE_PENALTY`], arrive on the neighbour at the
//!   point level with the end of the change (matched by road s).
//!
//! Each lane is expanded once (its first, cheapest-f label): the usual label-setting A* on a
//! graph whose nodes are lanes. The heuristic is the straight-line distance from the arrival
//! point to the goal, admissible because every edge costs at least the distance it covers.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use tarmac_map::{LaneId, Side};

use crate::graph::{
    LANE_CHANGE_LENGTH, LANE_CHANGE_PENALTY, LanePosition, MIN_LANE_CHANGE_LENGTH, RoutePlanner,
};

/// A piece of a planned path.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Leg {
    /// Drive along `lane` from distance `from` to `to`.
    Follow { lane: LaneId, from: f64, to: f64 },
    /// Change from `from_lane` (along it from `a` to `b`) into `to_lane`, arriving at `to_dist`.
    Change {
        from_lane: LaneId,
        to_lane: LaneId,
        side: Side,
        a: f64,
        b: f64,
        to_dist: f64,
    },
}

#[derive(Clone, Copy, Debug)]
enum Via {
    /// A start candidate (its index).
    Start(usize),
    /// From the parent's position to this one on the same lane.
    Along,
    /// The rest of the parent lane, then into this lane's start.
    Successor,
    /// Along the parent lane to `a`, change over `a..b`, arrive here.
    Change { side: Side, a: f64, b: f64 },
}

#[derive(Clone, Copy, Debug)]
struct Label {
    lane: LaneId,
    pos: f64,
    g: f64,
    parent: usize,
    via: Via,
    /// The goal candidate this label reaches, for goal labels.
    goal: Option<usize>,
}

#[derive(PartialEq)]
struct Entry {
    f: f64,
    label: usize,
}

impl Eq for Entry {}

impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on f; ties broken by label index for determinism.
        other
            .f
            .total_cmp(&self.f)
            .then_with(|| other.label.cmp(&self.label))
    }
}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// A lane change found from a position: start and end along the source lane, arrival distance on
/// the target.
struct ChangePlan {
    side: Side,
    to: LaneId,
    a: f64,
    b: f64,
    to_dist: f64,
    penalty: f64,
}

/// Options of a search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanOptions {
    /// When set, lane changes across marks that forbid crossing (solid lines) and lane changes
    /// inside junctions are allowed at this
    /// extra cost (m) instead of [`LANE_CHANGE_PENALTY`]. Off for ordinary planning; route files
    /// use [`PlanOptions::ROUTE_FILE`], because Leaderboard routes were made with CARLA's planner,
    /// which checks a lane change's legality only where a lane begins, and some of their
    /// waypoints sit in a lane reachable only across a solid line.
    pub illegal_lane_change_penalty: Option<f64>,
    /// Shortest lane change (m) allowed where the goal or the lane leaves less room than
    /// [`LANE_CHANGE_LENGTH`]; legal stretches shorter than [`MIN_LANE_CHANGE_LENGTH`] are never
    /// used for legal changes.
    pub min_lane_change_length: f64,
}

impl PlanOptions {
    /// Ordinary planning: legal lane changes only, never inside junctions, at least
    /// [`MIN_LANE_CHANGE_LENGTH`] long.
    pub const STRICT: PlanOptions = PlanOptions {
        illegal_lane_change_penalty: None,
        min_lane_change_length: MIN_LANE_CHANGE_LENGTH,
    };
    /// Expanding route files: a change across a solid line or inside a junction costs 100 m
    /// extra, and may be as short as 2 m where a waypoint sits just past a junction in another
    /// lane than the junction leads to.
    pub const ROUTE_FILE: PlanOptions = PlanOptions {
        illegal_lane_change_penalty: Some(100.0),
        min_lane_change_length: 2.0,
    };
}

/// The outcome of a search: the legs, which start and which goal candidate they join.
pub(crate) struct Found {
    pub(crate) legs: Vec<Leg>,
    /// Index of the start candidate the path leaves from.
    pub(crate) start: usize,
    /// Total cost including the start's initial cost (m).
    pub(crate) cost: f64,
}

/// After the first goal candidate is reached, the search goes on until the queue's best estimate
/// exceeds that cost by this much (m), to price the other goal candidates too.
pub(crate) const CANDIDATE_MARGIN: f64 = 50.0;

impl RoutePlanner {
    /// The cheapest paths from the `starts` (candidate snaps of one pose, each with an initial
    /// cost) to each of the `goals` (candidate snaps of the next pose): one entry per goal, `None`
    /// for goals unreachable or more than [`CANDIDATE_MARGIN`] dearer than the cheapest.
    pub(crate) fn search(
        &self,
        starts: &[(LanePosition, f64)],
        goals: &[LanePosition],
        opts: &PlanOptions,
    ) -> Vec<Option<Found>> {
        let mut labels: Vec<Label> = Vec::with_capacity(256);
        let mut heap = BinaryHeap::new();
        let mut closed = vec![false; self.net.num_lanes()];
        let h = |lane: LaneId, pos: f64| {
            let p = self.at(lane, pos);
            goals
                .iter()
                .map(|g| (p.x - g.x).hypot(p.y - g.y))
                .fold(f64::INFINITY, f64::min)
        };
        let mut found: Vec<Option<Found>> = goals.iter().map(|_| None).collect();
        let mut best = f64::INFINITY;
        for (k, (st, g0)) in starts.iter().enumerate() {
            labels.push(Label {
                lane: st.lane,
                pos: st.dist,
                g: *g0,
                parent: usize::MAX,
                via: Via::Start(k),
                goal: None,
            });
            let idx = labels.len() - 1;
            heap.push(Entry {
                f: g0 + h(st.lane, st.dist),
                label: idx,
            });
            self.goal_check(&mut labels, &mut heap, idx, goals);
        }

        while let Some(Entry { f, label }) = heap.pop() {
            if f > best + CANDIDATE_MARGIN {
                break;
            }
            let cur = labels[label];
            if let Some(k) = cur.goal {
                if found[k].is_none() {
                    best = best.min(cur.g);
                    found[k] = Some(self.found(&labels, label));
                    if found.iter().all(Option::is_some) {
                        break;
                    }
                }
                continue;
            }
            if closed[cur.lane.index()] {
                continue;
            }
            closed[cur.lane.index()] = true;
            let rest = self.len(cur.lane) - cur.pos;
            for &next in &self.succ[cur.lane.index()] {
                let g = cur.g + rest.max(0.0);
                let l = Label {
                    lane: next,
                    pos: 0.0,
                    g,
                    parent: label,
                    via: Via::Successor,
                    goal: None,
                };
                self.arrive(&mut labels, &mut heap, &closed, goals, l, &h);
            }
            for plan in self.lane_changes(cur.lane, cur.pos, goals, opts) {
                let g = cur.g + (plan.b - cur.pos) + plan.penalty;
                let l = Label {
                    lane: plan.to,
                    pos: plan.to_dist,
                    g,
                    parent: label,
                    via: Via::Change {
                        side: plan.side,
                        a: plan.a,
                        b: plan.b,
                    },
                    goal: None,
                };
                self.arrive(&mut labels, &mut heap, &closed, goals, l, &h);
            }
        }
        found
    }

    /// Records an arrival label, queues it unless its lane is done, and queues every goal
    /// reachable from here along the lane.
    fn arrive(
        &self,
        labels: &mut Vec<Label>,
        heap: &mut BinaryHeap<Entry>,
        closed: &[bool],
        goals: &[LanePosition],
        label: Label,
        h: &impl Fn(LaneId, f64) -> f64,
    ) {
        let idx = labels.len();
        labels.push(label);
        if !closed[label.lane.index()] {
            heap.push(Entry {
                f: label.g + h(label.lane, label.pos),
                label: idx,
            });
        }
        self.goal_check(labels, heap, idx, goals);
    }

    fn goal_check(
        &self,
        labels: &mut Vec<Label>,
        heap: &mut BinaryHeap<Entry>,
        idx: usize,
        goals: &[LanePosition],
    ) {
        let l = labels[idx];
        for (k, goal) in goals.iter().enumerate() {
            if l.lane == goal.lane && l.pos <= goal.dist + 1e-9 {
                let g = l.g + (goal.dist - l.pos).max(0.0);
                labels.push(Label {
                    lane: goal.lane,
                    pos: goal.dist,
                    g,
                    parent: idx,
                    via: Via::Along,
                    goal: Some(k),
                });
                heap.push(Entry {
                    f: g,
                    label: labels.len() - 1,
                });
            }
        }
    }

    /// For each same-direction neighbour: the earliest legal lane change from distance `pos` on
    /// `lane`, and with [`PlanOptions::illegal_lane_change_penalty`] also an immediate change
    /// across a forbidding mark. A change into a goal's lane is shortened (not below
    /// [`MIN_LANE_CHANGE_LENGTH`]) so that it ends before the goal where possible.
    fn lane_changes(
        &self,
        lane: LaneId,
        pos: f64,
        goals: &[LanePosition],
        opts: &PlanOptions,
    ) -> Vec<ChangePlan> {
        let len = self.len(lane);
        let mut out = Vec::new();
        for edge in &self.changes[lane.index()] {
            let legal = edge
                .spans
                .iter()
                .find(|s| s.b - pos.max(s.a) >= MIN_LANE_CHANGE_LENGTH)
                .map(|span| (pos.max(span.a), span.b.min(len), LANE_CHANGE_PENALTY));
            let immediate_legal = legal.is_some_and(|(a, _, _)| a <= pos + 1e-9);
            let illegal = opts
                .illegal_lane_change_penalty
                .filter(|_| !immediate_legal && len - pos >= opts.min_lane_change_length)
                .map(|p| (pos, len, p));
            for (a, end, penalty) in legal.into_iter().chain(illegal) {
                let room = end - a;
                let mut l = LANE_CHANGE_LENGTH.min(room);
                let mut to_dist = self.dist_at_s(edge.to, self.at(lane, a + l).s);
                for goal in goals.iter().filter(|g| g.lane == edge.to) {
                    if to_dist > goal.dist {
                        let a_to = self.dist_at_s(edge.to, self.at(lane, a).s);
                        let shorter = goal.dist - a_to;
                        if shorter >= opts.min_lane_change_length && shorter < l {
                            l = shorter;
                            to_dist = self
                                .dist_at_s(edge.to, self.at(lane, a + l).s)
                                .min(goal.dist);
                        }
                    }
                }
                out.push(ChangePlan {
                    side: edge.side,
                    to: edge.to,
                    a,
                    b: a + l,
                    to_dist,
                    penalty,
                });
            }
        }
        out
    }

    /// Walks the parent chain of the goal label and turns it into legs.
    fn found(&self, labels: &[Label], goal: usize) -> Found {
        let mut chain = Vec::new();
        let mut i = goal;
        while i != usize::MAX {
            chain.push(i);
            i = labels[i].parent;
        }
        chain.reverse();
        let mut legs = Vec::new();
        let push_follow = |legs: &mut Vec<Leg>, lane: LaneId, from: f64, to: f64| {
            if to - from > 1e-6 {
                legs.push(Leg::Follow { lane, from, to });
            }
        };
        for w in chain.windows(2) {
            let (p, c) = (labels[w[0]], labels[w[1]]);
            match c.via {
                Via::Start(_) => {}
                Via::Along => push_follow(&mut legs, p.lane, p.pos, c.pos),
                Via::Successor => push_follow(&mut legs, p.lane, p.pos, self.len(p.lane)),
                Via::Change { side, a, b } => {
                    push_follow(&mut legs, p.lane, p.pos, a);
                    legs.push(Leg::Change {
                        from_lane: p.lane,
                        to_lane: c.lane,
                        side,
                        a,
                        b,
                        to_dist: c.pos,
                    });
                }
            }
        }
        let start = match labels[chain[0]].via {
            Via::Start(k) => k,
            _ => 0,
        };
        Found {
            legs,
            start,
            cost: labels[goal].g,
        }
    }
}

//! Lane occupancy lists: who is on each driving lane at the start of the step, sorted by
//! distance along it. NPCs are on their lane (lane-changers on both), the ego on every lane its
//! box touches. The junction manager and the NPC autopilot read them; nobody changes them during
//! the step, which keeps the NPC update order-independent.

use super::driving::Npc;
use super::ego::Ego;
use super::{EGO_SLOT, NONE};
use crate::roads::{LaneIx, Roads};

/// One occupant of a lane.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Occ {
    /// Distance of its centre along the lane (m).
    pub s: f64,
    /// Speed (m/s).
    pub v: f64,
    /// Half its length (m).
    pub half: f64,
    /// NPC index, or [`EGO_SLOT`].
    pub who: u32,
}

/// The occupancy lists of every driving lane, in one flat array (counting sort by lane).
#[derive(Debug, Clone)]
pub(crate) struct Occupancy {
    start: Vec<u32>,
    occ: Vec<Occ>,
    count: Vec<u32>,
}

impl Occupancy {
    /// Empty lists for `n_lanes` lanes.
    pub(crate) fn new(n_lanes: usize) -> Occupancy {
        Occupancy {
            start: vec![0; n_lanes + 1],
            occ: Vec::new(),
            count: vec![0; n_lanes],
        }
    }

    /// Rebuilds the lists from the NPCs and the ego.
    pub(crate) fn rebuild(&mut self, npcs: &[Npc], ego: Option<&Ego>) {
        let n_lanes = self.count.len();
        self.count.iter_mut().for_each(|c| *c = 0);
        let mut total = 0usize;
        for n in npcs.iter().filter(|n| n.active) {
            self.count[n.path[0] as usize] += 1;
            total += 1;
            if n.change_from != NONE {
                self.count[n.change_from as usize] += 1;
                total += 1;
            }
        }
        if let Some(e) = ego {
            for &(lane, _) in &e.occupancy[..e.n_occ] {
                self.count[lane as usize] += 1;
                total += 1;
            }
        }
        let mut acc = 0u32;
        for i in 0..n_lanes {
            self.start[i] = acc;
            acc += self.count[i];
        }
        self.start[n_lanes] = acc;
        self.occ.clear();
        self.occ.resize(
            total,
            Occ {
                s: 0.0,
                v: 0.0,
                half: 0.0,
                who: NONE,
            },
        );
        self.count.iter_mut().for_each(|c| *c = 0);
        let put = |occ: &mut Vec<Occ>, count: &mut Vec<u32>, lane: LaneIx, o: Occ| {
            let slot = self.start[lane as usize] + count[lane as usize];
            count[lane as usize] += 1;
            occ[slot as usize] = o;
        };
        for (i, n) in npcs.iter().enumerate().filter(|(_, n)| n.active) {
            let o = Occ {
                s: n.s,
                v: n.v,
                half: 0.5 * n.length,
                who: i as u32,
            };
            put(&mut self.occ, &mut self.count, n.path[0], o);
            if n.change_from != NONE {
                let o = Occ {
                    s: n.s + n.change_offset,
                    ..o
                };
                put(&mut self.occ, &mut self.count, n.change_from, o);
            }
        }
        if let Some(e) = ego {
            let v = e.vehicle.state.speed();
            let half = 0.5 * e.vehicle.params.length;
            for &(lane, s) in &e.occupancy[..e.n_occ] {
                put(
                    &mut self.occ,
                    &mut self.count,
                    lane,
                    Occ {
                        s,
                        v,
                        half,
                        who: EGO_SLOT,
                    },
                );
            }
        }
        for i in 0..n_lanes {
            let (a, b) = (self.start[i] as usize, self.start[i + 1] as usize);
            if b - a > 1 {
                self.occ[a..b].sort_unstable_by(|x, y| x.s.total_cmp(&y.s).then(x.who.cmp(&y.who)));
            }
        }
    }

    /// The occupants of `lane`, by distance along it.
    pub(crate) fn occupants(&self, lane: LaneIx) -> &[Occ] {
        let i = lane as usize;
        &self.occ[self.start[i] as usize..self.start[i + 1] as usize]
    }

    /// Whether no one but `me` occupies `lanes` ahead of distance `s` on the first of them.
    pub(crate) fn clear_ahead(&self, lanes: &[LaneIx], s: f64, me: u32) -> bool {
        self.first_ahead(lanes, s, me).is_none()
    }

    /// The first occupant of `lanes` (other than `me`) beyond distance `from[k]` on lane `k`.
    pub(crate) fn first_beyond(&self, lanes: &[(LaneIx, f64)], me: u32) -> Option<u32> {
        lanes.iter().find_map(|&(lane, from)| {
            self.occupants(lane)
                .iter()
                .find(|o| o.who != me && o.s > from)
                .map(|o| o.who)
        })
    }

    /// The first occupant that keeps [`Occupancy::clear_ahead`] from holding, if any.
    pub(crate) fn first_ahead(&self, lanes: &[LaneIx], s: f64, me: u32) -> Option<u32> {
        lanes.iter().enumerate().find_map(|(k, &lane)| {
            self.occupants(lane)
                .iter()
                .find(|o| !(o.who == me || (k == 0 && o.s <= s)))
                .map(|o| o.who)
        })
    }

    /// The nearest vehicle (other than `me`) ahead of one `to_merge` m (centre) from the end of
    /// junction lane `lane`, on the other lanes that merge with it
    /// ([`crate::roads::Lane::merges_with`]), by distance to the merge; with its own distance
    /// (centre) to the merge. The vehicle behind follows it there.
    pub(crate) fn merge_leader(
        &self,
        roads: &Roads,
        lane: LaneIx,
        to_merge: f64,
        me: u32,
    ) -> Option<(Occ, f64)> {
        let l = &roads.lanes[lane as usize];
        // Junction lanes only.
        l.junction?;
        let mut best: Option<(Occ, f64)> = None;
        for &other in &l.merges_with {
            let len = roads.lanes[other as usize].length;
            let occ = self.occupants(other);
            // By distance along `other`: those ahead are the ones nearer its end.
            let from = occ.partition_point(|o| len - o.s >= to_merge);
            if let Some(o) = occ[from..].iter().find(|o| o.who != me) {
                let d = len - o.s;
                if best.is_none_or(|b| d > b.1) {
                    best = Some((*o, d));
                }
            }
        }
        best
    }
}

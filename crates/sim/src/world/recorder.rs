//! The world's own event recorder: every infraction, this step's events, the traffic counters
//! and the log of contacts between actors other than the ego.

use super::{CONTACT_LOG_LEN, TrafficStats};
use crate::collision::ObjectKind;
use crate::mechanics::EventHandler;
use crate::scoring::Infraction;

/// What the subsystems reported, for the step result and the read-only queries.
#[derive(Debug, Clone, Default)]
pub(crate) struct Recorder {
    /// Every infraction so far.
    pub infractions: Vec<Infraction>,
    /// The infractions of the step under way.
    step_events: Vec<Infraction>,
    /// Traffic counters.
    pub stats: TrafficStats,
    /// Non-ego contacts begun `(t, a, b)`, the first [`CONTACT_LOG_LEN`].
    pub contact_log: Vec<(f64, u32, u32)>,
}

impl Recorder {
    /// Starts a step with no events.
    pub(crate) fn begin_step(&mut self) {
        self.step_events.clear();
    }

    /// The infractions of the step just ended.
    pub(crate) fn take_step_events(&mut self) -> Vec<Infraction> {
        std::mem::take(&mut self.step_events)
    }
}

impl EventHandler for Recorder {
    fn on_infraction(&mut self, infraction: Infraction) {
        self.infractions.push(infraction.clone());
        self.step_events.push(infraction);
    }

    fn on_npc_contact(&mut self, t: f64, a: u32, b: u32, kinds: (ObjectKind, ObjectKind)) {
        if self.contact_log.len() < CONTACT_LOG_LEN {
            self.contact_log.push((t, a, b));
        }
        if kinds.0 != ObjectKind::Pedestrian && kinds.1 != ObjectKind::Pedestrian {
            self.stats.npc_collisions += 1;
        } else {
            self.stats.npc_pedestrian_collisions += 1;
        }
    }

    fn on_respawn(&mut self) {
        self.stats.respawns += 1;
    }

    fn on_lane_change(&mut self) {
        self.stats.lane_changes += 1;
    }

    fn on_crossing(&mut self) {
        self.stats.crossings += 1;
    }

    fn on_npc_still(&mut self, seconds: f64) {
        self.stats.max_npc_still_s = self.stats.max_npc_still_s.max(seconds);
    }
}

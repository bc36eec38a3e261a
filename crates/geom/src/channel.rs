//! The BEV semantic channels (SPEC §1 / thesis §3.3, the thesis code's order), defined once.
//!
//! [`Channel`], [`Channel::ALL`], the names, and the index constants ([`ROAD`], ...) all come
//! from the one table below, so adding a channel is one line there plus a bump of
//! [`CHANNEL_TABLE_VERSION`].

use serde::{Deserialize, Serialize};

/// Version of the channel table; bumped whenever a channel is added, removed, renamed or
/// reordered, so files that record channel lists can tell which table wrote them.
pub const CHANNEL_TABLE_VERSION: u32 = 1;

/// Defines [`Channel`], its table and the index constants from one list of
/// `doc, Variant = index, "name", CONST;` rows.
macro_rules! channel_table {
    ($($(#[doc = $doc:literal])+ $variant:ident = $index:literal, $name:literal, $konst:ident;)+) => {
        /// One semantic class of the BEV (SPEC §1). The discriminant is the channel index of the
        /// full frame; the serde name is [`Channel::name`].
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        pub enum Channel {
            $($(#[doc = $doc])+ #[serde(rename = $name)] $variant = $index,)+
        }

        impl Channel {
            /// All classes in SPEC order (the default frame layout).
            pub const ALL: [Channel; COUNT] = [$(Channel::$variant,)+];

            /// The snake_case name used in JSON, model files and on the command line (`road`,
            /// `route_lanes`, ...).
            pub const fn name(self) -> &'static str {
                match self {
                    $(Channel::$variant => $name,)+
                }
            }
        }

        $($(#[doc = $doc])+ pub const $konst: usize = Channel::$variant as usize;)+
    };
}

channel_table! {
    /// 0: drivable surface (driving lanes and junction areas).
    Road = 0, "road", ROAD;
    /// 1: lanes of the planned route the ego may drive in (same direction, incl. lane-change
    /// targets).
    RouteLanes = 1, "route_lanes", ROUTE_LANES;
    /// 2: driving lanes the ego must not be in (opposite direction, off-route).
    OtherLanes = 2, "other_lanes", OTHER_LANES;
    /// 3: lane area from a red or yellow light's stop line into the junction.
    RedYellowLanes = 3, "red_yellow_lanes", RED_YELLOW_LANES;
    /// 4: the same for green lights.
    GreenLanes = 4, "green_lanes", GREEN_LANES;
    /// 5: painted lines (solid, and broken as dashes).
    LaneMarkings = 5, "lane_markings", LANE_MARKINGS;
    /// 6: other vehicles' oriented boxes.
    Vehicles = 6, "vehicles", VEHICLES;
    /// 7: the ego's own box.
    Agent = 7, "agent", AGENT;
    /// 8: a light's stop-line shape while green.
    GreenLights = 8, "green_lights", GREEN_LIGHTS;
    /// 9: the same while red or yellow.
    RedYellowLights = 9, "red_yellow_lights", RED_YELLOW_LIGHTS;
    /// 10: pedestrians (discs).
    Pedestrians = 10, "pedestrians", PEDESTRIANS;
    /// 11: everything that is not road: exactly the complement of [`Channel::Road`].
    Offroad = 11, "offroad", OFFROAD;
}

/// Number of channels in the full frame.
pub const COUNT: usize = 12;

/// Channel names in index order, as [`Channel::name`] spells them.
pub const NAMES: [&str; COUNT] = {
    let mut names = [""; COUNT];
    let mut k = 0;
    while k < COUNT {
        names[k] = Channel::ALL[k].name();
        k += 1;
    }
    names
};

impl Channel {
    /// Number of channels in the full frame.
    pub const COUNT: usize = COUNT;

    /// The index of this class in the full frame.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The class named `name` (as [`Channel::name`] spells it), if any.
    pub fn from_name(name: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|c| c.name() == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_consistent() {
        for (k, ch) in Channel::ALL.iter().enumerate() {
            assert_eq!(ch.index(), k);
            assert_eq!(Channel::from_name(ch.name()), Some(*ch));
            assert_eq!(NAMES[k], ch.name());
            let json = serde_json::to_string(ch).unwrap();
            assert_eq!(json, format!("\"{}\"", ch.name()));
            assert_eq!(serde_json::from_str::<Channel>(&json).unwrap(), *ch);
        }
        assert_eq!(Channel::from_name("no_such_channel"), None);
        assert_eq!((ROAD, OFFROAD), (0, 11));
    }
}

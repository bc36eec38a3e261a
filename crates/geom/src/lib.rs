//! Geometry defined once for the whole workspace: angle wrapping ([`wrap_angle`]), 2-D poses and
//! the ego ↔ world transform ([`Pose2`]), the BEV pixel ↔ ego-frame transform of SPEC §1
//! ([`pixel_center`], [`ego_to_pixel`]), the point–segment distance ([`segment_distance_2`]) and
//! crossing ([`segments_cross`]), and the table of BEV semantic channels ([`Channel`]).
//!
//! Every crate that needs one of these uses it from here, so the conventions (and the last bits
//! of the floating-point results) cannot drift apart between copies.

mod angle;
pub mod channel;
mod pixel;
mod pose;
mod segment;

pub use angle::wrap_angle;
pub use channel::{CHANNEL_TABLE_VERSION, Channel};
pub use pixel::{ego_to_pixel, pixel_center};
pub use pose::{Frame2, Pose2};
pub use segment::{segment_distance_2, segments_cross};

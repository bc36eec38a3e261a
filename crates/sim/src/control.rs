//! The CARLA-style vehicle control the simulator takes, and its sanitisation.
//!
//! Sign convention (SPEC §1): `steer > 0` turns **left**, i.e. counter-clockwise in the OpenDRIVE
//! world frame (CARLA's own `steer > 0` turns right because its frame is left-handed; converting a
//! CARLA control therefore negates `steer`).

use serde::{Deserialize, Serialize};

/// One control command, as CARLA's `VehicleControl` without the hand brake and with the gearbox
/// reduced to its `reverse` flag.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Control {
    /// Accelerator pedal in `[0, 1]`.
    pub throttle: f64,
    /// Brake pedal in `[0, 1]`.
    pub brake: f64,
    /// Steering wheel in `[-1, 1]`; `+1` is full lock to the left (counter-clockwise).
    pub steer: f64,
    /// Reverse gear: the throttle pushes the car backwards (up to
    /// [`crate::VehicleParams::max_reverse_speed`]). Engaged while the car still rolls forwards,
    /// the throttle does nothing until it has stopped. Absent in JSON means `false`.
    #[serde(default)]
    pub reverse: bool,
}

/// What [`Control::sanitized`] had to repair; all `false` for a valid control.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ControlWarning {
    /// At least one field was NaN or infinite and was replaced by 0.
    pub non_finite: bool,
    /// At least one finite field was outside its range and was clamped.
    pub out_of_range: bool,
}

impl ControlWarning {
    /// Whether anything had to be repaired.
    pub fn any(self) -> bool {
        self.non_finite || self.out_of_range
    }
}

impl Control {
    /// Full brake, no throttle, wheels straight: what a stopped agent sends.
    pub const BRAKE: Control = Control {
        throttle: 0.0,
        brake: 1.0,
        steer: 0.0,
        reverse: false,
    };

    /// Builds a control from the model action `a = (acc, steer) ∈ [-1, 1]²` of thesis eq. 4.11:
    /// `acc > 0` is throttle, `acc < 0` is brake. Out-of-range values are clamped later by
    /// [`Control::sanitized`].
    pub fn from_action(acc: f64, steer: f64) -> Control {
        Control {
            throttle: acc.max(0.0),
            brake: (-acc).max(0.0),
            steer,
            reverse: false,
        }
    }

    /// Returns a control whose fields are finite and in range, and what had to be repaired:
    /// NaN/±∞ becomes 0 (no pedal, straight wheels), finite values are clamped to their ranges.
    pub fn sanitized(self) -> (Control, ControlWarning) {
        let mut warning = ControlWarning::default();
        let mut fix = |value: f64, lo: f64, hi: f64| -> f64 {
            if !value.is_finite() {
                warning.non_finite = true;
                0.0
            } else if value < lo || value > hi {
                warning.out_of_range = true;
                value.clamp(lo, hi)
            } else {
                value
            }
        };
        let control = Control {
            throttle: fix(self.throttle, 0.0, 1.0),
            brake: fix(self.brake, 0.0, 1.0),
            steer: fix(self.steer, -1.0, 1.0),
            reverse: self.reverse,
        };
        (control, warning)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn valid_control_is_untouched() {
        let c = Control {
            throttle: 0.3,
            brake: 0.0,
            steer: -0.5,
            reverse: true,
        };
        assert_eq!(c.sanitized(), (c, ControlWarning::default()));
    }

    #[test]
    fn nan_and_out_of_range_are_repaired_with_a_warning() {
        let (c, w) = Control {
            throttle: f64::NAN,
            brake: 2.0,
            steer: f64::NEG_INFINITY,
            reverse: false,
        }
        .sanitized();
        assert_eq!(
            c,
            Control {
                throttle: 0.0,
                brake: 1.0,
                steer: 0.0,
                reverse: false,
            }
        );
        assert!(w.non_finite && w.out_of_range && w.any());
    }

    #[test]
    fn action_maps_to_pedals() {
        let c = Control::from_action(-0.4, 0.2);
        assert_eq!((c.throttle, c.brake, c.steer), (0.0, 0.4, 0.2));
        let c = Control::from_action(0.7, 0.0);
        assert_eq!((c.throttle, c.brake), (0.7, 0.0));
        assert!(!c.reverse);
    }

    #[test]
    fn json_without_reverse_is_a_forward_control() {
        let c: Control = serde_json::from_str(r#"{"throttle": 0.5, "brake": 0.0, "steer": 0.1}"#)
            .expect("a control without the reverse field");
        assert!(!c.reverse);
    }
}

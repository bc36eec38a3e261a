//! Angle wrapping.

use std::f64::consts::{PI, TAU};

/// `a` wrapped into (−π, π], differing from `a` by a whole number of turns.
///
/// Exact for inputs already in range (they come back unchanged, bit for bit), because `%` on
/// `f64` is exact; outside the range the result is off by at most the rounding of one ±τ. NaN
/// and ±∞ give NaN.
pub fn wrap_angle(a: f64) -> f64 {
    let r = a % TAU;
    if r > PI {
        r - TAU
    } else if r <= -PI {
        r + TAU
    } else {
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::RngSeed;

    #[test]
    fn wraps_to_the_half_open_range() {
        assert_eq!(wrap_angle(0.0), 0.0);
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert_eq!(wrap_angle(TAU), 0.0);
        assert!((wrap_angle(7.0) - (7.0 - TAU)).abs() < 1e-12);
        assert!((wrap_angle(-7.0) - (TAU - 7.0)).abs() < 1e-12);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert_eq!(wrap_angle(1.0), 1.0);
        assert_eq!(wrap_angle(-3.0), -3.0);
    }

    #[test]
    fn non_finite_gives_nan() {
        assert!(wrap_angle(f64::NAN).is_nan());
        assert!(wrap_angle(f64::INFINITY).is_nan());
        assert!(wrap_angle(f64::NEG_INFINITY).is_nan());
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 512,
            rng_seed: RngSeed::Fixed(21),
            ..ProptestConfig::default()
        })]
        /// The result is in (−π, π] and a whole number of turns away from the input.
        #[test]
        fn in_range_and_whole_turns_away(a in -1.0e4..1.0e4f64) {
            let r = wrap_angle(a);
            prop_assert!(r > -PI && r <= PI, "{a} -> {r}");
            let turns = (a - r) / TAU;
            prop_assert!((turns - turns.round()).abs() < 1e-9, "{a} -> {r}");
        }

        /// Inputs already in range come back unchanged.
        #[test]
        fn identity_in_range(a in -PI..=PI) {
            prop_assume!(a > -PI);
            prop_assert_eq!(wrap_angle(a).to_bits(), a.to_bits());
        }
    }
}

//! The intruder's behaviour models: how it picks its turn each step.
//!
//! The paper solves against an intruder that turns uniformly at random and names circling
//! and intercepting intruders as future work; straight flight is the opposite-flight
//! experiment; a pursuer follows own altitude too, in 3-D. Every behaviour consumes exactly
//! one random draw per step, whether it uses it or not, so that paired simulations stay on
//! common random numbers.

use super::geometry::{Pose, Turn};
use super::params::IntruderBehaviour;

/// The intruder's turn this step, from its behaviour, both poses and one random draw.
/// `circling` is the direction a circling intruder keeps turning.
pub fn intruder_turn(
    behaviour: IntruderBehaviour,
    intruder: &Pose,
    own: &Pose,
    circling: Turn,
    bank_rad: f64,
    draw: u64,
) -> Turn {
    match behaviour {
        IntruderBehaviour::Random => Turn::ALL[(draw % 3) as usize],
        IntruderBehaviour::Straight => Turn::Straight,
        IntruderBehaviour::Circling => circling,
        IntruderBehaviour::Intercepting | IntruderBehaviour::Pursuing => {
            intruder.turn_towards(own.x_m, own.y_m, bank_rad)
        }
    }
}

/// A pursuer's vertical rate for the coming step of `step_s` (up positive, m/s): towards
/// own altitude at up to `fastest_mps`, onto it if that is closer than a step. Other
/// behaviours keep their rate (`None`).
pub fn pursuit_vertical_rate_mps(
    behaviour: IntruderBehaviour,
    intruder_z_m: f64,
    own_z_m: f64,
    fastest_mps: f64,
    step_s: f64,
) -> Option<f64> {
    (behaviour == IntruderBehaviour::Pursuing)
        .then(|| ((own_z_m - intruder_z_m) / step_s).clamp(-fastest_mps, fastest_mps))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_6};

    #[test]
    fn random_intruder_uses_all_three_turns_equally() {
        let p = Pose::new(0.0, 0.0, 0.0);
        let mut counts = [0; 3];
        for draw in 0..3000u64 {
            counts[intruder_turn(
                IntruderBehaviour::Random,
                &p,
                &p,
                Turn::Left,
                FRAC_PI_6,
                draw.wrapping_mul(0x9E37_79B9_7F4A_7C15),
            )
            .index()] += 1;
        }
        assert!(
            counts.iter().all(|&c| (900..1100).contains(&c)),
            "{counts:?}"
        );
    }

    #[test]
    fn only_a_pursuer_follows_own_altitude_and_never_past_it() {
        let rate = |b, intruder_z_m, own_z_m| {
            pursuit_vertical_rate_mps(b, intruder_z_m, own_z_m, 1.0, 1.0)
        };
        assert_eq!(rate(IntruderBehaviour::Pursuing, 5.0, 0.0), Some(-1.0));
        assert_eq!(rate(IntruderBehaviour::Pursuing, -5.0, 0.0), Some(1.0));
        assert_eq!(rate(IntruderBehaviour::Pursuing, 0.25, 0.0), Some(-0.25));
        assert_eq!(rate(IntruderBehaviour::Pursuing, 0.0, 0.0), Some(0.0));
        for b in [
            IntruderBehaviour::Random,
            IntruderBehaviour::Straight,
            IntruderBehaviour::Circling,
            IntruderBehaviour::Intercepting,
        ] {
            assert_eq!(rate(b, 5.0, 0.0), None, "{b:?}");
        }
    }

    #[test]
    fn interceptor_turns_towards_own_aircraft() {
        let intruder = Pose::new(0.0, 10.0, -FRAC_PI_2);
        let own_to_the_east = Pose::new(10.0, 0.0, FRAC_PI_2);
        assert_eq!(
            intruder_turn(
                IntruderBehaviour::Intercepting,
                &intruder,
                &own_to_the_east,
                Turn::Left,
                FRAC_PI_6,
                0
            ),
            Turn::Left
        );
        let own_ahead = Pose::new(0.0, 0.0, FRAC_PI_2);
        assert_eq!(
            intruder_turn(
                IntruderBehaviour::Intercepting,
                &intruder,
                &own_ahead,
                Turn::Left,
                FRAC_PI_6,
                0
            ),
            Turn::Straight
        );
    }
}

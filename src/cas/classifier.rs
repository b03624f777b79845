//! From own pose and intruder positions to the one observation the policy was solved for.
//!
//! The sensor model is eqs. (7)–(9) (`encounter::geometry::observe`, the very function the
//! solver's model uses). With several intruders the policy still takes one observation, so
//! one intruder must be chosen: the **nearest one inside the detection sector** (ahead and
//! within range). It is the one that can reach own aircraft first at equal speeds, and an
//! intruder outside the sector cannot be seen by the modelled sensor anyway. Ties go to the
//! lowest id, so the choice never depends on the order tracks arrive in.

use crate::encounter::geometry::{observe, Observation, Pose};

/// An intruder's horizontal position in the paper's frame, with an identifier (the
/// ICAO address in flight, an index in simulation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intruder {
    pub id: u32,
    pub x_m: f64,
    pub y_m: f64,
}

/// The classification of one sensor period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Classification {
    pub observation: Observation,
    /// The intruder the observation is about (`None` when nothing is detected).
    pub threat: Option<Intruder>,
    /// Its distance, metres.
    pub distance_m: Option<f64>,
}

/// Classifies `intruders` as seen from `own` with detection range `range_m`.
pub fn classify(own: &Pose, intruders: &[Intruder], range_m: f64) -> Classification {
    let threat = intruders
        .iter()
        .filter(|i| observe(own, i.x_m, i.y_m, range_m).is_detection())
        .map(|i| (own.distance_to(i.x_m, i.y_m), *i))
        .min_by(|(da, a), (db, b)| da.total_cmp(db).then(a.id.cmp(&b.id)));
    match threat {
        Some((d, i)) => Classification {
            observation: observe(own, i.x_m, i.y_m, range_m),
            threat: Some(i),
            distance_m: Some(d),
        },
        None => Classification {
            observation: Observation::None,
            threat: None,
            distance_m: None,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn at(id: u32, x_m: f64, y_m: f64) -> Intruder {
        Intruder { id, x_m, y_m }
    }

    fn own() -> Pose {
        Pose::new(0.0, 0.0, FRAC_PI_2)
    }

    /// One intruder, classified from `own`.
    fn seen(own: Pose, x_m: f64, y_m: f64) -> Observation {
        classify(&own, &[at(1, x_m, y_m)], 10.0).observation
    }

    #[test]
    fn hand_worked_cases_of_equations_seven_to_nine() {
        // Own at (2, 1) flying West (θ = π): sin θ = 0, cos θ = −1. Intruder at (−1, 5):
        // x′ = Δx·sin θ − Δy·cos θ = 4, y′ = Δx·cos θ + Δy·sin θ = 3, d = 5 → ahead, right.
        let west = Pose::new(2.0, 1.0, std::f64::consts::PI);
        let (xr, yr) = west.body_frame(-1.0, 5.0);
        assert!((xr - 4.0).abs() < 1e-12 && (yr - 3.0).abs() < 1e-12);
        assert_eq!(seen(west, -1.0, 5.0), Observation::Right);
        // Mirrored to the South of the track: left.
        assert_eq!(seen(west, -1.0, -3.0), Observation::Left);
        // Behind (y′ = −3): not seen, however close.
        assert_eq!(seen(west, 5.0, 1.0), Observation::None);
    }

    #[test]
    fn the_boundaries_of_the_detection_sector() {
        // Flying East (θ = 0) the body frame is exact: x′ = −Δy, y′ = Δx.
        let east = Pose::new(0.0, 0.0, 0.0);
        assert_eq!(
            seen(east, 0.0, 4.0),
            Observation::Left,
            "y′ = 0 abeam: seen"
        );
        assert_eq!(
            seen(east, 0.0, -4.0),
            Observation::Right,
            "y′ = 0 on the right"
        );
        assert_eq!(seen(east, -1e-9, 4.0), Observation::None, "just behind");
        assert_eq!(
            seen(east, 6.0, 0.0),
            Observation::Right,
            "x′ = 0 dead ahead is R"
        );
        assert_eq!(
            seen(east, 6.0, 1e-9),
            Observation::Left,
            "just left of ahead"
        );
        assert_eq!(
            seen(east, 10.0, 0.0),
            Observation::Right,
            "d = r is detected"
        );
        assert_eq!(seen(east, 6.0, 8.0), Observation::Left, "d = r at an angle");
        assert_eq!(seen(east, 10.0 + 1e-9, 0.0), Observation::None, "d > r");
        let c = classify(&east, &[at(4, 6.0, -8.0)], 10.0);
        assert_eq!(c.distance_m, Some(10.0));
    }

    #[test]
    fn the_nearest_detected_intruder_is_the_threat() {
        let far_left = at(1, -3.0, 8.0);
        let near_right = at(2, 2.0, 3.0);
        let c = classify(&own(), &[far_left, near_right], 10.0);
        assert_eq!(c.observation, Observation::Right);
        assert_eq!(c.threat.map(|t| t.id), Some(2));
    }

    #[test]
    fn a_nearer_intruder_behind_does_not_hide_one_ahead() {
        let behind = at(1, 0.5, -1.0);
        let ahead = at(2, -1.0, 9.0);
        let c = classify(&own(), &[behind, ahead], 10.0);
        assert_eq!(
            (c.observation, c.threat.map(|t| t.id)),
            (Observation::Left, Some(2))
        );
    }

    #[test]
    fn nothing_in_the_sector_is_n_whatever_the_order() {
        let a = at(1, 0.0, 11.0);
        let b = at(2, 3.0, -2.0);
        assert_eq!(
            classify(&own(), &[a, b], 10.0).observation,
            Observation::None
        );
        assert_eq!(
            classify(&own(), &[b, a], 10.0),
            classify(&own(), &[a, b], 10.0)
        );
        assert_eq!(classify(&own(), &[], 10.0).threat, None);
    }

    #[test]
    fn equal_distances_go_to_the_lowest_id() {
        let a = at(9, -2.0, 4.0);
        let b = at(3, 2.0, 4.0);
        assert_eq!(
            classify(&own(), &[a, b], 10.0).threat.map(|t| t.id),
            Some(3)
        );
        assert_eq!(
            classify(&own(), &[b, a], 10.0).threat.map(|t| t.id),
            Some(3)
        );
    }
}

//! From own pose and intruder tracks to the one observation the policy was solved for.
//!
//! The sensor model is [`SensorModel`] (`encounter::sensor`, the very code the solver's
//! model uses): the paper's L/R/N or the informed one. With several intruders the policy
//! still takes one observation, so one intruder must be chosen: the **nearest one the
//! sensor can see** (L/R/N: ahead and within range; informed: within range all around). It
//! is the one that can reach own aircraft first at equal speeds, and an intruder the
//! sensor cannot see is not in the modelled picture anyway. Ties go to the lowest id, so
//! the choice never depends on the order tracks arrive in. Ranking by urgency instead
//! (closing intruders first, by τ = range / closing speed, as TCAS ranks threats) was
//! measured on the two- and three-intruder scenarios: more NMACs in 8 of 12
//! controller × vehicle × scenario rows, all six three-intruder ones among them
//! (docs/experiments.md, "Several intruders").

use crate::encounter::geometry::Observation;
use crate::encounter::params::Nearest;
pub use crate::encounter::sensor::{Intruder, Own};
use crate::encounter::sensor::{SensorModel, NOT_DETECTED};

/// The classification of one sensor period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Classification {
    /// The sensor model's observation index (0 is N in every model).
    pub observation: usize,
    /// The intruder the observation is about (`None` when nothing is detected).
    pub threat: Option<Intruder>,
    /// Its distance, metres.
    pub distance_m: Option<f64>,
    /// Whether it reads closing ([`SensorModel::closing`]; false when nothing is detected).
    pub closing: bool,
    /// The threat's side in own body frame, L or R (N when nothing is detected): what the
    /// daemon reports to the pilot, whatever the sensor model.
    pub side: Observation,
}

impl Classification {
    /// The threat as the release's altitude rule sees it (`None` when nothing is detected).
    pub fn nearest(&self) -> Option<Nearest> {
        self.distance_m.map(|distance_m| Nearest {
            distance_m,
            closing: self.closing,
        })
    }
}

/// Classifies `intruders` as `sensor` sees them from `own`.
pub fn classify(sensor: &SensorModel, own: &Own, intruders: &[Intruder]) -> Classification {
    let threat = intruders
        .iter()
        .filter(|i| sensor.sees(&own.pose, i.x_m, i.y_m))
        .map(|i| (own.pose.distance_to(i.x_m, i.y_m), *i))
        .min_by(|(da, a), (db, b)| da.total_cmp(db).then(a.id.cmp(&b.id)));
    match threat {
        Some((d, i)) => {
            let observation = sensor.observe(own, &i);
            Classification {
                observation,
                threat: Some(i),
                distance_m: Some(d),
                closing: sensor.closing(observation),
                side: if own.pose.body_frame(i.x_m, i.y_m).0 < 0.0 {
                    Observation::Left
                } else {
                    Observation::Right
                },
            }
        }
        None => Classification {
            observation: NOT_DETECTED,
            threat: None,
            distance_m: None,
            closing: false,
            side: Observation::None,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encounter::geometry::Pose;
    use std::f64::consts::FRAC_PI_2;

    fn at(id: u32, x_m: f64, y_m: f64) -> Intruder {
        Intruder::at(id, x_m, y_m)
    }

    /// The classification by the paper's sensor, with its observation as L/R/N.
    #[derive(Debug, PartialEq)]
    struct Lrn {
        observation: Observation,
        threat: Option<Intruder>,
        distance_m: Option<f64>,
    }

    /// The paper's sensor with range `range_m`, from `own` flying at 1 m/s.
    fn classify(own: &Pose, intruders: &[Intruder], range_m: f64) -> Lrn {
        let c = super::classify(
            &SensorModel::lrn(range_m),
            &Own::flying(*own, 1.0),
            intruders,
        );
        let observation = Observation::from_index(c.observation).unwrap();
        if observation.is_detection() {
            assert_eq!(c.side, observation, "ahead, the side is the observation");
        }
        Lrn {
            observation,
            threat: c.threat,
            distance_m: c.distance_m,
        }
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

    #[test]
    fn the_informed_sensor_sees_the_nearest_intruder_all_around() {
        let sensor = SensorModel::Informed {
            range_m: 15.0,
            sectors: 8,
            bin_edges_m: vec![5.0, 10.0],
            altitude_edges_m: vec![],
            rate_edges_mps: vec![],
            closing_within_s: f64::INFINITY,
            closing_dmod_m: 0.0,
        };
        let own = Own::flying(own(), 1.0);
        // Behind and a little right, at rest while we fly away from it: opening.
        let behind = at(1, 0.5, -3.0);
        let ahead = at(2, -1.0, 9.0);
        let c = super::classify(&sensor, &own, &[ahead, behind]);
        assert_eq!(c.threat.map(|t| t.id), Some(1));
        assert_eq!(sensor.name(c.observation), "b135-180/r0-5/out");
        assert_eq!(c.side, Observation::Right);
        let none = super::classify(&sensor, &own, &[at(3, 0.0, -15.5)]);
        assert_eq!(
            (none.observation, none.side),
            (NOT_DETECTED, Observation::None)
        );
    }
}

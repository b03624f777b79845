//! What the policy observes of an intruder: the paper's one bit of bearing, or what ADS-B
//! already tells.
//!
//! `[sensor] observations` in the model file picks the observation model:
//! - `"lrn"` (the paper's eqs. 7–9, the default): L or R when the intruder is ahead (front
//!   half-disc) within the detection range, N otherwise.
//! - `"informed"`: every intruder within the detection range, all around, classified by
//!   bearing sector (`bearing_sectors`) ×
//!   range bin (`range_bins_m`, the inner bin edges) × closing or opening (the sign of the
//!   range rate); N when none is within range. Sector 0 starts dead ahead and sectors count
//!   clockwise, so with an even number of sectors an intruder's side (left or right of the
//!   track, the paper's one bit) is always known, also dead ahead. ADS-B's position error enters the model as
//!   `position_sigma_m` (see [`crate::encounter::EncounterModel`]).
//!
//! Observation 0 is N in both models. This module is the one place that maps an intruder to
//! an observation: the solver's model, the simulator and the daemon all call
//! [`SensorModel::observe`], so a policy flies with the sensor it was solved for.

use std::f64::consts::PI;

use rand::Rng as _;

use crate::rng::Rng;

use super::geometry::{observe, Pose};
use super::params::{ObservationKind, Sensor};

/// An intruder as the sensor reports it: position and ground velocity in the paper's frame
/// (x East, y North), altitude and vertical rate, with an identifier (the ICAO address in
/// flight, an index in simulation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intruder {
    pub id: u32,
    pub x_m: f64,
    pub y_m: f64,
    pub vx_mps: f64,
    pub vy_mps: f64,
    /// Altitude above the mission's, up positive, m (0 where altitude is not modelled).
    pub z_m: f64,
    /// Vertical rate, up positive, m/s.
    pub vz_mps: f64,
}

impl Intruder {
    /// A track at rest (the tests' intruders).
    #[cfg(test)]
    pub fn at(id: u32, x_m: f64, y_m: f64) -> Intruder {
        Intruder {
            id,
            x_m,
            y_m,
            vx_mps: 0.0,
            vy_mps: 0.0,
            z_m: 0.0,
            vz_mps: 0.0,
        }
    }

    /// The track as reported with a position error of (East, North) m.
    pub fn reported_with(self, [ex, ey]: [f64; 2]) -> Intruder {
        Intruder {
            x_m: self.x_m + ex,
            y_m: self.y_m + ey,
            ..self
        }
    }

    /// A level track flying `pose`'s heading at `speed_mps`, at the mission's altitude.
    pub fn flying(id: u32, pose: &Pose, speed_mps: f64) -> Intruder {
        let (s, c) = pose.heading_sin_cos();
        Intruder {
            id,
            x_m: pose.x_m,
            y_m: pose.y_m,
            vx_mps: speed_mps * c,
            vy_mps: speed_mps * s,
            z_m: 0.0,
            vz_mps: 0.0,
        }
    }

    /// The track at altitude `z_m` above the mission's, climbing at `vz_mps`.
    pub fn at_altitude(self, z_m: f64, vz_mps: f64) -> Intruder {
        Intruder {
            z_m,
            vz_mps,
            ..self
        }
    }
}

/// Own aircraft as the sensor needs it: pose, ground velocity and altitude.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Own {
    pub pose: Pose,
    pub vx_mps: f64,
    pub vy_mps: f64,
    /// Altitude above the mission's, up positive, m.
    pub z_m: f64,
}

impl Own {
    /// Own aircraft flying its heading at `speed_mps`, at the mission's altitude.
    pub fn flying(pose: Pose, speed_mps: f64) -> Own {
        let (s, c) = pose.heading_sin_cos();
        Own {
            pose,
            vx_mps: speed_mps * c,
            vy_mps: speed_mps * s,
            z_m: 0.0,
        }
    }

    /// Own aircraft `z_m` above the mission's altitude.
    pub fn at_altitude(self, z_m: f64) -> Own {
        Own { z_m, ..self }
    }
}

/// A sensor model built from `[sensor]`.
#[derive(Clone, Debug, PartialEq)]
pub enum SensorModel {
    /// Eqs. (7)–(9): N, L, R.
    Lrn { range_m: f64 },
    /// Bearing sector × range bin × closing/opening (× relative-altitude bin), all around.
    Informed {
        range_m: f64,
        sectors: usize,
        /// Inner bin edges, ascending, all below `range_m`.
        bin_edges_m: Vec<f64>,
        /// Inner edges of the relative-altitude bins, ascending (empty: one bin, altitude
        /// not observed).
        altitude_edges_m: Vec<f64>,
        /// Inner edges of the intruder's vertical-rate bins, m/s, ascending (empty: one bin,
        /// the rate not observed).
        rate_edges_mps: Vec<f64>,
        /// The longest (modified) range tau that reads closing, s (infinite: any shrinking
        /// range).
        closing_within_s: f64,
        /// TCAS's DMOD of that tau, m: within it every closing intruder reads closing.
        closing_dmod_m: f64,
    },
}

/// A fresh error of a reported position, (East, North) m: two independent N(0, σ²) draws
/// (Box–Muller). Draws nothing when σ = 0, so a model or a simulation without report errors
/// keeps its random streams.
pub fn report_error(sigma_m: f64, rng: &mut Rng) -> [f64; 2] {
    if sigma_m <= 0.0 {
        return [0.0, 0.0];
    }
    let u1: f64 = 1.0 - rng.gen::<f64>();
    let u2: f64 = rng.gen();
    let r = sigma_m * (-2.0 * u1.ln()).sqrt();
    let (s, c) = (2.0 * PI * u2).sin_cos();
    [r * c, r * s]
}

/// The furthest ahead the informed sensor predicts an intruder's altitude, s.
pub const ALTITUDE_HORIZON_S: f64 = 15.0;

/// The intruder's altitude above own at their horizontal closest approach, m: where it will
/// be then (its reported altitude and vertical rate, at most [`ALTITUDE_HORIZON_S`] ahead)
/// against own altitude now — what deciding to climb or descend needs, as TCAS judges the
/// vertical miss at the closest point of approach. An opening intruder is at its closest
/// now; a level one is where it is.
pub fn altitude_above_at_closest_approach(own: &Own, intruder: &Intruder) -> f64 {
    let (dx, dy) = (intruder.x_m - own.pose.x_m, intruder.y_m - own.pose.y_m);
    let (dvx, dvy) = (intruder.vx_mps - own.vx_mps, intruder.vy_mps - own.vy_mps);
    let v2 = dvx * dvx + dvy * dvy;
    let tau_s = if v2 > 0.0 {
        (-(dx * dvx + dy * dvy) / v2).clamp(0.0, ALTITUDE_HORIZON_S)
    } else {
        0.0
    };
    intruder.z_m + intruder.vz_mps * tau_s - own.z_m
}

/// The observation index of "nothing detected" in every sensor model.
pub const NOT_DETECTED: usize = 0;

/// What an informed observation says: where the intruder is and whether it is opening.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    pub sector: usize,
    pub bin: usize,
    /// The bin's range, m: [low, high).
    pub low_m: f64,
    pub high_m: f64,
    pub opening: bool,
    /// The relative-altitude bin (0 when altitude is not observed) and its bounds, the
    /// intruder's altitude above own, m: [low, high), unbounded at the ends.
    pub altitude_bin: usize,
    pub altitude_low_m: f64,
    pub altitude_high_m: f64,
    /// The vertical-rate bin (0 when the rate is not observed) and its bounds, the
    /// intruder's vertical rate, m/s: [low, high), unbounded at the ends.
    pub rate_bin: usize,
    pub rate_low_mps: f64,
    pub rate_high_mps: f64,
}

/// Bin `k`'s bounds among inner `edges`: [low, high), unbounded at the ends.
fn bounds(edges: &[f64], k: usize) -> (f64, f64) {
    (
        k.checked_sub(1).map_or(f64::NEG_INFINITY, |j| edges[j]),
        edges.get(k).copied().unwrap_or(f64::INFINITY),
    )
}

impl SensorModel {
    /// The sensor `params` describe (validated by `ModelParams::validate`).
    pub fn new(params: &Sensor) -> SensorModel {
        let range_m = params.detection_range_m;
        match params.observations {
            ObservationKind::Lrn => SensorModel::Lrn { range_m },
            ObservationKind::Informed => SensorModel::Informed {
                range_m,
                sectors: params.sectors() as usize,
                bin_edges_m: params.bin_edges_m().to_vec(),
                altitude_edges_m: params.altitude_edges_m().to_vec(),
                rate_edges_mps: params.rate_edges_mps().to_vec(),
                closing_within_s: params.closing_within_s(),
                closing_dmod_m: params.closing_dmod_m(),
            },
        }
    }

    /// The paper's sensor with detection range `range_m`.
    pub fn lrn(range_m: f64) -> SensorModel {
        SensorModel::Lrn { range_m }
    }

    pub fn range_m(&self) -> f64 {
        match self {
            SensorModel::Lrn { range_m } | SensorModel::Informed { range_m, .. } => *range_m,
        }
    }

    pub fn is_lrn(&self) -> bool {
        matches!(self, SensorModel::Lrn { .. })
    }

    /// How many observations the model has, N included.
    pub fn count(&self) -> usize {
        match self {
            SensorModel::Lrn { .. } => 3,
            SensorModel::Informed {
                sectors,
                bin_edges_m,
                altitude_edges_m,
                rate_edges_mps,
                ..
            } => {
                1 + sectors
                    * (bin_edges_m.len() + 1)
                    * 2
                    * (altitude_edges_m.len() + 1)
                    * (rate_edges_mps.len() + 1)
            }
        }
    }

    /// Whether the sensor can see a point at (x, y) from `own` at all: ahead within range
    /// (L/R/N), or within range all around (informed).
    pub fn sees(&self, own: &Pose, x_m: f64, y_m: f64) -> bool {
        match self {
            SensorModel::Lrn { range_m } => observe(own, x_m, y_m, *range_m).is_detection(),
            SensorModel::Informed { range_m, .. } => {
                own.distance_squared_to(x_m, y_m) <= range_m * range_m
            }
        }
    }

    /// The observation of `intruder` from `own` ([`NOT_DETECTED`] when it cannot be seen).
    pub fn observe(&self, own: &Own, intruder: &Intruder) -> usize {
        let pose = &own.pose;
        match self {
            SensorModel::Lrn { range_m } => {
                observe(pose, intruder.x_m, intruder.y_m, *range_m).index()
            }
            SensorModel::Informed {
                sectors,
                bin_edges_m,
                altitude_edges_m,
                rate_edges_mps,
                closing_within_s,
                closing_dmod_m,
                ..
            } => {
                if !self.sees(pose, intruder.x_m, intruder.y_m) {
                    return NOT_DETECTED;
                }
                // One sector (the 3-D model's) needs no bearing: the hot path of its solves.
                let sector = if *sectors == 1 {
                    0
                } else {
                    let (right_m, ahead_m) = pose.body_frame(intruder.x_m, intruder.y_m);
                    // Clockwise from dead ahead, in [0, 2π); sector 0 starts dead ahead.
                    let bearing = right_m.atan2(ahead_m).rem_euclid(2.0 * PI);
                    let width = 2.0 * PI / *sectors as f64;
                    (bearing / width) as usize % sectors
                };
                let distance_m = pose.distance_to(intruder.x_m, intruder.y_m);
                let bin = bin_edges_m.iter().filter(|e| distance_m >= **e).count();
                let (dx, dy) = (intruder.x_m - pose.x_m, intruder.y_m - pose.y_m);
                // Range × range rate; closing within the modified tau:
                // (r² − DMOD²) / (−r·ṙ) ≤ τ, i.e. r² − DMOD² ≤ −τ·r·ṙ.
                let range_rate_m2ps =
                    dx * (intruder.vx_mps - own.vx_mps) + dy * (intruder.vy_mps - own.vy_mps);
                // An infinite τ makes the right side +∞: any shrinking range.
                let closing = range_rate_m2ps < 0.0
                    && distance_m * distance_m - closing_dmod_m * closing_dmod_m
                        <= -closing_within_s * range_rate_m2ps;
                let opening = usize::from(!closing);
                let above_m = altitude_above_at_closest_approach(own, intruder);
                let altitude_bin = altitude_edges_m.iter().filter(|e| above_m >= **e).count();
                let rate_bin = rate_edges_mps
                    .iter()
                    .filter(|e| intruder.vz_mps >= **e)
                    .count();
                1 + (((sector * (bin_edges_m.len() + 1) + bin) * 2 + opening)
                    * (altitude_edges_m.len() + 1)
                    + altitude_bin)
                    * (rate_edges_mps.len() + 1)
                    + rate_bin
            }
        }
    }

    /// What informed observation `observation` says (`None` for N, out-of-range indices
    /// and the paper's sensor).
    pub fn reading(&self, observation: usize) -> Option<Reading> {
        let SensorModel::Informed {
            range_m,
            bin_edges_m,
            altitude_edges_m,
            rate_edges_mps,
            ..
        } = self
        else {
            return None;
        };
        if observation == NOT_DETECTED || observation >= self.count() {
            return None;
        }
        let bins = bin_edges_m.len() + 1;
        let altitudes = altitude_edges_m.len() + 1;
        let rates = rate_edges_mps.len() + 1;
        let rate_bin = (observation - 1) % rates;
        let cell = (observation - 1) / rates;
        let altitude_bin = cell % altitudes;
        let i = cell / altitudes;
        let (rate_low_mps, rate_high_mps) = bounds(rate_edges_mps, rate_bin);
        let (altitude_low_m, altitude_high_m) = bounds(altitude_edges_m, altitude_bin);
        let bin = i / 2 % bins;
        Some(Reading {
            sector: i / 2 / bins,
            bin,
            low_m: if bin == 0 { 0.0 } else { bin_edges_m[bin - 1] },
            high_m: bin_edges_m.get(bin).copied().unwrap_or(*range_m),
            opening: i % 2 == 1,
            altitude_bin,
            altitude_low_m,
            altitude_high_m,
            rate_bin,
            rate_low_mps,
            rate_high_mps,
        })
    }

    /// Whether a detection reads closing: the informed sensor's "in"; every detection of the
    /// paper's sensor, which cannot tell. N is not closing.
    pub fn closing(&self, observation: usize) -> bool {
        observation != NOT_DETECTED && self.reading(observation).is_none_or(|r| !r.opening)
    }

    /// The observation's name in policy files and logs: "N", "L", "R"; or (informed)
    /// "b45-90/r5-10/in": the sector's bearings clockwise from ahead in degrees, the range
    /// bin in metres, and "in" (closing) or "out" (opening); with altitude bins, then
    /// "/a-2-2" (the intruder 2 m below to 2 m above own; "a-inf-…" and "…-inf" at the ends);
    /// with vertical-rate bins, then "/v-0.25-0.25" (level; "v-inf-…", "…-inf" likewise).
    pub fn name(&self, observation: usize) -> String {
        match self {
            SensorModel::Lrn { .. } => super::geometry::Observation::from_index(observation)
                .map_or("?", super::geometry::Observation::name)
                .to_string(),
            SensorModel::Informed {
                sectors,
                altitude_edges_m,
                rate_edges_mps,
                ..
            } => match self.reading(observation) {
                None if observation == NOT_DETECTED => "N".to_string(),
                None => "?".to_string(),
                Some(r) => {
                    let degrees = |k: usize| (k as f64 * 360.0 / *sectors as f64).round();
                    let altitude = if altitude_edges_m.is_empty() {
                        String::new()
                    } else {
                        format!("/a{}-{}", r.altitude_low_m, r.altitude_high_m)
                    };
                    let rate = if rate_edges_mps.is_empty() {
                        String::new()
                    } else {
                        format!("/v{}-{}", r.rate_low_mps, r.rate_high_mps)
                    };
                    format!(
                        "b{}-{}/r{}-{}/{}{altitude}{rate}",
                        degrees(r.sector),
                        degrees(r.sector + 1),
                        r.low_m,
                        r.high_m,
                        if r.opening { "out" } else { "in" }
                    )
                }
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    /// Eight sectors, bins [0, 5), [5, 10), [10, 15].
    fn informed() -> SensorModel {
        SensorModel::Informed {
            range_m: 15.0,
            sectors: 8,
            bin_edges_m: vec![5.0, 10.0],
            altitude_edges_m: vec![],
            rate_edges_mps: vec![],
            closing_within_s: f64::INFINITY,
            closing_dmod_m: 0.0,
        }
    }

    /// Own at the origin flying North at 1 m/s.
    fn north() -> Own {
        Own::flying(Pose::new(0.0, 0.0, FRAC_PI_2), 1.0)
    }

    fn named(sensor: &SensorModel, own: &Own, t: Intruder) -> String {
        sensor.name(sensor.observe(own, &t))
    }

    #[test]
    fn counts_and_names_cover_every_observation() {
        let s = informed();
        assert_eq!(s.count(), 1 + 8 * 3 * 2);
        assert_eq!(s.name(0), "N");
        assert_eq!(s.name(1), "b0-45/r0-5/in");
        assert_eq!(s.name(2), "b0-45/r0-5/out");
        assert_eq!(s.name(6), "b0-45/r10-15/out");
        assert_eq!(s.name(7), "b45-90/r0-5/in");
        assert_eq!(s.name(48), "b315-360/r10-15/out");
        assert_eq!(s.name(49), "?");
        let names: std::collections::HashSet<String> = (0..s.count()).map(|o| s.name(o)).collect();
        assert_eq!(names.len(), s.count(), "names are unique");
        let lrn = SensorModel::lrn(10.0);
        assert_eq!(lrn.count(), 3);
        assert_eq!(
            (lrn.name(0), lrn.name(1), lrn.name(2)),
            ("N".into(), "L".into(), "R".into())
        );
    }

    #[test]
    fn hand_worked_bearings_ranges_and_range_rates() {
        let s = informed();
        let own = north();
        // Dead ahead 8 m (a hair to the right), flying South at 1 m/s: closing at 2 m/s.
        let ahead = Intruder::flying(1, &Pose::new(1e-9, 8.0, -FRAC_PI_2), 1.0);
        assert_eq!(named(&s, &own, ahead), "b0-45/r5-10/in");
        // A hair to the left of ahead is the last sector: the side is always known.
        let ahead_left = Intruder::flying(1, &Pose::new(-1e-9, 8.0, -FRAC_PI_2), 1.0);
        assert_eq!(named(&s, &own, ahead_left), "b315-360/r5-10/in");
        // 2 m East, 3 m North (bearing 33.7° clockwise, 3.6 m), flying North beside us: the
        // relative velocity is zero, so the range rate is 0 and counts as opening.
        let beside = Intruder::flying(2, &Pose::new(2.0, 3.0, FRAC_PI_2), 1.0);
        assert_eq!(named(&s, &own, beside), "b0-45/r0-5/out");
        // Behind and a little left at 12 m, flying North faster than us: closing from behind.
        let overtaking = Intruder::flying(3, &Pose::new(-1.0, -12.0, FRAC_PI_2), 3.0);
        assert_eq!(named(&s, &own, overtaking), "b180-225/r10-15/in");
        // West at 5 m (a bin edge belongs to the bin above), flying West: opening.
        let west = Intruder::flying(4, &Pose::new(-5.0, 0.0, std::f64::consts::PI), 1.0);
        assert_eq!(named(&s, &own, west), "b270-315/r5-10/out");
        // Beyond the range, and exactly at it.
        assert_eq!(
            s.observe(&own, &Intruder::at(5, 0.0, -15.0 - 1e-9)),
            NOT_DETECTED
        );
        assert_ne!(s.observe(&own, &Intruder::at(5, 15.0, 0.0)), NOT_DETECTED);
        // At rest a little behind our beam: flying on opens the range.
        assert_eq!(
            named(&s, &own, Intruder::at(6, 14.0, -1.0)),
            "b90-135/r10-15/out"
        );
    }

    #[test]
    fn closing_within_tau_tells_an_approach_from_a_trailer_at_our_speed() {
        let SensorModel::Informed {
            range_m,
            sectors,
            bin_edges_m,
            altitude_edges_m,
            ..
        } = informed()
        else {
            unreachable!()
        };
        let s = SensorModel::Informed {
            range_m,
            sectors,
            bin_edges_m,
            altitude_edges_m,
            rate_edges_mps: vec![],
            closing_within_s: 8.0,
            closing_dmod_m: 0.0,
        };
        let own = north();
        // Head-on from 14 m at 1 m/s each: closing at 2 m/s, there in 7 s.
        let head_on = Intruder::flying(1, &Pose::new(1e-9, 14.0, -FRAC_PI_2), 1.0);
        assert_eq!(named(&s, &own, head_on), "b0-45/r10-15/in");
        // From 14 m at 1 m/s across our track: closing at 1 m/s, 14 s away.
        let slow = Intruder::flying(2, &Pose::new(1e-9, 14.0, 0.0), 1.0);
        assert_eq!(named(&s, &own, slow), "b0-45/r10-15/out");
        assert_eq!(named(&informed(), &own, slow), "b0-45/r10-15/in");
        // A pursuer 6 m behind and 1 m left at our speed, heading 0.1 rad towards our track:
        // the range shrinks by about 1 cm/s, hours from arriving.
        let trailer = Intruder::flying(3, &Pose::new(-1.0, -6.0, FRAC_PI_2 - 0.1), 1.0);
        assert_eq!(named(&s, &own, trailer), "b180-225/r5-10/out");
        assert_eq!(named(&informed(), &own, trailer), "b180-225/r5-10/in");
        // Exactly at τ = 8 s (8 m closing at 1 m/s on own at rest) reads closing, a hair
        // farther does not.
        let still = Own::flying(Pose::new(0.0, 0.0, FRAC_PI_2), 0.0);
        let at_tau = Intruder::flying(4, &Pose::new(1e-9, 8.0, -FRAC_PI_2), 1.0);
        assert_eq!(named(&s, &still, at_tau), "b0-45/r5-10/in");
        let beyond = Intruder::flying(4, &Pose::new(1e-9, 8.01, -FRAC_PI_2), 1.0);
        assert_eq!(named(&s, &still, beyond), "b0-45/r5-10/out");
        // Catching up at 0.5 m/s with a slower intruder 4.5 m ahead: 9 s away, so opening by
        // the plain tau; with DMOD 5 m it is inside the modified range and closing.
        let slower = Intruder::flying(5, &Pose::new(1e-9, 4.5, FRAC_PI_2), 0.5);
        assert_eq!(named(&s, &own, slower), "b0-45/r0-5/out");
        let SensorModel::Informed {
            range_m,
            sectors,
            bin_edges_m,
            altitude_edges_m,
            closing_within_s,
            ..
        } = s
        else {
            unreachable!()
        };
        let dmod = SensorModel::Informed {
            range_m,
            sectors,
            bin_edges_m,
            altitude_edges_m,
            rate_edges_mps: vec![],
            closing_within_s,
            closing_dmod_m: 5.0,
        };
        assert_eq!(named(&dmod, &own, slower), "b0-45/r0-5/in");
        // At 9 m it reads opening again: 81 − 25 = 56 > 8 s · 0.5 m/s · 9 m = 36.
        let farther = Intruder::flying(5, &Pose::new(1e-9, 9.0, FRAC_PI_2), 0.5);
        assert_eq!(named(&dmod, &own, farther), "b0-45/r5-10/out");
        // DMOD never makes an opening intruder closing.
        let away = Intruder::flying(6, &Pose::new(1e-9, 3.0, FRAC_PI_2), 2.0);
        assert_eq!(named(&dmod, &own, away), "b0-45/r0-5/out");
    }

    #[test]
    fn sectors_start_dead_ahead_and_count_clockwise() {
        let s = informed();
        let own = north();
        let at_bearing = |deg: f64| {
            let b = deg.to_radians();
            // Clockwise from North: x = sin, y = cos.
            Intruder::at(9, 7.0 * b.sin(), 7.0 * b.cos())
        };
        assert!(named(&s, &own, at_bearing(0.1)).starts_with("b0-45/"));
        assert!(named(&s, &own, at_bearing(44.9)).starts_with("b0-45/"));
        assert!(named(&s, &own, at_bearing(45.1)).starts_with("b45-90/"));
        assert!(named(&s, &own, at_bearing(-0.1)).starts_with("b315-360/"));
        assert!(named(&s, &own, at_bearing(179.9)).starts_with("b135-180/"));
        assert!(named(&s, &own, at_bearing(180.1)).starts_with("b180-225/"));
    }

    #[test]
    fn one_sector_reads_every_bearing_alike() {
        let mut s = informed();
        if let SensorModel::Informed { sectors, .. } = &mut s {
            *sectors = 1;
        }
        let own = north();
        for deg in [0.0, 0.1, 44.9, 90.0, 179.9, 180.0, 180.1, 270.0, 359.9] {
            let b = f64::to_radians(deg);
            let t = Intruder::at(9, 7.0 * b.sin(), 7.0 * b.cos());
            let name = named(&s, &own, t);
            assert!(name.starts_with("b0-360/r5-10/"), "{deg}°: {name}");
        }
    }

    #[test]
    fn the_paper_sensor_is_equations_seven_to_nine() {
        let s = SensorModel::lrn(10.0);
        let own = north();
        assert_eq!(named(&s, &own, Intruder::at(1, -1.0, 5.0)), "L");
        assert_eq!(named(&s, &own, Intruder::at(1, 1.0, 5.0)), "R");
        assert_eq!(named(&s, &own, Intruder::at(1, 1.0, -5.0)), "N");
        assert!(!s.sees(&own.pose, 1.0, -5.0) && informed().sees(&own.pose, 1.0, -5.0));
    }

    #[test]
    fn vertical_rate_bins_tell_climbing_level_and_descending_inside_each_altitude_cell() {
        let s = SensorModel::Informed {
            range_m: 15.0,
            sectors: 1,
            bin_edges_m: vec![],
            altitude_edges_m: vec![0.0],
            rate_edges_mps: vec![-0.25, 0.25],
            closing_within_s: f64::INFINITY,
            closing_dmod_m: 0.0,
        };
        assert_eq!(s.count(), 1 + 2 * 2 * 3);
        let own = north().at_altitude(10.0);
        // Head-on from 8 m, 4 s to the closest approach, 1 m above own, at three rates.
        let ahead = Intruder::flying(1, &Pose::new(1e-9, 8.0, -FRAC_PI_2), 1.0);
        let named_at = |vz: f64| named(&s, &own, ahead.at_altitude(11.0, vz));
        assert_eq!(named_at(0.0), "b0-360/r0-15/in/a0-inf/v-0.25-0.25");
        // Climbing at 0.25 m/s (an edge belongs to the bin above): 2 m above at the CPA.
        assert_eq!(named_at(0.25), "b0-360/r0-15/in/a0-inf/v0.25-inf");
        // Descending at 1 m/s: 3 m below at the CPA.
        assert_eq!(named_at(-1.0), "b0-360/r0-15/in/a-inf-0/v-inf--0.25");
        // Every reading decodes to the cell the sensor without rates gives.
        let without = SensorModel::Informed {
            range_m: 15.0,
            sectors: 1,
            bin_edges_m: vec![],
            altitude_edges_m: vec![0.0],
            rate_edges_mps: vec![],
            closing_within_s: f64::INFINITY,
            closing_dmod_m: 0.0,
        };
        for o in 1..s.count() {
            let (r, w) = (
                s.reading(o).unwrap(),
                without.reading(1 + (o - 1) / 3).unwrap(),
            );
            assert_eq!(
                (r.opening, r.altitude_bin),
                (w.opening, w.altitude_bin),
                "{o}"
            );
            assert_eq!(r.rate_bin, (o - 1) % 3);
        }
        let names: std::collections::HashSet<String> = (0..s.count()).map(|o| s.name(o)).collect();
        assert_eq!(names.len(), s.count(), "names are unique");
    }

    #[test]
    fn altitude_bins_tell_above_level_and_below_without_moving_the_plane_indices() {
        let plane = informed();
        let s = SensorModel::Informed {
            range_m: 15.0,
            sectors: 8,
            bin_edges_m: vec![5.0, 10.0],
            altitude_edges_m: vec![-2.0, 2.0],
            rate_edges_mps: vec![],
            closing_within_s: f64::INFINITY,
            closing_dmod_m: 0.0,
        };
        assert_eq!(s.count(), 1 + 8 * 3 * 2 * 3);
        let own = north().at_altitude(10.0);
        let ahead = Intruder::flying(1, &Pose::new(1e-9, 8.0, -FRAC_PI_2), 1.0);
        // Level intruders: 3 m above own, level with it, 2 m below (an edge belongs to the bin
        // above), 2.1 m below.
        assert_eq!(
            named(&s, &own, ahead.at_altitude(13.0, 0.0)),
            "b0-45/r5-10/in/a2-inf"
        );
        assert_eq!(
            named(&s, &own, ahead.at_altitude(10.0, 0.0)),
            "b0-45/r5-10/in/a-2-2"
        );
        assert_eq!(
            named(&s, &own, ahead.at_altitude(8.0, 0.0)),
            "b0-45/r5-10/in/a-2-2"
        );
        assert_eq!(
            named(&s, &own, ahead.at_altitude(7.9, -1.0)),
            "b0-45/r5-10/in/a-inf--2"
        );
        // Closing at 2 m/s from 8 m: at the closest approach in 4 s. Descending at 1 m/s from
        // 3 m above, it will be 1 m below by then.
        assert_eq!(
            named(&s, &own, ahead.at_altitude(13.0, -1.0)),
            "b0-45/r5-10/in/a-2-2"
        );
        assert!(
            (altitude_above_at_closest_approach(&own, &ahead.at_altitude(13.0, -1.0)) + 1.0).abs()
                < 1e-9
        );
        // Opening: at its closest now, wherever it climbs.
        let away =
            Intruder::flying(1, &Pose::new(1e-9, 8.0, FRAC_PI_2), 2.0).at_altitude(13.0, -1.0);
        assert_eq!(named(&s, &own, away), "b0-45/r5-10/out/a2-inf");
        // Every reading decodes to the horizontal cell the plane sensor gives.
        for o in 1..s.count() {
            let (r, p) = (
                s.reading(o).unwrap(),
                plane.reading(1 + (o - 1) / 3).unwrap(),
            );
            assert_eq!(
                (r.sector, r.bin, r.opening),
                (p.sector, p.bin, p.opening),
                "{o}"
            );
        }
        let names: std::collections::HashSet<String> = (0..s.count()).map(|o| s.name(o)).collect();
        assert_eq!(names.len(), s.count(), "names are unique");
    }
}

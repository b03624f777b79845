//! The paper's flight metrics (§4.1) — actNum, minDis, maxDvtDis, incFltDis — plus NMAC,
//! engagements, time to destination and mission completion, computed from a sampled flight.
//!
//! One accumulator serves every source of flights: the ideal discrete model (one sample
//! per step), the multicopter model (one per physics tick) and, in `analyze`, a flight
//! recorder log. Between two samples both aircraft are taken to move in straight lines,
//! which is exact for the ideal model (eq. 6 turns first, then flies straight), so the
//! closest approach is found *between* samples as well as at them. In a 3-D flight
//! ([`MetricsAccumulator::in_3d`]) the samples carry altitudes: an NMAC is then an intrusion
//! into the cylinder (horizontal radius and vertical half-height) between samples, minDis
//! stays the horizontal closest approach (as in the paper), and the altitude own aircraft
//! changed is counted.

use serde::Serialize;

pub use crate::encounter::geometry::closest_approach_at;
use crate::encounter::vertical::cylinder_intrusion;

/// A point in the plane, metres (x East, y North).
pub type Point = (f64, f64);

/// The metrics of one flight.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Metrics {
    /// actNum: manoeuvres the collision avoidance commanded: banks (left or right) and, in
    /// 3-D, climbs, descents and holds.
    pub act_num: u32,
    /// How many times the collision avoidance took control (from the mission, or from
    /// nothing at the start): one per engagement, however long.
    pub engagements: u32,
    /// minDis: closest approach to any intruder, m.
    pub min_dis_m: f64,
    /// maxDvtDis: largest distance from the mission's straight path (start → destination), m.
    pub max_dvt_dis_m: f64,
    /// incFltDis: distance flown (plus what remained to the destination's centre) beyond
    /// the mission's straight distance, m.
    pub inc_flt_dis_m: f64,
    /// Closest approach within the NMAC radius (3-D: within the NMAC cylinder).
    pub nmac: bool,
    /// Time to reach the destination, s (`None`: not reached before the time limit).
    pub time_s: Option<f64>,
    /// Altitude own aircraft climbed and descended in all, m (0 in the plane).
    pub altitude_change_m: f64,
}

impl Metrics {
    pub fn completed(&self) -> bool {
        self.time_s.is_some()
    }
}

/// Distance from `p` to the segment `a`–`b`.
fn distance_to_segment(p: Point, a: Point, b: Point) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 == 0.0 {
        0.0
    } else {
        (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0)
    };
    (p.0 - a.0 - t * dx).hypot(p.1 - a.1 - t * dy)
}

/// Closest distance between two points moving linearly from `a0`→`a1` and `b0`→`b1` over
/// the same interval.
fn closest_approach(a0: Point, a1: Point, b0: Point, b1: Point) -> f64 {
    closest_approach_at(a0, a1, b0, b1).0
}

/// Accumulates the metrics of one flight, sample by sample.
#[derive(Clone, Debug)]
pub struct MetricsAccumulator {
    start: Point,
    destination: Point,
    nmac_radius_m: f64,
    own: Point,
    intruders: Vec<Point>,
    act_num: u32,
    engagements: u32,
    engaged: bool,
    min_dis_m: f64,
    max_dvt_dis_m: f64,
    flown_m: f64,
    time_s: Option<f64>,
    /// The NMAC cylinder's half-height (infinite in the plane), and the altitudes of the
    /// last sample.
    half_height_m: f64,
    own_z_m: f64,
    intruder_z_m: Vec<f64>,
    cylinder_nmac: bool,
    altitude_change_m: f64,
}

impl MetricsAccumulator {
    /// A flight of the mission `start` → `destination`, with own aircraft at `start` and the
    /// intruders at `intruders` at time zero.
    pub fn new(
        start: Point,
        destination: Point,
        nmac_radius_m: f64,
        intruders: &[Point],
    ) -> MetricsAccumulator {
        let min_dis_m = intruders
            .iter()
            .map(|i| (i.0 - start.0).hypot(i.1 - start.1))
            .fold(f64::INFINITY, f64::min);
        MetricsAccumulator {
            start,
            destination,
            nmac_radius_m,
            own: start,
            intruders: intruders.to_vec(),
            act_num: 0,
            engagements: 0,
            engaged: false,
            min_dis_m,
            max_dvt_dis_m: 0.0,
            flown_m: 0.0,
            time_s: None,
            half_height_m: f64::INFINITY,
            own_z_m: 0.0,
            intruder_z_m: vec![0.0; intruders.len()],
            cylinder_nmac: false,
            altitude_change_m: 0.0,
        }
    }

    /// A 3-D flight: NMACs are intrusions into the cylinder of half-height
    /// `half_height_m`, with own aircraft at `own_z_m` and the intruders at `intruder_z_m`
    /// (above the mission's altitude, m) at time zero.
    pub fn in_3d(
        self,
        half_height_m: f64,
        own_z_m: f64,
        intruder_z_m: &[f64],
    ) -> MetricsAccumulator {
        debug_assert_eq!(intruder_z_m.len(), self.intruders.len());
        MetricsAccumulator {
            half_height_m,
            own_z_m,
            intruder_z_m: intruder_z_m.to_vec(),
            ..self
        }
    }

    /// The next sample: where everyone is now. Intruders are matched by position in the
    /// slice; a flight keeps the same intruders throughout.
    pub fn sample(&mut self, own: Point, intruders: &[Point]) {
        self.sample_at_altitudes(own, 0.0, intruders, &[]);
    }

    /// [`MetricsAccumulator::sample`] with altitudes above the mission's, m: own
    /// `own_z_m` and the intruders' `intruder_z_m` (empty: all at the mission's altitude).
    pub fn sample_at_altitudes(
        &mut self,
        own: Point,
        own_z_m: f64,
        intruders: &[Point],
        intruder_z_m: &[f64],
    ) {
        debug_assert_eq!(intruders.len(), self.intruders.len());
        for (j, (before, now)) in self.intruders.iter_mut().zip(intruders).enumerate() {
            let d = closest_approach(self.own, own, *before, *now);
            self.min_dis_m = self.min_dis_m.min(d);
            if self.half_height_m.is_finite() {
                let z_now = intruder_z_m.get(j).copied().unwrap_or(0.0);
                let r0 = (before.0 - self.own.0, before.1 - self.own.1);
                let r1 = (now.0 - own.0, now.1 - own.1);
                let z0 = self.intruder_z_m[j] - self.own_z_m;
                self.cylinder_nmac |= cylinder_intrusion(
                    r0,
                    (r1.0 - r0.0, r1.1 - r0.1),
                    z0,
                    z_now - own_z_m - z0,
                    self.nmac_radius_m,
                    self.half_height_m,
                );
                self.intruder_z_m[j] = z_now;
            }
            *before = *now;
        }
        self.altitude_change_m += (own_z_m - self.own_z_m).abs();
        self.own_z_m = own_z_m;
        self.flown_m += (own.0 - self.own.0).hypot(own.1 - self.own.1);
        self.max_dvt_dis_m =
            self.max_dvt_dis_m
                .max(distance_to_segment(own, self.start, self.destination));
        self.own = own;
    }

    /// Who is in control for the coming decision period: the collision avoidance
    /// (`engaged`, whatever it commands) or the mission. Call once per decision.
    pub fn control(&mut self, engaged: bool) {
        self.engagements += u32::from(engaged && !self.engaged);
        self.engaged = engaged;
    }

    /// The collision avoidance commanded a manoeuvre (a bank, or a 3-D climb, descent or hold).
    pub fn bank(&mut self) {
        self.act_num += 1;
    }

    /// Own aircraft reached the destination at `time_s`.
    pub fn arrive(&mut self, time_s: f64) {
        self.time_s.get_or_insert(time_s);
    }

    /// The metrics so far.
    pub fn finish(&self) -> Metrics {
        let remaining = (self.destination.0 - self.own.0).hypot(self.destination.1 - self.own.1);
        let mission = (self.destination.0 - self.start.0).hypot(self.destination.1 - self.start.1);
        Metrics {
            act_num: self.act_num,
            engagements: self.engagements,
            min_dis_m: self.min_dis_m,
            max_dvt_dis_m: self.max_dvt_dis_m,
            inc_flt_dis_m: self.flown_m + remaining - mission,
            nmac: if self.half_height_m.is_finite() {
                self.cylinder_nmac
            } else {
                self.min_dis_m <= self.nmac_radius_m
            },
            time_s: self.time_s,
            altitude_change_m: self.altitude_change_m,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_straight_mission_adds_nothing_and_deviates_nothing() {
        let mut m = MetricsAccumulator::new((0.0, 0.0), (0.0, 30.0), 2.0, &[(20.0, 0.0)]);
        for y in 1..=28 {
            m.sample((0.0, f64::from(y)), &[(20.0, 0.0)]);
        }
        m.arrive(28.0);
        let r = m.finish();
        assert_eq!((r.act_num, r.max_dvt_dis_m, r.nmac), (0, 0.0, false));
        assert!(r.inc_flt_dis_m.abs() < 1e-12, "the last 2 m count as flown");
        assert_eq!(r.min_dis_m, 20.0);
        assert_eq!(r.time_s, Some(28.0));
    }

    #[test]
    fn closest_approach_is_found_between_samples() {
        // Head-on, passing 1 m apart between samples: neither sample is within 2 m.
        let mut m = MetricsAccumulator::new((0.0, 0.0), (0.0, 30.0), 2.0, &[(1.0, 6.0)]);
        m.sample((0.0, 3.0), &[(1.0, 3.0 - 3.0)]);
        let r = m.finish();
        assert!((r.min_dis_m - 1.0).abs() < 1e-12, "{}", r.min_dis_m);
        assert!(r.nmac);
    }

    #[test]
    fn a_detour_counts_its_extra_distance_and_its_widest_point() {
        let mut m = MetricsAccumulator::new((0.0, 0.0), (0.0, 30.0), 2.0, &[]);
        m.sample((3.0, 4.0), &[]);
        m.bank();
        m.sample((0.0, 30.0), &[]);
        let r = m.finish();
        assert_eq!(r.act_num, 1);
        assert!((r.max_dvt_dis_m - 3.0).abs() < 1e-12);
        let flown = 5.0 + 3.0f64.hypot(26.0);
        assert!((r.inc_flt_dis_m - (flown - 30.0)).abs() < 1e-12);
        assert_eq!(r.time_s, None, "never told it arrived");
        assert!(r.min_dis_m.is_infinite() && !r.nmac, "no intruder");
    }

    #[test]
    fn an_engagement_is_each_time_the_avoidance_takes_control() {
        let mut m = MetricsAccumulator::new((0.0, 0.0), (0.0, 30.0), 2.0, &[]);
        // Mission, avoid for three periods (a straight step among them), mission, avoid.
        for engaged in [false, true, true, true, false, false, true, true] {
            m.control(engaged);
        }
        assert_eq!(m.finish().engagements, 2);
        let mut from_start = MetricsAccumulator::new((0.0, 0.0), (0.0, 30.0), 2.0, &[]);
        from_start.control(true);
        assert_eq!(
            from_start.finish().engagements,
            1,
            "engaged at the first decision"
        );
    }

    #[test]
    fn deviation_is_measured_from_the_segment_not_the_line() {
        assert_eq!(
            distance_to_segment((0.0, -4.0), (0.0, 0.0), (0.0, 30.0)),
            4.0
        );
        assert_eq!(
            distance_to_segment((3.0, 10.0), (0.0, 0.0), (0.0, 30.0)),
            3.0
        );
    }

    #[test]
    fn in_3d_an_nmac_is_the_cylinder_and_climbing_over_is_not_one() {
        // Head-on straight through each other horizontally, the intruder 3 m above: no NMAC
        // (half-height 1.5 m), though minDis is 0.
        let mut over = MetricsAccumulator::new((0.0, 0.0), (0.0, 30.0), 2.0, &[(0.0, 10.0)]).in_3d(
            1.5,
            0.0,
            &[3.0],
        );
        for k in 1..=10 {
            let y = f64::from(k);
            over.sample_at_altitudes((0.0, y), 0.0, &[(0.0, 10.0 - y)], &[3.0]);
        }
        let r = over.finish();
        assert!(r.min_dis_m < 1e-12 && !r.nmac, "{r:?}");
        // The same, own aircraft climbing 0.5 m a step into it: the cylinder is entered.
        let mut into = MetricsAccumulator::new((0.0, 0.0), (0.0, 30.0), 2.0, &[(0.0, 10.0)]).in_3d(
            1.5,
            0.0,
            &[3.0],
        );
        for k in 1..=10 {
            let y = f64::from(k);
            into.sample_at_altitudes((0.0, y), 0.5 * y, &[(0.0, 10.0 - y)], &[3.0]);
        }
        let r = into.finish();
        assert!(r.nmac, "{r:?}");
        assert!((r.altitude_change_m - 5.0).abs() < 1e-12);
    }
}

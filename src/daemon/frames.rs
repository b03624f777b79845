//! The one place where PX4's frames meet the paper's (ARCHITECTURE.md rule 4).
//!
//! Inside px4-cas positions are (x East, y North) in metres and headings are from East,
//! counter-clockwise; PX4's LOCAL_NED is (x North, y East, z Down) with yaw from North,
//! clockwise, and ADS-B courses are degrees from North, clockwise. Geodetic positions are
//! projected about a reference point with PX4's own azimuthal equidistant projection
//! (`MapProjection::project`, R = 6 371 000 m) so that our metres agree with PX4's. PX4's
//! packed custom mode is decoded here too.

use std::f64::consts::FRAC_PI_2;

use crate::encounter::geometry::wrap_angle;

/// PX4's mean Earth radius for its local projection.
pub const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// PX4 yaw (from North, clockwise) → paper heading (from East, counter-clockwise).
pub fn heading_from_yaw(yaw_rad: f64) -> f64 {
    wrap_angle(FRAC_PI_2 - yaw_rad)
}

/// Paper heading → PX4 yaw. The map is its own inverse.
pub fn yaw_from_heading(heading_rad: f64) -> f64 {
    heading_from_yaw(heading_rad)
}

/// ADS-B course in centidegrees from North, clockwise → paper heading.
pub fn heading_from_course_cdeg(course_cdeg: u16) -> f64 {
    heading_from_yaw((f64::from(course_cdeg) / 100.0).to_radians())
}

/// Yaw of a unit quaternion (w, x, y, z), as in MAVLink's ODOMETRY.q.
pub fn yaw_from_quaternion(q: [f32; 4]) -> f64 {
    let [w, x, y, z] = q.map(f64::from);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// A point of the paper frame in PX4's LOCAL_NED horizontal axes: (north, east).
pub fn ned_from_paper(x_east_m: f64, y_north_m: f64) -> (f64, f64) {
    (y_north_m, x_east_m)
}

/// A geodetic position in degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LatLon {
    pub lat_deg: f64,
    pub lon_deg: f64,
}

impl LatLon {
    /// From MAVLink's 1e-7 degree integers; `None` when out of range (including PX4's
    /// "unknown" INT32_MAX).
    pub fn from_e7(lat_e7: i32, lon_e7: i32) -> Option<LatLon> {
        let (lat_deg, lon_deg) = (f64::from(lat_e7) * 1e-7, f64::from(lon_e7) * 1e-7);
        ((-90.0..=90.0).contains(&lat_deg) && (-180.0..=180.0).contains(&lon_deg))
            .then_some(LatLon { lat_deg, lon_deg })
    }

    /// To MAVLink's 1e-7 degree integers, rounded.
    pub fn to_e7(self) -> (i32, i32) {
        (
            (self.lat_deg * 1e7).round() as i32,
            (self.lon_deg * 1e7).round() as i32,
        )
    }
}

/// PX4's `MapProjection::project`: `point` in metres (east, north) from `reference`.
pub fn project(reference: LatLon, point: LatLon) -> (f64, f64) {
    let (lat0, lon0) = (
        reference.lat_deg.to_radians(),
        reference.lon_deg.to_radians(),
    );
    let (lat, lon) = (point.lat_deg.to_radians(), point.lon_deg.to_radians());
    let (sin_lat0, cos_lat0) = lat0.sin_cos();
    let (sin_lat, cos_lat) = lat.sin_cos();
    let cos_d_lon = (lon - lon0).cos();
    let arg = (sin_lat0 * sin_lat + cos_lat0 * cos_lat * cos_d_lon).clamp(-1.0, 1.0);
    let c = arg.acos();
    let k = if c.abs() < f64::EPSILON {
        1.0
    } else {
        c / c.sin()
    };
    let north = k * (cos_lat0 * sin_lat - sin_lat0 * cos_lat * cos_d_lon) * EARTH_RADIUS_M;
    let east = k * cos_lat * (lon - lon0).sin() * EARTH_RADIUS_M;
    (east, north)
}

/// PX4's `MapProjection::reproject`, the inverse of [`project`]: the point `east_m`,
/// `north_m` metres from `reference` (the bench places its vehicle and intruders with it).
pub fn reproject(reference: LatLon, east_m: f64, north_m: f64) -> LatLon {
    let (x_rad, y_rad) = (north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M);
    let c = x_rad.hypot(y_rad);
    if c < f64::EPSILON {
        return reference;
    }
    let (lat0, lon0) = (
        reference.lat_deg.to_radians(),
        reference.lon_deg.to_radians(),
    );
    let (sin_lat0, cos_lat0) = lat0.sin_cos();
    let (sin_c, cos_c) = c.sin_cos();
    let lat = (cos_c * sin_lat0 + x_rad * sin_c * cos_lat0 / c).asin();
    let lon = lon0 + (y_rad * sin_c).atan2(c * cos_lat0 * cos_c - x_rad * sin_lat0 * sin_c);
    LatLon {
        lat_deg: lat.to_degrees(),
        // Across the antimeridian the longitude wraps, as on the wire.
        lon_deg: wrap_angle(lon).to_degrees(),
    }
}

/// A PX4 flight mode as far as px4-cas cares: the main mode and, in AUTO, the sub mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Px4Mode {
    pub main: u8,
    pub sub: u8,
}

impl Px4Mode {
    pub const OFFBOARD: Px4Mode = Px4Mode { main: 6, sub: 0 };
    pub const MISSION: Px4Mode = Px4Mode { main: 4, sub: 4 };
    pub const LOITER: Px4Mode = Px4Mode { main: 4, sub: 3 };
    pub const RTL: Px4Mode = Px4Mode { main: 4, sub: 5 };
    pub const POSCTL: Px4Mode = Px4Mode { main: 3, sub: 0 };
    pub const ALTCTL: Px4Mode = Px4Mode { main: 2, sub: 0 };
    pub const LAND: Px4Mode = Px4Mode { main: 4, sub: 6 };

    /// HEARTBEAT.custom_mode, the inverse of [`Px4Mode::from_custom_mode`] (the bench's
    /// vehicle sends it).
    pub fn custom_mode(self) -> u32 {
        (u32::from(self.sub) << 24) | (u32::from(self.main) << 16)
    }

    /// From HEARTBEAT.custom_mode: main mode in bits 16–23, sub mode in bits 24–31.
    pub fn from_custom_mode(custom_mode: u32) -> Px4Mode {
        let main = ((custom_mode >> 16) & 0xff) as u8;
        // The sub mode only means something in AUTO; OFFBOARD etc. leave it 0.
        let sub = if main == 4 {
            ((custom_mode >> 24) & 0xff) as u8
        } else {
            0
        };
        Px4Mode { main, sub }
    }

    /// A readable name, e.g. "AUTO.MISSION", or "MODE 9.0" for one we do not name.
    pub fn name(self) -> String {
        let main = match self.main {
            1 => "MANUAL",
            2 => "ALTCTL",
            3 => "POSCTL",
            4 => "AUTO",
            5 => "ACRO",
            6 => return "OFFBOARD".into(),
            7 => return "STABILIZED".into(),
            8 => return "RATTITUDE".into(),
            _ => return format!("MODE {}.{}", self.main, self.sub),
        };
        if self.main != 4 {
            return main.into();
        }
        let sub = match self.sub {
            1 => "READY",
            2 => "TAKEOFF",
            3 => "LOITER",
            4 => "MISSION",
            5 => "RTL",
            6 => "LAND",
            8 => "FOLLOW_TARGET",
            9 => "PRECLAND",
            _ => return format!("AUTO.{}", self.sub),
        };
        format!("AUTO.{sub}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn headings_match_the_table_in_mavlink_md() {
        // (θ paper deg, ψ PX4 deg, ADS-B centidegrees)
        for (theta, psi, course) in [
            (0.0, 90.0, 9000),
            (30.0, 60.0, 6000),
            (90.0, 0.0, 0),
            (135.0, -45.0, 31500),
            (-90.0, 180.0, 18000),
        ] {
            let (theta, psi): (f64, f64) = (f64::to_radians(theta), f64::to_radians(psi));
            assert!(close(wrap_angle(heading_from_yaw(psi) - theta), 0.0, 1e-12));
            assert!(close(wrap_angle(yaw_from_heading(theta) - psi), 0.0, 1e-12));
            assert!(close(
                wrap_angle(heading_from_course_cdeg(course) - theta),
                0.0,
                1e-12
            ));
        }
        // 5 m/s at θ = 30°: paper (4.330, 2.500) is NED (2.500, 4.330).
        let (n, e) = ned_from_paper(4.330, 2.5);
        assert_eq!((n, e), (2.5, 4.330));
    }

    #[test]
    fn quaternion_yaw_of_a_pure_yaw_rotation() {
        let yaw = 1.1f64;
        let q = [(yaw / 2.0).cos() as f32, 0.0, 0.0, (yaw / 2.0).sin() as f32];
        assert!(close(yaw_from_quaternion(q), yaw, 1e-6));
    }

    #[test]
    fn projection_agrees_with_px4() {
        let home = LatLon {
            lat_deg: 47.3977,
            lon_deg: 8.5456,
        };
        let p = LatLon {
            lat_deg: 47.3987,
            lon_deg: 8.5466,
        };
        let (e, n) = project(home, p);
        assert!(close(n, 111.195, 0.01) && close(e, 75.267, 0.01), "{e} {n}");
        assert_eq!(project(home, home), (0.0, 0.0));
    }

    #[test]
    fn reprojection_inverts_the_projection() {
        let home = LatLon {
            lat_deg: 47.3977446,
            lon_deg: 8.5455937,
        };
        for (e, n) in [(0.0, 30.0), (-12.5, 3.0), (75.267, 111.195), (0.0, 0.0)] {
            let (e2, n2) = project(home, reproject(home, e, n));
            assert!(
                close(e, e2, 1e-6) && close(n, n2, 1e-6),
                "{e} {n} → {e2} {n2}"
            );
        }
    }

    #[test]
    fn out_of_range_coordinates_are_rejected() {
        assert!(LatLon::from_e7(i32::MAX, 0).is_none());
        assert!(LatLon::from_e7(0, -1_800_000_001).is_none());
        assert!(LatLon::from_e7(473_977_446, 85_455_937).is_some());
    }

    #[test]
    fn custom_modes_decode() {
        assert_eq!(Px4Mode::from_custom_mode(0x0006_0000), Px4Mode::OFFBOARD);
        assert_eq!(Px4Mode::from_custom_mode(0x0404_0000), Px4Mode::MISSION);
        assert_eq!(Px4Mode::from_custom_mode(0x0304_0000), Px4Mode::LOITER);
        assert_eq!(Px4Mode::from_custom_mode(0x0304_0000).name(), "AUTO.LOITER");
        assert_eq!(Px4Mode::from_custom_mode(0x0003_0000).name(), "POSCTL");
        assert_eq!(Px4Mode::OFFBOARD.name(), "OFFBOARD");
        for m in [Px4Mode::OFFBOARD, Px4Mode::MISSION, Px4Mode::POSCTL] {
            assert_eq!(Px4Mode::from_custom_mode(m.custom_mode()), m);
        }
        assert_eq!(Px4Mode::LOITER.custom_mode(), 0x0304_0000);
    }
}

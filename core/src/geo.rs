//! Geodetic <-> local NED, as the autopilot places its local frame: PX4's
//! azimuthal equidistant projection on a sphere of radius
//! [`EARTH_RADIUS_M`] about the local origin (`GPS_GLOBAL_ORIGIN`), so a
//! latitude and longitude from a planner or a `.plan` file lands where the
//! vehicle's own position controller would put it. ArduPilot's flat-earth
//! offsets agree to millimetres over the few hundred metres a geofence
//! allows. Altitudes are AMSL: down = origin altitude - altitude.

use nalgebra::Vector3;

/// The sphere PX4 projects on (`CONSTANTS_RADIUS_OF_EARTH`), m.
pub const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// A point on the earth: WGS84 latitude and longitude, altitude AMSL.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoPoint {
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_amsl_m: f64,
}

impl GeoPoint {
    /// A point from MAVLink's integer fields: degE7 and mm.
    pub fn from_mavlink(lat_e7: i32, lon_e7: i32, alt_mm: i32) -> Self {
        Self {
            lat_deg: f64::from(lat_e7) * 1e-7,
            lon_deg: f64::from(lon_e7) * 1e-7,
            alt_amsl_m: f64::from(alt_mm) * 1e-3,
        }
    }

    /// `p` in the local NED frame whose origin is `self`, m.
    pub fn ned_of(&self, p: &GeoPoint) -> Vector3<f64> {
        let [n, e] = self.ne_of(p.lat_deg, p.lon_deg);
        Vector3::new(n, e, self.alt_amsl_m - p.alt_amsl_m)
    }

    /// North and east of (`lat_deg`, `lon_deg`) from `self`, m.
    pub fn ne_of(&self, lat_deg: f64, lon_deg: f64) -> [f64; 2] {
        let (lat0, lat) = (self.lat_deg.to_radians(), lat_deg.to_radians());
        let d_lon = (lon_deg - self.lon_deg).to_radians();
        let (s0, c0) = lat0.sin_cos();
        let (s, c) = lat.sin_cos();
        let cos_c = (s0 * s + c0 * c * d_lon.cos()).clamp(-1.0, 1.0);
        let arc = cos_c.acos();
        // The angular distance over its chord: 1 at the origin.
        let k = if arc > 0.0 { arc / arc.sin() } else { 1.0 };
        [
            k * (c0 * s - s0 * c * d_lon.cos()) * EARTH_RADIUS_M,
            k * c * d_lon.sin() * EARTH_RADIUS_M,
        ]
    }

    /// The point at `ned_m` in the local frame whose origin is `self`.
    pub fn at_ned(&self, ned_m: &Vector3<f64>) -> GeoPoint {
        let (x, y) = (ned_m.x / EARTH_RADIUS_M, ned_m.y / EARTH_RADIUS_M);
        let arc = x.hypot(y);
        let lat0 = self.lat_deg.to_radians();
        let (s0, c0) = lat0.sin_cos();
        let (lat, lon) = if arc > 0.0 {
            let (sin_c, cos_c) = arc.sin_cos();
            let lat = (cos_c * s0 + x * sin_c * c0 / arc).asin();
            let d_lon = (y * sin_c).atan2(arc * c0 * cos_c - x * s0 * sin_c);
            (lat.to_degrees(), self.lon_deg + d_lon.to_degrees())
        } else {
            (self.lat_deg, self.lon_deg)
        };
        GeoPoint {
            lat_deg: lat,
            lon_deg: lon,
            alt_amsl_m: self.alt_amsl_m - ned_m.z,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// PX4 SITL's home, Zurich.
    const ZURICH: GeoPoint = GeoPoint {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_amsl_m: 488.0,
    };

    #[test]
    fn a_degree_of_latitude_is_a_ninetieth_of_the_quarter_meridian() {
        let p = GeoPoint {
            lat_deg: ZURICH.lat_deg + 1e-3,
            ..ZURICH
        };
        let ned = ZURICH.ned_of(&p);
        // 1e-3 degrees of arc on the sphere.
        let expected = 1e-3f64.to_radians() * EARTH_RADIUS_M;
        assert!((ned.x - expected).abs() < 1e-6, "{ned}");
        assert!(ned.y.abs() < 1e-9 && ned.z == 0.0);
    }

    #[test]
    fn east_shrinks_with_the_cosine_of_latitude_and_up_is_minus_down() {
        let p = GeoPoint {
            lon_deg: ZURICH.lon_deg + 1e-3,
            alt_amsl_m: ZURICH.alt_amsl_m + 12.0,
            ..ZURICH
        };
        let ned = ZURICH.ned_of(&p);
        let expected = 1e-3f64.to_radians() * EARTH_RADIUS_M * ZURICH.lat_deg.to_radians().cos();
        assert!((ned.y - expected).abs() < 1e-3, "{ned}");
        // The parallel curves toward the pole in the projection: half a
        // millimetre north at 75 m east.
        assert!(ned.x > 0.0 && ned.x < 1e-3, "{ned}");
        assert_eq!(ned.z, -12.0);
    }

    #[test]
    fn local_to_geodetic_and_back_is_exact_to_a_micrometre() {
        for ned in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(50.0, -30.0, -10.0),
            Vector3::new(-2000.0, 1500.0, 3.0),
        ] {
            let back = ZURICH.ned_of(&ZURICH.at_ned(&ned));
            assert!((back - ned).norm() < 1e-6, "{ned} -> {back}");
        }
    }

    #[test]
    fn mavlink_integers_are_deg_e7_and_millimetres() {
        let p = GeoPoint::from_mavlink(473_977_420, 85_455_940, 488_000);
        assert!((p.lat_deg - 47.397742).abs() < 1e-9);
        assert!((p.lon_deg - 8.545594).abs() < 1e-9);
        assert_eq!(p.alt_amsl_m, 488.0);
    }
}

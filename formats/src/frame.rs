//! Geodetic to local planar coordinates, and the antenna-to-tag lever arm.
//!
//! Conventions, used everywhere in conemap:
//! * the local frame is east-north (x east, y north) in metres, tangent to the
//!   WGS84 ellipsoid at an origin;
//! * a heading is the navigation heading (NMEA HDT): radians clockwise from
//!   true north, so the forward unit vector is `(sin h, cos h)` and the right
//!   unit vector `(cos h, -sin h)`.
//!
//! Over a work zone (hundreds of metres) the tangent-plane scaling below is
//! exact to well under a millimetre, far below UWB ranging error.

use serde::{Deserialize, Serialize};

/// WGS84 semi-major axis in metres.
const WGS84_A_M: f64 = 6_378_137.0;
/// WGS84 flattening.
const WGS84_F: f64 = 1.0 / 298.257_223_563;

/// A local east-north frame anchored at a latitude/longitude origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    origin_lat_deg: f64,
    origin_lon_deg: f64,
    /// Metres per radian of latitude at the origin (meridional radius).
    north_m_per_rad: f64,
    /// Metres per radian of longitude at the origin (normal radius times cos lat).
    east_m_per_rad: f64,
}

impl LocalFrame {
    /// A frame whose origin is the given point.
    pub fn new(origin_lat_deg: f64, origin_lon_deg: f64) -> Self {
        let e2 = WGS84_F * (2.0 - WGS84_F);
        let lat = origin_lat_deg.to_radians();
        let w = 1.0 - e2 * lat.sin().powi(2);
        let meridional = WGS84_A_M * (1.0 - e2) / w.powf(1.5);
        let normal = WGS84_A_M / w.sqrt();
        Self { origin_lat_deg, origin_lon_deg, north_m_per_rad: meridional, east_m_per_rad: normal * lat.cos() }
    }

    /// Origin latitude in degrees.
    pub fn origin_lat_deg(&self) -> f64 {
        self.origin_lat_deg
    }

    /// Origin longitude in degrees.
    pub fn origin_lon_deg(&self) -> f64 {
        self.origin_lon_deg
    }

    /// `[east_m, north_m]` of a latitude/longitude.
    pub fn to_local(&self, lat_deg: f64, lon_deg: f64) -> [f64; 2] {
        [
            (lon_deg - self.origin_lon_deg).to_radians() * self.east_m_per_rad,
            (lat_deg - self.origin_lat_deg).to_radians() * self.north_m_per_rad,
        ]
    }

    /// `[lat_deg, lon_deg]` of a local point: the exact inverse of [`Self::to_local`].
    pub fn to_geodetic(&self, east_north_m: [f64; 2]) -> [f64; 2] {
        [
            self.origin_lat_deg + (east_north_m[1] / self.north_m_per_rad).to_degrees(),
            self.origin_lon_deg + (east_north_m[0] / self.east_m_per_rad).to_degrees(),
        ]
    }
}

/// Horizontal offset of the UWB tag from the GNSS antenna, in the vehicle frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeverArm {
    /// Metres ahead of the antenna (negative: behind).
    pub forward_m: f64,
    /// Metres to the right of the antenna (negative: left).
    pub right_m: f64,
}

/// The largest lever arm component taken, metres: the tag sits on the
/// vehicle, and no road vehicle is longer than this.
pub const MAX_LEVER_ARM_M: f64 = 30.0;

impl LeverArm {
    /// Both components finite and within [`MAX_LEVER_ARM_M`], or which is not.
    pub fn check(&self) -> Result<(), String> {
        for (key, v) in [("forward_m", self.forward_m), ("right_m", self.right_m)] {
            if !(v.is_finite() && v.abs() <= MAX_LEVER_ARM_M) {
                return Err(format!(
                    "lever_arm.{key} = {v} must be metres within -{MAX_LEVER_ARM_M}..={MAX_LEVER_ARM_M} (the tag is on the vehicle)"
                ));
            }
        }
        Ok(())
    }

    /// Tag position for an antenna at `antenna_m` with navigation heading `heading_rad`.
    pub fn tag_from_antenna(&self, antenna_m: [f64; 2], heading_rad: f64) -> [f64; 2] {
        let (s, c) = heading_rad.sin_cos();
        [antenna_m[0] + self.forward_m * s + self.right_m * c, antenna_m[1] + self.forward_m * c - self.right_m * s]
    }

    /// Antenna position for a tag at `tag_m`: the inverse of [`Self::tag_from_antenna`].
    pub fn antenna_from_tag(&self, tag_m: [f64; 2], heading_rad: f64) -> [f64; 2] {
        let (s, c) = heading_rad.sin_cos();
        [tag_m[0] - self.forward_m * s - self.right_m * c, tag_m[1] - self.forward_m * c + self.right_m * s]
    }
}

/// Shortest signed angle from `from_rad` to `to_rad`, in `(-pi, pi]`.
pub fn angle_diff_rad(from_rad: f64, to_rad: f64) -> f64 {
    let d = (to_rad - from_rad).rem_euclid(std::f64::consts::TAU);
    if d > std::f64::consts::PI { d - std::f64::consts::TAU } else { d }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_degree_of_latitude_is_about_111_km() {
        let frame = LocalFrame::new(45.0, 7.0);
        let [e, n] = frame.to_local(46.0, 7.0);
        assert!(e.abs() < 1e-9);
        // Meridian arc 45..46 deg is 111.15 km; the tangent scale at 45 deg gives 111.13 km.
        assert!((n - 111_132.0).abs() < 20.0, "north {n}");
    }

    #[test]
    fn longitude_scale_shrinks_with_latitude() {
        let equator = LocalFrame::new(0.0, 0.0).to_local(0.0, 0.001)[0];
        let north = LocalFrame::new(60.0, 0.0).to_local(60.0, 0.001)[0];
        assert!((equator - 111.319_49).abs() < 1e-3, "equator {equator}");
        assert!((north / equator - 60f64.to_radians().cos()).abs() < 0.01);
    }

    #[test]
    fn geodetic_round_trip_is_exact_to_a_micrometre() {
        let frame = LocalFrame::new(40.4237, -86.9212);
        for p in [[0.0, 0.0], [123.4, -56.7], [-900.0, 450.0]] {
            let [lat, lon] = frame.to_geodetic(p);
            let q = frame.to_local(lat, lon);
            assert!((p[0] - q[0]).abs() < 1e-6 && (p[1] - q[1]).abs() < 1e-6, "{p:?} -> {q:?}");
        }
    }

    #[test]
    fn lever_arm_follows_heading() {
        let arm = LeverArm { forward_m: 1.5, right_m: 0.56 };
        // Heading north: forward is +y, right is +x.
        let t = arm.tag_from_antenna([0.0, 0.0], 0.0);
        assert!((t[0] - 0.56).abs() < 1e-12 && (t[1] - 1.5).abs() < 1e-12);
        // Heading east: forward is +x, right is -y.
        let t = arm.tag_from_antenna([10.0, 5.0], std::f64::consts::FRAC_PI_2);
        assert!((t[0] - 11.5).abs() < 1e-12 && (t[1] - 4.44).abs() < 1e-12);
        let back = arm.antenna_from_tag(t, std::f64::consts::FRAC_PI_2);
        assert!((back[0] - 10.0).abs() < 1e-12 && (back[1] - 5.0).abs() < 1e-12);
    }

    #[test]
    fn angle_diff_wraps() {
        let d = angle_diff_rad(350f64.to_radians(), 10f64.to_radians());
        assert!((d - 20f64.to_radians()).abs() < 1e-12);
        let d = angle_diff_rad(10f64.to_radians(), 350f64.to_radians());
        assert!((d + 20f64.to_radians()).abs() < 1e-12);
    }
}

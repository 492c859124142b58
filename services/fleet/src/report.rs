//! What a vehicle sends the fleet: its map of one pass past a work zone.
//!
//! A vehicle's mapper keeps one map per pass; the vehicle sends the whole
//! map of the pass it is on, again and again as it grows (each send
//! supersedes the last of that pass), and once more, `closed`, when the pass
//! is over. A send lost to a network outage is therefore never missed: the
//! next one carries everything the lost one did.

use serde::{Deserialize, Serialize};

/// The information [`ConeReport::information_since`] reports along a
/// direction with nothing to add, as a share of the later estimate's
/// (mean over its two directions): enough to keep the covariance a
/// covariance, too little to move a fused estimate.
pub const LESS_CERTAIN_SHARE: f64 = 1e-6;

/// One cone as one pass mapped it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConeReport {
    /// The radio id of the cone's anchor, where the radios report one.
    pub anchor_id: Option<u32>,
    /// WGS84 latitude, degrees.
    pub lat_deg: f64,
    /// WGS84 longitude, degrees.
    pub lon_deg: f64,
    /// Position covariance in the local east/north plane, `[ee, en, nn]`, m^2.
    pub cov_m2: [f64; 3],
    /// Ranges the estimate rests on.
    pub observations: u32,
}

impl ConeReport {
    /// A cone at `east_north_m` in `frame`, with its covariance there.
    pub fn at_local(
        frame: &formats::LocalFrame,
        anchor_id: Option<u32>,
        east_north_m: [f64; 2],
        cov_m2: [f64; 3],
        observations: u32,
    ) -> Self {
        let [lat_deg, lon_deg] = frame.to_geodetic(east_north_m);
        Self { anchor_id, lat_deg, lon_deg, cov_m2, observations }
    }

    /// What this estimate adds to `earlier`, when it holds `earlier`'s
    /// information as well as its own (the vehicle's mapper solved this
    /// pass on the earlier pass's ranges too): in information form
    /// `Lambda = Lambda_this - Lambda_earlier`, `eta = eta_this - eta_earlier`,
    /// as the report of an independent pass. Fused with `earlier`, it gives
    /// this estimate back, where fusing this estimate itself would count
    /// the earlier pass twice (the channel filter of decentralised fusion).
    ///
    /// Along a direction in which this estimate is no more certain than
    /// `earlier` (the mapper let the earlier pass weigh less, or chose
    /// another fit), there is nothing to add: the report carries a
    /// vanishing information ([`LESS_CERTAIN_SHARE`] of this estimate's)
    /// at the earlier position there, so that the fleet keeps the earlier
    /// pass's figure along it instead of counting it twice; the flag says
    /// so. `None` for a covariance that is not one.
    pub fn information_since(&self, earlier: &ConeReport) -> Option<(ConeReport, bool)> {
        use nalgebra::{Matrix2, SymmetricEigen, Vector2};
        let matrix = |[ee, en, nn]: [f64; 3]| Matrix2::new(ee, en, en, nn);
        let frame = formats::LocalFrame::new(earlier.lat_deg, earlier.lon_deg);
        let [e, n] = frame.to_local(self.lat_deg, self.lon_deg);
        let (lambda_now, lambda_before) = (matrix(self.cov_m2).try_inverse()?, matrix(earlier.cov_m2).try_inverse()?);
        // The earlier estimate is the frame's origin: its eta is zero there.
        let eta = lambda_now * Vector2::new(e, n);
        let floor = LESS_CERTAIN_SHARE * lambda_now.trace() / 2.0;
        let eigen = SymmetricEigen::new(lambda_now - lambda_before);
        let (mut cov, mut x) = (Matrix2::zeros(), Vector2::zeros());
        let mut less_certain = false;
        for k in 0..2 {
            let (value, v) = (eigen.eigenvalues[k], eigen.eigenvectors.column(k).into_owned());
            if value > floor {
                cov += v * v.transpose() / value;
                x += v * (v.dot(&eta) / value);
            } else {
                less_certain = true;
                cov += v * v.transpose() / floor;
            }
        }
        let [lat_deg, lon_deg] = frame.to_geodetic([x[0], x[1]]);
        let added = ConeReport {
            anchor_id: self.anchor_id,
            lat_deg,
            lon_deg,
            cov_m2: [cov[(0, 0)], 0.5 * (cov[(0, 1)] + cov[(1, 0)]), cov[(1, 1)]],
            observations: self.observations.saturating_sub(earlier.observations).max(1),
        };
        added.problem().is_none().then_some((added, less_certain))
    }

    /// What makes this cone unusable, if anything: the field, its value
    /// and why (a position that is not WGS84, a covariance that is not
    /// finite and positive definite).
    pub fn problem(&self) -> Option<(&'static str, f64, &'static str)> {
        if !valid_lat_lon(self.lat_deg, self.lon_deg) {
            return Some(("lat_deg/lon_deg", self.lat_deg, "not a WGS84 position"));
        }
        let [ee, en, nn] = self.cov_m2;
        if !(ee.is_finite() && en.is_finite() && nn.is_finite()) {
            return Some(("cov_m2", ee + en + nn, "not finite"));
        }
        if ee <= 0.0 || nn <= 0.0 || ee * nn - en * en <= 0.0 {
            return Some(("cov_m2", ee * nn - en * en, "not positive definite"));
        }
        None
    }
}

/// One vehicle's map of one pass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PassReport {
    /// The vehicle's id (no `/`, `*`, `$`, `#` or `?`: it is a key-expression chunk).
    pub vehicle: String,
    /// The pass, counted per vehicle from 0.
    pub pass: u64,
    /// Whether the pass is over (its last send).
    pub closed: bool,
    /// When the pass began, Unix nanoseconds.
    pub start_unix_nanos: u64,
    /// The latest data the map holds, Unix nanoseconds.
    pub end_unix_nanos: u64,
    /// Where the tag drove during the pass, WGS84 `[lat, lon]` degrees,
    /// thinned: the fleet uses it to tell which cones the pass should have seen.
    pub path: Vec<[f64; 2]>,
    /// Beyond this distance from the path a cone is not expected to be heard, m.
    pub range_limit_m: f64,
    /// The cones of the pass.
    pub cones: Vec<ConeReport>,
}

/// Why a report was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// The vehicle id cannot be a key-expression chunk.
    #[error("vehicle id {0:?} is empty or holds one of / * $ # ?")]
    VehicleId(String),
    /// A number is not finite or out of its range.
    #[error("{field} of cone {index} is {value} ({why})")]
    Cone {
        /// Which cone of the report.
        index: usize,
        /// Which field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is wrong with it.
        why: &'static str,
    },
    /// The path or the range limit is unusable.
    #[error("{0}")]
    Pass(String),
    /// Two cones of the report carry one anchor id.
    #[error("anchor id {0} appears twice in the report")]
    DuplicateAnchor(u32),
}

/// The most cones one pass may report (a work zone, not a city).
pub const MAX_CONES_PER_REPORT: usize = 256;

impl PassReport {
    /// Check everything the fleet relies on; the first problem found, named.
    pub fn check(&self) -> Result<(), ReportError> {
        if !valid_vehicle_id(&self.vehicle) {
            return Err(ReportError::VehicleId(self.vehicle.clone()));
        }
        if !(self.range_limit_m.is_finite() && self.range_limit_m > 0.0) {
            return Err(ReportError::Pass(format!("range_limit_m is {}", self.range_limit_m)));
        }
        if self.end_unix_nanos < self.start_unix_nanos {
            return Err(ReportError::Pass("the pass ends before it starts".into()));
        }
        if self.cones.len() > MAX_CONES_PER_REPORT {
            return Err(ReportError::Pass(format!("{} cones, at most {MAX_CONES_PER_REPORT}", self.cones.len())));
        }
        if let Some(p) = self.path.iter().find(|p| !valid_lat_lon(p[0], p[1])) {
            return Err(ReportError::Pass(format!("path point {p:?} is not a WGS84 position")));
        }
        let mut ids = std::collections::BTreeSet::new();
        for (index, c) in self.cones.iter().enumerate() {
            if let Some((field, value, why)) = c.problem() {
                return Err(ReportError::Cone { index, field, value, why });
            }
            if let Some(id) = c.anchor_id
                && !ids.insert(id)
            {
                return Err(ReportError::DuplicateAnchor(id));
            }
        }
        Ok(())
    }
}

/// Whether `id` can be a vehicle id: a non-empty key-expression chunk (no `/ * $ # ?`).
pub fn valid_vehicle_id(id: &str) -> bool {
    !id.is_empty() && !id.contains(['/', '*', '$', '#', '?'])
}

fn valid_lat_lon(lat: f64, lon: f64) -> bool {
    lat.is_finite() && lon.is_finite() && lat.abs() <= 90.0 && lon.abs() <= 180.0
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn report() -> PassReport {
        PassReport {
            vehicle: "van-1".into(),
            pass: 0,
            closed: true,
            start_unix_nanos: 1,
            end_unix_nanos: 2,
            path: vec![[40.0, -3.0], [40.0001, -3.0]],
            range_limit_m: 60.0,
            cones: vec![ConeReport {
                anchor_id: Some(7),
                lat_deg: 40.00005,
                lon_deg: -3.00002,
                cov_m2: [0.04, 0.0, 0.04],
                observations: 30,
            }],
        }
    }

    #[test]
    fn a_good_report_passes_and_each_bad_field_is_named() {
        assert_eq!(report().check(), Ok(()));
        let mut r = report();
        r.vehicle = "a/b".into();
        assert!(matches!(r.check(), Err(ReportError::VehicleId(_))));
        let mut r = report();
        r.cones[0].cov_m2 = [0.04, 0.05, 0.04];
        assert!(r.check().unwrap_err().to_string().contains("positive definite"));
        let mut r = report();
        r.cones[0].lat_deg = f64::NAN;
        assert!(r.check().unwrap_err().to_string().contains("cone 0"));
        let mut r = report();
        r.cones.push(r.cones[0]);
        assert_eq!(r.check(), Err(ReportError::DuplicateAnchor(7)));
        let mut r = report();
        r.range_limit_m = 0.0;
        assert!(r.check().unwrap_err().to_string().contains("range_limit_m"));
    }
}

//! Correcting ranges as they arrive.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::file::Calibration;

/// How one range was corrected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Corrected {
    /// By its anchor's own fit.
    Own,
    /// By the pooled prior (the anchor has no fit of its own).
    Prior,
    /// Not at all (no fit and no prior, or no calibration).
    Uncalibrated,
}

/// Distinct anchors seen, by how their ranges were corrected.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct AnchorCounts {
    /// Anchors corrected by a fit of their own.
    pub calibrated: u64,
    /// Anchors corrected by the prior.
    pub on_prior: u64,
    /// Anchors left as measured.
    pub uncalibrated: u64,
}

/// Applies a calibration: `d_true = (d_measured - bias_m) / scale`.
#[derive(Debug, Clone, Default)]
pub struct Corrector {
    /// `(bias_m, scale)` by anchor id.
    own: BTreeMap<u32, (f64, f64)>,
    prior: Option<(f64, f64)>,
    seen: BTreeMap<u32, Corrected>,
}

impl Corrector {
    /// A corrector for `calibration` (`None`: every range as measured, counted).
    pub fn new(calibration: Option<&Calibration>) -> Self {
        let Some(c) = calibration else { return Self::default() };
        Self {
            own: c.anchors.iter().map(|a| (a.id, (a.bias_m, a.scale))).collect(),
            prior: c.prior.map(|p| (p.bias_m, p.scale)),
            seen: BTreeMap::new(),
        }
    }

    /// The corrected range of `anchor_id` and how it was corrected. A
    /// correction that would make a range negative gives 0 (the radio said
    /// the tag is at the cone).
    pub fn correct(&mut self, anchor_id: u32, range_m: f32) -> (f32, Corrected) {
        let (correction, how) = match (self.own.get(&anchor_id), self.prior) {
            (Some(&own), _) => (Some(own), Corrected::Own),
            (None, Some(prior)) => (Some(prior), Corrected::Prior),
            (None, None) => (None, Corrected::Uncalibrated),
        };
        self.seen.entry(anchor_id).or_insert(how);
        let range = match correction {
            Some((bias_m, scale)) => ((f64::from(range_m) - bias_m) / scale).max(0.0) as f32,
            None => range_m,
        };
        (range, how)
    }

    /// Anchors seen so far, by how they were corrected.
    pub fn counts(&self) -> AnchorCounts {
        let mut c = AnchorCounts::default();
        for how in self.seen.values() {
            match how {
                Corrected::Own => c.calibrated += 1,
                Corrected::Prior => c.on_prior += 1,
                Corrected::Uncalibrated => c.uncalibrated += 1,
            }
        }
        c
    }

    /// The ids seen of one kind, ascending.
    pub fn anchors(&self, kind: Corrected) -> BTreeSet<u32> {
        self.seen.iter().filter(|(_, how)| **how == kind).map(|(id, _)| *id).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::file::{AnchorFit, Prior};

    #[test]
    fn own_fit_then_prior_then_nothing() {
        let own = AnchorFit {
            id: 5,
            bias_m: 0.2,
            scale: 1.05,
            bias_se_m: 0.0,
            scale_se: 0.0,
            ranges: 0,
            residual_mad_m: 0.0,
        };
        let prior = Prior { bias_m: 0.1, scale: 1.0, bias_sd_m: 0.0, scale_sd: 0.0, anchors: 1 };
        let c = Calibration::new(vec![], Some(prior), vec![own]);
        let mut k = Corrector::new(Some(&c));
        let (r, how) = k.correct(5, 10.7);
        assert_eq!(how, Corrected::Own);
        assert!((r - 10.0).abs() < 1e-5, "{r}");
        let (r, how) = k.correct(6, 10.1);
        assert_eq!(how, Corrected::Prior);
        assert!((r - 10.0).abs() < 1e-5, "{r}");
        assert_eq!(k.correct(6, 0.05).0, 0.0, "never negative");
        k.correct(5, 3.0);
        assert_eq!(k.counts(), AnchorCounts { calibrated: 1, on_prior: 1, uncalibrated: 0 });

        let no_prior = Calibration::new(vec![], None, vec![own]);
        let mut k = Corrector::new(Some(&no_prior));
        assert_eq!(k.correct(6, 10.1), (10.1, Corrected::Uncalibrated));
        let mut none = Corrector::new(None);
        assert_eq!(none.correct(5, 10.7), (10.7, Corrected::Uncalibrated));
        assert_eq!(none.counts().uncalibrated, 1);
        assert_eq!(k.anchors(Corrected::Uncalibrated).into_iter().collect::<Vec<_>>(), vec![6]);
    }
}

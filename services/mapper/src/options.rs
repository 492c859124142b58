//! Solver settings, validated once at construction so the solve itself cannot
//! meet a bad setting.

use serde::{Deserialize, Serialize};

/// Settings of the anchor solver ([`crate::localise_anchor`], [`crate::OnlineAnchor`]).
///
/// Fields are private so that every value in use has passed validation; build
/// one from [`SolverOptions::default`] and the `with_*` methods, or deserialise
/// it (TOML/JSON) with the same checks. The defaults suit metre-scale work
/// zones and need no tuning.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(try_from = "Settings", into = "Settings")]
pub struct SolverOptions(Settings);

/// The settings, checked or not: [`SolverOptions`] holds them checked, and
/// they are its on-disk form, where every field defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct Settings {
    max_iterations: u32,
    step_tolerance_m: f64,
    cost_tolerance: f64,
    initial_damping: f64,
    max_condition_number: f64,
    loss: Loss,
}

/// The loss on each observation's residual `r` (metres), over the robust
/// scale `s` (see [`crate::solver`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Loss {
    /// `r^2`: the paper's weighted least squares.
    #[default]
    Squared,
    /// Huber with `k = 1.345 s` (95 % efficiency on Gaussian noise):
    /// quadratic within `k`, linear beyond, so an outlier's pull is bounded.
    Huber,
    /// Cauchy with `c = 2.385 s`: an outlier's pull falls towards 0 as it
    /// grows.
    Cauchy,
}

/// Huber's tuning constant, in robust-scale units.
pub const HUBER_K: f64 = 1.345;
/// Cauchy's tuning constant, in robust-scale units.
pub const CAUCHY_C: f64 = 2.385;

impl Loss {
    /// The IRLS weight of a residual `u` in robust-scale units, in (0, 1].
    pub fn weight(self, u: f64) -> f64 {
        match self {
            Self::Squared => 1.0,
            Self::Huber => {
                let a = u.abs();
                if a <= HUBER_K { 1.0 } else { HUBER_K / a }
            }
            Self::Cauchy => 1.0 / (1.0 + (u / CAUCHY_C).powi(2)),
        }
    }
}

/// Every loss with its name (config files, flags, reports).
const LOSS_NAMES: [(Loss, &str); 3] = [(Loss::Squared, "squared"), (Loss::Huber, "huber"), (Loss::Cauchy, "cauchy")];

impl std::str::FromStr for Loss {
    type Err = OptionsError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        LOSS_NAMES
            .iter()
            .find(|(_, name)| *name == s)
            .map(|(loss, _)| *loss)
            .ok_or_else(|| OptionsError::Loss { value: s.into() })
    }
}

impl std::fmt::Display for Loss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = LOSS_NAMES.iter().find(|(loss, _)| loss == self).map_or("?", |(_, name)| name);
        f.write_str(name)
    }
}

/// Default cap on Gauss-Newton iterations of a batch solve. A well-posed
/// anchor converges in well under 20; the cap only bounds pathological cases.
pub const DEFAULT_MAX_ITERATIONS: u32 = 50;

/// Default step below which the solve counts as converged, metres: far below
/// UWB ranging noise, and tight enough that two solves reaching the same
/// minimum from different starts agree to about a micrometre.
pub const DEFAULT_STEP_TOLERANCE_M: f64 = 1e-8;

/// Default relative cost decrease below which the solve counts as converged.
pub const DEFAULT_COST_TOLERANCE: f64 = 1e-12;

/// Default initial Levenberg-Marquardt damping, relative to the mean diagonal
/// of the normal matrix: small, so that a good start takes near-Gauss-Newton steps.
pub const DEFAULT_INITIAL_DAMPING: f64 = 1e-3;

/// Default condition-number limit of the normal matrices (see
/// [`SolverOptions::max_condition_number`]). About 1e8 is where half of the
/// 16 significant digits of f64 are lost, and corresponds to a tag path whose
/// lateral spread is under 1e-4 of its length.
pub const DEFAULT_MAX_CONDITION_NUMBER: f64 = 1e8;

impl Default for Settings {
    fn default() -> Self {
        Self {
            max_iterations: DEFAULT_MAX_ITERATIONS,
            step_tolerance_m: DEFAULT_STEP_TOLERANCE_M,
            cost_tolerance: DEFAULT_COST_TOLERANCE,
            initial_damping: DEFAULT_INITIAL_DAMPING,
            max_condition_number: DEFAULT_MAX_CONDITION_NUMBER,
            loss: Loss::Squared,
        }
    }
}

impl SolverOptions {
    /// Cap on Gauss-Newton iterations (accepted and rejected steps both count).
    pub fn max_iterations(&self) -> u32 {
        self.0.max_iterations
    }

    /// Step length below which the solve has converged, metres.
    pub fn step_tolerance_m(&self) -> f64 {
        self.0.step_tolerance_m
    }

    /// Relative cost decrease below which the solve has converged.
    pub fn cost_tolerance(&self) -> f64 {
        self.0.cost_tolerance
    }

    /// Initial damping, relative to the mean diagonal of the normal matrix.
    pub fn initial_damping(&self) -> f64 {
        self.0.initial_damping
    }

    /// Condition-number limit. Above it, the linearised initialiser's 3x3
    /// matrix means the tag path is (nearly) a straight line, and the solver
    /// switches to its along-line initialiser; the final 2x2 matrix J^T W J
    /// above it means the anchor is not observable (e.g. it lies on the tag
    /// path), reported as [`crate::SolveStatus::IllConditioned`].
    pub fn max_condition_number(&self) -> f64 {
        self.0.max_condition_number
    }

    /// The loss on the residuals.
    pub fn loss(&self) -> Loss {
        self.0.loss
    }

    /// Sets [`Self::loss`].
    pub fn with_loss(mut self, loss: Loss) -> Self {
        self.0.loss = loss;
        self
    }

    /// Sets [`Self::max_iterations`]; it must be at least 1.
    pub fn with_max_iterations(mut self, max_iterations: u32) -> Result<Self, OptionsError> {
        if max_iterations == 0 {
            return Err(OptionsError::ZeroMaxIterations);
        }
        self.0.max_iterations = max_iterations;
        Ok(self)
    }

    /// Sets [`Self::step_tolerance_m`]; it must be finite and positive.
    pub fn with_step_tolerance_m(mut self, step_tolerance_m: f64) -> Result<Self, OptionsError> {
        self.0.step_tolerance_m = finite(step_tolerance_m, |v| v > 0.0, |value| OptionsError::StepTolerance { value })?;
        Ok(self)
    }

    /// Sets [`Self::cost_tolerance`]; it must be finite and not negative.
    pub fn with_cost_tolerance(mut self, cost_tolerance: f64) -> Result<Self, OptionsError> {
        self.0.cost_tolerance = finite(cost_tolerance, |v| v >= 0.0, |value| OptionsError::CostTolerance { value })?;
        Ok(self)
    }

    /// Sets [`Self::initial_damping`]; it must be finite and not negative.
    pub fn with_initial_damping(mut self, initial_damping: f64) -> Result<Self, OptionsError> {
        self.0.initial_damping = finite(initial_damping, |v| v >= 0.0, |value| OptionsError::InitialDamping { value })?;
        Ok(self)
    }

    /// Sets [`Self::max_condition_number`]; it must be finite and above 1.
    pub fn with_max_condition_number(mut self, max_condition_number: f64) -> Result<Self, OptionsError> {
        self.0.max_condition_number =
            finite(max_condition_number, |v| v > 1.0, |value| OptionsError::MaxConditionNumber { value })?;
        Ok(self)
    }
}

/// `value` where it is finite and `ok`, else the error `rejected` makes of it.
fn finite(value: f64, ok: impl Fn(f64) -> bool, rejected: impl Fn(f64) -> OptionsError) -> Result<f64, OptionsError> {
    if value.is_finite() && ok(value) { Ok(value) } else { Err(rejected(value)) }
}

/// A rejected solver setting.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum OptionsError {
    /// `loss` named no known loss.
    #[error("loss must be squared, huber or cauchy, got `{value}`")]
    Loss {
        /// The rejected value.
        value: String,
    },
    /// `max_iterations` was 0: the solver could not even refine its start.
    #[error("max_iterations must be at least 1")]
    ZeroMaxIterations,
    /// `step_tolerance_m` was not finite and positive.
    #[error("step_tolerance_m must be finite and positive, got {value}")]
    StepTolerance {
        /// The rejected value.
        value: f64,
    },
    /// `cost_tolerance` was not finite and non-negative.
    #[error("cost_tolerance must be finite and non-negative, got {value}")]
    CostTolerance {
        /// The rejected value.
        value: f64,
    },
    /// `initial_damping` was not finite and non-negative.
    #[error("initial_damping must be finite and non-negative, got {value}")]
    InitialDamping {
        /// The rejected value.
        value: f64,
    },
    /// `max_condition_number` was not finite and above 1.
    #[error("max_condition_number must be finite and above 1, got {value}")]
    MaxConditionNumber {
        /// The rejected value.
        value: f64,
    },
}

impl From<SolverOptions> for Settings {
    fn from(o: SolverOptions) -> Self {
        o.0
    }
}

impl TryFrom<Settings> for SolverOptions {
    type Error = OptionsError;

    fn try_from(f: Settings) -> Result<Self, Self::Error> {
        SolverOptions::default()
            .with_max_iterations(f.max_iterations)?
            .with_step_tolerance_m(f.step_tolerance_m)?
            .with_cost_tolerance(f.cost_tolerance)?
            .with_initial_damping(f.initial_damping)?
            .with_max_condition_number(f.max_condition_number)
            .map(|o| o.with_loss(f.loss))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_settings_are_rejected_with_their_value() {
        let o = SolverOptions::default();
        assert_eq!(o.with_max_iterations(0), Err(OptionsError::ZeroMaxIterations));
        assert_eq!(o.with_step_tolerance_m(0.0), Err(OptionsError::StepTolerance { value: 0.0 }));
        assert!(matches!(o.with_step_tolerance_m(f64::NAN), Err(OptionsError::StepTolerance { .. })));
        assert_eq!(o.with_cost_tolerance(-1.0), Err(OptionsError::CostTolerance { value: -1.0 }));
        assert_eq!(o.with_initial_damping(f64::INFINITY), Err(OptionsError::InitialDamping { value: f64::INFINITY }));
        assert_eq!(o.with_max_condition_number(1.0), Err(OptionsError::MaxConditionNumber { value: 1.0 }));
        let tuned = o.with_max_iterations(7).and_then(|o| o.with_step_tolerance_m(1e-6)).unwrap();
        assert_eq!((tuned.max_iterations(), tuned.step_tolerance_m()), (7, 1e-6));
    }

    #[test]
    fn toml_round_trips_defaults_fill_in_and_checks_apply() {
        let o = SolverOptions::default().with_max_iterations(9).unwrap();
        let text = toml::to_string(&o).unwrap();
        assert_eq!(toml::from_str::<SolverOptions>(&text).unwrap(), o);
        let partial: SolverOptions = toml::from_str("max_iterations = 12").unwrap();
        assert_eq!(partial, SolverOptions::default().with_max_iterations(12).unwrap());
        assert!(toml::from_str::<SolverOptions>("max_iterations = 0").is_err());
        assert!(toml::from_str::<SolverOptions>("max_iteration = 3").is_err(), "unknown field");
        let huber: SolverOptions = toml::from_str("loss = \"huber\"").unwrap();
        assert_eq!(huber.loss(), Loss::Huber);
        assert!(toml::from_str::<SolverOptions>("loss = \"l1\"").is_err());
        assert_eq!("cauchy".parse::<Loss>(), Ok(Loss::Cauchy));
        assert_eq!("l1".parse::<Loss>(), Err(OptionsError::Loss { value: "l1".into() }));
    }

    #[test]
    fn robust_weights_are_one_inside_and_fall_outside() {
        assert_eq!(Loss::Squared.weight(50.0), 1.0);
        assert_eq!(Loss::Huber.weight(1.0), 1.0);
        assert!((Loss::Huber.weight(-2.69) - 0.5).abs() < 1e-12);
        assert!((Loss::Cauchy.weight(CAUCHY_C) - 0.5).abs() < 1e-12);
        assert!(Loss::Cauchy.weight(100.0) < Loss::Huber.weight(100.0));
    }
}

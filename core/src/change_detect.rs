//! Decides "the mass changed" (Remark 4's trigger for re-learning).
//!
//! Two independent tests, either may fire:
//!
//! 1. **Mass estimate** ([`MassChangeDetector::update`], once per
//!    [`MassUpdate`]): the estimate differs from the *reference mass* (the
//!    mass the current policy was learned for) by more than `rel_threshold`
//!    and by more than `sigma_threshold` standard deviations, the estimate is
//!    certain enough (`std_kg / mass_kg <= max_std_rel`), and all of that holds
//!    without interruption for `confirm_s` of airborne time. The estimator's
//!    own innovation CUSUM re-initialises it within a fraction of a second of
//!    a step, so the confirmation is what rejects gusts: a gust is a force
//!    that comes and goes, a payload stays.
//! 2. **Bellman residual** ([`MassChangeDetector::observe_bellman_residual`]):
//!    the residual statistic of the current policy on fresh data, compared
//!    with a threshold on `bellman_consecutive` consecutive windows (the
//!    learner decides what the statistic is; see [`residual_exceeds`]).
//!
//! After an event the detector holds off for `rearm_s`, then takes the
//! settled estimate as the new reference, so a second change in the same
//! flight is detected against the new mass. The controller may set the
//! reference itself at any time ([`MassChangeDetector::set_reference`]).
//!
//! Pure and clock-free: time comes from the updates.

use serde::{Deserialize, Serialize};

use crate::mass::{MassUpdate, SampleStatus, SkipReason};
use irl_range::Range;

/// A configuration value is out of its valid range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("controller.mass_change.{key}: {reason}")]
pub struct ChangeConfigError {
    /// The offending key (relative to `controller.mass_change`).
    pub key: &'static str,
    /// Why it is refused.
    pub reason: String,
}

/// Tuning of the mass-change detector (`controller.mass_change` in the config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MassChangeConfig {
    /// Run the detector. When false it never reports a change.
    pub enabled: bool,
    /// Smallest relative mass change reported (dimensionless, 0.1 = 10 %).
    pub rel_threshold: f64,
    /// The change must also exceed this many standard deviations of the estimate.
    pub sigma_threshold: f64,
    /// The estimate must be at least this certain: std_kg / mass_kg (dimensionless).
    pub max_std_rel: f64,
    /// Without a reference set by the controller, the first estimate at least
    /// this certain (std_kg / mass_kg) becomes the reference (dimensionless).
    pub reference_max_std_rel: f64,
    /// How long the change must persist, airborne, before it is reported (s).
    pub confirm_s: f64,
    /// Hold-off after an event before the settled estimate becomes the new
    /// reference and detection re-arms (s).
    pub rearm_s: f64,
    /// Bellman-residual test: threshold on the residual statistic; `null`
    /// disables the test. The controller reports the largest relative
    /// Bellman residual over the axes of the learned weights on the last
    /// `supervisor.monitor_window_s` of flight (probing at
    /// `probing.monitor_fraction`), about once a second: 6e-5 on the paper's
    /// vehicle, at most 0.03 in `realistic.yaml` / `gusts.yaml` air, about
    /// 0.5 once the policy was learned for a mass 30 % off. Default 0.1.
    pub bellman_threshold: Option<f64>,
    /// Bellman-residual test: consecutive windows above the threshold needed.
    pub bellman_consecutive: u32,
    /// Bellman-residual test calibrated to the air: the first this many
    /// residuals after each switch are the learned policy's own level in
    /// the air it flies in (turbulence leaves a residual no policy removes);
    /// they raise no alarm, and the threshold becomes the larger of
    /// `bellman_threshold` and `bellman_calibration_factor` times their
    /// largest. 0 = `bellman_threshold` alone.
    pub bellman_calibration_windows: u32,
    /// See `bellman_calibration_windows`.
    pub bellman_calibration_factor: f64,
}

impl Default for MassChangeConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            rel_threshold: 0.1,
            sigma_threshold: 3.0,
            max_std_rel: 0.05,
            reference_max_std_rel: 0.01,
            confirm_s: 2.0,
            rearm_s: 3.0,
            bellman_threshold: Some(0.1),
            bellman_consecutive: 3,
            bellman_calibration_windows: 0,
            bellman_calibration_factor: 3.0,
        }
    }
}

impl MassChangeConfig {
    /// Refuse values that would make the detector meaningless, naming the key.
    pub fn validate(&self) -> Result<(), ChangeConfigError> {
        let check = |range: Range, key: &'static str, x: f64, unit: &str| {
            range.check(key, x, unit).map_err(|e| ChangeConfigError {
                key,
                reason: e.reason,
            })
        };
        let day = crate::limits::MAX_DURATION_S;
        check(
            Range::positive().below(1.0),
            "rel_threshold",
            self.rel_threshold,
            "",
        )?;
        check(
            Range::closed(0.0, 1000.0),
            "sigma_threshold",
            self.sigma_threshold,
            "",
        )?;
        check(
            Range::positive().at_most(1.0),
            "max_std_rel",
            self.max_std_rel,
            "",
        )?;
        check(
            Range::positive().at_most(1.0),
            "reference_max_std_rel",
            self.reference_max_std_rel,
            "",
        )?;
        check(Range::closed(0.0, day), "confirm_s", self.confirm_s, "s")?;
        check(Range::closed(0.0, day), "rearm_s", self.rearm_s, "s")?;
        // `null` disables the test.
        if let Some(t) = self.bellman_threshold {
            check(Range::positive().at_most(1e6), "bellman_threshold", t, "")?;
        }
        check(
            Range::closed(1.0, 1000.0),
            "bellman_calibration_factor",
            self.bellman_calibration_factor,
            "",
        )?;
        irl_range::check_count(
            "bellman_calibration_windows",
            self.bellman_calibration_windows as usize,
            0,
            1000,
        )
        .map_err(|e| ChangeConfigError {
            key: "bellman_calibration_windows",
            reason: e.reason,
        })?;
        irl_range::check_count(
            "bellman_consecutive",
            self.bellman_consecutive as usize,
            1,
            crate::limits::MAX_CONSECUTIVE,
        )
        .map_err(|e| ChangeConfigError {
            key: "bellman_consecutive",
            reason: e.reason,
        })
    }
}

/// Outcome of one Bellman-residual comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResidualVerdict {
    /// The residual is at or below the threshold: the policy still fits the data.
    Consistent,
    /// The residual exceeds the threshold.
    Exceeded,
    /// The statistic is NaN / infinite / negative: no evidence either way (the
    /// learner's data is broken; that is the failsafe's business, not a mass change).
    Invalid,
}

/// The Bellman-residual test: `stat > threshold`. `stat` is whatever
/// non-negative residual statistic the learner computes on fresh data for
/// the current policy (e.g. the RMS of the residual of (32) over a window,
/// or that RMS divided by its value at convergence).
pub fn residual_exceeds(stat: f64, threshold: f64) -> ResidualVerdict {
    if !stat.is_finite() || stat < 0.0 {
        ResidualVerdict::Invalid
    } else if stat > threshold {
        ResidualVerdict::Exceeded
    } else {
        ResidualVerdict::Consistent
    }
}

/// Which test reported the change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChangeSource {
    /// The mass estimate left the reference band persistently.
    MassEstimate,
    /// The Bellman residual of the current policy exceeded its threshold.
    BellmanResidual,
}

/// "The mass changed": re-learn.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MassChangeEvent {
    /// Vehicle time of the decision (us).
    pub time_us: u64,
    /// Which test fired.
    pub source: ChangeSource,
    /// The mass the current policy was learned for (kg).
    pub reference_mass_kg: f64,
    /// The estimate at the decision (kg).
    pub mass_kg: f64,
    /// (mass_kg - reference_mass_kg) / reference_mass_kg.
    pub rel_change: f64,
    /// Vehicle time when the change condition started to hold (us): the
    /// estimator's step, not the confirmation.
    pub onset_us: u64,
    /// The Bellman test's evidence: (residual, threshold in force).
    #[serde(default)]
    pub residual: Option<(f64, f64)>,
}

/// The mass-change detector. Serde so that a checkpoint keeps it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MassChangeDetector {
    cfg: MassChangeConfig,
    reference_mass_kg: Option<f64>,
    /// Airborne time since the condition started (us), and its start.
    pending_since_us: Option<u64>,
    last_time_us: Option<u64>,
    /// After an event: re-arm at this time.
    rearm_at_us: Option<u64>,
    bellman_run: u32,
    /// Residuals seen since the last switch, up to the calibration's count,
    /// and the largest of them.
    #[serde(default)]
    calibration: (u32, f64),
    last_update: Option<MassUpdate>,
    events: u64,
}

impl MassChangeDetector {
    /// A detector; the reference mass is taken from the first certain
    /// estimate unless set with [`Self::set_reference`].
    pub fn new(cfg: &MassChangeConfig) -> Result<Self, ChangeConfigError> {
        cfg.validate()?;
        Ok(Self {
            cfg: cfg.clone(),
            reference_mass_kg: None,
            pending_since_us: None,
            last_time_us: None,
            rearm_at_us: None,
            bellman_run: 0,
            calibration: (0, 0.0),
            last_update: None,
            events: 0,
        })
    }

    /// The mass the current policy is taken to be learned for (kg).
    pub fn reference_mass_kg(&self) -> Option<f64> {
        self.reference_mass_kg
    }

    /// Number of events reported so far.
    pub fn events(&self) -> u64 {
        self.events
    }

    /// The controller learned (or switched to) a policy for this mass: detect
    /// changes against it from now on. Ignored unless finite and positive.
    pub fn set_reference(&mut self, mass_kg: f64) {
        if mass_kg.is_finite() && mass_kg > 0.0 {
            self.reference_mass_kg = Some(mass_kg);
            self.pending_since_us = None;
            self.rearm_at_us = None;
            self.bellman_run = 0;
            self.calibration = (0, 0.0);
        }
    }

    /// The Bellman test's threshold in force (None: the test is off).
    pub fn bellman_threshold(&self) -> Option<f64> {
        let t = self.cfg.bellman_threshold?;
        let (_, level) = self.calibration;
        Some(t.max(self.cfg.bellman_calibration_factor * level))
    }

    fn certain(&self, u: &MassUpdate) -> bool {
        u.mass_kg.is_finite()
            && u.std_kg.is_finite()
            && u.std_kg <= self.cfg.max_std_rel * u.mass_kg
    }

    /// Feed the estimator's output of one state update.
    pub fn update(&mut self, u: &MassUpdate) -> Option<MassChangeEvent> {
        self.last_time_us = Some(u.time_us);
        self.last_update = Some(*u);
        if !self.cfg.enabled {
            return None;
        }
        let airborne = !matches!(
            u.status,
            SampleStatus::Skipped(SkipReason::NotAirborne)
                | SampleStatus::Skipped(SkipReason::Disabled)
        );
        if let Some(t) = self.rearm_at_us {
            if u.time_us < t {
                return None;
            }
            if airborne && u.std_kg <= self.cfg.reference_max_std_rel * u.mass_kg {
                self.rearm_at_us = None;
                self.reference_mass_kg = Some(u.mass_kg);
            }
            return None;
        }
        if !airborne {
            self.pending_since_us = None;
            return None;
        }
        let Some(m_ref) = self.reference_mass_kg else {
            if u.std_kg.is_finite() && u.std_kg <= self.cfg.reference_max_std_rel * u.mass_kg {
                self.reference_mass_kg = Some(u.mass_kg);
            }
            return None;
        };
        let dm = u.mass_kg - m_ref;
        let changed = self.certain(u)
            && dm.abs() > self.cfg.rel_threshold * m_ref
            && dm.abs() > self.cfg.sigma_threshold * u.std_kg;
        if !changed {
            self.pending_since_us = None;
            return None;
        }
        let since = *self.pending_since_us.get_or_insert(u.time_us);
        if (u.time_us - since) as f64 * 1e-6 + 1e-9 < self.cfg.confirm_s {
            return None;
        }
        Some(self.fire(
            u.time_us,
            since,
            ChangeSource::MassEstimate,
            m_ref,
            u.mass_kg,
        ))
    }

    /// Feed one Bellman-residual statistic of the current policy on fresh
    /// data (see [`residual_exceeds`]); fires after `bellman_consecutive`
    /// consecutive exceedances. Disabled while `bellman_threshold` is null.
    pub fn observe_bellman_residual(&mut self, time_us: u64, stat: f64) -> Option<MassChangeEvent> {
        self.cfg.bellman_threshold?;
        if !self.cfg.enabled || self.rearm_at_us.is_some_and(|t| time_us < t) {
            return None;
        }
        let (seen, level) = self.calibration;
        if seen < self.cfg.bellman_calibration_windows {
            if stat.is_finite() && stat >= 0.0 {
                self.calibration = (seen + 1, level.max(stat));
            }
            return None;
        }
        let threshold = self.bellman_threshold()?;
        match residual_exceeds(stat, threshold) {
            ResidualVerdict::Exceeded => self.bellman_run += 1,
            ResidualVerdict::Consistent => self.bellman_run = 0,
            ResidualVerdict::Invalid => return None,
        }
        if self.bellman_run < self.cfg.bellman_consecutive {
            return None;
        }
        let m = self.last_update.map(|u| u.mass_kg);
        let m_ref = self.reference_mass_kg.or(m).unwrap_or(f64::NAN);
        let mut ev = self.fire(
            time_us,
            time_us,
            ChangeSource::BellmanResidual,
            m_ref,
            m.unwrap_or(m_ref),
        );
        ev.residual = Some((stat, threshold));
        Some(ev)
    }

    fn fire(
        &mut self,
        time_us: u64,
        onset_us: u64,
        source: ChangeSource,
        m_ref: f64,
        m: f64,
    ) -> MassChangeEvent {
        self.events += 1;
        self.pending_since_us = None;
        self.bellman_run = 0;
        self.rearm_at_us = Some(time_us + (self.cfg.rearm_s * 1e6) as u64);
        let ev = MassChangeEvent {
            time_us,
            source,
            reference_mass_kg: m_ref,
            mass_kg: m,
            rel_change: (m - m_ref) / m_ref,
            onset_us,
            residual: None,
        };
        tracing::info!(
            time_us,
            ?source,
            reference_mass_kg = m_ref,
            mass_kg = m,
            "mass change detected"
        );
        ev
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mass::{MeasurementSource, SampleStatus};

    fn upd(t_s: f64, mass_kg: f64, std_kg: f64) -> MassUpdate {
        MassUpdate {
            time_us: (t_s * 1e6) as u64,
            mass_kg,
            std_kg,
            hover_thrust_norm: 0.5 * mass_kg,
            hover_thrust_std: 0.5 * std_kg,
            innovation_mps2: 0.0,
            innovation_test: 0.0,
            accel_noise_std_mps2: 1.0,
            cusum_increase: 0.0,
            cusum_decrease: 0.0,
            step_detected: false,
            source: Some(MeasurementSource::Imu),
            status: SampleStatus::Used,
        }
    }

    #[test]
    fn config_keys_are_validated() {
        MassChangeConfig::default().validate().unwrap();
        let c = MassChangeConfig {
            bellman_consecutive: 0,
            ..Default::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "bellman_consecutive");
        let c = MassChangeConfig {
            rel_threshold: 0.0,
            ..Default::default()
        };
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("controller.mass_change.rel_threshold"));
        assert!(serde_yaml::from_str::<MassChangeConfig>("confirm_s: 2\nfoo: 1\n").is_err());
    }

    #[test]
    fn persistent_change_fires_once_after_confirmation_and_rearms() {
        let mut d = MassChangeDetector::new(&MassChangeConfig::default()).unwrap();
        let mut events = vec![];
        for k in 0..2000 {
            let t = k as f64 * 0.01;
            let m = if t < 5.0 {
                1.0
            } else if t < 12.0 {
                1.3
            } else {
                1.0
            };
            if let Some(e) = d.update(&upd(t, m, 0.01)) {
                events.push(e);
            }
        }
        assert_eq!(events.len(), 2, "{events:?}");
        assert!((events[0].time_us as f64 * 1e-6 - 7.0).abs() < 0.02);
        assert!((events[0].rel_change - 0.3).abs() < 1e-9);
        assert!((events[1].time_us as f64 * 1e-6 - 14.0).abs() < 0.02);
        assert!((events[1].reference_mass_kg - 1.3).abs() < 1e-9);
        assert!((d.reference_mass_kg().unwrap() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn transient_or_uncertain_or_small_deviations_do_not_fire() {
        let mut d = MassChangeDetector::new(&MassChangeConfig::default()).unwrap();
        d.set_reference(1.0);
        for k in 0..3000 {
            let t = k as f64 * 0.01;
            // 1.9 s excursions of 20 %, a persistent 8 % offset, an uncertain 30 %.
            let (m, s) = match t {
                t if (5.0..6.9).contains(&t) => (1.2, 0.01),
                t if (10.0..20.0).contains(&t) => (1.08, 0.005),
                t if (20.0..25.0).contains(&t) => (1.3, 0.1),
                _ => (1.0, 0.01),
            };
            assert!(d.update(&upd(t, m, s)).is_none(), "t = {t}");
        }
    }

    #[test]
    fn bellman_test_needs_consecutive_exceedances_and_ignores_nan() {
        assert_eq!(residual_exceeds(2.0, 1.0), ResidualVerdict::Exceeded);
        assert_eq!(residual_exceeds(0.5, 1.0), ResidualVerdict::Consistent);
        assert_eq!(residual_exceeds(f64::NAN, 1.0), ResidualVerdict::Invalid);
        let cfg = MassChangeConfig {
            bellman_threshold: Some(1.0),
            ..Default::default()
        };
        let mut d = MassChangeDetector::new(&cfg).unwrap();
        d.set_reference(1.0);
        d.update(&upd(0.0, 1.0, 0.01));
        assert!(d.observe_bellman_residual(1, 2.0).is_none());
        assert!(d.observe_bellman_residual(2, 0.5).is_none());
        assert!(d.observe_bellman_residual(3, 2.0).is_none());
        assert!(d.observe_bellman_residual(4, f64::NAN).is_none());
        assert!(d.observe_bellman_residual(5, 2.0).is_none());
        let e = d.observe_bellman_residual(6, 2.0).unwrap();
        assert_eq!(e.source, ChangeSource::BellmanResidual);
        // Off with a null threshold.
        let off = MassChangeConfig {
            bellman_threshold: None,
            ..Default::default()
        };
        let mut d = MassChangeDetector::new(&off).unwrap();
        for k in 0..10 {
            assert!(d.observe_bellman_residual(k, 1e9).is_none());
        }
    }

    /// Calibrated to the air: the first residuals after a switch set the
    /// level (here 0.05: turbulence), so 0.12 raises nothing, while three
    /// windows at 0.4 (the policy no longer fits) fire, with the evidence.
    /// Uncalibrated, 0.12 over the 0.1 threshold fires.
    #[test]
    fn the_bellman_test_learns_the_airs_level_after_each_switch() {
        let run = |windows: u32, late: f64| {
            let cfg = MassChangeConfig {
                bellman_calibration_windows: windows,
                bellman_calibration_factor: 3.0,
                ..Default::default()
            };
            let mut d = MassChangeDetector::new(&cfg).unwrap();
            d.update(&upd(0.0, 1.0, 0.001));
            d.set_reference(1.0);
            let mut fired = None;
            for k in 0..20u64 {
                let r = if k < 5 { 0.05 } else { late };
                if let Some(ev) = d.observe_bellman_residual(k * 1_000_000, r) {
                    fired = Some(ev);
                }
            }
            (fired, d.bellman_threshold())
        };
        let (ev, t) = run(5, 0.12);
        assert!(ev.is_none(), "{ev:?}");
        assert!((t.unwrap() - 0.15).abs() < 1e-12, "{t:?}");
        let (ev, _) = run(5, 0.4);
        let ev = ev.expect("a policy that no longer fits");
        assert_eq!(ev.source, ChangeSource::BellmanResidual);
        assert_eq!(ev.residual, Some((0.4, 0.15000000000000002)));
        let (ev, t) = run(0, 0.12);
        assert!(ev.is_some() && t == Some(0.1), "{ev:?} {t:?}");
    }
}

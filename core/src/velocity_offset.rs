//! The velocity estimate made consistent with the position estimate.
//!
//! PX4's EKF2 on SIH reports velocities 0.05-0.3 m/s away from the rate of
//! its own position estimate, per axis and for tens of seconds (measured over
//! the learning windows of real flights: mean of v - dp/dt). The outer loop
//! tracks the position estimate, so with the raw velocity a stiff policy
//! settles K_v / K_p x offset away from the reference, and the learning data
//! are centred off the origin, where the paper's quadratic basis fits the
//! tanh-saturated value function with spurious p^2 / p v terms (our SITL with
//! a 0.15 m/s offset: quadratic actor terms 0.002 -> 0.008, tracking 0.04 ->
//! 0.16 m).
//!
//! A complementary filter: the slow part of the velocity comes from the
//! position (the low-passed difference v - dp/dt is the offset), the fast
//! part from the velocity estimate. The finite differences telescope, so the
//! offset's noise is about position noise / time constant, whatever the rate.

use nalgebra::Vector3;

use crate::config::VelocityOffsetConfig;

/// Steps longer than this are gaps: the filter restarts from its estimate.
const MAX_STEP_S: f64 = 0.2;

/// The offset estimate of one vehicle (ENU; any frame works, the filter is
/// per axis).
#[derive(Debug, Clone)]
pub struct VelocityOffset {
    cfg: VelocityOffsetConfig,
    offset_mps: Vector3<f64>,
    last: Option<(u64, Vector3<f64>, Vector3<f64>)>,
    /// Seconds of accepted steps: until one time constant has passed the
    /// estimate is the plain mean of them (converges as fast as the data
    /// allow), then the low-pass.
    averaged_s: f64,
}

impl VelocityOffset {
    /// A filter with a zero offset.
    pub fn new(cfg: &VelocityOffsetConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            offset_mps: Vector3::zeros(),
            last: None,
            averaged_s: 0.0,
        }
    }

    /// Take a (time, position m, velocity m/s) sample; returns the velocity
    /// to use (the sample's minus the offset; the sample's when disabled).
    pub fn correct(
        &mut self,
        time_us: u64,
        pos_m: &Vector3<f64>,
        vel_mps: &Vector3<f64>,
    ) -> Vector3<f64> {
        if !self.cfg.enabled {
            return *vel_mps;
        }
        if let Some((t0, p0, v0)) = self.last {
            let h = time_us.saturating_sub(t0) as f64 * 1e-6;
            if h > 0.0 && h <= MAX_STEP_S {
                let mid_v = 0.5 * (v0 + vel_mps);
                let unexplained = pos_m - p0 - mid_v * h;
                if unexplained.amax() <= self.cfg.reset_step_m {
                    // v - dp/dt over the step, averaged then low-passed.
                    self.averaged_s += h;
                    let alpha = h / self.averaged_s.min(self.cfg.time_constant_s);
                    let inconsistency = -unexplained / h;
                    self.offset_mps += alpha * (inconsistency - self.offset_mps);
                    let max = self.cfg.max_mps;
                    self.offset_mps = self.offset_mps.map(|c| c.clamp(-max, max));
                }
            }
        }
        self.last = Some((time_us, *pos_m, *vel_mps));
        vel_mps - self.offset_mps
    }

    /// The current offset estimate (velocity estimate minus position rate),
    /// m/s; None when the filter is disabled.
    pub fn offset_mps(&self) -> Option<Vector3<f64>> {
        self.cfg.enabled.then_some(self.offset_mps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> VelocityOffsetConfig {
        VelocityOffsetConfig {
            enabled: true,
            ..Default::default()
        }
    }

    /// 100 Hz of p = A sin(w t) (per axis phase-shifted), velocity sent with
    /// `offset` and +-`noise_m` of deterministic position noise.
    fn run(
        f: &mut VelocityOffset,
        seconds: f64,
        offset: Vector3<f64>,
        noise_m: f64,
    ) -> Vector3<f64> {
        let mut last = Vector3::zeros();
        let n = (seconds * 100.0) as usize;
        for k in 0..n {
            let t = k as f64 * 0.01;
            let phase = Vector3::new(0.0, 1.0, 2.0);
            let p = phase.map(|ph| 0.8 * (0.7 * t + ph).sin());
            let v = phase.map(|ph| 0.8 * 0.7 * (0.7 * t + ph).cos());
            // Alternating +-noise: the worst case for finite differences.
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            let p_meas = p + Vector3::repeat(sign * noise_m);
            last = f.correct((t * 1e6) as u64, &p_meas, &(v + offset)) - v;
        }
        last
    }

    #[test]
    fn a_constant_offset_is_found_and_removed() {
        let mut f = VelocityOffset::new(&cfg());
        let offset = Vector3::new(0.15, -0.12, 0.1);
        // After five time constants the corrected velocity is the position's
        // rate within a few mm/s, although each finite difference carries
        // +-2 m/s of position noise.
        let err = run(&mut f, 15.0, offset, 0.01);
        assert!(err.amax() < 0.01, "corrected velocity error {err}");
        assert!(
            (f.offset_mps().unwrap() - offset).amax() < 0.01,
            "{}",
            f.offset_mps().unwrap()
        );
        // Sign: the offset is velocity estimate minus position rate.
        assert!(f.offset_mps().unwrap().x > 0.1 && f.offset_mps().unwrap().y < -0.1);
    }

    #[test]
    fn the_first_second_already_finds_most_of_it() {
        // Averaging before the low-pass: after 1 s (a third of the time
        // constant) the estimate is within 2 cm/s, not 72% short of it.
        let mut f = VelocityOffset::new(&cfg());
        let offset = Vector3::new(0.3, 0.0, -0.2);
        let err = run(&mut f, 1.0, offset, 0.01);
        assert!(err.amax() < 0.02, "{err}");
    }

    #[test]
    fn consistent_data_give_no_offset_and_disabled_changes_nothing() {
        let mut f = VelocityOffset::new(&cfg());
        let err = run(&mut f, 10.0, Vector3::zeros(), 0.0);
        assert!(err.amax() < 1e-3, "{err}");
        let mut off = VelocityOffset::new(&VelocityOffsetConfig::default());
        let v = Vector3::new(0.3, 0.2, 0.1);
        assert_eq!(off.correct(0, &Vector3::zeros(), &v), v);
        assert_eq!(off.correct(10_000, &Vector3::repeat(5.0), &v), v);
        assert_eq!(off.offset_mps(), None);
    }

    #[test]
    fn resets_gaps_and_absurd_offsets_are_not_believed() {
        let mut f = VelocityOffset::new(&cfg());
        let v = Vector3::zeros();
        f.correct(0, &Vector3::zeros(), &v);
        // A 1 m position reset in one step: ignored.
        f.correct(10_000, &Vector3::new(1.0, 0.0, 0.0), &v);
        assert_eq!(f.offset_mps().unwrap(), Vector3::zeros());
        // A 1 s gap: ignored.
        f.correct(1_010_000, &Vector3::new(1.05, 0.0, 0.0), &v);
        assert_eq!(f.offset_mps().unwrap(), Vector3::zeros());
        // A persistent 2 m/s disagreement is clamped at max_mps.
        let mut p = Vector3::new(1.05, 0.0, 0.0);
        for k in 1..2000u64 {
            p.x -= 0.02; // the position moves at -2 m/s, the velocity says 0
            f.correct(1_010_000 + k * 10_000, &p, &v);
        }
        assert!(
            (f.offset_mps().unwrap().x - 0.5).abs() < 1e-12,
            "{}",
            f.offset_mps().unwrap()
        );
    }
}

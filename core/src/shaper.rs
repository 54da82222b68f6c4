//! The reference shaper: whatever the user asks for (a stream of
//! setpoints, a plan's waypoints, a step), the reference the controller
//! tracks moves within velocity, acceleration and jerk limits, so a step
//! in the user's setpoint becomes a smooth move and the feed-forward p_d''
//! is never more than the vehicle can give.
//!
//! Per axis (ENU), a cascade on the shaped state (p, v, a): the velocity
//! wanted is the target's own velocity plus a correction toward the target
//! position that brakes in time (sqrt(2 a d), at most the speed limit); the
//! acceleration wanted follows it, the jerk follows that, and each is
//! clamped to its limit. The cascade's gains are set from the limits so
//! that a step comes to rest without overshoot (tests below).

use nalgebra::Vector3;

use crate::config::ShaperLimitsConfig;
use crate::ref_sample::RefSample;

/// Integration step of the shaper, s (sub-steps of the control period).
const STEP_S: f64 = 0.002;

/// The cascade's gains, 1/s: position error to velocity, velocity error to
/// acceleration, acceleration error to jerk; each loop about three times
/// faster than the one around it, so a step comes to rest without overshoot.
const GAIN_POSITION: f64 = 1.0;
const GAIN_VELOCITY: f64 = 3.0;
const GAIN_ACCEL: f64 = 10.0;

/// How long a target is carried on with its own velocity after it was
/// given, s: five setpoints of a 20 Hz stream.
pub const EXTRAPOLATE_S: f64 = 0.25;

/// Limits of the shaped reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShaperLimits {
    /// Horizontal speed limit per axis, m/s.
    pub max_speed_xy_mps: f64,
    /// Vertical speed limit, m/s.
    pub max_speed_z_mps: f64,
    /// Acceleration limit per axis, m/s^2.
    pub max_accel_mps2: f64,
    /// Jerk limit per axis, m/s^3.
    pub max_jerk_mps3: f64,
}

impl ShaperLimits {
    /// The configured limits for a vehicle of `mass_kg` with saturation
    /// `kappa_n`; unset ones: half of kappa / m per axis, a jerk of twice
    /// that, 2 m/s horizontal, 1 m/s vertical.
    pub fn resolve(cfg: &ShaperLimitsConfig, mass_kg: f64, kappa_n: f64) -> Self {
        let a = cfg.max_accel_mps2.unwrap_or(0.5 * kappa_n / mass_kg);
        Self {
            max_speed_xy_mps: cfg.max_speed_xy_mps.unwrap_or(2.0),
            max_speed_z_mps: cfg.max_speed_z_mps.unwrap_or(1.0),
            max_accel_mps2: a,
            max_jerk_mps3: cfg.max_jerk_mps3.unwrap_or(2.0 * a),
        }
    }
}

/// What the shaper is asked to follow (ENU): a position, with the
/// target's own velocity and acceleration when the user gives them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// Where to go, m.
    pub pos_enu_m: Vector3<f64>,
    /// The target's velocity, m/s (feed-forward; zero for a fixed point).
    pub vel_enu_mps: Vector3<f64>,
    /// The target's acceleration, m/s^2 (feed-forward).
    pub acc_enu_mps2: Vector3<f64>,
}

impl Target {
    /// A point to hold.
    pub fn hold(pos_enu_m: Vector3<f64>) -> Self {
        Self {
            pos_enu_m,
            vel_enu_mps: Vector3::zeros(),
            acc_enu_mps2: Vector3::zeros(),
        }
    }
}

/// The shaper: its state and target on its own clock.
#[derive(Debug, Clone, PartialEq)]
pub struct Shaper {
    limits: ShaperLimits,
    /// Shaped position, velocity, acceleration (ENU).
    p: Vector3<f64>,
    v: Vector3<f64>,
    a: Vector3<f64>,
    /// Time of the shaped state, s.
    t_s: f64,
    target: Target,
    /// Time the target was given, s (its position moves on with its velocity).
    target_t_s: f64,
}

impl Shaper {
    /// A shaper at rest at `start`, holding it, at time `t_s`.
    pub fn new(limits: ShaperLimits, start: &RefSample, t_s: f64) -> Self {
        Self {
            limits,
            p: start.pos_enu_m,
            v: start.vel_enu_mps,
            a: start.acc_enu_mps2,
            t_s,
            target: Target::hold(start.pos_enu_m),
            target_t_s: t_s,
        }
    }

    /// The limits in use.
    pub fn limits(&self) -> &ShaperLimits {
        &self.limits
    }

    /// Follow `target` (given at time `t_s`) from now on.
    pub fn set_target(&mut self, target: Target, t_s: f64) {
        self.target = target;
        self.target_t_s = t_s;
    }

    /// The target now followed.
    pub fn target(&self) -> &Target {
        &self.target
    }

    /// Brake to a stop and hold there: the point the shaped reference
    /// reaches braking as [`Shaper::step`] brakes (at half the acceleration
    /// limit, after the jerk-limited ramp), so it does not come back.
    pub fn hold_here(&mut self) {
        let a = self.limits.max_accel_mps2.max(1e-6);
        let ramp_s = a / self.limits.max_jerk_mps3.max(1e-6);
        let v = self.v;
        let stop = self.p + v.component_mul(&v.abs()) / a + v * ramp_s;
        self.target = Target::hold(stop);
        self.target_t_s = self.t_s;
    }

    /// Advance the shaped state to time `t_s` (no-op for a time not later).
    pub fn advance(&mut self, t_s: f64) {
        while self.t_s + 1e-9 < t_s {
            let dt = (t_s - self.t_s).min(STEP_S);
            self.step(dt);
            self.t_s += dt;
        }
    }

    /// The shaped reference at `t_s` (at or after the last `advance`: the
    /// state carried on at constant acceleration).
    pub fn sample(&self, t_s: f64) -> RefSample {
        let dt = (t_s - self.t_s).max(0.0);
        RefSample {
            pos_enu_m: self.p + self.v * dt + self.a * (0.5 * dt * dt),
            vel_enu_mps: self.v + self.a * dt,
            acc_enu_mps2: self.a,
        }
    }

    fn step(&mut self, dt: f64) {
        let l = self.limits;
        // A moving target is carried on with its velocity between two
        // setpoints, not beyond EXTRAPOLATE_S: a stream that stops leaves a
        // target that stops, a little ahead of the last one.
        let tt = self.t_s - self.target_t_s;
        let fresh = tt < EXTRAPOLATE_S;
        let target_p = self.target.pos_enu_m + self.target.vel_enu_mps * tt.min(EXTRAPOLATE_S);
        for i in 0..3 {
            let vmax = if i == 2 {
                l.max_speed_z_mps
            } else {
                l.max_speed_xy_mps
            };
            let (amax, jmax) = (l.max_accel_mps2, l.max_jerk_mps3);
            let (k_p, k_v, k_a) = (GAIN_POSITION, GAIN_VELOCITY, GAIN_ACCEL);
            let e = target_p[i] - self.p[i];
            // Braking distance at a (reduced) deceleration, and the linear
            // zone near the target where sqrt would be too steep.
            let brake = (2.0 * 0.5 * amax * e.abs()).sqrt();
            let v_corr = e.signum() * brake.min(k_p * e.abs()).min(vmax);
            let v_ff = if fresh {
                self.target.vel_enu_mps[i].clamp(-vmax, vmax)
            } else {
                0.0
            };
            let v_des = (v_ff + v_corr).clamp(-vmax, vmax);
            let a_ff = if fresh {
                self.target.acc_enu_mps2[i]
            } else {
                0.0
            };
            let a_des = (a_ff + k_v * (v_des - self.v[i])).clamp(-amax, amax);
            let j = (k_a * (a_des - self.a[i])).clamp(-jmax, jmax);
            self.a[i] = (self.a[i] + j * dt).clamp(-amax, amax);
            self.v[i] = (self.v[i] + self.a[i] * dt).clamp(-vmax, vmax);
            self.p[i] += self.v[i] * dt;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> ShaperLimits {
        ShaperLimits {
            max_speed_xy_mps: 2.0,
            max_speed_z_mps: 1.0,
            max_accel_mps2: 2.0,
            max_jerk_mps3: 4.0,
        }
    }

    fn at_rest(p: [f64; 3]) -> RefSample {
        RefSample {
            pos_enu_m: Vector3::from(p),
            vel_enu_mps: Vector3::zeros(),
            acc_enu_mps2: Vector3::zeros(),
        }
    }

    /// Runs `s` to `t_end` in control steps of 10 ms; the samples.
    fn run(s: &mut Shaper, t0: f64, t_end: f64) -> Vec<RefSample> {
        let mut out = Vec::new();
        let mut t = t0;
        while t < t_end {
            t += 0.01;
            s.advance(t);
            out.push(s.sample(t));
        }
        out
    }

    #[test]
    fn a_step_is_a_smooth_move_within_the_limits_and_stops_on_the_target() {
        let mut s = Shaper::new(limits(), &at_rest([0.0; 3]), 0.0);
        s.set_target(Target::hold(Vector3::new(10.0, -4.0, 3.0)), 0.0);
        let xs = run(&mut s, 0.0, 20.0);
        let mut prev_a = Vector3::zeros();
        for r in &xs {
            assert!(r.vel_enu_mps.x.abs() <= 2.0 + 1e-9 && r.vel_enu_mps.z.abs() <= 1.0 + 1e-9);
            assert!(r.acc_enu_mps2.abs().max() <= 2.0 + 1e-9);
            let j = (r.acc_enu_mps2 - prev_a) / 0.01;
            assert!(j.abs().max() <= 4.0 + 1e-6, "jerk {j:?}");
            prev_a = r.acc_enu_mps2;
        }
        // The speed limit is reached on the long axis, not exceeded.
        let vmax = xs.iter().map(|r| r.vel_enu_mps.x).fold(0.0, f64::max);
        assert!(vmax > 1.99, "{vmax}");
        // No overshoot past the target, and at rest on it.
        let over = xs
            .iter()
            .map(|r| r.pos_enu_m.x - 10.0)
            .fold(f64::MIN, f64::max);
        assert!(over < 0.02, "overshoot {over} m");
        let last = xs.last().unwrap();
        assert!((last.pos_enu_m - Vector3::new(10.0, -4.0, 3.0)).norm() < 0.01);
        assert!(last.vel_enu_mps.norm() < 0.01);
        // A step takes about the time the limits allow: 10 m at 2 m/s
        // with 1 s ramps is ~6 s; done within 10 s.
        let t_done = xs
            .iter()
            .position(|r| (r.pos_enu_m.x - 10.0).abs() < 0.05)
            .unwrap() as f64
            * 0.01;
        assert!((5.0..10.0).contains(&t_done), "{t_done} s");
    }

    #[test]
    fn a_moving_target_is_followed_with_its_velocity_and_no_lag() {
        // A setpoint moving at 1 m/s along x, with its velocity given.
        let mut s = Shaper::new(limits(), &at_rest([0.0; 3]), 0.0);
        let tgt = |t: f64| Target {
            pos_enu_m: Vector3::new(t, 0.0, 0.0),
            vel_enu_mps: Vector3::new(1.0, 0.0, 0.0),
            acc_enu_mps2: Vector3::zeros(),
        };
        let mut t = 0.0;
        let mut worst_late: f64 = 0.0;
        while t < 20.0 {
            t += 0.02;
            s.set_target(tgt(t), t);
            s.advance(t);
            if t > 8.0 {
                worst_late = worst_late.max((s.sample(t).pos_enu_m.x - t).abs());
            }
        }
        assert!(worst_late < 0.01, "{worst_late} m behind");
        assert!((s.sample(t).vel_enu_mps.x - 1.0).abs() < 1e-3);
    }

    #[test]
    fn a_moving_target_that_is_not_renewed_stops_just_ahead_of_where_it_was() {
        // A stream at 1 m/s that stops at t = 10 s (the last target at 10 m).
        let mut s = Shaper::new(limits(), &at_rest([0.0; 3]), 0.0);
        let mut t = 0.0;
        while t < 10.0 {
            t += 0.05;
            s.set_target(
                Target {
                    pos_enu_m: Vector3::new(t, 0.0, 0.0),
                    vel_enu_mps: Vector3::new(1.0, 0.0, 0.0),
                    acc_enu_mps2: Vector3::zeros(),
                },
                t,
            );
            s.advance(t);
        }
        s.advance(30.0);
        let end = s.sample(30.0);
        // Carried on for 0.25 s (0.25 m), then a stop: not 20 m on.
        assert!(
            (end.pos_enu_m.x - 10.25).abs() < 0.05,
            "{}",
            end.pos_enu_m.x
        );
        assert!(end.vel_enu_mps.norm() < 1e-3);
    }

    #[test]
    fn hold_here_brakes_to_a_stop_near_where_it_was() {
        let mut s = Shaper::new(limits(), &at_rest([0.0; 3]), 0.0);
        s.set_target(Target::hold(Vector3::new(100.0, 0.0, 0.0)), 0.0);
        run(&mut s, 0.0, 10.0);
        let at = s.sample(10.0);
        assert!(at.vel_enu_mps.x > 1.9);
        s.hold_here();
        let xs = run(&mut s, 10.0, 25.0);
        let end = xs.last().unwrap();
        // Braking at half the limit after the ramp: v^2 / a + v a / j =
        // 3 m at 2 m/s; at rest there.
        let d = end.pos_enu_m.x - at.pos_enu_m.x;
        assert!((2.5..3.5).contains(&d), "{d} m");
        assert!(end.vel_enu_mps.norm() < 0.01);
        let over = xs.iter().map(|r| r.pos_enu_m.x).fold(f64::MIN, f64::max) - end.pos_enu_m.x;
        assert!(over < 0.02, "no way back: {over}");
    }
}

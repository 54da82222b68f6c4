//! Desired trajectories p_d(t) with their first two derivatives, in the
//! paper's z-up inertial frame (ENU, metres, seconds). Pure functions of time.

use std::f64::consts::PI;

use nalgebra::Vector3;

use crate::config::{Anchor, ControllerConfig, ReferenceConfig, RelearnOn};
use crate::shaper::{Shaper, ShaperLimits, Target};

pub use crate::ref_sample::RefSample;

#[derive(Debug, Clone, PartialEq)]
enum Shape {
    Figure8 {
        c: Vector3<f64>,
        a: [f64; 2],
        w: f64,
    },
    Hover {
        p: Vector3<f64>,
    },
    Circle {
        c: Vector3<f64>,
        r: f64,
        w: f64,
    },
    Waypoints {
        /// (start time, duration, from, to) per segment, then a final hold.
        segments: Vec<(f64, f64, Vector3<f64>, Vector3<f64>)>,
        end: Vector3<f64>,
    },
}

/// A trajectory built from the configuration, optionally translated so that
/// p_d(0) is the start position. With `kind: external` it is the learning
/// manoeuvre until [`Reference::hand_over`], then the user's targets
/// through the shaper.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    shape: Shape,
    anchor: Anchor,
    offset_enu_m: Vector3<f64>,
    user: Option<UserReference>,
}

/// The user's side of an external reference.
#[derive(Debug, Clone, PartialEq)]
struct UserReference {
    limits: ShaperLimits,
    /// Set at the hand-over: from then on the reference is the shaper's.
    shaper: Option<Shaper>,
    /// A target given before the hand-over, and when.
    pending: Option<(Target, f64)>,
    relearn_on: RelearnOn,
}

/// The learning manoeuvre of an external reference when none is configured:
/// the paper's figure-8 (52) around the take-over point.
pub fn default_learning_manoeuvre() -> ReferenceConfig {
    ReferenceConfig::Figure8 {
        center_enu_m: [0.0, 0.0, 0.0],
        amplitude_m: [1.0, 1.0],
        period_s: 120.0,
        anchor: Anchor::Start,
    }
}

/// Minimum-jerk profile s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and its
/// derivatives with respect to tau.
fn min_jerk(tau: f64) -> (f64, f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let t2 = t * t;
    let t3 = t2 * t;
    (
        10.0 * t3 - 15.0 * t3 * t + 6.0 * t3 * t2,
        30.0 * t2 - 60.0 * t3 + 30.0 * t2 * t2,
        60.0 * t - 180.0 * t2 + 120.0 * t3,
    )
}

impl Reference {
    /// The controller's reference: `cfg.reference`, or for `kind: external`
    /// the learning manoeuvre and then the user's targets, shaped within the
    /// limits for the configured mass.
    pub fn for_controller(cfg: &ControllerConfig) -> Self {
        match &cfg.reference {
            ReferenceConfig::External {
                limits,
                learning,
                relearn_on,
                ..
            }
            | ReferenceConfig::Plan {
                limits,
                learning,
                relearn_on,
                ..
            } => {
                let manoeuvre = learning
                    .as_deref()
                    .cloned()
                    .unwrap_or_else(default_learning_manoeuvre);
                let mut r = Reference::new(&manoeuvre);
                r.user = Some(UserReference {
                    limits: ShaperLimits::resolve(limits, cfg.vehicle.mass_kg, cfg.cost.kappa_n),
                    shaper: None,
                    pending: None,
                    relearn_on: *relearn_on,
                });
                r
            }
            other => Reference::new(other),
        }
    }

    /// Whether the user's targets are flown now (after the hand-over).
    pub fn is_user(&self) -> bool {
        self.user.as_ref().is_some_and(|u| u.shaper.is_some())
    }

    /// Whether this reference takes the user's targets (`kind: external`).
    pub fn takes_targets(&self) -> bool {
        self.user.is_some()
    }

    /// The shaper's limits (`kind: external`).
    pub fn limits(&self) -> Option<&ShaperLimits> {
        self.user.as_ref().map(|u| &u.limits)
    }

    /// The user's target now followed (after the hand-over).
    pub fn target(&self) -> Option<&Target> {
        self.user.as_ref()?.shaper.as_ref().map(|s| s.target())
    }

    /// From the learning manoeuvre to the user's targets at time `t_s`:
    /// the shaper starts where the manoeuvre is, moving as it moves, and
    /// brakes to a stop there unless a target was already given. Once.
    pub fn hand_over(&mut self, t_s: f64) {
        // Called at every update of the learned policy: nothing to compute
        // unless a hand-over is due.
        if self.user.as_ref().is_none_or(|u| u.shaper.is_some()) {
            return;
        }
        let here = self.manoeuvre_sample(t_s);
        let Some(u) = self.user.as_mut() else {
            return;
        };
        let mut sh = Shaper::new(u.limits, &here, t_s);
        match u.pending.take() {
            Some((target, at)) => sh.set_target(target, at),
            None => sh.hold_here(),
        }
        u.shaper = Some(sh);
    }

    /// A re-learning starts at `t_s`: with `relearn_on: manoeuvre`, the
    /// learning manoeuvre again, placed where the reference is now, the
    /// user's target kept for the next hand-over. Where it flies, if the
    /// user's reference was flying (`None`: it was not).
    pub fn relearn(&mut self, t_s: f64) -> Option<RelearnOn> {
        let here = self.sample(t_s).pos_enu_m;
        let u = self.user.as_mut().filter(|u| u.shaper.is_some())?;
        if u.relearn_on == RelearnOn::UserReference {
            return Some(RelearnOn::UserReference);
        }
        let sh = u.shaper.take()?;
        u.pending = Some((*sh.target(), t_s));
        self.offset_enu_m = Vector3::zeros();
        let p = self.manoeuvre_sample(t_s).pos_enu_m;
        self.offset_enu_m = here - p;
        Some(RelearnOn::Manoeuvre)
    }

    /// A user's target given at `t_s` (kept for the hand-over if it has
    /// not happened yet).
    pub fn set_target(&mut self, target: Target, t_s: f64) {
        if let Some(u) = self.user.as_mut() {
            match u.shaper.as_mut() {
                Some(sh) => sh.set_target(target, t_s),
                None => u.pending = Some((target, t_s)),
            }
        }
    }

    /// Brake to a stop and hold there (the user's stream stopped).
    pub fn hold(&mut self) {
        if let Some(sh) = self.user.as_mut().and_then(|u| u.shaper.as_mut()) {
            sh.hold_here();
        }
    }

    /// Advance the shaper to `t_s` (call before sampling at `t_s`).
    pub fn advance(&mut self, t_s: f64) {
        if let Some(sh) = self.user.as_mut().and_then(|u| u.shaper.as_mut()) {
            sh.advance(t_s);
        }
    }

    /// Build from the configuration (validated).
    pub fn new(cfg: &ReferenceConfig) -> Self {
        let v = |a: &[f64; 3]| Vector3::new(a[0], a[1], a[2]);
        let (shape, anchor) = match cfg {
            ReferenceConfig::Figure8 {
                center_enu_m,
                amplitude_m,
                period_s,
                anchor,
            } => (
                Shape::Figure8 {
                    c: v(center_enu_m),
                    a: *amplitude_m,
                    w: 2.0 * PI / period_s,
                },
                *anchor,
            ),
            ReferenceConfig::Hover {
                position_enu_m,
                anchor,
            } => (
                Shape::Hover {
                    p: v(position_enu_m),
                },
                *anchor,
            ),
            ReferenceConfig::Circle {
                center_enu_m,
                radius_m,
                period_s,
                anchor,
            } => (
                Shape::Circle {
                    c: v(center_enu_m),
                    r: *radius_m,
                    w: 2.0 * PI / period_s,
                },
                *anchor,
            ),
            ReferenceConfig::External { .. } | ReferenceConfig::Plan { .. } => {
                return Reference::new(&default_learning_manoeuvre());
            }
            ReferenceConfig::Waypoints {
                points_enu_m,
                max_speed_mps,
                max_accel_mps2,
                dwell_s,
                anchor,
            } => {
                let mut segments = Vec::new();
                let mut t = 0.0;
                for w in points_enu_m.windows(2) {
                    let (a, b) = (v(&w[0]), v(&w[1]));
                    let d = (b - a).norm();
                    if d <= 0.0 {
                        t += dwell_s;
                        continue;
                    }
                    // Peak speed of the quintic is 1.875 d / T, peak
                    // acceleration 5.7735 d / T^2.
                    let dur = (1.875 * d / max_speed_mps)
                        .max((5.773_502_691_896_258 * d / max_accel_mps2).sqrt());
                    segments.push((t, dur, a, b));
                    t += dur + dwell_s;
                }
                (
                    Shape::Waypoints {
                        segments,
                        end: v(points_enu_m.last().expect("validated: non-empty")),
                    },
                    *anchor,
                )
            }
        };
        Reference {
            shape,
            anchor,
            offset_enu_m: Vector3::zeros(),
            user: None,
        }
    }

    /// For `anchor: start`, translate the trajectory so that p_d(0) equals
    /// `start_enu_m`. No effect for `anchor: absolute`.
    pub fn anchor_at(&mut self, start_enu_m: &Vector3<f64>) {
        if self.anchor == Anchor::Start {
            self.offset_enu_m = Vector3::zeros();
            let p0 = self.manoeuvre_sample(0.0).pos_enu_m;
            self.offset_enu_m = start_enu_m - p0;
        }
    }

    /// Translate the trajectory so that p_d(`t_s`) is `here_enu_m`, whatever
    /// the anchor: a flight that resumes (a restarted daemon, control given
    /// back after a gap) starts where the vehicle is.
    pub fn anchor_at_time(&mut self, here_enu_m: &Vector3<f64>, t_s: f64) {
        self.offset_enu_m = Vector3::zeros();
        let p = self.manoeuvre_sample(t_s).pos_enu_m;
        self.offset_enu_m = here_enu_m - p;
        // The user's reference starts again at rest where the vehicle is.
        if let Some(sh) = self.user.as_mut().and_then(|u| u.shaper.as_mut()) {
            let limits = *sh.limits();
            let here = RefSample {
                pos_enu_m: *here_enu_m,
                vel_enu_mps: Vector3::zeros(),
                acc_enu_mps2: Vector3::zeros(),
            };
            *sh = Shaper::new(limits, &here, t_s);
        }
    }

    /// p_d, p_d', p_d'' at time `t_s` seconds since the reference started:
    /// the shaped user's reference after the hand-over (advanced to `t_s`
    /// with [`Reference::advance`]), else the configured shape.
    pub fn sample(&self, t_s: f64) -> RefSample {
        match self.user.as_ref().and_then(|u| u.shaper.as_ref()) {
            Some(sh) => sh.sample(t_s),
            None => self.manoeuvre_sample(t_s),
        }
    }

    fn manoeuvre_sample(&self, t_s: f64) -> RefSample {
        let z = Vector3::zeros();
        let (p, v, a) = match &self.shape {
            Shape::Figure8 { c, a: amp, w } => {
                let (ax, ay) = (amp[0], amp[1]);
                let (s1, c1) = (w * t_s).sin_cos();
                let (s2, c2) = (2.0 * w * t_s).sin_cos();
                (
                    c + Vector3::new(ax * c1, ay * s2, 0.0),
                    Vector3::new(-ax * w * s1, 2.0 * ay * w * c2, 0.0),
                    Vector3::new(-ax * w * w * c1, -4.0 * ay * w * w * s2, 0.0),
                )
            }
            Shape::Hover { p } => (*p, z, z),
            Shape::Circle { c, r, w } => {
                let (s, co) = (w * t_s).sin_cos();
                (
                    c + Vector3::new(r * co, r * s, 0.0),
                    Vector3::new(-r * w * s, r * w * co, 0.0),
                    Vector3::new(-r * w * w * co, -r * w * w * s, 0.0),
                )
            }
            Shape::Waypoints { segments, end } => {
                let mut out = (*end, z, z);
                for (t0, dur, from, to) in segments.iter() {
                    if t_s < *t0 {
                        // Dwelling before this segment, at its start point.
                        out = (*from, z, z);
                        break;
                    }
                    if t_s < t0 + dur {
                        let (s, ds, dds) = min_jerk((t_s - t0) / dur);
                        let d = to - from;
                        out = (from + d * s, d * (ds / dur), d * (dds / (dur * dur)));
                        break;
                    }
                }
                out
            }
        };
        RefSample {
            pos_enu_m: p + self.offset_enu_m,
            vel_enu_mps: v,
            acc_enu_mps2: a,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numeric_derivatives_match(r: &Reference, t: f64) {
        let h = 1e-5;
        let s = r.sample(t);
        let v_num = (r.sample(t + h).pos_enu_m - r.sample(t - h).pos_enu_m) / (2.0 * h);
        let a_num = (r.sample(t + h).vel_enu_mps - r.sample(t - h).vel_enu_mps) / (2.0 * h);
        assert!((v_num - s.vel_enu_mps).norm() < 1e-6, "v at {t}");
        assert!((a_num - s.acc_enu_mps2).norm() < 1e-6, "a at {t}");
    }

    #[test]
    fn paper_figure8_matches_equation_52() {
        let r = Reference::new(&ReferenceConfig::Figure8 {
            center_enu_m: [0.0, 0.0, 0.5],
            amplitude_m: [1.0, 1.0],
            period_s: 120.0,
            anchor: Anchor::Absolute,
        });
        for &t in &[0.0, 7.3, 30.0, 61.0] {
            let s = r.sample(t);
            let hand = Vector3::new((PI / 60.0 * t).cos(), (PI / 30.0 * t).sin(), 0.5);
            assert!((s.pos_enu_m - hand).norm() < 1e-12);
            numeric_derivatives_match(&r, t);
        }
        // Peak acceleration: 4 a_y (pi/60)^2 = 0.01097 m/s^2 on y: so small that
        // any controller with feed-forward tracks the figure-8 within
        // millimetres; costs differ in transients (initial error, gusts, mass).
        let amax = (0..1200)
            .map(|k| r.sample(k as f64 * 0.1).acc_enu_mps2.norm())
            .fold(0.0, f64::max);
        assert!(amax < 0.0115 && amax > 0.0105, "{amax}");
    }

    #[test]
    fn anchor_start_translates_to_start_point() {
        let mut r = Reference::new(&ReferenceConfig::default());
        r.anchor_at(&Vector3::new(5.0, -2.0, 3.0));
        assert!((r.sample(0.0).pos_enu_m - Vector3::new(5.0, -2.0, 3.0)).norm() < 1e-12);
        // Shape unchanged: after half an x-period, x moved by -2 amplitude.
        assert!((r.sample(60.0).pos_enu_m.x - 3.0).abs() < 1e-9);
    }

    #[test]
    fn circle_has_centripetal_acceleration() {
        let r = Reference::new(&ReferenceConfig::Circle {
            center_enu_m: [0.0, 0.0, 2.0],
            radius_m: 2.0,
            period_s: 10.0,
            anchor: Anchor::Absolute,
        });
        let s = r.sample(1.3);
        let w = 2.0 * PI / 10.0;
        assert!((s.acc_enu_mps2.norm() - 2.0 * w * w).abs() < 1e-12);
        let radial = s.pos_enu_m - Vector3::new(0.0, 0.0, 2.0);
        assert!(radial.dot(&s.acc_enu_mps2) < 0.0);
        numeric_derivatives_match(&r, 1.3);
    }

    #[test]
    fn waypoints_respect_limits_and_rest_at_points() {
        let r = Reference::new(&ReferenceConfig::Waypoints {
            points_enu_m: vec![[0.0, 0.0, 1.0], [4.0, 0.0, 1.0], [4.0, 3.0, 2.0]],
            max_speed_mps: 1.0,
            max_accel_mps2: 0.5,
            dwell_s: 2.0,
            anchor: Anchor::Absolute,
        });
        let mut vmax: f64 = 0.0;
        let mut amax: f64 = 0.0;
        for k in 0..4000 {
            let s = r.sample(k as f64 * 0.01);
            vmax = vmax.max(s.vel_enu_mps.norm());
            amax = amax.max(s.acc_enu_mps2.norm());
        }
        assert!(vmax <= 1.0 + 1e-9 && vmax > 0.9, "{vmax}");
        assert!(amax <= 0.5 + 1e-9, "{amax}");
        let end = r.sample(1000.0);
        assert!((end.pos_enu_m - Vector3::new(4.0, 3.0, 2.0)).norm() < 1e-12);
        assert_eq!(end.vel_enu_mps, Vector3::zeros());
        numeric_derivatives_match(&r, 2.1);
    }
}

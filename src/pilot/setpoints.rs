//! The user's setpoints room (`controller.reference.kind: external`):
//! who may send them, the geofence every target is clamped to, the stream
//! that stops (hold where the reference can stop), and the words for each.
//! The learner's reference shapes what is left (core/src/shaper.rs).

use std::time::Duration;

use mavlink::dialects::common::MavSeverity;
use nalgebra::Vector3;
use serde::Serialize;

use crate::config::plan::{self, PlacedPlan, Placement, Plan};
use crate::config::{Config, GeofenceConfig, ReferenceConfig, SetpointLink};
use crate::frames;
use crate::link::setpoint_in::{self, Refused, UserSetpoint};
use crate::record::EventKind;
use crate::shaper::Target;

use super::control::Control;
use super::out::Out;

/// Fence announcements repeat at most this often.
const FENCE_WORDS_PERIOD: Duration = Duration::from_secs(5);

/// What became of the setpoints addressed to the daemon.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SetpointCounts {
    /// Flown (after the fence).
    pub accepted: u64,
    /// From a sender that is not a configured source: dropped.
    pub foreign: u64,
    /// In a frame the daemon cannot fly, empty, or global before the
    /// vehicle said where its origin is: dropped.
    pub refused: u64,
    /// Clamped to the geofence.
    pub clamped: u64,
    /// Times the stream stopped and the reference held.
    pub timeouts: u64,
}

/// See the module docs.
pub(crate) struct Setpoints {
    timeout: Option<Duration>,
    fence: GeofenceConfig,
    /// The take-over point, NED: the fence's centre.
    centre_ned_m: Option<Vector3<f64>>,
    last_rx: Option<Duration>,
    holding: bool,
    following_said: bool,
    fence_said: Option<Duration>,
    /// The last refusal announced (each new reason is announced once).
    refusal_said: Option<Refused>,
    pub(crate) counts: SetpointCounts,
    /// `kind: plan`: the plan and where in it the vehicle is.
    plan: Option<PlanRunner>,
}

/// A plan being flown: the waypoint now targeted and when it was reached.
struct PlanRunner {
    plan: Plan,
    /// Placed in the local frame when the user's reference starts.
    placed: Option<PlacedPlan>,
    next: usize,
    targeted: bool,
    reached_us: Option<u64>,
    done: bool,
}

impl Setpoints {
    pub(crate) fn new(cfg: &Config) -> Self {
        let timeout = match &cfg.controller.reference {
            ReferenceConfig::External { timeout_s, .. } => {
                Some(Duration::from_secs_f64(*timeout_s))
            }
            _ => None,
        };
        let runner = match &cfg.controller.reference {
            // Validated with the configuration; read again here.
            ReferenceConfig::Plan { file, .. } => match plan::load(file) {
                Ok(plan) => Some(PlanRunner {
                    plan,
                    placed: None,
                    next: 0,
                    targeted: false,
                    reached_us: None,
                    done: false,
                }),
                Err(e) => {
                    tracing::error!(error = %e, "controller.reference.file");
                    None
                }
            },
            _ => None,
        };
        Self {
            timeout,
            fence: cfg.mission.geofence,
            centre_ned_m: None,
            last_rx: None,
            holding: false,
            following_said: false,
            fence_said: None,
            refusal_said: None,
            counts: SetpointCounts::default(),
            plan: runner,
        }
    }

    /// A setpoint addressed to us (`setpoint_in::parse`), from system
    /// `from` on `link`.
    pub(crate) fn on_message(
        &mut self,
        now: Duration,
        (link, from): (SetpointLink, u8),
        parsed: Result<UserSetpoint, Refused>,
        cfg: &Config,
        control: &mut Control,
        out: &mut Out,
    ) {
        if self.timeout.is_none()
            || !cfg
                .mission
                .setpoint_sources
                .iter()
                .any(|s| s.admits(link, from))
        {
            self.counts.foreign += 1;
            return;
        }
        let sp = match parsed {
            Ok(sp) => sp,
            Err(why) => {
                self.counts.refused += 1;
                if self.refusal_said != Some(why) {
                    self.refusal_said = Some(why);
                    let text = match why {
                        Refused::Frame(f) => format!(
                            "IRL: setpoint in {} refused: LOCAL_NED, GLOBAL or GLOBAL_RELATIVE_ALT",
                            format!("{f:?}").trim_start_matches("MAV_FRAME_")
                        ),
                        Refused::Empty => "IRL: setpoint with nothing to fly refused".into(),
                        Refused::NoOrigin => {
                            "IRL: global setpoint refused: no GPS_GLOBAL_ORIGIN from the vehicle yet"
                                .into()
                        }
                        Refused::NoHome => {
                            "IRL: setpoint above home refused: no HOME_POSITION from the vehicle yet"
                                .into()
                        }
                    };
                    out.announce(
                        control.st.vehicle_time_s(),
                        MavSeverity::MAV_SEVERITY_WARNING,
                        text,
                    );
                }
                return;
            }
        };
        let Some(state) = control.st.last_state else {
            return;
        };
        self.last_rx = Some(now);
        if std::mem::take(&mut self.holding) {
            out.record(
                control.st.vehicle_time_s(),
                EventKind::Reference,
                format!("setpoints again from system {from}"),
            );
        }
        let (target, clamped) = self.target_of(&sp, control, state.time_us);
        if clamped {
            self.counts.clamped += 1;
            if self
                .fence_said
                .is_none_or(|t| now.saturating_sub(t) >= FENCE_WORDS_PERIOD)
            {
                self.fence_said = Some(now);
                out.announce(
                    control.st.vehicle_time_s(),
                    MavSeverity::MAV_SEVERITY_WARNING,
                    format!(
                        "IRL: target outside the geofence (cylinder {} m, {}-{} m up), clamped",
                        self.fence.radius_m, self.fence.min_altitude_m, self.fence.max_altitude_m
                    ),
                );
            }
        }
        self.counts.accepted += 1;
        control.learner.set_reference_target(target, state.time_us);
        if let Some(yaw_ned) = sp.yaw_ned_rad {
            // NED yaw (0 north, clockwise) as (13)'s psi (0 east, counter-clockwise).
            control
                .learner
                .set_yaw_target(std::f64::consts::FRAC_PI_2 - yaw_ned);
        } else if let Some(rate_ned) = sp.yaw_rate_radps {
            control.learner.set_yaw_rate_target(-rate_ned);
        }
    }

    /// The target of `sp` in ENU, and whether the fence clamped it. Values
    /// left out come from the target followed now (or the reference).
    fn target_of(&mut self, sp: &UserSetpoint, control: &Control, time_us: u64) -> (Target, bool) {
        let r = control.learner.reference();
        let now_ref = control.learner.reference_at(time_us);
        let current_ned =
            frames::ned_from_enu(&r.target().map(|t| t.pos_enu_m).unwrap_or(now_ref.pos_enu_m));
        let here_ned = frames::ned_from_enu(&now_ref.pos_enu_m);
        // A velocity without a position moves on from where the reference is.
        let base = if sp.pos_ned_m.iter().all(Option::is_none) {
            here_ned
        } else {
            current_ned
        };
        let mut pos = setpoint_in::filled(&sp.pos_ned_m, &base);
        let mut vel = setpoint_in::filled(&sp.vel_ned_mps, &Vector3::zeros());
        let mut acc = setpoint_in::filled(&sp.acc_ned_mps2, &Vector3::zeros());
        let clamped = self.clamp(&mut pos);
        if clamped {
            // At the fence the target stops: no feed-forward through it.
            vel = Vector3::zeros();
            acc = Vector3::zeros();
        }
        (
            Target {
                pos_enu_m: frames::enu_from_ned(&pos),
                vel_enu_mps: frames::enu_from_ned(&vel),
                acc_enu_mps2: frames::enu_from_ned(&acc),
            },
            clamped,
        )
    }

    /// Clamps a NED position to the fence; true if it moved.
    fn clamp(&self, pos: &mut Vector3<f64>) -> bool {
        let Some(c) = self.centre_ned_m else {
            return false;
        };
        let mut moved = false;
        let d = Vector3::new(pos.x - c.x, pos.y - c.y, 0.0);
        let r = d.norm();
        if r > self.fence.radius_m {
            let k = self.fence.radius_m / r;
            pos.x = c.x + d.x * k;
            pos.y = c.y + d.y * k;
            moved = true;
        }
        if let Some(poly) = self
            .plan
            .as_ref()
            .and_then(|p| p.placed.as_ref())
            .map(|p| &p.fence_ne_m)
        {
            if poly.len() >= 3 && !inside(poly, [pos.x, pos.y]) {
                let [n, e] = nearest_on_boundary(poly, [pos.x, pos.y]);
                pos.x = n;
                pos.y = e;
                moved = true;
            }
        }
        let up = -pos.z;
        let up_c = up.clamp(self.fence.min_altitude_m, self.fence.max_altitude_m);
        if up_c != up {
            pos.z = -up_c;
            moved = true;
        }
        moved
    }

    /// After every input: the fence's centre at the take-over, the words
    /// when the user's reference starts, the stream's timeout, the plan's
    /// next waypoint. `Some(param1)`: the plan ended with a land item,
    /// hand back (param1 of MAV_CMD_USER_2: 2 = land).
    pub(crate) fn poll(
        &mut self,
        now: Duration,
        control: &mut Control,
        out: &mut Out,
    ) -> Option<f32> {
        if !control.flying() {
            return None;
        }
        if self.centre_ned_m.is_none() {
            self.centre_ned_m = control.st.last_state.map(|s| s.pos_ned_m);
        }
        if self.plan.is_some() {
            return self.fly_plan(control, out);
        }
        let timeout = self.timeout?;
        let user = control.learner.reference().is_user();
        if user && !self.following_said {
            self.following_said = true;
            let text = match self.last_rx {
                Some(_) => "IRL: learned, following setpoints",
                None => "IRL: learned, holding for setpoints",
            };
            out.announce(
                control.st.vehicle_time_s(),
                MavSeverity::MAV_SEVERITY_NOTICE,
                text.into(),
            );
        }
        let stale = self
            .last_rx
            .is_some_and(|t| now.saturating_sub(t) > timeout);
        if user && stale && !self.holding {
            self.holding = true;
            self.counts.timeouts += 1;
            control.learner.hold_reference();
            out.announce(
                control.st.vehicle_time_s(),
                MavSeverity::MAV_SEVERITY_WARNING,
                format!(
                    "IRL: no setpoint for {:.1} s, holding",
                    timeout.as_secs_f64()
                ),
            );
        }
        None
    }

    /// The plan: each waypoint a target (through the fence), the next once
    /// the vehicle is within the item's acceptance radius and has held
    /// there for its hold time.
    fn fly_plan(&mut self, control: &mut Control, out: &mut Out) -> Option<f32> {
        if !control.learner.reference().is_user() {
            return None;
        }
        let state = control.st.last_state?;
        let t_s = control.st.vehicle_time_s();
        let run = self.plan.as_mut()?;
        if run.done {
            return None;
        }
        if run.placed.is_none() {
            let geo = control.st.geo;
            let placed = run.plan.placed(geo.origin, geo.home_amsl_m);
            let text = match placed.placement {
                Placement::VehicleOrigin => format!(
                    "IRL: plan placed by the vehicle's origin, first waypoint {:.1} m away",
                    placed.waypoints.first().map_or(0.0, |w| {
                        (Vector3::from(w.pos_ned_m) - state.pos_ned_m).norm()
                    })
                ),
                Placement::PlannedHome => {
                    "IRL: no origin from the vehicle: plan placed with its home at the local origin"
                        .into()
                }
            };
            out.announce(t_s, MavSeverity::MAV_SEVERITY_NOTICE, text);
            run.placed = Some(placed);
        }
        let Some(wp) = run
            .placed
            .as_ref()
            .and_then(|p| p.waypoints.get(run.next))
            .copied()
        else {
            run.done = true;
            let (text, land) = if run.plan.land_at_end {
                ("IRL: plan complete, landing", Some(2.0))
            } else {
                ("IRL: plan complete, holding the last waypoint", None)
            };
            out.announce(t_s, MavSeverity::MAV_SEVERITY_NOTICE, text.into());
            return land;
        };
        let mut goal = Vector3::from(wp.pos_ned_m);
        if !run.targeted {
            run.targeted = true;
            run.reached_us = None;
            out.record(
                t_s,
                EventKind::Reference,
                format!(
                    "plan waypoint {} (item {}): N {:.2} E {:.2} up {:.2} m",
                    run.next + 1,
                    wp.index,
                    goal.x,
                    goal.y,
                    -goal.z
                ),
            );
            let clamped = self.clamp(&mut goal);
            if clamped {
                self.counts.clamped += 1;
                out.announce(
                    t_s,
                    MavSeverity::MAV_SEVERITY_WARNING,
                    format!("IRL: plan item {} outside the geofence, clamped", wp.index),
                );
            }
            control
                .learner
                .set_reference_target(Target::hold(frames::enu_from_ned(&goal)), state.time_us);
            return None;
        }
        let run = self.plan.as_mut()?;
        let target_ned = frames::ned_from_enu(&control.learner.reference().target()?.pos_enu_m);
        let d = (state.pos_ned_m - target_ned).norm();
        // Reached once within the acceptance radius; the hold time runs from
        // then, as PX4 and ArduPilot count a mission item's loiter time.
        if d <= wp.acceptance_m && run.reached_us.is_none() {
            run.reached_us = Some(state.time_us);
            out.announce(
                t_s,
                MavSeverity::MAV_SEVERITY_INFO,
                format!("IRL: plan waypoint {} reached ({d:.2} m)", run.next + 1),
            );
        }
        if let Some(since) = run.reached_us {
            if state.time_us.saturating_sub(since) as f64 * 1e-6 >= wp.hold_s {
                run.next += 1;
                run.targeted = false;
            }
        }
        None
    }
}

/// Whether `p` (N, E) is inside the polygon (even-odd rule).
fn inside(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut inside = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1])
            && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0]
        {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// The point of the polygon's boundary nearest to `p`.
fn nearest_on_boundary(poly: &[[f64; 2]], p: [f64; 2]) -> [f64; 2] {
    let mut best = (f64::INFINITY, poly[0]);
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let ab = [b[0] - a[0], b[1] - a[1]];
        let len2 = ab[0] * ab[0] + ab[1] * ab[1];
        let t = if len2 > 0.0 {
            (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = [a[0] + t * ab[0], a[1] + t * ab[1]];
        let d = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
        if d < best.0 {
            best = (d, q);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fenced() -> Setpoints {
        let mut s = Setpoints::new(&Config::default());
        s.centre_ned_m = Some(Vector3::new(10.0, -5.0, -2.0));
        s
    }

    #[test]
    fn a_target_100_m_out_is_clamped_to_the_cylinder_on_its_bearing() {
        let s = fenced();
        // 100 m north-east of the centre, at 3 m up.
        let mut p = Vector3::new(10.0 + 70.710_678, -5.0 + 70.710_678, -3.0);
        assert!(s.clamp(&mut p));
        let d = ((p.x - 10.0).powi(2) + (p.y + 5.0).powi(2)).sqrt();
        assert!((d - 50.0).abs() < 1e-6, "{d}");
        assert!((p.x - 10.0 - (p.y + 5.0)).abs() < 1e-9, "on its bearing");
        assert_eq!(p.z, -3.0, "the altitude was inside the band");
    }

    #[test]
    fn a_point_outside_the_plans_polygon_goes_to_its_nearest_edge() {
        let sq = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
        assert!(inside(&sq, [5.0, 5.0]));
        assert!(!inside(&sq, [15.0, 5.0]));
        assert_eq!(nearest_on_boundary(&sq, [15.0, 5.0]), [10.0, 5.0]);
        assert_eq!(nearest_on_boundary(&sq, [-3.0, -4.0]), [0.0, 0.0]);
    }

    #[test]
    fn the_altitude_band_is_above_the_local_origin() {
        let s = fenced();
        let mut low = Vector3::new(10.0, -5.0, 1.0); // 1 m below the origin
        assert!(s.clamp(&mut low));
        assert_eq!(low.z, -0.5);
        let mut high = Vector3::new(10.0, -5.0, -45.0);
        assert!(s.clamp(&mut high));
        assert_eq!(high.z, -30.0);
        let mut inside = Vector3::new(30.0, 20.0, -10.0);
        assert!(!s.clamp(&mut inside));
    }
}

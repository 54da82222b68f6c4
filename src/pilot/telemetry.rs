//! The telemetry room: the identity HEARTBEAT at 1 Hz (wall clock: it says
//! the daemon is alive), and while the learning controller flies, the
//! NAMED_VALUE_FLOAT set and the `irl_w` weights at `telemetry_rate_hz` of
//! vehicle time, so a lockstep SITL running 200x faster than real time
//! shows every learning step to a ground station, not two.
//!
//! For `irl-pilot monitor` (and anyone plotting the learning) it also says
//! how far the policy is from the closed-form optimum for the mass in use
//! (`irl_aerr`), and sends that optimum (`irl_wopt`) when the mass in use
//! changes and every [`OPTIMUM_PERIOD_US`] for a monitor that attaches late:
//! a telemetry radio carries it (docs/daemon.md, "Telemetry").

use std::time::Duration;

use mavlink::dialects::common::MavState;

use crate::config::CostConfig;
use crate::irl::policy::Weights;
use crate::link::telemetry;
use crate::lqr;

use super::out::{Out, Output};
use super::status::Status;

const HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);

/// `irl_wopt` repeats this often (vehicle time) when the mass is steady, us.
pub(crate) const OPTIMUM_PERIOD_US: u64 = 5_000_000;

pub(crate) struct Telemetry {
    next_heartbeat: Duration,
    period_us: u64,
    next_us: u64,
    cost: CostConfig,
    /// The optimum last computed and the mass it is for.
    optimum: Option<(f64, Weights)>,
    next_optimum_us: u64,
}

impl Telemetry {
    pub(crate) fn new(rate_hz: f64, cost: CostConfig) -> Self {
        Self {
            next_heartbeat: Duration::ZERO,
            period_us: (1e6 / rate_hz).round().max(1.0) as u64,
            next_us: 0,
            cost,
            optimum: None,
            next_optimum_us: 0,
        }
    }

    /// The optimum for `mass_kg`, and whether it is new (the mass moved).
    fn optimum_for(&mut self, mass_kg: f64) -> (Weights, bool) {
        match self.optimum {
            Some((m, w)) if m == mass_kg => (w, false),
            _ => {
                let c = &self.cost;
                let w = lqr::ideal_weights(mass_kg, c.q_position, c.q_velocity, c.r, c.kappa_n);
                self.optimum = Some((mass_kg, w));
                (w, true)
            }
        }
    }

    pub(crate) fn poll(&mut self, now: Duration, st: &Status, out: &mut Out) {
        if now >= self.next_heartbeat {
            let hb = telemetry::heartbeat(MavState::MAV_STATE_ACTIVE);
            // Until the vehicle is heard our system id is a guess: a ground
            // station would show a companion of a vehicle that is not there.
            out.push(match st.vehicle {
                Some(_) => Output::AllLinks(hb),
                None => Output::Vehicle(hb),
            });
            // A late call does not make a burst of heartbeats.
            self.next_heartbeat = (self.next_heartbeat + HEARTBEAT_PERIOD).max(now);
            if self.next_heartbeat == now {
                self.next_heartbeat += HEARTBEAT_PERIOD;
            }
        }
        let (Some(_), Some(s)) = (st.fly_since_us, st.last_state) else {
            return;
        };
        if s.time_us < self.next_us {
            return;
        }
        self.next_us = s.time_us + self.period_us;
        let t_ms = (s.time_us / 1000) as u32;
        let l = &st.learn;
        let (optimum, moved) = self.optimum_for(l.mass_kg);
        let aerr = lqr::actor_gain_error(&Weights::from_vec24(&l.weights), &optimum);
        for m in [
            telemetry::named_value(t_ms, "irl_phase", l.phase_code()),
            telemetry::named_value(t_ms, "irl_iter", l.iteration as f32),
            telemetry::named_value(t_ms, "irl_resid", l.bellman_residual as f32),
            telemetry::named_value(t_ms, "irl_cost", l.cost_rate as f32),
            telemetry::named_value(t_ms, "irl_mass", l.mass_kg as f32),
            telemetry::named_value(t_ms, "irl_aerr", aerr as f32),
            telemetry::named_value(t_ms, "irl_perr", l.position_error_m as f32),
            telemetry::weights_array(s.time_us, &l.weights),
        ] {
            out.push(Output::AllLinks(m));
        }
        if let Some(pva) = &l.reference_ned {
            out.push(Output::Gcs(telemetry::position_target(t_ms, pva)));
            if let Some(origin) = &st.geo.origin {
                out.push(Output::Gcs(telemetry::position_target_global(
                    t_ms, origin, pva,
                )));
            }
        }
        if let Some(m) = l.estimated_mass_kg {
            out.push(Output::AllLinks(telemetry::named_value(
                t_ms, "irl_mest", m as f32,
            )));
        }
        if moved || s.time_us >= self.next_optimum_us {
            self.next_optimum_us = s.time_us + OPTIMUM_PERIOD_US;
            out.push(Output::AllLinks(telemetry::optimum_array(
                s.time_us,
                &optimum.to_vec24(),
            )));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::VehicleState;

    /// A state at rest at the origin, airborne, at `time_us`.
    fn hovering(time_us: u64) -> VehicleState {
        VehicleState {
            time_us,
            pos_ned_m: nalgebra::Vector3::zeros(),
            vel_ned_mps: nalgebra::Vector3::zeros(),
            q_ned_frd: nalgebra::UnitQuaternion::identity(),
            omega_frd_radps: nalgebra::Vector3::zeros(),
            specific_force_frd_mps2: None,
            airborne: true,
        }
    }

    fn count(out: &mut Out) -> usize {
        out.drain().len()
    }

    #[test]
    fn heartbeats_on_the_wall_clock_telemetry_on_vehicle_time() {
        let mut t = Telemetry::new(4.0, CostConfig::default());
        let mut out = Out::default();
        let mut st = Status::default();
        t.poll(Duration::ZERO, &st, &mut out);
        assert_eq!(count(&mut out), 1, "first heartbeat at once");
        t.poll(Duration::from_millis(999), &st, &mut out);
        assert_eq!(count(&mut out), 0);
        // Ten seconds late: one heartbeat, not ten.
        t.poll(Duration::from_secs(11), &st, &mut out);
        assert_eq!(count(&mut out), 1);
        // Flying: 4 Hz of vehicle time, whatever the wall clock does.
        st.fly_since_us = Some(0);
        let mut sent = 0;
        for k in 0..1000u64 {
            st.last_state = Some(hovering(k * 10_000));
            t.poll(Duration::from_secs(11), &st, &mut out);
            sent += count(&mut out);
        }
        // 10 s of vehicle time at 4 Hz, 8 messages each (no estimator:
        // no `irl_mest`), and `irl_wopt` at the start and every 5 s.
        assert_eq!(sent, 40 * 8 + 2);
    }

    #[test]
    fn the_ground_station_hears_our_heartbeat_only_once_the_vehicle_is_known() {
        let mut t = Telemetry::new(4.0, CostConfig::default());
        let mut out = Out::default();
        let mut st = Status::default();
        t.poll(Duration::ZERO, &st, &mut out);
        assert!(matches!(out.drain()[..], [Output::Vehicle(_)]));
        st.vehicle = Some((2, 1, crate::link::profile::Autopilot::Px4));
        t.poll(Duration::from_secs(1), &st, &mut out);
        assert!(matches!(out.drain()[..], [Output::AllLinks(_)]));
    }

    fn named(out: &mut Out, name: &str) -> Vec<f32> {
        out.drain()
            .into_iter()
            .filter_map(|o| match o {
                Output::AllLinks(mavlink::dialects::common::MavMessage::NAMED_VALUE_FLOAT(v))
                    if telemetry::char_array_str(&v.name[..]) == name =>
                {
                    Some(v.value)
                }
                _ => None,
            })
            .collect()
    }

    #[test]
    fn actor_error_is_measured_against_the_optimum_for_the_mass_in_use() {
        let cost = CostConfig::default();
        let mut t = Telemetry::new(4.0, cost.clone());
        let mut out = Out::default();
        let mut st = Status {
            fly_since_us: Some(0),
            ..Default::default()
        };
        let opt = |m: f64| lqr::ideal_weights(m, cost.q_position, cost.q_velocity, cost.r, 10.0);
        // Flying the optimum for 1.2 kg while 1.2 kg is in use: no error.
        st.learn.mass_kg = 1.2;
        st.learn.weights = opt(1.2).to_vec24();
        st.last_state = Some(hovering(1_000_000));
        t.poll(Duration::ZERO, &st, &mut out);
        let e = named(&mut out, "irl_aerr");
        assert!(e.len() == 1 && e[0].abs() < 1e-6, "{e:?}");
        // The mass in use moves to 1.5 kg and the weights do not: the
        // velocity gain of the 1.2 kg optimum is off by the ratio.
        st.learn.mass_kg = 1.5;
        if let Some(s) = st.last_state.as_mut() {
            s.time_us = 2_000_000;
        }
        t.poll(Duration::ZERO, &st, &mut out);
        let e = named(&mut out, "irl_aerr");
        let (k12, k15) = (opt(1.2).actor[0][1], opt(1.5).actor[0][1]);
        let want = ((k12 - k15) / k15).abs();
        assert!(want > 0.05, "the test needs a visible gap, {want}");
        assert!((e[0] as f64 - want).abs() < 1e-5, "{} vs {want}", e[0]);
    }
}

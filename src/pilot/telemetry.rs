//! The telemetry room: the identity HEARTBEAT at 1 Hz (wall clock: it says
//! the daemon is alive), and while the learning controller flies, the
//! NAMED_VALUE_FLOAT set and the `irl_w` weights at `telemetry_rate_hz` of
//! vehicle time, so a lockstep SITL running 200x faster than real time
//! shows every learning step to a ground station, not two.

use std::time::Duration;

use mavlink::dialects::common::MavState;

use crate::link::telemetry;

use super::out::{Out, Output};
use super::status::Status;

const HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);

pub(crate) struct Telemetry {
    next_heartbeat: Duration,
    period_us: u64,
    next_us: u64,
}

impl Telemetry {
    pub(crate) fn new(rate_hz: f64) -> Self {
        Self {
            next_heartbeat: Duration::ZERO,
            period_us: (1e6 / rate_hz).round().max(1.0) as u64,
            next_us: 0,
        }
    }

    pub(crate) fn poll(&mut self, now: Duration, st: &Status, out: &mut Out) {
        if now >= self.next_heartbeat {
            out.push(Output::AllLinks(telemetry::heartbeat(
                MavState::MAV_STATE_ACTIVE,
            )));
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
        for m in [
            telemetry::named_value(t_ms, "irl_phase", l.phase_code()),
            telemetry::named_value(t_ms, "irl_iter", l.iteration as f32),
            telemetry::named_value(t_ms, "irl_resid", l.bellman_residual as f32),
            telemetry::named_value(t_ms, "irl_cost", l.cost_rate as f32),
            telemetry::named_value(t_ms, "irl_mass", l.mass_kg as f32),
            telemetry::weights_array(s.time_us, &l.weights),
        ] {
            out.push(Output::AllLinks(m));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::VehicleState;

    fn count(out: &mut Out) -> usize {
        out.drain().len()
    }

    #[test]
    fn heartbeats_on_the_wall_clock_telemetry_on_vehicle_time() {
        let mut t = Telemetry::new(4.0);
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
            st.last_state = Some(VehicleState {
                time_us: k * 10_000,
                pos_ned_m: nalgebra::Vector3::zeros(),
                vel_ned_mps: nalgebra::Vector3::zeros(),
                q_ned_frd: nalgebra::UnitQuaternion::identity(),
                omega_frd_radps: nalgebra::Vector3::zeros(),
                specific_force_frd_mps2: None,
                airborne: true,
            });
            t.poll(Duration::from_secs(11), &st, &mut out);
            sent += count(&mut out);
        }
        // 10 s of vehicle time at 4 Hz, 6 messages each.
        assert_eq!(sent, 40 * 6);
    }
}

//! How the vehicle's thrust answers a setpoint: a pure delay, then a
//! first-order lag. One model for everything that needs the thrust that
//! acted rather than the one commanded: the controller's applied-control
//! reconstruction and disturbance observer, and the mass estimator.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use irl_range::{Range, RangeError};

/// `controller.vehicle.thrust`: the actuation between a setpoint and the
/// force it makes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThrustResponse {
    /// From a setpoint being sent (stamped with the state it answers) to
    /// the motors acting on it: link transport and the autopilot's
    /// scheduling, s. The bundled SITL in lockstep applies a setpoint one
    /// state period after its state; over a UART it is a few ms.
    pub delay_s: f64,
    /// First-order time constant of the produced thrust after the delay, s
    /// (0: the thrust follows at once). Multirotor motors: 0.02-0.08 s.
    pub time_constant_s: f64,
}

impl Default for ThrustResponse {
    fn default() -> Self {
        Self {
            delay_s: 0.0,
            time_constant_s: 0.0,
        }
    }
}

impl ThrustResponse {
    /// Refuses a delay outside [0, 0.5) s or a time constant outside [0, 1) s.
    pub fn validate(&self, path: &str) -> Result<(), RangeError> {
        Range::at_least(0.0)
            .below(0.5)
            .check(&format!("{path}.delay_s"), self.delay_s, "s")?;
        Range::at_least(0.0).below(1.0).check(
            &format!("{path}.time_constant_s"),
            self.time_constant_s,
            "s",
        )
    }

    /// The lag over one step of `dt_s` with `commanded` acting throughout,
    /// from `produced` at its start (exact first-order solution): the
    /// thrust produced at the step's end and its mean over the step. Any
    /// unit (N or normalised).
    pub fn lag(&self, produced: f64, commanded: f64, dt_s: f64) -> (f64, f64) {
        let tau = self.time_constant_s;
        if tau <= 0.0 {
            return (commanded, commanded);
        }
        if dt_s <= 0.0 {
            return (produced, produced);
        }
        let a = (-dt_s / tau).exp();
        let end = commanded + (produced - commanded) * a;
        let mean = commanded + (produced - commanded) * tau / dt_s * (1.0 - a);
        (end, mean)
    }
}

/// The setpoint thrusts sent, and which one acts at a given vehicle time
/// (the response's delay): the setpoint answering the state stamped `t`
/// acts from `t + delay_s` on.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SentThrust {
    delay_us: u64,
    /// (stamp of the state answered, us; thrust), oldest first.
    sent: VecDeque<(u64, f64)>,
}

impl SentThrust {
    /// Nothing sent yet.
    pub fn new(response: &ThrustResponse) -> Self {
        Self {
            delay_us: (response.delay_s * 1e6).round() as u64,
            sent: VecDeque::new(),
        }
    }

    /// A setpoint with `thrust` was sent in answer to the state stamped
    /// `state_time_us`.
    pub fn push(&mut self, state_time_us: u64, thrust: f64) {
        self.sent.push_back((state_time_us, thrust));
    }

    /// The thrust acting just before `time_us`: the last one sent whose
    /// effect began before `time_us` (None before the first has acted).
    /// Entries no longer needed are dropped.
    pub fn acting_before(&mut self, time_us: u64) -> Option<f64> {
        let delay = self.delay_us;
        let acts = |t: u64| t + delay < time_us;
        while self.sent.len() >= 2 && acts(self.sent[1].0) {
            self.sent.pop_front();
        }
        self.sent.front().filter(|(t, _)| acts(*t)).map(|x| x.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_thrust_acting_is_the_one_sent_a_delay_earlier() {
        // One 10 ms period of delay (the lockstep SITL): at the state stamped
        // 20 ms the setpoint answering 10 ms has not acted yet.
        let r = ThrustResponse {
            delay_s: 0.01,
            time_constant_s: 0.0,
        };
        let mut m = SentThrust::new(&r);
        for (t, x) in [(0, 0.1), (10_000, 0.2), (20_000, 0.3)] {
            m.push(t, x);
        }
        assert_eq!(m.acting_before(20_000), Some(0.1));
        assert_eq!(m.acting_before(20_001), Some(0.2));
        assert_eq!(m.acting_before(30_001), Some(0.3));
        // Without delay the last one sent acts.
        let mut m = SentThrust::new(&ThrustResponse::default());
        m.push(0, 0.1);
        m.push(10_000, 0.2);
        assert_eq!(m.acting_before(10_000), Some(0.1));
        assert_eq!(m.acting_before(10_001), Some(0.2));
        // Nothing has acted before the first one.
        let mut m = SentThrust::new(&r);
        m.push(0, 0.1);
        assert_eq!(m.acting_before(5_000), None);
    }

    #[test]
    fn the_lag_is_the_exact_first_order_response() {
        let r = ThrustResponse {
            delay_s: 0.0,
            time_constant_s: 0.05,
        };
        // One time constant from 0 towards 1: 1 - 1/e at the end; the mean
        // is the integral of 1 - exp(-t/tau) over tau, divided by tau = 1/e.
        let (end, mean) = r.lag(0.0, 1.0, 0.05);
        assert!((end - (1.0 - (-1.0f64).exp())).abs() < 1e-12, "{end}");
        assert!((mean - (-1.0f64).exp()).abs() < 1e-12, "{mean}");
        // Many small steps give the same end as one large one.
        let mut p = 0.0;
        for _ in 0..50 {
            p = r.lag(p, 1.0, 0.001).0;
        }
        assert!((p - end).abs() < 1e-12);
        // No lag: the command at once.
        assert_eq!(ThrustResponse::default().lag(0.3, 0.7, 0.01), (0.7, 0.7));
    }

    #[test]
    fn out_of_range_values_are_refused_by_key() {
        let r = ThrustResponse {
            delay_s: -0.001,
            time_constant_s: 0.05,
        };
        let e = r.validate("controller.vehicle.thrust").unwrap_err();
        assert!(
            e.to_string().contains("controller.vehicle.thrust.delay_s"),
            "{e}"
        );
        let r = ThrustResponse {
            delay_s: 0.0,
            time_constant_s: f64::NAN,
        };
        let e = r.validate("v").unwrap_err().to_string();
        assert!(e.contains("v.time_constant_s"), "{e}");
    }
}

//! The in-process vehicle: plant + motors + inner attitude loop + wind +
//! sensor noise + ground + timed events. No I/O and no clock: time advances
//! only by [`Sim::step`], so a run is a pure function of (scenario, seed,
//! commands) and reproducible bit for bit.

use crate::attitude::AttitudeController;
use crate::dryden::{self, DrydenState};
use crate::plant::{self, BodyParams, BodyState, StepInput};
use crate::scenario::{
    DrydenConfig, GustConfig, LinkFaults, MotorModel, Scenario, TURBULENCE_TIME_S,
};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::sync::Arc;

/// Attitude + thrust command, as SET_ATTITUDE_TARGET carries it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeTarget {
    /// Rotation FRD body -> NED, (w, x, y, z).
    pub q_ned_frd: [f64; 4],
    /// Body-rate feed-forward, FRD, rad/s; `None` = no feed-forward.
    pub body_rates_frd_radps: Option<[f64; 3]>,
    /// Collective thrust, normalised 0..1 (`thrust_n = thrust_norm * max_thrust_n`
    /// with the default linear thrust model; see [`crate::scenario::VehicleConfig::thrust_n`]).
    pub thrust_norm: f64,
}

impl AttitudeTarget {
    /// Level, heading `yaw_rad`, at `thrust_norm`.
    pub fn level(yaw_rad: f64, thrust_norm: f64) -> Self {
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad);
        AttitudeTarget {
            q_ned_frd: [q.w, q.i, q.j, q.k],
            body_rates_frd_radps: None,
            thrust_norm,
        }
    }

    /// Refuse NaN, infinite or non-unit (|q| off by more than 1e-3) targets and
    /// thrust outside 0..1.
    pub fn validate(&self) -> Result<(), &'static str> {
        if !self.q_ned_frd.iter().all(|x| x.is_finite()) {
            return Err("attitude quaternion is not finite");
        }
        let n = self.q_ned_frd.iter().map(|x| x * x).sum::<f64>().sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return Err("attitude quaternion is not unit");
        }
        if let Some(r) = self.body_rates_frd_radps {
            if !r.iter().all(|x| x.is_finite()) {
                return Err("body rates are not finite");
            }
        }
        if !(0.0..=1.0).contains(&self.thrust_norm) {
            return Err("thrust is not in 0..1");
        }
        Ok(())
    }

    fn unit_q(&self) -> UnitQuaternion<f64> {
        let [w, x, y, z] = self.q_ned_frd;
        UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z))
    }
}

/// A sample of the vehicle state, as the flight controller would publish it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Simulation time since boot, us.
    pub time_us: u64,
    pub pos_ned_m: [f64; 3],
    pub vel_ned_mps: [f64; 3],
    /// FRD -> NED, (w, x, y, z).
    pub q_ned_frd: [f64; 4],
    pub omega_frd_radps: [f64; 3],
    /// Accelerometer: (non-gravitational force) / mass in FRD, m/s^2 (about (0, 0, -g) in hover).
    pub specific_force_frd_mps2: [f64; 3],
    /// Resting on the ground.
    pub landed: bool,
}

/// A link-fault switch that fell due; the MAVLink server applies it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkFaultChange {
    /// Link index, `None` = all links.
    pub link: Option<usize>,
    pub faults: LinkFaults,
}

#[derive(Debug, Clone)]
struct TimedEvent {
    at_us: u64,
    event: crate::scenario::Event,
}

/// The simulated vehicle. `Clone` so several policies can fly from one state.
#[derive(Debug, Clone)]
pub struct Sim {
    scenario: Arc<Scenario>,
    params: BodyParams,
    ctl: AttitudeController,
    state: BodyState,
    landed: bool,
    armed: bool,
    time_us: u64,
    dt_us: u64,
    target: AttitudeTarget,
    target_q: UnitQuaternion<f64>,
    target_rates: Vector3<f64>,
    rejected_targets: u64,
    wind_const_ned_mps: Vector3<f64>,
    gusts: GustConfig,
    gust_ned_mps: Vector3<f64>,
    turbulence_mps: f64,
    /// ArduPilot's turbulence state: (horizontal, vertical down) m/s.
    turb_hv_mps: (f64, f64),
    turb_ned_mps: Vector3<f64>,
    dryden: Option<DrydenConfig>,
    dryden_state: DrydenState,
    dryden_ned_mps: Vector3<f64>,
    process_rng: ChaCha8Rng,
    noise_rng: ChaCha8Rng,
    events: Vec<TimedEvent>,
    next_event: usize,
    link_changes: Vec<LinkFaultChange>,
    last_accel_ned_mps2: Vector3<f64>,
}

impl Sim {
    /// Build the vehicle at the scenario's initial state. `seed` drives the
    /// gusts and the sensor noise (separate streams, so sampling noise never
    /// changes the flight).
    pub fn new(scenario: &Scenario, seed: u64) -> Sim {
        let v = &scenario.vehicle;
        let inertia = Matrix3::from_diagonal(&Vector3::from(v.inertia_diag_kgm2));
        let params = BodyParams {
            mass_kg: v.mass_kg,
            inertia_kgm2: inertia,
            inertia_inv: inertia.try_inverse().expect("validated positive inertia"),
            gravity_mps2: v.gravity_mps2,
            drag_n_per_mps: scenario.aero.drag_n_per_mps,
            angular_damping_nm_per_radps: scenario.aero.angular_damping_nm_per_radps,
            motor_tau_s: match scenario.motors.model {
                MotorModel::Ideal => None,
                MotorModel::FirstOrder => Some(scenario.motors.time_constant_s),
            },
            prop_disc_area_m2: scenario.aero.prop_disc_area_m2,
        };
        let init = &scenario.initial;
        let hover = scenario.hover_thrust_norm();
        let airborne = init.airborne;
        let thrust_n = if airborne { v.thrust_n(hover) } else { 0.0 };
        let state = BodyState::at_rest(Vector3::from(init.position_ned_m), init.yaw_rad, thrust_n);
        let target = AttitudeTarget::level(init.yaw_rad, if airborne { hover } else { 0.0 });
        let mut process_rng = ChaCha8Rng::seed_from_u64(seed);
        process_rng.set_stream(1);
        let mut noise_rng = ChaCha8Rng::seed_from_u64(seed);
        noise_rng.set_stream(2);
        let dt_us = (1e6 / scenario.physics.rate_hz).round() as u64;
        let mut events: Vec<TimedEvent> = scenario
            .events
            .iter()
            .map(|e| TimedEvent {
                at_us: (e.at_s * 1e6).round() as u64,
                event: e.clone(),
            })
            .collect();
        events.sort_by_key(|e| e.at_us);
        let mut sim = Sim {
            scenario: Arc::new(scenario.clone()),
            params,
            ctl: AttitudeController {
                kp: scenario.attitude_control.kp,
                kd: scenario.attitude_control.kd,
                inertia_kgm2: inertia,
            },
            state,
            landed: !airborne && init.position_ned_m[2] >= 0.0,
            armed: airborne,
            time_us: 0,
            dt_us,
            target,
            target_q: target.unit_q(),
            target_rates: Vector3::zeros(),
            rejected_targets: 0,
            wind_const_ned_mps: Vector3::from(scenario.wind.constant_ned_mps),
            gusts: scenario.wind.gusts.clone(),
            gust_ned_mps: Vector3::zeros(),
            turbulence_mps: scenario.wind.turbulence_mps,
            turb_hv_mps: (0.0, 0.0),
            turb_ned_mps: Vector3::zeros(),
            dryden: scenario.wind.dryden,
            dryden_state: DrydenState::default(),
            dryden_ned_mps: Vector3::zeros(),
            process_rng,
            noise_rng,
            events,
            next_event: 0,
            link_changes: Vec::new(),
            last_accel_ned_mps2: Vector3::zeros(),
        };
        sim.apply_due_events();
        sim
    }

    /// The scenario this vehicle was built from.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Hold a new attitude + thrust command until the next call. A NaN,
    /// non-unit or out-of-range target is refused (counted, previous kept).
    pub fn set_attitude_target(&mut self, target: AttitudeTarget) {
        if target.validate().is_err() {
            self.rejected_targets += 1;
            return;
        }
        self.target = target;
        self.target_q = target.unit_q();
        self.target_rates = target
            .body_rates_frd_radps
            .map(Vector3::from)
            .unwrap_or_else(Vector3::zeros);
    }

    /// The command being held.
    pub fn attitude_target(&self) -> AttitudeTarget {
        self.target
    }

    /// Targets refused by [`Sim::set_attitude_target`].
    pub fn rejected_targets(&self) -> u64 {
        self.rejected_targets
    }

    /// Motors on (armed) or off (disarmed: no thrust, no torque).
    pub fn set_armed(&mut self, armed: bool) {
        self.armed = armed;
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    /// One physics step of `1 / physics.rate_hz` with the command held.
    pub fn step(&mut self) {
        let dt_s = self.dt_us as f64 * 1e-6;
        // Gusts: exact discretisation of an Ornstein-Uhlenbeck process, held over the step.
        let tau = self.gusts.time_constant_s;
        let gusty = self.gusts.sigma_ned_mps.iter().any(|s| *s > 0.0);
        let a = if gusty { (-dt_s / tau).exp() } else { 0.0 };
        let b = (1.0 - a * a).sqrt();
        for i in 0..3 {
            let sigma = self.gusts.sigma_ned_mps[i];
            if sigma > 0.0 {
                let n: f64 = self.process_rng.sample(StandardNormal);
                self.gust_ned_mps[i] = a * self.gust_ned_mps[i] + sigma * b * n;
            } else {
                self.gust_ned_mps[i] = 0.0;
            }
        }
        self.step_turbulence(dt_s);
        self.step_dryden(dt_s);
        let (thrust_cmd_n, torque_cmd) = if self.armed {
            let q = self.state.attitude();
            let mut tau = self.ctl.torque_frd_nm(
                &q,
                &self.state.omega_frd_radps,
                &self.target_q,
                &self.target_rates,
            );
            if let Some(lim) = self.scenario.vehicle.max_torque_nm {
                for i in 0..3 {
                    tau[i] = tau[i].clamp(-lim[i], lim[i]);
                }
            }
            (self.scenario.vehicle.thrust_n(self.target.thrust_norm), tau)
        } else {
            (0.0, Vector3::zeros())
        };
        let input = StepInput {
            thrust_cmd_n,
            torque_cmd_frd_nm: torque_cmd,
            wind_ned_mps: self.wind_ned_mps(),
        };
        if self.landed {
            // Lift off only when the rotors out-pull gravity.
            let mut probe = self.state;
            probe.vel_ned_mps = Vector3::zeros();
            if self.params.motor_tau_s.is_none() {
                probe.thrust_n = thrust_cmd_n;
            }
            if plant::accel_ned(&self.params, &probe, &input).z < 0.0 {
                self.landed = false;
            }
        }
        let before_q = self.state.attitude();
        let mut next = plant::rk4_step(&self.params, &self.state, &input, dt_s);
        plant::normalise(&mut next);
        if self.landed {
            next.pos_ned_m = self.state.pos_ned_m;
            next.pos_ned_m.z = 0.0;
            next.vel_ned_mps = Vector3::zeros();
            next.omega_frd_radps = Vector3::zeros();
            next.q_ned_frd = *plant::level_with_yaw(&before_q).quaternion();
        } else if next.pos_ned_m.z >= 0.0 {
            // Touchdown: the ground stops the body and levels it.
            next.pos_ned_m.z = 0.0;
            next.vel_ned_mps = Vector3::zeros();
            next.omega_frd_radps = Vector3::zeros();
            next.q_ned_frd = *plant::level_with_yaw(&next.attitude()).quaternion();
            self.landed = true;
        }
        self.state = next;
        self.last_accel_ned_mps2 = if self.landed {
            Vector3::zeros()
        } else {
            plant::accel_ned(&self.params, &self.state, &input)
        };
        self.time_us += self.dt_us;
        // Events due at the new time take effect before anyone samples it.
        self.apply_due_events();
    }

    /// Simulation time since boot, us.
    pub fn time_us(&self) -> u64 {
        self.time_us
    }

    /// Physics step, us.
    pub fn dt_us(&self) -> u64 {
        self.dt_us
    }

    /// Noise-free state.
    pub fn truth(&self) -> Measurement {
        let s = &self.state;
        let q = s.attitude();
        let f_frd = q.inverse()
            * (self.last_accel_ned_mps2 - Vector3::new(0.0, 0.0, self.params.gravity_mps2));
        Measurement {
            time_us: self.time_us,
            pos_ned_m: s.pos_ned_m.into(),
            vel_ned_mps: s.vel_ned_mps.into(),
            q_ned_frd: [q.w, q.i, q.j, q.k],
            omega_frd_radps: s.omega_frd_radps.into(),
            specific_force_frd_mps2: f_frd.into(),
            landed: self.landed,
        }
    }

    /// A noisy sample (advances the noise RNG only).
    pub fn measure(&mut self) -> Measurement {
        let mut m = self.truth();
        let n = self.scenario.noise.clone();
        let rng = &mut self.noise_rng;
        let mut gauss = |sigma: f64| -> f64 {
            if sigma > 0.0 {
                sigma * rng.sample::<f64, _>(StandardNormal)
            } else {
                0.0
            }
        };
        for i in 0..3 {
            m.pos_ned_m[i] += gauss(n.position_m);
            m.vel_ned_mps[i] += gauss(n.velocity_mps) + n.velocity_offset_ned_mps[i];
            m.omega_frd_radps[i] += gauss(n.rate_radps);
            m.specific_force_frd_mps2[i] += gauss(n.accel_mps2);
        }
        if n.attitude_rad > 0.0 {
            let d = Vector3::new(
                gauss(n.attitude_rad),
                gauss(n.attitude_rad),
                gauss(n.attitude_rad),
            );
            let [w, x, y, z] = m.q_ned_frd;
            let q = UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z))
                * UnitQuaternion::from_scaled_axis(d);
            m.q_ned_frd = [q.w, q.i, q.j, q.k];
        }
        m
    }

    /// The integrated body state (attitude, rates, actual rotor thrust and torque).
    pub fn body_state(&self) -> &BodyState {
        &self.state
    }

    /// True current mass, kg (after payload events).
    pub fn mass_kg(&self) -> f64 {
        self.params.mass_kg
    }

    /// Change the true mass now (payload picked up or dropped).
    pub fn set_mass_kg(&mut self, mass_kg: f64) {
        if mass_kg.is_finite() && mass_kg > 0.0 {
            self.params.mass_kg = mass_kg;
        }
    }

    /// The vehicle's MPC_THR_HOVER: nominal weight / maximum thrust.
    pub fn hover_thrust_norm(&self) -> f64 {
        self.scenario.hover_thrust_norm()
    }

    /// Total maximum thrust, N.
    pub fn max_thrust_n(&self) -> f64 {
        self.scenario.vehicle.max_thrust_n
    }

    /// Resting on the ground.
    pub fn landed(&self) -> bool {
        self.landed
    }

    /// Current air velocity (constant at this height + gust +
    /// turbulence + Dryden turbulence), NED, m/s.
    pub fn wind_ned_mps(&self) -> Vector3<f64> {
        self.mean_wind_ned_mps() + self.gust_ned_mps + self.turb_ned_mps + self.dryden_ned_mps
    }

    /// The constant wind at the current height (`wind.profile` applied),
    /// NED, m/s: the mean wind the Dryden field is carried by.
    pub fn mean_wind_ned_mps(&self) -> Vector3<f64> {
        let w = self.wind_const_ned_mps;
        let horizontal = w.x.hypot(w.y);
        let scale = if horizontal > 0.0 {
            let height_m = -self.state.pos_ned_m.z;
            self.scenario.wind.profile.speed_at(horizontal, height_m) / horizontal
        } else {
            1.0
        };
        Vector3::new(w.x * scale, w.y * scale, w.z)
    }

    /// The Dryden part of the air velocity (`wind.dryden`), NED, m/s.
    pub fn dryden_ned_mps(&self) -> Vector3<f64> {
        self.dryden_ned_mps
    }

    /// Dryden turbulence ([`crate::dryden`]) for the step: intensities and
    /// scale lengths at the current height, the field carried past the
    /// vehicle at its speed through the mean air (floored), u along the
    /// mean wind (north in calm air), v to its right, w down.
    fn step_dryden(&mut self, dt_s: f64) {
        let w20 = self.dryden.map_or(0.0, |d| d.wind_at_6m_mps());
        let Some(cfg) = self.dryden.filter(|_| w20 > 0.0) else {
            self.dryden_state.reset();
            self.dryden_ned_mps = Vector3::zeros();
            return;
        };
        let height_m = -self.state.pos_ned_m.z;
        let p = dryden::low_altitude(w20, height_m, cfg.floor_height_m);
        let mean = self.mean_wind_ned_mps();
        // A frozen field carried by the mean wind: what the vehicle meets
        // changes at its speed through that air. Hovering in a steady wind
        // that is the wind speed; floored, as nothing is carried past a
        // vehicle at rest in calm air (L / V would be infinite).
        let airspeed_mps = (mean - self.state.vel_ned_mps)
            .norm()
            .max(cfg.min_airspeed_mps);
        let [u, v, w] = self
            .dryden_state
            .step(&p, airspeed_mps, dt_s, &mut self.process_rng);
        let horizontal = mean.x.hypot(mean.y);
        let (dn, de) = if horizontal > 1e-9 {
            (mean.x / horizontal, mean.y / horizontal)
        } else {
            (1.0, 0.0)
        };
        self.dryden_ned_mps = Vector3::new(u * dn - v * de, u * de + v * dn, w);
    }

    /// ArduPilot's turbulence (`SIM_WIND_TURB`), rate-independent: both
    /// speeds first-order with the exact discretisation for `dt_s`, the
    /// horizontal one's direction uniform and new every step.
    fn step_turbulence(&mut self, dt_s: f64) {
        let sigma = self.turbulence_mps;
        if sigma <= 0.0 {
            self.turb_hv_mps = (0.0, 0.0);
            self.turb_ned_mps = Vector3::zeros();
            return;
        }
        let a = (-dt_s / TURBULENCE_TIME_S).exp();
        let b = sigma * (1.0 - a * a).sqrt();
        let (h, v) = self.turb_hv_mps;
        let nh: f64 = self.process_rng.sample(StandardNormal);
        let nv: f64 = self.process_rng.sample(StandardNormal);
        let h = a * h + b * nh;
        let v = a * v + b * nv;
        let azimuth = self.process_rng.random_range(0.0..std::f64::consts::TAU);
        self.turb_hv_mps = (h, v);
        self.turb_ned_mps = Vector3::new(h * azimuth.cos(), h * azimuth.sin(), v);
    }

    /// Teleport by `delta_pos_ned_m`, keeping everything else.
    pub fn displace(&mut self, delta_pos_ned_m: [f64; 3]) {
        self.state.pos_ned_m += Vector3::from(delta_pos_ned_m);
        if self.state.pos_ned_m.z < 0.0 {
            self.landed = false;
        } else {
            self.state.pos_ned_m.z = 0.0;
        }
    }

    /// Link-fault switches that fell due since the last call.
    pub fn take_link_fault_changes(&mut self) -> Vec<LinkFaultChange> {
        std::mem::take(&mut self.link_changes)
    }

    fn apply_due_events(&mut self) {
        while self.next_event < self.events.len()
            && self.events[self.next_event].at_us <= self.time_us
        {
            let e = self.events[self.next_event].event.clone();
            self.next_event += 1;
            if let Some(m) = e.mass_kg {
                self.set_mass_kg(m);
            }
            if let Some(s) = e.mass_scale {
                self.set_mass_kg(s * self.scenario.vehicle.mass_kg);
            }
            if let Some(w) = e.wind_ned_mps {
                self.wind_const_ned_mps = Vector3::from(w);
            }
            if let Some(g) = e.gusts {
                self.gusts = g;
            }
            if let Some(t) = e.turbulence_mps {
                self.turbulence_mps = t;
            }
            if let Some(d) = e.dryden {
                self.dryden = Some(d);
            }
            if let Some(f) = e.link_faults {
                self.link_changes.push(LinkFaultChange {
                    link: e.link,
                    faults: f,
                });
            }
            tracing::debug!(time_us = self.time_us, "scenario event applied");
        }
    }
}

//! The realism switches: motor lag, drag, angular damping, wind and gusts,
//! sensor noise, ground contact, timed events, and bit-reproducibility.

use irl_sitl::{AttitudeTarget, Scenario, Sim};

fn scenario(name: &str) -> Scenario {
    Scenario::from_file(format!(
        "{}/scenarios/{name}.yaml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

fn airborne(extra: &str) -> Scenario {
    Scenario::from_yaml_str(&format!(
        "initial: {{airborne: true, position_ned_m: [0, 0, -100]}}\n{extra}"
    ))
    .unwrap()
}

#[test]
fn first_order_motor_reaches_63_percent_in_one_time_constant() {
    let sc = airborne("motors: {model: first_order, time_constant_s: 0.05}\n");
    let mut sim = Sim::new(&sc, 0);
    let hover = sim.hover_thrust_norm();
    let t0 = sim.body_state().thrust_n;
    assert!((t0 - hover * 22.0).abs() < 1e-12, "starts in equilibrium");
    sim.set_attitude_target(AttitudeTarget::level(0.0, hover + 0.2));
    for _ in 0..50 {
        sim.step();
    }
    let frac = (sim.body_state().thrust_n - t0) / (0.2 * 22.0);
    assert!(
        (frac - (1.0 - (-1.0f64).exp())).abs() < 1e-6,
        "fraction {frac}"
    );
}

#[test]
fn ideal_motor_is_instant() {
    let mut sim = Sim::new(&airborne(""), 0);
    sim.set_attitude_target(AttitudeTarget::level(0.0, 0.9));
    sim.step();
    assert!((sim.body_state().thrust_n - 0.9 * 22.0).abs() < 1e-12);
}

#[test]
fn drag_carries_the_vehicle_with_the_wind() {
    // Level hover in a 3 m/s easterly: horizontal velocity -> wind with time constant m / c.
    let sc = airborne("aero: {drag_n_per_mps: 1.121}\nwind: {constant_ned_mps: [0, 3, 0]}\n");
    let mut sim = Sim::new(&sc, 0);
    let tau = 1.121 / 1.121;
    for _ in 0..1000 {
        sim.step();
    }
    let v = sim.truth().vel_ned_mps;
    let expected = 3.0 * (1.0 - (-1.0f64 / tau).exp());
    assert!(
        (v[1] - expected).abs() < 1e-3,
        "east velocity {} vs {expected}",
        v[1]
    );
    assert!(v[0].abs() < 1e-9 && v[2].abs() < 1e-6, "{v:?}");
}

#[test]
fn angular_damping_decays_a_spin() {
    // Disarmed (no control torque) body spinning about z: ω(t) = ω0 exp(-c t / Jzz).
    let sc = airborne("aero: {angular_damping_nm_per_radps: 0.025}\n");
    let mut sim = Sim::new(&sc, 0);
    sim.set_armed(false);
    // spin it up with the attitude loop first
    sim.set_armed(true);
    let hover = sim.hover_thrust_norm();
    for k in 0..200 {
        let mut t = AttitudeTarget::level(2.0 * k as f64 * 1e-3, hover);
        t.body_rates_frd_radps = Some([0.0, 0.0, 2.0]);
        sim.set_attitude_target(t);
        sim.step();
    }
    sim.set_armed(false);
    let w0 = sim.truth().omega_frd_radps[2];
    assert!(w0 > 1.0);
    for _ in 0..500 {
        sim.step();
    }
    let w = sim.truth().omega_frd_radps[2];
    let expected = w0 * (-0.025 * 0.5 / 0.0148f64).exp();
    assert!((w - expected).abs() < 1e-3 * w0, "{w} vs {expected}");
}

#[test]
fn noise_has_the_configured_spread_and_leaves_the_flight_alone() {
    let sc = airborne(
        "noise: {position_m: 0.1, velocity_mps: 0.2, attitude_rad: 0.05, rate_radps: 0.3, accel_mps2: 0.5}\n",
    );
    let mut sim = Sim::new(&sc, 3);
    let mut quiet = sim.clone();
    let truth = sim.truth();
    let n = 20_000;
    let mut sum2 = [0.0f64; 5];
    for _ in 0..n {
        let m = sim.measure();
        sum2[0] += (m.pos_ned_m[0] - truth.pos_ned_m[0]).powi(2);
        sum2[1] += (m.vel_ned_mps[1] - truth.vel_ned_mps[1]).powi(2);
        // small rotation about body x: 2 * x-part of the quaternion
        sum2[2] += (2.0 * m.q_ned_frd[1]).powi(2);
        sum2[3] += (m.omega_frd_radps[2] - truth.omega_frd_radps[2]).powi(2);
        sum2[4] += (m.specific_force_frd_mps2[2] - truth.specific_force_frd_mps2[2]).powi(2);
    }
    for (i, sigma) in [0.1, 0.2, 0.05, 0.3, 0.5].into_iter().enumerate() {
        let s = (sum2[i] / n as f64).sqrt();
        assert!(
            (s / sigma - 1.0).abs() < 0.04,
            "channel {i}: std {s} vs {sigma}"
        );
    }
    for _ in 0..300 {
        sim.step();
        quiet.step();
    }
    assert_eq!(
        sim.truth(),
        quiet.truth(),
        "sampling noise changed the flight"
    );
}

#[test]
fn gusts_have_the_configured_spread() {
    let sc = airborne("wind: {gusts: {sigma_ned_mps: [1.0, 0.5, 0.0], time_constant_s: 0.5}}\n");
    let mut sim = Sim::new(&sc, 11);
    let mut sum2 = [0.0f64; 3];
    let n = 200_000;
    for _ in 0..n {
        sim.step();
        let w = sim.wind_ned_mps();
        for i in 0..3 {
            sum2[i] += w[i] * w[i];
        }
    }
    let s: Vec<f64> = sum2.iter().map(|x| (x / n as f64).sqrt()).collect();
    assert!((s[0] - 1.0).abs() < 0.15, "{s:?}");
    assert!((s[1] - 0.5).abs() < 0.08, "{s:?}");
    assert_eq!(s[2], 0.0);
}

#[test]
fn same_seed_same_flight_other_seed_other_flight() {
    let sc = scenario("realistic");
    let run = |seed: u64| {
        let mut sim = Sim::new(&sc, seed);
        let mut out = Vec::new();
        for k in 0..3000 {
            sim.step();
            if k % 100 == 0 {
                out.push(sim.measure());
            }
        }
        out
    };
    let a = run(5);
    assert_eq!(a, run(5));
    assert_ne!(a, run(6));
}

#[test]
fn ground_holds_a_light_vehicle_and_releases_a_pulling_one() {
    let sc = Scenario::from_yaml_str("{}").unwrap();
    let mut sim = Sim::new(&sc, 0);
    assert!(sim.truth().landed);
    sim.set_armed(true);
    let hover = sim.hover_thrust_norm();
    sim.set_attitude_target(AttitudeTarget::level(0.0, 0.9 * hover));
    for _ in 0..1000 {
        sim.step();
    }
    let m = sim.truth();
    assert!(m.landed && m.pos_ned_m[2] == 0.0, "{m:?}");
    sim.set_attitude_target(AttitudeTarget::level(0.0, 1.2 * hover));
    for _ in 0..1000 {
        sim.step();
    }
    let m = sim.truth();
    assert!(!m.landed);
    // a = 0.2 g for 1 s (minus the first step on the ground)
    assert!(
        (m.pos_ned_m[2] + 0.5 * 0.2 * 9.8).abs() < 0.03,
        "{}",
        m.pos_ned_m[2]
    );
    // cut the motors: it comes back down and lands
    sim.set_armed(false);
    for _ in 0..3000 {
        sim.step();
    }
    assert!(sim.truth().landed);
}

#[test]
fn payload_events_change_the_mass_at_their_times() {
    let sc = scenario("payload");
    assert_eq!(sc.events.len(), 2);
    // the same events, compressed in time
    let mut fast = sc.clone();
    fast.events[0].at_s = 0.5;
    fast.events[1].at_s = 1.0;
    let mut sim = Sim::new(&fast, 0);
    let mut masses = Vec::new();
    let mut vz = Vec::new();
    for _ in 0..1500 {
        masses.push(sim.mass_kg());
        vz.push(sim.truth().vel_ned_mps[2]);
        sim.step();
    }
    assert_eq!(masses[499], 1.121);
    assert!((masses[500] - 1.3 * 1.121).abs() < 1e-12);
    assert!((masses[999] - 1.3 * 1.121).abs() < 1e-12);
    assert_eq!(masses[1000], 1.121);
    // MPC_THR_HOVER stays nominal; with the payload the vehicle sank at (1/1.3 - 1) g
    assert!((sim.hover_thrust_norm() - 1.121 * 9.8 / 22.0).abs() < 1e-15);
    let expected = (1.0 - 1.0 / 1.3) * 9.8 * 0.5;
    assert!(
        (vz[1000] - expected).abs() < 1e-6,
        "{} vs {expected}",
        vz[1000]
    );
    assert!(
        (vz[1100] - expected).abs() < 1e-6,
        "nominal mass: no more acceleration"
    );
}

#[test]
fn link_fault_events_are_handed_to_the_server() {
    let mut sc = scenario("link-faults");
    for e in &mut sc.events {
        e.at_s /= 100.0;
    }
    let mut sim = Sim::new(&sc, 0);
    for _ in 0..350 {
        sim.step();
    }
    let changes = sim.take_link_fault_changes();
    assert_eq!(changes.len(), 1);
    assert_eq!(changes[0].link, Some(0));
    assert_eq!(changes[0].faults.loss, 0.3);
    assert!(sim.take_link_fault_changes().is_empty());
}

#[test]
fn all_bundled_scenarios_hover_stably_on_the_inner_loop() {
    for name in ["paper", "realistic", "payload", "gusts", "link-faults"] {
        let sc = scenario(name);
        let mut sim = Sim::new(&sc, 1);
        for _ in 0..5000 {
            sim.step();
        }
        let m = sim.truth();
        let tilt = 2.0 * (m.q_ned_frd[1].powi(2) + m.q_ned_frd[2].powi(2)).sqrt();
        assert!(tilt < 0.01, "{name}: tilt {tilt}");
        assert!(
            m.omega_frd_radps.iter().all(|w| w.abs() < 0.05),
            "{name}: {m:?}"
        );
    }
}

#[test]
fn torque_limit_caps_the_angular_acceleration() {
    let sc = airborne("vehicle: {max_torque_nm: [0.05, 0.05, 0.02]}\n");
    let mut limited = Sim::new(&sc, 0);
    let mut free = Sim::new(&airborne(""), 0);
    let hover = limited.hover_thrust_norm();
    let q = nalgebra::UnitQuaternion::from_euler_angles(0.5, 0.0, 0.0);
    let t = AttitudeTarget {
        q_ned_frd: [q.w, q.i, q.j, q.k],
        body_rates_frd_radps: None,
        thrust_norm: hover,
    };
    limited.set_attitude_target(t);
    free.set_attitude_target(t);
    for _ in 0..20 {
        limited.step();
        free.step();
    }
    // 20 ms at the limit: omega = tau/J t = 0.05 / 0.01 * 0.02
    let w = limited.truth().omega_frd_radps[0];
    assert!((w - 0.1).abs() < 1e-9, "limited roll rate {w}");
    assert!(free.truth().omega_frd_radps[0] > 3.0 * w);
}

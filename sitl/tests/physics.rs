//! Physics checks that fail on a wrong sign or factor in the plant, the
//! thrust model or the attitude loop.

use irl_sitl::plant::{self, BodyParams, BodyState, StepInput};
use irl_sitl::{AttitudeTarget, Scenario, Sim};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

fn paper() -> Scenario {
    Scenario::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/paper.yaml")).unwrap()
}

fn euler(q: [f64; 4]) -> (f64, f64, f64) {
    UnitQuaternion::new_normalize(Quaternion::new(q[0], q[1], q[2], q[3])).euler_angles()
}

fn target(roll: f64, pitch: f64, yaw: f64, thrust_norm: f64) -> AttitudeTarget {
    let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
    AttitudeTarget {
        q_ned_frd: [q.w, q.i, q.j, q.k],
        body_rates_frd_radps: None,
        thrust_norm,
    }
}

#[test]
fn paper_scenario_starts_at_figure8_origin_in_ned() {
    let sim = Sim::new(&paper(), 0);
    let m = sim.truth();
    // p_d(0) = [1, 0, 0.5] z-up ENU -> NED (n, e, d) = (y, x, -z) = (0, 1, -0.5)
    assert_eq!(m.pos_ned_m, [0.0, 1.0, -0.5]);
    assert!(!m.landed);
    assert_eq!(sim.mass_kg(), 1.121);
    let hover = 1.121 * 9.8 / 22.0;
    assert!((sim.hover_thrust_norm() - hover).abs() < 1e-15);
}

#[test]
fn hover_thrust_holds_altitude() {
    let mut sim = Sim::new(&paper(), 0);
    let z0 = sim.truth().pos_ned_m[2];
    for _ in 0..10_000 {
        sim.step();
    }
    let m = sim.truth();
    assert_eq!(sim.time_us(), 10_000_000);
    assert!(
        (m.pos_ned_m[2] - z0).abs() < 1e-9,
        "drifted to {}",
        m.pos_ned_m[2]
    );
    assert!(m.vel_ned_mps.iter().all(|v| v.abs() < 1e-9));
    // the accelerometer reads the rotor force / m = g upward, i.e. -g on body z
    assert!((m.specific_force_frd_mps2[2] + 9.8).abs() < 1e-9);
}

#[test]
fn thrust_is_linear_in_the_normalised_command() {
    // 10% over hover: a_up = 0.1 g, z(t) = z0 - a t^2 / 2 exactly under RK4.
    let mut sim = Sim::new(&paper(), 0);
    let hover = sim.hover_thrust_norm();
    sim.set_attitude_target(AttitudeTarget::level(0.0, 1.1 * hover));
    let z0 = sim.truth().pos_ned_m[2];
    for _ in 0..2000 {
        sim.step();
    }
    let expected = z0 - 0.5 * 0.1 * 9.8 * 2.0f64.powi(2);
    let z = sim.truth().pos_ned_m[2];
    assert!((z - expected).abs() < 1e-9, "z {z} expected {expected}");
}

#[test]
fn free_fall_follows_g_t2_over_2_until_the_ground() {
    let yaml = "vehicle: {gravity_mps2: 9.80665}\ninitial: {airborne: true, position_ned_m: [0, 0, -20]}\n";
    let mut sim = Sim::new(&Scenario::from_yaml_str(yaml).unwrap(), 0);
    sim.set_armed(false);
    let g: f64 = 9.80665;
    let t_ground = (2.0 * 20.0 / g).sqrt();
    let mut landed_at = None;
    for k in 1..=4000u32 {
        sim.step();
        let t = k as f64 * 1e-3;
        let m = sim.truth();
        if t < t_ground - 2e-3 {
            let z = -20.0 + 0.5 * g * t * t;
            assert!(
                (m.pos_ned_m[2] - z).abs() < 1e-9,
                "t {t}: {} vs {z}",
                m.pos_ned_m[2]
            );
            assert!((m.vel_ned_mps[2] - g * t).abs() < 1e-9);
            assert!(!m.landed);
            // in free fall the accelerometer reads zero
            assert!(m.specific_force_frd_mps2.iter().all(|f| f.abs() < 1e-9));
        }
        if m.landed && landed_at.is_none() {
            landed_at = Some(t);
        }
        if t > t_ground + 2e-3 {
            assert_eq!(m.pos_ned_m[2], 0.0, "fell through the ground");
            assert_eq!(m.vel_ned_mps, [0.0; 3]);
            assert!(m.landed);
        }
    }
    let t_land = landed_at.expect("never landed");
    assert!(
        (t_land - t_ground).abs() <= 1.5e-3,
        "landed at {t_land}, expected {t_ground}"
    );
    // resting on the ground the accelerometer reads the ground reaction, -g on body z
    assert!((sim.truth().specific_force_frd_mps2[2] + g).abs() < 1e-9);
}

/// The paper's body at `mass_kg`, g 9.8, no drag or damping, ideal motors,
/// `prop_disc_area_m2` of rotor disc.
fn body(mass_kg: f64, prop_disc_area_m2: f64) -> BodyParams {
    let inertia = Matrix3::from_diagonal(&Vector3::new(0.01, 0.0082, 0.0148));
    BodyParams {
        mass_kg,
        inertia_kgm2: inertia,
        inertia_inv: inertia.try_inverse().unwrap(),
        gravity_mps2: 9.8,
        drag_n_per_mps: 0.0,
        angular_damping_nm_per_radps: 0.0,
        motor_tau_s: None,
        prop_disc_area_m2,
    }
}

fn tumbling_body() -> (BodyParams, BodyState) {
    let p = body(1.121, 0.0);
    let mut s = BodyState::at_rest(Vector3::zeros(), 0.3, 0.0);
    s.omega_frd_radps = Vector3::new(3.0, -5.0, 2.0);
    (p, s)
}

#[test]
fn quaternion_norm_and_torque_free_angular_momentum_are_conserved() {
    let (p, mut s) = tumbling_body();
    let u = StepInput {
        thrust_cmd_n: 0.0,
        torque_cmd_frd_nm: Vector3::zeros(),
        wind_ned_mps: Vector3::zeros(),
    };
    let h_ned = |s: &BodyState| s.attitude() * (p.inertia_kgm2 * s.omega_frd_radps);
    let energy = |s: &BodyState| 0.5 * s.omega_frd_radps.dot(&(p.inertia_kgm2 * s.omega_frd_radps));
    let h0 = h_ned(&s);
    let e0 = energy(&s);
    let mut max_norm_err: f64 = 0.0;
    for _ in 0..10_000 {
        max_norm_err =
            max_norm_err.max((plant::rk4_quat_norm_after_step(&p, &s, &u, 1e-3) - 1.0).abs());
        s = plant::rk4_step(&p, &s, &u, 1e-3);
        plant::normalise(&mut s);
    }
    assert!(max_norm_err < 1e-10, "RK4 step moved |q| by {max_norm_err}");
    let h = h_ned(&s);
    assert!(
        (h - h0).norm() / h0.norm() < 1e-8,
        "angular momentum {h0} -> {h}"
    );
    assert!((energy(&s) - e0).abs() / e0 < 1e-8);
    // the body really tumbled (the rates rotated), so the check is not vacuous
    assert!((s.omega_frd_radps - Vector3::new(3.0, -5.0, 2.0)).norm() > 1.0);
}

#[test]
fn spin_about_a_principal_axis_matches_the_exponential() {
    // ω constant about body z: q(t) = q0 ⊗ exp(ω t / 2), i.e. yaw grows by ω t (clockwise from north).
    let (p, mut s) = tumbling_body();
    s.omega_frd_radps = Vector3::new(0.0, 0.0, 1.5);
    let u = StepInput {
        thrust_cmd_n: 0.0,
        torque_cmd_frd_nm: Vector3::zeros(),
        wind_ned_mps: Vector3::zeros(),
    };
    for _ in 0..1000 {
        s = plant::rk4_step(&p, &s, &u, 1e-3);
        plant::normalise(&mut s);
    }
    let (_, _, yaw) = s.attitude().euler_angles();
    assert!((yaw - (0.3 + 1.5)).abs() < 1e-9, "yaw {yaw}");
}

#[test]
fn nose_down_accelerates_north_and_right_roll_east() {
    let sc = paper();
    for (roll, pitch, dir) in [(0.0, -0.1, 0usize), (0.1, 0.0, 1usize)] {
        let mut sim = Sim::new(&sc, 0);
        let hover = sim.hover_thrust_norm();
        sim.set_attitude_target(target(roll, pitch, 0.0, hover / (0.1f64).cos()));
        for _ in 0..3000 {
            sim.step();
        }
        let m = sim.truth();
        let (r, pt, _) = euler(m.q_ned_frd);
        assert!(
            (r - roll).abs() < 2e-3 && (pt - pitch).abs() < 2e-3,
            "attitude {r} {pt}"
        );
        let v = m.vel_ned_mps;
        let other = 1 - dir;
        assert!(v[dir] > 1.5, "dir {dir}: velocity {v:?}");
        assert!(v[other].abs() < 0.05, "dir {dir}: velocity {v:?}");
        assert!(v[2].abs() < 0.05, "dir {dir}: climbed or sank {v:?}");
        // steady tilt: horizontal acceleration g tan(0.1)
        assert!((m.specific_force_frd_mps2[2] + 9.8 / 0.1f64.cos()).abs() < 1e-3);
    }
}

/// Overdamped second-order step response error (from rest): e(t) / e(0).
fn predicted_error(p1: f64, p2: f64, t: f64) -> f64 {
    (p2 * (-p1 * t).exp() - p1 * (-p2 * t).exp()) / (p2 - p1)
}

#[test]
fn attitude_loop_settles_in_the_time_its_gains_predict() {
    let sc = paper();
    let (kp, kd) = (sc.attitude_control.kp, sc.attitude_control.kd);
    let step = 0.05;
    for axis in 0..2 {
        let j = sc.vehicle.inertia_diag_kgm2[axis];
        // j θ'' = -kp θ/2 - kd θ': poles of s^2 + (kd/j) s + kp/(2j)
        let a = kd / j;
        let b = kp / (2.0 * j);
        let disc = (a * a - 4.0 * b).sqrt();
        let (p1, p2) = ((a - disc) / 2.0, (a + disc) / 2.0);
        let mut t_settle = 0.0;
        while predicted_error(p1, p2, t_settle) > 0.02 {
            t_settle += 1e-4;
        }
        let mut sim = Sim::new(&sc, 0);
        let hover = sim.hover_thrust_norm();
        let (r, p) = if axis == 0 { (step, 0.0) } else { (0.0, step) };
        sim.set_attitude_target(target(r, p, 0.0, hover));
        let mut settled_at = None;
        for k in 1..=3000u32 {
            sim.step();
            let t = k as f64 * 1e-3;
            let (roll, pitch, _) = euler(sim.truth().q_ned_frd);
            let angle = if axis == 0 { roll } else { pitch };
            let err = (step - angle) / step;
            assert!(
                (err - predicted_error(p1, p2, t)).abs() < 0.01,
                "axis {axis} t {t}: error {err} vs predicted {}",
                predicted_error(p1, p2, t)
            );
            if err.abs() > 0.02 {
                settled_at = None;
            } else if settled_at.is_none() {
                settled_at = Some(t);
            }
        }
        let ts = settled_at.expect("never settled");
        assert!(
            (ts - t_settle).abs() < 0.02,
            "axis {axis}: settled {ts} s, gains predict {t_settle} s"
        );
    }
}

#[test]
fn body_rate_feed_forward_is_tracked() {
    // A constant yaw-rate target with the matching moving attitude is followed
    // with a smaller lag than without the feed-forward.
    let sc = paper();
    let rate = 0.5;
    let mut lag = [0.0; 2];
    for (i, ff) in [false, true].into_iter().enumerate() {
        let mut sim = Sim::new(&sc, 0);
        let hover = sim.hover_thrust_norm();
        for k in 0..4000u32 {
            let t = k as f64 * 1e-3;
            let mut tg = target(0.0, 0.0, rate * t, hover);
            if ff {
                tg.body_rates_frd_radps = Some([0.0, 0.0, rate]);
            }
            sim.set_attitude_target(tg);
            sim.step();
        }
        let (_, _, yaw) = euler(sim.truth().q_ned_frd);
        lag[i] = rate * 4.0 - yaw;
    }
    assert!(lag[0] > 0.01, "no-feed-forward lag {}", lag[0]);
    assert!(
        lag[1].abs() < 0.1 * lag[0],
        "feed-forward lag {} vs {}",
        lag[1],
        lag[0]
    );
}

#[test]
fn invalid_targets_are_refused() {
    let mut sim = Sim::new(&paper(), 0);
    let before = sim.attitude_target();
    for bad in [
        AttitudeTarget {
            q_ned_frd: [f64::NAN, 0.0, 0.0, 0.0],
            ..before
        },
        AttitudeTarget {
            q_ned_frd: [0.9, 0.0, 0.0, 0.0],
            ..before
        },
        AttitudeTarget {
            thrust_norm: f64::NAN,
            ..before
        },
        AttitudeTarget {
            body_rates_frd_radps: Some([f64::INFINITY, 0.0, 0.0]),
            ..before
        },
    ] {
        sim.set_attitude_target(bad);
    }
    assert_eq!(sim.rejected_targets(), 4);
    assert_eq!(sim.attitude_target(), before);
}

#[test]
fn clone_flies_identically_and_displace_moves_only_position() {
    let mut a = Sim::new(&paper(), 7);
    let mut b = a.clone();
    for _ in 0..500 {
        a.step();
        b.step();
    }
    assert_eq!(a.truth(), b.truth());
    b.displace([1.0, -2.0, -0.25]);
    let (ta, tb) = (a.truth(), b.truth());
    assert_eq!(tb.pos_ned_m[0] - ta.pos_ned_m[0], 1.0);
    assert_eq!(tb.pos_ned_m[1] - ta.pos_ned_m[1], -2.0);
    assert_eq!(tb.pos_ned_m[2] - ta.pos_ned_m[2], -0.25);
    assert_eq!(ta.vel_ned_mps, tb.vel_ned_mps);
    assert_eq!(ta.q_ned_frd, tb.q_ned_frd);
}

#[test]
fn thrust_curve_factor_bends_the_thrust_model_and_moves_mpc_thr_hover() {
    let yaml = "vehicle: {thrust_curve_factor: 0.6}\ninitial: {airborne: true, position_ned_m: [0, 0, -10]}\n";
    let sc = Scenario::from_yaml_str(yaml).unwrap();
    let v = &sc.vehicle;
    // (1 - f) u + f u^2 at u = 0.5: 0.2 + 0.15
    assert!((v.thrust_n(0.5) - 0.35 * 22.0).abs() < 1e-12);
    assert!((v.thrust_n(1.0) - 22.0).abs() < 1e-12);
    assert!((v.thrust_norm_for(v.thrust_n(0.37)) - 0.37).abs() < 1e-12);
    let hover = sc.hover_thrust_norm();
    assert!((v.thrust_n(hover) - 1.121 * 9.8).abs() < 1e-9);
    assert!(
        hover > 1.121 * 9.8 / 22.0,
        "a bent curve needs more command to hover"
    );
    let mut sim = Sim::new(&sc, 0);
    for _ in 0..3000 {
        sim.step();
    }
    assert!(
        (sim.truth().pos_ned_m[2] + 10.0).abs() < 1e-9,
        "hover at MPC_THR_HOVER holds"
    );
}

/// Momentum theory beside ArduPilot's motor model: a 1.1 kg vehicle's 10.8 N
/// on 0.2 m^2 of disc has a hover induced velocity of sqrt(10.78 / 0.49) =
/// 4.69 m/s; air into the discs at 2 m/s costs 2 / 9.38 = 21.3 % of the
/// thrust, air out of them nothing, and at twice v_h the thrust is gone.
#[test]
fn air_into_the_rotor_discs_costs_thrust_and_air_out_of_them_gives_none() {
    let t = 1.1 * 9.8;
    let v_h = (t / (2.0 * plant::AIR_DENSITY_KGPM3 * 0.2_f64)).sqrt();
    assert!((v_h - 4.690).abs() < 1e-3, "{v_h}");
    let f = plant::inflow_thrust_factor(t, 2.0, 0.2);
    assert!((f - (1.0 - 2.0 / (2.0 * v_h))).abs() < 1e-12, "{f}");
    assert!((f - 0.787).abs() < 1e-3, "{f}");
    assert_eq!(plant::inflow_thrust_factor(t, -2.0, 0.2), 1.0);
    assert_eq!(plant::inflow_thrust_factor(t, 3.0 * v_h, 0.2), 0.0);
    assert_eq!(plant::inflow_thrust_factor(t, 2.0, 0.0), 1.0);

    // In the plant: level, hovering thrust, a 2 m/s downdraft (air moving
    // down, +z NED) is air into the discs: the body accelerates down by the
    // lost thrust over the mass. An updraft only adds drag.
    let p = body(1.1, 0.2);
    let s = BodyState::at_rest(Vector3::new(0.0, 0.0, -5.0), 0.0, t);
    let input = |w_down: f64| StepInput {
        thrust_cmd_n: t,
        torque_cmd_frd_nm: Vector3::zeros(),
        wind_ned_mps: Vector3::new(0.0, 0.0, w_down),
    };
    let down = plant::accel_ned(&p, &s, &input(2.0));
    assert!((down.z - (1.0 - f) * t / 1.1).abs() < 1e-9, "{down}");
    let up = plant::accel_ned(&p, &s, &input(-2.0));
    assert!(up.z.abs() < 1e-9, "{up}");
    // Nose down 30 deg into a 6 m/s headwind from the north: the air meets
    // the discs from above at 6 sin 30 = 3 m/s.
    let mut tilted = s;
    tilted.q_ned_frd =
        *UnitQuaternion::from_euler_angles(0.0, -30f64.to_radians(), 0.0).quaternion();
    let u = StepInput {
        thrust_cmd_n: t,
        torque_cmd_frd_nm: Vector3::zeros(),
        wind_ned_mps: Vector3::new(-6.0, 0.0, 0.0),
    };
    let a = plant::accel_ned(&p, &tilted, &u);
    let f3 = plant::inflow_thrust_factor(t, 3.0, 0.2);
    let thrust_up = -(a.z - 9.8) * 1.1;
    let expected = t * f3 * 30f64.to_radians().cos();
    assert!(
        (thrust_up - expected).abs() < 1e-9,
        "{thrust_up} vs {expected}"
    );
}

/// ArduPilot's turbulence (`SIM_WIND_TURB` 2 m/s) in the SITL: the vertical
/// air speed has the set standard deviation and the 41 ms correlation time,
/// the horizontal one too, in no preferred direction, whatever the physics
/// rate; the same seed flies the same air.
#[test]
fn turbulence_has_ardupilots_spread_and_correlation_time() {
    for rate_hz in [1000.0, 400.0] {
        let mut sc = paper();
        sc.physics.rate_hz = rate_hz;
        sc.wind.turbulence_mps = 2.0;
        let mut sim = Sim::new(&sc, 7);
        let n = (120.0 * rate_hz) as usize;
        let mut w: Vec<Vector3<f64>> = Vec::with_capacity(n);
        for _ in 0..n {
            sim.step();
            w.push(sim.wind_ned_mps());
        }
        let var = |f: &dyn Fn(&Vector3<f64>) -> f64| {
            w.iter().map(|v| f(v).powi(2)).sum::<f64>() / n as f64
        };
        let sd_down = var(&|v| v.z).sqrt();
        let sd_horizontal = var(&|v| v.x.hypot(v.y)).sqrt();
        assert!(
            (sd_down - 2.0).abs() < 0.1,
            "{rate_hz} Hz: vertical sd {sd_down}"
        );
        assert!(
            (sd_horizontal - 2.0).abs() < 0.1,
            "{rate_hz} Hz: horizontal sd {sd_horizontal}"
        );
        let (sn, se) = (var(&|v| v.x).sqrt(), var(&|v| v.y).sqrt());
        assert!(
            (sn - se).abs() < 0.1 && (sn - 2f64.sqrt()).abs() < 0.1,
            "{sn} {se}"
        );
        // Autocorrelation of the vertical speed one correlation time apart: e^-1.
        let lag = (0.041_25 * rate_hz).round() as usize;
        let c = (0..n - lag).map(|i| w[i].z * w[i + lag].z).sum::<f64>() / (n - lag) as f64;
        let rho = c / (sd_down * sd_down);
        let expected = (-(lag as f64 / rate_hz) / 0.041_25).exp();
        assert!(
            (rho - expected).abs() < 0.05,
            "{rate_hz} Hz: rho {rho} vs {expected}"
        );
    }
    let mut sc = paper();
    sc.wind.turbulence_mps = 1.0;
    let (mut a, mut b) = (Sim::new(&sc, 3), Sim::new(&sc, 3));
    for _ in 0..1000 {
        a.step();
        b.step();
    }
    let mut c = Sim::new(&sc, 4);
    for _ in 0..1000 {
        c.step();
    }
    assert_eq!(a.wind_ned_mps(), b.wind_ned_mps());
    assert_ne!(a.wind_ned_mps(), c.wind_ned_mps());
}

/// ArduCopter's wind profile (`SIM_WIND_T` 0, its default): a 6 m/s wind
/// set for 60 m blows sqrt(3 / 60) x 6 = 1.34 m/s at 3 m, in the same
/// direction, and in full from 60 m up; uniform is the same everywhere.
#[test]
fn the_square_root_profile_weakens_the_wind_near_the_ground_as_ardupilot_does() {
    use irl_sitl::scenario::WindProfile;
    let p = WindProfile::SquareRoot {
        full_altitude_m: 60.0,
    };
    assert!((p.speed_at(6.0, 3.0) - 6.0 * (0.05f64).sqrt()).abs() < 1e-12);
    assert_eq!(p.speed_at(6.0, 80.0), 6.0);
    assert_eq!(p.speed_at(6.0, -1.0), 0.0);
    let lin = WindProfile::Linear {
        full_altitude_m: 60.0,
        coef_mps_per_m: 0.01,
    };
    assert!((lin.speed_at(6.0, 10.0) - 5.5).abs() < 1e-12);
    assert_eq!(WindProfile::Uniform.speed_at(6.0, 3.0), 6.0);
    let mut sc = paper();
    sc.wind.constant_ned_mps = [-4.243, -4.243, 0.0];
    sc.wind.profile = p;
    sc.initial.position_ned_m = [0.0, 0.0, -3.0];
    let sim = Sim::new(&sc, 0);
    let w = sim.wind_ned_mps();
    let full = 4.243f64.hypot(4.243);
    assert!((w.x.hypot(w.y) - full * 0.05f64.sqrt()).abs() < 1e-9, "{w}");
    assert!((w.x - w.y).abs() < 1e-12 && w.x < 0.0, "{w}");
}

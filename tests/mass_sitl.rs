//! The mass estimator and the change detector against the bundled SITL plant
//! (`irl_sitl::Sim`: rigid body, inner attitude loop, motors, drag, wind,
//! noise, timed payload events), flown by a simple position-holding PD in
//! this test that uses the estimated hover thrust, at a 50 Hz state rate.
//!
//! `cargo test -p irl-pilot --release --test mass_sitl -- --nocapture` prints
//! the measured numbers.

use irl_pilot::change_detect::{MassChangeConfig, MassChangeDetector, MassChangeEvent};
use irl_pilot::mass::{MassEstimator, MassEstimatorConfig};
use irl_pilot::thrust::ThrustResponse;

/// The common 50 ms motor lag (mismatched with the SITL's ideal motors).
const MOTOR_LAG: ThrustResponse = ThrustResponse {
    delay_s: 0.0,
    time_constant_s: 0.05,
};
use irl_sitl::{AttitudeTarget, Scenario, Sim};
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

const RATE_HZ: f64 = 50.0;

struct Flight {
    t_s: Vec<f64>,
    mass_true: Vec<f64>,
    mass_est: Vec<f64>,
    events: Vec<MassChangeEvent>,
    max_pos_err_m: f64,
    estimator_steps: u64,
}

/// Attitude whose body z (FRD, down) is opposite to the wanted specific
/// force, heading north.
fn attitude_for(f_ned: &Vector3<f64>) -> UnitQuaternion<f64> {
    let z_b = -f_ned.normalize();
    let y_b = z_b.cross(&Vector3::x()).normalize();
    let x_b = y_b.cross(&z_b);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_b, y_b, z_b]));
    UnitQuaternion::from_rotation_matrix(&r)
}

/// `mass_steps`: (time s, mass as a multiple of nominal) applied with
/// `Sim::set_mass_kg`, in addition to the scenario's own events.
fn fly(
    path: &str,
    duration_s: f64,
    seed: u64,
    mass_steps: &[(f64, f64)],
    est_cfg: &MassEstimatorConfig,
    thrust: &ThrustResponse,
) -> Flight {
    // "<file>#no-vertical-gusts": the same scenario with the vertical gust off.
    let text = if path.ends_with("#no-vertical-gusts") {
        let t = std::fs::read_to_string(path.trim_end_matches("#no-vertical-gusts")).unwrap();
        let t2 = t.replace(
            "sigma_ned_mps: [0.3, 0.3, 0.1]",
            "sigma_ned_mps: [0.3, 0.3, 0.0]",
        );
        assert_ne!(t, t2, "vertical gust line not found");
        t2
    } else {
        std::fs::read_to_string(path).unwrap()
    };
    let scenario = Scenario::from_yaml_str(&text).unwrap();
    let mut sim = Sim::new(&scenario, seed);
    let g = scenario.vehicle.gravity_mps2;
    let m_nom = scenario.vehicle.mass_kg;
    let mut est = MassEstimator::new(est_cfg, thrust, m_nom, sim.hover_thrust_norm(), g).unwrap();
    let mut det = MassChangeDetector::new(&MassChangeConfig::default()).unwrap();
    let steps_per_tick = (1e6 / RATE_HZ / sim.dt_us() as f64).round() as u64;
    let p_ref = Vector3::from(scenario.initial.position_ned_m);
    let mut thrust_cmd = sim.attitude_target().thrust_norm;
    let mut fl = Flight {
        t_s: vec![],
        mass_true: vec![],
        mass_est: vec![],
        events: vec![],
        max_pos_err_m: 0.0,
        estimator_steps: 0,
    };
    let n_ticks = (duration_s * RATE_HZ) as u64;
    for _ in 0..n_ticks {
        for _ in 0..steps_per_tick {
            sim.step();
            let t = sim.time_us() as f64 * 1e-6;
            for &(ts, scale) in mass_steps {
                if (t - ts).abs() * 1e6 < 0.5 * sim.dt_us() as f64 {
                    sim.set_mass_kg(m_nom * scale);
                }
            }
        }
        let m = sim.measure();
        let [w, x, y, z] = m.q_ned_frd;
        let q = UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z));
        let pos = Vector3::from(m.pos_ned_m);
        let vel = Vector3::from(m.vel_ned_mps);
        let u = est.update(
            m.time_us,
            thrust_cmd,
            q,
            Some(Vector3::from(m.specific_force_frd_mps2)),
            vel,
            !m.landed,
        );
        if let Some(e) = det.update(&u) {
            fl.events.push(e);
        }
        let t = m.time_us as f64 * 1e-6;
        fl.t_s.push(t);
        fl.mass_true.push(sim.mass_kg());
        fl.mass_est.push(u.mass_kg);
        if t > 5.0 {
            fl.max_pos_err_m = fl.max_pos_err_m.max((sim.truth_pos() - p_ref).norm());
        }
        // Position PD (per axis: x'' = -x - 1.8 x' scaled), gravity with the
        // estimated hover thrust as the mass model.
        let a_cmd = -(pos - p_ref) * 1.0 - vel * 1.8;
        let f_ned = a_cmd - Vector3::new(0.0, 0.0, g);
        let q_cmd = attitude_for(&f_ned);
        thrust_cmd = (u.hover_thrust_norm * f_ned.norm() / g).clamp(0.0, 1.0);
        sim.set_attitude_target(AttitudeTarget {
            q_ned_frd: [q_cmd.w, q_cmd.i, q_cmd.j, q_cmd.k],
            body_rates_frd_radps: None,
            thrust_norm: thrust_cmd,
        });
    }
    fl.estimator_steps = est.stats().steps;
    fl
}

trait TruthPos {
    fn truth_pos(&self) -> Vector3<f64>;
}

impl TruthPos for Sim {
    fn truth_pos(&self) -> Vector3<f64> {
        Vector3::from(self.truth().pos_ned_m)
    }
}

fn rel_err(fl: &Flight, j: usize) -> f64 {
    (fl.mass_est[j] - fl.mass_true[j]) / fl.mass_true[j]
}

/// payload.yaml: +30 % at 150 s, nominal at 300 s, ideal motors, no noise.
/// With the motor model matching the plant (`time_constant_s: 0`) the
/// estimator's model is exact, so the estimate must be exact too (a frame,
/// sign or thrust-model error fails this); with the default 0.05 s lag model
/// (mismatched) it must still make the 5 s target.
#[test]
fn payload_scenario_steps_are_tracked_within_5s() {
    let matched = ThrustResponse {
        delay_s: 0.0,
        time_constant_s: 0.0,
    };
    for (label, thrust, limit_s, settled_limit) in [
        ("matched motor model", matched, 1.0, 0.001),
        ("0.05 s motor model", MOTOR_LAG, 5.0, 0.02),
    ] {
        let fl = fly(
            "sitl/scenarios/payload.yaml",
            340.0,
            1,
            &[],
            &MassEstimatorConfig::default(),
            &thrust,
        );
        let steps = [(150.0, 1.3), (300.0, 1.0)];
        for ((ts, _), (t2, settled)) in steps.iter().zip(step_metrics(&fl, &steps, 340.0)) {
            eprintln!(
                "payload.yaml, {label}: step at {ts} s: within 2 % after {t2:.2} s, settled max error {:.3} %",
                settled * 100.0
            );
            assert!(t2 < limit_s, "{label}: step at {ts}: {t2:.2} s to 2 %");
            assert!(settled < settled_limit, "{label}: settled {settled}");
        }
        let before = (0..fl.t_s.len()).filter(|&j| fl.t_s[j] > 5.0 && fl.t_s[j] < 150.0);
        let max_before = before.map(|j| rel_err(&fl, j).abs()).fold(0.0, f64::max);
        eprintln!(
            "payload.yaml, {label}: error before the step max {:.3} %, detector events (s, rel) {:?}",
            max_before * 100.0,
            fl.events
                .iter()
                .map(|e| (e.time_us as f64 * 1e-6, e.rel_change))
                .collect::<Vec<_>>()
        );
        assert!(max_before < 0.001);
        assert_eq!(fl.events.len(), 2, "{:?}", fl.events);
        let t0 = fl.events[0].time_us as f64 * 1e-6;
        let t1 = fl.events[1].time_us as f64 * 1e-6;
        assert!(t0 > 150.0 && t0 < 155.0 && (fl.events[0].rel_change - 0.3).abs() < 0.03);
        assert!(t1 > 300.0 && t1 < 305.0 && (fl.events[1].rel_change + 0.2308).abs() < 0.03);
    }
}

#[test]
fn no_false_alarms_in_realistic_and_gusts_scenarios() {
    let runs = [
        ("sitl/scenarios/realistic.yaml", 1),
        ("sitl/scenarios/realistic.yaml", 2),
        ("sitl/scenarios/gusts.yaml", 1),
        ("sitl/scenarios/gusts.yaml", 2),
        ("sitl/scenarios/gusts.yaml", 3),
    ];
    for (path, seed) in runs {
        let fl = fly(
            path,
            300.0,
            seed,
            &[],
            &MassEstimatorConfig::default(),
            &MOTOR_LAG,
        );
        let errs: Vec<f64> = (0..fl.t_s.len())
            .filter(|&j| fl.t_s[j] > 10.0)
            .map(|j| rel_err(&fl, j))
            .collect();
        let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
        let max = errs.iter().map(|e| e.abs()).fold(0.0, f64::max);
        eprintln!(
            "{path} seed {seed}: 300 s, detector events {}, estimator re-inits {}, mass error rms {:.2} % max {:.2} %, max position error {:.2} m",
            fl.events.len(),
            fl.estimator_steps,
            rms * 100.0,
            max * 100.0,
            fl.max_pos_err_m
        );
        assert!(fl.events.is_empty(), "{path}: {:?}", fl.events);
        assert!(rms < 0.02, "{path}: rms {:.2} %", rms * 100.0);
    }
}

/// Step metrics: per step, time to stay within 2 % and the settled max error.
fn step_metrics(fl: &Flight, steps: &[(f64, f64)], end_s: f64) -> Vec<(f64, f64)> {
    let mut out = vec![];
    for (i, &(ts, _)) in steps.iter().enumerate() {
        let tn = steps.get(i + 1).map_or(end_s, |s| s.0);
        let idx: Vec<usize> = (0..fl.t_s.len())
            .filter(|&j| fl.t_s[j] > ts && fl.t_s[j] < tn)
            .collect();
        let last_bad = idx
            .iter()
            .rev()
            .find(|&&j| rel_err(fl, j).abs() > 0.02)
            .map(|&j| fl.t_s[j]);
        let t2 = last_bad.map_or(0.0, |tb| tb - ts + 1.0 / RATE_HZ);
        let settled = idx
            .iter()
            .filter(|&&j| fl.t_s[j] > ts + 5.0)
            .map(|&j| rel_err(fl, j).abs())
            .fold(0.0, f64::max);
        out.push((t2, settled));
    }
    out
}

/// Payload steps of +30 % and -30 % in the noisy, windy scenarios, over
/// several seeds. Vertical gusts are forces the accelerometer cannot tell
/// from mass (realistic.yaml: 0.1 m/s vertical gusts x 1.1 N/(m/s) drag =
/// 0.11 N, 1.4 % of the light vehicle's weight, 2 s correlation), so the
/// time to 2 % is a distribution, reported in full.
#[test]
fn steps_in_realistic_and_gusts_scenarios() {
    let steps = [(60.0, 1.3), (120.0, 1.0), (180.0, 0.7), (240.0, 1.0)];
    // (scenario, seeds, fraction of steps within 2 % in 5 s, largest settled
    // error from 5 s after a step on). In gusts.yaml the vertical gust force
    // is indistinguishable from mass over a few seconds, so fewer steps make
    // 5 s there; every step must still be reported and the estimate settle.
    for (path, seeds, min_fraction_5s, settled_bound) in [
        ("sitl/scenarios/realistic.yaml", 1..=8u64, 0.85, 0.03),
        (
            "sitl/scenarios/realistic.yaml#no-vertical-gusts",
            1..=4u64,
            1.0,
            0.01,
        ),
        ("sitl/scenarios/gusts.yaml", 1..=4u64, 0.25, 0.07),
    ] {
        let mut times = vec![];
        let mut settled_max: f64 = 0.0;
        let mut late_or_missing = 0;
        let mut extra = 0;
        for seed in seeds {
            let fl = fly(
                path,
                300.0,
                seed,
                &steps,
                &MassEstimatorConfig::default(),
                &MOTOR_LAG,
            );
            for (t2, settled) in step_metrics(&fl, &steps, 300.0) {
                times.push(t2);
                settled_max = settled_max.max(settled);
            }
            for &(ts, _) in &steps {
                let n = fl
                    .events
                    .iter()
                    .filter(|e| {
                        (e.time_us as f64 * 1e-6) > ts && (e.time_us as f64 * 1e-6) < ts + 5.0
                    })
                    .count();
                if n == 0 {
                    late_or_missing += 1;
                }
            }
            extra += fl.events.len().saturating_sub(steps.len());
        }
        times.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let n = times.len();
        let under5 = times.iter().filter(|&&t| t < 5.0).count();
        eprintln!(
            "{path}: {n} steps of +-30 %: time to 2 % median {:.2} s, 90th pct {:.2} s, max {:.2} s, {under5}/{n} under 5 s; \
             settled (>5 s) max error {:.2} %; detector: {late_or_missing} steps not reported within 5 s, {extra} extra events",
            times[n / 2],
            times[(n * 9) / 10],
            times[n - 1],
            settled_max * 100.0
        );
        assert!(
            under5 as f64 >= min_fraction_5s * n as f64,
            "{path}: {times:?}"
        );
        assert_eq!(late_or_missing, 0, "{path}: a step not reported within 5 s");
        assert_eq!(extra, 0, "{path}: detector events without a step");
        assert!(
            settled_max < settled_bound,
            "{path}: settled error {settled_max}"
        );
        if min_fraction_5s >= 0.85 {
            assert!(times[n - 1] < 10.0, "{path}: {times:?}");
        }
    }
}

//! The mass estimator and the change detector against an independent
//! simulation of the vertical dynamics: a point mass under commanded
//! thrust with first-order motor lag, unmodelled linear drag, a tilt wobble,
//! IMU noise, random vertical gust forces and mass steps, flown by an
//! altitude-holding PD that uses the estimate as its gravity feed-forward
//! (so the commanded thrust carries the information, as in the controller).
//!
//! Run with `--nocapture` to see the measured numbers.

use irl_pilot::change_detect::{MassChangeConfig, MassChangeDetector, MassChangeEvent};
use irl_pilot::mass::{MassEstimator, MassEstimatorConfig};
use irl_pilot::thrust::ThrustResponse;

/// The estimator's thrust model: the common 50 ms motor lag, no delay (the
/// scenarios' true motor lag differs in `motor_lag_mismatch...`).
const MOTOR_MODEL: ThrustResponse = ThrustResponse {
    delay_s: 0.0,
    time_constant_s: 0.05,
};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const G: f64 = 9.81;
const M_NOM: f64 = 1.121;
const TH_NOM: f64 = 0.5;

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    // Box-Muller: rand_distr is not a dependency of this crate.
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[derive(Clone)]
struct Scenario {
    seed: u64,
    rate_hz: f64,
    duration_s: f64,
    /// (time s, mass kg) steps.
    mass_steps: Vec<(f64, f64)>,
    imu_noise_mps2: f64,
    vel_noise_mps: f64,
    pos_noise_m: f64,
    /// Ornstein-Uhlenbeck vertical gust force: std (N), correlation time (s).
    gust_std_n: f64,
    gust_tau_s: f64,
    /// Sharp gust bursts: every `burst_period_s`, `burst_n` for `burst_len_s`.
    burst_n: f64,
    burst_period_s: f64,
    burst_len_s: f64,
    motor_tau_true_s: f64,
    drag_n_per_mps: f64,
    tilt_wobble_deg: f64,
    use_imu: bool,
    estimate_in_loop: bool,
    /// Landed over [t0, t1): held still, motors idle, `airborne = false`.
    ground: Option<(f64, f64)>,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            seed: 1,
            rate_hz: 50.0,
            duration_s: 90.0,
            mass_steps: vec![],
            imu_noise_mps2: 1.0,
            vel_noise_mps: 0.02,
            pos_noise_m: 0.01,
            gust_std_n: 0.1,
            gust_tau_s: 1.0,
            burst_n: 0.0,
            burst_period_s: 20.0,
            burst_len_s: 0.5,
            motor_tau_true_s: 0.05,
            drag_n_per_mps: 0.25,
            tilt_wobble_deg: 5.0,
            use_imu: true,
            estimate_in_loop: true,
            ground: None,
        }
    }
}

struct Trace {
    t_s: Vec<f64>,
    mass_true: Vec<f64>,
    mass_est: Vec<f64>,
    alt_err_m: Vec<f64>,
    events: Vec<MassChangeEvent>,
    estimator_steps: u64,
    estimator_transients: u64,
}

fn run(sc: &Scenario, est_cfg: &MassEstimatorConfig, det_cfg: &MassChangeConfig) -> Trace {
    let mut rng = ChaCha8Rng::seed_from_u64(sc.seed);
    let mut est = MassEstimator::new(est_cfg, &MOTOR_MODEL, M_NOM, TH_NOM, G).unwrap();
    let mut det = MassChangeDetector::new(det_cfg).unwrap();
    let dt = 1e-3;
    let n_phys = (sc.duration_s / dt).round() as u64;
    let ctl_every = (1.0 / (sc.rate_hz * dt)).round() as u64;
    let (mut alt, mut v_up) = (10.0_f64, 0.0_f64);
    let mut mass = M_NOM;
    let mut motor = TH_NOM; // normalised thrust actually produced
    let mut cmd = TH_NOM; // held command
    let mut gust_n = 0.0_f64;
    let mut tr = Trace {
        t_s: vec![],
        mass_true: vec![],
        mass_est: vec![],
        alt_err_m: vec![],
        events: vec![],
        estimator_steps: 0,
        estimator_transients: 0,
    };
    let tilt = |t: f64| {
        let a = sc.tilt_wobble_deg.to_radians();
        UnitQuaternion::from_euler_angles(
            a * (0.7 * t).sin(),
            0.8 * a * (1.1 * t + 1.0).sin(),
            0.3 * t,
        )
    };
    for k in 0..=n_phys {
        let t = k as f64 * dt;
        for &(ts, m) in &sc.mass_steps {
            if (t - ts).abs() < 0.5 * dt {
                mass = m;
            }
        }
        let q = tilt(t);
        let on_ground = sc.ground.is_some_and(|(a, b)| t >= a && t < b);
        let cos_tilt = q.transform_vector(&Vector3::z()).z;
        let burst =
            if sc.burst_n != 0.0 && (t % sc.burst_period_s) > sc.burst_period_s - sc.burst_len_s {
                sc.burst_n
                    * if ((t / sc.burst_period_s) as u64) % 2 == 0 {
                        1.0
                    } else {
                        -1.0
                    }
            } else {
                0.0
            };
        let thrust_n = motor * M_NOM * G / TH_NOM;
        let ext_up_n = gust_n + burst - sc.drag_n_per_mps * v_up;

        if k % ctl_every == 0 {
            // Sample, estimate, control.
            let time_us = (t * 1e6).round() as u64;
            // Horizontal thrust components are balanced in this 1-D model by
            // the (unmodelled) horizontal dynamics; the IMU sees the full thrust.
            let f_frd_thrust = Vector3::new(0.0, 0.0, -thrust_n / mass);
            let f_ext_frd = q.inverse_transform_vector(&Vector3::new(0.0, 0.0, -ext_up_n / mass));
            let noise =
                Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * sc.imu_noise_mps2;
            let f_meas = f_frd_thrust + f_ext_frd + noise;
            let v_meas = v_up + sc.vel_noise_mps * gauss(&mut rng);
            let alt_meas = alt + sc.pos_noise_m * gauss(&mut rng);
            let vel_ned = Vector3::new(0.0, 0.0, -v_meas);
            let u = est.update(
                time_us,
                cmd,
                q,
                if sc.use_imu { Some(f_meas) } else { None },
                vel_ned,
                !on_ground,
            );
            if let Some(e) = det.update(&u) {
                tr.events.push(e);
            }
            tr.t_s.push(t);
            tr.mass_true.push(mass);
            tr.mass_est.push(u.mass_kg);
            tr.alt_err_m.push(alt - 10.0);
            let ht = if sc.estimate_in_loop {
                u.hover_thrust_norm
            } else {
                TH_NOM
            };
            let a_cmd = 4.0 * (10.0 - alt_meas) - 3.2 * v_meas;
            cmd = (ht * (1.0 + a_cmd / G) / cos_tilt).clamp(0.05, 0.95);
            if on_ground {
                cmd = 0.0;
            }
        }
        if on_ground {
            (alt, v_up) = (10.0, 0.0);
            motor += (cmd - motor) * (1.0 - (-dt / sc.motor_tau_true_s).exp());
            continue;
        }

        // Physics step (semi-implicit Euler at 1 kHz is ample for this 1-D plant).
        let a_up = (thrust_n * cos_tilt + ext_up_n) / mass - G;
        v_up += a_up * dt;
        alt += v_up * dt;
        motor += (cmd - motor) * (1.0 - (-dt / sc.motor_tau_true_s).exp());
        gust_n += -gust_n / sc.gust_tau_s * dt
            + sc.gust_std_n * (2.0 * dt / sc.gust_tau_s).sqrt() * gauss(&mut rng);
    }
    tr.estimator_steps = est.stats().steps;
    tr.estimator_transients = est.stats().transients;
    tr
}

/// Per step: (time to stay within 2 %, RMS and max relative error from 5 s
/// after the step to the next one).
fn step_metrics(tr: &Trace, sc: &Scenario) -> Vec<(f64, f64, f64)> {
    let mut out = vec![];
    for (i, &(ts, _)) in sc.mass_steps.iter().enumerate() {
        let tn = sc.mass_steps.get(i + 1).map_or(sc.duration_s, |s| s.0);
        let idx: Vec<usize> = (0..tr.t_s.len())
            .filter(|&j| tr.t_s[j] >= ts && tr.t_s[j] < tn)
            .collect();
        let rel = |j: usize| (tr.mass_est[j] - tr.mass_true[j]).abs() / tr.mass_true[j];
        let last_bad = idx
            .iter()
            .rev()
            .find(|&&j| rel(j) > 0.02)
            .map(|&j| tr.t_s[j]);
        let t2 = last_bad.map_or(0.0, |tb| tb - ts + 1.0 / sc.rate_hz);
        let settled: Vec<f64> = idx
            .iter()
            .filter(|&&j| tr.t_s[j] >= ts + 5.0)
            .map(|&j| rel(j))
            .collect();
        let rms = (settled.iter().map(|e| e * e).sum::<f64>() / settled.len() as f64).sqrt();
        let max = settled.iter().cloned().fold(0.0, f64::max);
        out.push((t2, rms, max));
    }
    out
}

fn payload_timeline(up: bool) -> Vec<(f64, f64)> {
    let f = if up { 1.3 } else { 0.7 };
    vec![(0.0, M_NOM), (30.0, M_NOM * f), (60.0, M_NOM)]
}

/// Runs one scenario, checks the detector (each step reported once, right
/// sign, within 5 s) and returns per step (time to stay within 2 %, settled
/// max error from 5 s after the step).
fn check_steps(label: &str, sc: &Scenario, est_cfg: &MassEstimatorConfig) -> Vec<(f64, f64)> {
    let tr = run(sc, est_cfg, &MassChangeConfig::default());
    let m = step_metrics(&tr, sc);
    let mut out = vec![];
    for (i, (t2, rms, max)) in m.iter().enumerate().skip(1) {
        eprintln!(
            "{label} seed {} {:>3} Hz imu {:.1}: step {i}: within 2 % after {t2:.2} s, settled rms {:.2} % max {:.2} %",
            sc.seed,
            sc.rate_hz,
            sc.imu_noise_mps2,
            rms * 100.0,
            max * 100.0
        );
        out.push((*t2, *max));
    }
    // The detector reports each step once, with the right sign, within 5 s.
    let steps = &sc.mass_steps[1..];
    assert_eq!(
        tr.events.len(),
        steps.len(),
        "{label}: events {:?}",
        tr.events
    );
    for (e, w) in tr.events.iter().zip(steps.windows(1).enumerate()) {
        let (i, s) = w;
        let (ts, m_new) = s[0];
        let m_old = sc.mass_steps[i].1;
        let t_ev = e.time_us as f64 * 1e-6;
        assert!(
            t_ev > ts && t_ev < ts + 5.0,
            "{label}: event at {t_ev} for step at {ts}"
        );
        assert_eq!(
            e.rel_change > 0.0,
            m_new > m_old,
            "{label}: wrong sign {e:?}"
        );
        assert!(((e.mass_kg - m_new) / m_new).abs() < 0.05, "{label}: {e:?}");
    }
    out
}

/// Summarise and check a set of steps: at least `min_fraction` within 2 %
/// in under 5 s, all within 10 s, settled error always under `settled_max`.
fn check_distribution(label: &str, res: &[(f64, f64)], min_fraction: f64, settled_max: f64) {
    let mut t: Vec<f64> = res.iter().map(|r| r.0).collect();
    t.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let n = t.len();
    let under5 = t.iter().filter(|&&x| x < 5.0).count();
    let settled = res.iter().map(|r| r.1).fold(0.0, f64::max);
    eprintln!(
        "SUMMARY {label}: {n} steps, time to 2 % median {:.2} s, 90th pct {:.2} s, max {:.2} s, {under5}/{n} under 5 s, settled max {:.2} %",
        t[n / 2],
        t[(9 * n) / 10],
        t[n - 1],
        settled * 100.0
    );
    assert!(under5 as f64 >= min_fraction * n as f64, "{label}: {t:?}");
    assert!(t[n - 1] < 10.0, "{label}: {t:?}");
    assert!(settled < settled_max, "{label}: settled {settled}");
}

#[test]
fn imu_path_tracks_30pct_steps_up_and_down_within_5s() {
    let cfg = MassEstimatorConfig::default();
    let mut all = vec![];
    for &rate_hz in &[30.0, 50.0, 100.0] {
        for &imu_noise_mps2 in &[0.5, 1.7] {
            for seed in 1..=4 {
                for up in [true, false] {
                    let sc = Scenario {
                        seed,
                        rate_hz,
                        imu_noise_mps2,
                        mass_steps: payload_timeline(up),
                        ..Default::default()
                    };
                    all.extend(check_steps(if up { "+30%" } else { "-30%" }, &sc, &cfg));
                }
            }
        }
    }
    check_distribution(
        "IMU + velocity, 30/50/100 Hz, IMU noise 0.5/1.7, gusts 0.1 N",
        &all,
        0.9,
        0.03,
    );
}

#[test]
fn velocity_fallback_tracks_30pct_steps_within_5s() {
    let cfg = MassEstimatorConfig::default();
    let mut all = vec![];
    for seed in 1..=4 {
        for up in [true, false] {
            let sc = Scenario {
                seed,
                use_imu: false,
                mass_steps: payload_timeline(up),
                ..Default::default()
            };
            all.extend(check_steps(
                if up { "vel +30%" } else { "vel -30%" },
                &sc,
                &cfg,
            ));
        }
    }
    check_distribution("velocity only, 50 Hz, gusts 0.1 N", &all, 0.9, 0.03);
}

#[test]
fn motor_lag_mismatch_and_fixed_pd_still_converge() {
    let cfg = MassEstimatorConfig::default();
    let mut all = vec![];
    for seed in 1..=3 {
        for &tau in &[0.02, 0.1] {
            let sc = Scenario {
                seed,
                motor_tau_true_s: tau,
                imu_noise_mps2: 1.7,
                mass_steps: payload_timeline(true),
                ..Default::default()
            };
            all.extend(check_steps(&format!("motor tau {tau}"), &sc, &cfg));
        }
        // Estimate not fed back: a plain PD that sags under the payload.
        let sc = Scenario {
            seed,
            estimate_in_loop: false,
            mass_steps: payload_timeline(true),
            ..Default::default()
        };
        all.extend(check_steps("fixed PD", &sc, &cfg));
    }
    check_distribution(
        "motor lag 0.02/0.1 s vs 0.05 s model, and fixed PD",
        &all,
        0.9,
        0.03,
    );
}

#[test]
fn no_false_alarms_over_long_noisy_gusty_flights() {
    let est_cfg = MassEstimatorConfig::default();
    let det_cfg = MassChangeConfig::default();
    let cases = [
        ("noise 1.7 @50 Hz, gusts 0.5 N", 50.0, 1.7, 0.5, 0.0),
        ("noise 0.5 @100 Hz, gusts 0.5 N", 100.0, 0.5, 0.5, 0.0),
        (
            "noise 1.0 @50 Hz, gusts 0.3 N + 1 N bursts",
            50.0,
            1.0,
            0.3,
            1.0,
        ),
    ];
    for (label, rate_hz, imu, gust, burst) in cases {
        let sc = Scenario {
            seed: 7,
            rate_hz,
            duration_s: 600.0,
            imu_noise_mps2: imu,
            gust_std_n: gust,
            burst_n: burst,
            mass_steps: vec![(0.0, M_NOM)],
            ..Default::default()
        };
        let tr = run(&sc, &est_cfg, &det_cfg);
        let rel: Vec<f64> = (0..tr.t_s.len())
            .filter(|&j| tr.t_s[j] > 10.0)
            .map(|j| (tr.mass_est[j] - tr.mass_true[j]) / tr.mass_true[j])
            .collect();
        let rms = (rel.iter().map(|e| e * e).sum::<f64>() / rel.len() as f64).sqrt();
        let max = rel.iter().map(|e| e.abs()).fold(0.0, f64::max);
        eprintln!(
            "{label}: 600 s, detector events {}, estimator re-inits {} (undone as transients {}), error rms {:.2} % max {:.2} %",
            tr.events.len(),
            tr.estimator_steps,
            tr.estimator_transients,
            rms * 100.0,
            max * 100.0
        );
        assert!(
            tr.events.is_empty(),
            "{label}: false alarms {:?}",
            tr.events
        );
        // Gust forces are forces: the estimate follows strong ones for a while
        // (which is what the gravity feed-forward wants); on average it must not.
        assert!(rms < 0.025, "{label}: rms error {:.2} %", rms * 100.0);
    }
}

/// A payload loaded on the ground: nothing is estimated while landed, the
/// covariance re-opens on take-off, the new mass is found within 5 s of it
/// and reported once.
#[test]
fn payload_loaded_on_the_ground_is_found_after_takeoff() {
    let cfg = MassEstimatorConfig::default();
    for seed in 1..=3 {
        let sc = Scenario {
            seed,
            duration_s: 60.0,
            mass_steps: vec![(0.0, M_NOM), (22.0, 1.3 * M_NOM)],
            ground: Some((20.0, 25.0)),
            ..Default::default()
        };
        let tr = run(&sc, &cfg, &MassChangeConfig::default());
        let rel = |j: usize| (tr.mass_est[j] - tr.mass_true[j]).abs() / tr.mass_true[j];
        // While landed the estimate is held at the pre-landing value.
        let landed: Vec<usize> = (0..tr.t_s.len())
            .filter(|&j| tr.t_s[j] >= 20.0 && tr.t_s[j] < 25.0)
            .collect();
        let held = tr.mass_est[landed[0]];
        assert!(landed.iter().all(|&j| tr.mass_est[j] == held));
        let last_bad = (0..tr.t_s.len())
            .filter(|&j| tr.t_s[j] >= 25.0 && rel(j) > 0.02)
            .map(|j| tr.t_s[j])
            .fold(25.0, f64::max);
        eprintln!(
            "ground loading seed {seed}: within 2 % {:.2} s after take-off, events {:?}",
            last_bad - 25.0,
            tr.events
                .iter()
                .map(|e| (e.time_us as f64 * 1e-6, e.rel_change))
                .collect::<Vec<_>>()
        );
        assert!(last_bad - 25.0 < 5.0);
        assert_eq!(tr.events.len(), 1, "{:?}", tr.events);
        let t_ev = tr.events[0].time_us as f64 * 1e-6;
        assert!(t_ev > 25.0 && t_ev < 30.0 && (tr.events[0].rel_change - 0.3).abs() < 0.05);
    }
}

//! Dryden turbulence (`wind.dryden`, MIL-F-8785C low altitude) in the SITL:
//! spread, time scales, spectrum shape, rate independence, determinism.
//! The expected values are computed here from the standard's formulas (in
//! feet), not taken from the model, so a sigma or a scale length off by 2x
//! fails.

use irl_sitl::scenario::DrydenConfig;
use irl_sitl::{Scenario, Sim};
use nalgebra::Vector3;

const FT: f64 = 0.3048;

/// sigma_u (= sigma_v), sigma_w, L_u (= L_v), L_w in SI at `h_m` (>= 10 ft)
/// for W20 `w20`: MIL-F-8785C, h and L in feet.
fn expected(w20: f64, h_m: f64) -> (f64, f64, f64, f64) {
    let h = h_m / FT;
    let sigma_w = 0.1 * w20;
    let k = 0.177 + 0.000823 * h;
    (sigma_w / k.powf(0.4), sigma_w, h / k.powf(1.2) * FT, h * FT)
}

/// The paper vehicle (no drag: the air does not move it) at rest `h_m` up,
/// in a `[12, 16, 0]` m/s (20 m/s) mean wind, Dryden W20 `w20`.
fn scenario(h_m: f64, w20: f64, rate_hz: f64) -> Scenario {
    let mut sc =
        Scenario::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/paper.yaml")).unwrap();
    sc.initial.position_ned_m = [0.0, 0.0, -h_m];
    sc.physics.rate_hz = rate_hz;
    sc.wind.constant_ned_mps = [12.0, 16.0, 0.0];
    sc.wind.dryden = Some(DrydenConfig {
        wind_at_6m_mps: Some(w20),
        ..Default::default()
    });
    sc.validate().unwrap();
    sc
}

/// (u, v, w) sampled at `sample_hz` for `duration_s`: u along the mean wind
/// (0.6, 0.8), v to its right (-0.8, 0.6), w down.
fn record(sc: &Scenario, seed: u64, duration_s: f64, sample_hz: f64) -> Vec<[f64; 3]> {
    let mut sim = Sim::new(sc, seed);
    let every = (sc.physics.rate_hz / sample_hz).round() as usize;
    let n = (duration_s * sample_hz) as usize;
    let z0 = sim.truth().pos_ned_m[2];
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        for _ in 0..every {
            sim.step();
        }
        let d = sim.dryden_ned_mps();
        // The Dryden part is what the air adds to the mean wind.
        let extra = sim.wind_ned_mps() - sim.mean_wind_ned_mps();
        assert!((extra - d).norm() < 1e-12);
        out.push([0.6 * d.x + 0.8 * d.y, -0.8 * d.x + 0.6 * d.y, d.z]);
    }
    let z = sim.truth().pos_ned_m[2];
    assert!((z - z0).abs() < 0.1, "the vehicle drifted {} m", z - z0);
    out
}

fn sd(x: &[[f64; 3]], k: usize) -> f64 {
    (x.iter().map(|v| v[k] * v[k]).sum::<f64>() / x.len() as f64).sqrt()
}

/// Normalised autocorrelation of component `k` at `lag` samples.
fn rho(x: &[[f64; 3]], k: usize, lag: usize) -> f64 {
    let n = x.len() - lag;
    let c = (0..n).map(|i| x[i][k] * x[i + lag][k]).sum::<f64>() / n as f64;
    c / sd(x, k).powi(2)
}

/// Integral time scale of component `k`: the autocorrelation summed to
/// `up_to_s`, s.
fn integral_scale(x: &[[f64; 3]], k: usize, sample_hz: f64, up_to_s: f64) -> f64 {
    let lags = (up_to_s * sample_hz) as usize;
    let r: Vec<f64> = (0..=lags).map(|l| rho(x, k, l)).collect();
    // Trapezoid.
    (r.iter().sum::<f64>() - 0.5 * (r[0] + r[lags])) / sample_hz
}

/// Dryden autocorrelations: first order e^-x, second order (1 - x/2) e^-x,
/// x = V tau / L.
fn rho_first(x: f64) -> f64 {
    (-x).exp()
}
fn rho_second(x: f64) -> f64 {
    (1.0 - x / 2.0) * (-x).exp()
}

/// Spread and time scales near the ground (the 10 ft floor: a vehicle at
/// 1 m sees the 10 ft field) at 1000 Hz and at 400 Hz physics, 2000 s of
/// 20 m/s wind each: sigma_u = sigma_v = 1.963 m/s, sigma_w = 1 m/s for
/// W20 = 10 m/s; L_u = 23.0 m (a 1.15 s time scale at 20 m/s), L_w =
/// 3.05 m (0.152 s). The autocorrelation at 0.5, 1 and 2 time scales
/// within 0.1 of the standard's, the integral time scales L_u / V and
/// L / (2V) within 20 %, sigma within 8 %; and the two rates agree.
#[test]
fn dryden_has_the_standards_spread_and_time_scales_at_any_physics_rate() {
    let (w20, v) = (10.0, 20.0);
    let (su, sw, lu, lw) = expected(w20, 10.0 * FT);
    let sample_hz = 200.0;
    let mut per_rate = Vec::new();
    for rate_hz in [1000.0, 400.0] {
        let x = record(&scenario(1.0, w20, rate_hz), 11, 2000.0, sample_hz);
        let sds = [sd(&x, 0), sd(&x, 1), sd(&x, 2)];
        let sigmas = [su, su, sw];
        let lengths = [lu, lu, lw];
        for k in 0..3 {
            let name = ["u", "v", "w"][k];
            let ratio = sds[k] / sigmas[k];
            eprintln!(
                "{rate_hz} Hz: sd {name} {:.4} m/s, expected {:.4} (ratio {ratio:.3})",
                sds[k], sigmas[k]
            );
            assert!(
                (ratio - 1.0).abs() < 0.08,
                "{rate_hz} Hz: sd {name} {} vs {}",
                sds[k],
                sigmas[k]
            );
            let t = lengths[k] / v;
            let shape: fn(f64) -> f64 = if k == 0 { rho_first } else { rho_second };
            for m in [0.5, 1.0, 2.0] {
                let lag = (m * t * sample_hz).round() as usize;
                let got = rho(&x, k, lag);
                let want = shape(lag as f64 / sample_hz / t);
                eprintln!(
                    "{rate_hz} Hz: rho {name}({:.3} s) {got:.3}, expected {want:.3}",
                    lag as f64 / sample_hz
                );
                assert!(
                    (got - want).abs() < 0.1,
                    "{rate_hz} Hz: rho {name} at {m} L/V: {got} vs {want}"
                );
            }
            // Integral time scale: L/V first order, L/(2V) second order.
            let want = if k == 0 { t } else { t / 2.0 };
            let got = integral_scale(&x, k, sample_hz, 8.0 * t);
            eprintln!("{rate_hz} Hz: integral time scale {name} {got:.4} s, expected {want:.4}");
            assert!(
                (got / want - 1.0).abs() < 0.2,
                "{rate_hz} Hz: integral scale {name} {got} vs {want}"
            );
        }
        per_rate.push(sds);
    }
    for (a, b) in per_rate[0].iter().zip(&per_rate[1]) {
        let r = a / b;
        assert!((r - 1.0).abs() < 0.08, "1000 / 400 Hz sd ratio {r}");
    }
}

/// Higher up the scale lengths grow and sigma_u falls toward sigma_w: at
/// 100 m (328 ft) sigma_u = 1.38 sigma_w, L_u = 263 m, L_w = 100 m. At
/// 100 Hz physics (the discretisation is exact), 6000 s.
#[test]
fn dryden_scales_with_height() {
    let (w20, v, h) = (10.0, 20.0, 100.0);
    let (su, sw, lu, lw) = expected(w20, h);
    let sample_hz = 20.0;
    let x = record(&scenario(h, w20, 100.0), 5, 6000.0, sample_hz);
    let (gu, gv, gw) = (sd(&x, 0), sd(&x, 1), sd(&x, 2));
    eprintln!("100 m: sd u {gu:.3} v {gv:.3} w {gw:.3}, expected {su:.3} {su:.3} {sw:.3}");
    assert!((gu / su - 1.0).abs() < 0.15, "{gu} vs {su}");
    assert!((gv / su - 1.0).abs() < 0.15, "{gv} vs {su}");
    assert!((gw / sw - 1.0).abs() < 0.1, "{gw} vs {sw}");
    for (k, l) in [(0, lu), (2, lw)] {
        let lag = (l / v * sample_hz).round() as usize;
        let got = rho(&x, k, lag);
        let shape: fn(f64) -> f64 = if k == 0 { rho_first } else { rho_second };
        let want = shape(lag as f64 / sample_hz * v / l);
        eprintln!("100 m: rho[{k}] at L/V {got:.3}, expected {want:.3}");
        assert!((got - want).abs() < 0.12, "rho[{k}] {got} vs {want}");
    }
}

/// The vertical component's spectrum has the Dryden shape
/// `(1 + 3 x^2) / (1 + x^2)^2`, x = L_w omega / V: Welch's estimate (10 s
/// Hann segments of 2000 s sampled at 200 Hz) in bands around x = 1 and
/// x = 8 against the band around x = 0.25, each ratio within 20 % of the
/// analytic one (a first-order spectrum would give 0.5 and 0.37 of them;
/// L_w twice as long 1.05 and 0.24).
#[test]
fn the_vertical_spectrum_has_the_dryden_shape() {
    let (w20, v) = (10.0, 20.0);
    let (_, _, _, lw) = expected(w20, 10.0 * FT);
    let fs = 200.0;
    let x = record(&scenario(1.0, w20, 1000.0), 3, 2000.0, fs);
    let seg = 2000;
    let df = fs / seg as f64;
    let hann: Vec<f64> = (0..seg)
        .map(|i| 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / seg as f64).cos())
        .collect();
    let phi = |f: f64| {
        let xx = lw * std::f64::consts::TAU * f / v;
        (1.0 + 3.0 * xx * xx) / (1.0 + xx * xx).powi(2)
    };
    // Bins around x = 0.25, 1, 8.
    let centre = |xx: f64| (xx * v / lw / std::f64::consts::TAU / df).round() as usize;
    let bands: Vec<Vec<usize>> = [0.25, 1.0, 8.0]
        .iter()
        .map(|&xx| {
            let c = centre(xx);
            let half = (c / 10).max(1);
            (c - half..=c + half).collect()
        })
        .collect();
    let mut power = vec![0.0; bands.len()];
    for chunk in x.chunks_exact(seg) {
        let mean = chunk.iter().map(|s| s[2]).sum::<f64>() / seg as f64;
        for (b, bins) in bands.iter().enumerate() {
            for &bin in bins {
                let (mut re, mut im) = (0.0, 0.0);
                for (i, s) in chunk.iter().enumerate() {
                    let a = std::f64::consts::TAU * (bin * i) as f64 / seg as f64;
                    let y = (s[2] - mean) * hann[i];
                    re += y * a.cos();
                    im -= y * a.sin();
                }
                power[b] += (re * re + im * im) / bins.len() as f64;
            }
        }
    }
    let analytic: Vec<f64> = bands
        .iter()
        .map(|bins| bins.iter().map(|&k| phi(k as f64 * df)).sum::<f64>() / bins.len() as f64)
        .collect();
    for b in 1..bands.len() {
        let got = power[b] / power[0];
        let want = analytic[b] / analytic[0];
        eprintln!(
            "PSD band {b} ({:.2}-{:.2} Hz) / low band: {got:.4}, Dryden {want:.4}",
            bands[b][0] as f64 * df,
            *bands[b].last().unwrap() as f64 * df
        );
        assert!((got / want - 1.0).abs() < 0.2, "band {b}: {got} vs {want}");
    }
}

/// The same seed gives the same field bit for bit, another seed another;
/// W20 0 gives no turbulence and the same flight as no `wind.dryden` at
/// all (no random draws); an event switches it on at its time.
#[test]
fn dryden_is_seeded_zero_at_zero_intensity_and_switched_by_events() {
    let sc = scenario(3.0, 6.0, 1000.0);
    let run = |sc: &Scenario, seed: u64, steps: usize| {
        let mut sim = Sim::new(sc, seed);
        let mut w = Vec::new();
        for _ in 0..steps {
            sim.step();
            w.push(sim.wind_ned_mps());
        }
        w
    };
    assert_eq!(run(&sc, 3, 2000), run(&sc, 3, 2000));
    assert_ne!(run(&sc, 3, 2000), run(&sc, 4, 2000));

    // Zero intensity, with ArduPilot's turbulence and gusts drawing from the
    // same stream: identical to no Dryden.
    let mut zero = scenario(3.0, 0.0, 1000.0);
    zero.wind.turbulence_mps = 1.0;
    zero.wind.gusts.sigma_ned_mps = [0.5, 0.5, 0.2];
    let mut none = zero.clone();
    none.wind.dryden = None;
    assert_eq!(run(&zero, 9, 3000), run(&none, 9, 3000));
    let mut sim = Sim::new(&zero, 9);
    for _ in 0..3000 {
        sim.step();
        assert_eq!(sim.dryden_ned_mps(), Vector3::zeros());
    }

    // Off until an event at 2 s sets moderate turbulence.
    let yaml = "initial:\n  airborne: true\n  position_ned_m: [0, 0, -3]\nwind:\n  constant_ned_mps: [5, 0, 0]\nevents:\n  - at_s: 2\n    dryden: {intensity: moderate}\n";
    let sc = Scenario::from_yaml_str(yaml).unwrap();
    let mut sim = Sim::new(&sc, 1);
    let mut after = Vec::new();
    while sim.time_us() < 4_000_000 {
        sim.step();
        let d = sim.dryden_ned_mps();
        if sim.time_us() <= 2_000_000 {
            assert_eq!(d, Vector3::zeros(), "at {} us", sim.time_us());
        } else {
            after.push(d.z);
        }
    }
    // Moderate: W20 30 kt, sigma_w 1.54 m/s.
    let s = (after.iter().map(|w| w * w).sum::<f64>() / after.len() as f64).sqrt();
    assert!(s > 0.5 && s < 3.0, "sigma_w {s}");
}

/// Bad values are refused with their key path.
#[test]
fn bad_dryden_values_name_their_key() {
    let cases = [
        ("wind:\n  dryden: {}\n", "wind.dryden"),
        (
            "wind:\n  dryden: {wind_at_6m_mps: 6, intensity: light}\n",
            "wind.dryden",
        ),
        (
            "wind:\n  dryden: {wind_at_6m_mps: -1}\n",
            "wind.dryden.wind_at_6m_mps",
        ),
        (
            "wind:\n  dryden: {intensity: light, floor_height_m: 0}\n",
            "wind.dryden.floor_height_m",
        ),
        (
            "wind:\n  dryden: {intensity: light, min_airspeed_mps: .nan}\n",
            "wind.dryden.min_airspeed_mps",
        ),
        (
            "events:\n  - at_s: 1\n    dryden: {wind_at_6m_mps: .inf}\n",
            "events[0].dryden.wind_at_6m_mps",
        ),
    ];
    for (yaml, key) in cases {
        match Scenario::from_yaml_str(yaml) {
            Err(irl_sitl::ScenarioError::Invalid { key: k, .. }) => assert_eq!(k, key, "{yaml}"),
            other => panic!("{yaml}: expected Invalid({key}), got {other:?}"),
        }
    }
    let e = Scenario::from_yaml_str("wind:\n  dryden: {intensity: gale}\n").unwrap_err();
    assert!(e.to_string().contains("unknown variant `gale`"), "{e}");
    let e = Scenario::from_yaml_str("wind:\n  dryden: {sigma: 1}\n").unwrap_err();
    assert!(e.to_string().contains("unknown field `sigma`"), "{e}");
}

//! `irl-pilot report DIR` on the records of short flights: a lockstep
//! demo (true mass, cost comparison) and a flight as `irl-pilot run`
//! leaves it (no true mass, no cost comparison), then the same with the
//! solve records and the summary's parameters taken out (records older
//! than the report). report.html must be self-contained, hold every event
//! in time order and per-phase tracking numbers equal to an independent
//! computation from flight.jsonl, embed the figures; the weights figure
//! must run from the configured behaviour gains to the optimum for the
//! mass in use, labelled. Release mode: `cargo test --release --test report`.

use std::path::Path;
use std::process::Command;

use irl_pilot::config::Config;
use irl_pilot::daemon::{self, Outcome, RunOptions};
use irl_pilot::demo::{self, DemoClock, DemoOptions};
use irl_pilot::plots::{iterations, Series};
use irl_pilot::record::{self, FlightRecord};
use tokio::sync::watch;

mod common;
use common::{lockstep_paper_sitl, root};

/// Flight long enough to learn and switch (about 5 s of flight) and fly
/// the learned policy a while.
const FLIGHT_S: f64 = 25.0;

fn paper_config() -> Config {
    Config::from_file(root().join("config/paper.yaml")).unwrap()
}

fn read(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// The values of `attr="..."` in `html`, in order.
fn attrs<'a>(html: &'a str, attr: &str) -> Vec<&'a str> {
    let key = format!(" {attr}=\"");
    html.match_indices(&key)
        .map(|(i, _)| {
            let rest = &html[i + key.len()..];
            &rest[..rest.find('"').unwrap()]
        })
        .collect()
}

fn unescape(s: &str) -> String {
    s.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&#39;", "'")
        .replace("&amp;", "&")
}

/// No file, script, style sheet or font from anywhere else: the only
/// `http` is the SVG namespace, no `src`, no `url(`, no link.
fn assert_self_contained(html: &str) {
    for bad in [
        "src=", "<script", "<link", "url(", "@import", "<img", "<iframe",
    ] {
        assert!(!html.contains(bad), "report.html holds {bad}");
    }
    let without_ns = html
        .replace("xmlns=\"http://www.w3.org/2000/svg\"", "")
        .replace("xmlns:xlink=\"http://www.w3.org/1999/xlink\"", "");
    assert!(
        !without_ns.contains("http:") && !without_ns.contains("https:"),
        "an external reference in report.html"
    );
    for href in attrs(html, "href") {
        assert!(href.starts_with('#'), "href {href}");
    }
}

/// Every event of the log, in time order (the log's among equal times),
/// is a row of the timeline with its time, kind and text.
fn assert_timeline(html: &str, recs: &[FlightRecord]) {
    let mut events: Vec<(f64, String, String)> = recs
        .iter()
        .filter_map(|r| match r {
            FlightRecord::Event { t_s, kind, text } => Some((
                *t_s,
                serde_json::to_value(kind)
                    .unwrap()
                    .as_str()
                    .unwrap()
                    .to_string(),
                text.clone(),
            )),
            _ => None,
        })
        .collect();
    events.sort_by(|a, b| a.0.total_cmp(&b.0));
    assert!(events.len() >= 8, "{} events", events.len());
    let t: Vec<f64> = attrs(html, "data-t")
        .iter()
        .map(|v| v.parse().unwrap())
        .collect();
    let kinds = attrs(html, "data-kind");
    let texts: Vec<String> = html
        .split("<td class=\"text\">")
        .skip(1)
        .map(|s| unescape(&s[..s.find("</td>").unwrap()]))
        .collect();
    assert_eq!(t.len(), events.len(), "timeline rows");
    for (i, e) in events.iter().enumerate() {
        assert_eq!(
            (t[i], kinds[i], texts[i].as_str()),
            (e.0, e.1.as_str(), e.2.as_str())
        );
    }
    assert!(t.windows(2).all(|w| w[0] <= w[1]));
}

/// The per-phase RMS and max of |pos - ref| computed here from the JSON
/// lines themselves equal the page's.
fn assert_phase_errors(html: &str, dir: &Path) {
    let mut by_phase: Vec<(String, f64, f64, usize)> = Vec::new();
    for line in read(dir, "flight.jsonl").lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        if v["type"] != "state" || v["ref_ned_m"].is_null() {
            continue;
        }
        let p = |k: &str, i: usize| v[k][i].as_f64().unwrap();
        let e2: f64 = (0..3)
            .map(|i| (p("pos_ned_m", i) - p("ref_ned_m", i)).powi(2))
            .sum();
        let phase = v["phase"].as_str().unwrap().to_string();
        match by_phase.iter_mut().find(|x| x.0 == phase) {
            Some(x) => {
                x.1 += e2;
                x.2 = x.2.max(e2.sqrt());
                x.3 += 1;
            }
            None => by_phase.push((phase, e2, e2.sqrt(), 1)),
        }
    }
    let phases = attrs(html, "data-phase");
    let rms = attrs(html, "data-rms-m");
    let max = attrs(html, "data-max-m");
    let names: Vec<&str> = by_phase.iter().map(|x| x.0.as_str()).collect();
    assert_eq!(phases, names);
    assert!(
        names.contains(&"learning") && names.contains(&"learned"),
        "{names:?}"
    );
    for (i, (_, sum, mx, n)) in by_phase.iter().enumerate() {
        let expect = (sum / *n as f64).sqrt();
        let got: f64 = rms[i].parse().unwrap();
        assert!(
            (got - expect).abs() <= 1e-12 * expect.max(1e-9),
            "{} {got} vs {expect}",
            names[i]
        );
        assert_eq!(max[i].parse::<f64>().unwrap(), *mx);
    }
}

/// The figures named are embedded as inline SVG.
fn assert_figures(html: &str, names: &[&str]) {
    for n in names {
        let at = html
            .find(&format!("<figure id=\"fig-{n}\">"))
            .unwrap_or_else(|| panic!("figure {n} not embedded"));
        assert!(
            html[at..].starts_with(&format!("<figure id=\"fig-{n}\"><svg")),
            "{n}"
        );
    }
}

/// The weights figure per policy iteration: legend and optimum label in
/// its SVG (and on the page); what it draws starts at the configured
/// behaviour gains and ends within tolerance of the closed-form optimum
/// for the mass each episode flew.
fn assert_weights_figure(dir: &Path, html: &str, recs: &[FlightRecord], cfg: &Config) {
    // plotters puts each text on a line of its own.
    let svg = read(dir, "weights.svg").replace('\n', "");
    let html = html.replace('\n', "");
    for s in [
        "optimum for the mass in use",
        "optimum 0.1801",
        ">x<",
        ">z<",
        "p22",
        "per policy iteration",
    ] {
        assert!(svg.contains(s), "weights.svg lacks {s:?}");
        assert!(html.contains(s), "report.html lacks {s:?}");
    }
    let series = Series::from_records(recs);
    let drawn = iterations::last_per_episode(&series.solves);
    assert!(!drawn.is_empty(), "no solve records");
    let c = &cfg.controller;
    let (kp, kv, kappa) = (
        c.behaviour.k_position_n_per_m,
        c.behaviour.k_velocity_n_per_mps,
        c.cost.kappa_n,
    );
    let first = &drawn[0].iterates;
    assert!(first.len() >= 3, "{} iterates", first.len());
    for ax in 0..3 {
        assert_eq!(first[0].actor[ax][0], kp / kappa);
        assert_eq!(first[0].actor[ax][1], kv / kappa);
    }
    for e in &drawn {
        let ideal = irl_pilot::lqr::ideal_weights(
            e.mass_kg,
            c.cost.q_position,
            c.cost.q_velocity,
            c.cost.r,
            c.cost.kappa_n,
        );
        // serde_json reads a float back to within an ulp.
        let (a, b) = (e.optimal.to_vec24(), ideal.to_vec24());
        for (x, y) in a.iter().zip(&b) {
            assert!(
                (x - y).abs() <= 1e-12 * y.abs().max(1.0),
                "the record's optimum {x} vs {y}"
            );
        }
        let last = e.iterates.last().unwrap();
        for ax in 0..3 {
            for k in 0..2 {
                let rel = (last.actor[ax][k] / ideal.actor[ax][k] - 1.0).abs();
                assert!(rel < 0.01, "axis {ax} weight {k}: {rel}");
            }
        }
        for (l, o) in last.critic.unwrap().iter().zip(&ideal.critic) {
            assert!((l / o - 1.0).abs() < 0.02, "critic {l} vs {o}");
        }
    }
}

/// One solve record per taken solve, a few kB each.
fn assert_solve_records_small(dir: &Path) {
    let lines: Vec<String> = read(dir, "flight.jsonl")
        .lines()
        .filter(|l| l.starts_with("{\"type\":\"solve\""))
        .map(str::to_string)
        .collect();
    assert!(!lines.is_empty());
    for l in &lines {
        assert!(l.len() < 6_000, "a solve record of {} bytes", l.len());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn report_of_a_demo_directory() {
    let dir = tempfile::tempdir().unwrap();
    let opts = DemoOptions {
        scenario: Some(root().join("sitl/scenarios/paper.yaml")),
        config: Some(root().join("config/paper.yaml")),
        out: dir.path().to_path_buf(),
        clock: DemoClock::Lockstep,
        progress: false,
        duration_s: Some(FLIGHT_S),
        ..Default::default()
    };
    let r = demo::run(&opts).await.unwrap();
    assert_eq!(r.daemon.outcome, Outcome::Completed);
    let d = dir.path();
    assert!(r.files.contains(&d.join("report.html")), "{:?}", r.files);
    let html = read(d, "report.html");
    let recs = record::read_flight_log(&d.join("flight.jsonl")).unwrap();
    assert_self_contained(&html);
    assert_timeline(&html, &recs);
    assert_phase_errors(&html, d);
    assert_figures(
        &html,
        &[
            "trajectory_top",
            "trajectory_3d",
            "position",
            "velocity",
            "weights",
            "cost",
            "mass",
        ],
    );
    assert_weights_figure(d, &html, &recs, &paper_config());
    assert_solve_records_small(d);
    // The demo's cost comparison and the truth are on the page.
    assert!(html.contains("PX4 default") && read(d, "mass.svg").contains("truth"));
    assert!(!html.contains("No true mass"));
}

/// The records `irl-pilot run` leaves: the daemon against the lockstep
/// SITL, no truth for the mass, no cost comparison; then `irl-pilot
/// report DIR` as a user runs it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn report_of_a_real_flight_directory_and_of_older_records() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let server = lockstep_paper_sitl().await;
    let mut cfg = paper_config();
    cfg.link.url = format!("udpout:{}", server.local_addrs()[0]);
    cfg.mission.arm_and_takeoff = true;
    cfg.mission.duration_s = FLIGHT_S;
    cfg.records.dir = d.to_path_buf();
    let (_stop, rx) = watch::channel(false);
    let r = daemon::run(cfg.clone(), RunOptions::on_callers_runtime(rx))
        .await
        .unwrap();
    server.shutdown().await;
    assert_eq!(r.outcome, Outcome::Completed);
    assert!(!d.join("report.html").exists() && !d.join("weights.svg").exists());

    let report = |d: &Path| {
        let out = Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
            .arg("report")
            .arg(d)
            .env("RUST_LOG", "warn")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        read(d, "report.html")
    };
    let html = report(d);
    let recs = record::read_flight_log(&d.join("flight.jsonl")).unwrap();
    assert_self_contained(&html);
    assert_timeline(&html, &recs);
    assert_phase_errors(&html, d);
    assert_figures(
        &html,
        &[
            "trajectory_top",
            "trajectory_3d",
            "position",
            "velocity",
            "weights",
            "mass",
        ],
    );
    assert!(!d.join("cost.svg").exists() && !html.contains("fig-cost"));
    assert_weights_figure(d, &html, &recs, &cfg);
    let mass = read(d, "mass.svg");
    assert!(mass.contains("Mass used in (12)") && !mass.contains("truth"));
    assert!(html.contains("No true mass") && html.contains("No cost comparison"));
    // The optimum for the mass in use came from the records.
    assert!(html.contains("optimum for the mass in use, 1.121 kg, from summary.json"));

    // Older records: no solve records, no parameters. Said, not guessed.
    let old = tempfile::tempdir().unwrap();
    let o = old.path();
    let log: String = read(d, "flight.jsonl")
        .lines()
        .filter(|l| !l.starts_with("{\"type\":\"solve\""))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(o.join("flight.jsonl"), log).unwrap();
    let mut summary: serde_json::Value = serde_json::from_str(&read(d, "summary.json")).unwrap();
    let obj = summary.as_object_mut().unwrap();
    obj.remove("parameters");
    obj.remove("optimal_for_mass_in_use");
    std::fs::write(o.join("summary.json"), summary.to_string()).unwrap();
    let html = report(o);
    assert_self_contained(&html);
    assert!(html.contains("summary.json has no `parameters`"));
    assert!(html.contains("No `solve` records"));
    assert!(html.contains("the optimum for the mass in use is not in these records"));
    assert!(read(o, "weights.svg").contains("over time"));
    assert_figures(&html, &["weights", "mass"]);
}

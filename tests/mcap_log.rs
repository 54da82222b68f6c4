//! `flight.mcap` read back by the field's own library, the Python `mcap`
//! package (pinned in testkit/python-requirements.txt, through
//! tests/mcap/read_mcap.py): after a clean flight every channel is there
//! with its schema and every record of `flight.jsonl` is in it with equal
//! times and values; after a SIGKILL of the real binary mid-flight, every
//! state that had reached the JSON log a second before the kill is in the
//! torn file. Release mode: `cargo test --release --test mcap_log`.

use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use irl_pilot::demo::{self, DemoClock, DemoOptions};
use irl_pilot::record::mcap_log::{log_time_ns, Topic};
use serde_json::Value;

mod common;
use common::{python, root};

/// The two flights each want the CPU (one is timed in wall seconds).
static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// `read_mcap.py FILE MODE`, its JSON.
fn read_mcap(py: &Path, file: &Path, mode: &str) -> Value {
    let out = Command::new(py)
        .arg(root().join("tests/mcap/read_mcap.py"))
        .arg(file)
        .arg(mode)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "read_mcap.py {mode}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Every channel of [`Topic::ALL`], once, with its JSON schema.
fn assert_channels(mcap: &Value) {
    let chans = mcap["channels"].as_array().unwrap();
    assert_eq!(chans.len(), Topic::ALL.len(), "{chans:#?}");
    for t in Topic::ALL {
        let c = chans
            .iter()
            .find(|c| c["topic"] == t.name())
            .unwrap_or_else(|| panic!("{} missing", t.name()));
        assert_eq!(c["message_encoding"], "json");
        assert_eq!(c["schema_encoding"], "jsonschema");
        assert_eq!(c["schema_name"], t.schema_name());
        let schema: Value = serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
        assert_eq!(schema, t.schema(), "{}", t.name());
    }
}

/// The MCAP's messages per topic, in the order written (by sequence),
/// each as (log_time, publish_time, payload).
fn by_topic(mcap: &Value) -> BTreeMap<String, VecDeque<(u64, u64, Value)>> {
    let mut msgs: Vec<&Value> = mcap["messages"].as_array().unwrap().iter().collect();
    msgs.sort_by_key(|m| {
        (
            m["topic"].as_str().unwrap(),
            m["sequence"].as_u64().unwrap(),
        )
    });
    let mut out: BTreeMap<String, VecDeque<(u64, u64, Value)>> = BTreeMap::new();
    for m in msgs {
        let q = out.entry(m["topic"].as_str().unwrap().into()).or_default();
        // Sequences run 0, 1, 2 ... per channel: nothing skipped.
        assert_eq!(m["sequence"].as_u64().unwrap(), q.len() as u64, "{m}");
        q.push_back((
            m["log_time"].as_u64().unwrap(),
            m["publish_time"].as_u64().unwrap(),
            serde_json::from_str(m["data"].as_str().unwrap()).unwrap(),
        ));
    }
    out
}

/// The lines of flight.jsonl as JSON, through the same parser as the
/// MCAP payloads (a torn last line after a kill is left out).
fn jsonl(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// The channels a JSON-log record is split over.
fn topics_of(line: &Value) -> Vec<Topic> {
    match line["type"].as_str().unwrap() {
        "state" if line["ref_ned_m"].is_null() => vec![Topic::State, Topic::Setpoint, Topic::Phase],
        "state" => vec![
            Topic::State,
            Topic::Reference,
            Topic::Setpoint,
            Topic::Phase,
        ],
        "learning" => vec![Topic::Learning, Topic::Weights, Topic::Mass],
        "event" => vec![Topic::Events],
        "solve" => vec![Topic::Solve],
        t => panic!("a record type this test does not know: {t}"),
    }
}

/// A solve line is one `/irl/solve` message per policy iterate: the line's
/// time, episode and mass, each iterate's weights, the optimum.
fn check_solve(
    line: &Value,
    topics: &mut BTreeMap<String, VecDeque<(u64, u64, Value)>>,
    want_t: u64,
) {
    let flat = |a: &Value| -> Vec<Value> {
        a.as_array()
            .unwrap()
            .iter()
            .flat_map(|r| r.as_array().unwrap().clone())
            .collect()
    };
    for (i, it) in line["iterates"].as_array().unwrap().iter().enumerate() {
        let (log_time, _, m) = topics
            .get_mut(Topic::Solve.name())
            .and_then(VecDeque::pop_front)
            .unwrap_or_else(|| panic!("no /irl/solve message {i} for {line}"));
        assert_eq!(log_time, want_t);
        assert_eq!(m["iteration"], i, "{m}");
        for k in ["t_s", "episode", "mass_kg"] {
            assert_eq!(m[k], line[k], "{k}: {m}");
        }
        assert_eq!(m["actor"], Value::Array(flat(&it["actor"])), "{m}");
        assert_eq!(m.get("critic").unwrap_or(&Value::Null), &it["critic"]);
        assert_eq!(
            m["optimal_actor"],
            Value::Array(flat(&line["optimal"]["actor"]))
        );
        assert_eq!(m["optimal_critic"], line["optimal"]["critic"]);
    }
}

#[test]
fn every_record_of_the_json_log_is_in_the_mcap_with_equal_values() {
    let Some(py) = python() else { return };
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let opts = DemoOptions {
        out: dir.path().to_path_buf(),
        clock: DemoClock::Lockstep,
        progress: false,
        plots: false,
        // Learning, the switch and flight on the learned policy.
        duration_s: Some(40.0),
        ..Default::default()
    };
    let rt = demo::runtime(DemoClock::Lockstep).unwrap();
    let r = rt.block_on(demo::run(&opts)).unwrap();
    assert!(r.files.contains(&dir.path().join("flight.mcap")));
    let mcap = read_mcap(&py, &dir.path().join("flight.mcap"), "indexed");
    assert_eq!(mcap["complete"], true);
    assert_channels(&mcap);
    assert_eq!(
        mcap["message_count"].as_u64().unwrap(),
        mcap["messages"].as_array().unwrap().len() as u64,
        "the summary's statistics count every message"
    );
    let mut topics = by_topic(&mcap);
    let log = jsonl(&dir.path().join("flight.jsonl"));
    let mut counts = BTreeMap::<String, usize>::new();
    for line in &log {
        *counts
            .entry(line["type"].as_str().unwrap().into())
            .or_default() += 1;
        let want_t = log_time_ns(line["t_s"].as_f64().unwrap());
        if line["type"] == "solve" {
            check_solve(line, &mut topics, want_t);
            continue;
        }
        let mut fields = serde_json::Map::new();
        for t in topics_of(line) {
            let (log_time, publish_time, m) = topics
                .get_mut(t.name())
                .and_then(VecDeque::pop_front)
                .unwrap_or_else(|| panic!("{} has no message for {line}", t.name()));
            assert_eq!(log_time, want_t, "{}: {m} for {line}", t.name());
            assert_eq!(publish_time, log_time);
            for (k, v) in m.as_object().unwrap() {
                if k == "phase_code" {
                    continue;
                }
                if let Some(prev) = fields.insert(k.clone(), v.clone()) {
                    assert_eq!(prev, *v, "{k} across channels");
                }
            }
        }
        let mut want = line.as_object().unwrap().clone();
        want.remove("type");
        // What the JSON log has null for None (ref_ned_m, true_mass_kg ...)
        // the MCAP leaves out; a non-finite number (the Bellman residual
        // before the first solve) is null in both.
        want.retain(|k, v| !v.is_null() || fields.contains_key(k));
        assert_eq!(Value::Object(fields), Value::Object(want), "{line}");
    }
    for (t, q) in &topics {
        assert!(
            q.is_empty(),
            "{t}: {} messages not in the JSON log",
            q.len()
        );
    }
    // The flight had all four kinds, and learned.
    for k in ["state", "learning", "event", "solve"] {
        if k == "solve" {
            assert!(counts.get(k).is_some_and(|n| *n >= 1), "{counts:?}");
            continue;
        }
        assert!(counts.get(k).is_some_and(|n| *n > 10), "{counts:?}");
    }
    assert!(
        log.iter().any(|l| l["kind"] == "switch"),
        "no switch in 40 s"
    );
}

/// The real binary, free-running in real time, killed with SIGKILL: the
/// torn flight.mcap (no footer) reads with the stream reader, and every
/// state that was in flight.jsonl a second of wall time before the kill is
/// in it.
#[test]
fn after_a_sigkill_the_mcap_holds_every_state_older_than_a_second() {
    let Some(py) = python() else { return };
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    /// Ended and reaped whatever happens to the test.
    struct Kill(std::process::Child);
    impl Drop for Kill {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let mut child = Kill(
        Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
            .args(["demo", "--speed", "1", "--duration", "600", "--out"])
            .arg(dir.path())
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let log_path = dir.path().join("flight.jsonl");
    let state_times = |p: &Path| -> Vec<f64> {
        if !p.exists() {
            return Vec::new();
        }
        jsonl(p)
            .iter()
            .filter(|l| l["type"] == "state")
            .map(|l| l["t_s"].as_f64().unwrap())
            .collect()
    };
    // (wall time, states in the JSON log then), every 20 ms.
    let mut seen: Vec<(Instant, usize)> = Vec::new();
    let t0 = Instant::now();
    let flying = Duration::from_secs(6);
    loop {
        let n = state_times(&log_path).len();
        seen.push((Instant::now(), n));
        if let Some(st) = child.0.try_wait().unwrap() {
            panic!("the demo ended by itself: {st:?}");
        }
        // Six seconds of flight, four of them with states logged.
        if t0.elapsed() >= flying && n > 40 {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "no states logged");
        std::thread::sleep(Duration::from_millis(20));
    }
    let killed_at = Instant::now();
    common::signal(&child.0, "-KILL");
    let _ = child.0.wait();

    let mcap_path = dir.path().join("flight.mcap");
    let mcap = read_mcap(&py, &mcap_path, "stream");
    assert_eq!(mcap["complete"], false, "a killed run writes no footer");
    assert_channels(&mcap);
    let topics = by_topic(&mcap);
    let in_mcap: Vec<f64> = topics
        .get(Topic::State.name())
        .map(|q| {
            q.iter()
                .map(|(_, _, m)| m["t_s"].as_f64().unwrap())
                .collect()
        })
        .unwrap_or_default();
    let logged = state_times(&log_path);
    // The MCAP's states are the JSON log's, in order, up to a point.
    assert!(in_mcap.len() <= logged.len());
    assert_eq!(in_mcap[..], logged[..in_mcap.len()]);
    // Every state the JSON log had 1 s before the kill.
    let a_second_before = seen
        .iter()
        .rev()
        .find(|(t, _)| killed_at.duration_since(*t) >= Duration::from_secs(1))
        .map_or(0, |(_, n)| *n);
    assert!(
        a_second_before > 20,
        "{a_second_before} states at kill - 1 s"
    );
    assert!(
        in_mcap.len() >= a_second_before,
        "the MCAP has {} states; the JSON log had {a_second_before} a second before the kill",
        in_mcap.len()
    );
    // What the kill cost, for the record: states lost against the JSON
    // log, and how long before the kill the newest surviving one had
    // reached the JSON log.
    let newest_age = seen
        .iter()
        .find(|(_, n)| *n >= in_mcap.len())
        .map(|(t, _)| killed_at.duration_since(*t));
    let bytes = |f: &str| std::fs::metadata(dir.path().join(f)).unwrap().len();
    let flight_s = logged.last().unwrap() - logged.first().unwrap();
    let line = format!(
        "\nmcap_log: kill -9 after {:.1} s: {} of {} states in flight.mcap ({} lost), \
         newest surviving one in the JSON log {:?} before the kill; \
         flight.mcap {:.0} kB/min vs flight.jsonl {:.0} kB/min\n",
        killed_at.duration_since(t0).as_secs_f64(),
        in_mcap.len(),
        logged.len(),
        logged.len() - in_mcap.len(),
        newest_age,
        bytes("flight.mcap") as f64 / flight_s * 60.0 / 1000.0,
        bytes("flight.jsonl") as f64 / flight_s * 60.0 / 1000.0,
    );
    use std::io::Write;
    let _ = std::io::stderr().write_all(line.as_bytes());

    // The next run in the same directory (as after a restart with
    // --resume): the torn file is moved aside byte for byte, a new one is
    // started, and flight.jsonl goes on.
    let torn = std::fs::read(&mcap_path).unwrap();
    let st = Command::new(env!("CARGO_BIN_EXE_irl-pilot"))
        .args(["demo", "--duration", "3", "--out"])
        .arg(dir.path())
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let aside: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("flight-") && n.ends_with(".mcap"))
        .collect();
    assert_eq!(aside.len(), 1, "{aside:?}");
    assert_eq!(std::fs::read(dir.path().join(&aside[0])).unwrap(), torn);
    let next = read_mcap(&py, &mcap_path, "indexed");
    assert_eq!(next["complete"], true);
    assert_channels(&next);
    assert!(jsonl(&log_path).len() > logged.len());
}

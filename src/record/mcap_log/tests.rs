//! The channel table, the schemas against the messages and against the JSON
//! log's records, and the file through the mcap crate's reader, whole and torn.

use super::*;
use crate::record::EventKind;
use crate::supervisor::Phase;
use serde_json::{json, Value};

fn samples() -> Vec<FlightRecord> {
    vec![
        FlightRecord::State {
            t_s: 12.345_678_9,
            pos_ned_m: [0.1, -2.5, -3.0],
            vel_ned_mps: [0.01, 0.2, -0.03],
            ref_ned_m: Some([0.0, -2.4, -3.0]),
            thrust_norm: 0.512,
            phase: Phase::Learning,
        },
        FlightRecord::State {
            t_s: 12.395_678_9,
            pos_ned_m: [0.1, -2.5, -3.0],
            vel_ned_mps: [0.0, 0.0, 0.0],
            ref_ned_m: None,
            thrust_norm: 0.5,
            phase: Phase::Behaviour,
        },
        FlightRecord::Learning {
            t_s: 13.0,
            phase: Phase::Switching,
            iteration: 7,
            bellman_residual: 1.5e-4,
            cost_rate: 0.25,
            mass_kg: 1.121,
            estimated_mass_kg: Some(1.13),
            true_mass_kg: None,
            weights: (0..24).map(|i| i as f64 * 0.1 - 1.0).collect(),
            velocity_offset_ned_mps: Some([0.01, -0.02, 0.0]),
        },
        FlightRecord::Learning {
            t_s: 13.2,
            phase: Phase::Learned,
            iteration: 8,
            bellman_residual: 1e-5,
            cost_rate: 0.2,
            mass_kg: 1.121,
            estimated_mass_kg: None,
            true_mass_kg: Some(1.2),
            weights: vec![0.5; 24],
            velocity_offset_ned_mps: None,
        },
        FlightRecord::Event {
            t_s: 14.0,
            kind: EventKind::Switch,
            text: "IRL: learned policy in".into(),
        },
    ]
}

fn decoded(r: &FlightRecord) -> Vec<(Topic, Value)> {
    messages(r)
        .1
        .into_iter()
        .map(|(t, b)| (t, serde_json::from_slice(&b).unwrap()))
        .collect()
}

#[test]
fn every_topic_is_in_the_table_once() {
    for (i, t) in Topic::ALL.iter().enumerate() {
        assert_eq!(t.index(), i, "{t:?}");
        assert!(t.name().starts_with("/irl/"), "{}", t.name());
    }
    let names: std::collections::HashSet<_> = Topic::ALL.iter().map(|t| t.name()).collect();
    assert_eq!(names.len(), Topic::ALL.len());
    for (i, p) in PHASES.iter().enumerate() {
        assert_eq!(phase_code(*p) as usize, i, "{p:?}");
    }
}

/// The field names of each channel, spelled out: a renamed field, or one
/// whose unit changed, fails here before it breaks a saved Foxglove layout.
#[test]
fn the_channels_have_these_fields() {
    let want: [(Topic, &[&str]); 9] = [
        (Topic::State, &["t_s", "pos_ned_m", "vel_ned_mps"]),
        (Topic::Reference, &["t_s", "ref_ned_m"]),
        (Topic::Setpoint, &["t_s", "thrust_norm"]),
        (Topic::Phase, &["t_s", "phase", "phase_code"]),
        (
            Topic::Learning,
            &[
                "t_s",
                "phase",
                "phase_code",
                "iteration",
                "bellman_residual",
                "cost_rate",
                "velocity_offset_ned_mps",
            ],
        ),
        (Topic::Weights, &["t_s", "weights"]),
        (
            Topic::Mass,
            &["t_s", "mass_kg", "estimated_mass_kg", "true_mass_kg"],
        ),
        (Topic::Events, &["t_s", "kind", "text"]),
        (
            Topic::Solve,
            &[
                "t_s",
                "episode",
                "mass_kg",
                "iteration",
                "actor",
                "critic",
                "optimal_actor",
                "optimal_critic",
            ],
        ),
    ];
    for (topic, fields) in want {
        let s = topic.schema();
        let mut got: Vec<&str> = s["properties"]
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        let mut fields = fields.to_vec();
        got.sort_unstable();
        fields.sort_unstable();
        assert_eq!(got, fields, "{topic:?}");
        let mut required: Vec<&str> = s["required"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        required.sort_unstable();
        fields.retain(|f| !OPTIONAL.contains(f));
        assert_eq!(
            required, fields,
            "{topic:?}: every field but OPTIONAL is required"
        );
        assert_eq!(s["title"], topic.schema_name());
        assert_eq!(s["additionalProperties"], false);
    }
}

/// A physical quantity's field name ends in its unit, and its description
/// says the same unit.
#[test]
fn field_names_carry_their_units() {
    let unitless = [
        "phase",
        "phase_code",
        "iteration",
        "bellman_residual",
        "cost_rate",
        "weights",
        "kind",
        "text",
        "episode",
        "actor",
        "critic",
        "optimal_actor",
        "optimal_critic",
    ];
    let units = [
        ("_ned_mps", "m/s"),
        ("_ned_m", "m"),
        ("_mps", "m/s"),
        ("_kg", "kg"),
        ("_s", "s"),
        ("_norm", "normalised"),
    ];
    for topic in Topic::ALL {
        let s = topic.schema();
        for (name, prop) in s["properties"].as_object().unwrap() {
            let desc = prop["description"].as_str().unwrap_or_default();
            assert!(!desc.is_empty(), "{topic:?}.{name} has no description");
            if unitless.contains(&name.as_str()) {
                continue;
            }
            let (_, unit) = units
                .iter()
                .find(|(suffix, _)| name.ends_with(suffix))
                .unwrap_or_else(|| panic!("{topic:?}.{name}: no unit in the name"));
            let says = desc.split([',', '(', ' ']).any(|w| w == *unit);
            assert!(
                says,
                "{topic:?}.{name}: description {desc:?} lacks `{unit}`"
            );
        }
    }
}

/// A JSON Schema check of the parts the schemas use: type (with null
/// unions), required, additionalProperties, array items and lengths,
/// enum, integer bounds.
fn check(schema: &Value, v: &Value, at: &str) -> Result<(), String> {
    let types: Vec<&str> = match &schema["type"] {
        Value::String(t) => vec![t.as_str()],
        Value::Array(ts) => ts.iter().filter_map(Value::as_str).collect(),
        _ => vec![],
    };
    let is = |t: &str| match t {
        "null" => v.is_null(),
        "number" => v.is_number(),
        "integer" => v.is_u64() || v.is_i64(),
        "string" => v.is_string(),
        "array" => v.is_array(),
        "object" => v.is_object(),
        _ => false,
    };
    if !types.iter().any(|t| is(t)) {
        return Err(format!("{at}: {v} is not {types:?}"));
    }
    if let Some(alts) = schema["oneOf"].as_array() {
        if !alts.iter().any(|a| a["const"] == *v) {
            return Err(format!("{at}: {v} none of {alts:?}"));
        }
    }
    if let Some(e) = schema["enum"].as_array() {
        if !e.contains(v) {
            return Err(format!("{at}: {v} not in {e:?}"));
        }
    }
    if let (Some(max), Some(x)) = (schema["maximum"].as_u64(), v.as_u64()) {
        if x > max {
            return Err(format!("{at}: {x} > {max}"));
        }
    }
    if let Some(a) = v.as_array() {
        if let Some(n) = schema["minItems"].as_u64() {
            if (a.len() as u64) < n {
                return Err(format!("{at}: {} items < {n}", a.len()));
            }
        }
        if let Some(n) = schema["maxItems"].as_u64() {
            if (a.len() as u64) > n {
                return Err(format!("{at}: {} items > {n}", a.len()));
            }
        }
        for (i, x) in a.iter().enumerate() {
            check(&schema["items"], x, &format!("{at}[{i}]"))?;
        }
    }
    if let Some(o) = v.as_object() {
        let props = schema["properties"].as_object().unwrap();
        for r in schema["required"].as_array().unwrap() {
            if !o.contains_key(r.as_str().unwrap()) {
                return Err(format!("{at}: {r} missing"));
            }
        }
        for (k, x) in o {
            match props.get(k) {
                Some(s) => check(s, x, &format!("{at}.{k}"))?,
                None => return Err(format!("{at}: {k} not in the schema")),
            }
        }
    }
    Ok(())
}

#[test]
fn every_message_matches_its_channels_schema() {
    for r in samples() {
        for (topic, m) in decoded(&r) {
            check(&topic.schema(), &m, topic.name()).unwrap();
        }
    }
    // And the check bites: a renamed field and a wrong type are refused.
    let s = Topic::State.schema();
    let bad = json!({"t_s": 1.0, "pos_ned_m": [0.0, 0.0, 0.0], "vel_ned_m": [0.0, 0.0, 0.0]});
    assert!(check(&s, &bad, "state").is_err());
    let bad = json!({"t_s": "1", "pos_ned_m": [0.0, 0.0, 0.0], "vel_ned_mps": [0.0, 0.0, 0.0]});
    assert!(check(&s, &bad, "state").is_err());
    let bad = json!({"t_s": 1.0, "pos_ned_m": [0.0, 0.0], "vel_ned_mps": [0.0, 0.0, 0.0]});
    assert!(check(&s, &bad, "state").is_err());
}

/// Each record's messages together hold exactly the record's fields of
/// flight.jsonl, under the same names, with the same values (`phase_code`
/// is derived; a field the JSON log has null or leaves out is left out, and
/// the reference's message too).
#[test]
fn the_messages_hold_the_json_logs_fields_and_values() {
    for r in samples() {
        // Through the same parser as the messages: serde_json's default
        // parse of a float can be 1 ulp off (no `float_roundtrip`).
        let mut log: Value = serde_json::from_slice(&serde_json::to_vec(&r).unwrap()).unwrap();
        let log = log.as_object_mut().unwrap();
        log.remove("type");
        let mut union = serde_json::Map::new();
        for (topic, m) in decoded(&r) {
            for (k, v) in m.as_object().unwrap() {
                if k == "phase_code" {
                    assert_eq!(
                        *v,
                        json!(phase_code(
                            serde_json::from_value(m["phase"].clone()).unwrap()
                        ))
                    );
                    continue;
                }
                if let Some(prev) = union.insert(k.clone(), v.clone()) {
                    assert_eq!(prev, *v, "{topic:?}.{k} differs between channels");
                }
            }
        }
        log.retain(|_, v| !v.is_null());
        assert_eq!(Value::Object(union), Value::Object(log.clone()), "{r:?}");
    }
}

#[test]
fn log_time_is_vehicle_time_in_ns() {
    assert_eq!(log_time_ns(12.345_678_9), 12_345_678_900);
    assert_eq!(log_time_ns(0.0), 0);
    assert_eq!(log_time_ns(-1.0), 0);
    assert_eq!(log_time_ns(f64::NAN), 0);
    assert_eq!(messages(&samples()[0]).0, 12.345_678_9);
}

fn read_messages(bytes: &[u8]) -> (Vec<(String, u64, Value)>, bool) {
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(bytes).unwrap() {
        match m {
            Ok(m) => out.push((
                m.channel.topic.clone(),
                m.log_time,
                serde_json::from_slice(&m.data).unwrap(),
            )),
            Err(_) => return (out, false),
        }
    }
    (out, true)
}

#[test]
fn a_finished_file_reads_back_whole_with_its_summary() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("flight.mcap");
    let (mut log, aside) = McapLog::create(&p).unwrap();
    assert!(aside.is_none());
    for r in samples() {
        log.write(&r).unwrap();
    }
    let n = log.messages();
    log.finish().unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let (msgs, whole) = read_messages(&bytes);
    assert!(whole);
    assert_eq!(msgs.len() as u64, n);
    assert_eq!(msgs[0].0, "/irl/state");
    assert_eq!(msgs[0].1, 12_345_678_900);
    assert_eq!(msgs[0].2["pos_ned_m"], json!([0.1, -2.5, -3.0]));
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    assert_eq!(summary.channels.len(), Topic::ALL.len());
    for c in summary.channels.values() {
        let s = c.schema.as_ref().unwrap();
        assert_eq!(s.encoding, "jsonschema");
        assert_eq!(c.message_encoding, "json");
        let t = Topic::ALL.iter().find(|t| t.name() == c.topic).unwrap();
        assert_eq!(s.name, t.schema_name());
        assert_eq!(
            serde_json::from_slice::<Value>(&s.data).unwrap(),
            t.schema()
        );
    }
    assert_eq!(summary.stats.unwrap().message_count, n);
}

/// Killed between flushes: the file holds every chunk closed before, and
/// nothing of the open one (it is in memory), so a stream reader reads
/// every message up to the last flush and then meets the end.
#[test]
fn a_torn_file_reads_up_to_the_last_flush() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("flight.mcap");
    let (mut log, _) = McapLog::create(&p).unwrap();
    // Channels and schemas are on disk before the first message.
    let (msgs, _) = read_messages(&std::fs::read(&p).unwrap());
    assert!(msgs.is_empty());
    for r in samples() {
        log.write(&r).unwrap();
    }
    assert!(log.unflushed_for().is_some());
    log.flush().unwrap();
    assert!(log.unflushed_for().is_none());
    let flushed = log.messages();
    log.write(&samples()[0]).unwrap();
    // What a SIGKILL leaves: the file as it is now.
    let torn = std::fs::read(&p).unwrap();
    std::mem::forget(log);
    let (msgs, whole) = read_messages(&torn);
    assert!(!whole, "no footer");
    assert_eq!(msgs.len() as u64, flushed);
}

#[test]
fn an_existing_file_is_moved_aside_not_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("flight.mcap");
    let (mut log, _) = McapLog::create(&p).unwrap();
    log.write(&samples()[4]).unwrap();
    log.finish().unwrap();
    let (log, aside) = McapLog::create(&p).unwrap();
    log.finish().unwrap();
    let aside = aside.expect("moved aside");
    let name = aside.file_name().unwrap().to_string_lossy().into_owned();
    assert!(
        name.starts_with("flight-") && name.ends_with("Z.mcap") && name.len() == 28,
        "{name}"
    );
    let (old, whole) = read_messages(&std::fs::read(&aside).unwrap());
    assert!(whole);
    assert_eq!(old.len(), 1);
    assert_eq!(old[0].0, "/irl/events");
    let (new, _) = read_messages(&std::fs::read(&p).unwrap());
    assert!(new.is_empty());
    // A third run: the second file goes aside beside the first (`-2` when
    // it was last written in the same second), never over it.
    let (log, aside2) = McapLog::create(&p).unwrap();
    log.finish().unwrap();
    let aside2 = aside2.unwrap();
    assert_ne!(aside2, aside);
    assert!(aside2.to_string_lossy().ends_with(".mcap"));
    assert_eq!(read_messages(&std::fs::read(&aside).unwrap()).0.len(), 1);
}

/// Only what Foxglove's JSON Schema reader (`parseJsonSchema` of its
/// mcap-support package) takes, or it refuses the channel: an object of
/// fields each with one `type` of boolean, string, number, integer, object
/// or an array of one of those, or a `oneOf` of numeric constants; and no
/// null in a message of finite numbers (serde_json writes a NaN as null,
/// as in flight.jsonl: the Bellman residual before the first solve).
#[test]
fn foxglove_reads_every_schema() {
    let scalar = ["boolean", "string", "number", "integer"];
    for topic in Topic::ALL {
        let s = topic.schema();
        assert_eq!(s["type"], "object");
        for (name, f) in s["properties"].as_object().unwrap() {
            if let Some(alts) = f["oneOf"].as_array() {
                assert!(alts.iter().all(|a| a["const"].is_number()), "{name}");
                continue;
            }
            let t = f["type"]
                .as_str()
                .unwrap_or_else(|| panic!("{topic:?}.{name}: {f}"));
            match t {
                "array" => {
                    let it = f["items"]["type"].as_str().unwrap();
                    assert!(scalar.contains(&it) || it == "object", "{name}: {it}");
                }
                t => assert!(scalar.contains(&t), "{topic:?}.{name}: {t}"),
            }
        }
    }
    for r in samples() {
        for (topic, m) in decoded(&r) {
            for (k, v) in m.as_object().unwrap() {
                assert!(!v.is_null(), "{topic:?}.{k} is null");
            }
        }
    }
}

/// A solve record becomes one `/irl/solve` message per policy iterate, each
/// with the record's time, episode and mass, the iterate's weights
/// flattened axis by axis, no critic at iteration 0, and the optimum.
#[test]
fn a_solve_is_one_message_per_policy_iterate() {
    let it = |k: f64, critic: Option<[f64; 9]>| crate::irl::Iterate {
        actor: [
            [0.1, k, 0.0, 0.0, 0.01],
            [0.1, k + 0.001, 0.0, 0.0, 0.0],
            [0.1, k + 0.002, 0.0, 0.0, 0.0],
        ],
        critic,
    };
    let optimal = crate::lqr::ideal_weights(1.2, 1.0, 1.0, 1.0, 10.0);
    let r = FlightRecord::Solve {
        t_s: 20.5,
        episode: 2,
        mass_kg: 1.2,
        iterates: vec![
            it(0.1, None),
            it(0.19, Some([1.0; 9])),
            it(0.186, Some([2.0; 9])),
        ],
        optimal,
    };
    let msgs = decoded(&r);
    assert_eq!(msgs.len(), 3);
    for (i, (topic, m)) in msgs.iter().enumerate() {
        assert_eq!(*topic, Topic::Solve);
        check(&topic.schema(), m, topic.name()).unwrap();
        assert_eq!(m["iteration"], i);
        assert_eq!(m["t_s"], 20.5);
        assert_eq!(m["episode"], 2);
        assert_eq!(m["mass_kg"], 1.2);
        assert_eq!(m["actor"].as_array().unwrap().len(), 15);
        // serde_json's default float parse may be 1 ulp off.
        let near = |v: &Value, x: f64| (v.as_f64().unwrap() - x).abs() <= 1e-15 * x.abs();
        assert!(near(&m["optimal_actor"][1], optimal.actor[0][1]), "{m}");
        assert!(near(&m["optimal_critic"][0], optimal.critic[0]), "{m}");
    }
    assert!(msgs[0].1.get("critic").is_none(), "iterate 0 has no critic");
    assert_eq!(msgs[2].1["critic"][0], 2.0);
    // Axis by axis: x's five, then y's: y's velocity weight is index 6.
    assert_eq!(msgs[1].1["actor"][1], 0.19);
    assert_eq!(msgs[1].1["actor"][6], 0.191);
    assert_eq!(msgs[1].1["actor"][4], 0.01);
}

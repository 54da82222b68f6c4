//! The demo mission flown in lockstep against the bundled SITL, for the
//! outdoor-air tests (`tests/outdoor_air.rs`, `outdoor_air_seeds.rs`,
//! `dryden_air.rs`): its flight log and summary, and what those tests read
//! of them.

use std::path::{Path, PathBuf};

use irl_pilot::demo::{self, DemoClock, DemoOptions};

use super::root;

/// A flown mission.
pub struct Flight {
    pub summary: serde_json::Value,
    pub log: Vec<serde_json::Value>,
    /// flight.jsonl as written (to keep it).
    pub jsonl: String,
}

impl Flight {
    /// The events of `kind`, in order.
    pub fn events(&self, kind: &str) -> Vec<&serde_json::Value> {
        self.log
            .iter()
            .filter(|r| r["type"] == "event" && r["kind"] == kind)
            .collect()
    }

    /// The OFFBOARD entry (the take-over), s.
    pub fn entry_s(&self) -> f64 {
        self.log
            .iter()
            .find(|r| r["type"] == "event" && r["text"] == "IRL: OFFBOARD accepted, learning")
            .and_then(|r| r["t_s"].as_f64())
            .expect("OFFBOARD entry")
    }

    /// The first event of `kind`, s.
    pub fn first_event_s(&self, kind: &str) -> Option<f64> {
        self.events(kind).first().and_then(|e| e["t_s"].as_f64())
    }

    /// Fraction of the state records (take-over to hand-back) in `phase`.
    pub fn share(&self, phase: &str) -> f64 {
        let states: Vec<_> = self.log.iter().filter(|r| r["type"] == "state").collect();
        states.iter().filter(|r| r["phase"] == phase).count() as f64 / states.len() as f64
    }
}

/// `config/px4.yaml` changed by `edit`, written to `dir/px4-edited.yaml`
/// (a test's variant of the shipped configuration).
pub fn px4_config_with(dir: &Path, edit: impl FnOnce(&mut irl_pilot::config::Config)) -> PathBuf {
    let mut cfg = irl_pilot::config::Config::from_file(root().join("config/px4.yaml"))
        .expect("config/px4.yaml");
    edit(&mut cfg);
    let path = dir.join("px4-edited.yaml");
    std::fs::write(&path, serde_yaml::to_string(&cfg).unwrap()).unwrap();
    path
}

/// `scenario` flown by `config` (paths under the root, or absolute) in
/// lockstep with noise seed `seed`, for `duration_s` (None: the mission's,
/// or the demo's default), on the demo's runtime (simulated time: the
/// same arguments fly the same flight).
pub fn fly(
    scenario: impl AsRef<Path>,
    config: impl AsRef<Path>,
    seed: u64,
    duration_s: Option<f64>,
) -> Flight {
    let dir = tempfile::tempdir().unwrap();
    let under_root = |p: &Path| -> PathBuf { root().join(p) };
    let opts = DemoOptions {
        scenario: Some(under_root(scenario.as_ref())),
        config: Some(under_root(config.as_ref())),
        out: dir.path().to_path_buf(),
        clock: DemoClock::Lockstep,
        progress: false,
        duration_s,
        seed,
        ..Default::default()
    };
    let rt = demo::runtime(DemoClock::Lockstep).unwrap();
    rt.block_on(demo::run(&opts)).unwrap();
    let jsonl = std::fs::read_to_string(dir.path().join("flight.jsonl")).unwrap();
    let log = jsonl
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let summary =
        serde_json::from_slice(&std::fs::read(dir.path().join("summary.json")).unwrap()).unwrap();
    Flight {
        summary,
        log,
        jsonl,
    }
}

//! `irl-pilot report DIR`: the figures and one self-contained page,
//! `report.html`, from any records directory: a real flight's (`irl-pilot
//! run` leaves flight.jsonl, summary.json, checkpoint.json: no true mass,
//! no cost comparison) and the demo's alike, which calls the same code
//! with its cost comparison. Nothing but the records is read: the optimum
//! for the mass in use comes from the `solve` records and `summary.json`
//! `parameters`; records older than those are reported as such.
//!
//! - [`timeline`]: the events in time order, by part of the flight.
//! - [`phases`]: the reference tracking error per supervisor phase.
//! - [`optimum`]: the closed-form optimum the records allow.
//! - [`facts`]: the summary's facts as rows.
//! - [`html`]: the page.

use std::path::{Path, PathBuf};

use crate::plots::{self, Series};
use crate::record::{self, FlightRecord};

pub mod facts;
pub mod html;
pub mod optimum;
pub mod phases;
pub mod timeline;

/// The page's file name in the records directory.
pub const REPORT_FILE: &str = "report.html";

/// Errors of the report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The flight log is missing or unreadable.
    #[error(transparent)]
    Records(#[from] record::RecordError),
    /// summary.json is there but is not JSON.
    #[error("{path}: {reason}")]
    Summary {
        /// The file.
        path: String,
        /// The decoder's message.
        reason: String,
    },
    /// A figure could not be drawn.
    #[error(transparent)]
    Plot(#[from] plots::PlotError),
    /// The page could not be written.
    #[error("{path}: {source}")]
    Write {
        /// The file.
        path: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

/// One records directory, read.
#[derive(Debug, Clone)]
pub struct Flight {
    /// The directory.
    pub dir: PathBuf,
    /// flight.jsonl.
    pub records: Vec<FlightRecord>,
    /// summary.json (None: not written, e.g. the run was killed).
    pub summary: Option<serde_json::Value>,
}

/// The bars of a cost comparison (the demo's: cost (14) of each policy
/// from the same fresh error), and their unit.
#[derive(Debug, Clone, Default)]
pub struct CostBars {
    /// (policy, cost).
    pub bars: Vec<(String, f64)>,
    /// What the cost is.
    pub unit: String,
}

impl CostBars {
    /// The comparison the demo put in `summary.json` `cost` (none on a
    /// real flight, whose `cost.optimal` is null).
    pub fn from_summary(s: &serde_json::Value) -> Option<Self> {
        let c = s.get("cost")?;
        let g = |k: &str| c.get(k).and_then(|v| v.as_f64());
        g("optimal")?;
        let bars = [
            ("behaviour", "behaviour"),
            ("learned", "learned"),
            ("optimal", "optimal"),
            ("PX4 default", "px4_default"),
        ]
        .iter()
        .filter_map(|(n, k)| g(k).map(|v| (n.to_string(), v)))
        .collect();
        Some(Self {
            bars,
            unit: c["unit"].as_str().unwrap_or("cost (14)").to_string(),
        })
    }
}

/// Reads `dir`'s flight.jsonl (required) and summary.json (if any).
pub fn load(dir: &Path) -> Result<Flight, ReportError> {
    let records = record::read_flight_log(&dir.join("flight.jsonl"))?;
    let sp = dir.join("summary.json");
    let summary = match std::fs::read_to_string(&sp) {
        Ok(t) => Some(serde_json::from_str(&t).map_err(|e| ReportError::Summary {
            path: sp.display().to_string(),
            reason: e.to_string(),
        })?),
        Err(_) => None,
    };
    Ok(Flight {
        dir: dir.to_path_buf(),
        records,
        summary,
    })
}

/// Figures, with the caption the page gives them, in the page's order:
/// what was learned first, then how it flew.
const FIGURES: [(&str, &str); 7] = [
    ("weights", "The weights per policy iteration (paper Fig. 4): for each learning episode, the solve it ended with, from the actor it started from (iteration 0: the behaviour policy; after a payload change, the policy learned before it) to the learned weights. Black dashed: the closed-form optimum for the mass in use, drawn on top."),
    ("mass", "The mass used in (12) and the estimator's estimate (with the truth and the estimate's error when the SITL knew it); red lines: confirmed mass changes, grey: switches."),
    ("cost", "Cost (14) of the behaviour, learned, closed-form optimal and PX4-default policies flown from the same fresh error (the demo's comparison)."),
    ("trajectory_top", "Trajectory seen from above (paper Fig. 1): the vehicle (blue) on the reference figure-8 (black)."),
    ("trajectory_3d", "Trajectory in 3-D, east, up, north (paper Fig. 2)."),
    ("position", "Position against the reference per axis, NED (paper Fig. 3); grey lines are switches to a learned policy."),
    ("velocity", "Velocity per axis, NED."),
];

/// Writes the figures and `report.html` into `flight.dir`; returns the
/// files written. `costs`: the demo's comparison; None reads it from
/// `summary.json` when the demo left one there (a real flight has none).
pub fn write(flight: &Flight, costs: Option<&CostBars>) -> Result<Vec<PathBuf>, ReportError> {
    let series = Series::from_records(&flight.records);
    let summary = flight.summary.as_ref();
    let params = optimum::Parameters::from_summary(summary);
    let over_time = optimum::over_time(&series, params.as_ref());
    let from_summary = summary.and_then(CostBars::from_summary);
    let costs = costs.or(from_summary.as_ref()).cloned().unwrap_or_default();
    let mut files = plots::write_all(
        &flight.dir,
        &series,
        over_time.as_ref(),
        &costs.bars,
        &costs.unit,
    )?;
    let mut figures = Vec::new();
    for (name, caption) in FIGURES {
        let p = flight.dir.join(format!("{name}.svg"));
        if !files.contains(&p) {
            continue;
        }
        let svg = std::fs::read_to_string(&p).map_err(|source| ReportError::Write {
            path: p.display().to_string(),
            source,
        })?;
        let caption = if name == "weights" && series.solves.is_empty() {
            "The weights over time (these records have no solve records, so not per policy iteration)."
        } else {
            caption
        };
        figures.push((name.to_string(), caption.to_string(), inline_svg(&svg)));
    }
    let page = html::Page {
        dir: flight.dir.display().to_string(),
        records: flight.records.len(),
        summary,
        optimum: optimum::for_mass_in_use(summary, &series, params.as_ref()),
        notes: notes(flight, &series, params.as_ref(), !costs.bars.is_empty()),
        timeline: timeline::timeline(&flight.records),
        phases: phases::tracking_by_phase(&flight.records),
        figures,
    };
    let out = flight.dir.join(REPORT_FILE);
    std::fs::write(&out, html::render(&page)).map_err(|source| ReportError::Write {
        path: out.display().to_string(),
        source,
    })?;
    files.push(out);
    Ok(files)
}

/// An SVG file as an element inside the page: without its XML prolog.
fn inline_svg(svg: &str) -> String {
    match svg.find("<svg") {
        Some(i) => svg[i..].to_string(),
        None => String::new(),
    }
}

/// What these records cannot show, said on the page instead of guessed.
fn notes(
    flight: &Flight,
    s: &Series,
    params: Option<&optimum::Parameters>,
    costs: bool,
) -> Vec<String> {
    let mut n = Vec::new();
    if flight.summary.is_none() {
        n.push("No summary.json: the run did not end (killed, or still flying); the summary shows nothing.".into());
    } else if params.is_none() {
        n.push("summary.json has no `parameters` (records older than the report): the optimum for another mass and the behaviour gains are not known from these records.".into());
    }
    if s.solves.is_empty() {
        n.push(if s.learn_t_s.is_empty() {
            "No learning records: nothing was learned.".to_string()
        } else {
            "No `solve` records (records older than the report, or no solve was taken): the weights are drawn over time, not per policy iteration.".into()
        });
    }
    if !s.true_mass_kg.iter().any(|m| m.is_some()) {
        n.push("No true mass (a real flight): the mass figure shows the mass in (12) and the estimate only.".into());
    }
    if !costs {
        n.push("No cost comparison (a real flight cannot fly the optimum from the same error): the summary gives the mean cost rate per phase instead.".into());
    }
    n
}

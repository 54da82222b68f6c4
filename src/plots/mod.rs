//! The report's figures (the paper's Figures 1-5 and the mass estimate),
//! as PNG and SVG, from the JSONL flight log: a demo's and a real
//! flight's alike ([`crate::report`] draws them).
//!
//! PNG text needs a font: DejaVu Sans (assets/, with its license) is
//! compiled in and registered with plotters' ab_glyph backend.

use std::path::{Path, PathBuf};

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::record::FlightRecord;

pub mod iterations;
pub use iterations::SolveTrace;

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
pub(crate) const FAMILY: &str = "sans-serif";

/// Errors drawing a figure.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The drawing backend failed (file system, font).
    #[error("plot {file}: {reason}")]
    Draw {
        /// The output file.
        file: String,
        /// What failed.
        reason: String,
    },
}

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

/// Flight data arranged for plotting.
#[derive(Debug, Default, Clone)]
pub struct Series {
    /// State samples: t, pos NED, vel NED, reference NED.
    pub t_s: Vec<f64>,
    /// Positions, NED m.
    pub pos: Vec<[f64; 3]>,
    /// Velocities, NED m/s.
    pub vel: Vec<[f64; 3]>,
    /// Reference positions, NED m.
    pub reference: Vec<Option<[f64; 3]>>,
    /// Learning samples: time, s.
    pub learn_t_s: Vec<f64>,
    /// Weights (24) over time.
    pub weights: Vec<Vec<f64>>,
    /// Mass estimate, kg.
    pub mass_kg: Vec<f64>,
    /// True mass, kg.
    pub true_mass_kg: Vec<Option<f64>>,
    /// Mass estimator output, kg (None: estimator off).
    pub estimated_mass_kg: Vec<Option<f64>>,
    /// Switch times (s).
    pub switches_s: Vec<f64>,
    /// Confirmed mass changes (re-learning starts), s.
    pub mass_changes_s: Vec<f64>,
    /// The taken solves' iterates (the `solve` records).
    pub solves: Vec<SolveTrace>,
}

impl Series {
    /// From flight-log records.
    pub fn from_records(recs: &[FlightRecord]) -> Self {
        let mut s = Series::default();
        for r in recs {
            match r {
                FlightRecord::State {
                    t_s,
                    pos_ned_m,
                    vel_ned_mps,
                    ref_ned_m,
                    ..
                } => {
                    s.t_s.push(*t_s);
                    s.pos.push(*pos_ned_m);
                    s.vel.push(*vel_ned_mps);
                    s.reference.push(*ref_ned_m);
                }
                FlightRecord::Learning {
                    t_s,
                    weights,
                    mass_kg,
                    estimated_mass_kg,
                    true_mass_kg,
                    ..
                } => {
                    s.learn_t_s.push(*t_s);
                    s.weights.push(weights.clone());
                    s.mass_kg.push(*mass_kg);
                    s.estimated_mass_kg.push(*estimated_mass_kg);
                    s.true_mass_kg.push(*true_mass_kg);
                }
                FlightRecord::Event { t_s, kind, .. }
                    if *kind == crate::record::EventKind::Switch =>
                {
                    s.switches_s.push(*t_s)
                }
                FlightRecord::Event { t_s, kind, .. }
                    if *kind == crate::record::EventKind::MassChange =>
                {
                    s.mass_changes_s.push(*t_s)
                }
                FlightRecord::Solve {
                    t_s,
                    episode,
                    mass_kg,
                    iterates,
                    optimal,
                } => s.solves.push(SolveTrace {
                    t_s: *t_s,
                    episode: *episode,
                    mass_kg: *mass_kg,
                    iterates: iterates.clone(),
                    optimal: *optimal,
                }),
                _ => {}
            }
        }
        s
    }
}

pub(crate) fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-3);
    (lo - pad, hi + pad)
}

pub(crate) type DrawResult = Result<(), Box<dyn std::error::Error>>;

pub(crate) const AXIS_COLORS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
];

/// The legend's sample of a series: a 20 px line in its colour.
fn legend_swatch(col: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col)
}

/// The legend box every figure with labelled series uses.
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    c: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    c.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font((FAMILY, 14))
        .draw()?;
    Ok(())
}

fn top_view<DB: DrawingBackend>(a: &DrawingArea<DB, Shift>, s: &Series) -> DrawResult
where
    DB::ErrorType: 'static,
{
    a.fill(&WHITE)?;
    // East on x, north on y (a map view).
    let (x0, x1) = range(
        s.pos
            .iter()
            .map(|p| p[1])
            .chain(s.reference.iter().flatten().map(|p| p[1])),
    );
    let (y0, y1) = range(
        s.pos
            .iter()
            .map(|p| p[0])
            .chain(s.reference.iter().flatten().map(|p| p[0])),
    );
    let mut c = ChartBuilder::on(a)
        .caption("Trajectory, top view", (FAMILY, 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    c.configure_mesh()
        .x_desc("east (m)")
        .y_desc("north (m)")
        .label_style((FAMILY, 14))
        .draw()?;
    c.draw_series(LineSeries::new(
        s.reference.iter().flatten().map(|p| (p[1], p[0])),
        BLACK.stroke_width(1),
    ))?
    .label("reference")
    .legend(legend_swatch(BLACK));
    c.draw_series(LineSeries::new(
        s.pos.iter().map(|p| (p[1], p[0])),
        AXIS_COLORS[0].stroke_width(2),
    ))?
    .label("vehicle")
    .legend(legend_swatch(AXIS_COLORS[0]));
    draw_legend(&mut c)?;
    Ok(())
}

fn three_d<DB: DrawingBackend>(a: &DrawingArea<DB, Shift>, s: &Series) -> DrawResult
where
    DB::ErrorType: 'static,
{
    a.fill(&WHITE)?;
    let (x0, x1) = range(s.pos.iter().map(|p| p[1]));
    let (y0, y1) = range(s.pos.iter().map(|p| -p[2]));
    let (z0, z1) = range(s.pos.iter().map(|p| p[0]));
    let mut c = ChartBuilder::on(a)
        .caption("Trajectory, 3-D (east, up, north)", (FAMILY, 22))
        .margin(12)
        .build_cartesian_3d(x0..x1, y0..y1, z0..z1)?;
    c.configure_axes().label_style((FAMILY, 12)).draw()?;
    c.draw_series(LineSeries::new(
        s.reference.iter().flatten().map(|p| (p[1], -p[2], p[0])),
        BLACK.stroke_width(1),
    ))?;
    c.draw_series(LineSeries::new(
        s.pos.iter().map(|p| (p[1], -p[2], p[0])),
        AXIS_COLORS[0].stroke_width(2),
    ))?;
    Ok(())
}

fn vs_time<DB: DrawingBackend>(
    a: &DrawingArea<DB, Shift>,
    s: &Series,
    title: &str,
    unit: &str,
    data: &[[f64; 3]],
    reference: Option<&[Option<[f64; 3]>]>,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    a.fill(&WHITE)?;
    let rows = a.split_evenly((3, 1));
    let names = ["north", "east", "down"];
    let (t0, t1) = range(s.t_s.iter().copied());
    for (i, r) in rows.iter().enumerate() {
        let (y0, y1) = range(
            data.iter()
                .map(|p| p[i])
                .chain(reference.into_iter().flatten().flatten().map(|p| p[i])),
        );
        let mut c = ChartBuilder::on(r)
            .caption(if i == 0 { title } else { "" }, (FAMILY, 20))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(t0..t1, y0..y1)?;
        c.configure_mesh()
            .x_desc(if i == 2 { "time since boot (s)" } else { "" })
            .y_desc(format!("{} ({unit})", names[i]))
            .label_style((FAMILY, 13))
            .draw()?;
        if let Some(rf) = reference {
            c.draw_series(LineSeries::new(
                s.t_s
                    .iter()
                    .zip(rf)
                    .filter_map(|(t, p)| p.map(|p| (*t, p[i]))),
                BLACK.stroke_width(1),
            ))?;
        }
        c.draw_series(LineSeries::new(
            s.t_s.iter().zip(data).map(|(t, p)| (*t, p[i])),
            AXIS_COLORS[i].stroke_width(2),
        ))?;
        for sw in &s.switches_s {
            c.draw_series(LineSeries::new(
                [(*sw, y0), (*sw, y1)],
                RGBColor(120, 120, 120),
            ))?;
        }
    }
    Ok(())
}

/// The closed-form optimum (24 weights) at each learning record: it moves
/// with the mass, so after a payload change the learned weights are
/// compared with the optimum for the new mass.
pub type OptimumSeries = Vec<[f64; 24]>;

/// Vertical markers from `y0` to `y1` at the events: switches (grey),
/// confirmed mass changes (red).
fn event_markers(
    s: &Series,
    y0: f64,
    y1: f64,
) -> impl Iterator<Item = PathElement<(f64, f64)>> + '_ {
    let grey = s.switches_s.iter().map(|t| (*t, RGBColor(150, 150, 150)));
    let red = s.mass_changes_s.iter().map(|t| (*t, RGBColor(200, 40, 40)));
    grey.chain(red)
        .map(move |(t, col)| PathElement::new(vec![(t, y0), (t, y1)], col))
}

/// The weights against time, for records without `solve` records (older
/// directories); with the optimum when it is known.
fn weights_over_time<DB: DrawingBackend>(
    a: &DrawingArea<DB, Shift>,
    s: &Series,
    optimal: Option<&OptimumSeries>,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    a.fill(&WHITE)?;
    let halves = a.split_evenly((2, 1));
    let (t0, t1) = range(s.learn_t_s.iter().copied());
    // Actor: the linear weights per axis (index 9 + 5 i, 10 + 5 i).
    let actor_idx: Vec<usize> = (0..3).flat_map(|i| [9 + 5 * i, 10 + 5 * i]).collect();
    let critic_idx: Vec<usize> = vec![0, 3, 6];
    let optimal: &[[f64; 24]] = optimal.map(|o| o.as_slice()).unwrap_or_default();
    for (h, (title, idx)) in halves.iter().zip([
        (
            "Actor weights (linear terms, x/y/z) over time; optimum dashed where known",
            &actor_idx,
        ),
        (
            "Critic weights p11, p22, 2 p12 (x axis) over time; optimum dashed where known",
            &critic_idx,
        ),
    ]) {
        let (y0, y1) = range(
            s.weights
                .iter()
                .flat_map(|w| idx.iter().map(move |&k| w[k]))
                .chain(optimal.iter().flat_map(|o| idx.iter().map(move |&k| o[k]))),
        );
        let mut c = ChartBuilder::on(h)
            .caption(title, (FAMILY, 17))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(t0..t1, y0..y1)?;
        c.configure_mesh()
            .x_desc("time since boot (s)")
            .label_style((FAMILY, 13))
            .draw()?;
        c.draw_series(event_markers(s, y0, y1))?;
        for (n, &k) in idx.iter().enumerate() {
            let col = Palette99::pick(n).to_rgba();
            c.draw_series(LineSeries::new(
                s.learn_t_s.iter().zip(&s.weights).map(|(t, w)| (*t, w[k])),
                col.stroke_width(2),
            ))?;
            c.draw_series(DashedLineSeries::new(
                s.learn_t_s.iter().zip(optimal).map(|(t, o)| (*t, o[k])),
                6,
                4,
                col.stroke_width(1),
            ))?;
        }
    }
    Ok(())
}

fn cost_plot<DB: DrawingBackend>(
    a: &DrawingArea<DB, Shift>,
    costs: &[(String, f64)],
    unit: &str,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    a.fill(&WHITE)?;
    let max = costs.iter().map(|c| c.1).fold(0.0f64, f64::max).max(1e-9) * 1.15;
    let n = costs.len().max(1);
    let mut c = ChartBuilder::on(a)
        .caption(format!("Cost comparison ({unit})"), (FAMILY, 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((0..n).into_segmented(), 0.0..max)?;
    let labels: Vec<String> = costs.iter().map(|c| c.0.clone()).collect();
    c.configure_mesh()
        .disable_x_mesh()
        .x_label_formatter(&|v| match v {
            SegmentValue::CenterOf(i) => labels.get(*i).cloned().unwrap_or_default(),
            _ => String::new(),
        })
        .label_style((FAMILY, 14))
        .draw()?;
    c.draw_series(costs.iter().enumerate().map(|(i, (_, v))| {
        let col = Palette99::pick(i).to_rgba();
        Rectangle::new(
            [
                (SegmentValue::Exact(i), 0.0),
                (SegmentValue::Exact(i + 1), *v),
            ],
            col.filled(),
        )
    }))?;
    Ok(())
}

/// Clip of the mass-error panel, %.
const ERR_CLIP_PCT: f64 = 5.0;

/// Mass against time: the truth (demo), the estimator's output and the mass
/// used in (12), with the confirmed changes (red) and switches (grey)
/// marked; below, the estimate's error against the truth, %, where a
/// settling or biased estimate shows (the top panel hides it at this scale).
fn mass_plot<DB: DrawingBackend>(a: &DrawingArea<DB, Shift>, s: &Series) -> DrawResult
where
    DB::ErrorType: 'static,
{
    a.fill(&WHITE)?;
    // Lines 1 px wide: wider ones spike out of the chart at the steps in
    // plotters' bitmap backend (plotters-rs/plotters#549).
    let t = range(s.learn_t_s.iter().copied());
    // A real flight has no truth: the masses alone, no error panel.
    if !truth_known(s) {
        return mass_panel(a, s, t);
    }
    let (top, bottom) = a.split_vertically(a.dim_in_pixel().1 * 3 / 5);
    mass_panel(&top, s, t)?;
    mass_error_panel(&bottom, s, t)
}

/// The masses (truth, estimator, used in (12)) and the event markers.
fn mass_panel<DB: DrawingBackend>(
    top: &DrawingArea<DB, Shift>,
    s: &Series,
    (t0, t1): (f64, f64),
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let (y0, y1) = range(
        s.mass_kg
            .iter()
            .copied()
            .chain(s.true_mass_kg.iter().flatten().copied())
            .chain(s.estimated_mass_kg.iter().flatten().copied()),
    );
    let caption = if truth_known(s) {
        "Mass estimate and truth"
    } else {
        "Mass used in (12) and the estimator's estimate"
    };
    let mut c = ChartBuilder::on(top)
        .caption(caption, (FAMILY, 22))
        .margin(12)
        .x_label_area_size(if truth_known(s) { 30 } else { 40 })
        .y_label_area_size(60)
        .build_cartesian_2d(t0..t1, y0..y1)?;
    // Alone (no truth, no error panel below), it carries the time axis.
    c.configure_mesh()
        .x_desc(if truth_known(s) {
            ""
        } else {
            "time since boot (s)"
        })
        .y_desc("mass (kg)")
        .label_style((FAMILY, 14))
        .draw()?;
    c.draw_series(event_markers(s, y0, y1))?;
    let series = |v: &[Option<f64>]| -> Vec<(f64, f64)> {
        s.learn_t_s
            .iter()
            .zip(v)
            .filter_map(|(t, m)| m.map(|m| (*t, m)))
            .collect()
    };
    let truth = series(&s.true_mass_kg);
    let estimated = series(&s.estimated_mass_kg);
    if !truth.is_empty() {
        c.draw_series(LineSeries::new(
            truth.iter().copied(),
            BLACK.stroke_width(1),
        ))?
        .label("truth")
        .legend(legend_swatch(BLACK));
    }
    c.draw_series(LineSeries::new(
        s.learn_t_s.iter().zip(&s.mass_kg).map(|(t, m)| (*t, *m)),
        AXIS_COLORS[1].stroke_width(1),
    ))?
    .label("used in (12)")
    .legend(legend_swatch(AXIS_COLORS[1]));
    if !estimated.is_empty() {
        c.draw_series(LineSeries::new(
            estimated.iter().copied(),
            AXIS_COLORS[0].stroke_width(1),
        ))?
        .label("estimator")
        .legend(legend_swatch(AXIS_COLORS[0]));
    }
    draw_legend(&mut c)?;

    Ok(())
}

/// The truth is known (the SITL in-process).
fn truth_known(s: &Series) -> bool {
    s.true_mass_kg.iter().any(|m| m.is_some())
}

/// The estimator's error (or the mass used, without one) against the truth, %.
fn mass_error_panel<DB: DrawingBackend>(
    bottom: &DrawingArea<DB, Shift>,
    s: &Series,
    (t0, t1): (f64, f64),
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let err_pct: Vec<(f64, f64)> = s
        .learn_t_s
        .iter()
        .zip(&s.true_mass_kg)
        .zip(s.estimated_mass_kg.iter().zip(&s.mass_kg))
        .filter_map(|((t, truth), (est, used))| {
            let truth = (*truth)?;
            // Clipped: the few samples caught across a step would hide the rest.
            let e = (est.unwrap_or(*used) / truth - 1.0) * 100.0;
            Some((*t, e.clamp(-ERR_CLIP_PCT, ERR_CLIP_PCT)))
        })
        .collect();
    let (e0, e1) = range(err_pct.iter().map(|p| p.1).chain([-0.1, 0.1]));
    let mut c = ChartBuilder::on(bottom)
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(t0..t1, e0..e1)?;
    c.configure_mesh()
        .x_desc("time since boot (s)")
        .y_desc(format!("error (%, clipped at {ERR_CLIP_PCT})"))
        .label_style((FAMILY, 14))
        .draw()?;
    c.draw_series(LineSeries::new([(t0, 0.0), (t1, 0.0)], BLACK))?;
    c.draw_series(LineSeries::new(
        err_pct.iter().copied(),
        AXIS_COLORS[0].stroke_width(1),
    ))?;
    Ok(())
}

/// Draws one figure as `<dir>/<name>.png` and `<dir>/<name>.svg`.
fn both(
    dir: &Path,
    name: &str,
    size: (u32, u32),
    draw: &dyn Fn(&DrawingArea<BitMapBackend, Shift>) -> DrawResult,
    draw_svg: &dyn Fn(&DrawingArea<SVGBackend, Shift>) -> DrawResult,
) -> Result<Vec<PathBuf>, PlotError> {
    let png = dir.join(format!("{name}.png"));
    let svg = dir.join(format!("{name}.svg"));
    let err = |f: &Path, e: Box<dyn std::error::Error>| PlotError::Draw {
        file: f.display().to_string(),
        reason: e.to_string(),
    };
    {
        let a = BitMapBackend::new(&png, size).into_drawing_area();
        draw(&a).map_err(|e| err(&png, e))?;
        a.present().map_err(|e| err(&png, Box::new(e)))?;
    }
    {
        let a = SVGBackend::new(&svg, size).into_drawing_area();
        draw_svg(&a).map_err(|e| err(&svg, e))?;
        a.present().map_err(|e| err(&svg, Box::new(e)))?;
    }
    Ok(vec![png, svg])
}

/// Writes every figure into `dir`; returns the files written. The weights
/// figure is per policy iteration from the `solve` records; without them
/// (older records) over time, with `optimal` (the closed-form optimum at
/// each learning record, when known). `costs` are the bars of the cost
/// comparison (the demo's; none on a real flight: no cost figure). The
/// mass figure needs learning records, its error panel the truth.
pub fn write_all(
    dir: &Path,
    s: &Series,
    optimal: Option<&OptimumSeries>,
    costs: &[(String, f64)],
    cost_unit: &str,
) -> Result<Vec<PathBuf>, PlotError> {
    register_font();
    std::fs::create_dir_all(dir).map_err(|e| PlotError::Draw {
        file: dir.display().to_string(),
        reason: e.to_string(),
    })?;
    let mut out = Vec::new();
    macro_rules! fig {
        ($name:expr, $size:expr, $f:expr) => {
            out.extend(both(dir, $name, $size, &|a| $f(a), &|a| $f(a))?);
        };
    }
    fig!("trajectory_top", (800, 700), |a| top_view(a, s));
    fig!("trajectory_3d", (800, 700), |a| three_d(a, s));
    fig!("position", (1000, 800), |a| vs_time(
        a,
        s,
        "Position (NED) and reference",
        "m",
        &s.pos,
        Some(&s.reference)
    ));
    fig!("velocity", (1000, 800), |a| vs_time(
        a,
        s,
        "Velocity (NED)",
        "m/s",
        &s.vel,
        None
    ));
    if s.solves.is_empty() {
        fig!("weights", (1000, 800), |a| weights_over_time(a, s, optimal));
    } else {
        fig!("weights", (1000, 1000), |a| iterations::draw(a, &s.solves));
    }
    if !costs.is_empty() {
        fig!("cost", (800, 600), |a| cost_plot(a, costs, cost_unit));
    }
    if !s.learn_t_s.is_empty() {
        let h = if truth_known(s) { 700 } else { 450 };
        fig!("mass", (1000, h), |a| mass_plot(a, s));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_png_and_svg_with_text() {
        let mut recs = Vec::new();
        for i in 0..200 {
            let t = i as f64 * 0.1;
            recs.push(FlightRecord::State {
                t_s: t,
                pos_ned_m: [t.sin(), (2.0 * t).sin(), -0.5],
                vel_ned_mps: [t.cos(), 2.0 * (2.0 * t).cos(), 0.0],
                ref_ned_m: Some([t.sin(), (2.0 * t).sin(), -0.5]),
                thrust_norm: 0.5,
                phase: crate::supervisor::Phase::Learning,
            });
            recs.push(FlightRecord::Learning {
                t_s: t,
                phase: crate::supervisor::Phase::Learning,
                iteration: 1,
                bellman_residual: 0.0,
                cost_rate: 1.0,
                mass_kg: 1.1,
                estimated_mass_kg: Some(1.11),
                true_mass_kg: Some(1.121),
                weights: vec![0.1; 24],
                velocity_offset_ned_mps: None,
            });
        }
        let s = Series::from_records(&recs);
        let dir = tempfile::tempdir().unwrap();
        let files = write_all(
            dir.path(),
            &s,
            Some(&vec![[0.2; 24]; s.learn_t_s.len()]),
            &[("behaviour".into(), 1.2), ("learned".into(), 1.0)],
            "test",
        )
        .unwrap();
        assert_eq!(files.len(), 14);
        for f in &files {
            assert!(
                std::fs::metadata(f).unwrap().len() > 1000,
                "{}",
                f.display()
            );
        }
        let svg = std::fs::read_to_string(dir.path().join("trajectory_top.svg")).unwrap();
        assert!(svg.contains("north (m)"));
        let svg = std::fs::read_to_string(dir.path().join("mass.svg")).unwrap();
        assert!(svg.contains("used in (12)") && svg.contains("error (%"));
    }
}

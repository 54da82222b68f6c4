//! The weights figure per policy iteration (the paper's Fig. 4): for each
//! learning episode, the iterates of the solve it ended with, from the
//! actor it started from (iteration 0: the behaviour policy, or after a
//! payload change the policy learned before it) to the learned weights,
//! with the closed-form optimum for the mass in use drawn on top of them
//! and labelled. Episodes follow each other left to right.
//!
//! Over time the weights are flat from the first solve on (a batch solve
//! already reaches the optimum), so time says nothing about learning; the
//! iterations inside a solve do.

use plotters::coord::Shift;
use plotters::prelude::*;

use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{range, DrawResult, AXIS_COLORS, FAMILY};
use crate::irl::{Iterate, Weights};

/// One solve's trace, as the flight log's `solve` record holds it.
#[derive(Debug, Clone)]
pub struct SolveTrace {
    /// Vehicle time, s since boot.
    pub t_s: f64,
    /// Learning episode.
    pub episode: u64,
    /// Mass in (12), kg.
    pub mass_kg: f64,
    /// From iterate 0 (the initial actor) to the solution.
    pub iterates: Vec<Iterate>,
    /// The closed-form optimum for `mass_kg`.
    pub optimal: Weights,
}

/// The solve each episode ended with (its last taken solve: the one
/// switched in, when it was), in flight order.
pub fn last_per_episode(solves: &[SolveTrace]) -> Vec<&SolveTrace> {
    let mut out: Vec<&SolveTrace> = Vec::new();
    for s in solves {
        match out.last_mut() {
            Some(last) if last.episode == s.episode => *last = s,
            _ => out.push(s),
        }
    }
    out
}

/// One weight drawn: its name in the legend and how to read it from an
/// iterate (None: not in this iterate, the critic of iteration 0) and from
/// the optimum.
struct Curve {
    name: &'static str,
    color: RGBColor,
    get: fn(&Iterate) -> Option<f64>,
    opt: fn(&Weights) -> f64,
}

/// Where each episode starts on the x axis: one empty step between
/// episodes, so iteration 0 of the next stands apart.
fn offsets(eps: &[&SolveTrace]) -> Vec<usize> {
    let mut x = 0;
    eps.iter()
        .map(|e| {
            let at = x;
            x += e.iterates.len();
            at
        })
        .collect()
}

/// The figure: actor position weight, actor velocity weight (per axis),
/// critic (x axis), each against the policy iteration.
pub fn draw<DB: DrawingBackend>(a: &DrawingArea<DB, Shift>, solves: &[SolveTrace]) -> DrawResult
where
    DB::ErrorType: 'static,
{
    a.fill(&WHITE)?;
    let eps = last_per_episode(solves);
    let panels = a.split_evenly((3, 1));
    let axis_curve = |k: usize| -> [Curve; 3] {
        // K1/kappa (k = 0) or K2/kappa (k = 1) of each axis.
        let f: [fn(&Iterate) -> Option<f64>; 6] = [
            |i| Some(i.actor[0][0]),
            |i| Some(i.actor[1][0]),
            |i| Some(i.actor[2][0]),
            |i| Some(i.actor[0][1]),
            |i| Some(i.actor[1][1]),
            |i| Some(i.actor[2][1]),
        ];
        let o: [fn(&Weights) -> f64; 2] = [|w| w.actor[0][0], |w| w.actor[0][1]];
        let names = [["x", "y", "z"], ["x", "y", "z"]];
        [0, 1, 2].map(|ax| Curve {
            name: names[k][ax],
            color: AXIS_COLORS[ax],
            get: f[3 * k + ax],
            opt: o[k],
        })
    };
    let critic = [
        Curve {
            name: "p11",
            color: AXIS_COLORS[0],
            get: |i| i.critic.map(|c| c[0]),
            opt: |w| w.critic[0],
        },
        Curve {
            name: "p22",
            color: AXIS_COLORS[1],
            get: |i| i.critic.map(|c| c[3]),
            opt: |w| w.critic[3],
        },
        Curve {
            name: "2 p12",
            color: AXIS_COLORS[2],
            get: |i| i.critic.map(|c| c[6]),
            opt: |w| w.critic[6],
        },
    ];
    let titles = [
        "Actor position weight K1/kappa per axis, per policy iteration",
        "Actor velocity weight K2/kappa per axis, per policy iteration",
        "Critic weights (x axis), per policy iteration",
    ];
    let curves = [axis_curve(0), axis_curve(1), critic];
    for (i, (p, (title, cs))) in panels.iter().zip(titles.iter().zip(&curves)).enumerate() {
        panel(p, &eps, title, cs, i == 2)?;
    }
    Ok(())
}

/// One panel: each curve per iteration (solid, markers), the optimum of
/// each episode on top (black, dashed, labelled with its value and mass).
fn panel<DB: DrawingBackend>(
    a: &DrawingArea<DB, Shift>,
    eps: &[&SolveTrace],
    title: &str,
    curves: &[Curve],
    last: bool,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let off = offsets(eps);
    let n = eps.iter().map(|e| e.iterates.len()).sum::<usize>().max(2);
    let x1 = n as f64 - 0.5;
    let (y0, y1) = range(eps.iter().flat_map(|e| {
        curves.iter().flat_map(move |c| {
            e.iterates
                .iter()
                .filter_map(|i| (c.get)(i))
                .chain([(c.opt)(&e.optimal)])
        })
    }));
    // Room above the data for the episode labels and the legend.
    let (data_top, span) = (y1, y1 - y0);
    let y1 = y1 + span * 0.65;
    let local: Vec<(usize, usize)> = eps
        .iter()
        .zip(&off)
        .flat_map(|(e, &o)| (0..e.iterates.len()).map(move |j| (o + j, j)))
        .collect();
    let mut c = ChartBuilder::on(a)
        .caption(title, (FAMILY, 17))
        .margin(8)
        .x_label_area_size(if last { 40 } else { 26 })
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5..x1, y0..y1)?;
    c.configure_mesh()
        .x_labels(n + 1)
        .x_label_formatter(&|x| {
            let r = x.round();
            if (x - r).abs() > 1e-6 || r < 0.0 {
                return String::new();
            }
            local
                .iter()
                .find(|(g, _)| *g == r as usize)
                .map(|(_, j)| j.to_string())
                .unwrap_or_default()
        })
        .x_desc(if last {
            "policy iteration j within each episode (0: the actor the solve started from)"
        } else {
            ""
        })
        .label_style((FAMILY, 13))
        .draw()?;
    for (ci, cv) in curves.iter().enumerate() {
        // Side by side, so that equal curves (the three axes learn the
        // same gains) all show.
        let dx = (ci as f64 - 1.0) * 0.06;
        for (k, (e, &o)) in eps.iter().zip(&off).enumerate() {
            let pts: Vec<(f64, f64)> = e
                .iterates
                .iter()
                .enumerate()
                .filter_map(|(j, it)| (cv.get)(it).map(|v| ((o + j) as f64 + dx, v)))
                .collect();
            let col = cv.color;
            let s = c.draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(2)))?;
            if k == 0 {
                s.label(cv.name).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                });
            }
            match ci % 3 {
                0 => c.draw_series(pts.iter().map(|p| Circle::new(*p, 4, col.filled())))?,
                1 => c.draw_series(pts.iter().map(|p| TriangleMarker::new(*p, 5, col.filled())))?,
                _ => c.draw_series(pts.iter().map(|p| Cross::new(*p, 5, col.stroke_width(2))))?,
            };
        }
    }
    // The optimum last, so that it lies on top of learned weights that
    // reach it.
    let mut labelled = false;
    for (k, (e, &o)) in eps.iter().zip(&off).enumerate() {
        let (xa, xb) = (o as f64 - 0.3, (o + e.iterates.len() - 1) as f64 + 0.3);
        // One line per distinct optimum (the axes share theirs), named
        // when they differ (the critic's).
        let mut values: Vec<(&str, f64)> = curves
            .iter()
            .map(|cv| (cv.name, (cv.opt)(&e.optimal)))
            .collect();
        values.dedup_by(|a, b| (a.1 - b.1).abs() <= 1e-12 * b.1.abs().max(1.0));
        let named = values.len() > 1;
        let mut order: Vec<usize> = (0..values.len()).collect();
        order.sort_by(|a, b| values[*a].1.total_cmp(&values[*b].1));
        for (rank, &vi) in order.iter().enumerate() {
            let (name, v) = (values[vi].0, &values[vi].1);
            let s = c.draw_series(DashedLineSeries::new(
                [(xa, *v), (xb, *v)],
                7,
                4,
                BLACK.stroke_width(2),
            ))?;
            if !labelled {
                labelled = true;
                s.label("optimum for the mass in use")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
            }
            // Above the line, at its start (iteration 0 has no critic)
            // or, for every other value, at its end: near-equal optima
            // do not print over each other.
            let (x, h) = if rank % 2 == 0 {
                (xa, HPos::Left)
            } else {
                (xb, HPos::Right)
            };
            let style = (FAMILY, 12)
                .into_font()
                .color(&BLACK)
                .pos(Pos::new(h, VPos::Bottom));
            let text = if named {
                format!("{name} optimum {v:.4}")
            } else {
                format!("optimum {v:.4}")
            };
            c.draw_series([Text::new(text, (x, *v), style)])?;
        }
        c.draw_series([Text::new(
            format!("episode {}: m = {:.3} kg", k + 1, e.mass_kg),
            (o as f64 - 0.3, data_top + span * 0.04),
            (FAMILY, 13)
                .into_font()
                .color(&RGBColor(80, 80, 80))
                .pos(Pos::new(HPos::Left, VPos::Bottom)),
        )])?;
    }
    c.configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FAMILY, 13))
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace(episode: u64, t_s: f64) -> SolveTrace {
        SolveTrace {
            t_s,
            episode,
            mass_kg: 1.0,
            iterates: vec![],
            optimal: Weights {
                critic: [0.0; 9],
                actor: [[0.0; 5]; 3],
            },
        }
    }

    #[test]
    fn each_episode_keeps_its_last_solve() {
        let s = [trace(1, 1.0), trace(1, 2.0), trace(3, 3.0), trace(3, 4.0)];
        let t: Vec<f64> = last_per_episode(&s).iter().map(|s| s.t_s).collect();
        assert_eq!(t, vec![2.0, 4.0]);
    }
}

//! The dashboard: one panel per daemon, side by side, each with the words
//! of [`super::text`], the actor's distance to the optimum and the mass
//! over time; a footer with the keys.

use std::time::Duration;

use ratatui::layout::{Constraint, Direction, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Borders, Chart, Dataset, GraphType, Paragraph, Wrap};
use ratatui::Frame;

use super::model::{Fleet, Series, VehicleView};
use super::text;

/// Panels shown at once; with more daemons, those around the selected one.
const MAX_PANELS: usize = 4;
/// The actor-error plot's floor (log10), so a perfect fit is drawn.
const ERROR_FLOOR_LOG10: f64 = -5.0;

/// What the screen shows besides the fleet.
pub struct Screen<'a> {
    /// The link URL.
    pub url: &'a str,
    /// Index of the selected vehicle in the fleet's order.
    pub selected: usize,
    /// Monitor time.
    pub now: Duration,
    /// A line about the last key (a send error, say).
    pub notice: &'a str,
    /// Whether commands are signed.
    pub signed: bool,
}

/// Draws the whole screen.
pub fn draw(f: &mut Frame, fleet: &Fleet, s: &Screen) {
    let [main, footer] = Layout::default()
        .direction(Direction::Vertical)
        .constraints([Constraint::Min(10), Constraint::Length(2)])
        .areas(f.area());
    let vehicles: Vec<&VehicleView> = fleet.vehicles.values().collect();
    if vehicles.is_empty() {
        let p = Paragraph::new(format!(
            "listening on {} for irl-pilot daemons (component 191)...",
            s.url
        ))
        .block(
            Block::default()
                .borders(Borders::ALL)
                .title(" irl-pilot monitor "),
        );
        f.render_widget(p, main);
    } else {
        let first = s.selected.saturating_sub(MAX_PANELS - 1);
        let shown = &vehicles[first..vehicles.len().min(first + MAX_PANELS)];
        let cols = Layout::default()
            .direction(Direction::Horizontal)
            .constraints(vec![Constraint::Ratio(1, shown.len() as u32); shown.len()])
            .split(main);
        for (i, (v, area)) in shown.iter().zip(cols.iter()).enumerate() {
            panel(f, v, *area, first + i == s.selected, s.now);
        }
    }
    let keys = Line::from(vec![
        Span::styled(" ←/→ ", Style::default().add_modifier(Modifier::REVERSED)),
        Span::raw(" vehicle  "),
        Span::styled(" r ", Style::default().add_modifier(Modifier::REVERSED)),
        Span::raw(" re-learn  "),
        Span::styled(" p ", Style::default().add_modifier(Modifier::REVERSED)),
        Span::raw(" pause/resume learning  "),
        Span::styled(" h ", Style::default().add_modifier(Modifier::REVERSED)),
        Span::raw(" hand back  "),
        Span::styled(" q ", Style::default().add_modifier(Modifier::REVERSED)),
        Span::raw(" quit"),
    ]);
    let status = format!(
        " {}{}  {}  {}",
        s.url,
        if s.signed { " (signed)" } else { "" },
        match vehicles.get(s.selected) {
            Some(v) => format!("selected: system {}", v.sysid),
            None => String::new(),
        },
        s.notice
    );
    f.render_widget(Paragraph::new(vec![keys, Line::from(status)]), footer);
}

fn panel(f: &mut Frame, v: &VehicleView, area: Rect, selected: bool, now: Duration) {
    let border = if selected {
        Style::default()
            .fg(Color::Cyan)
            .add_modifier(Modifier::BOLD)
    } else {
        Style::default()
    };
    let title = format!(" system {} · {} ", v.sysid, v.phase().unwrap_or("-"));
    let block = Block::default()
        .borders(Borders::ALL)
        .border_style(border)
        .title(title);
    let inner = block.inner(area);
    f.render_widget(block, area);
    let [words, gains, err_chart, mass_chart, texts] = Layout::default()
        .direction(Direction::Vertical)
        .constraints([
            Constraint::Length(7),
            Constraint::Length(4),
            Constraint::Min(6),
            Constraint::Min(6),
            Constraint::Length(6),
        ])
        .areas(inner);
    let mut lines = vec![Line::from(text::phase_line(v))];
    lines.extend(text::learning_lines(v).into_iter().map(Line::from));
    lines.push(Line::from(text::link_line(v, now)));
    if let Some(c) = text::command_line(v) {
        lines.push(Line::styled(c, Style::default().fg(Color::Yellow)));
    }
    f.render_widget(Paragraph::new(lines).wrap(Wrap { trim: true }), words);
    f.render_widget(
        Paragraph::new(
            text::gain_lines(v)
                .into_iter()
                .map(Line::from)
                .collect::<Vec<_>>(),
        ),
        gains,
    );
    let err: Vec<(f64, f64)> = v
        .learning
        .actor_error
        .points
        .iter()
        .map(|&(t, e)| (t, e.max(1e-12).log10().max(ERROR_FLOOR_LOG10)))
        .collect();
    chart(
        f,
        err_chart,
        "actor gain error vs the optimum for the mass in use",
        &[("error", Color::Green, &err)],
        Some((ERROR_FLOOR_LOG10, 1.0)),
        &|y| format!("1e{y:.0}"),
    );
    let used = points(&v.learning.mass_used_kg);
    let est = points(&v.learning.mass_estimate_kg);
    // The mass in use drawn last: on top where the two agree.
    chart(
        f,
        mass_chart,
        "mass, kg",
        &[
            ("estimate", Color::Magenta, &est),
            ("in use", Color::Cyan, &used),
        ],
        None,
        &|y| format!("{y:.3}"),
    );
    let t: Vec<Line> = v
        .texts
        .iter()
        .rev()
        .take(texts.height as usize)
        .rev()
        .map(|t| Line::from(text::text_line(t)))
        .collect();
    f.render_widget(
        Paragraph::new(t).block(Block::default().borders(Borders::TOP).title(" messages ")),
        texts,
    );
}

fn points(s: &Series) -> Vec<(f64, f64)> {
    s.points.iter().copied().collect()
}

type Plot<'a> = (&'a str, Color, &'a [(f64, f64)]);

fn chart(
    f: &mut Frame,
    area: Rect,
    title: &str,
    plots: &[Plot],
    y: Option<(f64, f64)>,
    y_label: &dyn Fn(f64) -> String,
) {
    let all = || plots.iter().flat_map(|p| p.2.iter());
    let (t0, t1) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &(t, _)| {
        (a.min(t), b.max(t))
    });
    let (y0, y1) = y.unwrap_or_else(|| {
        let (lo, hi) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &(_, v)| {
            (a.min(v), b.max(v))
        });
        let pad = ((hi - lo) * 0.1).max(0.01);
        (lo - pad, hi + pad)
    });
    if !t0.is_finite() || !y0.is_finite() {
        f.render_widget(
            Paragraph::new("waiting for data").block(
                Block::default()
                    .borders(Borders::TOP)
                    .title(format!(" {title} ")),
            ),
            area,
        );
        return;
    }
    let t1 = t1.max(t0 + 1.0);
    let sets: Vec<Dataset> = plots
        .iter()
        .map(|(name, color, data)| {
            Dataset::default()
                .name(*name)
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::default().fg(*color))
                .data(data)
        })
        .collect();
    let label = |x: f64| Span::raw(format!("{x:.1}"));
    let c = Chart::new(sets)
        .hidden_legend_constraints((Constraint::Ratio(1, 2), Constraint::Ratio(1, 2)))
        .block(
            Block::default()
                .borders(Borders::TOP)
                .title(format!(" {title} ")),
        )
        .x_axis(Axis::default().bounds([t0, t1]).labels(vec![
            label(t0),
            Span::raw("vehicle time, s"),
            label(t1),
        ]))
        .y_axis(
            Axis::default()
                .bounds([y0, y1])
                .labels(vec![Span::raw(y_label(y0)), Span::raw(y_label(y1))]),
        );
    f.render_widget(c, area);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::telemetry;
    use mavlink::MavHeader;
    use ratatui::backend::TestBackend;
    use ratatui::Terminal;

    fn screen_text(fleet: &Fleet, selected: usize) -> String {
        let mut term = Terminal::new(TestBackend::new(200, 50)).unwrap();
        term.draw(|f| {
            draw(
                f,
                fleet,
                &Screen {
                    url: "udpin:0.0.0.0:14550",
                    selected,
                    now: Duration::from_secs(3),
                    notice: "",
                    signed: true,
                },
            )
        })
        .unwrap();
        let buf = term.backend().buffer().clone();
        let mut s = String::new();
        for y in 0..buf.area.height {
            for x in 0..buf.area.width {
                s.push_str(buf[(x, y)].symbol());
            }
            s.push('\n');
        }
        s
    }

    #[test]
    fn two_daemons_are_drawn_side_by_side() {
        let mut f = Fleet::default();
        for (sys, phase) in [(1u32, 2.0), (2, 0.0)] {
            let h = MavHeader {
                system_id: sys,
                component_id: 191,
                sequence: 0,
            };
            for k in 0..20u32 {
                let t = Duration::from_millis(250 * u64::from(k));
                f.on_frame(
                    t,
                    &h,
                    &telemetry::named_value(250 * k, "irl_phase", phase),
                    30,
                );
                let e = 0.5 * 0.5f32.powi(k as i32);
                f.on_frame(t, &h, &telemetry::named_value(250 * k, "irl_aerr", e), 30);
                f.on_frame(
                    t,
                    &h,
                    &telemetry::named_value(250 * k, "irl_mass", 1.121),
                    30,
                );
            }
        }
        let s = screen_text(&f, 1);
        let row = s
            .lines()
            .find(|l| l.contains("system 1 · learned"))
            .expect("panel 1");
        assert!(row.contains("system 2 · learning"), "side by side: {row}");
        assert!(s.contains("selected: system 2"), "{s}");
        assert!(s.contains("(signed)"));
        assert!(s.contains("actor gain error vs the optimum"));
        assert!(s.contains("1e-5") && s.contains("1.121"), "{s}");
    }

    #[test]
    fn an_empty_link_says_where_it_listens() {
        let s = screen_text(&Fleet::default(), 0);
        assert!(s.contains("listening on udpin:0.0.0.0:14550"), "{s}");
    }
}

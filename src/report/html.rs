//! `report.html`: one self-contained page (inline CSS and SVG; no file,
//! script or font from anywhere else), readable offline and attachable to
//! a flight's ticket as it is. Numbers the tests check are also carried in
//! `data-` attributes at full precision.

use std::fmt::Write;

use super::facts::{self, Row};
use super::phases::PhaseError;
use super::timeline::Entry;
use crate::irl::Weights;

/// Everything the page shows, gathered by [`super::write`].
pub struct Page<'a> {
    /// The records directory, as given.
    pub dir: String,
    /// Lines of flight.jsonl read.
    pub records: usize,
    /// `summary.json` (None: the run left none).
    pub summary: Option<&'a serde_json::Value>,
    /// The optimum for the mass in use, its mass and where it came from.
    pub optimum: Option<(Weights, f64, &'static str)>,
    /// What is missing from these records, said plainly.
    pub notes: Vec<String>,
    /// The event timeline.
    pub timeline: Vec<Entry>,
    /// The tracking error per phase.
    pub phases: Vec<PhaseError>,
    /// (id, caption, SVG text) per figure, in order.
    pub figures: Vec<(String, String, String)>,
}

/// Escapes text for HTML content and attribute values.
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

const STYLE: &str = "body{font-family:DejaVu Sans,Verdana,sans-serif;margin:24px auto;\
max-width:1200px;color:#222;font-size:14px}h1{font-size:24px;margin-bottom:4px}\
h2{font-size:19px;border-bottom:1px solid #ccc;padding-bottom:3px;margin-top:28px}\
table{border-collapse:collapse;margin:8px 0}td,th{padding:3px 10px;text-align:left;\
vertical-align:top;border-bottom:1px solid #eee}th{background:#f3f3f3}\
td.num{text-align:right;font-variant-numeric:tabular-nums}.facts td{max-width:400px}.facts th{max-width:250px}.src{color:#666}\
.notes{background:#fff6e0;border:1px solid #e8c76a;padding:6px 12px;margin:10px 0}\
.cols{display:flex;gap:32px;flex-wrap:wrap}.wcol{max-width:420px}.echo td{color:#999}\
.cat{font-weight:bold;white-space:nowrap}.c-failsafe .cat{color:#c62828}\
.c-switch .cat{color:#2e7d32}.c-mass .cat,.c-re-learning .cat{color:#6a1b9a}\
.c-take-over .cat,.c-hand-back .cat{color:#1565c0}.c-solve .cat{color:#777}\
.scroll{max-height:560px;overflow-y:auto;border:1px solid #ddd;display:inline-block}\
@media print{.scroll{max-height:none;overflow:visible}}figure{margin:18px 0}figcaption{color:#444;max-width:1000px}svg{max-width:100%;height:auto}";

/// The page.
pub fn render(p: &Page) -> String {
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>irl-pilot report: {}</title><style>{STYLE}</style></head><body>\n\
         <h1>irl-pilot flight report</h1>\n<p class=\"src\">Records: {} ({} lines of \
         flight.jsonl{}). Written by <code>irl-pilot report</code> from the records alone.</p>\n",
        esc(&p.dir),
        esc(&p.dir),
        p.records,
        if p.summary.is_some() {
            ", summary.json"
        } else {
            "; no summary.json"
        }
    );
    if !p.notes.is_empty() {
        h += "<div class=\"notes\"><b>Missing from these records</b><ul>";
        for n in &p.notes {
            let _ = write!(h, "<li>{}</li>", esc(n));
        }
        h += "</ul></div>\n";
    }
    summary(&mut h, p);
    timeline(&mut h, &p.timeline);
    phases(&mut h, &p.phases);
    h += "<h2 id=\"figures\">Figures</h2>\n";
    for (id, caption, svg) in &p.figures {
        let _ = writeln!(
            h,
            "<figure id=\"fig-{}\">{}<figcaption>{}</figcaption></figure>",
            esc(id),
            svg,
            esc(caption)
        );
    }
    h += "</body></html>\n";
    h
}

/// An enum as the records spell it (`mass_change`, `learned`).
pub fn word<T: serde::Serialize>(x: &T) -> String {
    serde_json::to_value(x)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

fn table(h: &mut String, class: &str, rows: &[Row]) {
    let _ = write!(h, "<table class=\"{class}\">");
    for (k, v) in rows {
        let _ = write!(h, "<tr><th>{}</th><td>{}</td></tr>", esc(k), esc(v));
    }
    h.push_str("</table>\n");
}

fn summary(h: &mut String, p: &Page) {
    h.push_str("<h2 id=\"summary\">Summary</h2>\n<div class=\"cols\"><div>");
    match p.summary {
        Some(s) => table(h, "facts", &facts::flight_rows(s)),
        None => h.push_str("<p>No summary.json in this directory.</p>"),
    }
    h.push_str("</div><div class=\"wcol\">");
    let learned = p.summary.and_then(facts::learned_weights);
    match (learned, &p.optimum) {
        (Some(l), o) => {
            let _ = write!(
                h,
                "<p><b>Learned vs optimal weights</b>{}</p>",
                match o {
                    Some((_, m, from)) => format!(
                        " (optimum for the mass in use, {m:.3} kg, from {})",
                        esc(from)
                    ),
                    None => " (the optimum for the mass in use is not in these records)".into(),
                }
            );
            h.push_str(
                "<table class=\"weights\"><tr><th>weight</th><th>learned</th>\
                 <th>optimal</th><th>error</th></tr>",
            );
            for r in facts::weight_rows(&l, o.as_ref().map(|o| &o.0)) {
                let _ = write!(
                    h,
                    "<tr><th>{}</th><td class=\"num\">{}</td><td class=\"num\">{}</td>\
                     <td class=\"num\">{}</td></tr>",
                    esc(&r[0]),
                    esc(&r[1]),
                    esc(&r[2]),
                    esc(&r[3])
                );
            }
            h.push_str("</table>");
        }
        (None, _) => h.push_str("<p>No learned weights recorded.</p>"),
    }
    h.push_str("</div></div>\n");
}

fn timeline(h: &mut String, t: &[Entry]) {
    let _ = write!(
        h,
        "<h2 id=\"timeline\">Event timeline</h2>\n<p>Every event of the flight log ({}), \
         in vehicle time since boot; muted rows are the STATUSTEXT that told the row above.</p>\n\
         <div class=\"scroll\"><table class=\"timeline\"><tr><th>t (s)</th><th>what</th><th>kind</th><th>text</th></tr>",
        t.len()
    );
    for e in t {
        let kind = word(&e.kind);
        let _ = writeln!(
            h,
            "<tr class=\"ev c-{}{}\" data-t=\"{}\" data-kind=\"{}\"><td class=\"num\">{:.2}</td>\
             <td class=\"cat\">{}</td><td>{}</td><td class=\"text\">{}</td></tr>",
            e.category.name(),
            if e.echo { " echo" } else { "" },
            e.t_s,
            esc(&kind),
            e.t_s,
            e.category.name(),
            esc(&kind),
            esc(&e.text)
        );
    }
    h.push_str("</table></div>\n");
}

fn phases(h: &mut String, p: &[PhaseError]) {
    h.push_str(
        "<h2 id=\"tracking\">Reference (figure-8) tracking error per phase</h2>\n\
         <p>|position - reference| over the logged states of each supervisor phase.</p>\n\
         <table class=\"phases\"><tr><th>phase</th><th>first state (s)</th><th>last state (s)</th>\
         <th>states</th><th>RMS (m)</th><th>max (m)</th></tr>",
    );
    for e in p {
        let name = word(&e.phase);
        let _ = writeln!(
            h,
            "<tr class=\"phase\" data-phase=\"{name}\" data-rms-m=\"{}\" data-max-m=\"{}\">\
             <th>{name}</th><td class=\"num\">{:.2}</td><td class=\"num\">{:.2}</td>\
             <td class=\"num\">{}</td><td class=\"num\">{:.5}</td><td class=\"num\">{:.5}</td></tr>",
            e.rms_m, e.max_m, e.span_s.0, e.span_s.1, e.samples, e.rms_m, e.max_m
        );
    }
    if p.is_empty() {
        h.push_str("<tr><td colspan=\"6\">No logged state with a reference.</td></tr>");
    }
    h.push_str("</table>\n");
}

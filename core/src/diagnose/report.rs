//! The diagnosis as a self-contained HTML report (inline SVG, no script, no external file).
use super::Diagnosis;

/// Escape text for HTML.
fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

pub(crate) fn params_text(p: &serde_json::Map<String, serde_json::Value>) -> String {
    p.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(" ")
}

/// A line chart: `series` of (label, colour, points) over a shared x axis.
fn line_chart(title: &str, x_label: &str, y_label: &str, series: &[(&str, &str, Vec<[f64; 2]>)], w: f64, h: f64) -> String {
    use core::fmt::Write;
    let (ml, mr, mt, mb) = (52.0, 12.0, 22.0, 34.0);
    let pts = series.iter().flat_map(|s| s.2.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in pts {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    if !x0.is_finite() {
        return String::new();
    }
    if y1 - y0 < 1e-9 {
        y1 = y0 + 1.0;
    }
    if x1 - x0 < 1e-9 {
        x1 = x0 + 1.0;
    }
    let sx = |x: f64| ml + (x - x0) / (x1 - x0) * (w - ml - mr);
    let sy = |y: f64| h - mb - (y - y0) / (y1 - y0) * (h - mt - mb);
    let mut s = format!(r#"<svg viewBox="0 0 {w} {h}" width="{w}" height="{h}" role="img"><title>{}</title>"#, esc(title));
    let _ = write!(s, r##"<text x="{ml}" y="14" class="t">{}</text>"##, esc(title));
    let _ = write!(s, r##"<rect x="{ml}" y="{mt}" width="{}" height="{}" fill="none" stroke="#bbb"/>"##, w - ml - mr, h - mt - mb);
    for k in 0..=4 {
        let y = y0 + (y1 - y0) * k as f64 / 4.0;
        let _ = write!(s, r##"<text x="{}" y="{}" class="a" text-anchor="end">{:.2}</text>"##, ml - 4.0, sy(y) + 3.0, y);
        let x = x0 + (x1 - x0) * k as f64 / 4.0;
        let _ = write!(s, r##"<text x="{}" y="{}" class="a" text-anchor="middle">{:.1}</text>"##, sx(x), h - mb + 13.0, x);
    }
    let _ = write!(s, r##"<text x="{}" y="{}" class="a" text-anchor="middle">{}</text>"##, (ml + w - mr) / 2.0, h - 4.0, esc(x_label));
    let _ = write!(
        s,
        r##"<text x="12" y="{}" class="a" transform="rotate(-90 12 {})" text-anchor="middle">{}</text>"##,
        (mt + h - mb) / 2.0,
        (mt + h - mb) / 2.0,
        esc(y_label)
    );
    for (i, (label, colour, p)) in series.iter().enumerate() {
        let d: Vec<String> = p.iter().map(|q| format!("{:.1},{:.1}", sx(q[0]), sy(q[1]))).collect();
        let _ = write!(s, r##"<polyline fill="none" stroke="{colour}" stroke-width="1.4" points="{}"/>"##, d.join(" "));
        let _ = write!(s, r##"<text x="{}" y="{}" class="a" fill="{colour}">{}</text>"##, w - mr - 150.0, mt + 12.0 + 12.0 * i as f64, esc(label));
    }
    s.push_str("</svg>");
    s
}

/// Horizontal bars: (label, value, highlighted), values as percent.
fn bar_chart(title: &str, bars: &[(String, f64, bool)], w: f64) -> String {
    use core::fmt::Write;
    let row = 18.0;
    let h = 30.0 + row * bars.len() as f64;
    let (ml, mr) = (130.0, 60.0);
    let hi = bars.iter().map(|b| b.1).fold(1.0f64, f64::max);
    let lo = bars.iter().map(|b| b.1).fold(0.0f64, f64::min);
    let sx = |v: f64| ml + (v - lo) / (hi - lo) * (w - ml - mr);
    let mut s = format!(r#"<svg viewBox="0 0 {w} {h}" width="{w}" height="{h}" role="img"><title>{}</title>"#, esc(title));
    let _ = write!(s, r##"<text x="4" y="14" class="t">{}</text>"##, esc(title));
    for (i, (label, v, mark)) in bars.iter().enumerate() {
        let y = 24.0 + row * i as f64;
        let (a, b) = (sx(0.0).min(sx(*v)), sx(0.0).max(sx(*v)));
        let colour = if *mark { "#c0392b" } else { "#7f8c8d" };
        let _ = write!(s, r##"<text x="{}" y="{}" class="a" text-anchor="end">{}</text>"##, ml - 6.0, y + 11.0, esc(label));
        let _ = write!(s, r##"<rect x="{a:.1}" y="{y}" width="{:.1}" height="{}" fill="{colour}"/>"##, (b - a).max(0.5), row - 5.0);
        let _ = write!(s, r##"<text x="{:.1}" y="{}" class="a">{:.1} %</text>"##, b + 4.0, y + 11.0, v);
    }
    let _ = write!(s, r##"<line x1="{0:.1}" x2="{0:.1}" y1="20" y2="{1}" stroke="#333"/>"##, sx(0.0), h - 4.0);
    s.push_str("</svg>");
    s
}

/// The workspace heat map: RMSE per 10 mm cell.
fn heat_map(d: &Diagnosis, w: f64) -> String {
    use core::fmt::Write;
    let cells: Vec<(f64, f64, &super::Region)> = d
        .regions
        .iter()
        .filter(|r| r.by == "workspace_mm")
        .filter_map(|r| {
            let mut it = r.bin.split(' ');
            let (_, xr, _, yr) = (it.next()?, it.next()?, it.next()?, it.next()?);
            let lo = |t: &str| -> Option<f64> { t.split("..").next()?.parse().ok() };
            Some((lo(xr)?, lo(yr)?, r))
        })
        .collect();
    if cells.is_empty() {
        return String::new();
    }
    let (x0, x1) = cells.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, c| (a.0.min(c.0), a.1.max(c.0 + 10.0)));
    let (y0, y1) = cells.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, c| (a.0.min(c.1), a.1.max(c.1 + 10.0)));
    let top = cells.iter().map(|c| c.2.rmse_mm).fold(1e-9, f64::max);
    let m = 40.0;
    let scale = (w - 2.0 * m) / (x1 - x0).max(y1 - y0);
    let h = (y1 - y0) * scale + 2.0 * m;
    let mut s = format!(r#"<svg viewBox="0 0 {w} {h:.0}" width="{w}" height="{h:.0}" role="img"><title>RMSE per workspace cell</title>"#);
    let _ = write!(s, r##"<text x="4" y="14" class="t">RMSE per 10 mm cell (darker: worse; max {top:.2} mm)</text>"##);
    for (x, y, r) in &cells {
        let a = (r.rmse_mm / top).clamp(0.0, 1.0);
        let (px, py) = (m + (x - x0) * scale, m + (y1 - y - 10.0) * scale);
        let _ = write!(
            s,
            r##"<rect x="{px:.1}" y="{py:.1}" width="{0:.1}" height="{0:.1}" fill="rgba(192,57,43,{a:.2})" stroke="#fff"><title>{1}: {2:.3} mm, {3} samples</title></rect>"##,
            10.0 * scale,
            esc(&r.bin),
            r.rmse_mm,
            r.samples
        );
    }
    let _ = write!(
        s,
        r##"<text x="{m}" y="{:.0}" class="a">x {x0}..{x1} mm</text><text x="{}" y="{m}" class="a">y {y1}</text><text x="{}" y="{:.0}" class="a">y {y0}</text>"##,
        h - 8.0,
        w - m + 2.0,
        w - m + 2.0,
        h - m
    );
    s.push_str("</svg>");
    s
}

/// The report's HTML: self-contained (inline SVG and style, no script).
pub fn html(d: &Diagnosis) -> String {
    let mut s = String::new();
    s.push_str(r#"<!doctype html><html lang="en"><head><meta charset="utf-8"><title>Sim-to-real gap diagnosis</title><style>body{font-family:system-ui,sans-serif;margin:1.5em;color:#222}"#);
    s.push_str(STYLE);
    s.push_str("</style></head><body>");
    s.push_str(&body(d));
    s.push_str("</body></html>\n");
    s
}

/// The report without its page around it (the playground shows this part).
pub fn body(d: &Diagnosis) -> String {
    use core::fmt::Write;
    let mut s = String::from(r#"<section class="diagnosis-report">"#);
    let winner = d.effects.iter().find(|e| e.name == d.verdict);
    let after = winner.map(|w| w.rmse_after_mm).unwrap_or(d.baseline_rmse_mm);
    let _ = write!(
        s,
        r#"<h2>Verdict: <span id="diagnosis-verdict" data-verdict="{0}">{0}</span> <small>{1}</small></h2>"#,
        esc(&d.verdict),
        esc(&params_text(&d.verdict_params))
    );
    if let Some(why) = &d.cannot_tell {
        let _ = write!(s, r#"<p class="note">{}</p>"#, esc(why));
    }
    let _ = write!(
        s,
        "<p>Held-out RMSE {:.3} mm before, {:.3} mm with the effect added ({} trials fitted the candidates, {} judged them; {} samples{}).</p>",
        d.baseline_rmse_mm,
        after,
        d.fit_trials.len(),
        d.held_trials.len(),
        d.samples,
        d.reference_rmse_mm.map(|r| format!("; on the reference logs the surrogate's RMSE is {r:.3} mm")).unwrap_or_default()
    );
    if let Some(note) = data_text(&d.data) {
        let _ = write!(s, r#"<p class="note">{}</p>"#, esc(&note));
    }
    for (i, e) in d.further.iter().enumerate() {
        let _ = write!(
            s,
            "<p>Then, with the earlier ones in place (round {}): <b class=\"further\">{}</b> {} (held-out RMSE to {:.3} mm).</p>",
            i + 2,
            esc(&e.name),
            esc(&params_text(&e.params)),
            e.rmse_after_mm
        );
    }
    match (&d.reference_rmse_mm, &d.reference_correction) {
        (None, _) => s.push_str(
            "<p class=\"note\">No reference logs were given: an error the surrogate already makes on its own rig reads here as an effect of the real one.</p>",
        ),
        (Some(_), Some(c)) => {
            let _ = write!(
                s,
                "<p class=\"note\">On the reference logs the surrogate already lacks <b>{}</b> {} (it takes their RMSE to {:.3} mm); that stays in place, after each candidate, while the rig's logs are diagnosed.</p>",
                esc(&c.name),
                esc(&params_text(&c.params)),
                c.rmse_after_mm
            );
        }
        (Some(_), None) => {
            s.push_str("<p class=\"note\">On the reference logs no candidate improves the surrogate: it is diagnosed on the rig's logs as it is.</p>")
        }
    }
    // Ranking.
    let bars: Vec<(String, f64, bool)> = d.effects.iter().map(|e| (e.name.clone(), 100.0 * e.shrink, e.passes)).collect();
    s.push_str("<div class=\"row\">");
    s.push_str(&bar_chart("Held-out shrink of each candidate (red: passes the evidence bar)", &bars, 460.0));
    s.push_str(&heat_map(d, 420.0));
    s.push_str("</div>");
    // Residual against time with the commands.
    let t = &d.trace;
    if !t.t_s.is_empty() {
        let ser = |v: &[f64]| t.t_s.iter().zip(v).map(|(a, b)| [*a, *b]).filter(|p| p[1].is_finite()).collect::<Vec<_>>();
        s.push_str(&line_chart(
            &format!("Residual on held-out trial {} (the worst one)", t.name),
            "time, s",
            "|residual|, mm",
            &[("before", "#c0392b", ser(&t.before_mm)), ("after", "#2471a3", ser(&t.after_mm))],
            900.0,
            220.0,
        ));
        let s1: Vec<f64> = t.servo_deg.iter().map(|c| c[0]).collect();
        let s3: Vec<f64> = t.servo_deg.iter().map(|c| c[1]).collect();
        s.push_str(&line_chart("Its commands", "time, s", "deg", &[("Servo1", "#555", ser(&s1)), ("Servo3", "#27ae60", ser(&s3))], 900.0, 180.0));
    }
    // Candidates table.
    s.push_str("<h3>Candidates, best first</h3><table id=\"diagnosis-effects\"><tr><th>effect</th><th>parameters (real fit)</th><th>k</th><th>RMSE after, mm</th><th>shrink</th><th>score</th>");
    s.push_str("</tr>");
    for e in &d.effects {
        let _ = write!(
            s,
            "<tr class=\"{}\"><td>{}</td><td>{}</td><td>{}</td><td>{:.3}</td><td>{:.1} %</td><td>{:.1}</td>",
            if e.passes { "pass" } else { "" },
            esc(&e.name),
            esc(&params_text(&e.params)),
            e.k,
            e.rmse_after_mm,
            100.0 * e.shrink,
            e.score
        );
        s.push_str("</tr>");
    }
    s.push_str("</table>");
    // Regions before and after.
    let _ = write!(s, "<h3>Where the error lies, and what the verdict changes there (held-out trials)</h3><table id=\"diagnosis-regions\"><tr><th>by</th><th>bin</th><th>samples</th><th>RMSE before</th><th>after</th></tr>");
    for r in d.regions_after.iter().filter(|r| r.by != "workspace_mm") {
        let _ = write!(
            s,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.3}</td><td>{:.3}</td></tr>",
            esc(&r.by),
            esc(&r.bin),
            r.samples,
            r.rmse_before_mm,
            r.rmse_after_mm
        );
    }
    s.push_str("</table>");
    // Lag correlation and spectrum.
    let lags: Vec<(String, String, Vec<[f64; 2]>)> = d
        .lag_correlation
        .iter()
        .map(|l| {
            (
                format!("Servo{} on {}", l.servo, l.axis),
                ["#c0392b", "#e67e22", "#2471a3", "#27ae60"][(l.servo as usize / 2) * 2 + usize::from(l.axis == "y")].to_string(),
                l.lags_s.iter().zip(&l.corr).map(|(a, b)| [*a, *b]).collect(),
            )
        })
        .collect();
    let lag_series: Vec<(&str, &str, Vec<[f64; 2]>)> = lags.iter().map(|(a, b, c)| (a.as_str(), b.as_str(), c.clone())).collect();
    s.push_str("<div class=\"row\">");
    s.push_str(&line_chart(
        "Residual against each servo's motion, by lag",
        "lag, s (positive: the residual follows)",
        "correlation",
        &lag_series,
        440.0,
        220.0,
    ));
    let total: f64 = d.spectrum.iter().map(|b| b.power_mm2).sum::<f64>().max(1e-300);
    let bands: Vec<(String, f64, bool)> =
        d.spectrum.iter().map(|b| (format!("{:.2}-{:.2} Hz", b.from_hz, b.to_hz), 100.0 * b.power_mm2 / total, false)).collect();
    s.push_str(&bar_chart("Residual power by frequency band", &bands, 440.0));
    s.push_str("</div>");
    match &d.grey_box {
        Some(g) => {
            let _ = write!(
                s,
                "<h3>Grey box</h3><p>The surrogate fine-tuned on the fitting trials (at most {} epochs) with {} in place: held-out RMSE <b>{:.3} mm</b>; fine-tuned the same way without: {:.3} mm; the operators alone on the surrogate as it is: {:.3} mm.</p>",
                g.epochs,
                esc(&if g.operators.is_empty() { "nothing".to_string() } else { g.operators.join(" and ") }),
                g.rmse_mm,
                g.black_box_rmse_mm,
                g.operators_only_rmse_mm
            );
        }
        None => s.push_str("<p class=\"note\">Grey box (the surrogate fine-tuned with the operator in place): run <code>catheter diagnose</code>; the page does not train.</p>"),
    }
    if !d.timings_s.is_empty() {
        let t: Vec<String> = d.timings_s.iter().map(|(k, v)| format!("{} {v:.2} s", esc(k))).collect();
        let _ = write!(s, "<p class=\"note\">Time: {}.</p>", t.join(", "));
    }
    s.push_str("</section>");
    s
}

/// The report's style (also used by the page).
pub const STYLE: &str = ".diagnosis-report svg{margin:4px 8px 4px 0;background:#fff}\
.diagnosis-report .t{font-size:12px;font-weight:600}.diagnosis-report .a{font-size:10px}.diagnosis-report table{border-collapse:collapse;font-size:12px;margin:6px 0}\
.diagnosis-report td,.diagnosis-report th{border-bottom:1px solid #ddd;padding:2px 8px;text-align:left}.diagnosis-report tr.pass td{font-weight:600}\
.diagnosis-report .row{display:flex;flex-wrap:wrap}.diagnosis-report .note{color:#666;font-size:12px}";

/// What the logs held that a clean log does not (dropped frames, gaps, sessions), in words;
/// `None` when there was nothing of the kind.
pub fn data_text(n: &super::data::DataNotes) -> Option<String> {
    let mut parts = Vec::new();
    if n.dropped_samples > 0 {
        parts.push(format!("{} samples without a position (frames the tracker dropped)", n.dropped_samples));
    }
    if n.gaps > 0 {
        parts.push(format!("{} gaps in the time stamps ({} samples after them left out: their windows reach across)", n.gaps, n.masked_after_gaps));
    }
    // Every trial on its own clock is no news; sessions of several trials are.
    if n.sessions.len() > 1 && n.sessions.iter().any(|s| s.trials > 1) {
        let list: Vec<String> = n.sessions.iter().map(|s| format!("{} trials from {}", s.trials, s.first)).collect();
        parts.push(format!("{} sessions, each timed from its start ({})", n.sessions.len(), list.join("; ")));
    }
    (!parts.is_empty()).then(|| {
        format!(
            "logs: {}; figures on the {} samples with a position; sampling interval {:.1} ms (jitter {:.1} ms)",
            parts.join(", "),
            n.observed_samples,
            1e3 * n.median_interval_s,
            1e3 * n.interval_jitter_s
        )
    })
}

/// The diagnosis as text, as `catheter diagnose` prints it.
pub fn text(d: &Diagnosis) -> String {
    use core::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "{} samples; {} trials fit the candidates, {} judge them", d.samples, d.fit_trials.len(), d.held_trials.len());
    if let Some(note) = data_text(&d.data) {
        let _ = writeln!(s, "{note}");
    }
    let _ = writeln!(
        s,
        "surrogate RMSE {:.3} mm on the held-out trials ({:.3} mm on all); its residual stays correlated over {:.1} samples",
        d.baseline_rmse_mm, d.all_trials_rmse_mm, d.correlation_samples
    );
    let _ = writeln!(s, "\nwhere the error lies (share of the squared error against share of the samples):");
    for r in d.regions.iter().filter(|r| r.share > r.sample_share).take(8) {
        let _ = writeln!(
            s,
            "  {:<20} {:<22} {:>5.1} % of error, {:>5.1} % of samples, RMSE {:.3} mm",
            r.by,
            r.bin,
            100.0 * r.share,
            100.0 * r.sample_share,
            r.rmse_mm
        );
    }
    match (d.reference_rmse_mm, &d.reference_correction) {
        (None, _) => {
            let _ = writeln!(s, "no reference logs (--sim): an error the surrogate already makes on its own rig reads as an effect");
        }
        (Some(r), Some(c)) => {
            let _ = writeln!(
                s,
                "reference logs: surrogate RMSE {r:.3} mm; it already lacks {} {} there ({:.3} mm with it), kept in place below",
                c.name,
                params_text(&c.params),
                c.rmse_after_mm
            );
        }
        (Some(r), None) => {
            let _ = writeln!(s, "reference logs: surrogate RMSE {r:.3} mm; no candidate improves it there");
        }
    }
    let _ = writeln!(s, "\ncandidates, best first (held-out RMSE after; shrink = 1 - after/before; score = BIC against none; * passes):");
    for e in &d.effects {
        let mark = if e.passes { '*' } else { ' ' };
        let _ = writeln!(s, " {mark}{:<16} {:>7.3} mm {:>6.1} % {:>9.1}  {}", e.name, e.rmse_after_mm, 100.0 * e.shrink, e.score, params_text(&e.params));
    }
    let _ = writeln!(s, "\nverdict: {} {}", d.verdict, params_text(&d.verdict_params));
    if let Some(why) = &d.cannot_tell {
        let _ = writeln!(s, "  {why}");
    }
    for (i, e) in d.further.iter().enumerate() {
        let _ =
            writeln!(s, "then, with the earlier ones in place (round {}): {} {} (RMSE to {:.3} mm)", i + 2, e.name, params_text(&e.params), e.rmse_after_mm);
    }
    if let Some(g) = &d.grey_box {
        let _ = writeln!(
            s,
            "grey box ({} epochs at most): fine-tuned with {} in place {:.3} mm, fine-tuned without {:.3} mm, the operators alone {:.3} mm",
            g.epochs,
            if g.operators.is_empty() { "nothing".to_string() } else { g.operators.join(" and ") },
            g.rmse_mm,
            g.black_box_rmse_mm,
            g.operators_only_rmse_mm
        );
    }
    if !d.timings_s.is_empty() {
        let t: Vec<String> = d.timings_s.iter().map(|(k, v)| format!("{k} {v:.2} s")).collect();
        let _ = writeln!(s, "time: {}", t.join(", "));
    }
    s
}

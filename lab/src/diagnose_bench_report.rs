//! The diagnose-bench's figures from its cases: detection curves, false alarms, confusion
//! matrices over seeds, and the curves as an SVG plot.

use catheter_core::surrogate::trial::Context as ModelContext;
use serde_json::{json, Value};
use std::fmt::Write;

/// One surrogate's figures.
pub struct Summary {
    /// Markdown tables, as printed.
    pub text: String,
    /// One line against the goals.
    pub headline: String,
    /// Per effect: the curve's points and its threshold.
    pub curves: Value,
    /// Per size: the confusion matrix over seeds.
    pub matrices: Value,
    /// The null cases: how many named something.
    pub false_alarms: Value,
    /// The surrogate's own held-out RMSE (mean over the null cases), mm.
    pub own_rmse_mm: f64,
}

fn short(n: &str) -> &str {
    match n {
        "hysteresis" => "hyst",
        "latency" => "lat",
        "backlash" => "back",
        "deadband" => "dead",
        "camera_offset" => "c.off",
        "camera_scale" => "c.scale",
        "camera_rotation" => "c.rot",
        "lens_distortion" => "lens",
        other => other,
    }
}

fn same_size(r: &Value, size: f64) -> bool {
    r["target_size_mm"].as_f64().is_some_and(|s| (s - size).abs() < 1e-9)
}

fn single(r: &Value, name: &str) -> bool {
    r["withheld"].as_str() == Some(name)
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    (!v.is_empty()).then(|| v[v.len() / 2])
}

fn pct(x: Option<f64>) -> String {
    x.map(|x| format!("{:.0} %", 100.0 * x)).unwrap_or("-".into())
}

/// The figures of one surrogate's `rows` over `sizes` and the effects `names`.
pub fn summarise(sizes: &[f64], names: &[&str], context: ModelContext, rows: &[Value]) -> Summary {
    let null_rows = |other: bool| -> Vec<&Value> {
        rows.iter()
            .filter(|r| r["target_size_mm"].is_null() && r["periods"].is_null() && r["withheld"].as_str().is_some_and(|w| w.contains("other") == other))
            .collect()
    };
    let own: Vec<f64> = null_rows(false).iter().filter_map(|r| r["baseline_rmse_mm"].as_f64()).collect();
    let own_rmse_mm = mean(&own).unwrap_or(f64::NAN);
    let half = own_rmse_mm / 2.0;
    let mut text = String::new();
    let _ = writeln!(text, "\n## {context} surrogate (own held-out RMSE {own_rmse_mm:.3} mm, mean of the null cases)\n");
    let _ = writeln!(text, "Detection curves: named on k of n seeds, parameter within 25 % on k, gap removed (mean), at each effect size\n");
    let _ = writeln!(
        text,
        "| effect | {} | smallest size named on every seed (and above), mm | / own RMSE | goal: <= {half:.3} mm, parameter within 25 % |",
        sizes.iter().map(|s| format!("{s} mm")).collect::<Vec<_>>().join(" | ")
    );
    let _ = writeln!(text, "|---|{}---|---|---|", "---|".repeat(sizes.len()));
    let mut curves = serde_json::Map::new();
    let mut met = 0;
    for name in names {
        let mut points = Vec::new();
        let mut cells = Vec::new();
        for &size in sizes {
            let rs: Vec<&Value> = rows.iter().filter(|r| single(r, name) && same_size(r, size)).collect();
            let named = rs.iter().filter(|r| r["named"] == true).count();
            let fits: Vec<&Value> = rs.iter().map(|r| &r["withheld_fits"][0]).collect();
            let has_param = fits.iter().any(|f| !f["param_ok"].is_null());
            let param_ok = fits.iter().filter(|f| f["param_ok"] == true).count();
            let mut errs: Vec<f64> = fits.iter().filter_map(|f| f["param_rel_error"].as_f64()).collect();
            let gaps: Vec<f64> = fits.iter().filter_map(|f| f["gap_shrink"].as_f64()).collect();
            let measured: Vec<f64> = rs.iter().filter_map(|r| r["size_mm"].as_f64()).collect();
            let gap = mean(&gaps);
            cells.push(format!(
                "{named}/{}{}{}",
                rs.len(),
                if has_param { format!(", {param_ok}") } else { String::new() },
                gap.map(|g| format!(", {}", pct(Some(g)))).unwrap_or_default()
            ));
            points.push(json!({
                "target_size_mm": size,
                "size_mm": mean(&measured),
                "seeds": rs.len(),
                "named": named,
                "param_ok": if has_param { json!(param_ok) } else { Value::Null },
                "param_rel_error_median": median(&mut errs),
                "gap_removed_mean": gap,
            }));
        }
        // The smallest size from which every size up is named on every seed.
        let all_named = |p: &Value| p["seeds"].as_u64().unwrap_or(0) > 0 && p["named"] == p["seeds"];
        let from = (0..points.len()).rev().take_while(|&i| all_named(&points[i])).last();
        let threshold = from.map(|i| sizes[i]);
        let goal = (0..points.len()).any(|i| {
            sizes[i] <= half
                && from.is_some_and(|f| i >= f)
                && (points[i]["param_ok"].is_null() || points[i]["param_ok"].as_u64() == points[i]["seeds"].as_u64())
        });
        met += usize::from(goal);
        let _ = writeln!(
            text,
            "| {name} | {} | {} | {} | {} |",
            cells.join(" | "),
            threshold.map(|t| format!("{t}")).unwrap_or("not named".into()),
            threshold.map(|t| format!("{:.2}", t / own_rmse_mm)).unwrap_or("-".into()),
            if goal { "met" } else { "not met" }
        );
        curves.insert(
            name.to_string(),
            json!({"points": points, "threshold_mm": threshold, "threshold_over_own_rmse": threshold.map(|t| t / own_rmse_mm), "goal_met": goal}),
        );
    }
    // The pairs.
    let pair_rows: Vec<&Value> = rows.iter().filter(|r| r["withheld"].as_str().is_some_and(|w| w.contains('+'))).collect();
    if !pair_rows.is_empty() {
        let _ = writeln!(text, "\nPairs (both among the first three named, round after round):\n\n| withheld | size each, mm | seed | named, round after round | both named |\n|---|---|---|---|---|");
        for r in &pair_rows {
            let rounds: Vec<&str> = r["named_in_rounds"].as_array().map(|a| a.iter().filter_map(|v| v.as_str()).collect()).unwrap_or_default();
            let _ = writeln!(
                text,
                "| {} | {} | {} | {} | {} |",
                r["withheld"].as_str().unwrap_or(""),
                r["target_size_mm"],
                r["seed"],
                rounds.join(", then "),
                if r["named"] == true { "yes" } else { "no" }
            );
        }
    }
    // False alarms.
    let alarms = |rs: &[&Value]| -> Value {
        let said: Vec<&str> = rs.iter().filter_map(|r| r["verdict"].as_str()).filter(|v| *v != "none").collect();
        json!({"seeds": rs.len(), "not_none": said.len(), "verdicts": said})
    };
    let (n0, n1) = (null_rows(false), null_rows(true));
    let false_alarms = json!({"shipped": alarms(&n0), "other_training_seed": alarms(&n1)});
    let fa = |k: &str| {
        format!("{} of {}{}", false_alarms[k]["not_none"], false_alarms[k]["seeds"], {
            let v: Vec<String> =
                false_alarms[k]["verdicts"].as_array().map(|a| a.iter().map(|v| v.as_str().unwrap_or("").to_string()).collect()).unwrap_or_default();
            if v.is_empty() {
                String::new()
            } else {
                format!(" ({})", v.join(", "))
            }
        })
    };
    let _ = writeln!(
        text,
        "\nFalse alarms (the null case names something): shipped surrogate {}; a surrogate of another training seed {}",
        fa("shipped"),
        fa("other_training_seed")
    );
    // Confusion matrices over seeds, one per size.
    let mut labels: Vec<&str> = vec!["none"];
    labels.extend(names.iter().copied());
    let mut matrices = serde_json::Map::new();
    for &size in sizes {
        // The last column: verdicts outside the effects run (with `--only`).
        let mut mat = vec![vec![0usize; labels.len() + 1]; labels.len()];
        for r in rows {
            let w = r["withheld"].as_str().unwrap_or("");
            let i = if r["target_size_mm"].is_null() && w == "none" {
                Some(0)
            } else if same_size(r, size) {
                labels.iter().position(|n| *n == w)
            } else {
                None
            };
            let j = labels.iter().position(|n| Some(*n) == r["verdict"].as_str()).unwrap_or(labels.len());
            if let Some(i) = i {
                mat[i][j] += 1;
            }
        }
        let _ = writeln!(text, "\nConfusion at {size} mm over seeds (rows: withheld; columns: verdict; `none` row: the null cases)\n");
        let _ = writeln!(
            text,
            "| withheld | {} | other |\n|---|{}",
            labels.iter().map(|n| short(n)).collect::<Vec<_>>().join(" | "),
            "---|".repeat(labels.len() + 1)
        );
        for (i, row) in mat.iter().enumerate() {
            let cells: Vec<String> = row
                .iter()
                .enumerate()
                .map(|(j, c)| {
                    if *c == 0 {
                        ".".into()
                    } else if i == j {
                        format!("**{c}**")
                    } else {
                        c.to_string()
                    }
                })
                .collect();
            let _ = writeln!(text, "| {} | {} |", labels[i], cells.join(" | "));
        }
        matrices.insert(format!("{size}"), json!({"rows": labels, "columns": labels.iter().copied().chain(["other"]).collect::<Vec<_>>(), "counts": mat}));
    }
    let headline = format!(
        "{met} of {} effects named on every seed at a size <= half the own RMSE ({half:.3} mm) with the parameter within 25 %; false alarms {} (shipped), {} (another training seed)",
        names.len(),
        fa("shipped"),
        fa("other_training_seed")
    );
    Summary { text, headline, curves: Value::Object(curves), matrices: Value::Object(matrices), false_alarms, own_rmse_mm }
}

/// A colour per effect (12, distinguishable).
const COLOURS: [&str; 12] =
    ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf", "#000000", "#aec7e8"];

/// The detection curves of every surrogate in `report` (its `curves`, `own_rmse_mm`): share of
/// seeds named against effect size on a log axis, one line per effect, one panel per
/// surrogate, the goal's half RMSE dashed.
pub fn plot_svg(sizes: &[f64], report: &serde_json::Map<String, Value>) -> String {
    let panels: Vec<(&String, &Value)> = report.iter().filter(|(_, v)| v.get("curves").is_some()).collect();
    let (pw, ph, left, top, bottom, legend_w) = (380.0, 300.0, 60.0, 40.0, 50.0, 150.0);
    let w = left + panels.len() as f64 * (pw + left) + legend_w;
    let h = top + ph + bottom;
    let lo = sizes.iter().cloned().fold(f64::INFINITY, f64::min) / 1.5;
    let hi = sizes.iter().cloned().fold(0.0, f64::max) * 1.5;
    let x_of = |s: f64| (s.ln() - lo.ln()) / (hi.ln() - lo.ln()) * pw;
    let y_of = |f: f64| ph * (1.0 - f);
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {w} {h}" width="{w}" height="{h}" font-family="sans-serif" font-size="12"><rect width="{w}" height="{h}" fill="white"/>"#
    );
    let mut names: Vec<String> = Vec::new();
    for (k, (context, v)) in panels.iter().enumerate() {
        let x0 = left + k as f64 * (pw + left);
        let own = v["own_rmse_mm"].as_f64().unwrap_or(f64::NAN);
        let _ = write!(s, r#"<g transform="translate({x0},{top})">"#);
        let _ = write!(s, r#"<text x="{}" y="-14" text-anchor="middle" font-size="14">{context} surrogate (own RMSE {own:.2} mm)</text>"#, pw / 2.0);
        // Grid and ticks: the sizes on x, every 20 % on y.
        for &t in sizes {
            let x = x_of(t);
            let _ =
                write!(s, r##"<line x1="{x}" y1="0" x2="{x}" y2="{ph}" stroke="#e4e4e4"/><text x="{x}" y="{}" text-anchor="middle">{t}</text>"##, ph + 16.0);
        }
        for i in 0..=5 {
            let f = i as f64 / 5.0;
            let y = y_of(f);
            let _ = write!(
                s,
                r##"<line x1="0" y1="{y}" x2="{pw}" y2="{y}" stroke="#e4e4e4"/><text x="-6" y="{}" text-anchor="end">{}</text>"##,
                y + 4.0,
                (f * 100.0).round()
            );
        }
        let _ = write!(s, r##"<rect width="{pw}" height="{ph}" fill="none" stroke="#444"/>"##);
        if own.is_finite() && own / 2.0 > lo && own / 2.0 < hi {
            let x = x_of(own / 2.0);
            let _ = write!(
                s,
                r##"<line x1="{x}" y1="0" x2="{x}" y2="{ph}" stroke="#444" stroke-dasharray="5,4"/><text x="{}" y="14" font-size="11">half own RMSE</text>"##,
                x + 4.0
            );
        }
        let _ =
            write!(s, r#"<text x="{}" y="{}" text-anchor="middle">effect size: RMS tip displacement over the session, mm (log)</text>"#, pw / 2.0, ph + 36.0);
        let _ = write!(s, r#"<text transform="translate(-42,{}) rotate(-90)" text-anchor="middle">seeds named, %</text>"#, ph / 2.0);
        if let Some(curves) = v["curves"].as_object() {
            for (i, (name, c)) in curves.iter().enumerate() {
                if !names.contains(name) {
                    names.push(name.clone());
                }
                let col = COLOURS[names.iter().position(|n| n == name).unwrap_or(i) % COLOURS.len()];
                let pts: Vec<(f64, f64)> = c["points"]
                    .as_array()
                    .map(|a| {
                        a.iter()
                            .filter_map(|p| {
                                let n = p["named"].as_f64()?;
                                let seeds = p["seeds"].as_f64().filter(|s| *s > 0.0)?;
                                Some((x_of(p["target_size_mm"].as_f64()?), y_of(n / seeds)))
                            })
                            .collect()
                    })
                    .unwrap_or_default();
                // A small vertical offset per effect so that coinciding lines stay visible.
                let dy = (i as f64 - 5.5) * 0.8;
                let path: Vec<String> = pts.iter().map(|(x, y)| format!("{x:.1},{:.1}", y + dy)).collect();
                let _ = write!(s, r#"<polyline points="{}" fill="none" stroke="{col}" stroke-width="1.8"/>"#, path.join(" "));
                for (x, y) in &pts {
                    let _ = write!(s, r#"<circle cx="{x:.1}" cy="{:.1}" r="2.6" fill="{col}"/>"#, y + dy);
                }
            }
        }
        s.push_str("</g>");
    }
    // The legend, outside the panels.
    let lx = left + panels.len() as f64 * (pw + left) - 20.0;
    for (i, name) in names.iter().enumerate() {
        let y = top + 10.0 + i as f64 * 20.0;
        let col = COLOURS[i % COLOURS.len()];
        let _ = write!(
            s,
            r#"<line x1="{lx}" y1="{y}" x2="{}" y2="{y}" stroke="{col}" stroke-width="2.5"/><text x="{}" y="{}">{name}</text>"#,
            lx + 22.0,
            lx + 28.0,
            y + 4.0
        );
    }
    s.push_str("</svg>\n");
    s
}

/// The latency in whole sampling periods: named on k of n seeds, its delay within 25 % on k,
/// at each of `periods` (empty where the run had no such case).
pub fn whole_periods(periods: &[f64], rows: &[Value]) -> String {
    let of = |p: f64| -> Vec<&Value> { rows.iter().filter(|r| r["periods"].as_f64().is_some_and(|q| (q - p).abs() < 1e-9)).collect() };
    if periods.iter().all(|&p| of(p).is_empty()) {
        return String::new();
    }
    let mut text = String::from("\nThe latency in whole periods: named on k of n seeds, delay within 25 % on k\n\n");
    let _ =
        writeln!(text, "| effect | {} |", periods.iter().map(|p| format!("{p} period{}", if *p == 1.0 { "" } else { "s" })).collect::<Vec<_>>().join(" | "));
    let _ = writeln!(text, "|---|{}", "---|".repeat(periods.len()));
    let cells: Vec<String> = periods
        .iter()
        .map(|&p| {
            let r = of(p);
            let named = r.iter().filter(|r| r["named"] == true).count();
            let ok = r.iter().filter(|r| r["named"] == true && r["withheld_fits"][0]["param_ok"] == true).count();
            format!("{named}, {ok} of {}", r.len())
        })
        .collect();
    let _ = writeln!(text, "| latency | {} |", cells.join(" | "));
    text
}

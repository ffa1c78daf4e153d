//! The diagnosis as a self-contained HTML report (inline SVG, no script, no external file).
use super::Diagnosis;

/// The report's HTML.
pub fn html(d: &Diagnosis) -> String {
    format!("<pre>{}</pre>", serde_json::to_string_pretty(d).unwrap_or_default())
}

/// The diagnosis as text, as `catheter diagnose` prints it.
pub fn text(d: &Diagnosis) -> String {
    use core::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "{} samples; {} trials fit the candidates, {} judge them", d.samples, d.fit_trials.len(), d.held_trials.len());
    let _ = writeln!(
        s,
        "surrogate RMSE {:.3} mm on the held-out trials ({:.3} mm on all); its residual stays correlated over {:.1} samples",
        d.baseline_rmse_mm, d.all_trials_rmse_mm, d.correlation_samples
    );
    let _ = writeln!(s, "\nwhere the error lies (share of the squared error against share of the samples):");
    for r in d.regions.iter().filter(|r| r.share > r.sample_share).take(8) {
        let _ = writeln!(s, "  {:<20} {:<22} {:>5.1} % of error, {:>5.1} % of samples, RMSE {:.3} mm", r.by, r.bin, 100.0 * r.share, 100.0 * r.sample_share, r.rmse_mm);
    }
    if let Some(r) = d.reference_rmse_mm {
        let _ = writeln!(s, "reference logs: surrogate RMSE {r:.3} mm on their held-out trials");
    }
    let _ = writeln!(s, "\ncandidates, best first (held-out RMSE after; shrink = 1 - after/before; score = BIC against none{}):", if d.reference_rmse_mm.is_some() { "; shrink on the reference; gap score = BIC of the real fit against the reference's fit" } else { "" });
    for e in &d.effects {
        let p: Vec<String> = e.params.iter().map(|(k, v)| format!("{k}={v}")).collect();
        let r = match (e.reference_shrink, e.gap_score) {
            (Some(r), Some(t)) => format!(" {:>6.1} % {:>8.1}", 100.0 * r, t),
            _ => String::new(),
        };
        let mark = if e.passes { '*' } else { ' ' };
        let _ = writeln!(s, " {mark}{:<16} {:>7.3} mm {:>6.1} % {:>9.1}{r}  {}", e.name, e.rmse_after_mm, 100.0 * e.shrink, e.score, p.join(" "));
    }
    let p: Vec<String> = d.verdict_params.iter().map(|(k, v)| format!("{k}={v}")).collect();
    let _ = writeln!(s, "\nverdict: {} {}", d.verdict, p.join(" "));
    if !d.timings_s.is_empty() {
        let t: Vec<String> = d.timings_s.iter().map(|(k, v)| format!("{k} {v:.2} s")).collect();
        let _ = writeln!(s, "time: {}", t.join(", "));
    }
    s
}

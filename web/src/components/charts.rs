//! The paper's regulation and path-following figures for the runs: X and Y against time with
//! the goal, the error against time, the actions against time; and the metrics table, laid out
//! as the paper's tables (one column per run).

use catheter_core::rig::PERIOD_S;
use catheter_core::runner::{Metrics, Trace};
use yew::prelude::*;

use crate::plot::{series_of, LinePlot, Series};
use crate::store::PageRef;

/// One run as the charts see it (its trace is read in place from the page).
#[derive(Clone, PartialEq)]
pub struct RunView {
    /// `td3 on the twin`.
    pub label: AttrValue,
    /// Its colour.
    pub colour: AttrValue,
    /// Its figures.
    pub metrics: Metrics,
}

/// The colours of the main run and the comparison.
pub const COLOURS: [&str; 2] = ["#c0392b", "#2980b9"];

/// The runs of `page` as the charts, the table and the workspace label them.
pub fn run_views(page: &PageRef) -> Vec<RunView> {
    page.get()
        .session
        .runs
        .iter()
        .enumerate()
        .map(|(i, r)| RunView { label: format!("{} on the {}", r.agent, r.plant).into(), colour: COLOURS[i.min(1)].into(), metrics: r.metrics() })
        .collect()
}

/// Properties of [`Charts`] and [`MetricsTable`].
#[derive(Properties, PartialEq, Clone)]
pub struct ChartsProps {
    /// The page, whose runs are drawn.
    pub page: PageRef,
    /// The runs, main first.
    pub runs: Vec<RunView>,
    /// A path task (the table shows the path figures).
    pub path: bool,
}

/// A run's series against time, through its kept points only ([`series_of`]).
fn over_time(name: impl Into<AttrValue>, colour: impl Into<AttrValue>, t: &Trace, f: impl Fn(usize) -> f64) -> Series {
    series_of(name, colour, t.true_mm.len(), |k| (k as f64 * PERIOD_S, f(k)))
}

/// Each plot's width: two to a row across the page's width (the window's, less the page's
/// margins), px.
pub fn plot_width() -> f64 {
    // The document's width without its scroll bar.
    let inner = web_sys::window().and_then(|w| w.document()).and_then(|d| d.document_element()).map_or(1100.0, |e| e.client_width() as f64);
    let page = inner.min(1400.0) - 40.0;
    libm::floor(((page - 24.0) / 2.0).clamp(420.0, 900.0))
}

const SECOND: [&str; 4] = ["#2980b9", "#16a085", "#8e44ad", "#7f8c8d"];

/// The shadow's colours (X, Y; its trail in the workspace is the first).
pub const SHADOW: [&str; 2] = ["#00a37a", "#7cb342"];

/// The colour of the shadow with a diagnosis's verdict in place.
pub const CALIBRATED: &str = "#6c3483";

/// The three time plots.
#[function_component(Charts)]
pub fn charts(p: &ChartsProps) -> Html {
    let mut xy: Vec<Series> = Vec::new();
    let mut err: Vec<Series> = Vec::new();
    let mut act: Vec<Series> = Vec::new();
    let mut dashed: Vec<AttrValue> = vec!["goal X".into(), "goal Y".into()];
    let page = p.page.get();
    for (i, (r, run)) in p.runs.iter().zip(&page.session.runs).enumerate() {
        let t = run.trace();
        let tag = if i == 0 { String::new() } else { format!(" ({})", r.label) };
        let (cx, cy) = if i == 0 { ("#8e44ad", "#d35400") } else { (SECOND[0], SECOND[1]) };
        xy.push(over_time(format!("X{tag}"), cx, t, |k| t.true_mm[k][0]));
        xy.push(over_time(format!("Y{tag}"), cy, t, |k| t.true_mm[k][1]));
        if i == 0 {
            xy.push(over_time("goal X", "#bbb", t, |k| t.goal_mm[k][0]));
            xy.push(over_time("goal Y", "#999", t, |k| t.goal_mm[k][1]));
        }
        err.push(over_time(r.label.clone(), r.colour.clone(), t, |k| t.error_mm[k]));
        let (c1, c3) = if i == 0 { ("#2c3e50", "#27ae60") } else { (SECOND[2], SECOND[3]) };
        let a1: AttrValue = format!("dθ1{tag}").into();
        let a3: AttrValue = format!("dθ3{tag}").into();
        if i > 0 {
            dashed.push(a1.clone());
            dashed.push(a3.clone());
        }
        act.push(over_time(a1, c1, t, |k| t.action_deg[k][0]));
        act.push(over_time(a3, c3, t, |k| t.action_deg[k][1]));
    }
    let width = plot_width();
    let current = page.shadow.current();
    let gap_plot = current.map(|c| {
        // The shadow's tip on the trial's own clock (its rows' times from its first).
        let n = c.shadow.len();
        let (pred, logged) = (c.shadow.predicted_mm(), c.shadow.logged_mm());
        if page.shadow.fed == Some(crate::shadow::Fed::Recording) {
            // A replayed recording: its own tip is the real one.
            xy.push(series_of("X recorded", "#8e44ad", n, |k| (c.t_s(k), logged[k][0])));
            xy.push(series_of("Y recorded", "#d35400", n, |k| (c.t_s(k), logged[k][1])));
        }
        dashed.extend(["X predicted".into(), "Y predicted".into()]);
        xy.push(series_of("X predicted", SHADOW[0], n, |k| (c.t_s(k), pred[k][0])));
        xy.push(series_of("Y predicted", SHADOW[1], n, |k| (c.t_s(k), pred[k][1])));
        // An unlogged row (no tip) is a gap in the line: NaN, which the canvas skips.
        let gap = |s: &catheter_core::surrogate::shadow::Shadow, k: usize| (c.t_s(k), s.gap_mm(k).unwrap_or(f64::NAN));
        let rmse = page.shadow.rmse_mm().unwrap_or(f64::NAN);
        let title = format!("The shadow's gap |real - predicted| (RMSE {rmse:.3} mm over {} rows of {} trials)", page.shadow.rows(), page.shadow.trials());
        let mut series: Vec<Series> = vec![series_of("gap", SHADOW[0], n, |k| gap(c.shadow, k))];
        if let Some(cal) = c.calibrated {
            series.push(series_of("gap, verdict in place", CALIBRATED, cal.len().min(logged.len()), |k| gap(cal, k)));
        }
        html! { <LinePlot id="plot-gap" title={title} labels={("t [s]".into(), "gap [mm]".into())} series={series} width={width}/> }
    });
    html! {
        <div class="plots">
            <LinePlot id="plot-xy" title="Tip X and Y against time, with the goal" labels={("t [s]".into(), "[mm]".into())} series={xy} dashed={dashed.clone()} width={width}/>
            { for gap_plot }
            <LinePlot id="plot-error" title="Distance to the goal" labels={("t [s]".into(), "|e| [mm]".into())} series={err} width={width}/>
            <LinePlot id="plot-actions" title="Actions" labels={("t [s]".into(), "[deg per step]".into())} series={act} dashed={dashed} width={width}/>
        </div>
    }
}

/// The metrics, as the paper's tables: one column per run.
#[function_component(MetricsTable)]
pub fn metrics_table(p: &ChartsProps) -> Html {
    let row = |name: &str, key: &'static str, f: &dyn Fn(&Metrics) -> String| {
        html! { <tr><th>{name.to_string()}</th>{ for p.runs.iter().map(|r| html! { <td data-key={key}>{f(&r.metrics)}</td> }) }</tr> }
    };
    let mm = |v: f64| format!("{v:.3}");
    html! {
        <table id="metrics" class="metrics">
            <tr><th></th>{ for p.runs.iter().map(|r| html! { <th style={format!("color: {}", r.colour)}>{r.label.clone()}</th> }) }</tr>
            { row("success", "success", &|m| if m.success { "yes".into() } else { "no".into() }) }
            { row("steps", "steps", &|m| m.steps.to_string()) }
            { if p.path { html! { <>
                { row("mean error ē [mm]", "mean_error_mm", &|m| mm(m.mean_error_mm)) }
                { row("max error [mm]", "max_error_mm", &|m| mm(m.max_error_mm)) }
                { row("waypoints reached", "reached", &|m| format!("{}/{}", m.reached, m.waypoints)) }
            </> } } else { html! {} } }
            { row("final |ex| [mm]", "final_ex_mm", &|m| mm(m.final_abs_error_mm[0])) }
            { row("final |ey| [mm]", "final_ey_mm", &|m| mm(m.final_abs_error_mm[1])) }
            { row("final |e| [mm]", "final_error_mm", &|m| mm(m.final_error_mm)) }
            { if p.path { html! {} } else { row("mean |e| [mm]", "mean_error_mm", &|m| mm(m.mean_error_mm)) } }
        </table>
    }
}

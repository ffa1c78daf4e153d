//! Minimal SVG line plots: the page draws with these and nothing else.

use yew::prelude::*;

/// Axis-aligned bounds of some points, padded by 5 %.
fn bounds(series: &[&[(f64, f64)]]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for s in series {
        for &(x, y) in s.iter() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if x0 > x1 {
        return (0.0, 1.0, 0.0, 1.0);
    }
    let (px, py) = (((x1 - x0) * 0.05).max(1e-6), ((y1 - y0) * 0.05).max(1e-6));
    (x0 - px, x1 + px, y0 - py, y1 + py)
}

/// Most points a plotted line draws: a longer series is drawn through every k-th point and its
/// last (a plot is a few hundred pixels wide; drawing more only costs frames).
pub const MAX_DRAWN_POINTS: usize = 600;

/// Every k-th point of `pts` and the last, at most about `max` in all.
pub fn decimated<T>(pts: &[T], max: usize) -> impl Iterator<Item = &T> {
    let k = pts.len().div_ceil(max.max(1)).max(1);
    let last = pts.len().saturating_sub(1);
    pts.iter().enumerate().filter(move |(i, _)| i % k == 0 || *i == last).map(|(_, p)| p)
}

/// One series: (name, colour, points).
pub type Series = (AttrValue, AttrValue, Vec<(f64, f64)>);

/// Properties of a [`LinePlot`].
#[derive(Properties, PartialEq, Clone)]
pub struct PlotProps {
    /// Title above the plot.
    pub title: AttrValue,
    /// Axis labels (x, y), with units.
    pub labels: (AttrValue, AttrValue),
    /// The series drawn.
    pub series: Vec<Series>,
    /// Keep x and y at the same scale (for positions).
    #[prop_or_default]
    pub equal_aspect: bool,
    /// Names of the series drawn dashed (goals and references).
    #[prop_or_default]
    pub dashed: Vec<AttrValue>,
    /// The element id of the figure.
    #[prop_or_default]
    pub id: Option<AttrValue>,
}

/// A line plot with ticks at the ends of each axis.
#[function_component(LinePlot)]
pub fn line_plot(p: &PlotProps) -> Html {
    let (w, h, m) = (380.0, 240.0, 44.0);
    let refs: Vec<&[(f64, f64)]> = p.series.iter().map(|s| s.2.as_slice()).collect();
    let (mut x0, mut x1, mut y0, mut y1) = bounds(&refs);
    if p.equal_aspect {
        let (sx, sy) = ((x1 - x0) / (w - 2.0 * m), (y1 - y0) / (h - 2.0 * m));
        let s = sx.max(sy);
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        x0 = cx - s * (w - 2.0 * m) / 2.0;
        x1 = cx + s * (w - 2.0 * m) / 2.0;
        y0 = cy - s * (h - 2.0 * m) / 2.0;
        y1 = cy + s * (h - 2.0 * m) / 2.0;
    }
    let sx = move |x: f64| m + (x - x0) / (x1 - x0) * (w - 2.0 * m);
    let sy = move |y: f64| h - m - (y - y0) / (y1 - y0) * (h - 2.0 * m);
    let lines = p.series.iter().map(|(name, colour, pts)| {
        let d: String = decimated(pts, MAX_DRAWN_POINTS).map(|&(x, y)| format!("{:.1},{:.1} ", sx(x), sy(y))).collect();
        let dash = p.dashed.contains(name).then_some("5 4");
        html! { <polyline class="series" data-name={name.clone()} points={d} fill="none" stroke={colour.clone()} stroke-width="1.5" stroke-dasharray={dash}/> }
    });
    let legend = p.series.iter().enumerate().map(|(i, (name, colour, _))| {
        html! { <text x={format!("{}", w - m - 4.0)} y={format!("{}", m + 14.0 * i as f64)} text-anchor="end" fill={colour.clone()} font-size="12">{name.clone()}</text> }
    });
    let fmt = |v: f64, span: f64| {
        if span < 5.0 {
            format!("{v:.2}")
        } else if span < 50.0 {
            format!("{v:.1}")
        } else {
            format!("{v:.0}")
        }
    };
    let (tx, ty) = (|v: f64| fmt(v, x1 - x0), |v: f64| fmt(v, y1 - y0));
    html! {
        <figure class="plot" id={p.id.clone()}>
            <figcaption>{p.title.clone()}</figcaption>
            <svg viewBox={format!("0 0 {w} {h}")} width={w.to_string()} height={h.to_string()}>
                <rect x={m.to_string()} y={m.to_string()} width={(w - 2.0 * m).to_string()} height={(h - 2.0 * m).to_string()} fill="#fbfbfd" stroke="#bbb"/>
                { for lines }
                { for legend }
                <text x={m.to_string()} y={(h - m + 16.0).to_string()} font-size="11">{tx(x0)}</text>
                <text x={(w - m).to_string()} y={(h - m + 16.0).to_string()} font-size="11" text-anchor="end">{tx(x1)}</text>
                <text x={(m - 4.0).to_string()} y={(h - m).to_string()} font-size="11" text-anchor="end">{ty(y0)}</text>
                <text x={(m - 4.0).to_string()} y={(m + 10.0).to_string()} font-size="11" text-anchor="end">{ty(y1)}</text>
                <text x={(w / 2.0).to_string()} y={(h - 8.0).to_string()} font-size="12" text-anchor="middle">{p.labels.0.clone()}</text>
                <text x="12" y={(h / 2.0).to_string()} font-size="12" text-anchor="middle" transform={format!("rotate(-90 12 {})", h / 2.0)}>{p.labels.1.clone()}</text>
            </svg>
        </figure>
    }
}

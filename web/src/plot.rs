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
}

/// A line plot with ticks at the ends of each axis.
#[function_component(LinePlot)]
pub fn line_plot(p: &PlotProps) -> Html {
    let (w, h, m) = (420.0, 300.0, 44.0);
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
        let d: String = pts.iter().map(|&(x, y)| format!("{:.1},{:.1} ", sx(x), sy(y))).collect();
        html! { <polyline class="series" data-name={name.clone()} points={d} fill="none" stroke={colour.clone()} stroke-width="1.5"/> }
    });
    let legend = p.series.iter().enumerate().map(|(i, (name, colour, _))| {
        html! { <text x={format!("{}", w - m - 4.0)} y={format!("{}", m + 14.0 * i as f64)} text-anchor="end" fill={colour.clone()} font-size="12">{name.clone()}</text> }
    });
    let tick = |v: f64| format!("{v:.0}");
    html! {
        <figure class="plot">
            <figcaption>{p.title.clone()}</figcaption>
            <svg viewBox={format!("0 0 {w} {h}")} width={w.to_string()} height={h.to_string()}>
                <rect x={m.to_string()} y={m.to_string()} width={(w - 2.0 * m).to_string()} height={(h - 2.0 * m).to_string()} fill="#fbfbfd" stroke="#bbb"/>
                { for lines }
                { for legend }
                <text x={m.to_string()} y={(h - m + 16.0).to_string()} font-size="11">{tick(x0)}</text>
                <text x={(w - m).to_string()} y={(h - m + 16.0).to_string()} font-size="11" text-anchor="end">{tick(x1)}</text>
                <text x={(m - 4.0).to_string()} y={(h - m).to_string()} font-size="11" text-anchor="end">{tick(y0)}</text>
                <text x={(m - 4.0).to_string()} y={(m + 10.0).to_string()} font-size="11" text-anchor="end">{tick(y1)}</text>
                <text x={(w / 2.0).to_string()} y={(h - 8.0).to_string()} font-size="12" text-anchor="middle">{p.labels.0.clone()}</text>
                <text x="12" y={(h / 2.0).to_string()} font-size="12" text-anchor="middle" transform={format!("rotate(-90 12 {})", h / 2.0)}>{p.labels.1.clone()}</text>
            </svg>
        </figure>
    }
}

//! SVG line plots with real axes: ticks at round numbers, a light grid, the units on each axis
//! and a legend beside the plot area, so it never covers a line.
//!
//! The lines are drawn incrementally: their points are written in data units inside a group
//! whose `transform` maps data to pixels, and each line is cut into polylines of
//! [`CHUNK_POINTS`] points. While a run grows, the finished polylines keep the same `points`
//! (even when the axes rescale: only the group's transform changes), so Yew leaves them alone
//! and a redraw writes the last polyline and the transform.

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

/// Points per polyline of a drawn line (see the module doc).
pub const CHUNK_POINTS: usize = 64;

/// Every k-th point of `pts` and the last, at most about `max` in all; k is a power of two,
/// so that the points kept stay the same while the series grows (until k doubles).
pub fn decimated<T>(pts: &[T], max: usize) -> impl Iterator<Item = &T> {
    let k = pts.len().div_ceil(max.max(1)).max(1).next_power_of_two();
    let last = pts.len().saturating_sub(1);
    pts.iter().enumerate().filter(move |(i, _)| i % k == 0 || *i == last).map(|(_, p)| p)
}

/// An axis's ticks: their step and their values.
#[derive(Clone, Debug, PartialEq)]
pub struct Ticks {
    /// The step between ticks (1, 2 or 5 times a power of ten).
    pub step: f64,
    /// The ticks, ascending.
    pub values: Vec<f64>,
}

impl Ticks {
    /// A tick's label with the decimals the step needs.
    pub fn label(&self, v: f64) -> String {
        tick_label(v, self.step)
    }
}

/// `pts` cut into polylines of [`CHUNK_POINTS`] segments; consecutive pieces share their
/// joining point, so the line has no gaps, and a growing series changes only its last piece.
pub fn chunks<T>(pts: &[T]) -> impl Iterator<Item = &[T]> {
    (0..pts.len().saturating_sub(1)).step_by(CHUNK_POINTS).map(move |start| &pts[start..(start + CHUNK_POINTS + 1).min(pts.len())])
}

/// Round-number ticks inside `[lo, hi]`: the largest step of 1, 2 or 5 times a power of ten
/// that still cuts the range into at least `n - 1` intervals.
pub fn ticks(lo: f64, hi: f64, n: usize) -> Ticks {
    if !lo.is_finite() || !hi.is_finite() || hi <= lo {
        return Ticks { step: 1.0, values: Vec::new() };
    }
    let span = hi - lo;
    let want = n.max(2) as f64 - 1.0;
    let mut mag = libm::pow(10.0, libm::floor(libm::log10(span)));
    let step = loop {
        if let Some(s) = [5.0, 2.0, 1.0].into_iter().map(|m| m * mag).find(|s| span / s >= want * (1.0 - 1e-9)) {
            break s;
        }
        mag /= 10.0;
    };
    let first = libm::ceil(lo / step - 1e-9);
    let values = (0..)
        .map(|i| (first + i as f64) * step)
        .take_while(|v| *v <= hi + step * 1e-9)
        // -0 shows as 0.
        .map(|v| if v.abs() < step * 1e-9 { 0.0 } else { v })
        .collect();
    Ticks { step, values }
}

/// A tick's label with the decimals its step needs.
pub fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 { 0 } else { (-libm::floor(libm::log10(step))) as usize };
    format!("{v:.decimals$}")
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

/// The plot's frame, px: width, height, and the margins (left, right, top, bottom); the legend
/// sits in the right margin.
const W: f64 = 520.0;
const H: f64 = 250.0;
const LEFT: f64 = 52.0;
const RIGHT: f64 = 178.0;
const TOP: f64 = 12.0;
const BOTTOM: f64 = 40.0;

/// A line plot with axes (see the module doc).
#[function_component(LinePlot)]
pub fn line_plot(p: &PlotProps) -> Html {
    let (pw, ph) = (W - LEFT - RIGHT, H - TOP - BOTTOM);
    let refs: Vec<&[(f64, f64)]> = p.series.iter().map(|s| s.2.as_slice()).collect();
    let (mut x0, mut x1, mut y0, mut y1) = bounds(&refs);
    if p.equal_aspect {
        let s = ((x1 - x0) / pw).max((y1 - y0) / ph);
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        (x0, x1, y0, y1) = (cx - s * pw / 2.0, cx + s * pw / 2.0, cy - s * ph / 2.0, cy + s * ph / 2.0);
    }
    let (ax, ay) = (pw / (x1 - x0), -ph / (y1 - y0));
    let sx = move |x: f64| LEFT + (x - x0) * ax;
    let sy = move |y: f64| TOP + ph + (y - y0) * ay;
    // Data to pixels: x' = ax x + (LEFT - ax x0), y' = ay y + (TOP + ph - ay y0).
    let transform = format!("matrix({ax} 0 0 {ay} {} {})", LEFT - ax * x0, TOP + ph - ay * y0);
    let lines = p.series.iter().map(|(name, colour, pts)| {
        let kept: Vec<&(f64, f64)> = decimated(pts, MAX_DRAWN_POINTS).collect();
        let dash = p.dashed.contains(name).then_some("5 4");
        let chunks = chunks(&kept).map(|piece| {
            let d: String = piece.iter().map(|&&(x, y)| format!("{x},{y} ")).collect();
            html! { <polyline points={d} fill="none" stroke={colour.clone()} stroke-width="1.5" stroke-dasharray={dash} vector-effect="non-scaling-stroke"/> }
        });
        html! { <g class="series" data-name={name.clone()} data-points={kept.len().to_string()}>{ for chunks }</g> }
    });
    let legend = p.series.iter().enumerate().map(|(i, (name, colour, _))| {
        let y = TOP + 8.0 + 16.0 * i as f64;
        let dash = p.dashed.contains(name).then_some("5 4");
        html! { <g class="legend-entry">
            <line x1={(W - RIGHT + 10.0).to_string()} x2={(W - RIGHT + 30.0).to_string()} y1={y.to_string()} y2={y.to_string()} stroke={colour.clone()} stroke-width="2" stroke-dasharray={dash}/>
            <text x={(W - RIGHT + 34.0).to_string()} y={(y + 4.0).to_string()} fill="#333" font-size="10.5">{name.clone()}</text>
        </g> }
    });
    let (tx, ty) = (ticks(x0, x1, 5), ticks(y0, y1, 4));
    let xgrid = tx.values.iter().map(|&v| {
        let x = sx(v);
        html! { <g class="tick-x">
            <line x1={x.to_string()} x2={x.to_string()} y1={TOP.to_string()} y2={(TOP + ph).to_string()} stroke="#e4e4ea"/>
            <text x={x.to_string()} y={(TOP + ph + 14.0).to_string()} font-size="10" text-anchor="middle" fill="#555">{tx.label(v)}</text>
        </g> }
    });
    let ygrid = ty.values.iter().map(|&v| {
        let y = sy(v);
        html! { <g class="tick-y">
            <line x1={LEFT.to_string()} x2={(LEFT + pw).to_string()} y1={y.to_string()} y2={y.to_string()} stroke="#e4e4ea"/>
            <text x={(LEFT - 4.0).to_string()} y={(y + 3.5).to_string()} font-size="10" text-anchor="end" fill="#555">{ty.label(v)}</text>
        </g> }
    });
    let clip = format!("clip-{}", p.id.as_deref().unwrap_or("plot"));
    html! {
        <figure class="plot" id={p.id.clone()}>
            <figcaption>{p.title.clone()}</figcaption>
            <svg viewBox={format!("0 0 {W} {H}")} width={W.to_string()} height={H.to_string()}>
                <defs><clipPath id={clip.clone()}>
                    <rect x={LEFT.to_string()} y={TOP.to_string()} width={pw.to_string()} height={ph.to_string()}/>
                </clipPath></defs>
                <rect x={LEFT.to_string()} y={TOP.to_string()} width={pw.to_string()} height={ph.to_string()} fill="#fbfbfd"/>
                { for xgrid }
                { for ygrid }
                <rect x={LEFT.to_string()} y={TOP.to_string()} width={pw.to_string()} height={ph.to_string()} fill="none" stroke="#999"/>
                <g clip-path={format!("url(#{clip})")}><g class="data" transform={transform}>{ for lines }</g></g>
                { for legend }
                <text x={(LEFT + pw / 2.0).to_string()} y={(H - 8.0).to_string()} font-size="12" text-anchor="middle">{p.labels.0.clone()}</text>
                <text x="12" y={(TOP + ph / 2.0).to_string()} font-size="12" text-anchor="middle" transform={format!("rotate(-90 12 {})", TOP + ph / 2.0)}>{p.labels.1.clone()}</text>
            </svg>
        </figure>
    }
}

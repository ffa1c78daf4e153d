//! Line plots with real axes: ticks at round numbers, a light grid, the units on each axis and a
//! legend beside the plot area, so it never covers a line.
//!
//! The axes, grid and legend are SVG; the lines are drawn on a canvas over it and appended to
//! ([`crate::canvas`]): a redraw strokes the points added since the last one. The axes' ranges
//! grow with the data with headroom ([`grown_view`]), so a growing run rescales (and repaints
//! its lines whole) a few times, not at every redraw, and the SVG does not change in between.
//! The plot takes the width it is given; a new width repaints it once.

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

/// The stride of a series of `n` points drawn through at most about `max`: a power of two, so
/// that the points kept stay the same while the series grows (until the stride doubles).
pub fn stride(n: usize, max: usize) -> usize {
    n.div_ceil(max.max(1)).max(1).next_power_of_two()
}

/// Every k-th point of `pts` and the last, at most about `max` in all; k is a power of two,
/// so that the points kept stay the same while the series grows (until k doubles).
pub fn decimated<T>(pts: &[T], max: usize) -> impl Iterator<Item = &T> {
    let k = stride(pts.len(), max);
    let last = pts.len().saturating_sub(1);
    pts.iter().enumerate().filter(move |(i, _)| i % k == 0 || *i == last).map(|(_, p)| p)
}

/// The indices of [`decimated`] for a series of `n` points, and how many of them lead it at
/// the stride (the rest, the last point off the stride, moves on as the series grows): what a
/// canvas appends to ([`crate::canvas::Line::stable`]). Only the kept points are visited.
pub fn kept_indices(n: usize, max: usize) -> (Vec<usize>, usize) {
    if n == 0 {
        return (Vec::new(), 0);
    }
    let k = stride(n, max);
    let mut v: Vec<usize> = (0..n).step_by(k).collect();
    let stable = v.len();
    if *v.last().expect("n > 0") != n - 1 {
        v.push(n - 1);
    }
    (v, stable)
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

/// One series: (name, colour, points). Decimated at the source ([`kept_indices`]), a series'
/// points that lead it at its stride are final; see [`series_of`].
pub type Series = (AttrValue, AttrValue, Vec<(f64, f64)>);

/// A series of `n` points given by `f(i)`, through its kept points only ([`kept_indices`]):
/// built in O([`MAX_DRAWN_POINTS`]) however long the run.
pub fn series_of(name: impl Into<AttrValue>, colour: impl Into<AttrValue>, n: usize, f: impl Fn(usize) -> (f64, f64)) -> Series {
    let (idx, _) = kept_indices(n, MAX_DRAWN_POINTS);
    (name.into(), colour.into(), idx.into_iter().map(f).collect())
}

/// How many of a series' points are final: all but a last one off the stride.
fn stable_points(len: usize) -> usize {
    // A series of `len` kept points (decimated by `series_of`) ends in a point off the stride
    // unless its source had its last point on it; either way, all but the last are final.
    len.saturating_sub(1)
}

/// The ranges a plot shows, given those it showed (`prev`) and the data's (`data`, padded:
/// x0, x1, y0, y1): the same while they hold the data and it spans at least half of them on
/// each axis; else the data's, with headroom for a run that grows (half its span more of x
/// to the right, a tenth more of x to the left, where the padding of a longer run reaches,
/// and a tenth more of y on each side).
pub fn grown_view(prev: Option<[f64; 4]>, data: [f64; 4]) -> [f64; 4] {
    let [x0, x1, y0, y1] = data;
    if let Some(v) = prev {
        let holds = v[0] <= x0 && x1 <= v[1] && v[2] <= y0 && y1 <= v[3];
        let fills = (x1 - x0) >= 0.5 * (v[1] - v[0]) && (y1 - y0) >= 0.5 * (v[3] - v[2]);
        if holds && fills {
            return v;
        }
    }
    let (sx, sy) = (x1 - x0, y1 - y0);
    [x0 - 0.1 * sx, x1 + 0.5 * sx, y0 - 0.1 * sy, y1 + 0.1 * sy]
}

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
    /// The plot's width, px (its height stays [`H`]).
    #[prop_or(W)]
    pub width: f64,
}

/// The plot's default width and its height, px, and the margins (left, right, top, bottom);
/// the legend sits in the right margin.
pub const W: f64 = 520.0;
/// See [`W`].
pub const H: f64 = 250.0;
const LEFT: f64 = 52.0;
const RIGHT: f64 = 178.0;
const TOP: f64 = 12.0;
const BOTTOM: f64 = 40.0;

/// A line plot with axes (see the module doc).
#[function_component(LinePlot)]
pub fn line_plot(p: &PlotProps) -> Html {
    let w = p.width.max(LEFT + RIGHT + 100.0);
    let (pw, ph) = (w - LEFT - RIGHT, H - TOP - BOTTOM);
    let canvas = use_node_ref();
    let drawn = use_mut_ref(crate::canvas::Drawn::default);
    let view = use_mut_ref(|| None::<[f64; 4]>);
    let refs: Vec<&[(f64, f64)]> = p.series.iter().map(|s| s.2.as_slice()).collect();
    let (bx0, bx1, by0, by1) = bounds(&refs);
    let v = grown_view(*view.borrow(), [bx0, bx1, by0, by1]);
    *view.borrow_mut() = Some(v);
    let [mut x0, mut x1, mut y0, mut y1] = v;
    if p.equal_aspect {
        let s = ((x1 - x0) / pw).max((y1 - y0) / ph);
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        (x0, x1, y0, y1) = (cx - s * pw / 2.0, cx + s * pw / 2.0, cy - s * ph / 2.0, cy + s * ph / 2.0);
    }
    let (ax, ay) = (pw / (x1 - x0), -ph / (y1 - y0));
    let sx = move |x: f64| LEFT + (x - x0) * ax;
    let sy = move |y: f64| TOP + ph + (y - y0) * ay;
    let frame = crate::canvas::Frame { ax, bx: LEFT - ax * x0, ay, by: TOP + ph - ay * y0, clip: [LEFT, TOP, pw, ph], size: [w, H] };
    // The grid and the tick labels are painted on the canvas with the lines (they change with
    // the frame only): a rescale changes no DOM.
    let (tx, ty) = (ticks(x0, x1, 5), ticks(y0, y1, 4));
    let axes =
        crate::canvas::Axes { x: tx.values.iter().map(|&v| (sx(v), tx.label(v))).collect(), y: ty.values.iter().map(|&v| (sy(v), ty.label(v))).collect() };
    {
        let (canvas, drawn) = (canvas.clone(), drawn.clone());
        let lines: Vec<crate::canvas::Line> = p
            .series
            .iter()
            .map(|(name, colour, pts)| crate::canvas::Line {
                key: name.to_string(),
                style: crate::canvas::Style { colour: colour.to_string(), width: 1.5, dash: p.dashed.contains(name).then_some([5.0, 4.0]) },
                points: pts.iter().map(|&(x, y)| [x, y]).collect(),
                stable: stable_points(pts.len()),
            })
            .collect();
        use_effect(move || {
            if let Some(c) = canvas.cast::<web_sys::HtmlCanvasElement>() {
                crate::canvas::draw(&c, &mut drawn.borrow_mut(), frame, &axes, &lines);
            }
        });
    }
    let legend = p.series.iter().enumerate().map(|(i, (name, colour, _))| {
        let y = TOP + 8.0 + 16.0 * i as f64;
        let dash = p.dashed.contains(name).then_some("5 4");
        html! { <g class="legend-entry series" data-name={name.clone()}>
            <line x1={(w - RIGHT + 10.0).to_string()} x2={(w - RIGHT + 30.0).to_string()} y1={y.to_string()} y2={y.to_string()} stroke={colour.clone()} stroke-width="2" stroke-dasharray={dash}/>
            <text x={(w - RIGHT + 34.0).to_string()} y={(y + 4.0).to_string()} fill="#333" font-size="10.5">{name.clone()}</text>
        </g> }
    });
    html! {
        <figure class="plot" id={p.id.clone()}>
            <figcaption>{p.title.clone()}</figcaption>
            <div class="plot-area" style={format!("position: relative; width: {w}px; height: {H}px")}>
                <svg viewBox={format!("0 0 {w} {H}")} width={w.to_string()} height={H.to_string()}>
                    <rect x={LEFT.to_string()} y={TOP.to_string()} width={pw.to_string()} height={ph.to_string()} fill="#fbfbfd"/>
                    <rect x={LEFT.to_string()} y={TOP.to_string()} width={pw.to_string()} height={ph.to_string()} fill="none" stroke="#999"/>
                    // In a group of its own: a series that comes or goes moves nothing else.
                    <g class="legend">{ for legend }</g>
                    <text x={(LEFT + pw / 2.0).to_string()} y={(H - 8.0).to_string()} font-size="12" text-anchor="middle">{p.labels.0.clone()}</text>
                    <text x="12" y={(TOP + ph / 2.0).to_string()} font-size="12" text-anchor="middle" transform={format!("rotate(-90 12 {})", TOP + ph / 2.0)}>{p.labels.1.clone()}</text>
                </svg>
                <canvas ref={canvas} class="lines" style="position: absolute; left: 0; top: 0; pointer-events: none"></canvas>
            </div>
        </figure>
    }
}

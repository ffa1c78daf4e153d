//! The workspace view: the camera frame in mm, with the tip's trails, the start and goal
//! markers (dragged with the pointer), the reference path, the outline of where the surrogate's
//! tip can settle and, on the twin, the catheter's links and the field's direction. A path is
//! drawn on it with the pointer in drawing mode.

use std::rc::Rc;

use web_sys::Element;
use yew::prelude::*;

use crate::store::PageRef;

/// The view's extent, mm: X from `X0` to `X1`, Y from `Y0` to `Y1` (Y up).
const X0: f64 = -25.0;
const X1: f64 = 55.0;
const Y0: f64 = -40.0;
const Y1: f64 = 40.0;
/// Pixels per mm in the view box.
const PX: f64 = 6.0;

fn px(p: [f64; 2]) -> (f64, f64) {
    ((p[0] - X0) * PX, (Y1 - p[1]) * PX)
}

/// Most points of a line drawn here.
const MAX_POINTS: usize = 4 * crate::plot::MAX_DRAWN_POINTS;

/// SVG `points` of positions, mm.
fn svg_points<'a>(ps: impl IntoIterator<Item = &'a [f64; 2]>) -> String {
    ps.into_iter().map(|&p| px(p)).map(|(x, y)| format!("{x:.1},{y:.1} ")).collect()
}

fn points(ps: &[[f64; 2]]) -> String {
    svg_points(crate::plot::decimated(ps, MAX_POINTS))
}

/// One trail drawn: the run's label and colour (its tip positions are read from the page).
pub type Trail = (AttrValue, AttrValue);

/// Properties of [`Workspace`].
#[derive(Properties, PartialEq, Clone)]
pub struct WorkspaceProps {
    /// The page, whose runs' tips are drawn.
    pub page: PageRef,
    /// The runs' trails (main run first).
    pub trails: Vec<Trail>,
    /// Where the surrogate's tip settles along the servos' range limits.
    pub outline: Rc<Vec<[f64; 2]>>,
    /// A path's waypoints (empty for regulation).
    pub reference: Vec<[f64; 2]>,
    /// The regulation goal (or the waypoint aimed at).
    pub goal: Option<[f64; 2]>,
    /// The tip at the start.
    pub start: Option<[f64; 2]>,
    /// The twin's catheter, clamp to tip.
    pub shape: Option<Vec<[f64; 2]>>,
    /// The twin's field direction at the tip, rad.
    pub field_rad: Option<f64>,
    /// Drawing a path with the pointer.
    pub drawing: bool,
    /// The goal was dropped here (mm).
    pub on_goal: Callback<[f64; 2]>,
    /// The start marker was dropped here (mm).
    pub on_start: Callback<[f64; 2]>,
    /// A path was drawn (mm, as the pointer went).
    pub on_path: Callback<Vec<[f64; 2]>>,
}

#[derive(Clone, PartialEq)]
enum Drag {
    Goal([f64; 2]),
    Start([f64; 2]),
    Path(Vec<[f64; 2]>),
}

/// The workspace view.
#[function_component(Workspace)]
pub fn workspace(p: &WorkspaceProps) -> Html {
    let svg = use_node_ref();
    let drag = use_state(|| None::<Drag>);
    let (w, h) = ((X1 - X0) * PX, (Y1 - Y0) * PX);
    let to_mm = {
        let svg = svg.clone();
        move |e: &PointerEvent| -> Option<[f64; 2]> {
            let r = svg.cast::<Element>()?.get_bounding_client_rect();
            if r.width() <= 0.0 || r.height() <= 0.0 {
                return None;
            }
            let vx = (e.client_x() as f64 - r.left()) * w / r.width();
            let vy = (e.client_y() as f64 - r.top()) * h / r.height();
            Some([X0 + vx / PX, Y1 - vy / PX])
        }
    };
    // Pressing a marker starts dragging it.
    let grab = |which: fn([f64; 2]) -> Drag| {
        let (drag, to_mm) = (drag.clone(), to_mm.clone());
        Callback::from(move |e: PointerEvent| {
            e.stop_propagation();
            if let Some(m) = to_mm(&e) {
                drag.set(Some(which(m)));
            }
        })
    };
    let (ondown_goal, ondown_start) = (grab(Drag::Goal), grab(Drag::Start));
    let ondown = {
        let (drag, to_mm, drawing) = (drag.clone(), to_mm.clone(), p.drawing);
        Callback::from(move |e: PointerEvent| {
            if drawing {
                e.prevent_default();
                if let Some(m) = to_mm(&e) {
                    drag.set(Some(Drag::Path(vec![m])));
                }
            }
        })
    };
    let onmove = {
        let (drag, to_mm) = (drag.clone(), to_mm.clone());
        Callback::from(move |e: PointerEvent| {
            let Some(m) = to_mm(&e) else { return };
            match &*drag {
                Some(Drag::Goal(_)) => drag.set(Some(Drag::Goal(m))),
                Some(Drag::Start(_)) => drag.set(Some(Drag::Start(m))),
                // A new point once the pointer has moved 0.2 mm from the last.
                Some(Drag::Path(v)) if v.last().is_none_or(|l| libm::hypot(l[0] - m[0], l[1] - m[1]) > 0.2) => {
                    let mut v = v.clone();
                    v.push(m);
                    drag.set(Some(Drag::Path(v)));
                }
                Some(Drag::Path(_)) | None => {}
            }
        })
    };
    let onup = {
        let (drag, on_goal, on_start, on_path) = (drag.clone(), p.on_goal.clone(), p.on_start.clone(), p.on_path.clone());
        Callback::from(move |_e: PointerEvent| {
            match (*drag).clone() {
                Some(Drag::Goal(m)) => on_goal.emit(m),
                Some(Drag::Start(m)) => on_start.emit(m),
                Some(Drag::Path(v)) => on_path.emit(v),
                None => return,
            }
            drag.set(None);
        })
    };
    let goal = match &*drag {
        Some(Drag::Goal(m)) => Some(*m),
        _ => p.goal,
    };
    let start = match &*drag {
        Some(Drag::Start(m)) => Some(*m),
        _ => p.start,
    };
    let drawn = match &*drag {
        Some(Drag::Path(v)) => html! { <polyline id="drawn-path" points={points(v)} fill="none" stroke="#8e44ad" stroke-width="2"/> },
        _ => html! {},
    };
    let grid = (-2..=5).map(|k| {
        let x = px([k as f64 * 10.0, 0.0]).0;
        html! { <><line x1={x.to_string()} y1="0" x2={x.to_string()} y2={h.to_string()} stroke="#eee"/>
        <text x={(x + 2.0).to_string()} y={(h - 4.0).to_string()} font-size="10" fill="#999">{k * 10}</text></> }
    });
    let hgrid = (-3..=3).map(|k| {
        let y = px([0.0, k as f64 * 10.0]).1;
        html! { <><line x1="0" y1={y.to_string()} x2={w.to_string()} y2={y.to_string()} stroke="#eee"/>
        <text x="2" y={(y - 2.0).to_string()} font-size="10" fill="#999">{k * 10}</text></> }
    });
    let page = p.page.get();
    // The trails (each run's tip, the shadow's and the calibrated shadow's) are lines on the
    // canvas over the SVG, appended to as the runs grow (`crate::canvas`); the markers at
    // their ends stay SVG.
    let mut lines: Vec<crate::canvas::Line> = Vec::new();
    // Each line through its kept points only (`plot::kept_indices`): O(the points drawn) per
    // redraw, however long the run.
    let line = |key: &str, colour: &str, dash: Option<[f64; 2]>, n: usize, at: &dyn Fn(usize) -> [f64; 2]| {
        let (idx, stable) = crate::plot::kept_indices(n, MAX_POINTS);
        crate::canvas::Line {
            key: key.to_string(),
            style: crate::canvas::Style { colour: colour.to_string(), width: 1.6, dash },
            points: idx.into_iter().map(at).collect(),
            stable,
        }
    };
    let mut tips = Vec::new();
    for ((name, colour), run) in p.trails.iter().zip(&page.session.runs) {
        let pts = &run.trace().true_mm;
        if let Some(&t) = pts.last() {
            let (x, y) = px(t);
            tips.push(html! { <circle class="trail-tip" data-name={name.clone()} data-points={pts.len().to_string()} cx={x.to_string()} cy={y.to_string()} r="3.5" fill={colour.clone()}/> });
        }
        lines.push(line(name, colour, None, pts.len(), &|k| pts[k]));
    }
    // The shadow: the surrogate's predicted tip of the current trial, dashed with a hollow
    // marker; with a verdict in place, dotted.
    let current = page.shadow.current();
    let shadow = current.as_ref().and_then(|c| c.shadow.predicted_mm().last()).map(|&t| {
        let (x, y) = px(t);
        let colour = super::charts::SHADOW[0];
        html! { <circle id="shadow-tip" cx={x.to_string()} cy={y.to_string()} r="4.5" fill="white" stroke={colour} stroke-width="2"/> }
    });
    if let Some(c) = &current {
        if page.shadow.fed == Some(crate::shadow::Fed::Recording) {
            // A replayed recording: its own tip is the real one.
            let r = c.shadow.logged_mm();
            lines.push(line("recorded", super::charts::COLOURS[0], None, r.len(), &|k| r[k]));
        }
        let p = c.shadow.predicted_mm();
        lines.push(line("shadow", super::charts::SHADOW[0], Some([5.0, 3.0]), p.len(), &|k| p[k]));
        if let Some(cal) = c.calibrated {
            let q = cal.predicted_mm();
            lines.push(line("calibrated", super::charts::CALIBRATED, Some([1.5, 2.5]), q.len(), &|k| q[k]));
        }
    }
    let canvas = use_node_ref();
    let painted = use_mut_ref(crate::canvas::Drawn::default);
    {
        let (canvas, painted) = (canvas.clone(), painted.clone());
        let frame = crate::canvas::Frame { ax: PX, bx: -X0 * PX, ay: -PX, by: Y1 * PX, clip: [0.0, 0.0, w, h], size: [w, h] };
        use_effect(move || {
            if let Some(c) = canvas.cast::<web_sys::HtmlCanvasElement>() {
                crate::canvas::draw(&c, &mut painted.borrow_mut(), frame, &crate::canvas::Axes::default(), &lines);
            }
        });
    }
    // Where the gap is largest: the cells with at least half the worst cell's RMSE, shaded by
    // it in eighths, on a canvas of their own under the trails, painted again only when what
    // it shows changes.
    let cells: Vec<([f64; 2], u8)> = {
        let all = page.shadow.gap_cells();
        let worst = all.iter().map(|c| c.1).fold(0.0, f64::max);
        all.iter().filter(|c| worst > 0.0 && c.1 >= 0.5 * worst).map(|c| (c.0, libm::round(8.0 * c.1 / worst) as u8)).collect()
    };
    let cells_canvas = use_node_ref();
    let cells_drawn = use_mut_ref(Vec::<([f64; 2], u8)>::new);
    {
        let (canvas, drawn) = (cells_canvas.clone(), cells_drawn.clone());
        use_effect(move || {
            if *drawn.borrow() != cells {
                if let Some(c) = canvas.cast::<web_sys::HtmlCanvasElement>() {
                    paint_cells(&c, &cells, w, h);
                }
                *drawn.borrow_mut() = cells;
            }
        });
    }
    let shape = p.shape.as_ref().map(|s| html! {
        <polyline id="catheter" points={points(s)} fill="none" stroke="#7f8c8d" stroke-width="4" stroke-linecap="round" stroke-linejoin="round" opacity="0.55"/>
    });
    let field = match (p.field_rad, p.shape.as_ref().and_then(|s| s.last())) {
        (Some(a), Some(&tip)) => {
            let (x, y) = px(tip);
            let (dx, dy) = (40.0 * libm::cos(a), -40.0 * libm::sin(a));
            html! { <line id="field-arrow" x1={x.to_string()} y1={y.to_string()} x2={(x + dx).to_string()} y2={(y + dy).to_string()} stroke="#16a085" stroke-width="2" marker-end="url(#arrow)"/> }
        }
        _ => html! {},
    };
    let reference = (p.reference.len() > 1).then(|| {
        // Waypoint dots while they are few enough to see apart.
        let dots = p.reference.iter().take(if p.reference.len() <= 120 { usize::MAX } else { 0 }).map(|&q| {
            let (x, y) = px(q);
            html! { <circle class="waypoint" cx={x.to_string()} cy={y.to_string()} r="1.6" fill="#555"/> }
        });
        html! { <g id="reference"><polyline points={points(&p.reference)} fill="none" stroke="#555" stroke-dasharray="4 3"/>{ for dots }</g> }
    });
    let goal = goal.map(|g| {
        let (x, y) = px(g);
        html! { <g id="goal-marker" onpointerdown={ondown_goal} style="cursor: grab" data-mm={format!("{:.3},{:.3}", g[0], g[1])}>
            <circle cx={x.to_string()} cy={y.to_string()} r="9" fill="rgba(192,57,43,0.12)" stroke="#c0392b"/>
            <line x1={(x - 7.0).to_string()} y1={y.to_string()} x2={(x + 7.0).to_string()} y2={y.to_string()} stroke="#c0392b" stroke-width="1.5"/>
            <line x1={x.to_string()} y1={(y - 7.0).to_string()} x2={x.to_string()} y2={(y + 7.0).to_string()} stroke="#c0392b" stroke-width="1.5"/>
        </g> }
    });
    let start = start.map(|s| {
        let (x, y) = px(s);
        html! { <rect id="start-marker" onpointerdown={ondown_start} style="cursor: grab" x={(x - 6.0).to_string()} y={(y - 6.0).to_string()} width="12" height="12"
            fill="rgba(39,174,96,0.15)" stroke="#27ae60" stroke-width="1.5" data-mm={format!("{:.3},{:.3}", s[0], s[1])}/> }
    });
    html! {
        <figure class="plot workspace">
            <figcaption>{"Workspace (camera frame, mm)"}{ if p.drawing { " — drawing: press and drag to draw a path" } else { "" } }</figcaption>
            <div class="plot-area" style={format!("position: relative; width: {w}px; height: {h}px")}>
            <svg id="workspace" ref={svg} viewBox={format!("0 0 {w} {h}")} width={w.to_string()} height={h.to_string()}
                onpointerdown={ondown} onpointermove={onmove} onpointerup={onup.clone()} onpointerleave={onup}
                style={if p.drawing { "cursor: crosshair; touch-action: none" } else { "touch-action: none" }}>
                <defs><marker id="arrow" viewBox="0 0 10 10" refX="9" refY="5" markerWidth="6" markerHeight="6" orient="auto-start-reverse"><path d="M 0 0 L 10 5 L 0 10 z" fill="#16a085"/></marker></defs>
                <rect x="0" y="0" width={w.to_string()} height={h.to_string()} fill="#fbfbfd" stroke="#bbb"/>
                // Each part that comes and goes in a group of its own: a part that changes
                // moves nothing else in the SVG.
                <g class="grid">{ for grid }{ for hgrid }</g>
                <polygon id="reachable" points={points(&p.outline)} fill="rgba(41,128,185,0.05)" stroke="#2980b9" stroke-dasharray="2 3" stroke-width="1"/>
                <g class="twin">{ for shape }{ field }</g>
                <g class="path">{ for reference }</g>
                <g class="tips">{ for tips }{ for shadow }</g>
                <g class="drawing">{ drawn }</g>
                <g class="markers">{ for start }{ for goal }</g>
            </svg>
            <canvas ref={cells_canvas} id="workspace-gap" style="position: absolute; left: 0; top: 0; pointer-events: none"></canvas>
            <canvas ref={canvas} id="workspace-lines" style="position: absolute; left: 0; top: 0; pointer-events: none"></canvas>
            </div>
        </figure>
    }
}

/// Paint the gap's cells on `canvas` (`w` x `h` px): each (corner mm, its gap in eighths of the
/// worst cell's), in orange, the more opaque the larger its gap.
fn paint_cells(canvas: &web_sys::HtmlCanvasElement, cells: &[([f64; 2], u8)], w: f64, h: f64) {
    let Some((ctx, _)) = crate::canvas::sized_context(canvas, [w, h]) else { return };
    ctx.clear_rect(0.0, 0.0, w, h);
    let side = crate::shadow::CELL_MM * PX;
    for &(corner, eighths) in cells {
        let (x, y) = px([corner[0], corner[1] + crate::shadow::CELL_MM]);
        ctx.set_fill_style_str(&format!("rgba(230, 126, 34, {:.3})", 0.35 * eighths as f64 / 8.0));
        ctx.fill_rect(x, y, side, side);
    }
    let _ = canvas.set_attribute("data-cells", &cells.len().to_string());
}

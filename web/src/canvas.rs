//! Lines drawn on a `<canvas>` and appended to: a redraw strokes only the segments added since
//! the last one, and repaints everything only when the frame (the data-to-pixel map, the
//! canvas's size) changes, or a line is new, restyled or shorter than what was drawn (a new
//! run). The axes, labels and legends stay SVG around it (`crate::plot`), so the DOM does not
//! change while a run grows; what the page paints per frame is a few new segments.
//!
//! [`Drawn`] remembers what is on the canvas; [`draw`] brings it up to date. The decision (what
//! to stroke, from which point) is [`plan`], plain logic, tested without a browser.

use wasm_bindgen::JsCast;
use web_sys::{CanvasRenderingContext2d, HtmlCanvasElement};

/// Data to pixels: `px = ax x + bx`, `py = ay y + by`; the clip rectangle (x, y, w, h) and the
/// canvas's size (w, h), px.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Scale and offset of x.
    pub ax: f64,
    /// See `ax`.
    pub bx: f64,
    /// Scale and offset of y (negative scale: y up).
    pub ay: f64,
    /// See `ay`.
    pub by: f64,
    /// The plot area the lines are clipped to, px.
    pub clip: [f64; 4],
    /// The canvas's size, px.
    pub size: [f64; 2],
}

impl Frame {
    fn px(&self, p: [f64; 2]) -> (f64, f64) {
        (self.ax * p[0] + self.bx, self.ay * p[1] + self.by)
    }
}

/// A line's look.
#[derive(Clone, Debug, PartialEq)]
pub struct Style {
    /// CSS colour.
    pub colour: String,
    /// Width, px.
    pub width: f64,
    /// Dash and gap, px (`None`: solid).
    pub dash: Option<[f64; 2]>,
}

/// One line: its name (what identifies it from one draw to the next), look and points (data
/// units), of which the first `stable` are final (a series decimated at its source ends in a
/// point that moves on as it grows: `crate::plot::kept_indices`).
#[derive(Clone, Debug, PartialEq)]
pub struct Line {
    /// Its name.
    pub key: String,
    /// Its look.
    pub style: Style,
    /// Its points, in order.
    pub points: Vec<[f64; 2]>,
    /// How many of them lead it and will not change.
    pub stable: usize,
}

/// A plot's grid and tick labels, painted under the lines at each full repaint (they change
/// only with the frame): each tick's position (px) and label, along x and along y.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Axes {
    /// Ticks along x: (x px, label).
    pub x: Vec<(f64, String)>,
    /// Ticks along y: (y px, label).
    pub y: Vec<(f64, String)>,
}

/// What is on a canvas: the frame it was drawn in, and each line's name, look and the final
/// points drawn of it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Drawn {
    frame: Option<Frame>,
    /// Each line's name, look, final points drawn, and its last point drawn.
    lines: Vec<(String, Style, usize, Option<[f64; 2]>)>,
    /// Times the whole canvas was painted again.
    pub full_redraws: u64,
}

/// What a draw does: repaint everything, or stroke each line from the given point on.
#[derive(Clone, Debug, PartialEq)]
pub enum Plan {
    /// Clear and draw every line whole.
    Full,
    /// Stroke line `k` from point `from` (the last final point drawn, so the line joins up)
    /// to its end; lines with nothing new are left out.
    Append(Vec<(usize, usize)>),
}

/// What to draw to bring `drawn` to `lines` in `frame`.
pub fn plan(drawn: &Drawn, frame: &Frame, lines: &[Line]) -> Plan {
    let same = drawn.frame.as_ref() == Some(frame)
        && drawn.lines.len() == lines.len()
        && drawn.lines.iter().zip(lines).all(|((k, s, n, _), l)| *k == l.key && *s == l.style && *n <= l.stable);
    if !same {
        return Plan::Full;
    }
    Plan::Append(
        drawn
            .lines
            .iter()
            .zip(lines)
            .enumerate()
            .filter(|(_, ((_, _, n, last), l))| l.points.len() > (*n).max(1) && l.points.last() != last.as_ref())
            .map(|(k, ((_, _, n, _), _))| (k, n.saturating_sub(1)))
            .collect(),
    )
}

/// What a canvas holds once `lines` were drawn whole in `frame` (for tests of [`plan`]).
pub fn drawn_after(frame: &Frame, lines: &[Line]) -> Drawn {
    let mut d = Drawn { frame: Some(*frame), full_redraws: 1, ..Drawn::default() };
    d.record(lines);
    d
}

impl Drawn {
    fn record(&mut self, lines: &[Line]) {
        self.lines = lines.iter().map(|l| (l.key.clone(), l.style.clone(), l.stable.min(l.points.len()), l.points.last().copied())).collect();
    }
}

/// `canvas` at `size` px (set, which clears it, only where it differs) and its 2D context;
/// whether it was resized.
pub fn sized_context(canvas: &HtmlCanvasElement, size: [f64; 2]) -> Option<(CanvasRenderingContext2d, bool)> {
    let (w, h) = (size[0].round() as u32, size[1].round() as u32);
    let resized = canvas.width() != w || canvas.height() != h;
    if resized {
        canvas.set_width(w);
        canvas.set_height(h);
    }
    let ctx = canvas.get_context("2d").ok().flatten()?.dyn_into::<CanvasRenderingContext2d>().ok()?;
    Some((ctx, resized))
}

/// Bring `canvas` up to `lines` in `frame` (see the module doc).
pub fn draw(canvas: &HtmlCanvasElement, drawn: &mut Drawn, frame: Frame, axes: &Axes, lines: &[Line]) {
    let Some((ctx, resized)) = sized_context(canvas, frame.size) else { return };
    if resized {
        drawn.frame = None;
    }
    let todo = plan(drawn, &frame, lines);
    if todo == Plan::Full {
        ctx.clear_rect(0.0, 0.0, frame.size[0], frame.size[1]);
        paint_axes(&ctx, &frame, axes);
    }
    ctx.save();
    let [cx, cy, cw, ch] = frame.clip;
    ctx.begin_path();
    ctx.rect(cx, cy, cw, ch);
    ctx.clip();
    let strokes: Vec<(usize, usize)> = match todo {
        Plan::Full => {
            drawn.full_redraws += 1;
            // For the tests and for a person: how often it repainted whole.
            let _ = canvas.set_attribute("data-full-redraws", &drawn.full_redraws.to_string());
            (0..lines.len()).map(|k| (k, 0)).collect()
        }
        Plan::Append(v) => v,
    };
    for (k, from) in strokes {
        stroke(&ctx, &frame, &lines[k], from);
    }
    ctx.restore();
    drawn.frame = Some(frame);
    drawn.record(lines);
}

/// Stroke `line` from point `from` to its end.
fn stroke(ctx: &CanvasRenderingContext2d, frame: &Frame, line: &Line, from: usize) {
    let n = line.points.len();
    if from + 1 >= n {
        return;
    }
    ctx.set_stroke_style_str(&line.style.colour);
    ctx.set_line_width(line.style.width);
    ctx.set_line_join("round");
    let dash = js_sys::Array::new();
    if let Some([d, g]) = line.style.dash {
        dash.push(&d.into());
        dash.push(&g.into());
    }
    let _ = ctx.set_line_dash(&dash);
    ctx.begin_path();
    let (x, y) = frame.px(line.points[from]);
    ctx.move_to(x, y);
    for &p in &line.points[from + 1..] {
        let (x, y) = frame.px(p);
        ctx.line_to(x, y);
    }
    ctx.stroke();
}

/// The grid lines and tick labels of `axes` around `frame`'s plot area.
fn paint_axes(ctx: &CanvasRenderingContext2d, frame: &Frame, axes: &Axes) {
    let [cx, cy, cw, ch] = frame.clip;
    let _ = ctx.set_line_dash(&js_sys::Array::new());
    ctx.set_line_width(1.0);
    ctx.set_stroke_style_str("#e4e4ea");
    ctx.set_fill_style_str("#555");
    ctx.set_font("10px system-ui, sans-serif");
    ctx.begin_path();
    for (x, _) in &axes.x {
        ctx.move_to(x.round() + 0.5, cy);
        ctx.line_to(x.round() + 0.5, cy + ch);
    }
    for (y, _) in &axes.y {
        ctx.move_to(cx, y.round() + 0.5);
        ctx.line_to(cx + cw, y.round() + 0.5);
    }
    ctx.stroke();
    ctx.set_text_align("center");
    for (x, label) in &axes.x {
        let _ = ctx.fill_text(label, *x, cy + ch + 14.0);
    }
    ctx.set_text_align("right");
    for (y, label) in &axes.y {
        let _ = ctx.fill_text(label, cx - 4.0, y + 3.5);
    }
}

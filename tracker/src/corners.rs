//! A checkerboard's inner corners found in an image: a saddle-point response on a ring of 16
//! pixels (the ChESS detector of Bennett and Lasenby), the board's lattice grown from its
//! centre by predicting each neighbour from the last, sub-pixel refinement where the image
//! gradient is orthogonal to the corner's offset, and the corners ordered as the board
//! numbers them.

use crate::board::Board;
use crate::frame::Frame;

/// Why a board was not found.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CornerError {
    /// Too few saddle points.
    #[error("no checkerboard: {found} corner-like points, the board has {want}")]
    TooFew {
        /// Points found.
        found: usize,
        /// The board's inner corners.
        want: usize,
    },
    /// The lattice grown from the centre is not the board's.
    #[error("no {cols}x{rows} checkerboard: the corners found form a {got_cols}x{got_rows} grid")]
    Grid {
        /// The board's inner corners along a row.
        cols: usize,
        /// Along a column.
        rows: usize,
        /// What was found along one way.
        got_cols: usize,
        /// And the other.
        got_rows: usize,
    },
    /// A board whose first corner cannot be told from another.
    #[error("the board's orientation is ambiguous: use a board with an odd number of inner corners one way and an even number the other")]
    Ambiguous,
}

/// Ring of 16 offsets at radius 5 px, in order around the circle.
const RING: [(i32, i32); 16] =
    [(0, 5), (2, 5), (4, 4), (5, 2), (5, 0), (5, -2), (4, -4), (2, -5), (0, -5), (-2, -5), (-4, -4), (-5, -2), (-5, 0), (-5, 2), (-4, 4), (-2, 5)];

/// A grey image, blurred once (3 x 3 binomial).
pub struct Grey {
    w: usize,
    h: usize,
    v: Vec<f32>,
}

impl Grey {
    /// The frame's mean of R, G, B, blurred.
    pub fn of(frame: &Frame) -> Grey {
        let (w, h) = (frame.width as usize, frame.height as usize);
        let raw: Vec<f32> = frame.rgb.chunks_exact(3).map(|p| (p[0] as f32 + p[1] as f32 + p[2] as f32) / 3.0).collect();
        let mut v = raw.clone();
        for y in 1..h.saturating_sub(1) {
            for x in 1..w.saturating_sub(1) {
                let at = |dx: isize, dy: isize| raw[(y as isize + dy) as usize * w + (x as isize + dx) as usize];
                v[y * w + x] = (4.0 * at(0, 0) + 2.0 * (at(1, 0) + at(-1, 0) + at(0, 1) + at(0, -1)) + at(1, 1) + at(-1, 1) + at(1, -1) + at(-1, -1)) / 16.0;
            }
        }
        Grey { w, h, v }
    }

    fn at(&self, x: usize, y: usize) -> f32 {
        self.v[y * self.w + x]
    }

    /// Bilinear sample at (x, y) px.
    fn sample(&self, x: f64, y: f64) -> f64 {
        let (x0, y0) = (x.floor().clamp(0.0, (self.w - 2) as f64), y.floor().clamp(0.0, (self.h - 2) as f64));
        let (fx, fy) = (x - x0, y - y0);
        let (x0, y0) = (x0 as usize, y0 as usize);
        let a = self.at(x0, y0) as f64 * (1.0 - fx) + self.at(x0 + 1, y0) as f64 * fx;
        let b = self.at(x0, y0 + 1) as f64 * (1.0 - fx) + self.at(x0 + 1, y0 + 1) as f64 * fx;
        a * (1.0 - fy) + b * fy
    }
}

/// The ChESS response at every pixel 5 px or more from the border: high at a saddle of two
/// dark and two bright quadrants, low on edges and flat areas.
fn response(g: &Grey) -> Vec<f32> {
    let mut r = vec![0f32; g.w * g.h];
    for y in 6..g.h.saturating_sub(6) {
        for x in 6..g.w.saturating_sub(6) {
            let ring: [f32; 16] = RING.map(|(dx, dy)| g.at((x as i32 + dx) as usize, (y as i32 + dy) as usize));
            let sum: f32 = (0..4).map(|n| ((ring[n] + ring[n + 8]) - (ring[n + 4] + ring[n + 12])).abs()).sum();
            let diff: f32 = (0..8).map(|n| (ring[n] - ring[n + 8]).abs()).sum();
            let mean_ring = ring.iter().sum::<f32>() / 16.0;
            let local = (g.at(x, y) + g.at(x + 1, y) + g.at(x - 1, y) + g.at(x, y + 1) + g.at(x, y - 1)) / 5.0;
            r[y * g.w + x] = sum - diff - 16.0 * (mean_ring - local).abs();
        }
    }
    r
}

/// Local maxima of the response above a quarter of the largest, at least 5 px apart.
fn saddles(g: &Grey) -> Vec<[f64; 2]> {
    let r = response(g);
    let max = r.iter().copied().fold(0.0, f32::max);
    if max <= 0.0 {
        return Vec::new();
    }
    let floor = 0.25 * max;
    let mut out = Vec::new();
    for y in 6..g.h.saturating_sub(6) {
        for x in 6..g.w.saturating_sub(6) {
            let c = r[y * g.w + x];
            if c < floor {
                continue;
            }
            let mut best = true;
            'n: for dy in -4i32..=4 {
                for dx in -4i32..=4 {
                    let o = r[(y as i32 + dy) as usize * g.w + (x as i32 + dx) as usize];
                    // Ties go to the first in scan order.
                    if o > c || (o == c && (dy, dx) < (0, 0)) {
                        best = false;
                        break 'n;
                    }
                }
            }
            if best {
                out.push([x as f64, y as f64]);
            }
        }
    }
    out
}

/// Refine a corner to sub-pixel: the point q with sum g g^T (q - p) = 0 over the window's
/// pixels p and their gradients g (each edge pixel's gradient is orthogonal to its offset from
/// the corner), Gaussian-weighted, iterated.
fn refine(g: &Grey, mut q: [f64; 2], half: i32) -> [f64; 2] {
    let sigma2 = (half as f64 / 1.5).powi(2);
    for _ in 0..20 {
        let (mut a, mut b, mut c, mut bx, mut by) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for dy in -half..=half {
            for dx in -half..=half {
                let (x, y) = (q[0] + dx as f64, q[1] + dy as f64);
                if x < 1.0 || y < 1.0 || x > (g.w - 3) as f64 || y > (g.h - 3) as f64 {
                    continue;
                }
                let gx = (g.sample(x + 1.0, y) - g.sample(x - 1.0, y)) / 2.0;
                let gy = (g.sample(x, y + 1.0) - g.sample(x, y - 1.0)) / 2.0;
                let wgt = (-((dx * dx + dy * dy) as f64) / (2.0 * sigma2)).exp();
                let (gxx, gxy, gyy) = (wgt * gx * gx, wgt * gx * gy, wgt * gy * gy);
                a += gxx;
                b += gxy;
                c += gyy;
                bx += gxx * x + gxy * y;
                by += gxy * x + gyy * y;
            }
        }
        let det = a * c - b * b;
        if det.abs() < 1e-9 {
            break;
        }
        let n = [(c * bx - b * by) / det, (a * by - b * bx) / det];
        let moved = (n[0] - q[0]).hypot(n[1] - q[1]);
        if moved > half as f64 {
            break;
        }
        q = n;
        if moved < 1e-4 {
            break;
        }
    }
    q
}

/// The board's inner corners in `frame`, in the board's order (row by row, see
/// [`Board::points_mm`]), px.
pub fn find(frame: &Frame, board: &Board) -> Result<Vec<[f64; 2]>, CornerError> {
    let g = Grey::of(frame);
    let pts = saddles(&g);
    let want = board.cols * board.rows;
    if pts.len() < want {
        return Err(CornerError::TooFew { found: pts.len(), want });
    }
    let near = |p: [f64; 2], except: &[usize]| {
        pts.iter().enumerate().filter(|(i, _)| !except.contains(i)).map(|(i, q)| (i, (q[0] - p[0]).hypot(q[1] - p[1]))).min_by(|a, b| a.1.total_cmp(&b.1))
    };
    // The seed: the point nearest the points' median; its nearest neighbour gives one axis,
    // the nearest off that axis the other.
    let med = |k: usize| {
        let mut v: Vec<f64> = pts.iter().map(|p| p[k]).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (seed, _) = near([med(0), med(1)], &[]).expect("points");
    let p0 = pts[seed];
    let (n1, _) = near(p0, &[seed]).expect("points");
    let a = [pts[n1][0] - p0[0], pts[n1][1] - p0[1]];
    let la = a[0].hypot(a[1]);
    let b = pts
        .iter()
        .enumerate()
        .filter(|&(i, q)| {
            let d = [q[0] - p0[0], q[1] - p0[1]];
            let l = d[0].hypot(d[1]);
            i != seed && l > 0.0 && ((d[0] * a[0] + d[1] * a[1]) / (l * la)).abs() < 0.5
        })
        .min_by(|x, y| (x.1[0] - p0[0]).hypot(x.1[1] - p0[1]).total_cmp(&(y.1[0] - p0[0]).hypot(y.1[1] - p0[1])))
        .map(|(_, q)| [q[0] - p0[0], q[1] - p0[1]]);
    let Some(b) = b else {
        return Err(CornerError::Grid { cols: board.cols, rows: board.rows, got_cols: 1, got_rows: 1 });
    };
    // Grow the lattice: each found corner predicts its four neighbours from its own steps.
    use std::collections::{HashMap, VecDeque};
    // A found corner: its point, and its steps to the next along i and along j.
    type Found = (usize, [f64; 2], [f64; 2]);
    let mut cell: HashMap<(i64, i64), Found> = HashMap::new();
    let mut used = vec![false; pts.len()];
    cell.insert((0, 0), (seed, a, b));
    used[seed] = true;
    let mut queue = VecDeque::from([(0i64, 0i64)]);
    while let Some((i, j)) = queue.pop_front() {
        let (k, a, b) = cell[&(i, j)];
        let p = pts[k];
        for (di, dj, step) in [(1, 0, a), (-1, 0, [-a[0], -a[1]]), (0, 1, b), (0, -1, [-b[0], -b[1]])] {
            let key = (i + di, j + dj);
            if cell.contains_key(&key) {
                continue;
            }
            let guess = [p[0] + step[0], p[1] + step[1]];
            let tol = 0.3 * step[0].hypot(step[1]);
            let found = pts
                .iter()
                .enumerate()
                .filter(|(m, _)| !used[*m])
                .map(|(m, q)| (m, (q[0] - guess[0]).hypot(q[1] - guess[1])))
                .min_by(|x, y| x.1.total_cmp(&y.1));
            if let Some((m, d)) = found {
                if d < tol {
                    let q = pts[m];
                    let s = [q[0] - p[0], q[1] - p[1]];
                    let (na, nb) = if di != 0 { ([s[0] * di as f64, s[1] * di as f64], b) } else { (a, [s[0] * dj as f64, s[1] * dj as f64]) };
                    used[m] = true;
                    cell.insert(key, (m, na, nb));
                    queue.push_back(key);
                }
            }
        }
    }
    let (i0, i1) = (cell.keys().map(|k| k.0).min().unwrap_or(0), cell.keys().map(|k| k.0).max().unwrap_or(0));
    let (j0, j1) = (cell.keys().map(|k| k.1).min().unwrap_or(0), cell.keys().map(|k| k.1).max().unwrap_or(0));
    let (ni, nj) = ((i1 - i0 + 1) as usize, (j1 - j0 + 1) as usize);
    let full = cell.len() == ni * nj;
    if !full || !((ni, nj) == (board.cols, board.rows) || (ni, nj) == (board.rows, board.cols)) {
        return Err(CornerError::Grid { cols: board.cols, rows: board.rows, got_cols: ni, got_rows: nj });
    }
    // Sub-pixel positions, on a window of a quarter of the squares' side.
    let half = ((la.min(b[0].hypot(b[1])) / 4.0).round() as i32).clamp(2, 10);
    let grid: HashMap<(i64, i64), [f64; 2]> = cell.iter().map(|(&(i, j), &(k, _, _))| ((i - i0, j - j0), refine(&g, pts[k], half))).collect();
    // The labels' handedness: the board's (x, y) turn as the image's (u, v) do (its z points
    // away from the camera). Then the rotations of the labels that fit the board, and of those
    // the one whose first corner has a black square outside it.
    let at = |i: i64, j: i64| grid[&(i, j)];
    let (ni, nj) = (ni as i64, nj as i64);
    let u = [at(1, 0)[0] - at(0, 0)[0], at(1, 0)[1] - at(0, 0)[1]];
    let v = [at(0, 1)[0] - at(0, 0)[0], at(0, 1)[1] - at(0, 0)[1]];
    let mirrored = u[0] * v[1] - u[1] * v[0] < 0.0;
    // A label (i, j) of the board to the grid's cell, for each candidate labelling.
    type Map = Box<dyn Fn(i64, i64) -> (i64, i64)>;
    let base: Map = if mirrored { Box::new(move |i, j| (i, nj - 1 - j)) } else { Box::new(|i, j| (i, j)) };
    let (mi, mj) = (ni, nj);
    let rotations: Vec<(usize, usize, Map)> = vec![
        (mi as usize, mj as usize, Box::new(|i, j| (i, j))),
        (mi as usize, mj as usize, Box::new(move |i, j| (mi - 1 - i, mj - 1 - j))),
        (mj as usize, mi as usize, Box::new(move |i, j| (mi - 1 - j, i))),
        (mj as usize, mi as usize, Box::new(move |i, j| (j, mj - 1 - i))),
    ];
    let mut good = Vec::new();
    for (c, r, rot) in rotations {
        if (c, r) != (board.cols, board.rows) {
            continue;
        }
        let cell_of = |i: i64, j: i64| {
            let (x, y) = rot(i, j);
            base(x, y)
        };
        // Handedness after the rotation (rotations keep it, but check: a square board's
        // transposed labels would not).
        let (p00, p10, p01) = (grid[&cell_of(0, 0)], grid[&cell_of(1, 0)], grid[&cell_of(0, 1)]);
        let (du, dv) = ([p10[0] - p00[0], p10[1] - p00[1]], [p01[0] - p00[0], p01[1] - p00[1]]);
        if du[0] * dv[1] - du[1] * dv[0] <= 0.0 {
            continue;
        }
        // The square diagonally outside the first corner against its neighbour along the
        // board's y (always of the other colour).
        let outside = [p00[0] - 0.5 * (du[0] + dv[0]), p00[1] - 0.5 * (du[1] + dv[1])];
        let beside = [p00[0] - 0.5 * du[0] + 0.5 * dv[0], p00[1] - 0.5 * du[1] + 0.5 * dv[1]];
        if g.sample(outside[0], outside[1]) < g.sample(beside[0], beside[1]) {
            good.push((0..board.rows as i64).flat_map(|j| (0..board.cols as i64).map(move |i| (i, j))).map(|(i, j)| grid[&cell_of(i, j)]).collect::<Vec<_>>());
        }
    }
    match good.len() {
        1 => Ok(good.remove(0)),
        0 => Err(CornerError::Grid { cols: board.cols, rows: board.rows, got_cols: ni as usize, got_rows: nj as usize }),
        _ => Err(CornerError::Ambiguous),
    }
}

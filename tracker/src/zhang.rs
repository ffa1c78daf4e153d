//! Camera calibration from views of a planar board (Zhang, "A flexible new technique for
//! camera calibration", 2000): a homography per view by normalised DLT, the intrinsics in
//! closed form from the homographies (skew taken as zero), each view's pose from its
//! homography, then Levenberg-Marquardt over every parameter, lens distortion included
//! (radial k1, k2 and tangential p1, p2), minimising the reprojection error.

use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, SymmetricEigen, Vector3};

use crate::board::Pose;
use crate::camera::CameraModel;

/// Intrinsics and distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// fx, fy, px.
    pub focal_px: [f64; 2],
    /// cx, cy, px.
    pub principal_px: [f64; 2],
    /// k1, k2.
    pub radial: [f64; 2],
    /// p1, p2.
    pub tangential: [f64; 2],
}

/// A fitted calibration: the intrinsics, each view's pose, the RMS reprojection error over
/// every corner (px) and each view's.
#[derive(Clone, Debug)]
pub struct Fit {
    /// Intrinsics and distortion.
    pub intrinsics: Intrinsics,
    /// Each view's board pose.
    pub poses: Vec<Pose>,
    /// sqrt(mean over corners of the squared distance), px.
    pub rms_px: f64,
    /// The same per view, px.
    pub view_rms_px: Vec<f64>,
}

/// Why a calibration could not be fitted.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Fewer than three views.
    #[error("calibration needs at least 3 views of the board, got {0}")]
    TooFewViews(usize),
    /// The views do not constrain the intrinsics (boards all parallel, say).
    #[error("the views do not determine the camera (tilt the board differently between images)")]
    Degenerate,
}

/// A camera model of `width_px` x `height_px` with these intrinsics (the pose is set apart).
fn model(k: &Intrinsics, width_px: u32, height_px: u32) -> CameraModel {
    CameraModel {
        width_px,
        height_px,
        focal_px: k.focal_px,
        principal_px: k.principal_px,
        radial: k.radial,
        tangential: k.tangential,
        rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        centre_mm: [0.0; 3],
    }
}

/// The homography taking board points (mm) to image points (px), by DLT on normalised points.
fn homography(board: &[[f64; 2]], image: &[[f64; 2]]) -> Matrix3<f64> {
    let norm = |p: &[[f64; 2]]| {
        let n = p.len() as f64;
        let (mx, my) = (p.iter().map(|q| q[0]).sum::<f64>() / n, p.iter().map(|q| q[1]).sum::<f64>() / n);
        let d = p.iter().map(|q| (q[0] - mx).hypot(q[1] - my)).sum::<f64>() / n;
        let s = std::f64::consts::SQRT_2 / d.max(1e-12);
        Matrix3::new(s, 0.0, -s * mx, 0.0, s, -s * my, 0.0, 0.0, 1.0)
    };
    let (tb, ti) = (norm(board), norm(image));
    let mut ata = DMatrix::<f64>::zeros(9, 9);
    for (b, i) in board.iter().zip(image) {
        let pb = tb * Vector3::new(b[0], b[1], 1.0);
        let pi = ti * Vector3::new(i[0], i[1], 1.0);
        let (x, y, u, v) = (pb[0], pb[1], pi[0], pi[1]);
        for row in [[-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u], [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]] {
            for r in 0..9 {
                for c in 0..9 {
                    ata[(r, c)] += row[r] * row[c];
                }
            }
        }
    }
    let h = smallest_eigenvector(ata);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    ti.try_inverse().expect("a scaling is invertible") * hn * tb
}

fn smallest_eigenvector(m: DMatrix<f64>) -> DVector<f64> {
    let e = SymmetricEigen::new(m);
    let k = e.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).map(|(k, _)| k).unwrap_or(0);
    e.eigenvectors.column(k).into_owned()
}

/// Zhang's closed form for the intrinsics (zero skew) from homographies.
fn initial_intrinsics(hs: &[Matrix3<f64>]) -> Result<Intrinsics, FitError> {
    let v = |h: &Matrix3<f64>, i: usize, j: usize| {
        [
            h[(0, i)] * h[(0, j)],
            h[(0, i)] * h[(1, j)] + h[(1, i)] * h[(0, j)],
            h[(1, i)] * h[(1, j)],
            h[(2, i)] * h[(0, j)] + h[(0, i)] * h[(2, j)],
            h[(2, i)] * h[(1, j)] + h[(1, i)] * h[(2, j)],
            h[(2, i)] * h[(2, j)],
        ]
    };
    let mut vtv = DMatrix::<f64>::zeros(6, 6);
    for h in hs {
        let (v12, v11, v22) = (v(h, 0, 1), v(h, 0, 0), v(h, 1, 1));
        let d: [f64; 6] = std::array::from_fn(|k| v11[k] - v22[k]);
        for row in [v12, d] {
            for r in 0..6 {
                for c in 0..6 {
                    vtv[(r, c)] += row[r] * row[c];
                }
            }
        }
    }
    let b = smallest_eigenvector(vtv);
    let (b11, b12, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    let den = b11 * b22 - b12 * b12;
    let v0 = (b12 * b13 - b11 * b23) / den;
    let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
    let alpha2 = lambda / b11;
    let beta2 = lambda * b11 / den;
    if !(alpha2 > 0.0 && beta2 > 0.0 && alpha2.is_finite() && beta2.is_finite()) {
        return Err(FitError::Degenerate);
    }
    let u0 = -b13 * alpha2 / lambda;
    Ok(Intrinsics { focal_px: [alpha2.sqrt(), beta2.sqrt()], principal_px: [u0, v0], radial: [0.0; 2], tangential: [0.0; 2] })
}

/// A view's pose from its homography and the intrinsics (board in front of the camera).
fn initial_pose(h: &Matrix3<f64>, k: &Intrinsics) -> Pose {
    let kinv = Matrix3::new(k.focal_px[0], 0.0, k.principal_px[0], 0.0, k.focal_px[1], k.principal_px[1], 0.0, 0.0, 1.0)
        .try_inverse()
        .expect("focal lengths are positive");
    let (h1, h2, h3) = (kinv * h.column(0), kinv * h.column(1), kinv * h.column(2));
    let mut s = 1.0 / h1.norm();
    if (s * h3)[2] < 0.0 {
        s = -s;
    }
    let (r1, r2) = (s * h1, s * h2);
    let r = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    // The nearest rotation.
    let svd = r.svd(true, true);
    let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v_t"));
    let mut rot = u * vt;
    if rot.determinant() < 0.0 {
        rot = -rot;
    }
    let t = s * h3;
    Pose { rotation: std::array::from_fn(|i| std::array::from_fn(|j| rot[(i, j)])), translation_mm: [t[0], t[1], t[2]] }
}

const INTRINSIC_PARAMS: usize = 8;

fn pack(k: &Intrinsics, poses: &[Pose]) -> Vec<f64> {
    let mut p = vec![k.focal_px[0], k.focal_px[1], k.principal_px[0], k.principal_px[1], k.radial[0], k.radial[1], k.tangential[0], k.tangential[1]];
    for pose in poses {
        let m = Matrix3::from_fn(|i, j| pose.rotation[i][j]);
        let a = Rotation3::from_matrix_unchecked(m).scaled_axis();
        p.extend([a[0], a[1], a[2], pose.translation_mm[0], pose.translation_mm[1], pose.translation_mm[2]]);
    }
    p
}

fn unpack(p: &[f64]) -> (Intrinsics, Vec<Pose>) {
    let k = Intrinsics { focal_px: [p[0], p[1]], principal_px: [p[2], p[3]], radial: [p[4], p[5]], tangential: [p[6], p[7]] };
    let poses = p[INTRINSIC_PARAMS..]
        .chunks_exact(6)
        .map(|q| {
            let r = Rotation3::new(Vector3::new(q[0], q[1], q[2]));
            Pose { rotation: std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)])), translation_mm: [q[3], q[4], q[5]] }
        })
        .collect();
    (k, poses)
}

/// Where board point `b` (mm) lands in a view at `pose`, px.
pub fn reproject(cam: &CameraModel, pose: &Pose, b: [f64; 2]) -> [f64; 2] {
    let r = &pose.rotation;
    let c = [0, 1, 2].map(|i| r[i][0] * b[0] + r[i][1] * b[1] + pose.translation_mm[i]);
    cam.project_camera(c).unwrap_or([f64::NAN; 2])
}

fn residuals(p: &[f64], board: &[[f64; 2]], views: &[Vec<[f64; 2]>], size: (u32, u32)) -> Vec<f64> {
    let (k, poses) = unpack(p);
    let cam = model(&k, size.0, size.1);
    let mut r = Vec::with_capacity(2 * board.len() * views.len());
    for (pose, seen) in poses.iter().zip(views) {
        for (b, s) in board.iter().zip(seen) {
            let q = reproject(&cam, pose, *b);
            r.extend([q[0] - s[0], q[1] - s[1]]);
        }
    }
    r
}

/// Fit the camera to `views` (each the board's corners in order, px) of `board_mm` (the
/// corners on the board, mm) in images of `size` px.
pub fn calibrate(board_mm: &[[f64; 2]], views: &[Vec<[f64; 2]>], size: (u32, u32)) -> Result<Fit, FitError> {
    if views.len() < 3 {
        return Err(FitError::TooFewViews(views.len()));
    }
    let hs: Vec<Matrix3<f64>> = views.iter().map(|v| homography(board_mm, v)).collect();
    let k0 = initial_intrinsics(&hs)?;
    let poses0: Vec<Pose> = hs.iter().map(|h| initial_pose(h, &k0)).collect();
    let mut p = pack(&k0, &poses0);
    let cost = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>();
    let mut r = residuals(&p, board_mm, views, size);
    let mut c = cost(&r);
    if !c.is_finite() {
        return Err(FitError::Degenerate);
    }
    let mut lambda = 1e-3;
    for _ in 0..200 {
        // The Jacobian by central differences.
        let n = p.len();
        let m = r.len();
        let mut j = DMatrix::<f64>::zeros(m, n);
        for k in 0..n {
            let h = 1e-6 * p[k].abs().max(1e-2);
            let (mut a, mut b) = (p.clone(), p.clone());
            a[k] += h;
            b[k] -= h;
            let (ra, rb) = (residuals(&a, board_mm, views, size), residuals(&b, board_mm, views, size));
            for i in 0..m {
                j[(i, k)] = (ra[i] - rb[i]) / (2.0 * h);
            }
        }
        let jt = j.transpose();
        let jtj = &jt * &j;
        let g = &jt * DVector::from_vec(r.clone());
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj.clone();
            for d in 0..n {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-12);
            }
            let Some(step) = a.cholesky().map(|ch| ch.solve(&(-&g))) else {
                lambda *= 10.0;
                continue;
            };
            let trial: Vec<f64> = p.iter().zip(step.iter()).map(|(x, d)| x + d).collect();
            let rt = residuals(&trial, board_mm, views, size);
            let ct = cost(&rt);
            if ct.is_finite() && ct < c {
                let gain = (c - ct) / c.max(1e-300);
                p = trial;
                r = rt;
                c = ct;
                lambda = (lambda / 3.0).max(1e-12);
                improved = gain > 1e-12;
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    let (intrinsics, poses) = unpack(&p);
    let per = board_mm.len();
    let view_rms_px = r.chunks(2 * per).map(|v| (v.iter().map(|x| x * x).sum::<f64>() / per as f64).sqrt()).collect();
    Ok(Fit { intrinsics, poses, rms_px: (c / (per * views.len()) as f64).sqrt(), view_rms_px })
}

/// The camera model of a fit, posed by its last view: a board lying on the workspace plane
/// with its first inner corner at `origin_mm` of the paper's frame, its rows along +X and its
/// columns along -Y.
pub fn workspace_camera(fit: &Fit, size: (u32, u32), origin_mm: [f64; 2]) -> CameraModel {
    let last = fit.poses.last().expect("a fit has views");
    // Board to camera: R_b p_b + t_b; board to world: p_w = O + D p_b with D = diag(1, -1, -1).
    // So world to camera: R = R_b D, centre C = O - D R_b^T t_b.
    let rb = Matrix3::from_fn(|i, j| last.rotation[i][j]);
    let d = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    let r = rb * d;
    let t = Vector3::from(last.translation_mm);
    let c = Vector3::new(origin_mm[0], origin_mm[1], 0.0) - d * rb.transpose() * t;
    CameraModel {
        rotation: std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)])),
        centre_mm: [c[0], c[1], c[2]],
        ..model(&fit.intrinsics, size.0, size.1)
    }
}

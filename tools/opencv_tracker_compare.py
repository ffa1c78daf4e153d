"""The camera tracker against OpenCV on the same rendered frames: calibration from the same
checkerboard images, the tip found in the same frames, both mapped to mm and compared with the
frames' truth, and the time per frame of each on one core.

Not part of the project's build: a side-by-side run for the docs (docs/tracker.md). Needs
`pip install opencv-python-headless numpy` and the release `tracker` binary:

    tracker render-boards --out boards
    tracker calibrate --images boards --board 9x6 --square-mm 8 --origin-mm -10,20 --out cal.json
    tracker render --out seq --frames 300
    tracker track --frames seq --calibration cal.json --out ours.csv
    python3 tools/opencv_tracker_compare.py --boards boards --frames seq --ours ours.csv --calibration cal.json

OpenCV's side is the usual recipe: findChessboardCorners + cornerSubPix + calibrateCamera (k1, k2,
p1, p2; k3 fixed at 0, as ours), the plane's pose by solvePnP on the last board (flat on the
plane, its first inner corner at --origin-mm, rows along +X, columns along -Y); the tip by an HSV
threshold on red, the largest connected component, its centroid, undistortPoints and the ray met
with the plane. Prints a table and one JSON line last.
"""
import argparse
import csv
import json
import os
import time

import cv2
import numpy as np

cv2.setNumThreads(1)
ap = argparse.ArgumentParser()
ap.add_argument("--boards", required=True)
ap.add_argument("--frames", required=True)
ap.add_argument("--ours", required=True, help="tracker track's CSV on --frames")
ap.add_argument("--calibration", required=True, help="tracker calibrate's JSON (its figures, and to label the flat board's corners)")
ap.add_argument("--board", default="9x6")
ap.add_argument("--square-mm", type=float, default=8.0)
ap.add_argument("--origin-mm", default="-10,20")
a = ap.parse_args()
cols, rows = map(int, a.board.lower().split("x"))
origin = np.array([float(v) for v in a.origin_mm.split(",")])
ours_cal = json.load(open(a.calibration))

# --- calibration -------------------------------------------------------------------------
names = sorted(n for n in os.listdir(a.boards) if n.lower().endswith((".png", ".jpg", ".jpeg")))
board = np.zeros((rows * cols, 3), np.float32)
board[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * a.square_mm
image_points, size = [], None
for n in names:
    grey = cv2.cvtColor(cv2.imread(os.path.join(a.boards, n)), cv2.COLOR_BGR2GRAY)
    size = grey.shape[::-1]
    ok, corners = cv2.findChessboardCorners(grey, (cols, rows))
    if not ok:
        raise SystemExit(f"{n}: OpenCV did not find the board")
    corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4))
    image_points.append(corners)
flags = cv2.CALIB_FIX_K3
rms_px, K, dist, _, _ = cv2.calibrateCamera([board] * len(names), image_points, size, None, None, flags=flags)


# The flat board's corners in the paper's frame: each OpenCV corner takes the label of the
# nearest of ours projected through our calibration (labels only; positions are OpenCV's).
def our_project(cam, p):
    R = np.array(cam["rotation"])
    c = R @ (np.array([p[0], p[1], 0.0]) - np.array(cam["centre_mm"]))
    x, y = c[0] / c[2], c[1] / c[2]
    k1, k2 = cam["radial"]
    p1, p2 = cam["tangential"]
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2 * r2
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.array([cam["focal_px"][0] * xd + cam["principal_px"][0], cam["focal_px"][1] * yd + cam["principal_px"][1]])


world = [origin + np.array([i * a.square_mm, -j * a.square_mm]) for j in range(rows) for i in range(cols)]
ours_px = np.array([our_project(ours_cal["camera"], w) for w in world])
last = image_points[-1].reshape(-1, 2)
labels = [int(np.argmin(np.linalg.norm(ours_px - p, axis=1))) for p in last]
object_world = np.array([[world[l][0], world[l][1], 0.0] for l in labels], np.float32)
_, rvec, tvec = cv2.solvePnP(object_world, last, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
R, _ = cv2.Rodrigues(rvec)
centre = -R.T @ tvec.reshape(3)


def to_plane(px):
    n = cv2.undistortPoints(np.array([[px]], np.float64), K, dist).reshape(2)
    ray = R.T @ np.array([n[0], n[1], 1.0])
    s = -centre[2] / ray[2]
    return centre[:2] + s * ray[:2]


# --- the tip -------------------------------------------------------------------------------
truth = {}
with open(os.path.join(a.frames, "truth.csv")) as f:
    for row in csv.DictReader(f):
        truth[row["frame"]] = (float(row["t_s"]), np.array([float(row["x_mm"]), float(row["y_mm"])]))
ours = {}
with open(a.ours) as f:
    for row in csv.DictReader(f):
        if row["x_mm"]:
            ours[float(row["t_s"])] = np.array([float(row["x_mm"]), float(row["y_mm"])])

cv_err, our_err, cv_ms, missed = [], [], [], 0
for name in sorted(truth):
    t_s, want = truth[name]
    bgr = cv2.imread(os.path.join(a.frames, name))
    start = time.perf_counter()
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    mask = cv2.inRange(hsv, (0, 120, 60), (10, 255, 255)) | cv2.inRange(hsv, (170, 120, 60), (180, 255, 255))
    n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    found = None
    if n > 1:
        best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        found = to_plane(centroids[best])
    cv_ms.append((time.perf_counter() - start) * 1e3)
    if found is None:
        missed += 1
    else:
        cv_err.append(np.linalg.norm(found - want))
    mine = min(ours, key=lambda t: abs(t - t_s)) if ours else None
    if mine is not None and abs(mine - t_s) < 1e-6:
        our_err.append(np.linalg.norm(ours[mine] - want))


def figures(e):
    e = np.array(e)
    return dict(rms_mm=float(np.sqrt(np.mean(e**2))), p99_mm=float(np.percentile(e, 99)), max_mm=float(e.max()))


out = {
    "opencv": cv2.__version__,
    "frames": len(truth),
    "calibration_px": {"opencv": float(rms_px), "ours": ours_cal["reprojection_px"]},
    "tip": {"opencv": figures(cv_err), "ours": figures(our_err)},
    "opencv_missed": missed,
    "opencv_ms_per_frame_whole": float(np.median(cv_ms)),
}
print(f"{len(truth)} frames, {len(names)} board images; OpenCV {cv2.__version__}, one thread")
print(f"  calibration reprojection   OpenCV {rms_px:.3f} px RMS   ours {ours_cal['reprojection_px']:.3f} px RMS")
o, m = out["tip"]["opencv"], out["tip"]["ours"]
print(f"  tip error, OpenCV          RMS {o['rms_mm']:.4f} mm, p99 {o['p99_mm']:.4f} mm, max {o['max_mm']:.4f} mm ({missed} frames missed)")
print(f"  tip error, ours            RMS {m['rms_mm']:.4f} mm, p99 {m['p99_mm']:.4f} mm, max {m['max_mm']:.4f} mm")
print(f"  OpenCV time per frame      {out['opencv_ms_per_frame_whole']:.2f} ms searched whole (median)")
print(json.dumps(out))

//! Finding the coloured tip in a frame: a colour model, connected components, the best
//! candidate by size, shape and contrast, and a sub-pixel centroid.
//!
//! The colour score of a pixel is its chroma along the tip's hue: with a = r - (g + b) / 2 and
//! b = (g - b) * sqrt(3) / 2 (the opponent plane, grey at the origin), the score is the
//! projection of (a, b) on the hue's direction. It is linear in the pixel's RGB, so a pixel
//! half covered by the tip scores half: the centroid weighted by it is sub-pixel and unbiased
//! at the disc's edge. A pixel whose chroma points too far from the hue scores nothing.

use serde::{Deserialize, Serialize};

use crate::frame::Frame;

/// The tip's colour and size, and what the detector accepts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TipModel {
    /// The tip's hue, deg (0 red, 120 green, 240 blue).
    pub hue_deg: f64,
    /// How far a pixel's hue may be from it, deg.
    pub hue_tolerance_deg: f64,
    /// The score that marks a pixel as the tip's, DN.
    pub min_score: f64,
    /// The score below which a pixel is noise (subtracted from every weight), DN.
    pub noise_floor: f64,
    /// The tip's diameter, px (from the calibration: its diameter in mm times px per mm).
    pub diameter_px: f64,
    /// A second candidate at least this fraction of the best's quality makes the frame
    /// ambiguous: no position.
    pub ambiguity: f64,
}

impl Default for TipModel {
    fn default() -> Self {
        TipModel { hue_deg: 0.0, hue_tolerance_deg: 30.0, min_score: 40.0, noise_floor: 10.0, diameter_px: 14.4, ambiguity: 0.6 }
    }
}

/// A rectangle of pixels, `[u0, u1) x [v0, v1)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    /// First column.
    pub u0: u32,
    /// First row.
    pub v0: u32,
    /// One past the last column.
    pub u1: u32,
    /// One past the last row.
    pub v1: u32,
}

impl Rect {
    /// The whole frame.
    pub fn all(f: &Frame) -> Rect {
        Rect { u0: 0, v0: 0, u1: f.width, v1: f.height }
    }

    /// A square of half-width `half` px around `c`, inside the frame.
    pub fn around(f: &Frame, c: [f64; 2], half: f64) -> Rect {
        let clip = |x: f64, hi: u32| x.clamp(0.0, hi as f64) as u32;
        Rect { u0: clip(c[0] - half, f.width), v0: clip(c[1] - half, f.height), u1: clip(c[0] + half + 1.0, f.width), v1: clip(c[1] + half + 1.0, f.height) }
    }
}

/// What the detector saw in one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// The tip's centre, px; `None` when no tip was found or the frame cannot tell.
    pub px: Option<[f64; 2]>,
    /// 0 (no position) to 1.
    pub confidence: f64,
    /// Why there is no position, when there is none.
    pub why_not: Option<WhyNot>,
    /// Candidates considered (components of marked pixels).
    pub candidates: usize,
}

/// Why a frame gave no position.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WhyNot {
    /// No component of the tip's colour and size.
    NoTip,
    /// Two candidates of like quality.
    Ambiguous,
    /// Most of the frame is at full scale.
    Saturated,
    /// The frame is (nearly) black.
    Dark,
}

impl WhyNot {
    /// A word for logs and the state stream.
    pub fn as_str(self) -> &'static str {
        match self {
            WhyNot::NoTip => "no_tip",
            WhyNot::Ambiguous => "ambiguous",
            WhyNot::Saturated => "saturated",
            WhyNot::Dark => "dark",
        }
    }
}

impl Detection {
    fn none(why: WhyNot, candidates: usize) -> Detection {
        Detection { px: None, confidence: 0.0, why_not: Some(why), candidates }
    }
}

/// The colour scorer of a [`TipModel`].
struct Scorer {
    dir: [f64; 2],
    cos_tol: f64,
}

impl Scorer {
    fn new(m: &TipModel) -> Scorer {
        let h = m.hue_deg.to_radians();
        Scorer { dir: [h.cos(), h.sin()], cos_tol: m.hue_tolerance_deg.to_radians().cos() }
    }

    /// The pixel's chroma along the hue, DN; 0 off the hue.
    fn score(&self, p: &[u8]) -> f64 {
        let (r, g, b) = (p[0] as f64, p[1] as f64, p[2] as f64);
        let a = r - (g + b) / 2.0;
        let c = (g - b) * 0.866_025_403_784_438_6;
        let along = a * self.dir[0] + c * self.dir[1];
        let norm = (a * a + c * c).sqrt();
        if along <= 0.0 || along < self.cos_tol * norm {
            0.0
        } else {
            along
        }
    }
}

/// One component of marked pixels, with its weighted centroid.
struct Component {
    area: usize,
    bbox: Rect,
    mean_score: f64,
    centroid_px: [f64; 2],
}

/// Find the tip in `roi` of `frame`.
pub fn detect(frame: &Frame, roi: Rect, model: &TipModel) -> Detection {
    if let Some(why) = exposure_fault(frame) {
        return Detection::none(why, 0);
    }
    let scorer = Scorer::new(model);
    rank(components(frame, roi, model, &scorer), model)
}

/// Find the tip anywhere in `frame`: a coarse pass over a grid of about a quarter of the
/// tip's diameter finds the pixels of its colour, and only the regions around them are
/// searched pixel by pixel.
pub fn detect_whole(frame: &Frame, model: &TipModel) -> Detection {
    if let Some(why) = exposure_fault(frame) {
        return Detection::none(why, 0);
    }
    let scorer = Scorer::new(model);
    let step = ((model.diameter_px / 4.0).floor() as usize).max(1);
    let mut regions: Vec<Rect> = Vec::new();
    for v in (0..frame.height as usize).step_by(step) {
        let row = v * frame.width as usize * 3;
        for u in (0..frame.width as usize).step_by(step) {
            if scorer.score(&frame.rgb[row + 3 * u..row + 3 * u + 3]) < model.min_score {
                continue;
            }
            let r = Rect::around(frame, [u as f64, v as f64], model.diameter_px + step as f64);
            add_region(&mut regions, r);
        }
    }
    // Regions that grew into each other are one.
    let mut merged: Vec<Rect> = Vec::new();
    for r in regions {
        add_region(&mut merged, r);
    }
    let comps = merged.into_iter().flat_map(|r| components(frame, r, model, &scorer)).collect();
    rank(comps, model)
}

/// Grow the region of `regions` that `r` touches to hold it, or add `r`.
fn add_region(regions: &mut Vec<Rect>, r: Rect) {
    match regions.iter_mut().find(|q| q.u0 <= r.u1 && r.u0 <= q.u1 && q.v0 <= r.v1 && r.v0 <= q.v1) {
        Some(q) => *q = Rect { u0: q.u0.min(r.u0), v0: q.v0.min(r.v0), u1: q.u1.max(r.u1), v1: q.v1.max(r.v1) },
        None => regions.push(r),
    }
}

/// The components of marked pixels (8-neighbours, score at least `min_score`) in `roi`.
fn components(frame: &Frame, roi: Rect, model: &TipModel, scorer: &Scorer) -> Vec<Component> {
    let (rw, rh) = ((roi.u1 - roi.u0) as usize, (roi.v1 - roi.v0) as usize);
    let w = frame.width as usize;
    let mut score = vec![0f32; rw * rh];
    for v in 0..rh {
        let row = ((roi.v0 as usize + v) * w + roi.u0 as usize) * 3;
        for u in 0..rw {
            score[v * rw + u] = scorer.score(&frame.rgb[row + 3 * u..row + 3 * u + 3]) as f32;
        }
    }
    let mut label = vec![false; rw * rh];
    let mut comps = Vec::new();
    let mut stack = Vec::new();
    for start in 0..rw * rh {
        if label[start] || (score[start] as f64) < model.min_score {
            continue;
        }
        label[start] = true;
        stack.push(start);
        let (mut area, mut sum) = (0usize, 0.0);
        let (mut u0, mut v0, mut u1, mut v1) = (usize::MAX, usize::MAX, 0, 0);
        while let Some(i) = stack.pop() {
            let (u, v) = (i % rw, i / rw);
            area += 1;
            sum += score[i] as f64;
            (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
            for dv in -1i64..=1 {
                for du in -1i64..=1 {
                    let (nu, nv) = (u as i64 + du, v as i64 + dv);
                    if nu < 0 || nv < 0 || nu >= rw as i64 || nv >= rh as i64 {
                        continue;
                    }
                    let j = nv as usize * rw + nu as usize;
                    if !label[j] && (score[j] as f64) >= model.min_score {
                        label[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        // The centroid over the component's box grown by 2 px, each pixel weighted by its
        // score above the noise floor.
        let g = 2;
        let (bu0, bv0) = (u0.saturating_sub(g), v0.saturating_sub(g));
        let (bu1, bv1) = ((u1 + 1 + g).min(rw), (v1 + 1 + g).min(rh));
        let (mut sw, mut su, mut sv) = (0.0, 0.0, 0.0);
        for v in bv0..bv1 {
            for u in bu0..bu1 {
                let wgt = (score[v * rw + u] as f64 - model.noise_floor).max(0.0);
                sw += wgt;
                su += wgt * u as f64;
                sv += wgt * v as f64;
            }
        }
        let bbox = Rect { u0: roi.u0 + u0 as u32, v0: roi.v0 + v0 as u32, u1: roi.u0 + u1 as u32 + 1, v1: roi.v0 + v1 as u32 + 1 };
        comps.push(Component { area, bbox, mean_score: sum / area as f64, centroid_px: [roi.u0 as f64 + su / sw, roi.v0 as f64 + sv / sw] });
    }
    comps
}

/// The best component, if it is clearly the best.
fn rank(comps: Vec<Component>, model: &TipModel) -> Detection {
    let expected = std::f64::consts::PI * (model.diameter_px / 2.0).powi(2);
    // Quality in 0..1: size against the expected disc, fill of the bounding square (a disc
    // fills pi/4 of it), and contrast.
    let quality = |c: &Component| {
        let ratio = c.area as f64 / expected;
        let size = if (0.3..=3.0).contains(&ratio) { (-(ratio.ln()).powi(2) / 0.5).exp() } else { 0.0 };
        let side = (c.bbox.u1 - c.bbox.u0).max(c.bbox.v1 - c.bbox.v0) as f64;
        let fill = c.area as f64 / (side * side);
        let shape = (1.0 - (fill - std::f64::consts::FRAC_PI_4).abs() / std::f64::consts::FRAC_PI_4).clamp(0.0, 1.0);
        let contrast = ((c.mean_score - model.min_score) / model.min_score).clamp(0.0, 1.0);
        size * shape.sqrt() * contrast.sqrt()
    };
    let mut ranked: Vec<(f64, &Component)> = comps.iter().map(|c| (quality(c), c)).filter(|(q, _)| *q > 0.05).collect();
    ranked.sort_by(|a, b| b.0.total_cmp(&a.0));
    let Some(&(best_q, best)) = ranked.first() else {
        return Detection::none(WhyNot::NoTip, comps.len());
    };
    let second_q = ranked.get(1).map_or(0.0, |r| r.0);
    if second_q >= model.ambiguity * best_q {
        return Detection::none(WhyNot::Ambiguous, comps.len());
    }
    Detection { px: Some(best.centroid_px), confidence: best_q * (1.0 - second_q / best_q), why_not: None, candidates: comps.len() }
}

/// A frame too bright or too dark to measure, from a grid of every 16th pixel.
fn exposure_fault(frame: &Frame) -> Option<WhyNot> {
    let (mut n, mut saturated, mut sum) = (0usize, 0usize, 0u64);
    for v in (0..frame.height).step_by(16) {
        for u in (0..frame.width).step_by(16) {
            let p = frame.at(u, v);
            n += 1;
            saturated += usize::from(p.iter().all(|&c| c >= 250));
            sum += p.iter().map(|&c| c as u64).sum::<u64>();
        }
    }
    if n == 0 {
        return Some(WhyNot::Dark);
    }
    if saturated * 2 > n {
        Some(WhyNot::Saturated)
    } else if (sum as f64 / (3 * n) as f64) < 12.0 {
        Some(WhyNot::Dark)
    } else {
        None
    }
}

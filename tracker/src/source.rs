//! Where frames come from: a recorded sequence (a directory of PNG or JPEG frames, an MJPEG
//! file) for replay, or a V4L2 camera (a USB/UVC camera, or the Pi camera through its V4L2
//! interface; feature `camera`, Linux only). Each frame is stamped with its capture time.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::frame::{Frame, FrameError};

/// One frame as a source hands it over.
#[derive(Clone, Debug)]
pub struct Captured {
    /// The frame.
    pub frame: Frame,
    /// Its capture time on the source's clock, s (a recording's own times; a camera's seconds
    /// since it was opened).
    pub t_s: f64,
    /// When the source handed it over, before decoding: the start of the frame-to-sample
    /// latency.
    pub at: Instant,
    /// Its name in errors: the file, or the device and the frame's number.
    pub name: String,
}

/// A source that failed: each names the file or the device.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// It could not be opened (no such directory, file or device; nothing in it).
    #[error("{source_name}: {why}")]
    Open {
        /// The directory, file or device.
        source_name: String,
        /// The reason.
        why: String,
    },
    /// It failed while frames were read (a camera unplugged, a file that ends mid-frame).
    #[error("{source_name}: {why}")]
    Read {
        /// The directory, file or device.
        source_name: String,
        /// The reason.
        why: String,
    },
    /// A frame that could not be decoded.
    #[error(transparent)]
    Frame(#[from] FrameError),
}

/// A source of frames.
pub trait FrameSource: Send {
    /// The next frame; `None` at the end of a recording (a camera never ends: it fails).
    fn next_frame(&mut self) -> Result<Option<Captured>, SourceError>;
    /// What it is, for messages (`frames:DIR`, `camera:/dev/video0`).
    fn describe(&self) -> String;
}

/// A source as named on a command line: `camera:DEVICE`, `frames:DIR` or `mjpeg:FILE`.
#[derive(Clone, Debug, PartialEq)]
pub enum SourceSpec {
    /// A V4L2 camera, e.g. `/dev/video0`.
    Camera(PathBuf),
    /// A directory of PNG or JPEG frames (see [`Recorded::frames`]).
    Frames(PathBuf),
    /// An MJPEG file (see [`Recorded::mjpeg`]).
    Mjpeg(PathBuf),
}

impl std::str::FromStr for SourceSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (kind, rest) = s.split_once(':').ok_or_else(|| format!("'{s}': expected camera:DEVICE, frames:DIR or mjpeg:FILE"))?;
        if rest.is_empty() {
            return Err(format!("'{s}': the {kind} source needs a path"));
        }
        match kind {
            "camera" => Ok(SourceSpec::Camera(rest.into())),
            "frames" => Ok(SourceSpec::Frames(rest.into())),
            "mjpeg" => Ok(SourceSpec::Mjpeg(rest.into())),
            _ => Err(format!("'{s}': '{kind}' is not a source (camera:DEVICE, frames:DIR or mjpeg:FILE)")),
        }
    }
}

impl std::fmt::Display for SourceSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SourceSpec::Camera(p) => write!(f, "camera:{}", p.display()),
            SourceSpec::Frames(p) => write!(f, "frames:{}", p.display()),
            SourceSpec::Mjpeg(p) => write!(f, "mjpeg:{}", p.display()),
        }
    }
}

/// How a recording is played.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Playback {
    /// The frame rate where the recording has no capture times, Hz.
    pub fps: f64,
    /// Hand each frame over at its capture time (as a live camera would), or at once.
    pub paced: bool,
    /// Play it this many times over (0: for ever); each pass's times follow the last's.
    pub repeat: usize,
}

impl Default for Playback {
    fn default() -> Self {
        Playback { fps: 30.0, paced: false, repeat: 1 }
    }
}

impl SourceSpec {
    /// Open it: a recording played as `playback` says, a camera at `size_px` and `playback.fps`.
    pub fn open(&self, size_px: [u32; 2], playback: Playback) -> Result<Box<dyn FrameSource>, SourceError> {
        Ok(match self {
            SourceSpec::Camera(dev) => Box::new(camera::Camera::open(dev, size_px, playback.fps)?),
            SourceSpec::Frames(dir) => Box::new(Recorded::frames(dir, playback)?),
            SourceSpec::Mjpeg(file) => Box::new(Recorded::mjpeg(file, playback)?),
        })
    }
}

/// Where a recording's frames are.
enum Store {
    /// Files in a directory, decoded when handed over.
    Files(PathBuf, Vec<String>),
    /// One MJPEG file in memory: each frame's byte range.
    Mjpeg(PathBuf, Vec<u8>, Vec<std::ops::Range<usize>>),
}

/// A recorded sequence, replayed.
pub struct Recorded {
    store: Store,
    times_s: Vec<f64>,
    playback: Playback,
    next: usize,
    pass: usize,
    start: Option<Instant>,
}

impl Recorded {
    /// A directory of PNG or JPEG frames whose names sort in capture order, their capture
    /// times from `times.csv` beside them (`frame,t_s`) or from the frame rate.
    pub fn frames(dir: &Path, playback: Playback) -> Result<Recorded, SourceError> {
        let names = frame_names(dir)?;
        let times_s = match read_times(&dir.join("times.csv"))? {
            Some(t) => names
                .iter()
                .map(|n| t.get(n).copied().ok_or_else(|| open_error(&dir.join("times.csv"), format!("no row for {n}"))))
                .collect::<Result<_, _>>()?,
            None => rate_times(names.len(), playback.fps, dir)?,
        };
        Ok(Recorded::new(Store::Files(dir.into(), names), times_s, playback))
    }

    /// An MJPEG file (JPEG images one after another, as a camera's MJPEG stream is saved, e.g.
    /// by `ffmpeg -f v4l2 -input_format mjpeg -i /dev/video0 -c copy rec.mjpeg`), its frames
    /// at the frame rate.
    pub fn mjpeg(file: &Path, playback: Playback) -> Result<Recorded, SourceError> {
        let bytes = std::fs::read(file).map_err(|e| open_error(file, e.to_string()))?;
        let ranges = split_mjpeg(&bytes).map_err(|why| open_error(file, why))?;
        let times_s = rate_times(ranges.len(), playback.fps, file)?;
        Ok(Recorded::new(Store::Mjpeg(file.into(), bytes, ranges), times_s, playback))
    }

    fn new(store: Store, times_s: Vec<f64>, playback: Playback) -> Recorded {
        Recorded { store, times_s, playback, next: 0, pass: 0, start: None }
    }

    /// How many frames one pass has.
    pub fn len(&self) -> usize {
        self.times_s.len()
    }

    /// Whether it has none (never: opening refuses an empty recording).
    pub fn is_empty(&self) -> bool {
        self.times_s.is_empty()
    }

    /// One pass's length, s: the last frame's time after the first's, and one frame more.
    fn span_s(&self) -> f64 {
        let n = self.times_s.len();
        let step = if n > 1 { (self.times_s[n - 1] - self.times_s[0]) / (n - 1) as f64 } else { 1.0 / self.playback.fps };
        self.times_s[n - 1] - self.times_s[0] + step
    }
}

impl FrameSource for Recorded {
    fn next_frame(&mut self) -> Result<Option<Captured>, SourceError> {
        if self.next == self.times_s.len() {
            self.pass += 1;
            self.next = 0;
        }
        if self.playback.repeat != 0 && self.pass >= self.playback.repeat {
            return Ok(None);
        }
        let i = self.next;
        self.next += 1;
        let t_s = self.times_s[i] + self.pass as f64 * self.span_s();
        if self.playback.paced {
            let start = *self.start.get_or_insert_with(Instant::now);
            let due = Duration::from_secs_f64((t_s - self.times_s[0]).max(0.0));
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        let at = Instant::now();
        let (frame, name) = match &self.store {
            #[cfg(feature = "files")]
            Store::Files(dir, names) => {
                let path = dir.join(&names[i]);
                (Frame::read(&path)?, path.display().to_string())
            }
            #[cfg(not(feature = "files"))]
            Store::Files(dir, names) => return Err(open_error(&dir.join(&names[i]), "reading frames needs the tracker's `files` feature".into())),
            Store::Mjpeg(file, bytes, ranges) => {
                let name = format!("{} frame {}", file.display(), i + 1);
                (decode_jpeg(&bytes[ranges[i].clone()], &name)?, name)
            }
        };
        Ok(Some(Captured { frame, t_s, at, name }))
    }

    fn describe(&self) -> String {
        match &self.store {
            Store::Files(dir, _) => format!("frames:{}", dir.display()),
            Store::Mjpeg(file, ..) => format!("mjpeg:{}", file.display()),
        }
    }
}

fn open_error(path: &Path, why: String) -> SourceError {
    SourceError::Open { source_name: path.display().to_string(), why }
}

/// Frame `i` at `i / fps`.
fn rate_times(n: usize, fps: f64, source: &Path) -> Result<Vec<f64>, SourceError> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(open_error(source, format!("the frame rate {fps} must be positive")));
    }
    Ok((0..n).map(|i| i as f64 / fps).collect())
}

/// The PNG and JPEG files in `dir`, in name order; none is an error.
pub fn frame_names(dir: &Path) -> Result<Vec<String>, SourceError> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| open_error(dir, e.to_string()))?
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| {
            let l = n.to_ascii_lowercase();
            l.ends_with(".png") || l.ends_with(".jpg") || l.ends_with(".jpeg")
        })
        .collect();
    names.sort();
    if names.is_empty() {
        return Err(open_error(dir, "no PNG or JPEG frames".into()));
    }
    Ok(names)
}

/// `times.csv` (`frame,t_s`), if there is one: each frame's capture time, s.
fn read_times(path: &Path) -> Result<Option<std::collections::HashMap<String, f64>>, SourceError> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(None) };
    let mut out = std::collections::HashMap::new();
    for (n, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let at = |why: String| open_error(Path::new(&format!("{}:{}", path.display(), n + 1)), why);
        let (name, t) = line.split_once(',').ok_or_else(|| at("expected frame,t_s".into()))?;
        let t: f64 = t.trim().parse().ok().filter(|t: &f64| t.is_finite()).ok_or_else(|| at(format!("t_s '{}' is not a number", t.trim())))?;
        out.insert(name.trim().to_string(), t);
    }
    Ok(Some(out))
}

/// The byte ranges of the JPEG images in an MJPEG stream: from each start-of-image marker,
/// through its segments and entropy-coded data (where 0xFF is always followed by 0x00 or a
/// restart marker), to its end-of-image marker.
pub fn split_mjpeg(bytes: &[u8]) -> Result<Vec<std::ops::Range<usize>>, String> {
    let mut out = Vec::new();
    let mut i = 0;
    while i + 1 < bytes.len() {
        if !(bytes[i] == 0xFF && bytes[i + 1] == 0xD8) {
            i += 1;
            continue;
        }
        let start = i;
        i += 2;
        let end = loop {
            // At a marker: 0xFF, then its code.
            while i < bytes.len() && bytes[i] == 0xFF {
                i += 1;
            }
            let Some(&code) = bytes.get(i) else { return Err(format!("the image at byte {start} is cut short (no end-of-image marker)")) };
            i += 1;
            match code {
                0xD9 => break i,
                0x01 | 0xD0..=0xD7 => continue,
                _ => {
                    let len = bytes.get(i..i + 2).map(|b| u16::from_be_bytes([b[0], b[1]]) as usize);
                    let Some(len) = len.filter(|&l| l >= 2 && i + l <= bytes.len()) else {
                        return Err(format!("the image at byte {start} is cut short (a segment runs past the end)"));
                    };
                    i += len;
                    if code == 0xDA {
                        // Start of scan: the entropy-coded data runs to the next marker.
                        while i + 1 < bytes.len() && !(bytes[i] == 0xFF && bytes[i + 1] != 0x00 && !(0xD0..=0xD7).contains(&bytes[i + 1])) {
                            i += 1;
                        }
                        if i + 1 >= bytes.len() {
                            return Err(format!("the image at byte {start} is cut short (no end-of-image marker)"));
                        }
                    }
                }
            }
        };
        out.push(start..end);
        i = end;
    }
    if out.is_empty() {
        return Err("no JPEG images (no start-of-image marker)".into());
    }
    Ok(out)
}

/// Decode one JPEG image.
#[cfg(feature = "files")]
pub fn decode_jpeg(bytes: &[u8], name: &str) -> Result<Frame, FrameError> {
    let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Jpeg)
        .map_err(|e| FrameError::Read { file: name.into(), why: e.to_string() })?
        .into_rgb8();
    Ok(Frame { width: img.width(), height: img.height(), rgb: img.into_raw() })
}

/// Decode one JPEG image (not without the `files` feature).
#[cfg(not(feature = "files"))]
pub fn decode_jpeg(_bytes: &[u8], name: &str) -> Result<Frame, FrameError> {
    Err(FrameError::Read { file: name.into(), why: "decoding JPEG needs the tracker's `files` feature".into() })
}

/// A frame from packed YUYV (4:2:2, BT.601 limited range, as UVC cameras send it); `stride`
/// bytes per row.
pub fn yuyv_to_rgb(data: &[u8], width: u32, height: u32, stride: usize) -> Option<Frame> {
    let (w, h) = (width as usize, height as usize);
    if w % 2 != 0 || stride < 2 * w || data.len() < stride * (h.max(1) - 1) + 2 * w {
        return None;
    }
    let mut rgb = Vec::with_capacity(3 * w * h);
    let px = |y: u8, d: i32, e: i32| {
        let c = 298 * (y as i32 - 16);
        let clip = |v: i32| ((v + 128) >> 8).clamp(0, 255) as u8;
        [clip(c + 409 * e), clip(c - 100 * d - 208 * e), clip(c + 516 * d)]
    };
    for row in 0..h {
        for q in data[row * stride..row * stride + 2 * w].chunks_exact(4) {
            let (d, e) = (q[1] as i32 - 128, q[3] as i32 - 128);
            rgb.extend_from_slice(&px(q[0], d, e));
            rgb.extend_from_slice(&px(q[2], d, e));
        }
    }
    Some(Frame { width, height, rgb })
}

/// A frame from packed 24-bit RGB or BGR, `stride` bytes per row.
pub fn packed_to_rgb(data: &[u8], width: u32, height: u32, stride: usize, bgr: bool) -> Option<Frame> {
    let (w, h) = (width as usize, height as usize);
    if stride < 3 * w || data.len() < stride * (h.max(1) - 1) + 3 * w {
        return None;
    }
    let mut rgb = Vec::with_capacity(3 * w * h);
    for row in 0..h {
        let line = &data[row * stride..row * stride + 3 * w];
        if bgr {
            line.chunks_exact(3).for_each(|p| rgb.extend_from_slice(&[p[2], p[1], p[0]]));
        } else {
            rgb.extend_from_slice(line);
        }
    }
    Some(Frame { width, height, rgb })
}

pub mod camera {
    //! A V4L2 camera: opened at the calibration's size and the frame rate, in the first of
    //! MJPEG, YUYV, RGB24 or BGR24 it offers; each frame stamped when the driver hands it over.

    use super::{Captured, FrameSource, SourceError};
    use std::path::{Path, PathBuf};

    /// An open camera.
    pub struct Camera {
        #[cfg(all(feature = "camera", target_os = "linux"))]
        inner: linux::Inner,
        path: PathBuf,
    }

    impl Camera {
        /// Open `device` at `size_px` and `fps`. A missing device, one that is not a camera,
        /// one that offers none of the formats above or will not give `size_px`: an error
        /// naming the device and what it does offer.
        pub fn open(device: &Path, size_px: [u32; 2], fps: f64) -> Result<Camera, SourceError> {
            #[cfg(all(feature = "camera", target_os = "linux"))]
            {
                Ok(Camera { inner: linux::Inner::open(device, size_px, fps)?, path: device.into() })
            }
            #[cfg(not(all(feature = "camera", target_os = "linux")))]
            {
                let _ = (size_px, fps);
                Err(SourceError::Open { source_name: device.display().to_string(), why: "V4L2 cameras need Linux and the tracker's `camera` feature".into() })
            }
        }
    }

    impl FrameSource for Camera {
        fn next_frame(&mut self) -> Result<Option<Captured>, SourceError> {
            #[cfg(all(feature = "camera", target_os = "linux"))]
            {
                self.inner.next(&self.path).map(Some)
            }
            #[cfg(not(all(feature = "camera", target_os = "linux")))]
            {
                Err(SourceError::Read { source_name: self.path.display().to_string(), why: "no camera support in this build".into() })
            }
        }

        fn describe(&self) -> String {
            format!("camera:{}", self.path.display())
        }
    }

    #[cfg(all(feature = "camera", target_os = "linux"))]
    mod linux {
        use super::super::{decode_jpeg, packed_to_rgb, yuyv_to_rgb, Captured, SourceError};
        use linuxvideo::format::{PixFormat, PixelFormat};
        use linuxvideo::stream::ReadStream;
        use linuxvideo::{BufType, Device, Fract};
        use std::path::Path;
        use std::time::Instant;

        pub(super) struct Inner {
            stream: ReadStream,
            format: PixelFormat,
            size: [u32; 2],
            stride: usize,
            opened: Instant,
            frames: u64,
        }

        const PREFERRED: [PixelFormat; 4] = [PixelFormat::MJPG, PixelFormat::YUYV, PixelFormat::RGB3, PixelFormat::BGR3];

        impl Inner {
            pub(super) fn open(device: &Path, size_px: [u32; 2], fps: f64) -> Result<Inner, SourceError> {
                let name = device.display().to_string();
                let fail = |why: String| SourceError::Open { source_name: name.clone(), why };
                if !device.exists() {
                    return Err(fail("no such device (is the camera plugged in? `ls /dev/video*` lists the cameras)".into()));
                }
                let dev = Device::open(device).map_err(|e| fail(format!("cannot open: {e}")))?;
                let offered: Vec<PixelFormat> = dev
                    .formats(BufType::VIDEO_CAPTURE)
                    .map(|f| f.map(|f| f.pixel_format()))
                    .collect::<std::io::Result<_>>()
                    .map_err(|e| fail(format!("not a video capture device: {e}")))?;
                let Some(format) = PREFERRED.into_iter().find(|f| offered.contains(f)) else {
                    return Err(fail(format!("offers {offered:?}, none of MJPG, YUYV, RGB3 or BGR3")));
                };
                let capture = dev
                    .video_capture(PixFormat::new(size_px[0], size_px[1], format))
                    .map_err(|e| fail(format!("cannot set {format:?} at {}x{}: {e}", size_px[0], size_px[1])))?;
                let got = capture.format();
                if [got.width(), got.height()] != size_px {
                    return Err(fail(format!(
                        "gives {}x{} px in {format:?}, the calibration is for {}x{}: calibrate at a size the camera gives",
                        got.width(),
                        got.height(),
                        size_px[0],
                        size_px[1]
                    )));
                }
                let stride = got.bytes_per_line() as usize;
                // The driver takes the nearest interval it has; a camera without the call keeps its own.
                let _ = capture.set_frame_interval(Fract::new(1000, (fps * 1000.0).round().max(1.0) as u32));
                let stream = capture.into_stream().map_err(|e| fail(format!("cannot start streaming: {e}")))?;
                Ok(Inner { stream, format, size: size_px, stride, opened: Instant::now(), frames: 0 })
            }

            pub(super) fn next(&mut self, device: &Path) -> Result<Captured, SourceError> {
                let source_name = device.display().to_string();
                let (format, [w, h], stride) = (self.format, self.size, self.stride);
                let name = format!("{} frame {}", source_name, self.frames + 1);
                let (decoded, at) = self
                    .stream
                    .dequeue(|buf| {
                        let at = Instant::now();
                        let frame = match format {
                            PixelFormat::MJPG => decode_jpeg(&buf, &name).map_err(|e| std::io::Error::other(e.to_string()))?,
                            PixelFormat::YUYV => yuyv_to_rgb(&buf, w, h, stride).ok_or_else(|| std::io::Error::other("a short YUYV buffer"))?,
                            f => packed_to_rgb(&buf, w, h, stride, f == PixelFormat::BGR3).ok_or_else(|| std::io::Error::other("a short RGB buffer"))?,
                        };
                        Ok((frame, at))
                    })
                    .map_err(|e| SourceError::Read { source_name, why: format!("the camera stopped: {e}") })?;
                self.frames += 1;
                Ok(Captured { frame: decoded, t_s: at.duration_since(self.opened).as_secs_f64(), at, name })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yuyv_greys_and_colours() {
        // Y 16 is black, 235 white; U = V = 128 no colour; V high is red.
        let f = yuyv_to_rgb(&[16, 128, 235, 128, 81, 90, 81, 240], 4, 1, 8).unwrap();
        assert_eq!(&f.rgb[..6], &[0, 0, 0, 255, 255, 255]);
        let red = f.at(2, 0);
        assert!(red[0] > 230 && red[1] < 20 && red[2] < 20, "{red:?}");
        assert!(yuyv_to_rgb(&[0; 6], 4, 1, 8).is_none());
        assert_eq!(packed_to_rgb(&[1, 2, 3, 9, 4, 5, 6, 9], 1, 2, 4, true).unwrap().rgb, vec![3, 2, 1, 6, 5, 4]);
    }

    #[test]
    fn sources_by_name() {
        assert_eq!("camera:/dev/video0".parse(), Ok(SourceSpec::Camera("/dev/video0".into())));
        assert_eq!("frames:rec".parse::<SourceSpec>().unwrap().to_string(), "frames:rec");
        for bad in ["/dev/video0", "camera:", "usb:/dev/video0"] {
            assert!(bad.parse::<SourceSpec>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_missing_camera_is_named() {
        let e = camera::Camera::open(Path::new("/dev/no-such-video9"), [1280, 720], 30.0).err().unwrap().to_string();
        assert!(e.starts_with("/dev/no-such-video9: "), "{e}");
    }

    #[test]
    fn mjpeg_markers() {
        // Two minimal marker streams, a segment, a scan with stuffed and restart bytes.
        let one = [0xFF, 0xD8, 0xFF, 0xDA, 0x00, 0x02, 0x12, 0xFF, 0x00, 0x34, 0xFF, 0xD0, 0x56, 0xFF, 0xD9];
        let mut two = one.to_vec();
        two.extend_from_slice(&[0x00, 0x00]);
        two.extend_from_slice(&one);
        assert_eq!(split_mjpeg(&two).unwrap(), vec![0..15, 17..32]);
        assert!(split_mjpeg(&one[..12]).is_err());
        assert!(split_mjpeg(&[1, 2, 3]).is_err());
    }
}

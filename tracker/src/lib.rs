//! `catheter-tracker`: the rig's eye, from camera frames to the catheter's tip in mm.
//!
//! - [`frame`]: a frame (8-bit RGB) and reading it from PNG or JPEG (feature `files`, on by
//!   default).
//! - [`camera`]: the camera model (pinhole, Brown-Conrady distortion, the plane's pose), pixel
//!   to mm and back.
//! - [`detect`]: the coloured tip found in a frame: a colour score along the tip's hue,
//!   connected components, the best candidate by size, shape and contrast, a sub-pixel
//!   centroid, a confidence; no position when there is no tip, two like candidates, or a
//!   saturated or black frame.
//! - [`source`]: where frames come from: a recorded sequence (PNG/JPEG frames, an MJPEG file),
//!   a V4L2 camera (feature `camera`, Linux), each frame stamped with its capture time.
//! - [`live`]: the live loop (`tracker run`, the bridge): a source through the tracker, with
//!   its frame rate, latency and confidence, a failed source reopened.
//! - [`overlay`]: the view a person sees: the frame with the workspace's axes and the
//!   detection drawn over it.
//! - [`track`]: the detector over a sequence, in a region of interest around the last
//!   position, the whole frame when lost; positions in mm through the [`calibration`].
//! - [`render`], [`virtual_camera`]: frames of the twin's catheter rendered through a camera
//!   model (anti-aliasing, exposure blur, noise, uneven light), with their truth: what the
//!   virtual rig's camera sees and what `tracker bench` measures the tracker on.
//!
//! - [`board`], [`corners`], `zhang` (feature `calibrate`, on by default): the checkerboard,
//!   its corners found in an image, and the camera fitted to them.
//!
//! Nothing here knows the twin's constants: the tracker reads the camera and the tip's size
//! from the calibration file; only the rendering draws the twin.
#![warn(missing_docs)]

#[cfg(feature = "calibrate")]
pub mod bench;
pub mod board;
pub mod calibration;
pub mod camera;
pub mod corners;
pub mod detect;
pub mod frame;
pub mod live;
pub mod overlay;
pub mod render;
pub mod source;
pub mod track;
pub mod virtual_camera;
#[cfg(feature = "calibrate")]
pub mod zhang;

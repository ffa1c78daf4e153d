//! A camera frame: 8-bit RGB, row major, as a camera or a recorded sequence gives it.

#[cfg(feature = "files")]
use std::path::Path;

/// One frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// `width * height` pixels of R, G, B.
    pub rgb: Vec<u8>,
}

/// A frame that could not be read or written, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// Not a readable PNG or JPEG.
    #[error("{file}: cannot read the image: {why}")]
    Read {
        /// The file.
        file: String,
        /// The decoder's reason.
        why: String,
    },
    /// Could not be written.
    #[error("{file}: cannot write the image: {why}")]
    Write {
        /// The file.
        file: String,
        /// The encoder's reason.
        why: String,
    },
    /// Of another size than the calibration's.
    #[error("{file}: the frame is {got_w}x{got_h} px, the calibration is for {want_w}x{want_h} px")]
    Size {
        /// The file.
        file: String,
        /// The frame's width, px.
        got_w: u32,
        /// The frame's height, px.
        got_h: u32,
        /// The calibration's width, px.
        want_w: u32,
        /// The calibration's height, px.
        want_h: u32,
    },
}

impl Frame {
    /// A frame of one colour.
    pub fn filled(width: u32, height: u32, rgb: [u8; 3]) -> Frame {
        Frame { width, height, rgb: rgb.repeat((width * height) as usize) }
    }

    /// The pixel at (u, v).
    pub fn at(&self, u: u32, v: u32) -> [u8; 3] {
        let i = 3 * (v * self.width + u) as usize;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Read a PNG or JPEG file.
    #[cfg(feature = "files")]
    pub fn read(path: &Path) -> Result<Frame, FrameError> {
        let file = path.display().to_string();
        let img = image::ImageReader::open(path)
            .and_then(|r| r.with_guessed_format())
            .map_err(|e| FrameError::Read { file: file.clone(), why: e.to_string() })?
            .decode()
            .map_err(|e| FrameError::Read { file, why: e.to_string() })?
            .into_rgb8();
        Ok(Frame { width: img.width(), height: img.height(), rgb: img.into_raw() })
    }

    /// Encode as JPEG at `quality` (1-100): a recording's frame, the page's camera view.
    #[cfg(feature = "files")]
    pub fn to_jpeg(&self, quality: u8) -> Vec<u8> {
        let mut out = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality.clamp(1, 100))
            .encode(&self.rgb, self.width, self.height, image::ExtendedColorType::Rgb8)
            .expect("an RGB frame encodes to memory");
        out
    }

    /// Write a PNG file.
    #[cfg(feature = "files")]
    pub fn write_png(&self, path: &Path) -> Result<(), FrameError> {
        let file = path.display().to_string();
        image::save_buffer_with_format(path, &self.rgb, self.width, self.height, image::ExtendedColorType::Rgb8, image::ImageFormat::Png)
            .map_err(|e| FrameError::Write { file, why: e.to_string() })
    }
}

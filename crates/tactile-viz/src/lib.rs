//! Pictures of what the MS-CNN sees (issue 8).
//!
//! - [`hand`]: the hand picture: four finger columns as on the Allegro hand, patch borders,
//!   rounded fingertips, one square per taxel, coloured by whatever is shown (forces,
//!   saliency).
//! - [`colour`]: the colour maps: blue-to-red for Grad-CAM++, grey-with-colour for guided
//!   Grad-CAM++ (the paper's Fig. 8), a dark-to-bright heat map for forces.
//! - [`saliency`]: Grad-CAM++ and guided Grad-CAM++ (Chattopadhay et al. 2018, equation (6) of
//!   Funabashi et al.) for the last convolution layer of any of the nine architectures,
//!   projected back onto the hand map through the layers' receptive fields.
//! - [`plots`]: confusion matrix, per-object error rates across architectures (Fig. 7), ROC
//!   curves per property label (Fig. 11), training curves, the architecture comparison
//!   (Fig. 6).
//! - [`report`]: the self-contained HTML model report.
//!
//! Everything draws into an [`Image`] (RGB8, row-major), which encodes to PNG or is
//! published as-is (`sensor_msgs/Image`, `rgb8`).

pub mod colour;
pub mod figures;
pub mod hand;
pub mod plots;
pub mod report;
pub mod saliency;
pub mod terminal;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

pub use hand::HandPicture;
pub use saliency::{grad_cam_pp, Saliency};

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error(transparent)]
    Output(#[from] tactile_core::output::OutputError),
    #[error("drawing: {reason}")]
    Draw { reason: String },
    #[error("PNG encoding: {0}")]
    Png(#[from] png::EncodingError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    Model(#[from] tactile_model::ModelError),
    #[error("{0}")]
    Candle(#[from] candle_core::Error),
    #[error("{what}: {reason}")]
    Input { what: String, reason: String },
}

pub type Result<T> = std::result::Result<T, VizError>;

/// A plotters drawing error as a [`VizError`].
pub(crate) fn draw_err<E: std::fmt::Display>(e: E) -> VizError {
    VizError::Draw {
        reason: e.to_string(),
    }
}

/// An RGB8 picture, row-major, 3 bytes a pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

impl Image {
    /// A picture filled with one colour.
    pub fn filled(width: u32, height: u32, rgb: [u8; 3]) -> Image {
        let mut data = Vec::with_capacity(width as usize * height as usize * 3);
        for _ in 0..width as usize * height as usize {
            data.extend_from_slice(&rgb);
        }
        Image {
            width,
            height,
            data,
        }
    }

    /// The pixel at `(x, y)`; `None` outside the picture.
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        Some([self.data[i], self.data[i + 1], self.data[i + 2]])
    }

    /// The PNG file's bytes.
    pub fn to_png(&self) -> Result<Vec<u8>> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width, self.height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            enc.set_compression(png::Compression::High);
            let mut w = enc.write_header()?;
            w.write_image_data(&self.data)?;
        }
        Ok(out)
    }

    /// Writes the picture as a PNG file ([`tactile_core::output`]: complete or not at all).
    pub fn save_png(&self, path: &Path) -> Result<()> {
        let bytes = self.to_png()?;
        tactile_core::output::Output::check(path, &[])?.write(&bytes)?;
        Ok(())
    }

    /// Pictures side by side, top-aligned, on `background`, `gap` pixels apart.
    pub fn row(images: &[Image], gap: u32, background: [u8; 3]) -> Image {
        let width = images.iter().map(|i| i.width).sum::<u32>()
            + gap * images.len().saturating_sub(1) as u32;
        let height = images.iter().map(|i| i.height).max().unwrap_or(0);
        let mut out = Image::filled(width, height, background);
        let mut x0 = 0usize;
        for im in images {
            for y in 0..im.height as usize {
                let src = &im.data[y * im.width as usize * 3..(y + 1) * im.width as usize * 3];
                let d = (y * width as usize + x0) * 3;
                out.data[d..d + src.len()].copy_from_slice(src);
            }
            x0 += (im.width + gap) as usize;
        }
        out
    }
}

/// The font every picture's text uses (DejaVu Sans, bundled: the pictures must look the same
/// on every machine, with or without system fonts).
pub const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");

/// Registers the bundled font with plotters once.
pub(crate) fn ensure_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, plotters::style::FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(VizError::Draw {
            reason: "the bundled font does not parse".into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trips_size_and_pixels() {
        let mut im = Image::filled(7, 5, [10, 20, 30]);
        im.data[(2 * 7 + 3) * 3] = 255;
        let bytes = im.to_png().unwrap();
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (7, 5));
        assert_eq!(&buf[..info.buffer_size()], &im.data[..]);
    }

    #[test]
    fn images_side_by_side() {
        let a = Image::filled(2, 3, [255, 0, 0]);
        let b = Image::filled(4, 1, [0, 0, 255]);
        let r = Image::row(&[a, b], 1, [0, 0, 0]);
        assert_eq!((r.width, r.height), (7, 3));
        assert_eq!(r.pixel(0, 2), Some([255, 0, 0]));
        assert_eq!(r.pixel(2, 0), Some([0, 0, 0]));
        assert_eq!(r.pixel(3, 0), Some([0, 0, 255]));
        assert_eq!(r.pixel(3, 1), Some([0, 0, 0]));
    }
}

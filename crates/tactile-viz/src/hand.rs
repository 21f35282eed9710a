//! The hand picture: what the 18 x 16 hand map looks like on the hand.
//!
//! The four finger columns of the hand map (index, middle, little, thumb, left to right, as
//! `tactile layout` describes them) are drawn as fingers with a gap between them and a
//! rounded tip; every patch has a border that follows its active cells (so a fingertip shows
//! its dome of 16 taxels in a 6 x 4 map), and each taxel is a square coloured by the caller.
//! Padding cells are not drawn: they hold no sensor.

use plotters::prelude::*;
use tactile_layout::Layout;

use crate::colour::Rgb;
use crate::{draw_err, ensure_font, Image, Result, FONT};

/// Around the hand.
pub const BACKGROUND: Rgb = [255, 255, 255];
/// The finger background (where no taxel is drawn).
pub const FINGER: Rgb = [226, 228, 234];
const BORDER: Rgb = [70, 74, 88];
const TEXT: Rgb = [30, 30, 36];

/// A colour scale shown beside the hand: its map and what its ends mean.
pub struct ColourBar<'a> {
    pub map: &'a dyn Fn(f32) -> Rgb,
    pub low: String,
    pub high: String,
}

/// Geometry of the hand picture for one layout.
#[derive(Debug, Clone)]
pub struct HandPicture<'a> {
    layout: &'a Layout,
    /// Side of one cell, pixels.
    cell: u32,
    /// Space between two fingers, pixels.
    finger_gap: u32,
    margin: u32,
    title_h: u32,
    label_h: u32,
    bar_w: u32,
}

fn rgb(c: Rgb) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

impl<'a> HandPicture<'a> {
    /// The default size: 22-pixel cells (a 370 x 470 picture for the default layout).
    pub fn new(layout: &'a Layout) -> HandPicture<'a> {
        HandPicture::with_cell(layout, 22)
    }

    /// Cells of `cell` pixels (at least 4); the rest scales with it.
    pub fn with_cell(layout: &'a Layout, cell: u32) -> HandPicture<'a> {
        let cell = cell.max(4);
        HandPicture {
            layout,
            cell,
            finger_gap: cell * 2 / 3,
            margin: cell / 2 + 4,
            title_h: cell + 10,
            label_h: cell,
            bar_w: cell * 3,
        }
    }

    fn fingers(&self) -> usize {
        self.layout.fingers().len().max(1)
    }

    /// Width and height of the picture, with or without a colour bar.
    pub fn size(&self, with_bar: bool) -> (u32, u32) {
        let map_w =
            self.layout.cols() as u32 * self.cell + self.finger_gap * (self.fingers() as u32 - 1);
        let w = 2 * self.margin + map_w + if with_bar { self.bar_w } else { 0 };
        let h = self.title_h + self.layout.rows() as u32 * self.cell + self.label_h + self.margin;
        (w, h)
    }

    /// Left-to-right position of the finger that holds hand-map column `col`.
    fn finger_slot(&self, col: u16) -> u32 {
        let Some(f) = self.layout.finger_at_col(col) else {
            return 0;
        };
        let x = self.layout.fingers()[f].col;
        self.layout.fingers().iter().filter(|g| g.col < x).count() as u32
    }

    /// The pixel rectangle `(x0, y0, x1, y1)` (x1, y1 exclusive) of hand-map cell `(row, col)`.
    pub fn cell_rect(&self, row: u16, col: u16) -> (u32, u32, u32, u32) {
        let x0 = self.margin + col as u32 * self.cell + self.finger_slot(col) * self.finger_gap;
        let y0 = self.title_h + row as u32 * self.cell;
        (x0, y0, x0 + self.cell, y0 + self.cell)
    }

    /// The centre pixel of hand-map cell `(row, col)`.
    pub fn cell_centre(&self, row: u16, col: u16) -> (u32, u32) {
        let (x0, y0, x1, y1) = self.cell_rect(row, col);
        ((x0 + x1) / 2, (y0 + y1) / 2)
    }

    /// Draws the hand with taxel `cell` (hand-map plane offset, `row * cols + col`) coloured
    /// `colour_of(cell)`, a title above, finger names below and optionally a colour bar.
    pub fn render(
        &self,
        title: &str,
        colour_of: &dyn Fn(usize) -> Rgb,
        bar: Option<&ColourBar>,
    ) -> Result<Image> {
        ensure_font()?;
        let (w, h) = self.size(bar.is_some());
        let mut data = vec![0u8; w as usize * h as usize * 3];
        {
            let root = BitMapBackend::with_buffer(&mut data, (w, h)).into_drawing_area();
            root.fill(&rgb(BACKGROUND)).map_err(draw_err)?;
            self.draw(&root, title, colour_of, bar)?;
            root.present().map_err(draw_err)?;
        }
        Ok(Image {
            width: w,
            height: h,
            data,
        })
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
        title: &str,
        colour_of: &dyn Fn(usize) -> Rgb,
        bar: Option<&ColourBar>,
    ) -> Result<()> {
        let font_px = self.font_px();
        root.draw(&Text::new(
            title.to_string(),
            (
                self.margin as i32,
                (self.title_h as i32 - font_px as i32) / 2,
            ),
            (FONT, font_px).into_font().color(&rgb(TEXT)),
        ))
        .map_err(draw_err)?;
        for (fi, f) in self.layout.fingers().iter().enumerate() {
            self.draw_finger(root, fi, f)?;
        }
        self.draw_taxels(root, colour_of)?;
        for p in self.layout.patches() {
            self.draw_patch_border(root, p)?;
        }
        if let Some(bar) = bar {
            self.draw_bar(root, bar)?;
        }
        Ok(())
    }

    /// The title's font size, pixels; labels are drawn smaller.
    fn font_px(&self) -> f64 {
        (self.cell as f64 * 0.62).max(8.0)
    }

    /// Finger `fi`: a rounded column from its first patch row to the last, its name below.
    fn draw_finger<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
        fi: usize,
        f: &tactile_layout::Finger,
    ) -> Result<()> {
        let c = self.cell as i32;
        let rows: Vec<(u16, u16)> = self
            .layout
            .patches()
            .iter()
            .filter(|p| p.finger == fi)
            .map(|p| (p.row, p.row + p.rows))
            .collect();
        let (Some(top), Some(bottom)) = (
            rows.iter().map(|r| r.0).min(),
            rows.iter().map(|r| r.1).max(),
        ) else {
            return Ok(());
        };
        let (x0, y0, _, _) = self.cell_rect(top, f.col);
        let (_, _, x1, y1) = self.cell_rect(bottom - 1, f.col + f.width - 1);
        let pad = (c / 5) as f64;
        let (x0, x1) = (x0 as f64 - pad, x1 as f64 + pad);
        let radius = (x1 - x0) / 2.0;
        let (cx, cy) = ((x0 + x1) / 2.0, y0 as f64 - pad + radius);
        let mut outline = vec![(x0 as i32, y1 as i32 + pad as i32)];
        for k in 0..=24 {
            let a = std::f64::consts::PI * (1.0 - k as f64 / 24.0);
            outline.push((
                (cx + radius * a.cos()) as i32,
                (cy - radius * a.sin()) as i32,
            ));
        }
        outline.push((x1 as i32, y1 as i32 + pad as i32));
        root.draw(&Polygon::new(outline, rgb(FINGER).filled()))
            .map_err(draw_err)?;
        let label_font = (FONT, self.font_px() * 0.9).into_font().color(&rgb(TEXT));
        let (tw, _) = root
            .estimate_text_size(&f.name, &label_font)
            .map_err(draw_err)?;
        root.draw(&Text::new(
            f.name.clone(),
            (cx as i32 - tw as i32 / 2, y1 as i32 + pad as i32 + 2),
            label_font,
        ))
        .map_err(draw_err)?;
        Ok(())
    }

    /// Every taxel a square coloured `colour_of(cell)`.
    fn draw_taxels<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
        colour_of: &dyn Fn(usize) -> Rgb,
    ) -> Result<()> {
        let cols = self.layout.cols();
        let inset = (self.cell as i32 / 12).max(1);
        for p in self.layout.patches() {
            for &cell in &p.taxel_cells {
                let (row, col) = (cell as usize / cols, cell as usize % cols);
                let (x0, y0, x1, y1) = self.cell_rect(row as u16, col as u16);
                root.draw(&Rectangle::new(
                    [
                        (x0 as i32 + inset, y0 as i32 + inset),
                        (x1 as i32 - inset, y1 as i32 - inset),
                    ],
                    rgb(colour_of(cell as usize)).filled(),
                ))
                .map_err(draw_err)?;
            }
        }
        Ok(())
    }

    /// The border of patch `p` along its active cells: per row the span of active columns,
    /// down the left side and back up the right.
    fn draw_patch_border<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
        p: &tactile_layout::Patch,
    ) -> Result<()> {
        let cols = self.layout.cols();
        let c = self.cell as i32;
        let mut spans: Vec<(u16, u16, u16)> = Vec::new();
        for r in 0..p.rows {
            let row = p.row + r;
            let active: Vec<u16> = p
                .taxel_cells
                .iter()
                .map(|&cell| (cell as usize / cols, cell as usize % cols))
                .filter(|&(rr, _)| rr == row as usize)
                .map(|(_, cc)| cc as u16)
                .collect();
            if let (Some(&a), Some(&b)) = (active.iter().min(), active.iter().max()) {
                spans.push((row, a, b));
            }
        }
        let mut pts: Vec<(i32, i32)> = Vec::new();
        for &(row, a, _) in &spans {
            let (x0, y0, _, y1) = self.cell_rect(row, a);
            pts.push((x0 as i32, y0 as i32));
            pts.push((x0 as i32, y1 as i32));
        }
        for &(row, _, b) in spans.iter().rev() {
            let (_, y0, x1, y1) = self.cell_rect(row, b);
            pts.push((x1 as i32, y1 as i32));
            pts.push((x1 as i32, y0 as i32));
        }
        if let Some(&first) = pts.first() {
            pts.push(first);
            let style = ShapeStyle::from(&rgb(BORDER)).stroke_width((c as u32 / 11).max(1));
            root.draw(&PathElement::new(pts, style)).map_err(draw_err)?;
        }
        Ok(())
    }

    /// The colour bar at the right, its ends labelled.
    fn draw_bar<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
        bar: &ColourBar,
    ) -> Result<()> {
        let c = self.cell as i32;
        let (w, _) = self.size(true);
        let x0 = w as i32 - self.bar_w as i32 + c / 2;
        let x1 = x0 + c / 2 + 2;
        let y_top = self.title_h as i32 + c;
        let y_bot = self.title_h as i32 + self.layout.rows() as i32 * c - c;
        let steps = (y_bot - y_top).max(1);
        for k in 0..steps {
            let t = 1.0 - k as f32 / (steps - 1).max(1) as f32;
            root.draw(&Rectangle::new(
                [(x0, y_top + k), (x1, y_top + k + 1)],
                rgb((bar.map)(t)).filled(),
            ))
            .map_err(draw_err)?;
        }
        root.draw(&Rectangle::new(
            [(x0, y_top), (x1, y_bot)],
            ShapeStyle::from(&rgb(BORDER)),
        ))
        .map_err(draw_err)?;
        let f = (FONT, self.font_px() * 0.8).into_font().color(&rgb(TEXT));
        root.draw(&Text::new(
            bar.high.clone(),
            (x0 - 4, y_top - c * 3 / 4),
            f.clone(),
        ))
        .map_err(draw_err)?;
        root.draw(&Text::new(bar.low.clone(), (x0 - 4, y_bot + 4), f))
            .map_err(draw_err)?;
        Ok(())
    }
}

/// Forces of a frame as colours: the magnitude of each taxel's (x, y, z) minus `baseline`
/// (a frame of the untouched hand, or a mean frame; the raw uSkin values sit on large
/// per-taxel offsets), spread over the frame's own range of taxel magnitudes (lowest dark,
/// highest bright). Returns the colour per hand-map plane cell and the range `(low, high)`.
pub fn force_colours(
    layout: &Layout,
    frame: &[f32],
    baseline: Option<&[f32]>,
) -> (Vec<Rgb>, (f32, f32)) {
    let plane = layout.plane_len();
    let channels = layout.channels().len();
    let mut magnitude = vec![0f32; plane];
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for p in layout.patches() {
        for &cell in &p.taxel_cells {
            let cell = cell as usize;
            let m = (0..channels)
                .map(|ch| {
                    let i = ch * plane + cell;
                    let base = baseline.and_then(|b| b.get(i)).copied().unwrap_or(0.0);
                    frame.get(i).copied().unwrap_or(0.0) - base
                })
                .map(|v| if v.is_finite() { v * v } else { 0.0 })
                .sum::<f32>()
                .sqrt();
            magnitude[cell] = m;
            lo = lo.min(m);
            hi = hi.max(m);
        }
    }
    if !lo.is_finite() {
        (lo, hi) = (0.0, 0.0);
    }
    let span = (hi - lo).max(f32::EPSILON);
    let colours = magnitude
        .iter()
        .map(|&m| crate::colour::heat((m - lo) / span))
        .collect();
    (colours, (lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taxels_get_their_colour_and_padding_stays_blank() {
        let layout = Layout::default_layout().unwrap();
        let pic = HandPicture::new(&layout);
        let red = [220, 0, 0];
        let im = pic.render("test", &|_| red, None).unwrap();
        assert_eq!((im.width, im.height), pic.size(false));
        for p in layout.patches() {
            for &cell in &p.taxel_cells {
                let (row, col) = (cell / 16, cell % 16);
                let (x, y) = pic.cell_centre(row, col);
                assert_eq!(im.pixel(x, y), Some(red), "taxel cell ({row},{col})");
            }
        }
        // Thumb padding (rows 0-3, cols 12-15) and a fingertip corner are not taxels.
        for (row, col) in [(0u16, 12u16), (2, 14), (0, 0), (1, 0)] {
            let (x, y) = pic.cell_centre(row, col);
            assert_ne!(im.pixel(x, y), Some(red), "padding ({row},{col})");
        }
    }

    #[test]
    fn colour_bar_widens_the_picture() {
        let layout = Layout::default_layout().unwrap();
        let pic = HandPicture::new(&layout);
        let bar = ColourBar {
            map: &crate::colour::blue_to_red,
            low: "low".into(),
            high: "high".into(),
        };
        let im = pic.render("bar", &|_| [0, 0, 0], Some(&bar)).unwrap();
        assert_eq!((im.width, im.height), pic.size(true));
        assert!(pic.size(true).0 > pic.size(false).0);
    }

    #[test]
    fn forces_spread_over_the_frame_range() {
        let layout = Layout::default_layout().unwrap();
        let mut frame = vec![0.1f32; layout.len()];
        let hot = layout.patches()[0].taxel_cells[0] as usize;
        frame[2 * layout.plane_len() + hot] = 5.0;
        let (colours, (lo, hi)) = force_colours(&layout, &frame, None);
        assert!(hi > lo);
        assert_eq!(colours[hot], crate::colour::heat(1.0));
        let cold = layout.patches()[3].taxel_cells[0] as usize;
        assert_eq!(colours[cold], crate::colour::heat(0.0));
        // Against a baseline equal to the frame, everything is the lowest colour.
        let (flat, (lo, hi)) = force_colours(&layout, &frame, Some(&frame));
        assert_eq!((lo, hi), (0.0, 0.0));
        assert!(flat.iter().all(|&c| c == crate::colour::heat(0.0)));
    }
}

//! Plots of evaluations and training (PNG through [`Image`]).
//!
//! - [`confusion_matrix`]: true class down, predicted class across, colour = share of the
//!   true class's samples, counts in the cells.
//! - [`error_rates`]: per-object error rates, one row per architecture (the paper's Fig. 7).
//! - [`roc_curves`]: the ROC curve of each property label with its AUC (Fig. 11).
//! - [`reliability_diagram`]: per property, how often its published answers are right
//!   against how sure they say they are, with its confidence error.
//! - [`training_curves`]: loss and accuracy per epoch, training and held-out, from a
//!   `.train.jsonl` log.
//! - [`arch_comparison`]: mean accuracy with one standard deviation per architecture or
//!   model (Fig. 6, Fig. 9(b)).
//!
//! Classes are numbered on the axes (as the paper numbers its objects) with a key beside the
//! plot, so long object names never overlap.

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use serde::Deserialize;

use crate::colour::{blue_to_red, Rgb};
use crate::{draw_err, ensure_font, Image, Result, VizError, FONT};

/// Ten distinguishable line colours.
pub const PALETTE: [Rgb; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

fn rgb(c: Rgb) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

fn colour(i: usize) -> RGBColor {
    rgb(PALETTE[i % PALETTE.len()])
}

/// Draws with `f` on a white `width x height` canvas.
fn canvas(
    width: u32,
    height: u32,
    f: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<()>,
) -> Result<Image> {
    ensure_font()?;
    let mut data = vec![0u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut data, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        f(&root)?;
        root.present().map_err(draw_err)?;
    }
    Ok(Image {
        width,
        height,
        data,
    })
}

/// Black or white, whichever reads on `bg`.
fn ink_on(bg: Rgb) -> RGBColor {
    let l = 0.299 * bg[0] as f32 + 0.587 * bg[1] as f32 + 0.114 * bg[2] as f32;
    if l > 140.0 {
        BLACK
    } else {
        WHITE
    }
}

/// A key "i  label" per line, in `area`.
fn class_key(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    labels: &[String],
    top: i32,
) -> Result<()> {
    let (_, h) = area.dim_in_pixel();
    let line = ((h as i32 - top - 10) / labels.len().max(1) as i32).clamp(9, 18);
    let font = (FONT, (line as f64 * 0.8).max(9.0)).into_font();
    for (i, l) in labels.iter().enumerate() {
        area.draw(&Text::new(
            format!("{i:>2}  {l}"),
            (4, top + i as i32 * line),
            font.clone(),
        ))
        .map_err(draw_err)?;
    }
    Ok(())
}

/// A grid of values `cells[row][col]` (`None` blank) coloured by `colour_of`, with `text`
/// inside each cell, row names on the left, column numbers below and a key of column labels
/// on the right.
#[allow(clippy::too_many_arguments)]
fn grid(
    title: &str,
    row_names: &[String],
    col_labels: &[String],
    cells: &[Vec<Option<f64>>],
    colour_of: &dyn Fn(f64) -> Rgb,
    text: &dyn Fn(usize, usize, f64) -> String,
    x_desc: &str,
    y_desc: &str,
) -> Result<Image> {
    let (rows, cols) = (row_names.len(), col_labels.len());
    let cell = (560 / cols.max(rows).max(1)).clamp(22, 44) as u32;
    let left = 46 + 8 * row_names.iter().map(|n| n.len()).max().unwrap_or(1) as u32;
    let top = 44u32;
    let bottom = 48u32;
    let key_w = 40 + 8 * col_labels.iter().map(|l| l.len()).max().unwrap_or(1) as u32;
    let width = left + cell * cols as u32 + 20 + key_w;
    let height = (top + cell * rows as u32 + bottom).max(top + 18 * cols as u32 + 20);
    canvas(width, height, |root| {
        root.draw(&Text::new(
            title.to_string(),
            (10, 10),
            (FONT, 18).into_font(),
        ))
        .map_err(draw_err)?;
        let small = (FONT, (cell as f64 * 0.42).clamp(9.0, 14.0)).into_font();
        for (r, name) in row_names.iter().enumerate() {
            let y = (top + r as u32 * cell + cell / 2) as i32 - 6;
            root.draw(&Text::new(name.clone(), (28, y), (FONT, 13).into_font()))
                .map_err(draw_err)?;
            for c in 0..cols {
                let x0 = (left + c as u32 * cell) as i32;
                let y0 = (top + r as u32 * cell) as i32;
                let rect = [(x0, y0), (x0 + cell as i32 - 1, y0 + cell as i32 - 1)];
                match cells.get(r).and_then(|row| row.get(c)).copied().flatten() {
                    Some(v) => {
                        let bg = colour_of(v);
                        root.draw(&Rectangle::new(rect, rgb(bg).filled()))
                            .map_err(draw_err)?;
                        let t = text(r, c, v);
                        let style = small.clone().color(&ink_on(bg));
                        let (tw, th) = root.estimate_text_size(&t, &style).map_err(draw_err)?;
                        root.draw(&Text::new(
                            t,
                            (
                                x0 + (cell as i32 - tw as i32) / 2,
                                y0 + (cell as i32 - th as i32) / 2,
                            ),
                            style,
                        ))
                        .map_err(draw_err)?;
                    }
                    None => {
                        root.draw(&Rectangle::new(rect, RGBColor(240, 240, 240).filled()))
                            .map_err(draw_err)?;
                    }
                }
            }
        }
        for c in 0..cols {
            let x = (left + c as u32 * cell + cell / 2) as i32 - 6;
            let y = (top + rows as u32 * cell + 4) as i32;
            root.draw(&Text::new(c.to_string(), (x, y), small.clone()))
                .map_err(draw_err)?;
        }
        let axis = (FONT, 14).into_font();
        root.draw(&Text::new(
            x_desc.to_string(),
            (left as i32, (top + rows as u32 * cell + 24) as i32),
            axis.clone(),
        ))
        .map_err(draw_err)?;
        root.draw(&Text::new(
            y_desc.to_string(),
            (6, (top + rows as u32 * cell / 2) as i32 + 40),
            axis.transform(FontTransform::Rotate270),
        ))
        .map_err(draw_err)?;
        let key = root.margin(0, 0, (left + cell * cols as u32 + 20) as i32, 0);
        class_key(&key, col_labels, top as i32)?;
        Ok(())
    })
}

/// The confusion matrix `confusion[true][predicted]`; colour = share of the true class.
pub fn confusion_matrix(title: &str, labels: &[String], confusion: &[Vec<u32>]) -> Result<Image> {
    let n = labels.len();
    if confusion.len() != n || confusion.iter().any(|r| r.len() != n) {
        return Err(VizError::Input {
            what: "confusion matrix".into(),
            reason: format!("expected {n} x {n} for {n} labels"),
        });
    }
    let rows: Vec<Vec<Option<f64>>> = confusion
        .iter()
        .map(|r| {
            let total: u32 = r.iter().sum();
            r.iter()
                .map(|&v| {
                    Some(if total > 0 {
                        v as f64 / total as f64
                    } else {
                        0.0
                    })
                })
                .collect()
        })
        .collect();
    let names: Vec<String> = (0..n).map(|i| i.to_string()).collect();
    let count_text = |r: usize, c: usize, _: f64| match confusion[r][c] {
        0 => String::new(),
        v => v.to_string(),
    };
    grid(
        title,
        &names,
        labels,
        &rows,
        &shade,
        &count_text,
        "predicted class",
        "true class",
    )
}

/// White (0) to dark blue (1).
fn shade(v: f64) -> Rgb {
    let t = v.clamp(0.0, 1.0) as f32;
    let mix = |a: f32, b: f32| (a + (b - a) * t).round() as u8;
    [mix(247.0, 8.0), mix(251.0, 48.0), mix(255.0, 107.0)]
}

/// Per-object error rates (percent, `None` = no samples), one row per architecture or model:
/// the paper's Fig. 7.
pub fn error_rates(
    title: &str,
    labels: &[String],
    rows: &[(String, Vec<Option<f64>>)],
) -> Result<Image> {
    if let Some((name, r)) = rows.iter().find(|(_, r)| r.len() != labels.len()) {
        return Err(VizError::Input {
            what: format!("error rates of {name}"),
            reason: format!("{} values for {} labels", r.len(), labels.len()),
        });
    }
    let names: Vec<String> = rows.iter().map(|(n, _)| n.clone()).collect();
    let cells: Vec<Vec<Option<f64>>> = rows.iter().map(|(_, r)| r.clone()).collect();
    grid(
        title,
        &names,
        labels,
        &cells,
        &|v| blue_to_red((v / 100.0) as f32),
        &|_, _, v| format!("{v:.0}"),
        "object (error rate, %)",
        "architecture",
    )
}

/// The ROC curve of one label.
#[derive(Debug, Clone, PartialEq)]
pub struct RocCurve {
    pub label: String,
    /// `(false positive rate, true positive rate)` from (0, 0) to (1, 1).
    pub points: Vec<(f64, f64)>,
    pub auc: Option<f64>,
}

/// The ROC curve of `scores` against `positive` (every distinct score a threshold, ties as
/// one step); `None` when one of the classes is absent.
pub fn roc_points(scores: &[f32], positive: &[bool]) -> Option<Vec<(f64, f64)>> {
    let n = scores.len().min(positive.len());
    let np = positive[..n].iter().filter(|&&p| p).count();
    let nn = n - np;
    if np == 0 || nn == 0 {
        return None;
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
    let mut pts = vec![(0.0, 0.0)];
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut i = 0;
    while i < n {
        let s = scores[order[i]];
        while i < n && scores[order[i]] == s {
            if positive[order[i]] {
                tp += 1;
            } else {
                fp += 1;
            }
            i += 1;
        }
        pts.push((fp as f64 / nn as f64, tp as f64 / np as f64));
    }
    Some(pts)
}

/// A chart of numbers against numbers ([`xy_chart`]).
type XyChart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The chart of [`roc_curves`] and [`reliability_diagram`]: both axes 0 to 1, with the
/// diagonal (chance for one, "says what it knows" for the other).
fn unit_square_chart<'a, 'b>(
    root: &'a DrawingArea<BitMapBackend<'b>, Shift>,
    title: &str,
    x_desc: &str,
    y_desc: &str,
) -> Result<XyChart<'a, 'b>> {
    let mut chart = xy_chart(root, title, (x_desc, 0.0..1.0), (y_desc, 0.0..1.0001))?;
    chart
        .draw_series(LineSeries::new(
            [(0.0, 0.0), (1.0, 1.0)],
            ShapeStyle::from(&RGBColor(170, 170, 170)).stroke_width(1),
        ))
        .map_err(draw_err)?;
    Ok(chart)
}

/// A chart over `x` and `y` (each its description and range), with its grid drawn.
fn xy_chart<'a, 'b>(
    root: &'a DrawingArea<BitMapBackend<'b>, Shift>,
    title: &str,
    x: (&str, std::ops::Range<f64>),
    y: (&str, std::ops::Range<f64>),
) -> Result<XyChart<'a, 'b>> {
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FONT, 18))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(54)
        .build_cartesian_2d(x.1, y.1)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc(x.0)
        .y_desc(y.0)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 14))
        .bold_line_style(RGBColor(222, 222, 222))
        .light_line_style(RGBColor(246, 246, 246))
        .draw()
        .map_err(draw_err)?;
    Ok(chart)
}

/// The legend's sample of series `i`: a short thick line in its colour.
fn legend_line(i: usize, x: i32, y: i32) -> PathElement<(i32, i32)> {
    PathElement::new(
        [(x, y), (x + 18, y)],
        ShapeStyle::from(&colour(i)).stroke_width(3),
    )
}

/// The series labels of an [`xy_chart`], at `position`.
fn draw_legend<'a, 'b: 'a>(
    chart: &mut XyChart<'a, 'b>,
    position: SeriesLabelPosition,
) -> Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .label_font((FONT, 13))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(200, 200, 200))
        .draw()
        .map_err(draw_err)?;
    Ok(())
}

/// ROC curves of the property labels (Fig. 11), with the chance diagonal.
pub fn roc_curves(title: &str, curves: &[RocCurve]) -> Result<Image> {
    canvas(760, 560, |root| {
        let mut chart =
            unit_square_chart(root, title, "false positive rate", "true positive rate")?;
        for (i, c) in curves.iter().enumerate() {
            let style = ShapeStyle::from(&colour(i)).stroke_width(2);
            let auc = c.auc.map_or_else(|| "-".to_string(), |a| format!("{a:.3}"));
            chart
                .draw_series(LineSeries::new(c.points.iter().copied(), style))
                .map_err(draw_err)?
                .label(format!("{}  AUC {auc}", c.label))
                .legend(move |(x, y)| legend_line(i, x, y));
        }
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        Ok(())
    })
}

/// One property's reliability: its answers binned by the confidence they were published with.
#[derive(Debug, Clone, PartialEq)]
pub struct Reliability {
    pub property: String,
    /// Per bin with answers: `(mean confidence, share right, answers)`, fractions of 1.
    pub bins: Vec<(f64, f64, usize)>,
    /// Expected calibration error, percent.
    pub error_percent: f64,
}

/// The reliability diagram of the properties' answers: share right against confidence, one
/// line per property, a dot per bin (larger for more answers), the diagonal where what an
/// answer says is how often it is right.
pub fn reliability_diagram(title: &str, properties: &[Reliability]) -> Result<Image> {
    canvas(760, 560, |root| {
        let mut chart = unit_square_chart(
            root,
            title,
            "published confidence",
            "share of answers right",
        )?;
        for (i, r) in properties.iter().enumerate() {
            let style = ShapeStyle::from(&colour(i)).stroke_width(2);
            let total = r.bins.iter().map(|b| b.2).sum::<usize>().max(1) as f64;
            chart
                .draw_series(LineSeries::new(r.bins.iter().map(|b| (b.0, b.1)), style))
                .map_err(draw_err)?
                .label(format!(
                    "{}  confidence error {:.1} %",
                    r.property, r.error_percent
                ))
                .legend(move |(x, y)| legend_line(i, x, y));
            chart
                .draw_series(r.bins.iter().map(|b| {
                    let size = (3.0 + 9.0 * (b.2 as f64 / total).sqrt()) as i32;
                    Circle::new((b.0, b.1), size, colour(i).filled())
                }))
                .map_err(draw_err)?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        Ok(())
    })
}

/// One line of [`answers_by_time`]: its legend and `(seconds, percent)` points.
#[derive(Debug, Clone, PartialEq)]
pub struct TimeSeries {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// Percent of answers right against seconds since the grasp's reference, one line per series
/// with a dot per point, the x axis from 0 to `x_max`.
pub fn answers_by_time(title: &str, series: &[TimeSeries], x_max: f64) -> Result<Image> {
    let low = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .filter(|v| v.is_finite())
        .fold(100f64, f64::min);
    let y_min = ((low - 5.0) / 10.0).floor().clamp(0.0, 9.0) * 10.0;
    let x_max = if x_max.is_finite() && x_max > 0.0 {
        x_max
    } else {
        1.0
    };
    canvas(860, 520, |root| {
        let mut chart = xy_chart(
            root,
            title,
            ("seconds after the grasp's reference", 0.0..x_max),
            ("answers right (%)", y_min..100.0001),
        )?;
        for (i, s) in series.iter().enumerate() {
            let style = ShapeStyle::from(&colour(i)).stroke_width(2);
            chart
                .draw_series(LineSeries::new(s.points.iter().copied(), style))
                .map_err(draw_err)?
                .label(s.label.clone())
                .legend(move |(x, y)| legend_line(i, x, y));
            chart
                .draw_series(
                    s.points
                        .iter()
                        .map(|&p| Circle::new(p, 3, colour(i).filled())),
                )
                .map_err(draw_err)?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        Ok(())
    })
}

/// One epoch of a training log (`MODEL.train.jsonl`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct EpochRecord {
    pub epoch: usize,
    pub train_loss: f64,
    pub train_accuracy: f64,
    pub heldout_loss: f64,
    pub heldout_accuracy: f64,
    #[serde(default)]
    pub best: bool,
}

/// Parses a training log; `what` names it in errors (one bad line is an error naming the
/// line).
pub fn parse_training_log(text: &str, what: &str) -> Result<Vec<EpochRecord>> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let r: EpochRecord = serde_json::from_str(line).map_err(|e| VizError::Input {
            what: format!("{what} line {}", i + 1),
            reason: e.to_string(),
        })?;
        out.push(r);
    }
    if out.is_empty() {
        return Err(VizError::Input {
            what: what.to_string(),
            reason: "no epochs".into(),
        });
    }
    Ok(out)
}

/// Loss and accuracy per epoch, training and held-out; the kept (best held-out) epoch marked.
pub fn training_curves(title: &str, epochs: &[EpochRecord]) -> Result<Image> {
    if epochs.is_empty() {
        return Err(VizError::Input {
            what: "training log".into(),
            reason: "no epochs".into(),
        });
    }
    canvas(980, 420, |root| {
        root.draw(&Text::new(
            title.to_string(),
            (12, 8),
            (FONT, 18).into_font(),
        ))
        .map_err(draw_err)?;
        let body = root.margin(30, 0, 0, 0);
        let (left, right) = body.split_horizontally(490);
        let max_loss = epochs
            .iter()
            .flat_map(|e| [finite(e.train_loss), finite(e.heldout_loss)])
            .fold(0f64, f64::max)
            .max(1e-6)
            * 1.05;
        let loss = CurvePanel {
            name: "loss",
            ymax: max_loss,
            series: [
                ("training", |e| e.train_loss),
                ("held-out", |e| e.heldout_loss),
            ],
        };
        let accuracy = CurvePanel {
            name: "accuracy (%)",
            ymax: 100.0,
            series: [
                ("training", |e| 100.0 * e.train_accuracy),
                ("held-out", |e| 100.0 * e.heldout_accuracy),
            ],
        };
        training_panel(&left, &loss, epochs)?;
        training_panel(&right, &accuracy, epochs)
    })
}

/// A value, or 0 when it is not finite.
fn finite(v: f64) -> f64 {
    if v.is_finite() {
        v
    } else {
        0.0
    }
}

/// A named series of [`training_curves`]: its legend and the value it reads off an epoch.
type Series = (&'static str, fn(&EpochRecord) -> f64);

/// One panel of [`training_curves`]: what its y axis shows, its top, and the training and
/// held-out series.
struct CurvePanel {
    name: &'static str,
    ymax: f64,
    series: [Series; 2],
}

/// Draws `panel`'s two series over the epochs on `area`, with the kept epoch's line.
fn training_panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    panel: &CurvePanel,
    epochs: &[EpochRecord],
) -> Result<()> {
    let (name, ymax) = (panel.name, panel.ymax);
    let last = epochs.iter().map(|e| e.epoch).max().unwrap_or(1).max(2) as f64;
    let best = epochs.iter().rev().find(|e| e.best).map(|e| e.epoch as f64);
    let mut chart = ChartBuilder::on(area)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(54)
        .build_cartesian_2d(1f64..last, 0f64..ymax)
        .map_err(draw_err)?;
    let int_label = |v: &f64| format!("{v:.0}");
    chart
        .configure_mesh()
        .x_desc("epoch")
        .y_desc(name)
        .x_label_formatter(&int_label)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 14))
        .bold_line_style(RGBColor(222, 222, 222))
        .light_line_style(RGBColor(246, 246, 246))
        .draw()
        .map_err(draw_err)?;
    if let Some(b) = best {
        chart
            .draw_series(LineSeries::new(
                [(b, 0.0), (b, ymax)],
                ShapeStyle::from(&RGBColor(90, 90, 90)).stroke_width(2),
            ))
            .map_err(draw_err)?
            .label(format!("kept epoch {b}"))
            .legend(|(x, y)| {
                PathElement::new(
                    [(x, y), (x + 18, y)],
                    ShapeStyle::from(&RGBColor(90, 90, 90)).stroke_width(2),
                )
            });
    }
    for (i, (label, pick)) in panel.series.iter().enumerate() {
        let pts: Vec<(f64, f64)> = epochs
            .iter()
            .map(|e| (e.epoch as f64, finite(pick(e))))
            .collect();
        chart
            .draw_series(LineSeries::new(
                pts,
                ShapeStyle::from(&colour(i)).stroke_width(2),
            ))
            .map_err(draw_err)?
            .label(*label)
            .legend(move |(x, y)| {
                PathElement::new(
                    [(x, y), (x + 18, y)],
                    ShapeStyle::from(&colour(i)).stroke_width(3),
                )
            });
    }
    chart
        .configure_series_labels()
        .position(if name == "loss" {
            SeriesLabelPosition::UpperRight
        } else {
            SeriesLabelPosition::LowerRight
        })
        .label_font((FONT, 13))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(200, 200, 200))
        .draw()
        .map_err(draw_err)?;
    Ok(())
}

/// One bar: a name, the mean accuracy (percent) and its variance (percent²).
#[derive(Debug, Clone, PartialEq)]
pub struct Bar {
    pub name: String,
    pub mean_percent: f64,
    pub variance_percent2: f64,
}

/// Mean accuracy per architecture or model, with one standard deviation (the paper's
/// Fig. 6 and Fig. 9(b)); the value is written above each bar.
pub fn arch_comparison(title: &str, y_desc: &str, bars: &[Bar]) -> Result<Image> {
    if bars.is_empty() {
        return Err(VizError::Input {
            what: "comparison".into(),
            reason: "nothing to compare".into(),
        });
    }
    let n = bars.len();
    // Wide enough for the title (about 10 pixels a character at 18 px) and for each bar's
    // name under it (about 8 pixels a character at 13 px), so that names do not overlap.
    let longest = bars
        .iter()
        .map(|b| b.name.chars().count())
        .max()
        .unwrap_or(0) as u32;
    let per_bar = 70u32.max(16 + 8 * longest);
    let width = (160 + per_bar * n as u32)
        .max(520)
        .max(40 + 10 * title.chars().count() as u32);
    canvas(width, 460, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 18))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(54)
            .build_cartesian_2d(0f64..n as f64, 0f64..105f64)
            .map_err(draw_err)?;
        let names: Vec<String> = bars.iter().map(|b| b.name.clone()).collect();
        let fmt = |x: &f64| {
            let i = x.floor() as usize;
            if (x - x.floor() - 0.5).abs() < 1e-6 {
                names.get(i).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        };
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(2 * n + 1)
            .x_label_formatter(&fmt)
            .y_desc(y_desc)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .bold_line_style(RGBColor(222, 222, 222))
            .light_line_style(RGBColor(246, 246, 246))
            .draw()
            .map_err(draw_err)?;
        for (i, b) in bars.iter().enumerate() {
            let x0 = i as f64 + 0.18;
            let x1 = i as f64 + 0.82;
            let m = if b.mean_percent.is_finite() {
                b.mean_percent.clamp(0.0, 100.0)
            } else {
                0.0
            };
            chart
                .draw_series([Rectangle::new([(x0, 0.0), (x1, m)], colour(0).filled())])
                .map_err(draw_err)?;
            let sd = if b.variance_percent2.is_finite() {
                b.variance_percent2.max(0.0).sqrt()
            } else {
                0.0
            };
            let xc = i as f64 + 0.5;
            let (lo, hi) = ((m - sd).max(0.0), (m + sd).min(105.0));
            let whisker = ShapeStyle::from(&BLACK).stroke_width(1);
            chart
                .draw_series([
                    PathElement::new([(xc, lo), (xc, hi)], whisker),
                    PathElement::new([(xc - 0.12, lo), (xc + 0.12, lo)], whisker),
                    PathElement::new([(xc - 0.12, hi), (xc + 0.12, hi)], whisker),
                ])
                .map_err(draw_err)?;
            chart
                .draw_series([Text::new(
                    format!("{m:.1}"),
                    (i as f64 + 0.3, (hi + 5.0).min(104.0)),
                    (FONT, 12).into_font(),
                )])
                .map_err(draw_err)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn non_white(im: &Image) -> usize {
        im.data
            .chunks_exact(3)
            .filter(|p| p != &[255, 255, 255])
            .count()
    }

    fn labels(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("object_{i}")).collect()
    }

    #[test]
    fn roc_points_of_a_perfect_and_a_constant_score() {
        let pos = [true, true, false, false];
        let p = roc_points(&[0.9, 0.8, 0.2, 0.1], &pos).unwrap();
        assert_eq!(p.first(), Some(&(0.0, 0.0)));
        assert!(p.contains(&(0.0, 1.0)));
        assert_eq!(p.last(), Some(&(1.0, 1.0)));
        let c = roc_points(&[0.5; 4], &pos).unwrap();
        assert_eq!(c, vec![(0.0, 0.0), (1.0, 1.0)]);
        assert!(roc_points(&[0.1, 0.2], &[true, true]).is_none());
    }

    #[test]
    fn confusion_matrix_colours_the_diagonal() {
        let l = labels(3);
        let conf = vec![vec![10, 0, 0], vec![1, 9, 0], vec![0, 0, 10]];
        let im = confusion_matrix("confusion", &l, &conf).unwrap();
        assert!(im.width > 200 && im.height > 100);
        // The (0,0) cell is dark (all of class 0 right), (0,1) near white.
        let cell = (560 / 3usize).clamp(22, 44) as u32;
        let left = 46 + 8;
        let at = |r: u32, c: u32| im.pixel(left + c * cell + 2, 44 + r * cell + 2).unwrap();
        assert_eq!(at(0, 0), shade(1.0));
        assert_eq!(at(0, 1), shade(0.0));
        assert!(confusion_matrix("x", &l, &[vec![1, 2]]).is_err());
    }

    #[test]
    fn every_plot_draws_something() {
        let l = labels(4);
        let e = error_rates(
            "errors",
            &l,
            &[
                ("IV".into(), vec![Some(0.0), Some(50.0), None, Some(100.0)]),
                ("VI".into(), vec![Some(10.0); 4]),
            ],
        )
        .unwrap();
        assert!(non_white(&e) > 1000);
        let roc = roc_curves(
            "roc",
            &[RocCurve {
                label: "heaviness_low".into(),
                points: vec![(0.0, 0.0), (0.1, 0.8), (1.0, 1.0)],
                auc: Some(0.9),
            }],
        )
        .unwrap();
        assert_eq!((roc.width, roc.height), (760, 560));
        // The curve's colour appears.
        let c = PALETTE[0];
        assert!(roc.data.chunks_exact(3).any(|p| p == c));
        let rel = reliability_diagram(
            "reliability",
            &[
                Reliability {
                    property: "heaviness".into(),
                    bins: vec![(0.45, 0.4, 10), (0.95, 0.8, 90)],
                    error_percent: 13.5,
                },
                Reliability {
                    property: "softness".into(),
                    bins: vec![(0.6, 0.6, 50), (0.9, 0.9, 50)],
                    error_percent: 0.0,
                },
            ],
        )
        .unwrap();
        assert_eq!((rel.width, rel.height), (760, 560));
        for c in &PALETTE[..2] {
            assert!(rel.data.chunks_exact(3).filter(|p| p == c).count() > 100);
        }
        let log = "{\"epoch\":1,\"train_loss\":2.0,\"train_accuracy\":0.1,\"heldout_loss\":2.1,\"heldout_accuracy\":0.1,\"samples_per_s\":1.0,\"elapsed_s\":1.0,\"best\":true}\n\
                   {\"epoch\":2,\"train_loss\":1.0,\"train_accuracy\":0.5,\"heldout_loss\":1.2,\"heldout_accuracy\":0.4,\"samples_per_s\":1.0,\"elapsed_s\":2.0,\"best\":true}\n";
        let epochs = parse_training_log(log, "log").unwrap();
        let t = training_curves("training", &epochs).unwrap();
        assert!(t.data.chunks_exact(3).any(|p| p == PALETTE[1]));
        assert!(parse_training_log("{\"epoch\":", "bad.jsonl").is_err());
        let b = arch_comparison(
            "archs",
            "accuracy (%)",
            &[
                Bar {
                    name: "I".into(),
                    mean_percent: 90.0,
                    variance_percent2: 4.0,
                },
                Bar {
                    name: "IV".into(),
                    mean_percent: 95.0,
                    variance_percent2: 1.0,
                },
            ],
        )
        .unwrap();
        assert!(b.data.chunks_exact(3).filter(|p| *p == PALETTE[0]).count() > 2000);
        assert_eq!(b.width, 520);
        // Ten long names: the chart widens so that each name has room under its bar.
        let long: Vec<Bar> = (0..10)
            .map(|i| Bar {
                name: format!("properties-VII-transfer-{i}"),
                mean_percent: 99.0,
                variance_percent2: 0.0,
            })
            .collect();
        let w = arch_comparison("archs", "accuracy (%)", &long)
            .unwrap()
            .width;
        assert_eq!(w, 160 + 10 * (16 + 8 * 25));
    }
}

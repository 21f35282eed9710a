//! The terminal hand view (`tactile view`): the live hand map as coloured character cells,
//! the top classes and properties with bars, and the latency, as one screen of text.
//!
//! Two styles, two characters per taxel: 24-bit colour (full blocks coloured like the hand
//! picture's force map), or plain text (a shade character, `.:-=+*#%@` from low to high), for
//! logs, tests and terminals without colour. `??` is a taxel with no value yet.

use std::fmt::Write as _;

use tactile_layout::Layout;

use crate::colour::heat;

/// What the view shows besides the hand.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ViewState {
    /// Where the numbers come from (topic names, node).
    pub source: String,
    /// Object labels and probabilities of the newest inference.
    pub objects: Vec<(String, f32)>,
    /// Property labels and probabilities.
    pub properties: Vec<(String, f32)>,
    /// Receive-to-publish latency of the newest inference, and the median of the recent
    /// ones, milliseconds.
    pub latency_ms: Option<f64>,
    pub latency_p50_ms: Option<f64>,
    /// Inferences and hand frames received so far.
    pub inferences: u64,
    pub frames: u64,
    /// Stamp of the newest frame, nanoseconds.
    pub stamp_ns: u64,
}

const SHADES: &[u8] = b".:-=+*#%@";
/// Classes listed.
const TOP: usize = 5;

fn bar(p: f32, width: usize) -> String {
    let p = if p.is_finite() {
        p.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let n = (p * width as f32).round() as usize;
    format!("{}{}", "#".repeat(n), ".".repeat(width - n))
}

/// The screen: the hand map (`frame` against `baseline`, or a note that no frame has
/// arrived) on the left, the numbers on the right. `colour`: ANSI 24-bit colour.
pub fn render(
    layout: &Layout,
    frame: Option<&[f32]>,
    baseline: Option<&[f32]>,
    state: &ViewState,
    colour: bool,
) -> String {
    let rows = layout.rows();
    let cols = layout.cols();
    let level = match frame {
        Some(f) => levels(layout, f, baseline),
        None => vec![None; layout.plane_len()],
    };
    let hand = hand_lines(layout, &level, colour);
    let info = info_lines(state, frame.is_none());

    let hand_width = cols * 2 + layout.fingers().len().saturating_sub(1);
    let lines = hand.len().max(info.len());
    let mut out = String::new();
    for i in 0..lines {
        let left = hand.get(i).map(String::as_str).unwrap_or("");
        // Pad by visible width (the colour codes take no columns).
        let visible = if i < rows {
            hand_width
        } else {
            left.chars().count()
        };
        out.push_str(left);
        out.push_str(&" ".repeat((hand_width + 3).saturating_sub(visible)));
        out.push_str(info.get(i).map(String::as_str).unwrap_or(""));
        out.push('\n');
    }
    out
}

/// Taxel magnitudes of `frame` against `baseline`, spread over the frame's own range (0..1)
/// per hand-map plane cell; `None` for padding.
fn levels(layout: &Layout, f: &[f32], baseline: Option<&[f32]>) -> Vec<Option<f32>> {
    let plane = layout.plane_len();
    let mut level: Vec<Option<f32>> = vec![None; plane];
    let mut m = vec![0f32; plane];
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for p in layout.patches() {
        for &cell in &p.taxel_cells {
            let cell = cell as usize;
            let v = (0..layout.channels().len())
                .map(|ch| {
                    let i = ch * plane + cell;
                    let b = baseline.and_then(|b| b.get(i)).copied().unwrap_or(0.0);
                    let d = f.get(i).copied().unwrap_or(0.0) - b;
                    if d.is_finite() {
                        d * d
                    } else {
                        0.0
                    }
                })
                .sum::<f32>()
                .sqrt();
            m[cell] = v;
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    let span = (hi - lo).max(f32::EPSILON);
    for p in layout.patches() {
        for &cell in &p.taxel_cells {
            level[cell as usize] = Some((m[cell as usize] - lo) / span);
        }
    }
    level
}

/// The hand map's rows, two characters a cell and a space between fingers, then the
/// finger names.
fn hand_lines(layout: &Layout, level: &[Option<f32>], colour: bool) -> Vec<String> {
    let rows = layout.rows();
    let cols = layout.cols();
    let taxel_cells: Vec<usize> = layout
        .patches()
        .iter()
        .flat_map(|p| p.taxel_cells.iter().map(|&c| c as usize))
        .collect();
    let mut hand: Vec<String> = Vec::with_capacity(rows + 1);
    let mut names = String::new();
    for f in layout.fingers() {
        let w = f.width as usize * 2;
        let _ = write!(names, "{:<w$} ", f.name.chars().take(w).collect::<String>());
    }
    for r in 0..rows {
        let mut line = String::new();
        for c in 0..cols {
            if c > 0 && layout.finger_at_col(c as u16) != layout.finger_at_col(c as u16 - 1) {
                line.push(' ');
            }
            let cell = r * cols + c;
            match (level[cell], colour) {
                (Some(t), true) => {
                    let [red, green, blue] = heat(t);
                    let _ = write!(
                        line,
                        "\x1b[38;2;{red};{green};{blue}m\u{2588}\u{2588}\x1b[0m"
                    );
                }
                (Some(t), false) => {
                    let i =
                        ((t * (SHADES.len() - 1) as f32).round() as usize).min(SHADES.len() - 1);
                    let shade = SHADES[i] as char;
                    line.push(shade);
                    line.push(shade);
                }
                // A taxel without a value yet, or padding.
                (None, _) if taxel_cells.contains(&cell) => line.push_str("??"),
                (None, _) => line.push_str("  "),
            }
        }
        hand.push(line);
    }
    hand.push(names);
    hand
}

/// The numbers beside the hand: source, counts, latency, top classes and properties.
fn info_lines(state: &ViewState, no_frame: bool) -> Vec<String> {
    let mut info: Vec<String> = Vec::new();
    info.push(format!("tactile view  {}", state.source));
    info.push(format!(
        "inferences {}  frames {}  stamp {}.{:09}",
        state.inferences,
        state.frames,
        state.stamp_ns / 1_000_000_000,
        state.stamp_ns % 1_000_000_000
    ));
    info.push(match (state.latency_ms, state.latency_p50_ms) {
        (Some(l), Some(p)) => format!("latency {l:.2} ms (median {p:.2} ms)"),
        (Some(l), None) => format!("latency {l:.2} ms"),
        _ => "latency -".into(),
    });
    info.push(String::new());
    if state.objects.is_empty() {
        info.push("object: -".into());
    } else {
        info.push("object".into());
        let mut ranked = state.objects.clone();
        ranked.sort_by(|a, b| b.1.total_cmp(&a.1));
        for (l, p) in ranked.iter().take(TOP) {
            info.push(format!("  {:<22} {:>5.1} % {}", l, 100.0 * p, bar(*p, 20)));
        }
    }
    info.push(String::new());
    if state.properties.is_empty() {
        info.push("properties: -".into());
    } else {
        info.push("properties".into());
        for (l, p) in &state.properties {
            info.push(format!("  {:<22} {:>5.1} % {}", l, 100.0 * p, bar(*p, 20)));
        }
    }
    if no_frame {
        info.push(String::new());
        info.push("no hand frame yet (run the daemon with publish_hand_frame:=true)".into());
    }
    info
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_view_shows_the_hand_and_the_numbers() {
        let layout = Layout::default_layout().unwrap();
        let mut frame = vec![0.0f32; layout.len()];
        let hot = layout.patches()[0].taxel_cells[5] as usize;
        frame[2 * layout.plane_len() + hot] = 1.0;
        let state = ViewState {
            source: "/tactile".into(),
            objects: vec![("bowl".into(), 0.7), ("baseball".into(), 0.3)],
            properties: vec![("softness_high".into(), 0.9)],
            latency_ms: Some(0.8),
            latency_p50_ms: Some(0.7),
            inferences: 3,
            frames: 3,
            stamp_ns: 1_700_000_000_123_456_789,
        };
        let text = render(&layout, Some(&frame), None, &state, false);
        let lines: Vec<&str> = text.lines().collect();
        assert!(lines.len() >= 19);
        // Two characters a cell, one space between fingers.
        let at = |r: usize, c: usize| &lines[r][2 * c + c / 4..2 * c + c / 4 + 2];
        // The hot taxel is the brightest shade; the others of the frame the darkest.
        assert_eq!(at(hot / 16, hot % 16), "@@", "{text}");
        assert_eq!(at(3, 5), "..");
        // Thumb padding (rows 0-3, cols 12-15) and the index tip's corner are blank.
        assert_eq!(at(0, 13), "  ");
        assert_eq!(at(1, 0), "  ");
        assert!(text.contains("bowl") && text.contains("70.0 %"));
        assert!(text.find("bowl") < text.find("baseball"));
        assert!(text.contains("latency 0.80 ms (median 0.70 ms)"));
        assert!(text.contains("softness_high"));
        assert!(lines[18].starts_with("index"));
    }

    #[test]
    fn colour_view_and_no_frame_yet() {
        let layout = Layout::default_layout().unwrap();
        let frame = vec![0.5f32; layout.len()];
        let text = render(&layout, Some(&frame), None, &ViewState::default(), true);
        assert!(text.contains("\x1b[38;2;"));
        let none = render(&layout, None, None, &ViewState::default(), false);
        assert!(none.contains("no hand frame yet"));
        assert!(none.contains("object: -"));
    }
}

//! The simulated hand's geometry, taken from the layout: where each taxel of each patch sits
//! on its segment (mm), which way it faces, and the segments of each finger.

use tactile_layout::Layout;

/// Taxel pitch on a phalanx patch, mm.
const PHALANX_PITCH: f32 = 4.7;
/// Taxel pitch on a fingertip, mm, across and along the finger.
const TIP_PITCH: (f32, f32) = (4.5, 4.0);
/// Radius of the fingertip dome, mm.
const TIP_RADIUS: f32 = 11.0;

/// One taxel of a simulated patch.
#[derive(Debug, Clone, Copy)]
pub struct TaxelGeom {
    /// Position on the segment: u across the finger, v along it (towards the palm), mm.
    pub u: f32,
    pub v: f32,
    /// How far the dome curves away from the tangent plane here (fingertips), mm.
    pub dome: f32,
    /// Tilt of the taxel's normal, radians, about v and u (fingertips).
    pub tilt_u: f32,
    pub tilt_v: f32,
    /// Neighbouring taxels (same patch) for the skin's spread.
    pub neighbours: [Option<u8>; 4],
}

#[derive(Debug, Clone)]
pub struct PatchGeom {
    /// Index into the layout's patches.
    pub patch: usize,
    pub finger: usize,
    /// 0 = fingertip, then phalanges towards the palm.
    pub segment: usize,
    pub is_tip: bool,
    pub taxels: Vec<TaxelGeom>,
    pub sensor_pos: u8,
}

#[derive(Debug, Clone)]
pub struct HandGeom {
    pub patches: Vec<PatchGeom>,
    /// Per finger: its patches from the tip towards the palm.
    pub fingers: Vec<Vec<usize>>,
    /// Index of the opposing finger (the thumb): the last finger of the layout.
    pub thumb: usize,
}

impl HandGeom {
    pub fn new(layout: &Layout) -> HandGeom {
        let nf = layout.fingers().len();
        let mut fingers: Vec<Vec<usize>> = vec![Vec::new(); nf];
        let mut order: Vec<usize> = (0..layout.patches().len()).collect();
        order.sort_by_key(|&p| (layout.patches()[p].finger, layout.patches()[p].row));
        let mut patches = Vec::new();
        for p in order {
            let lp = &layout.patches()[p];
            let shape = &layout.shapes()[lp.shape];
            let is_tip = shape.rows > 4 || shape.name.contains("tip");
            let cells = &shape.cells;
            let taxels = cells
                .iter()
                .map(|&(r, c)| {
                    let (u, v) = if is_tip {
                        (
                            (c as f32 - (shape.cols as f32 - 1.0) / 2.0) * TIP_PITCH.0,
                            (r as f32 - (shape.rows as f32) / 2.0) * TIP_PITCH.1,
                        )
                    } else {
                        (
                            (c as f32 - (shape.cols as f32 - 1.0) / 2.0) * PHALANX_PITCH,
                            (r as f32 - (shape.rows as f32 - 1.0) / 2.0) * PHALANX_PITCH,
                        )
                    };
                    let (dome, tilt_u, tilt_v) = if is_tip {
                        (
                            (u * u + v * v) / (2.0 * TIP_RADIUS),
                            (u / TIP_RADIUS).atan(),
                            (v / TIP_RADIUS).atan(),
                        )
                    } else {
                        (0.0, 0.0, 0.0)
                    };
                    let find = |dr: i32, dc: i32| {
                        let (rr, cc) = (r as i32 + dr, c as i32 + dc);
                        cells
                            .iter()
                            .position(|&(a, b)| a as i32 == rr && b as i32 == cc)
                            .map(|i| i as u8)
                    };
                    TaxelGeom {
                        u,
                        v,
                        dome,
                        tilt_u,
                        tilt_v,
                        neighbours: [find(-1, 0), find(1, 0), find(0, -1), find(0, 1)],
                    }
                })
                .collect();
            let segment = fingers[lp.finger].len();
            fingers[lp.finger].push(patches.len());
            patches.push(PatchGeom {
                patch: p,
                finger: lp.finger,
                segment,
                is_tip,
                taxels,
                sensor_pos: lp.sensor_pos,
            });
        }
        HandGeom {
            patches,
            fingers,
            thumb: nf.saturating_sub(1),
        }
    }
}

/// Segment lengths (mm) from the tip towards the palm, for the long fingers and the thumb.
pub const FINGER_SEGMENTS: [f32; 4] = [26.0, 38.0, 44.0, 54.0];
pub const THUMB_SEGMENTS: [f32; 4] = [30.0, 44.0, 50.0, 50.0];
/// Where each long finger sits across the hand, mm from the middle finger.
pub const FINGER_OFFSETS: [f32; 3] = [-45.0, 0.0, 45.0];

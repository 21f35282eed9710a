//! The local shape of an object's surface where a patch presses on it.
//!
//! A [`LocalSurface`] gives the gap `g(u, v)` (mm) between the patch plane, tangent to the
//! object at the contact point, and the object's surface at patch coordinates `(u, v)`;
//! negative where the surface protrudes (a ridge, a bump). Pressure then follows from how far
//! the patch indents past each gap (see `trial.rs`).

use crate::objects::{Profile, Texture};

/// Gap far from any contact.
pub const FAR: f32 = 40.0;

/// `m * (sqrt(s^2 + (r m)^2) - r m)`: curvature radius `r` at 0, slope `m` far out. A rounded
/// edge or rim seen across its line.
#[inline]
pub fn rounded_vee(s: f32, r: f32, m: f32) -> f32 {
    let w = r * m;
    m * ((s * s + w * w).sqrt() - w)
}

/// Smooth bump of unit height and half-width `w`: a raised cosine.
#[inline]
fn bump(d: f32, w: f32) -> f32 {
    if d.abs() >= w {
        0.0
    } else {
        0.5 * (1.0 + (std::f32::consts::PI * d / w).cos())
    }
}

/// Deterministic pseudo-random value in [0, 1) for integer cell coordinates.
#[inline]
fn hash01(x: i32, y: i32, salt: u32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x27d4_eb2d)
        ^ (y as u32).wrapping_mul(0x1656_67b1)
        ^ salt.wrapping_mul(0x9e37_79b9);
    h ^= h >> 15;
    h = h.wrapping_mul(0x85eb_ca6b);
    h ^= h >> 13;
    (h & 0x00ff_ffff) as f32 / 16_777_216.0
}

/// The gap across an elongated body's profile, tabulated along the tangent.
#[derive(Debug, Clone)]
pub struct ProfileGap {
    table: Vec<f32>,
}

const TABLE_HALF: f32 = 30.0;
const TABLE_STEP: f32 = 0.5;

impl ProfileGap {
    /// The gap of `profile` around the contact whose outward normal is at angle `phi`.
    pub fn new(profile: &Profile, phi: f32) -> ProfileGap {
        let n = ((2.0 * TABLE_HALF / TABLE_STEP) as usize) + 1;
        let (nx, ny) = (phi.cos(), phi.sin());
        let (tx, ty) = (-ny, nx);
        let points = profile.points(1440);
        let h = points
            .iter()
            .map(|&(x, y)| x * nx + y * ny)
            .fold(f32::MIN, f32::max);
        let mut table = vec![f32::NAN; n];
        for &(x, y) in &points {
            let depth = h - (x * nx + y * ny);
            if depth > FAR {
                continue;
            }
            let s = x * tx + y * ty;
            let i = ((s + TABLE_HALF) / TABLE_STEP).round();
            if i < 0.0 || i >= n as f32 {
                continue;
            }
            let slot = &mut table[i as usize];
            if slot.is_nan() || depth < *slot {
                *slot = depth;
            }
        }
        // Fill holes by linear interpolation; beyond the profile, far.
        let known: Vec<usize> = (0..n).filter(|&i| !table[i].is_nan()).collect();
        for i in 0..n {
            if !table[i].is_nan() {
                continue;
            }
            let left = known.iter().rev().find(|&&k| k < i);
            let right = known.iter().find(|&&k| k > i);
            table[i] = match (left, right) {
                (Some(&l), Some(&r)) => {
                    let t = (i - l) as f32 / (r - l) as f32;
                    table[l] * (1.0 - t) + table[r] * t
                }
                _ => FAR,
            };
        }
        ProfileGap { table }
    }

    #[inline]
    pub fn at(&self, s: f32) -> f32 {
        let x = (s + TABLE_HALF) / TABLE_STEP;
        if x <= 0.0 || x >= (self.table.len() - 1) as f32 {
            return FAR;
        }
        let i = x.floor() as usize;
        let t = x - i as f32;
        self.table[i] * (1.0 - t) + self.table[i + 1] * t
    }
}

/// The kind of surface under a patch, in the feature's own frame: `x` along the feature's
/// axis (an object's long axis, an edge's line), `y` across it.
#[derive(Debug, Clone)]
pub enum LocalKind {
    /// The side of an elongated body: profile across, `axial(x)` along (waist, ends).
    Side {
        profile: ProfileGap,
        /// Body radius along the axis relative to the contact point: `r(x_c) - r(x_c + x)`
        /// is added to the gap, sampled as (waist depth, waist length scale, contact axial
        /// position, half length).
        waist: f32,
        waist_scale: f32,
        x_c: f32,
        half_length: f32,
    },
    Sphere {
        r: f32,
    },
    /// A flat face whose edges lie `ex` and `ey` from the contact along x and y, rounded `rc`.
    Face {
        ex: f32,
        ey: f32,
        rc: f32,
    },
    /// An edge along x: faces falling away with slope `slope`, rounded to `rc`.
    Edge {
        rc: f32,
        slope: f32,
    },
    /// A corner: a rounded cone.
    Corner {
        rc: f32,
        slope: f32,
    },
    /// A short cylinder's side: curved across (radius `r`), ending at `half` along x.
    ShortSide {
        r: f32,
        half: f32,
        x_c: f32,
    },
    /// A thin rim (a bowl's): tube radius `tube` across, gently curved (`r_along`) along.
    Rim {
        tube: f32,
        r_along: f32,
    },
}

#[derive(Debug, Clone)]
pub struct LocalSurface {
    pub kind: LocalKind,
    /// Rotation of the feature frame relative to the patch's (u across the finger, v along).
    pub theta: f32,
    /// Feature origin in patch coordinates, mm.
    pub origin: (f32, f32),
    pub texture: Texture,
    /// Texture phase (mm) and a salt for its random cells.
    pub texture_phase: (f32, f32),
    pub texture_salt: u32,
}

impl LocalSurface {
    /// The gap at patch coordinates `(u, v)`, with the surface slid by `slide` (mm, along u).
    pub fn gap(&self, u: f32, v: f32, slide: (f32, f32)) -> f32 {
        let (du, dv) = (u - self.origin.0 - slide.0, v - self.origin.1 - slide.1);
        let (c, s) = (self.theta.cos(), self.theta.sin());
        let x = du * c + dv * s;
        let y = -du * s + dv * c;
        let base = match &self.kind {
            LocalKind::Side {
                profile,
                waist,
                waist_scale,
                x_c,
                half_length,
            } => {
                let xa = x_c + x;
                if xa.abs() > *half_length {
                    FAR
                } else {
                    let r = |x: f32| -waist * (-(x / waist_scale).powi(2)).exp();
                    profile.at(y) + (r(*x_c) - r(xa))
                }
            }
            LocalKind::Sphere { r } => {
                let d2 = x * x + y * y;
                if d2 >= r * r {
                    FAR
                } else {
                    r - (r * r - d2).sqrt()
                }
            }
            LocalKind::Face { ex, ey, rc } => {
                let ox = (x.abs() - ex).max(0.0);
                let oy = (y.abs() - ey).max(0.0);
                rounded_vee(ox, *rc, 1.5) + rounded_vee(oy, *rc, 1.5)
            }
            LocalKind::Edge { rc, slope } => rounded_vee(y, *rc, *slope),
            LocalKind::Corner { rc, slope } => rounded_vee((x * x + y * y).sqrt(), *rc, *slope),
            LocalKind::ShortSide { r, half, x_c } => {
                let across = if y.abs() >= *r {
                    FAR
                } else {
                    r - (r * r - y * y).sqrt()
                };
                let over = ((x_c + x).abs() - half).max(0.0);
                across + rounded_vee(over, 1.5, 1.5)
            }
            LocalKind::Rim { tube, r_along } => {
                rounded_vee(y, *tube, 2.0) + x * x / (2.0 * r_along)
            }
        };
        base - self.texture_height(x, y)
    }

    /// How far the texture protrudes (mm) at feature coordinates.
    fn texture_height(&self, x: f32, y: f32) -> f32 {
        let (px, py) = (x + self.texture_phase.0, y + self.texture_phase.1);
        match self.texture {
            Texture::None => 0.0,
            Texture::Ridges {
                spacing,
                amp,
                width,
                across,
            } => {
                let coord = if across { px } else { py };
                let d = coord.rem_euclid(spacing) - spacing * 0.5;
                amp * bump(d, width)
            }
            Texture::Bumps { spacing, amp } => {
                let dx = px.rem_euclid(spacing) - spacing * 0.5;
                let dy = py.rem_euclid(spacing) - spacing * 0.5;
                amp * bump((dx * dx + dy * dy).sqrt(), spacing * 0.35)
            }
            Texture::Seam {
                amp,
                width,
                curvature,
            } => {
                let d = py - curvature * px * px;
                amp * bump(d, width)
            }
            Texture::Cubes { size, amp } => {
                // Cubes in a jittered grid, each tilted a little: square plateaus with sharp
                // edges and gaps between them.
                let cx = (px / size).floor() as i32;
                let cy = (py / size).floor() as i32;
                let fx = px / size - cx as f32 - 0.5;
                let fy = py / size - cy as f32 - 0.5;
                let half = 0.38 + 0.08 * hash01(cx, cy, self.texture_salt);
                let m = fx.abs().max(fy.abs());
                if m < half {
                    amp * (0.7 + 0.3 * hash01(cy, cx, self.texture_salt ^ 7))
                } else {
                    0.0
                }
            }
            Texture::Lumps { size, amp } => {
                // Value noise: smooth lumps of about `size`.
                let gx = px / size;
                let gy = py / size;
                let (x0, y0) = (gx.floor() as i32, gy.floor() as i32);
                let (tx, ty) = (gx - x0 as f32, gy - y0 as f32);
                let sm = |t: f32| t * t * (3.0 - 2.0 * t);
                let (sx, sy) = (sm(tx), sm(ty));
                let v00 = hash01(x0, y0, self.texture_salt);
                let v10 = hash01(x0 + 1, y0, self.texture_salt);
                let v01 = hash01(x0, y0 + 1, self.texture_salt);
                let v11 = hash01(x0 + 1, y0 + 1, self.texture_salt);
                let v =
                    (v00 * (1.0 - sx) + v10 * sx) * (1.0 - sy) + (v01 * (1.0 - sx) + v11 * sx) * sy;
                amp * v
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_circle_profile_gap_is_a_circle() {
        let p = ProfileGap::new(&Profile::Circle { r: 30.0 }, 0.7);
        assert!(p.at(0.0).abs() < 0.05);
        let want = 30.0 - (900.0f32 - 100.0).sqrt();
        assert!((p.at(10.0) - want).abs() < 0.1, "{} vs {want}", p.at(10.0));
    }

    #[test]
    fn a_rounded_square_is_flat_on_a_face_and_sharp_on_a_corner() {
        let sq = Profile::RoundedRect {
            a: 30.0,
            b: 30.0,
            rc: 5.0,
        };
        let face = ProfileGap::new(&sq, 0.0);
        assert!(face.at(8.0) < 0.1, "flat face: {}", face.at(8.0));
        let corner = ProfileGap::new(&sq, std::f32::consts::FRAC_PI_4);
        assert!(
            corner.at(8.0) > 3.0,
            "corner falls away: {}",
            corner.at(8.0)
        );
    }

    #[test]
    fn edges_fall_away_and_ridges_protrude() {
        let edge = LocalSurface {
            kind: LocalKind::Edge {
                rc: 2.0,
                slope: 1.0,
            },
            theta: 0.0,
            origin: (0.0, 0.0),
            texture: Texture::None,
            texture_phase: (0.0, 0.0),
            texture_salt: 1,
        };
        assert!(
            edge.gap(5.0, 0.0, (0.0, 0.0)).abs() < 1e-4,
            "along the edge line"
        );
        assert!(edge.gap(0.0, 5.0, (0.0, 0.0)) > 3.0, "across it");
        let ridged = LocalSurface {
            kind: LocalKind::Sphere { r: 1000.0 },
            texture: Texture::Ridges {
                spacing: 10.0,
                amp: 1.0,
                width: 2.0,
                across: true,
            },
            ..edge
        };
        assert!(ridged.gap(-5.0, 0.0, (0.0, 0.0)) < -0.9);
        assert!(ridged.gap(0.0, 0.0, (0.0, 0.0)) > -0.01);
    }
}

//! One simulated trial: a grasp plan drawn from the object and a seeded RNG, then stepped in
//! time into per-taxel forces and joint angles.
//!
//! The physics is simplified but causal:
//! - which patches touch follows from the object's size and shape and the grasp: elongated
//!   bodies are grasped from the side near their centre, so the fingers that reach depend on
//!   the body's length and where along it the hand closed, and the segments that touch on how
//!   far the fingers wrap around its radius; other bodies are grasped in a random orientation,
//!   so each contact lands on a face, an edge or a corner, a curved side or a rim;
//! - the normal force of each contact is set by the position-controlled fingers; how it spreads
//!   over the patch follows from the local gap between patch and surface (edges concentrate,
//!   flat faces spread, curvature sets the width), the object's stiffness (soft objects
//!   conform over time and spread), the fingertip's dome, and the skin, which blurs pressure
//!   over neighbouring taxels;
//! - shear comes from rubbing (recognition: the fingers move left and right, sticking and
//!   slipping according to friction) and from the object's weight (properties: lifting);
//!   slippery objects slip sooner, so the surface slides across the patch;
//! - the joint angles follow the closure the object allows, plus the motion.

use std::f32::consts::{PI, TAU};

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::hand::{HandGeom, FINGER_OFFSETS, FINGER_SEGMENTS, THUMB_SEGMENTS};
use crate::objects::{Body, ObjectSpec, Texture};
use crate::sensor::gauss;
use crate::surface::{LocalKind, LocalSurface, ProfileGap};

/// What kind of trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// Recognition: grasp, then squeeze and rub with the fingers moving left and right.
    Squish,
    /// Properties: pick up by pinching with the fingertips, then move to a power grasp, hold.
    PinchToPower,
}

/// Grid step (mm) of the pressure field on a patch.
const GRID: f32 = 2.0;
/// Spread of the skin: each taxel integrates the pressure field with this Gaussian, mm.
const SKIN_SIGMA: f32 = 1.8;
/// Contact stiffness of skin and a stiff object, N / mm^1.5 per mm².
const K_AREA: f32 = 0.015;
/// Tangential stiffness of a sticking contact, N/mm.
const K_SHEAR: f32 = 0.5;
const GRAVITY: f32 = 9.81e-3; // N per gram

/// A patch's pressure grid and how grid points map onto its taxels.
#[derive(Debug, Clone)]
pub struct PatchField {
    pub points: Vec<(f32, f32, f32)>, // u, v, dome gap
    /// Per grid point: (taxel, weight) pairs summing to 1.
    pub weights: Vec<Vec<(u8, f32)>>,
}

impl PatchField {
    pub fn new(geom: &crate::hand::PatchGeom) -> PatchField {
        let (umin, umax, vmin, vmax) = geom.taxels.iter().fold(
            (f32::MAX, f32::MIN, f32::MAX, f32::MIN),
            |(a, b, c, d), t| (a.min(t.u), b.max(t.u), c.min(t.v), d.max(t.v)),
        );
        let pad = 2.5;
        let mut points = Vec::new();
        let mut weights = Vec::new();
        let mut u = umin - pad;
        while u <= umax + pad + 1e-3 {
            let mut v = vmin - pad;
            while v <= vmax + pad + 1e-3 {
                let mut w: Vec<(u8, f32)> = geom
                    .taxels
                    .iter()
                    .enumerate()
                    .map(|(k, t)| {
                        let d2 = (t.u - u).powi(2) + (t.v - v).powi(2);
                        (k as u8, (-d2 / (2.0 * SKIN_SIGMA * SKIN_SIGMA)).exp())
                    })
                    .filter(|(_, w)| *w > 0.02)
                    .collect();
                let sum: f32 = w.iter().map(|(_, x)| x).sum();
                if sum > 0.0 {
                    for x in &mut w {
                        x.1 /= sum;
                    }
                    let dome = if geom.is_tip {
                        (u * u + v * v) / (2.0 * 11.0)
                    } else {
                        0.0
                    };
                    points.push((u, v, dome));
                    weights.push(w);
                }
                v += GRID;
            }
            u += GRID;
        }
        PatchField { points, weights }
    }
}

/// One patch's contact with the object during a trial.
#[derive(Debug, Clone)]
pub struct ContactPlan {
    /// Index into `HandGeom::patches`.
    pub geom: usize,
    pub surface: LocalSurface,
    /// Normal force while fully engaged, N.
    pub force: f32,
    /// When the contact starts, and how long it takes to build up, s.
    pub onset: f32,
    pub ramp: f32,
    /// Rubbing: amplitude (mm), frequency (Hz) and phase of the finger's left-right motion.
    pub rub_amp: f32,
    pub rub_phase: f32,
    /// Rolling: how far (mm, along v) the surface moves over the patch during the transition.
    pub roll: f32,
}

#[derive(Debug, Clone)]
pub struct TrialPlan {
    pub motion: Motion,
    pub duration_s: f32,
    pub contacts: Vec<ContactPlan>,
    pub object: ObjectSpec,
    /// Joint angles (rad, canonical order) of the closed grasp, the open hand, and the pinch.
    pub closed: Vec<f32>,
    pub open: Vec<f32>,
    pub pinch: Vec<f32>,
    /// Recognition: end of closing, start of the final still hold; rubbing frequency (Hz).
    pub t_close: f32,
    pub t_still: f32,
    pub rub_hz: f32,
    /// Properties: contact, lift, power-grasp start and hold times, s.
    pub t_contact: f32,
    pub t_lift: f32,
    pub t_power: f32,
    pub t_hold: f32,
    /// Grasp force scale of this trial (how hard the operator squeezed; close to 1 for the
    /// position-controlled recognition grasps).
    pub grip: f32,
    /// Property grasps: the grip-load coupling of a human hand (Johansson and Westling 1984).
    /// Each contact adds to its base squeeze the normal force that holds its share of the
    /// weight, times this safety margin over slipping: `margin * share / mu`. Heavier objects
    /// are gripped harder, slippery ones harder still for the same weight, so the shear to
    /// normal ratio of a load-bearing contact is about `mu / margin`. 1 (unused) for
    /// recognition grasps.
    pub safety_margin: f32,
}

/// State carried between steps (stick-slip, slip reflex).
#[derive(Debug, Clone)]
pub struct TrialState {
    /// Per contact: accumulated slide of the surface over the patch (mm, u and v).
    slide: Vec<(f32, f32)>,
    /// Per contact: when it last slipped under load (s), for the grip reflex.
    slipped_at: Vec<f32>,
}

/// The forces (N) on every taxel of every patch (indexed like `HandGeom::patches`), and the
/// joint angles (rad), at one instant.
#[derive(Debug, Clone)]
pub struct Step {
    pub forces: Vec<Vec<[f32; 3]>>,
    pub joints: Vec<f32>,
}

fn u(rng: &mut ChaCha8Rng, lo: f32, hi: f32) -> f32 {
    rng.random_range(lo..hi)
}

fn chance(rng: &mut ChaCha8Rng, p: f32) -> bool {
    rng.random::<f32>() < p
}

/// Joint limits of the Allegro hand in canonical order, for clamping the plan.
fn clamp_joints(q: &mut [f32], limits: &[(f32, f32)]) {
    for (v, (lo, hi)) in q.iter_mut().zip(limits) {
        *v = v.clamp(*lo, *hi);
    }
}

/// Local surface where segment `seg` of `finger` meets the object.
fn local_surface(
    body: &Body,
    rng: &mut ChaCha8Rng,
    phi: f32,
    x_c: f32,
    axis_tilt: f32,
) -> LocalSurface {
    let salt = rng.random::<u32>();
    let phase = (u(rng, 0.0, 60.0), u(rng, 0.0, 60.0));
    // Where the feature sits on the patch: anywhere near the middle.
    let origin = (
        gauss(rng, 3.5).clamp(-6.0, 6.0),
        gauss(rng, 3.5).clamp(-6.0, 6.0),
    );
    let any_theta = u(rng, 0.0, PI);
    let (kind, theta, texture) = match *body {
        Body::Elongated {
            profile,
            length,
            waist,
            texture,
        } => (
            LocalKind::Side {
                profile: ProfileGap::new(&profile, phi),
                waist,
                waist_scale: length * 0.22,
                x_c,
                half_length: length * 0.5,
            },
            axis_tilt,
            texture,
        ),
        Body::Sphere { r, texture } => (LocalKind::Sphere { r }, any_theta, texture),
        Body::Box { half, rc, texture } => {
            let pick: f32 = rng.random();
            let kind = if pick < 0.55 {
                let mut h = half;
                h.sort_by(f32::total_cmp);
                LocalKind::Face {
                    ex: u(rng, 2.0, h[1].max(3.0)),
                    ey: u(rng, 2.0, h[2].max(3.0)),
                    rc,
                }
            } else if pick < 0.88 {
                LocalKind::Edge { rc, slope: 1.0 }
            } else {
                LocalKind::Corner { rc, slope: 1.2 }
            };
            (kind, any_theta, texture)
        }
        Body::Disc { r, h } => {
            if chance(rng, 0.5) {
                (
                    LocalKind::Face {
                        ex: u(rng, 1.0, 12.0),
                        ey: r,
                        rc: 1.0,
                    },
                    any_theta,
                    Texture::None,
                )
            } else {
                (
                    LocalKind::ShortSide {
                        r,
                        half: h * 0.5,
                        x_c: gauss(rng, 6.0),
                    },
                    axis_tilt,
                    Texture::None,
                )
            }
        }
        Body::Bowl { r } => {
            if chance(rng, 0.55) {
                (LocalKind::Sphere { r }, any_theta, Texture::None)
            } else {
                (
                    LocalKind::Rim {
                        tube: 2.5,
                        r_along: r,
                    },
                    any_theta,
                    Texture::None,
                )
            }
        }
    };
    LocalSurface {
        kind,
        theta,
        origin,
        texture,
        texture_phase: phase,
        texture_salt: salt,
    }
}

/// Draws a trial plan for `object`.
pub fn plan(
    object: &ObjectSpec,
    motion: Motion,
    hand: &HandGeom,
    limits: &[(f32, f32)],
    rng: &mut ChaCha8Rng,
) -> TrialPlan {
    let body = object.body;
    // Recognition grasps are position-controlled with a constant gain (the paper's section
    // II-C): the fingers close until the object stops them, so a soft object, squeezed, lets
    // them close further, and the force follows from the object, not from an operator.
    // Property grasps are teleoperated: the operator's grip varies from trial to trial.
    let squeeze = match motion {
        Motion::Squish => 1.0 - 0.15 * object.material.conform,
        Motion::PinchToPower => 1.0,
    };
    let r = body.grasp_radius() * squeeze;
    let nf = hand.fingers.len();
    let thumb = hand.thumb;
    let grip = match motion {
        Motion::Squish => u(rng, 0.95, 1.05),
        Motion::PinchToPower => u(rng, 0.8, 1.25),
    };
    let roll = u(rng, 0.0, TAU);
    let x0 = gauss(rng, 16.0);
    let mut contacts = Vec::new();
    let rub_hz = u(rng, 0.6, 1.2);

    // Which fingers reach the object.
    let width = body.width_across_hand();
    let mut reaches = vec![true; nf];
    for (f, reach) in reaches.iter_mut().enumerate() {
        if f == thumb {
            continue;
        }
        let offset = FINGER_OFFSETS.get(f).copied().unwrap_or(0.0);
        *reach = if body.is_elongated() {
            (offset - x0).abs() < width * 0.5 - 6.0
        } else {
            (offset - x0 * 0.5).abs() < width * 0.5 + 8.0 || chance(rng, 0.15)
        };
    }
    if !reaches.iter().enumerate().any(|(f, r)| *r && f != thumb) {
        reaches[1.min(nf - 1)] = true;
    }

    let mut closed = vec![0.0f32; nf * 4];
    let mut open = vec![0.0f32; nf * 4];
    let mut pinch = vec![0.0f32; nf * 4];
    for f in 0..nf {
        let segs = if f == thumb {
            THUMB_SEGMENTS
        } else {
            FINGER_SEGMENTS
        };
        // Wrap angle of each segment around a cylinder of radius r (+ skin).
        let wrap = |len: f32| 2.0 * (len / (2.0 * (r + 9.0))).atan();
        // Joint scatter between trials: small for the repeatable position controller, large
        // for the teleoperating hand in the data glove.
        let noise = match motion {
            Motion::Squish => 0.008,
            Motion::PinchToPower => 0.05,
        };
        let j0 = if f == thumb {
            1.05 + gauss(rng, 0.08)
        } else {
            gauss(rng, 0.05) + (f as f32 - 1.0) * 0.05
        };
        let extra = if reaches[f] { 0.0 } else { 0.45 };
        let (j1, j2, j3) = if f == thumb {
            (
                0.25 + 0.5 * (28.0 / r).sqrt().min(1.6) + gauss(rng, noise),
                wrap(segs[2]) + 0.1 + gauss(rng, noise) + extra,
                wrap(segs[1]) + gauss(rng, noise) + extra,
            )
        } else if body.is_elongated() {
            (
                wrap(segs[3]) + 0.15 + gauss(rng, noise) + extra,
                wrap(segs[2]) + gauss(rng, noise) + extra,
                wrap(segs[1]) + gauss(rng, noise) + extra,
            )
        } else {
            (
                0.35 + 0.4 * (30.0 / r).sqrt().min(1.5) + gauss(rng, noise) + extra,
                wrap(segs[2]) * 0.8 + gauss(rng, noise) + extra,
                wrap(segs[1]) * 0.8 + gauss(rng, noise) + extra,
            )
        };
        closed[f * 4..f * 4 + 4].copy_from_slice(&[j0, j1, j2, j3]);
        open[f * 4..f * 4 + 4].copy_from_slice(&[
            j0 * 0.5,
            0.05 + gauss(rng, 0.03),
            0.05 + gauss(rng, 0.03),
            0.05 + gauss(rng, 0.03),
        ]);
        pinch[f * 4..f * 4 + 4].copy_from_slice(&[j0, j1 * 0.55, j2 * 0.5, j3 * 1.1]);

        if !reaches[f] {
            continue;
        }
        // Segments that touch, tip (0) to palm (3).
        let n_seg = hand.fingers[f].len();
        let axis_tilt = gauss(rng, 0.35);
        let x_c = if f == thumb {
            -x0 * 0.6
        } else {
            FINGER_OFFSETS.get(f).copied().unwrap_or(0.0) - x0
        };
        let mut phi = if f == thumb { roll + PI } else { roll };
        for s in (0..n_seg).rev() {
            let len = segs[s.min(3)];
            phi += wrap(len) * 0.5;
            // Which segments touch depends on the grasp far more than on the object: the
            // size only tilts the odds.
            let big = ((r - 25.0) / 35.0).clamp(0.0, 1.0);
            let p_touch = match motion {
                Motion::Squish => match s {
                    0 => 0.95 - 0.1 * big,
                    1 => 0.95,
                    2 => 0.85 + 0.1 * big,
                    _ => 0.75 + 0.2 * big,
                },
                Motion::PinchToPower => match s {
                    0 | 1 => 0.95,
                    2 => 0.7 + 0.2 * big,
                    _ => 0.45 + 0.35 * big,
                },
            };
            let touches = chance(rng, p_touch);
            let contact_phi = phi;
            phi += wrap(len) * 0.5;
            if !touches {
                continue;
            }
            let geom = hand.fingers[f][s];
            let surface = local_surface(&body, rng, contact_phi, x_c, axis_tilt);
            let soft = object.material.conform;
            let force = match motion {
                // The finger stops earlier on a larger object, so the position error, and with
                // it the force, grows with the size; a soft object gives way.
                Motion::Squish => {
                    let size = (r / 40.0).clamp(0.6, 1.8).sqrt();
                    1.85 * u(rng, 0.9, 1.1) * grip * size * (1.0 - 0.5 * soft)
                }
                // The operator's base squeeze; the grip that holds the weight is added as the
                // load arrives (grip-load coupling, `TrialPlan::safety_margin`).
                Motion::PinchToPower => u(rng, 0.45, 0.9) * grip * (1.0 - 0.3 * soft),
            };
            let onset = match motion {
                Motion::Squish => u(rng, 0.2, 0.9),
                Motion::PinchToPower => 0.0,
            };
            contacts.push(ContactPlan {
                geom,
                surface,
                force,
                onset,
                ramp: u(rng, 0.2, 0.45),
                rub_amp: u(rng, 2.0, 5.0),
                rub_phase: u(rng, 0.0, TAU),
                roll: gauss(rng, 5.0),
            });
        }
    }
    clamp_joints(&mut closed, limits);
    clamp_joints(&mut open, limits);
    clamp_joints(&mut pinch, limits);

    let (duration_s, t_close, t_still, t_contact, t_lift, t_power, t_hold) = match motion {
        Motion::Squish => {
            let steps = rng.random_range(275..330) as f32;
            let d = steps / 30.0;
            (
                d,
                u(rng, 0.9, 1.5),
                d - u(rng, 0.4, 0.9),
                0.0,
                0.0,
                0.0,
                0.0,
            )
        }
        Motion::PinchToPower => {
            let tc = u(rng, 2.0, 6.0);
            let tl = tc + u(rng, 0.5, 1.3);
            let tp = tl + u(rng, 1.2, 2.8);
            let th = (tp + u(rng, 1.5, 3.0)).min(15.5);
            (17.0, 0.0, 0.0, tc, tl, tp, th)
        }
    };
    // Property trials: contact on the tips first, the other segments join in the transition.
    if motion == Motion::PinchToPower {
        for c in &mut contacts {
            let seg = hand.patches[c.geom].segment;
            c.onset = if seg == 0 {
                t_contact + u(rng, 0.0, 0.25)
            } else {
                t_power + (t_hold - t_power) * (0.15 + 0.25 * seg as f32) + u(rng, -0.2, 0.2)
            };
        }
    }
    TrialPlan {
        motion,
        duration_s,
        contacts,
        object: object.clone(),
        closed,
        open,
        pinch,
        t_close,
        t_still,
        rub_hz,
        t_contact,
        t_lift,
        t_power,
        t_hold,
        grip,
        // Drawn last, and only for property trials: recognition trials keep their streams.
        safety_margin: match motion {
            Motion::PinchToPower => u(rng, 1.25, 1.8),
            Motion::Squish => 1.0,
        },
    }
}

fn smoothstep(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

impl TrialPlan {
    /// Stretches or cuts the trial to `duration_s`, keeping the final still hold.
    pub fn set_duration(&mut self, duration_s: f32) {
        let hold = self.duration_s - self.t_still;
        self.duration_s = duration_s;
        if self.motion == Motion::Squish {
            self.t_still = (duration_s - hold).max(self.t_close);
        }
    }

    pub fn initial_state(&self) -> TrialState {
        TrialState {
            slide: vec![(0.0, 0.0); self.contacts.len()],
            slipped_at: vec![f32::NEG_INFINITY; self.contacts.len()],
        }
    }

    /// How far the hand is into its motion at `t` (0 before it moves, 1 when still).
    fn activity(&self, t: f32) -> f32 {
        match self.motion {
            Motion::Squish => {
                smoothstep((t - self.t_close) / 0.4) * (1.0 - smoothstep((t - self.t_still) / 0.3))
            }
            Motion::PinchToPower => {
                smoothstep((t - self.t_contact + 1.5) / 1.5)
                    * (1.0 - smoothstep((t - self.t_hold) / 0.3))
            }
        }
    }

    /// Joint angles at `t`.
    pub fn joints(&self, t: f32, rng: &mut ChaCha8Rng) -> Vec<f32> {
        let n = self.closed.len();
        let mut q = vec![0.0; n];
        match self.motion {
            Motion::Squish => {
                let c = smoothstep(t / self.t_close);
                let a = self.activity(t);
                for (i, qi) in q.iter_mut().enumerate() {
                    *qi = self.open[i] + (self.closed[i] - self.open[i]) * c;
                    let f = i / 4;
                    let w = TAU * self.rub_hz * t + f as f32 * 1.3;
                    if i % 4 == 0 {
                        *qi += a * 0.09 * w.sin();
                    } else {
                        *qi += a * 0.025 * (w + i as f32).sin();
                    }
                }
            }
            Motion::PinchToPower => {
                let to_pinch = smoothstep((t - (self.t_contact - 1.5)) / 1.5);
                let to_power =
                    smoothstep((t - self.t_power) / (self.t_hold - self.t_power).max(0.2));
                for (i, qi) in q.iter_mut().enumerate() {
                    let pinch = self.open[i] + (self.pinch[i] - self.open[i]) * to_pinch;
                    *qi = pinch + (self.closed[i] - pinch) * to_power;
                }
            }
        }
        for v in &mut q {
            *v += gauss(rng, 0.0015);
        }
        q
    }

    /// Forces on every taxel at `t`.
    pub fn forces(
        &self,
        t: f32,
        dt: f32,
        hand: &HandGeom,
        fields: &[PatchField],
        state: &mut TrialState,
    ) -> Vec<Vec<[f32; 3]>> {
        let mut out: Vec<Vec<[f32; 3]>> = hand
            .patches
            .iter()
            .map(|p| vec![[0.0f32; 3]; p.taxels.len()])
            .collect();
        let material = self.object.material;
        let activity = self.activity(t);
        // Engagement of each contact, and the weight shared by the engaged ones.
        let engaged: Vec<f32> = self
            .contacts
            .iter()
            .map(|c| smoothstep((t - c.onset) / c.ramp))
            .collect();
        let total: f32 = self
            .contacts
            .iter()
            .zip(&engaged)
            .map(|(c, e)| c.force * e)
            .sum::<f32>()
            .max(1e-6);
        let lifted = match self.motion {
            Motion::Squish => 1.0,
            Motion::PinchToPower => smoothstep((t - self.t_lift) / 0.5),
        };
        let weight = self.object.mass_g * GRAVITY * lifted;

        for (ci, c) in self.contacts.iter().enumerate() {
            let e = engaged[ci];
            if e <= 0.0 {
                continue;
            }
            let geom = &hand.patches[c.geom];
            let field = &fields[c.geom];
            // Grip reflex: after a slip the operator squeezes harder for a while.
            let reflex = if t - state.slipped_at[ci] < 1.5 {
                1.35
            } else {
                1.0
            };
            let modulation = match self.motion {
                Motion::Squish => {
                    1.0 + 0.18 * activity * (TAU * self.rub_hz * t + c.rub_phase * 0.5).sin()
                }
                Motion::PinchToPower => 1.0,
            };
            let share = weight * c.force * e / total;
            let normal = match self.motion {
                Motion::Squish => c.force * e * modulation * reflex,
                Motion::PinchToPower => {
                    (c.force * e + self.safety_margin * share / material.mu.max(0.05)) * reflex
                }
            };
            // Soft objects conform more the longer they are held, and sink in.
            let held = (t - c.onset).max(0.0);
            let conform = material.conform * (1.0 - (-held / material.creep_s).exp()).max(0.25);
            let k = K_AREA * (1.0 - 0.6 * material.conform);

            // Tangential demand: rubbing (stick-slip along u) and weight (along v).
            let mut slide = state.slide[ci];
            let limit = material.mu * normal;
            let (tu, tv);
            match self.motion {
                Motion::Squish => {
                    let d = c.rub_amp * activity * (TAU * self.rub_hz * t + c.rub_phase).sin();
                    let demand = K_SHEAR * (d - slide.0);
                    if demand.abs() > limit {
                        slide.0 = d - demand.signum() * limit / K_SHEAR;
                        tu = demand.signum() * limit;
                    } else {
                        tu = demand;
                    }
                    tv = weight * c.force * e / total * 0.3;
                }
                Motion::PinchToPower => {
                    if share > limit {
                        // Slipping: the surface slides down over the patch.
                        slide.1 += (share - limit).min(2.0) * 2.0 * dt;
                        state.slipped_at[ci] = t;
                        tv = limit;
                    } else {
                        tv = share;
                    }
                    tu = 0.15 * share * (t * 1.7 + c.rub_phase).sin();
                    slide.0 = 0.0;
                    slide.1 = slide.1.min(12.0);
                }
            }
            state.slide[ci] = slide;
            let roll = match self.motion {
                Motion::PinchToPower => {
                    c.roll * smoothstep((t - self.t_power) / (self.t_hold - self.t_power).max(0.2))
                }
                Motion::Squish => 0.0,
            };
            let effective_slide = (slide.0, slide.1 + roll);

            // Gaps over the grid, softened by conformity; solve the indentation for `normal`.
            let gaps: Vec<f32> = field
                .points
                .iter()
                .map(|&(pu, pv, dome)| {
                    (c.surface.gap(pu, pv, effective_slide) + dome) * (1.0 - conform)
                })
                .collect();
            let area = GRID * GRID;
            let force_at = |delta: f32| -> f32 {
                gaps.iter()
                    .map(|g| {
                        let x = (delta - g).max(0.0);
                        k * area * x * x.sqrt()
                    })
                    .sum()
            };
            let gmin = gaps.iter().copied().fold(f32::MAX, f32::min);
            let (mut lo, mut hi) = (gmin, gmin + 12.0);
            for _ in 0..22 {
                let mid = 0.5 * (lo + hi);
                if force_at(mid) < normal {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let delta = 0.5 * (lo + hi);
            let taxels = &mut out[c.geom];
            let mut total_p = 0.0;
            for (gi, g) in gaps.iter().enumerate() {
                let x = (delta - g).max(0.0);
                if x <= 0.0 {
                    continue;
                }
                let p = k * area * x * x.sqrt();
                total_p += p;
                for &(tk, w) in &field.weights[gi] {
                    taxels[tk as usize][2] += p * w;
                }
            }
            if total_p <= 0.0 {
                continue;
            }
            for (tk, f) in taxels.iter_mut().enumerate() {
                let share = f[2] / total_p;
                f[0] += tu * share;
                f[1] += tv * share;
                // A tilted fingertip taxel sees part of the normal force as shear.
                let tg = geom.taxels[tk];
                f[0] += f[2] * tg.tilt_u.sin() * 0.6;
                f[1] += f[2] * tg.tilt_v.sin() * 0.6;
            }
        }
        out
    }
}

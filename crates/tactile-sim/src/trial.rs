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

use crate::hand::{HandGeom, PatchGeom, FINGER_OFFSETS, FINGER_SEGMENTS, THUMB_SEGMENTS};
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

/// What a trial's grasp draws before the fingers close.
struct Grasp {
    motion: Motion,
    /// Radius (mm) the fingers wrap around, after squeezing.
    r: f32,
    /// Grasp force scale (`TrialPlan::grip`).
    grip: f32,
    /// Roll of the object about its axis, rad.
    roll: f32,
    /// Where along the object the hand closed, mm.
    x0: f32,
}

/// When the phases of a trial start, s (`TrialPlan`'s times).
struct Timeline {
    duration_s: f32,
    t_close: f32,
    t_still: f32,
    t_contact: f32,
    t_lift: f32,
    t_power: f32,
    t_hold: f32,
}

/// Wrap angle (rad) of a segment of length `len` around a cylinder of radius `r` (+ skin).
fn wrap_angle(len: f32, r: f32) -> f32 {
    2.0 * (len / (2.0 * (r + 9.0))).atan()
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
    // Property grasps are teleoperated: the operator's grip varies from trial to trial, and
    // a soft object gives way the more, the harder it is squeezed.
    let grip = match motion {
        Motion::Squish => u(rng, 0.95, 1.05),
        Motion::PinchToPower => u(rng, 0.8, 1.25),
    };
    let squeeze = match motion {
        Motion::Squish => 1.0 - 0.15 * object.material.conform,
        Motion::PinchToPower => 1.0 - 0.15 * object.material.conform * grip,
    };
    let r = body.grasp_radius() * squeeze;
    let nf = hand.fingers.len();
    let roll = u(rng, 0.0, TAU);
    let x0 = gauss(rng, 16.0);
    let grasp = Grasp {
        motion,
        r,
        grip,
        roll,
        x0,
    };
    let mut contacts = Vec::new();
    let rub_hz = u(rng, 0.6, 1.2);
    let reaches = reaching_fingers(&body, hand, x0, rng);

    let mut closed = vec![0.0f32; nf * 4];
    let mut open = vec![0.0f32; nf * 4];
    let mut pinch = vec![0.0f32; nf * 4];
    for f in 0..nf {
        let [c, o, p] = finger_joints(&body, hand, &grasp, f, reaches[f], rng);
        closed[f * 4..f * 4 + 4].copy_from_slice(&c);
        open[f * 4..f * 4 + 4].copy_from_slice(&o);
        pinch[f * 4..f * 4 + 4].copy_from_slice(&p);
        if reaches[f] {
            finger_contacts(object, hand, &grasp, f, rng, &mut contacts);
        }
    }
    clamp_joints(&mut closed, limits);
    clamp_joints(&mut open, limits);
    clamp_joints(&mut pinch, limits);

    let times = timeline(motion, rng);
    // Property trials: contact on the tips first, the other segments join in the transition.
    if motion == Motion::PinchToPower {
        stagger_onsets(&mut contacts, hand, &times, rng);
    }
    TrialPlan {
        motion,
        duration_s: times.duration_s,
        contacts,
        object: object.clone(),
        closed,
        open,
        pinch,
        t_close: times.t_close,
        t_still: times.t_still,
        rub_hz,
        t_contact: times.t_contact,
        t_lift: times.t_lift,
        t_power: times.t_power,
        t_hold: times.t_hold,
        grip,
        // Drawn last, and only for property trials: recognition trials keep their streams.
        safety_margin: match motion {
            Motion::PinchToPower => u(rng, 1.25, 1.8),
            Motion::Squish => 1.0,
        },
    }
}

/// Which fingers reach the object, given where along it the hand closed (`x0`, mm). The
/// thumb always does, and so does at least one other finger.
fn reaching_fingers(body: &Body, hand: &HandGeom, x0: f32, rng: &mut ChaCha8Rng) -> Vec<bool> {
    let nf = hand.fingers.len();
    let thumb = hand.thumb;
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
    reaches
}

/// Joint angles of finger `f`: closed on the object, open, and pinching.
fn finger_joints(
    body: &Body,
    hand: &HandGeom,
    grasp: &Grasp,
    f: usize,
    reaches: bool,
    rng: &mut ChaCha8Rng,
) -> [[f32; 4]; 3] {
    let thumb = hand.thumb;
    let r = grasp.r;
    let segs = if f == thumb {
        THUMB_SEGMENTS
    } else {
        FINGER_SEGMENTS
    };
    let wrap = |len: f32| wrap_angle(len, r);
    // Joint scatter between trials: small for the repeatable position controller, large
    // for the teleoperating hand in the data glove.
    let noise = match grasp.motion {
        Motion::Squish => 0.008,
        Motion::PinchToPower => 0.05,
    };
    let j0 = if f == thumb {
        1.05 + gauss(rng, 0.08)
    } else {
        gauss(rng, 0.05) + (f as f32 - 1.0) * 0.05
    };
    let extra = if reaches { 0.0 } else { 0.45 };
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
    let closed = [j0, j1, j2, j3];
    let open = [
        j0 * 0.5,
        0.05 + gauss(rng, 0.03),
        0.05 + gauss(rng, 0.03),
        0.05 + gauss(rng, 0.03),
    ];
    let pinch = [j0, j1 * 0.55, j2 * 0.5, j3 * 1.1];
    [closed, open, pinch]
}

/// The contacts of finger `f` (which reaches the object): the segments that touch, tip (0)
/// to palm (3), and how each presses.
fn finger_contacts(
    object: &ObjectSpec,
    hand: &HandGeom,
    grasp: &Grasp,
    f: usize,
    rng: &mut ChaCha8Rng,
    contacts: &mut Vec<ContactPlan>,
) {
    let thumb = hand.thumb;
    let r = grasp.r;
    let segs = if f == thumb {
        THUMB_SEGMENTS
    } else {
        FINGER_SEGMENTS
    };
    let wrap = |len: f32| wrap_angle(len, r);
    let n_seg = hand.fingers[f].len();
    let axis_tilt = gauss(rng, 0.35);
    let x_c = if f == thumb {
        -grasp.x0 * 0.6
    } else {
        FINGER_OFFSETS.get(f).copied().unwrap_or(0.0) - grasp.x0
    };
    let mut phi = if f == thumb {
        grasp.roll + PI
    } else {
        grasp.roll
    };
    for s in (0..n_seg).rev() {
        let len = segs[s.min(3)];
        phi += wrap(len) * 0.5;
        let touches = chance(rng, touch_probability(grasp.motion, s, r));
        let contact_phi = phi;
        phi += wrap(len) * 0.5;
        if !touches {
            continue;
        }
        let geom = hand.fingers[f][s];
        let surface = local_surface(&object.body, rng, contact_phi, x_c, axis_tilt);
        let force = contact_force(object, grasp, rng);
        let onset = match grasp.motion {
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

/// How likely segment `s` (tip 0 to palm 3) touches an object of grasp radius `r`. Which
/// segments touch depends on the grasp far more than on the object: the size only tilts
/// the odds.
fn touch_probability(motion: Motion, s: usize, r: f32) -> f32 {
    let big = ((r - 25.0) / 35.0).clamp(0.0, 1.0);
    match motion {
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
    }
}

/// Normal force (N) of a fully engaged contact.
fn contact_force(object: &ObjectSpec, grasp: &Grasp, rng: &mut ChaCha8Rng) -> f32 {
    let soft = object.material.conform;
    match grasp.motion {
        // The finger stops earlier on a larger object, so the position error, and with
        // it the force, grows with the size; a soft object gives way.
        Motion::Squish => {
            let size = (grasp.r / 40.0).clamp(0.6, 1.8).sqrt();
            1.85 * u(rng, 0.9, 1.1) * grasp.grip * size * (1.0 - 0.5 * soft)
        }
        // The operator's base squeeze; the grip that holds the weight is added as the
        // load arrives (grip-load coupling, `TrialPlan::safety_margin`).
        Motion::PinchToPower => u(rng, 0.45, 0.9) * grasp.grip * (1.0 - 0.3 * soft),
    }
}

/// Draws the trial's length and the times of its phases.
fn timeline(motion: Motion, rng: &mut ChaCha8Rng) -> Timeline {
    match motion {
        Motion::Squish => {
            let steps = rng.random_range(275..330) as f32;
            let d = steps / 30.0;
            let t_close = u(rng, 0.9, 1.5);
            let t_still = d - u(rng, 0.4, 0.9);
            Timeline {
                duration_s: d,
                t_close,
                t_still,
                t_contact: 0.0,
                t_lift: 0.0,
                t_power: 0.0,
                t_hold: 0.0,
            }
        }
        Motion::PinchToPower => {
            let tc = u(rng, 2.0, 6.0);
            let tl = tc + u(rng, 0.5, 1.3);
            let tp = tl + u(rng, 1.2, 2.8);
            let th = (tp + u(rng, 1.5, 3.0)).min(15.5);
            Timeline {
                duration_s: 17.0,
                t_close: 0.0,
                t_still: 0.0,
                t_contact: tc,
                t_lift: tl,
                t_power: tp,
                t_hold: th,
            }
        }
    }
}

/// Property trials: the tips touch at contact, the other segments join during the
/// transition to the power grasp, palm segments last.
fn stagger_onsets(
    contacts: &mut [ContactPlan],
    hand: &HandGeom,
    times: &Timeline,
    rng: &mut ChaCha8Rng,
) {
    for c in contacts {
        let seg = hand.patches[c.geom].segment;
        c.onset = if seg == 0 {
            times.t_contact + u(rng, 0.0, 0.25)
        } else {
            times.t_power
                + (times.t_hold - times.t_power) * (0.15 + 0.25 * seg as f32)
                + u(rng, -0.2, 0.2)
        };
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
        let now = self.instant(t, dt);
        for (ci, c) in self.contacts.iter().enumerate() {
            if now.engaged[ci] <= 0.0 {
                continue;
            }
            let geom = &hand.patches[c.geom];
            self.press(ci, &now, geom, &fields[c.geom], state, &mut out[c.geom]);
        }
        out
    }

    /// The motion's activity, each contact's engagement and the weight they share at `t`.
    fn instant(&self, t: f32, dt: f32) -> Moment {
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
        Moment {
            t,
            dt,
            activity,
            engaged,
            total,
            weight,
        }
    }

    /// Adds the forces of engaged contact `ci` to its patch's taxels.
    fn press(
        &self,
        ci: usize,
        now: &Moment,
        geom: &PatchGeom,
        field: &PatchField,
        state: &mut TrialState,
        taxels: &mut [[f32; 3]],
    ) {
        let c = &self.contacts[ci];
        let (t, e) = (now.t, now.engaged[ci]);
        let material = self.object.material;
        // Grip reflex: after a slip the operator squeezes harder for a while.
        let reflex = if t - state.slipped_at[ci] < 1.5 {
            1.35
        } else {
            1.0
        };
        let modulation = match self.motion {
            Motion::Squish => {
                1.0 + 0.18 * now.activity * (TAU * self.rub_hz * t + c.rub_phase * 0.5).sin()
            }
            Motion::PinchToPower => 1.0,
        };
        let share = now.weight * c.force * e / now.total;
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

        let (shear, slide) = self.shear(ci, now, share, normal, state);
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
        let delta = indentation(&gaps, k, normal);
        spread(taxels, geom, field, &gaps, k, delta, shear);
    }

    /// Tangential force (N, along u and v) of contact `ci`: rubbing (stick-slip along u) and
    /// weight (along v). Updates and returns how far the surface has slid over the patch.
    fn shear(
        &self,
        ci: usize,
        now: &Moment,
        share: f32,
        normal: f32,
        state: &mut TrialState,
    ) -> ((f32, f32), (f32, f32)) {
        let c = &self.contacts[ci];
        let (t, e) = (now.t, now.engaged[ci]);
        let mut slide = state.slide[ci];
        let limit = self.object.material.mu * normal;
        let (tu, tv);
        match self.motion {
            Motion::Squish => {
                let d = c.rub_amp * now.activity * (TAU * self.rub_hz * t + c.rub_phase).sin();
                let demand = K_SHEAR * (d - slide.0);
                if demand.abs() > limit {
                    slide.0 = d - demand.signum() * limit / K_SHEAR;
                    tu = demand.signum() * limit;
                } else {
                    tu = demand;
                }
                tv = now.weight * c.force * e / now.total * 0.3;
            }
            Motion::PinchToPower => {
                if share > limit {
                    // Slipping: the surface slides down over the patch.
                    slide.1 += (share - limit).min(2.0) * 2.0 * now.dt;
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
        ((tu, tv), slide)
    }
}

/// What every contact shares at one moment of a trial.
struct Moment {
    t: f32,
    dt: f32,
    /// How far the hand is into its motion (`TrialPlan::activity`).
    activity: f32,
    /// Per contact: how far it is engaged, 0 to 1.
    engaged: Vec<f32>,
    /// The engaged contacts' normal forces summed, N (at least 1e-6).
    total: f32,
    /// The object's weight they carry, N.
    weight: f32,
}

/// Pressure (N per grid cell) of the skin pressed `x` mm into the surface.
fn cell_pressure(k: f32, x: f32) -> f32 {
    let area = GRID * GRID;
    k * area * x * x.sqrt()
}

/// The depth `delta` (mm) at which the skin, pressed onto `gaps`, pushes back with `normal`:
/// bisection of the summed cell pressures.
fn indentation(gaps: &[f32], k: f32, normal: f32) -> f32 {
    let force_at = |delta: f32| -> f32 {
        gaps.iter()
            .map(|g| {
                let x = (delta - g).max(0.0);
                cell_pressure(k, x)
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
    0.5 * (lo + hi)
}

/// Spreads the pressure of an indentation `delta` over the patch's taxels (normal force, z),
/// then shares `shear` (u, v) out as the normal force is, and adds the shear a tilted
/// fingertip taxel sees.
fn spread(
    taxels: &mut [[f32; 3]],
    geom: &PatchGeom,
    field: &PatchField,
    gaps: &[f32],
    k: f32,
    delta: f32,
    (tu, tv): (f32, f32),
) {
    let mut total_p = 0.0;
    for (gi, g) in gaps.iter().enumerate() {
        let x = (delta - g).max(0.0);
        if x <= 0.0 {
            continue;
        }
        let p = cell_pressure(k, x);
        total_p += p;
        for &(tk, w) in &field.weights[gi] {
            taxels[tk as usize][2] += p * w;
        }
    }
    if total_p <= 0.0 {
        return;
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

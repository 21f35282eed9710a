//! Property objects drawn at random (`tactile sim --task properties --drawn-objects N`).
//!
//! The 45 catalogue objects give each property class few materials (three masses per
//! heaviness class, one stiffness per softness class, one friction per slipperiness class)
//! and few shapes, so a network trained on them can name the properties by recognising the
//! object. Drawn objects break that link: every object has its own body (a sphere, a box or
//! an elongated body of any profile, sized over the catalogue's range, with or without a
//! texture), its three classes drawn independently and uniformly, and its mass, stiffness and
//! friction drawn anywhere inside its classes' ranges. Shape says nothing about the labels;
//! only the physics does (docs/data.md).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::objects::{Body, Material, ObjectSpec, Profile, PropertyObject, Texture};

/// Mass ranges (g) of the heaviness classes: low < 68 g, medium 77-114 g, high > 136 g,
/// the catalogue's boundaries (objects.rs `MASS`), kept a few grams inside them.
pub const MASS_RANGE: [(f32, f32); 3] = [(18.0, 66.0), (78.0, 112.0), (140.0, 360.0)];
/// Conformity ranges of the softness classes (stiff, surface-deformable, deformable), around
/// the catalogue's 0.03, 0.3 and 0.72.
pub const CONFORM_RANGE: [(f32, f32); 3] = [(0.01, 0.08), (0.22, 0.40), (0.60, 0.80)];
/// Creep time constants (s) of the softness classes, around the catalogue's 2.0, 1.0, 0.6.
pub const CREEP_RANGE: [(f32, f32); 3] = [(1.5, 2.5), (0.8, 1.25), (0.45, 0.8)];
/// Friction ranges of the slipperiness classes (textile or rubber, paper or bumpy, plastic
/// or coated), around the catalogue's 1.0, 0.6 and 0.28.
pub const MU_RANGE: [(f32, f32); 3] = [(0.85, 1.2), (0.5, 0.7), (0.22, 0.34)];

/// The name of drawn object `index` of `seed`: `drawn_SEED_INDEX`.
pub fn drawn_name(seed: u64, index: usize) -> String {
    format!("drawn_{seed}_{index:04}")
}

/// `count` property objects drawn from `seed`. The same seed gives the same objects, and the
/// first `n` objects of a seed do not depend on `count`.
pub fn drawn_property_objects(count: usize, seed: u64) -> Vec<PropertyObject> {
    (0..count)
        .map(|i| {
            // Its own mix rather than the crate's `stream_seed`, and its own `u` rather than
            // the trial's: the bundled property corpus was drawn with these, and changing either
            // would draw other objects.
            let mut rng = ChaCha8Rng::seed_from_u64(
                seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (i as u64).wrapping_add(0x5eed),
            );
            draw_object(drawn_name(seed, i), &mut rng)
        })
        .collect()
}

fn u(rng: &mut ChaCha8Rng, (lo, hi): (f32, f32)) -> f32 {
    lo + (hi - lo) * rng.random::<f32>()
}

/// Uniform in the logarithm: masses spread evenly over their ratio.
fn log_u(rng: &mut ChaCha8Rng, (lo, hi): (f32, f32)) -> f32 {
    (lo.ln() + (hi.ln() - lo.ln()) * rng.random::<f32>()).exp()
}

fn draw_object(name: String, rng: &mut ChaCha8Rng) -> PropertyObject {
    let levels: [u8; 3] = [
        rng.random_range(0..3u8),
        rng.random_range(0..3u8),
        rng.random_range(0..3u8),
    ];
    let [h, s, sl] = levels.map(usize::from);
    let material = Material {
        conform: u(rng, CONFORM_RANGE[s]),
        creep_s: u(rng, CREEP_RANGE[s]),
        mu: u(rng, MU_RANGE[sl]),
    };
    let mass_g = log_u(rng, MASS_RANGE[h]);
    let texture = draw_texture(rng);
    let body = draw_body(rng, texture);
    PropertyObject {
        spec: ObjectSpec {
            name,
            body,
            mass_g,
            material,
        },
        levels,
    }
}

/// A body over the catalogue's range of shapes and sizes (its spheres, boxes and elongated
/// bodies; the flat discs and bowls are recognition objects only).
fn draw_body(rng: &mut ChaCha8Rng, texture: Texture) -> Body {
    match rng.random_range(0..3u8) {
        0 => Body::Sphere {
            r: u(rng, (25.0, 50.0)),
            texture,
        },
        1 => {
            let x = u(rng, (32.0, 75.0));
            let y = u(rng, (20.0, x.min(55.0)));
            let z = u(rng, (10.0, y.min(35.0)));
            Body::Box {
                half: [x, y, z],
                rc: u(rng, (2.0, (0.6 * z).min(14.0))),
                texture,
            }
        }
        _ => {
            let profile = match rng.random_range(0..3u8) {
                0 => Profile::Circle {
                    r: u(rng, (20.0, 42.0)),
                },
                1 => {
                    let a = u(rng, (18.0, 42.0));
                    Profile::Oval {
                        a,
                        b: a * u(rng, (0.55, 0.95)),
                    }
                }
                _ => {
                    let a = u(rng, (20.0, 42.0));
                    let b = a * u(rng, (0.6, 1.0));
                    Profile::RoundedRect {
                        a,
                        b,
                        rc: u(rng, (3.0, 0.5 * b)),
                    }
                }
            };
            let waist = if rng.random::<f32>() < 0.2 {
                u(rng, (2.0, 6.0))
            } else {
                0.0
            };
            Body::Elongated {
                profile,
                length: u(rng, (90.0, 210.0)),
                waist,
                texture,
            }
        }
    }
}

/// No texture half the time, else one of the catalogue's property-object textures.
fn draw_texture(rng: &mut ChaCha8Rng) -> Texture {
    match rng.random_range(0..8u8) {
        0..=3 => Texture::None,
        4 => Texture::Ridges {
            spacing: u(rng, (6.0, 14.0)),
            amp: u(rng, (0.4, 1.0)),
            width: 2.0,
            across: rng.random::<bool>(),
        },
        5 => Texture::Bumps {
            spacing: u(rng, (4.0, 18.0)),
            amp: u(rng, (0.3, 3.0)),
        },
        6 => Texture::Lumps {
            size: u(rng, (8.0, 16.0)),
            amp: u(rng, (1.0, 2.5)),
        },
        _ => Texture::Seam {
            amp: u(rng, (0.5, 1.0)),
            width: 2.0,
            curvature: u(rng, (0.02, 0.08)),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drawn_objects_are_seeded_and_prefix_stable() {
        let a = drawn_property_objects(40, 7);
        assert_eq!(a, drawn_property_objects(40, 7));
        assert_eq!(a[..10], drawn_property_objects(10, 7)[..]);
        assert_ne!(a, drawn_property_objects(40, 8));
        assert_eq!(a[3].spec.name, "drawn_7_0003");
    }

    #[test]
    fn materials_fall_inside_their_classes() {
        let objs = drawn_property_objects(600, 1);
        let within = |v: f32, (lo, hi): (f32, f32)| (lo..=hi).contains(&v);
        let mut per_class = [[0usize; 3]; 3];
        let mut kinds = [0usize; 3];
        for o in &objs {
            let [h, s, sl] = o.levels.map(usize::from);
            let m = &o.spec.material;
            assert!(within(o.spec.mass_g, MASS_RANGE[h]), "{}", o.spec.name);
            assert!(within(m.conform, CONFORM_RANGE[s]), "{}", o.spec.name);
            assert!(within(m.creep_s, CREEP_RANGE[s]), "{}", o.spec.name);
            assert!(within(m.mu, MU_RANGE[sl]), "{}", o.spec.name);
            for (g, &level) in o.levels.iter().enumerate() {
                per_class[g][usize::from(level)] += 1;
            }
            // Within the catalogue's envelope: the hand can close around it.
            let r = o.spec.body.grasp_radius();
            assert!(
                (10.0..60.0).contains(&r),
                "{}: grasp radius {r}",
                o.spec.name
            );
            assert!(o.spec.body.width_across_hand() <= 220.0, "{}", o.spec.name);
            kinds[match o.spec.body {
                Body::Sphere { .. } => 0,
                Body::Box { .. } => 1,
                _ => 2,
            }] += 1;
        }
        // Uniform classes and bodies: each of three about 200 of 600.
        for g in per_class {
            for n in g {
                assert!((150..250).contains(&n), "{per_class:?}");
            }
        }
        for n in kinds {
            assert!((150..250).contains(&n), "{kinds:?}");
        }
    }

    #[test]
    fn the_class_ranges_hold_the_catalogue_materials_and_do_not_overlap() {
        for o in crate::objects::property_objects().unwrap() {
            let [h, s, sl] = o.levels.map(usize::from);
            let m = &o.spec.material;
            let within = |v: f32, (lo, hi): (f32, f32)| (lo..=hi).contains(&v);
            assert!(within(m.conform, CONFORM_RANGE[s]), "{}", o.spec.name);
            assert!(within(m.creep_s, CREEP_RANGE[s]), "{}", o.spec.name);
            assert!(within(m.mu, MU_RANGE[sl]), "{}", o.spec.name);
            // The catalogue's masses sit inside the heaviness boundaries the ranges keep.
            let (lo, hi) = MASS_RANGE[h];
            assert!(
                o.spec.mass_g >= lo && o.spec.mass_g <= hi,
                "{}",
                o.spec.name
            );
        }
        for ranges in [MASS_RANGE, CONFORM_RANGE, MU_RANGE] {
            let mut r = ranges.to_vec();
            r.sort_by(|a, b| a.0.total_cmp(&b.0));
            for w in r.windows(2) {
                assert!(w[0].1 < w[1].0, "{ranges:?}");
            }
        }
    }
}

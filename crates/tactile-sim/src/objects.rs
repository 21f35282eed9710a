//! The simulated objects: the 20 recognition objects of the paper's Fig. 3(a) and 45
//! property objects covering every heaviness, softness and slipperiness class.
//!
//! Sizes are in millimetres, masses in grams. What an object feels like comes from its body
//! (overall shape and size, which decide which patches touch and how far the fingers close)
//! and from the local shape of its surface where a patch meets it (a face, an edge, a corner,
//! a curved side, a waist, ridges, bumps), plus its material.

/// A 2-D cross-section of an elongated body, grasped from the side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Profile {
    Circle {
        r: f32,
    },
    /// A rectangle of half-widths `a`, `b` with corners rounded to radius `rc`.
    RoundedRect {
        a: f32,
        b: f32,
        rc: f32,
    },
    /// An ellipse of half-axes `a`, `b`.
    Oval {
        a: f32,
        b: f32,
    },
}

impl Profile {
    /// The largest half-width: how far the fingers must open.
    pub fn radius(&self) -> f32 {
        match *self {
            Profile::Circle { r } => r,
            Profile::RoundedRect { a, b, .. } => a.max(b) * 1.05,
            Profile::Oval { a, b } => a.max(b),
        }
    }

    /// Points on the profile, counter-clockwise.
    pub fn points(&self, n: usize) -> Vec<(f32, f32)> {
        (0..n)
            .map(|i| {
                let t = i as f32 / n as f32 * std::f32::consts::TAU;
                match *self {
                    Profile::Circle { r } => (r * t.cos(), r * t.sin()),
                    Profile::Oval { a, b } => (a * t.cos(), b * t.sin()),
                    Profile::RoundedRect { a, b, rc } => {
                        // A superellipse-free construction: the rounded rectangle as the
                        // Minkowski sum of an inner rectangle and a circle of radius rc.
                        let (c, s) = (t.cos(), t.sin());
                        let ia = (a - rc).max(0.0);
                        let ib = (b - rc).max(0.0);
                        (ia * c.signum() + rc * c, ib * s.signum() + rc * s)
                    }
                }
            })
            .collect()
    }
}

/// Small-scale relief on a surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Texture {
    None,
    /// Parallel ridges (`amp` > 0) or grooves (`amp` < 0), `spacing` apart, `width` wide;
    /// `across` = true runs them across the body's long axis (a ribbed can).
    Ridges {
        spacing: f32,
        amp: f32,
        width: f32,
        across: bool,
    },
    /// Round bumps on a square grid.
    Bumps {
        spacing: f32,
        amp: f32,
    },
    /// A raised seam line curving over the surface (a baseball's stitching).
    Seam {
        amp: f32,
        width: f32,
        curvature: f32,
    },
    /// Hard small cubes under a film (a pack of dice): square plateaus with sharp edges.
    Cubes {
        size: f32,
        amp: f32,
    },
    /// Irregular soft lumps (a bag of snacks).
    Lumps {
        size: f32,
        amp: f32,
    },
}

/// The overall body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Body {
    /// Grasped from the side near its centre: the palm faces the long side.
    Elongated {
        profile: Profile,
        length: f32,
        /// Depth of a waist in the middle (mm), 0 for none.
        waist: f32,
        texture: Texture,
    },
    Sphere {
        r: f32,
        texture: Texture,
    },
    /// A box of half-extents with edges rounded to `rc`.
    Box {
        half: [f32; 3],
        rc: f32,
        texture: Texture,
    },
    /// A short cylinder (a tuna can): flat faces with a rim, or the curved side.
    Disc {
        r: f32,
        h: f32,
    },
    /// A bowl: outer spherical surface of radius `r`, and a thin rim.
    Bowl {
        r: f32,
    },
}

impl Body {
    pub fn is_elongated(&self) -> bool {
        matches!(self, Body::Elongated { .. })
    }

    /// Radius of the part the fingers close around.
    pub fn grasp_radius(&self) -> f32 {
        match *self {
            Body::Elongated { profile, .. } => profile.radius(),
            Body::Sphere { r, .. } => r,
            Body::Box { half, .. } => {
                let mut h = half;
                h.sort_by(f32::total_cmp);
                (h[0] + h[1]) * 0.5
            }
            Body::Disc { r, h } => (r + h * 0.5) * 0.5,
            Body::Bowl { r } => r * 0.8,
        }
    }

    /// Extent across the hand (along the fingers' row), which decides how many fingers reach.
    pub fn width_across_hand(&self) -> f32 {
        match *self {
            Body::Elongated { length, .. } => length,
            Body::Sphere { r, .. } => 2.0 * r,
            Body::Box { half, .. } => 2.0 * half[0].max(half[1]).max(half[2]),
            Body::Disc { r, .. } => 2.0 * r,
            Body::Bowl { r } => 2.0 * r,
        }
    }
}

/// What the object is made of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// How far the surface conforms to a pressing patch, 0 (stiff) to 0.85 (very soft).
    pub conform: f32,
    /// Time constant of creep for soft objects, seconds.
    pub creep_s: f32,
    /// Coulomb friction coefficient against the skin.
    pub mu: f32,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ObjectSpec {
    pub name: &'static str,
    pub body: Body,
    pub mass_g: f32,
    pub material: Material,
}

const fn mat(conform: f32, creep_s: f32, mu: f32) -> Material {
    Material {
        conform,
        creep_s,
        mu,
    }
}

const NONE: Texture = Texture::None;

/// The 20 recognition objects of the paper's Fig. 3(a), in its order.
#[rustfmt::skip]
pub fn recognition_objects() -> Vec<ObjectSpec> {
    use Body::*;
    use Profile::*;
    use Texture::{Bumps, Cubes, Lumps, Ridges, Seam};
    let side = |profile, length, waist, texture| Elongated { profile, length, waist, texture };
    let o = |name, body, mass_g, material| ObjectSpec { name, body, mass_g, material };
    vec![
        // Empty plastic bottles: thin walls that give under the fingers.
        o("bottle_l_spheric", side(Circle { r: 45.0 }, 220.0, 0.0, NONE), 62.0, mat(0.3, 1.2, 0.45)),
        o("bottle_l_cornered", side(RoundedRect { a: 42.0, b: 42.0, rc: 9.0 }, 220.0, 0.0, NONE), 64.0, mat(0.3, 1.2, 0.45)),
        o("bottle_s_spheric", side(Circle { r: 27.0 }, 150.0, 0.0, NONE), 24.0, mat(0.18, 1.0, 0.45)),
        o("bottle_s_cornered", side(RoundedRect { a: 26.0, b: 26.0, rc: 6.0 }, 150.0, 0.0, NONE), 25.0, mat(0.18, 1.0, 0.45)),
        o("bottle_m_spheric", side(Circle { r: 33.0 }, 190.0, 0.0, NONE), 40.0, mat(0.16, 1.1, 0.45)),
        o("bottle_m_waisted", side(Circle { r: 33.0 }, 190.0, 7.0, NONE), 41.0, mat(0.16, 1.1, 0.45)),
        // Cardboard and metal tubes: stiff; the Pringles tube has fine grooves along it.
        o("powder_can", side(Circle { r: 60.0 }, 125.0, 0.0, NONE), 180.0, mat(0.1, 1.5, 0.6)),
        o("pringles", side(Circle { r: 37.0 }, 230.0, 0.0, Ridges { spacing: 9.0, amp: -0.9, width: 2.0, across: false }), 190.0, mat(0.03, 2.0, 0.7)),
        // A rubber hand: finger-like ridges across its length.
        o("hand_model", side(Oval { a: 42.0, b: 22.0 }, 180.0, 0.0, Ridges { spacing: 19.0, amp: 3.0, width: 8.0, across: true }), 120.0, mat(0.3, 0.8, 0.9)),
        // Packs: a film over loose content.
        o("styrofoam_dice_pack", Box { half: [45.0, 30.0, 25.0], rc: 4.0, texture: Cubes { size: 15.0, amp: 1.2 } }, 20.0, mat(0.6, 0.6, 0.8)),
        o("snack_pack", Box { half: [70.0, 50.0, 25.0], rc: 12.0, texture: Lumps { size: 14.0, amp: 3.0 } }, 45.0, mat(0.7, 0.7, 0.35)),
        o("solid_dice_pack", Box { half: [40.0, 28.0, 22.0], rc: 4.0, texture: Cubes { size: 9.0, amp: 2.2 } }, 160.0, mat(0.04, 1.5, 0.4)),
        // Metal cans.
        o("tuna_can", Disc { r: 43.0, h: 36.0 }, 170.0, mat(0.02, 2.0, 0.35)),
        o("large_can", side(Circle { r: 52.0 }, 150.0, 0.0, Ridges { spacing: 12.0, amp: -2.0, width: 5.0, across: true }), 400.0, mat(0.02, 2.0, 0.35)),
        o("spam_can", Box { half: [50.0, 28.0, 40.0], rc: 8.0, texture: NONE }, 340.0, mat(0.02, 2.0, 0.35)),
        o("bowl", Bowl { r: 62.0 }, 110.0, mat(0.03, 2.0, 0.4)),
        o("clipper", Box { half: [75.0, 20.0, 14.0], rc: 5.0, texture: Bumps { spacing: 6.0, amp: 0.4 } }, 130.0, mat(0.05, 1.5, 0.5)),
        o("baseball", Sphere { r: 37.0, texture: Seam { amp: 0.9, width: 2.0, curvature: 0.05 } }, 145.0, mat(0.05, 1.5, 0.8)),
        o("soccer_ball", Sphere { r: 70.0, texture: Ridges { spacing: 38.0, amp: -1.2, width: 3.0, across: true } }, 160.0, mat(0.35, 0.9, 0.75)),
        o("spray_bottle", side(Oval { a: 32.0, b: 24.0 }, 200.0, 3.0, NONE), 90.0, mat(0.12, 1.2, 0.3)),
    ]
}

/// Property classes of an object: heaviness, softness, slipperiness as 0 low, 1 medium,
/// 2 high.
#[derive(Debug, Clone, PartialEq)]
pub struct PropertyObject {
    pub spec: ObjectSpec,
    pub levels: [u8; 3],
}

/// Masses (g) that fall in each heaviness class (low < 68 g, medium 77-114 g, high > 136 g).
const MASS: [[f32; 3]; 3] = [
    [25.0, 45.0, 62.0],
    [80.0, 95.0, 110.0],
    [150.0, 220.0, 320.0],
];
/// Material for each softness class (stiff, surface-deformable, deformable).
const SOFT: [(f32, f32); 3] = [(0.03, 2.0), (0.3, 1.0), (0.72, 0.6)];
/// Friction for each slipperiness class (textile/rubber, paper/bumpy, plastic/coated).
const MU: [f32; 3] = [1.0, 0.6, 0.28];

/// The 45 property objects. Every class of every property has several objects of several
/// shapes; the names say what each stands for.
pub fn property_objects() -> Vec<PropertyObject> {
    use Body::*;
    use Profile::*;
    // (name, body, heaviness, softness, slipperiness, mass variant)
    let list: [(&'static str, Body, u8, u8, u8, usize); 45] = [
        (
            "plastic_apple",
            Sphere {
                r: 38.0,
                texture: NONE,
            },
            0,
            0,
            2,
            1,
        ),
        (
            "plastic_lemon",
            Sphere {
                r: 30.0,
                texture: NONE,
            },
            0,
            0,
            2,
            0,
        ),
        (
            "plastic_banana",
            Elongated {
                profile: Oval { a: 18.0, b: 15.0 },
                length: 170.0,
                waist: 0.0,
                texture: NONE,
            },
            0,
            0,
            2,
            0,
        ),
        (
            "empty_paper_cup",
            Elongated {
                profile: Circle { r: 38.0 },
                length: 95.0,
                waist: 0.0,
                texture: NONE,
            },
            0,
            1,
            1,
            0,
        ),
        (
            "sponge",
            Box {
                half: [45.0, 30.0, 20.0],
                rc: 3.0,
                texture: NONE,
            },
            0,
            2,
            0,
            0,
        ),
        (
            "foam_ball",
            Sphere {
                r: 35.0,
                texture: NONE,
            },
            0,
            2,
            1,
            1,
        ),
        (
            "knit_ball",
            Sphere {
                r: 40.0,
                texture: Texture::Bumps {
                    spacing: 5.0,
                    amp: 0.5,
                },
            },
            0,
            2,
            0,
            2,
        ),
        (
            "paper_box_small",
            Box {
                half: [40.0, 30.0, 25.0],
                rc: 2.0,
                texture: NONE,
            },
            0,
            0,
            1,
            1,
        ),
        (
            "coated_card_box",
            Box {
                half: [50.0, 35.0, 20.0],
                rc: 2.0,
                texture: NONE,
            },
            0,
            0,
            2,
            2,
        ),
        (
            "bubble_wrap_roll",
            Elongated {
                profile: Circle { r: 30.0 },
                length: 120.0,
                waist: 0.0,
                texture: Texture::Bumps {
                    spacing: 10.0,
                    amp: 1.5,
                },
            },
            0,
            1,
            1,
            2,
        ),
        (
            "rubber_duck",
            Sphere {
                r: 42.0,
                texture: NONE,
            },
            0,
            1,
            0,
            2,
        ),
        (
            "plush_toy",
            Sphere {
                r: 50.0,
                texture: Texture::Lumps {
                    size: 16.0,
                    amp: 2.0,
                },
            },
            0,
            2,
            0,
            1,
        ),
        (
            "plastic_bag_of_chips",
            Box {
                half: [60.0, 45.0, 25.0],
                rc: 10.0,
                texture: Texture::Lumps {
                    size: 12.0,
                    amp: 2.5,
                },
            },
            0,
            2,
            2,
            0,
        ),
        (
            "tennis_ball",
            Sphere {
                r: 33.0,
                texture: NONE,
            },
            1,
            1,
            0,
            0,
        ),
        (
            "rubber_ball",
            Sphere {
                r: 36.0,
                texture: NONE,
            },
            1,
            1,
            0,
            1,
        ),
        (
            "plastic_cup_filled",
            Elongated {
                profile: Circle { r: 35.0 },
                length: 100.0,
                waist: 0.0,
                texture: NONE,
            },
            1,
            0,
            2,
            1,
        ),
        (
            "paper_roll",
            Elongated {
                profile: Circle { r: 28.0 },
                length: 110.0,
                waist: 0.0,
                texture: NONE,
            },
            1,
            0,
            1,
            0,
        ),
        (
            "cardboard_tube_bumpy",
            Elongated {
                profile: Circle { r: 32.0 },
                length: 140.0,
                waist: 0.0,
                texture: Texture::Ridges {
                    spacing: 7.0,
                    amp: 0.6,
                    width: 2.0,
                    across: true,
                },
            },
            1,
            0,
            1,
            2,
        ),
        (
            "stress_ball",
            Sphere {
                r: 34.0,
                texture: NONE,
            },
            1,
            2,
            1,
            1,
        ),
        (
            "bean_bag",
            Box {
                half: [50.0, 40.0, 25.0],
                rc: 12.0,
                texture: Texture::Lumps {
                    size: 10.0,
                    amp: 1.5,
                },
            },
            1,
            2,
            0,
            2,
        ),
        (
            "wrapped_sandwich",
            Box {
                half: [55.0, 40.0, 20.0],
                rc: 8.0,
                texture: NONE,
            },
            1,
            2,
            2,
            0,
        ),
        (
            "glossy_box",
            Box {
                half: [45.0, 32.0, 28.0],
                rc: 2.5,
                texture: NONE,
            },
            1,
            0,
            2,
            2,
        ),
        (
            "wooden_block_cloth",
            Box {
                half: [35.0, 35.0, 35.0],
                rc: 3.0,
                texture: NONE,
            },
            1,
            0,
            0,
            1,
        ),
        (
            "silicone_pad_cylinder",
            Elongated {
                profile: Circle { r: 25.0 },
                length: 120.0,
                waist: 0.0,
                texture: NONE,
            },
            1,
            1,
            0,
            0,
        ),
        (
            "paper_cup_stack",
            Elongated {
                profile: Circle { r: 36.0 },
                length: 130.0,
                waist: 0.0,
                texture: Texture::Ridges {
                    spacing: 12.0,
                    amp: 0.8,
                    width: 2.0,
                    across: true,
                },
            },
            1,
            1,
            1,
            1,
        ),
        (
            "plastic_bottle_half",
            Elongated {
                profile: Circle { r: 33.0 },
                length: 190.0,
                waist: 0.0,
                texture: NONE,
            },
            1,
            1,
            2,
            2,
        ),
        (
            "canned_food",
            Elongated {
                profile: Circle { r: 38.0 },
                length: 110.0,
                waist: 0.0,
                texture: NONE,
            },
            2,
            0,
            2,
            1,
        ),
        (
            "metal_box",
            Box {
                half: [50.0, 30.0, 30.0],
                rc: 3.0,
                texture: NONE,
            },
            2,
            0,
            2,
            0,
        ),
        (
            "baseball_leather",
            Sphere {
                r: 37.0,
                texture: Texture::Seam {
                    amp: 0.9,
                    width: 2.0,
                    curvature: 0.05,
                },
            },
            2,
            0,
            0,
            0,
        ),
        (
            "wood_cylinder_felt",
            Elongated {
                profile: Circle { r: 30.0 },
                length: 130.0,
                waist: 0.0,
                texture: NONE,
            },
            2,
            0,
            0,
            2,
        ),
        (
            "book_paper",
            Box {
                half: [75.0, 55.0, 15.0],
                rc: 2.0,
                texture: NONE,
            },
            2,
            0,
            1,
            2,
        ),
        (
            "rice_bag_paper",
            Box {
                half: [60.0, 40.0, 30.0],
                rc: 10.0,
                texture: Texture::Lumps {
                    size: 8.0,
                    amp: 1.0,
                },
            },
            2,
            1,
            1,
            1,
        ),
        (
            "water_bottle_full",
            Elongated {
                profile: Circle { r: 33.0 },
                length: 200.0,
                waist: 0.0,
                texture: NONE,
            },
            2,
            1,
            2,
            2,
        ),
        (
            "rubber_dumbbell",
            Elongated {
                profile: Circle { r: 22.0 },
                length: 160.0,
                waist: 4.0,
                texture: NONE,
            },
            2,
            1,
            0,
            1,
        ),
        (
            "sand_bag_cloth",
            Box {
                half: [55.0, 40.0, 30.0],
                rc: 14.0,
                texture: Texture::Lumps {
                    size: 12.0,
                    amp: 1.5,
                },
            },
            2,
            2,
            0,
            0,
        ),
        (
            "water_balloon",
            Sphere {
                r: 45.0,
                texture: NONE,
            },
            2,
            2,
            2,
            1,
        ),
        (
            "clay_ball_paper",
            Sphere {
                r: 40.0,
                texture: NONE,
            },
            2,
            2,
            1,
            0,
        ),
        (
            "soft_drink_pouch",
            Box {
                half: [60.0, 45.0, 18.0],
                rc: 10.0,
                texture: NONE,
            },
            2,
            2,
            2,
            2,
        ),
        (
            "gel_pack",
            Box {
                half: [50.0, 40.0, 15.0],
                rc: 10.0,
                texture: NONE,
            },
            1,
            2,
            2,
            1,
        ),
        (
            "cork_ball",
            Sphere {
                r: 32.0,
                texture: Texture::Bumps {
                    spacing: 4.0,
                    amp: 0.3,
                },
            },
            0,
            1,
            1,
            2,
        ),
        (
            "egg_carton_piece",
            Box {
                half: [50.0, 40.0, 20.0],
                rc: 4.0,
                texture: Texture::Bumps {
                    spacing: 18.0,
                    amp: 3.0,
                },
            },
            0,
            1,
            1,
            0,
        ),
        (
            "plastic_egg",
            Sphere {
                r: 27.0,
                texture: NONE,
            },
            0,
            0,
            2,
            2,
        ),
        (
            "foam_cylinder_cloth",
            Elongated {
                profile: Circle { r: 35.0 },
                length: 150.0,
                waist: 0.0,
                texture: NONE,
            },
            0,
            2,
            0,
            1,
        ),
        (
            "leather_wallet",
            Box {
                half: [55.0, 45.0, 10.0],
                rc: 5.0,
                texture: NONE,
            },
            1,
            1,
            0,
            2,
        ),
        (
            "ceramic_mug_glazed",
            Elongated {
                profile: Circle { r: 40.0 },
                length: 95.0,
                waist: 0.0,
                texture: NONE,
            },
            2,
            0,
            2,
            2,
        ),
    ];
    list.iter()
        .map(|&(name, body, h, s, sl, variant)| PropertyObject {
            spec: ObjectSpec {
                name,
                body,
                mass_g: MASS[h as usize][variant],
                material: mat(SOFT[s as usize].0, SOFT[s as usize].1, MU[sl as usize]),
            },
            levels: [h, s, sl],
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twenty_recognition_objects_with_distinct_names() {
        let objs = recognition_objects();
        assert_eq!(objs.len(), 20);
        let mut names: Vec<_> = objs.iter().map(|o| o.name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), 20);
        // The paper's top row and the spray bottle, plus the large can, which is a cylinder.
        assert_eq!(objs.iter().filter(|o| o.body.is_elongated()).count(), 11);
    }

    #[test]
    fn every_property_class_has_several_objects_and_shapes() {
        let objs = property_objects();
        assert_eq!(objs.len(), 45);
        for g in 0..3 {
            for level in 0..3u8 {
                let members: Vec<_> = objs.iter().filter(|o| o.levels[g] == level).collect();
                assert!(
                    members.len() >= 5,
                    "group {g} level {level}: {}",
                    members.len()
                );
                let elongated = members
                    .iter()
                    .filter(|o| o.spec.body.is_elongated())
                    .count();
                assert!(
                    elongated > 0 && elongated < members.len(),
                    "shapes vary in {g}/{level}"
                );
            }
        }
        for o in &objs {
            let m = o.spec.mass_g;
            let ok = match o.levels[0] {
                0 => m < 68.0,
                1 => (77.0..=114.0).contains(&m),
                _ => m > 136.0,
            };
            assert!(ok, "{} mass {m} vs heaviness {}", o.spec.name, o.levels[0]);
        }
    }
}

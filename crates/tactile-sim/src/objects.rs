//! The simulated objects: the 20 recognition objects of the paper's Fig. 3(a) and 45
//! property objects covering every heaviness, softness and slipperiness class (the table
//! `data/property-objects.csv`, bundled at build time).
//!
//! Sizes are in millimetres, masses in grams. What an object feels like comes from its body
//! (overall shape and size, which decide which patches touch and how far the fingers close)
//! and from the local shape of its surface where a patch meets it (a face, an edge, a corner,
//! a curved side, a waist, ridges, bumps), plus its material.

use std::sync::OnceLock;

use crate::{Result, SimError};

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
    pub name: String,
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
    let o = |name: &str, body, mass_g, material| ObjectSpec { name: name.to_string(), body, mass_g, material };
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

/// Where the property table lives, for error messages.
pub const PROPERTY_TABLE_FILE: &str = "crates/tactile-sim/data/property-objects.csv";
/// The property table, bundled at build time.
const PROPERTY_TABLE: &str = include_str!("../data/property-objects.csv");
/// The table's header line (its first line that is not a comment).
const PROPERTY_TABLE_HEADER: &str =
    "name,heaviness,softness,slipperiness,mass_variant,body,texture";

/// The property table parsed, once.
static PROPERTY_OBJECTS: OnceLock<std::result::Result<Vec<PropertyObject>, TableError>> =
    OnceLock::new();

/// The 45 property objects, read from `data/property-objects.csv`. Every class of every
/// property has several objects of several shapes; the names say what each stands for.
///
/// The table is part of the program, so an error here is a bug (the tests of this module
/// parse it); it is still reported, as [`SimError::ObjectTable`].
pub fn property_objects() -> Result<&'static [PropertyObject]> {
    match PROPERTY_OBJECTS.get_or_init(|| parse_property_table(PROPERTY_TABLE)) {
        Ok(objects) => Ok(objects.as_slice()),
        Err(e) => Err(SimError::ObjectTable {
            file: PROPERTY_TABLE_FILE,
            line: e.line,
            reason: e.reason.clone(),
        }),
    }
}

/// What is wrong with the property table, and on which line (1-based).
#[derive(Debug, Clone, PartialEq)]
struct TableError {
    line: usize,
    reason: String,
}

/// Parses the property table: `#` comment lines, the header, then one object per line.
/// Numbers are parsed as `f32` from their text, exactly as the same literal in Rust source.
fn parse_property_table(
    text: &'static str,
) -> std::result::Result<Vec<PropertyObject>, TableError> {
    let mut rows = text
        .lines()
        .enumerate()
        .map(|(i, line)| (i + 1, line.trim()))
        .filter(|(_, line)| !line.is_empty() && !line.starts_with('#'));
    match rows.next() {
        Some((_, PROPERTY_TABLE_HEADER)) => {}
        Some((line, other)) => {
            return Err(TableError {
                line,
                reason: format!("header {other:?}, expected {PROPERTY_TABLE_HEADER:?}"),
            })
        }
        None => {
            return Err(TableError {
                line: 0,
                reason: "no header".into(),
            })
        }
    }
    let mut objects: Vec<PropertyObject> = Vec::new();
    for (line, row) in rows {
        let object = parse_property_row(row).map_err(|reason| TableError { line, reason })?;
        if objects.iter().any(|o| o.spec.name == object.spec.name) {
            return Err(TableError {
                line,
                reason: format!("object {:?} is listed twice", object.spec.name),
            });
        }
        objects.push(object);
    }
    Ok(objects)
}

/// One line of the property table: `name,heaviness,softness,slipperiness,mass_variant,body,
/// texture`.
fn parse_property_row(row: &'static str) -> std::result::Result<PropertyObject, String> {
    let fields: Vec<&'static str> = row.split(',').map(str::trim).collect();
    let [name, heaviness, softness, slipperiness, variant, body, texture] = fields[..] else {
        return Err(format!(
            "{} fields, expected 7 ({PROPERTY_TABLE_HEADER})",
            fields.len()
        ));
    };
    let well_formed = |c: char| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_';
    if name.is_empty() || !name.chars().all(well_formed) {
        return Err(format!(
            "name {name:?}: expected lower-case letters, digits and '_'"
        ));
    }
    let levels = [
        class_of("heaviness", heaviness)?,
        class_of("softness", softness)?,
        class_of("slipperiness", slipperiness)?,
    ];
    let variant = class_of("mass_variant", variant)?;
    let [h, s, sl] = levels.map(usize::from);
    let body = parse_body(body, parse_texture(texture)?)?;
    Ok(PropertyObject {
        spec: ObjectSpec {
            name: name.to_string(),
            body,
            mass_g: MASS[h][usize::from(variant)],
            material: mat(SOFT[s].0, SOFT[s].1, MU[sl]),
        },
        levels,
    })
}

/// A class (or mass variant): 0, 1 or 2.
fn class_of(what: &str, text: &str) -> std::result::Result<u8, String> {
    match text {
        "0" => Ok(0),
        "1" => Ok(1),
        "2" => Ok(2),
        _ => Err(format!("{what} {text:?}: expected 0, 1 or 2")),
    }
}

/// A body cell: `sphere r=..`, `box x=.. y=.. z=.. rc=..`, `elongated PROFILE .. length=..
/// waist=..`, `disc r=.. h=..`, `bowl r=..`.
fn parse_body(cell: &str, texture: Texture) -> std::result::Result<Body, String> {
    let tokens: Vec<&str> = cell.split_whitespace().collect();
    let untextured = |kind: &str| match texture {
        Texture::None => Ok(()),
        _ => Err(format!(
            "body {kind}: has no texture, the texture must be none"
        )),
    };
    match tokens[..] {
        ["sphere", ref rest @ ..] => {
            let [r] = sizes("sphere", rest, ["r"])?;
            Ok(Body::Sphere { r, texture })
        }
        ["box", ref rest @ ..] => {
            let [x, y, z, rc] = sizes("box", rest, ["x", "y", "z", "rc"])?;
            Ok(Body::Box {
                half: [x, y, z],
                rc,
                texture,
            })
        }
        ["elongated", kind, ref rest @ ..] => {
            let (profile, rest) = parse_profile(kind, rest)?;
            let [length, waist] = sizes("elongated", rest, ["length", "waist"])?;
            Ok(Body::Elongated {
                profile,
                length,
                waist,
                texture,
            })
        }
        ["disc", ref rest @ ..] => {
            untextured("disc")?;
            let [r, h] = sizes("disc", rest, ["r", "h"])?;
            Ok(Body::Disc { r, h })
        }
        ["bowl", ref rest @ ..] => {
            untextured("bowl")?;
            let [r] = sizes("bowl", rest, ["r"])?;
            Ok(Body::Bowl { r })
        }
        _ => Err(format!(
            "body {cell:?}: expected sphere, box, elongated, disc or bowl and its sizes"
        )),
    }
}

/// The profile of an elongated body, and the tokens after it.
fn parse_profile<'t>(
    kind: &str,
    tokens: &'t [&'t str],
) -> std::result::Result<(Profile, &'t [&'t str]), String> {
    let take = |n: usize| tokens.split_at(n.min(tokens.len()));
    match kind {
        "circle" => {
            let (own, rest) = take(1);
            let [r] = sizes("circle", own, ["r"])?;
            Ok((Profile::Circle { r }, rest))
        }
        "oval" => {
            let (own, rest) = take(2);
            let [a, b] = sizes("oval", own, ["a", "b"])?;
            Ok((Profile::Oval { a, b }, rest))
        }
        "rounded_rect" => {
            let (own, rest) = take(3);
            let [a, b, rc] = sizes("rounded_rect", own, ["a", "b", "rc"])?;
            Ok((Profile::RoundedRect { a, b, rc }, rest))
        }
        _ => Err(format!(
            "profile {kind:?}: expected circle, oval or rounded_rect"
        )),
    }
}

/// A texture cell: `none`, or `ridges`, `bumps`, `seam`, `cubes`, `lumps` and its sizes.
fn parse_texture(cell: &str) -> std::result::Result<Texture, String> {
    let tokens: Vec<&str> = cell.split_whitespace().collect();
    match tokens[..] {
        ["none"] => Ok(Texture::None),
        ["ridges", ref rest @ ..] => {
            let [spacing, amp, width, across] =
                values("ridges", rest, ["spacing", "amp", "width", "across"])?;
            Ok(Texture::Ridges {
                spacing: number("ridges spacing", spacing)?,
                amp: number("ridges amp", amp)?,
                width: number("ridges width", width)?,
                across: match across {
                    "true" => true,
                    "false" => false,
                    _ => return Err(format!("ridges across {across:?}: expected true or false")),
                },
            })
        }
        ["bumps", ref rest @ ..] => {
            let [spacing, amp] = sizes("bumps", rest, ["spacing", "amp"])?;
            Ok(Texture::Bumps { spacing, amp })
        }
        ["seam", ref rest @ ..] => {
            let [amp, width, curvature] = sizes("seam", rest, ["amp", "width", "curvature"])?;
            Ok(Texture::Seam {
                amp,
                width,
                curvature,
            })
        }
        ["cubes", ref rest @ ..] => {
            let [size, amp] = sizes("cubes", rest, ["size", "amp"])?;
            Ok(Texture::Cubes { size, amp })
        }
        ["lumps", ref rest @ ..] => {
            let [size, amp] = sizes("lumps", rest, ["size", "amp"])?;
            Ok(Texture::Lumps { size, amp })
        }
        _ => Err(format!(
            "texture {cell:?}: expected none, ridges, bumps, seam, cubes or lumps and its sizes"
        )),
    }
}

/// The texts of `key=value` tokens, which must be exactly `keys`, in that order.
fn values<'t, const N: usize>(
    what: &str,
    tokens: &[&'t str],
    keys: [&str; N],
) -> std::result::Result<[&'t str; N], String> {
    let expected = || {
        keys.iter()
            .map(|k| format!("{k}="))
            .collect::<Vec<_>>()
            .join(" ")
    };
    if tokens.len() != N {
        return Err(format!(
            "{what}: {} sizes, expected {}",
            tokens.len(),
            expected()
        ));
    }
    let mut out = [""; N];
    for ((slot, token), key) in out.iter_mut().zip(tokens.iter().copied()).zip(keys) {
        *slot = token
            .strip_prefix(key)
            .and_then(|t| t.strip_prefix('='))
            .ok_or_else(|| {
                format!(
                    "{what}: {token:?} where {key}= was expected ({})",
                    expected()
                )
            })?;
    }
    Ok(out)
}

/// The numbers of `key=value` tokens, which must be exactly `keys`, in that order.
fn sizes<const N: usize>(
    what: &str,
    tokens: &[&str],
    keys: [&str; N],
) -> std::result::Result<[f32; N], String> {
    let texts = values(what, tokens, keys)?;
    let mut out = [0.0f32; N];
    for ((slot, text), key) in out.iter_mut().zip(texts).zip(keys) {
        *slot = number(&format!("{what} {key}"), text)?;
    }
    Ok(out)
}

/// A finite number, parsed straight to `f32` (no rounding through `f64`).
fn number(what: &str, text: &str) -> std::result::Result<f32, String> {
    match text.parse::<f32>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("{what} {text:?}: expected a finite number")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The property table as it was written in Rust before it moved to
    /// `data/property-objects.csv` (temporary: the new table must equal it bit for bit).
    fn old_property_objects() -> Vec<PropertyObject> {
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
                    name: name.to_string(),
                    body,
                    mass_g: MASS[h as usize][variant],
                    material: mat(SOFT[s as usize].0, SOFT[s as usize].1, MU[sl as usize]),
                },
                levels: [h, s, sl],
            })
            .collect()
    }

    #[test]
    fn twenty_recognition_objects_with_distinct_names() {
        let objs = recognition_objects();
        assert_eq!(objs.len(), 20);
        let mut names: Vec<_> = objs.iter().map(|o| o.name.as_str()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), 20);
        // The paper's top row and the spray bottle, plus the large can, which is a cylinder.
        assert_eq!(objs.iter().filter(|o| o.body.is_elongated()).count(), 11);
    }

    #[test]
    fn every_property_class_has_several_objects_and_shapes() {
        let objs = property_objects().unwrap();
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
        for o in objs {
            let m = o.spec.mass_g;
            let ok = match o.levels[0] {
                0 => m < 68.0,
                1 => (77.0..=114.0).contains(&m),
                _ => m > 136.0,
            };
            assert!(ok, "{} mass {m} vs heaviness {}", o.spec.name, o.levels[0]);
        }
    }

    fn texture_bits(t: &Texture) -> Vec<u32> {
        match *t {
            Texture::None => vec![0],
            Texture::Ridges {
                spacing,
                amp,
                width,
                across,
            } => vec![
                1,
                spacing.to_bits(),
                amp.to_bits(),
                width.to_bits(),
                across as u32,
            ],
            Texture::Bumps { spacing, amp } => vec![2, spacing.to_bits(), amp.to_bits()],
            Texture::Seam {
                amp,
                width,
                curvature,
            } => vec![3, amp.to_bits(), width.to_bits(), curvature.to_bits()],
            Texture::Cubes { size, amp } => vec![4, size.to_bits(), amp.to_bits()],
            Texture::Lumps { size, amp } => vec![5, size.to_bits(), amp.to_bits()],
        }
    }

    fn body_bits(b: &Body) -> Vec<u32> {
        match *b {
            Body::Elongated {
                profile,
                length,
                waist,
                texture,
            } => {
                let mut v = match profile {
                    Profile::Circle { r } => vec![10, r.to_bits()],
                    Profile::RoundedRect { a, b, rc } => {
                        vec![11, a.to_bits(), b.to_bits(), rc.to_bits()]
                    }
                    Profile::Oval { a, b } => vec![12, a.to_bits(), b.to_bits()],
                };
                v.extend([length.to_bits(), waist.to_bits()]);
                v.extend(texture_bits(&texture));
                v
            }
            Body::Sphere { r, texture } => {
                let mut v = vec![20, r.to_bits()];
                v.extend(texture_bits(&texture));
                v
            }
            Body::Box { half, rc, texture } => {
                let mut v = vec![30];
                v.extend(half.map(f32::to_bits));
                v.push(rc.to_bits());
                v.extend(texture_bits(&texture));
                v
            }
            Body::Disc { r, h } => vec![40, r.to_bits(), h.to_bits()],
            Body::Bowl { r } => vec![50, r.to_bits()],
        }
    }

    #[test]
    fn the_table_equals_the_old_rust_table_bit_for_bit() {
        let old = old_property_objects();
        let new = property_objects().unwrap();
        assert_eq!(old.len(), new.len());
        for (o, n) in old.iter().zip(new) {
            assert_eq!(o.spec.name, n.spec.name);
            assert_eq!(o.levels, n.levels, "{}", o.spec.name);
            assert_eq!(o.spec.mass_g.to_bits(), n.spec.mass_g.to_bits());
            let m = |x: &Material| [x.conform, x.creep_s, x.mu].map(f32::to_bits);
            assert_eq!(m(&o.spec.material), m(&n.spec.material), "{}", o.spec.name);
            assert_eq!(
                body_bits(&o.spec.body),
                body_bits(&n.spec.body),
                "{}",
                o.spec.name
            );
            assert_eq!(o, n);
        }
    }

    /// Every size of a body, with whether it may be zero (a waist, an edge radius).
    fn body_sizes(b: &Body) -> Vec<(f32, bool)> {
        let mut v = match *b {
            Body::Elongated {
                profile,
                length,
                waist,
                ..
            } => {
                let mut v = match profile {
                    Profile::Circle { r } => vec![(r, false)],
                    Profile::RoundedRect { a, b, rc } => vec![(a, false), (b, false), (rc, true)],
                    Profile::Oval { a, b } => vec![(a, false), (b, false)],
                };
                v.extend([(length, false), (waist, true)]);
                v
            }
            Body::Sphere { r, .. } | Body::Bowl { r } => vec![(r, false)],
            Body::Box { half, rc, .. } => vec![
                (half[0], false),
                (half[1], false),
                (half[2], false),
                (rc, true),
            ],
            Body::Disc { r, h } => vec![(r, false), (h, false)],
        };
        let texture = match *b {
            Body::Elongated { texture, .. } | Body::Sphere { texture, .. } => texture,
            Body::Box { texture, .. } => texture,
            Body::Disc { .. } | Body::Bowl { .. } => Texture::None,
        };
        match texture {
            Texture::None => {}
            // Ridges (amp > 0) or grooves (amp < 0): the size is |amp|.
            Texture::Ridges {
                spacing,
                amp,
                width,
                ..
            } => v.extend([(spacing, false), (amp.abs(), false), (width, false)]),
            Texture::Bumps { spacing, amp } => v.extend([(spacing, false), (amp, false)]),
            Texture::Seam {
                amp,
                width,
                curvature,
            } => v.extend([(amp, false), (width, false), (curvature, false)]),
            Texture::Cubes { size, amp } | Texture::Lumps { size, amp } => {
                v.extend([(size, false), (amp, false)])
            }
        }
        v
    }

    #[test]
    fn the_bundled_property_table_is_valid() {
        let objs = property_objects().unwrap();
        // The count the module doc and the paper's properties task give.
        assert_eq!(objs.len(), 45);
        let mut names: Vec<_> = objs.iter().map(|o| o.spec.name.as_str()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), 45, "names are unique");
        for o in objs {
            let name = &o.spec.name;
            // Names become bag folder names (`<name>_<k>`) and `--objects` arguments.
            assert!(
                name.chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_'),
                "{name}"
            );
            assert!(o.levels.iter().all(|&l| l <= 2), "{name} {:?}", o.levels);
            // Sizes in millimetres: positive (a waist or an edge radius may be 0), and at
            // most a 40 cm object, with its fingers-open radius within reach of the hand.
            for (size, may_be_zero) in body_sizes(&o.spec.body) {
                assert!(size.is_finite() && size <= 400.0, "{name}: size {size}");
                assert!(
                    size > 0.0 || (may_be_zero && size == 0.0),
                    "{name}: size {size}"
                );
            }
            assert!(o.spec.body.grasp_radius() < 80.0, "{name}");
            let material = o.spec.material;
            assert!((0.0..=0.85).contains(&material.conform), "{name}");
            assert!(material.creep_s > 0.0 && material.mu > 0.0, "{name}");
        }
    }

    /// A table of one object line (after the comment and the header).
    fn one_row(row: &str) -> String {
        format!("# comment\n\n{PROPERTY_TABLE_HEADER}\n{row}\n")
    }

    fn parse_leaked(text: String) -> std::result::Result<Vec<PropertyObject>, TableError> {
        parse_property_table(Box::leak(text.into_boxed_str()))
    }

    #[test]
    fn the_parser_reads_every_kind_of_body_and_texture() {
        let text = [
            PROPERTY_TABLE_HEADER,
            "a,0,1,2,0,disc r=43 h=36.5,none",
            "b,1,2,0,1,bowl r=62,none",
            "c,2,0,1,2,elongated rounded_rect a=42 b=40 rc=9 length=220 waist=7,cubes size=15 amp=1.2",
            "d,0,0,0,0,box x=45 y=30 z=25 rc=4,ridges spacing=12 amp=-2 width=5 across=false",
        ]
        .join("\n");
        let objs = parse_leaked(text).unwrap();
        assert_eq!(objs.len(), 4);
        assert_eq!(objs[0].spec.body, Body::Disc { r: 43.0, h: 36.5 });
        assert_eq!(objs[1].spec.body, Body::Bowl { r: 62.0 });
        assert_eq!(
            objs[2].spec.body,
            Body::Elongated {
                profile: Profile::RoundedRect {
                    a: 42.0,
                    b: 40.0,
                    rc: 9.0
                },
                length: 220.0,
                waist: 7.0,
                texture: Texture::Cubes {
                    size: 15.0,
                    amp: 1.2
                },
            }
        );
        assert_eq!(
            objs[3].spec.body,
            Body::Box {
                half: [45.0, 30.0, 25.0],
                rc: 4.0,
                texture: Texture::Ridges {
                    spacing: 12.0,
                    amp: -2.0,
                    width: 5.0,
                    across: false
                },
            }
        );
        // Levels pick the class's mass and material.
        assert_eq!(objs[2].levels, [2, 0, 1]);
        assert_eq!(objs[2].spec.mass_g, MASS[2][2]);
        assert_eq!(objs[2].spec.material, mat(SOFT[0].0, SOFT[0].1, MU[1]));
    }

    #[test]
    fn bad_tables_are_typed_errors_naming_the_line() {
        let cases = [
            ("x,0,0,0,0,sphere r=30", "7"),
            ("x,0,3,0,0,sphere r=30,none", "softness"),
            ("x,0,0,0,0,cube r=30,none", "cube"),
            ("x,0,0,0,0,sphere d=30,none", "r="),
            ("x,0,0,0,0,sphere r=30 h=2,none", "sizes"),
            ("x,0,0,0,0,sphere r=inf,none", "finite"),
            ("x,0,0,0,0,sphere r=3O,none", "3O"),
            (
                "x,0,0,0,0,elongated square r=30 length=100 waist=0,none",
                "square",
            ),
            ("x,0,0,0,0,elongated circle r=30 length=100,none", "waist="),
            (
                "x,0,0,0,0,disc r=30 h=10,bumps spacing=4 amp=0.3",
                "texture must be none",
            ),
            (
                "x,0,0,0,0,sphere r=30,ridges spacing=7 amp=0.6 width=2 across=yes",
                "across",
            ),
            ("x,0,0,0,0,sphere r=30,wood", "wood"),
            ("Big Name,0,0,0,0,sphere r=30,none", "name"),
        ];
        for (row, needle) in cases {
            let err = parse_leaked(one_row(row)).unwrap_err();
            assert_eq!(err.line, 4, "{row}: {err:?}");
            assert!(err.reason.contains(needle), "{row}: {err:?}");
        }
        let twice = format!(
            "{PROPERTY_TABLE_HEADER}\nx,0,0,0,0,sphere r=30,none\nx,1,1,1,1,sphere r=31,none"
        );
        let err = parse_leaked(twice).unwrap_err();
        assert_eq!(err.line, 3);
        assert!(err.reason.contains("twice"), "{err:?}");
        let err = parse_leaked("# only\nname,heaviness\n".into()).unwrap_err();
        assert_eq!(err.line, 2);
        assert!(err.reason.contains("header"), "{err:?}");
        assert!(parse_leaked("# nothing\n".into()).is_err());
    }
}

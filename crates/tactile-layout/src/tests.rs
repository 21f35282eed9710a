//! Tests that pin the layout contract of `../shared/docs/design.md`, computed from the
//! design's words rather than from the layout code.

use super::*;

/// The design's fingertip: active cells row 1 cols 1-2, rows 2-4 cols 0-3, row 5 cols 1-2.
fn design_tip_cells() -> Vec<(usize, usize)> {
    let mut v = vec![(1, 1), (1, 2)];
    for r in 2..=4 {
        for c in 0..4 {
            v.push((r, c));
        }
    }
    v.push((5, 1));
    v.push((5, 2));
    v
}

/// (sensor_pos, finger column, first row, is fingertip) per the design.
fn design_patches() -> Vec<(u8, usize, usize, bool)> {
    let mut v = Vec::new();
    for (f, base) in [(0usize, 1u8), (1, 5), (2, 9)] {
        v.push((base, f * 4, 0, true));
        v.push((base + 1, f * 4, 6, false));
        v.push((base + 2, f * 4, 10, false));
        v.push((base + 3, f * 4, 14, false));
    }
    v.push((13, 12, 4, true));
    v.push((14, 12, 10, false));
    v.push((15, 12, 14, false));
    v
}

#[test]
fn default_layout_has_880_values() {
    let l = Layout::default_layout().unwrap();
    assert_eq!(l.name(), "allegro-uskin");
    assert_eq!(l.len(), 880);
    assert_eq!(l.map_len(), 864);
    assert_eq!(l.patches().len(), 15);
    assert_eq!(l.taxel_count(), 240);
    assert_eq!(l.joints().len(), 16);
    assert!(l.hash().starts_with("sha256:") && l.hash().len() == 23);
}

#[test]
fn every_taxel_axis_lands_at_the_documented_index() {
    let l = Layout::default_layout().unwrap();
    let mut seen = vec![false; 880];
    for (pos, col0, row0, tip) in design_patches() {
        let p = l.patch_for_sensor_pos(pos).unwrap();
        let cells: Vec<(usize, usize)> = if tip {
            design_tip_cells()
        } else {
            (0..16).map(|k| (k / 4, k % 4)).collect()
        };
        assert_eq!(l.patches()[p].taxels(), 16);
        for (k, (r, c)) in cells.into_iter().enumerate() {
            for axis in 0..3 {
                let want = axis * 288 + (row0 + r) * 16 + (col0 + c);
                assert_eq!(
                    l.taxel_index(p, k, axis),
                    want,
                    "sensor_pos {pos} taxel {k} axis {axis}"
                );
                assert!(!seen[want], "index {want} used twice");
                seen[want] = true;
            }
        }
    }
    assert_eq!(seen.iter().filter(|s| **s).count(), 720);
}

#[test]
fn pads_are_exactly_the_cells_without_taxels() {
    let l = Layout::default_layout().unwrap();
    let preset = l.preset(DEFAULT_PRESET).unwrap();
    let entries = l.entries(preset);
    assert_eq!(entries.len(), 880);
    let pads: Vec<&Entry> = entries
        .iter()
        .filter(|e| e.kind == EntryKind::Pad)
        .collect();
    // 8 pad cells per fingertip x 4 fingertips + 4x4 thumb top, per channel.
    assert_eq!(pads.len(), 3 * (8 * 4 + 16));
    for e in &pads {
        let (r, c) = (e.row.unwrap() as usize, e.col.unwrap() as usize);
        if c >= 12 && r < 4 {
            assert_eq!(e.patch, None);
            assert_eq!(e.finger.as_deref(), Some("thumb"));
        } else {
            let tip = e.patch.as_deref().unwrap();
            assert!(tip.ends_with(".tip"), "{tip}");
        }
    }
    for (i, e) in entries.iter().enumerate() {
        assert_eq!(e.index, i);
    }
}

#[test]
fn joints_follow_the_taxels_in_canonical_order() {
    let l = Layout::default_layout().unwrap();
    let ros2 = l.preset("allegro-ros2").unwrap();
    let legacy = l.preset("allegro-legacy").unwrap();
    assert_eq!(ros2.joint_topic, "/joint_states");
    assert_eq!(legacy.joint_topic, "/allegroHand_0/joint_states");
    let fingers = ["index", "middle", "little", "thumb"];
    let ros2_prefix = ["ah_joint1", "ah_joint2", "ah_joint3", "ah_joint0"];
    for slot in 0..16 {
        let j = &l.joints()[slot];
        assert_eq!(l.joint_index(slot), 864 + slot);
        assert_eq!(l.fingers()[j.finger].name, fingers[slot / 4]);
        assert_eq!(j.joint as usize, slot % 4);
        assert_eq!(
            ros2.joint_names[slot],
            format!("{}{}", ros2_prefix[slot / 4], slot % 4)
        );
        assert_eq!(legacy.joint_names[slot], format!("joint_{slot}.0"));
    }
    let e = &l.entries(ros2)[864 + 13];
    assert_eq!(e.kind, EntryKind::Joint);
    assert_eq!(e.name.as_deref(), Some("ah_joint01"));
    assert_eq!(e.slot, Some(13));
}

#[test]
fn joint_limits_are_the_urdf_ones() {
    let l = Layout::default_layout().unwrap();
    let want = [
        (-0.47, 0.47),
        (-0.196, 1.61),
        (-0.174, 1.709),
        (-0.227, 1.618),
    ];
    let thumb = [
        (0.263, 1.396),
        (-0.105, 1.163),
        (-0.189, 1.644),
        (-0.162, 1.719),
    ];
    for slot in 0..16 {
        let j = &l.joints()[slot];
        let (lo, hi) = if slot < 12 {
            want[slot % 4]
        } else {
            thumb[slot % 4]
        };
        assert_eq!((j.lower, j.upper), (lo, hi), "slot {slot}");
    }
    let j = &l.joints()[0];
    assert_eq!(j.normalise(-0.47), 0.0);
    assert_eq!(j.normalise(0.47), 1.0);
    assert!((j.normalise(0.0) - 0.5).abs() < 1e-7);
    assert!(j.normalise(1.0) > 1.0, "not clamped");
}

#[test]
fn hash_ignores_presets_and_names_but_not_geometry() {
    let text = builtin_text(DEFAULT_LAYOUT).unwrap();
    let base = Layout::from_toml_str(text, "a").unwrap();
    let renamed = text.replacen("name = \"allegro-uskin\"", "name = \"my-hand\"", 1);
    let renamed = renamed.replace("/joint_states\"", "/hand/joint_states\"");
    let other = Layout::from_toml_str(&renamed, "b").unwrap();
    assert_eq!(base.hash(), other.hash());
    let moved = text.replacen("sensor_pos = 1\n", "sensor_pos = 16\n", 1);
    let moved = Layout::from_toml_str(&moved, "c").unwrap();
    assert_ne!(base.hash(), moved.hash());
    let limits = text.replacen("upper = 1.719", "upper = 1.72", 1);
    assert_ne!(
        base.hash(),
        Layout::from_toml_str(&limits, "d").unwrap().hash()
    );
}

#[test]
fn invalid_layouts_are_refused_with_a_reason() {
    let text = builtin_text(DEFAULT_LAYOUT).unwrap();
    let cases = [
        (
            text.replacen("sensor_pos = 2\n", "sensor_pos = 1\n", 1),
            "share sensor_pos 1",
        ),
        (text.replacen("row = 6\n", "row = 5\n", 1), "overlaps"),
        (
            text.replacen("row = 14\n", "row = 15\n", 1),
            "leave the 18-row map",
        ),
        (
            text.replacen("\"ah_joint03\",", "\"ah_joint02\",", 1),
            "twice",
        ),
        (
            text.replacen("upper = 0.47", "upper = -0.5", 1),
            "lower < upper",
        ),
        (text.replacen("\".XX.\",", "\".XY.\",", 1), "'X'"),
        (
            text.replacen("finger = \"thumb\"\nshape", "finger = \"pinky\"\nshape", 1),
            "no finger",
        ),
        (
            text.replacen("tare = false", "tare = false\nbogus = 1", 1),
            "unknown field",
        ),
    ];
    for (t, want) in cases {
        let err = Layout::from_toml_str(&t, "x").unwrap_err().to_string();
        assert!(err.contains(want), "{err:?} should mention {want:?}");
        assert!(!err.contains('\n'), "one line: {err:?}");
    }
}

#[test]
fn unknown_names_are_typed_errors() {
    assert!(matches!(
        Layout::load("no-such-hand"),
        Err(LayoutError::UnknownLayout { .. })
    ));
    let l = Layout::default_layout().unwrap();
    assert!(matches!(
        l.preset("nope"),
        Err(LayoutError::UnknownPreset { .. })
    ));
    assert!(l.patch_for_sensor_pos(0).is_none());
    assert!(l.patch_for_sensor_pos(16).is_none());
    assert!(l.patch_for_sensor_pos(255).is_none());
}

#[test]
fn the_file_in_models_is_the_built_in_one() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../models/allegro-uskin.toml"
    );
    let from_file = Layout::load(path).unwrap();
    assert_eq!(from_file.hash(), Layout::default_layout().unwrap().hash());
}

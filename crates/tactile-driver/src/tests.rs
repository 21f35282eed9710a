use super::*;
use tactile_msgs::cdr::{CdrError, Endian};
use tactile_msgs::sensor_msgs::msg::JointState;
use tactile_msgs::xela_server_ros2::msg::{SensStream, SensorFull, Taxel};
use tactile_msgs::RosMessage;

const MS: u64 = 1_000_000;

fn layout() -> Arc<Layout> {
    Arc::new(Layout::default_layout().unwrap())
}

fn driver_with(config: DriverConfig) -> Driver {
    let l = layout();
    let preset = l.preset(tactile_layout::DEFAULT_PRESET).unwrap().clone();
    Driver::new(l, &preset, config).unwrap()
}

fn driver() -> Driver {
    driver_with(DriverConfig::default())
}

/// Raw counts that say where they came from: sensor_pos, taxel, axis.
fn raw(pos: u8, taxel: usize, axis: usize) -> u16 {
    20_000 + pos as u16 * 1000 + taxel as u16 * 10 + axis as u16
}

fn sensor(pos: u8, taxels: usize) -> SensorFull {
    SensorFull {
        message: 7,
        time: 1.5,
        model: "uSPa46".into(),
        sensor_pos: pos,
        taxels: (0..taxels)
            .map(|k| Taxel {
                x: raw(pos, k, 0),
                y: raw(pos, k, 1),
                z: raw(pos, k, 2),
            })
            .collect(),
        forces: Vec::new(),
    }
}

fn stream(positions: impl IntoIterator<Item = u8>) -> SensStream {
    SensStream {
        sensors: positions.into_iter().map(|p| sensor(p, 16)).collect(),
    }
}

fn full_stream() -> Vec<u8> {
    stream(1..=15).encode_cdr(Endian::Little)
}

fn joints(names: &[String], q: impl Fn(usize) -> f64) -> JointState {
    JointState {
        name: names.to_vec(),
        position: (0..names.len()).map(q).collect(),
        ..JointState::default()
    }
}

fn ros2_names() -> Vec<String> {
    layout().preset("allegro-ros2").unwrap().joint_names.clone()
}

fn good_joints() -> Vec<u8> {
    joints(&ros2_names(), |i| 0.1 + i as f64 * 0.01).encode_cdr(Endian::Little)
}

#[test]
fn a_frame_holds_every_taxel_and_joint_where_the_layout_says() {
    let mut d = driver();
    let l = d.layout().clone();
    d.on_joint_state(100 * MS, &good_joints()).unwrap();
    let f = d.on_tactile(110 * MS, &full_stream()).unwrap();
    assert_eq!(f.stamp_ns, 110 * MS);
    assert_eq!(f.data.len(), 880);
    assert!(f.missing_patches.is_empty());
    let mut filled = vec![false; 880];
    for pos in 1..=15u8 {
        let p = l.patch_for_sensor_pos(pos).unwrap();
        for k in 0..16 {
            for axis in 0..3 {
                let i = l.taxel_index(p, k, axis);
                assert_eq!(f.data[i], raw(pos, k, axis) as f32 / 65535.0);
                filled[i] = true;
            }
        }
    }
    for (i, v) in f.data[..864].iter().enumerate() {
        if !filled[i] {
            assert_eq!(*v, 0.0, "pad {i}");
        }
    }
    for slot in 0..16 {
        let j = &l.joints()[slot];
        let q = 0.1 + slot as f64 * 0.01;
        assert_eq!(
            f.data[864 + slot],
            ((q - j.lower) / (j.upper - j.lower)) as f32
        );
    }
    assert_eq!(d.stats().frames, 1);
    assert_eq!(d.stats().rejected_total() + d.stats().dropped_total(), 0);
}

#[test]
fn big_endian_messages_give_the_same_frame() {
    let mut a = driver();
    let mut b = driver();
    a.on_joint_state(0, &good_joints()).unwrap();
    b.on_joint_state(
        0,
        &joints(&ros2_names(), |i| 0.1 + i as f64 * 0.01).encode_cdr(Endian::Big),
    )
    .unwrap();
    let fa = a.on_tactile(MS, &full_stream()).unwrap();
    let fb = b
        .on_tactile(MS, &stream(1..=15).encode_cdr(Endian::Big))
        .unwrap();
    assert_eq!(fa, fb);
}

#[test]
fn joints_are_matched_by_name_not_position() {
    let mut names = ros2_names();
    names.reverse();
    let q = |name: &str| name.bytes().map(|b| b as f64).sum::<f64>() / 1000.0;
    let msg = JointState {
        position: names.iter().map(|n| q(n)).collect(),
        name: names,
        ..JointState::default()
    };
    let mut d = driver();
    d.on_joint_state(0, &msg.encode_cdr(Endian::Little))
        .unwrap();
    let f = d.on_tactile(0, &full_stream()).unwrap();
    let l = d.layout().clone();
    for (slot, name) in ros2_names().iter().enumerate() {
        assert_eq!(f.data[864 + slot], l.joints()[slot].normalise(q(name)));
    }
}

#[test]
fn pairing_uses_the_newest_joint_state_within_the_age_limit() {
    let mut d = driver();
    assert_eq!(
        d.on_tactile(0, &full_stream()).unwrap_err(),
        DriverError::NoJointState
    );
    d.on_joint_state(1000 * MS, &good_joints()).unwrap();
    let later = joints(&ros2_names(), |_| 0.2).encode_cdr(Endian::Little);
    d.on_joint_state(1020 * MS, &later).unwrap();
    let f = d.on_tactile(1060 * MS, &full_stream()).unwrap();
    assert_eq!(f.data[864], d.layout().joints()[0].normalise(0.2));
    // 50 ms is the default limit: 51 ms after the newest joint state is stale.
    let err = d.on_tactile(1071 * MS, &full_stream()).unwrap_err();
    assert_eq!(
        err,
        DriverError::StaleJointState {
            age_ns: 51 * MS,
            limit_ns: 50 * MS
        }
    );
    assert_eq!(d.stats().dropped().get("stale_joint_state"), Some(&1));
    assert_eq!(d.stats().dropped().get("no_joint_state"), Some(&1));
    // Recovery is automatic when joints come back.
    d.on_joint_state(1080 * MS, &later).unwrap();
    assert!(d.on_tactile(1081 * MS, &full_stream()).is_ok());
}

#[test]
fn truncated_and_garbage_cdr_are_rejected_without_poisoning() {
    let mut d = driver();
    d.on_joint_state(0, &good_joints()).unwrap();
    let good = full_stream();
    for cut in [0, 3, 4, 5, 8, 100, good.len() / 2, good.len() - 1] {
        let err = d.on_tactile(MS, &good[..cut]).unwrap_err();
        assert_eq!(err.reason(), Reason::TactileCdr, "cut at {cut}: {err}");
    }
    let garbage: Vec<u8> = (0..300u32)
        .map(|i| (i.wrapping_mul(2654435761) >> 24) as u8)
        .collect();
    assert!(d.on_tactile(MS, &garbage).is_err());
    let j = good_joints();
    assert_eq!(
        d.on_joint_state(MS, &j[..j.len() - 3])
            .unwrap_err()
            .reason(),
        Reason::JointCdr
    );
    // A claimed sequence of 10^9 sensors is refused, not allocated.
    let mut huge = vec![0u8, 1, 0, 0];
    huge.extend_from_slice(&1_000_000_000u32.to_le_bytes());
    assert_eq!(
        d.on_tactile(MS, &huge).unwrap_err().reason(),
        Reason::TactileCdr
    );
    // Good messages still make good frames.
    let f = d.on_tactile(2 * MS, &good).unwrap();
    let mut fresh = driver();
    fresh.on_joint_state(0, &good_joints()).unwrap();
    assert_eq!(f, fresh.on_tactile(2 * MS, &good).unwrap());
    assert!(d.stats().count_of(Reason::TactileCdr) >= 10);
    assert_eq!(d.stats().count_of(Reason::JointCdr), 1);
}

#[test]
fn unknown_sensor_pos_is_rejected() {
    let mut d = driver();
    d.on_joint_state(0, &good_joints()).unwrap();
    let mut s = stream(1..=15);
    s.sensors[3].sensor_pos = 16;
    let err = d.on_tactile(0, &s.encode_cdr(Endian::Little)).unwrap_err();
    assert_eq!(err, DriverError::UnknownSensorPos { sensor_pos: 16 });
    s.sensors[3].sensor_pos = 0;
    assert_eq!(
        d.on_tactile(0, &s.encode_cdr(Endian::Little)).unwrap_err(),
        DriverError::UnknownSensorPos { sensor_pos: 0 }
    );
    assert_eq!(d.stats().rejected().get("unknown_sensor_pos"), Some(&2));
}

#[test]
fn duplicated_sensor_pos_is_rejected() {
    let mut d = driver();
    d.on_joint_state(0, &good_joints()).unwrap();
    let s = stream([1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 7]);
    let err = d.on_tactile(0, &s.encode_cdr(Endian::Little)).unwrap_err();
    assert_eq!(
        err,
        DriverError::DuplicateSensorPos {
            sensor_pos: 7,
            patch: "middle.p2".into()
        }
    );
    assert!(err.to_string().contains("middle.p2"));
}

#[test]
fn wrong_taxel_count_is_rejected() {
    let mut d = driver();
    d.on_joint_state(0, &good_joints()).unwrap();
    let mut s = stream(1..=15);
    s.sensors[12] = sensor(13, 24);
    let err = d.on_tactile(0, &s.encode_cdr(Endian::Little)).unwrap_err();
    assert_eq!(
        err,
        DriverError::TaxelCount {
            sensor_pos: 13,
            patch: "thumb.tip".into(),
            expected: 16,
            got: 24
        }
    );
    assert_eq!(
        err.to_string(),
        "SensStream: sensor_pos 13 (thumb.tip) has 24 taxels, the layout has 16"
    );
}

#[test]
fn missing_patches_drop_the_frame_by_default() {
    let mut d = driver();
    d.on_joint_state(0, &good_joints()).unwrap();
    let s = stream((1..=15).filter(|p| *p != 6));
    let err = d.on_tactile(0, &s.encode_cdr(Endian::Little)).unwrap_err();
    assert_eq!(
        err,
        DriverError::MissingPatches {
            missing: 1,
            first: "middle.p1".into()
        }
    );
    // An all-zero payload decodes as a SensStream with no sensors: every patch missing.
    let err = d.on_tactile(0, &[0, 1, 0, 0, 0, 0, 0, 0]).unwrap_err();
    assert_eq!(
        err,
        DriverError::MissingPatches {
            missing: 15,
            first: "index.tip".into()
        }
    );
    assert_eq!(d.stats().dropped().get("missing_patches"), Some(&2));
}

#[test]
fn missing_patches_can_be_zero_filled_and_flagged() {
    let mut d = driver_with(DriverConfig {
        missing_patch: MissingPatchPolicy::ZeroFill,
        ..DriverConfig::default()
    });
    d.on_joint_state(0, &good_joints()).unwrap();
    let s = stream((1..=15).filter(|p| *p != 6 && *p != 14));
    let f = d.on_tactile(0, &s.encode_cdr(Endian::Little)).unwrap();
    let l = d.layout().clone();
    let p6 = l.patch_for_sensor_pos(6).unwrap();
    let p14 = l.patch_for_sensor_pos(14).unwrap();
    assert_eq!(f.missing_patches, vec![p6, p14]);
    for k in 0..16 {
        assert_eq!(f.data[l.taxel_index(p6, k, 2)], 0.0);
    }
    assert!(f.data[l.taxel_index(l.patch_for_sensor_pos(5).unwrap(), 0, 2)] > 0.0);
    assert_eq!(d.stats().patch_missing[p6], 1);
    assert_eq!(d.stats().frames, 1);
}

#[test]
fn bad_joint_states_are_rejected_and_the_previous_one_kept() {
    let names = ros2_names();
    let mut d = driver();
    d.on_joint_state(0, &good_joints()).unwrap();

    let mut unknown = joints(&names, |_| 0.1);
    unknown.name[3] = "ah_joint99".into();
    assert_eq!(
        d.on_joint_state(MS, &unknown.encode_cdr(Endian::Little))
            .unwrap_err(),
        DriverError::JointUnknown {
            name: "ah_joint99".into()
        }
    );

    let missing = joints(&names[..15], |_| 0.1);
    assert_eq!(
        d.on_joint_state(MS, &missing.encode_cdr(Endian::Little))
            .unwrap_err(),
        DriverError::JointMissing {
            name: "ah_joint03".into()
        }
    );

    let mut dup = joints(&names, |_| 0.1);
    dup.name[5] = dup.name[4].clone();
    assert_eq!(
        d.on_joint_state(MS, &dup.encode_cdr(Endian::Little))
            .unwrap_err(),
        DriverError::JointDuplicate {
            name: "ah_joint20".into()
        }
    );

    // 1e300 and -f64::MAX are finite, but beyond f32 once normalised (a fuzz find).
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300, -f64::MAX] {
        let msg = joints(&names, |i| if i == 9 { bad } else { 0.1 });
        let err = d
            .on_joint_state(MS, &msg.encode_cdr(Endian::Little))
            .unwrap_err();
        assert_eq!(err.reason(), Reason::JointNotFinite);
        assert!(err.to_string().contains("ah_joint31"), "{err}");
    }

    let mut lengths = joints(&names, |_| 0.1);
    lengths.position.pop();
    assert_eq!(
        d.on_joint_state(MS, &lengths.encode_cdr(Endian::Little))
            .unwrap_err(),
        DriverError::JointLengths {
            names: 16,
            positions: 15
        }
    );

    // The last good joint state (at 0 ns) is still the one paired.
    let f = d.on_tactile(10 * MS, &full_stream()).unwrap();
    assert_eq!(f.data[864], d.layout().joints()[0].normalise(0.1));
    let rejected = d.stats().rejected();
    for reason in [
        "joint_unknown_name",
        "joint_missing_name",
        "joint_duplicate_name",
        "joint_length_mismatch",
    ] {
        assert_eq!(rejected.get(reason), Some(&1), "{reason}");
    }
    assert_eq!(rejected.get("joint_not_finite"), Some(&5));
    assert_eq!(d.stats().joint_states_accepted, 1);
}

/// Joint `slot` at a value of its own, so that a joint in the wrong slot shows.
fn distinct(slot: usize) -> f64 {
    0.05 + slot as f64 * 0.04
}

/// Every joint of the preset in its own slot, with the value [`distinct`] gave it.
fn assert_joints_in_their_slots(d: &Driver, f: &HandFrame) {
    let l = d.layout();
    for (slot, joint) in l.joints().iter().enumerate() {
        assert_eq!(
            f.data[l.joint_index(slot)],
            joint.normalise(distinct(slot)),
            "slot {slot}"
        );
    }
}

#[test]
fn unknown_joints_can_be_ignored() {
    let mut names = ros2_names();
    // An unknown joint first, so that every known one sits one place off in the message.
    names.insert(0, "arm_joint_1".into());
    let mut d = driver_with(DriverConfig {
        unknown_joints: UnknownJointPolicy::Ignore,
        ..DriverConfig::default()
    });
    let msg = joints(&names, |i| if i == 0 { 0.9 } else { distinct(i - 1) });
    d.on_joint_state(0, &msg.encode_cdr(Endian::Little))
        .unwrap();
    let f = d.on_tactile(0, &full_stream()).unwrap();
    assert_joints_in_their_slots(&d, &f);
}

#[test]
fn out_of_range_joints_are_kept_and_counted() {
    let mut d = driver();
    let msg = joints(&ros2_names(), |i| if i == 0 { 2.0 } else { 0.3 });
    d.on_joint_state(0, &msg.encode_cdr(Endian::Little))
        .unwrap();
    let f = d.on_tactile(0, &full_stream()).unwrap();
    assert!(f.data[864] > 1.0);
    assert_eq!(d.stats().joints_out_of_range, 1);
}

#[test]
fn legacy_preset_names_work() {
    let l = layout();
    let preset = l.preset("allegro-legacy").unwrap().clone();
    let mut d = Driver::new(l, &preset, DriverConfig::default()).unwrap();
    // In reverse order: the names, not the positions, place them.
    let mut names = preset.joint_names.clone();
    names.reverse();
    let n = names.len();
    let msg = joints(&names, |i| distinct(n - 1 - i));
    d.on_joint_state(0, &msg.encode_cdr(Endian::Little))
        .unwrap();
    let f = d.on_tactile(0, &full_stream()).unwrap();
    assert_joints_in_their_slots(&d, &f);
    // The ROS 2 names are unknown to the legacy preset.
    assert_eq!(
        d.on_joint_state(0, &good_joints()).unwrap_err().reason(),
        Reason::JointUnknown
    );
}

fn tare_driver(config: CalibrationConfig) -> Driver {
    driver_with(DriverConfig {
        calibration: config,
        ..DriverConfig::default()
    })
}

/// `stream(1..=15)` with taxel 0 of sensor_pos 1 (index_tip) pressed by `dz` counts.
fn pressed(dz: u16) -> Vec<u8> {
    let mut s = stream(1..=15);
    s.sensors[0].taxels[0].z += dz;
    s.encode_cdr(Endian::Little)
}

#[test]
fn the_layout_refuses_its_old_tare_setting() {
    let text = tactile_layout::builtin_text("allegro-uskin")
        .unwrap()
        .replace("tare = false", "tare = true");
    let e = Layout::from_toml_str(&text, "tared")
        .unwrap_err()
        .to_string();
    assert!(e.contains("--calibration tare"), "{e}");
}

#[test]
fn tare_waits_for_a_quiet_window_then_subtracts_its_mean() {
    let mut d = tare_driver(CalibrationConfig::new(CalibrationMode::Tare));
    d.on_joint_state(0, &good_joints()).unwrap();
    // A contact ramping up: never quiet, so no tare and no frame.
    for k in 0..6u16 {
        let e = d.on_tactile(k as u64 * MS, &pressed(k * 400)).unwrap_err();
        assert_eq!(e.reason(), Reason::Uncalibrated);
        assert!(!e.reason().is_rejection());
    }
    assert!(!d.calibration().is_tared());
    assert_eq!(d.stats().count_of(Reason::Uncalibrated), 6);
    // Released and still: five quiet messages, the fifth makes the first frame.
    for k in 0..4u64 {
        assert!(d.on_tactile((10 + k) * MS, &full_stream()).is_err());
    }
    let f = d.on_tactile(14 * MS, &full_stream()).unwrap();
    assert!(f.data[..864].iter().all(|v| *v == 0.0));
    assert!(!f.touching);
    assert_eq!(d.calibration().status().tare_stamp_ns, Some(14 * MS));
    // 655 counts is the edge; 656 touches.
    let l = d.layout().clone();
    let i = l.taxel_index(l.patch_for_sensor_pos(1).unwrap(), 0, 2);
    let f = d.on_tactile(15 * MS, &pressed(655)).unwrap();
    assert!(!f.touching);
    assert!((f.data[i] - 655.0 / 65535.0).abs() < 1e-7);
    assert_eq!(f.data.iter().take(864).filter(|v| **v != 0.0).count(), 1);
    let f = d.on_tactile(16 * MS, &pressed(900)).unwrap();
    assert!(f.touching);
    assert_eq!(d.calibration().status().frames_touching, 1);
}

#[test]
fn a_tare_is_refused_while_touching_or_moving_and_names_the_taxel() {
    let mut d = tare_driver(CalibrationConfig::new(CalibrationMode::Tare));
    d.on_joint_state(0, &good_joints()).unwrap();
    assert!(matches!(
        d.request_tare(),
        Err(TareRefusal::NotEnoughFrames { have: 0, need: 5 })
    ));
    for k in 0..5u64 {
        let _ = d.on_tactile(k * MS, &full_stream());
    }
    assert!(d.calibration().is_tared());
    // Held still while pressing: quiet, but touching by the tare.
    for k in 5..10u64 {
        let f = d.on_tactile(k * MS, &pressed(3000)).unwrap();
        assert!(f.touching);
    }
    let e = d.request_tare().unwrap_err();
    assert!(matches!(e, TareRefusal::Touching { taxel: 0, .. }), "{e}");
    let text = e.to_string();
    assert!(
        text.contains("touching") && text.contains("index.tip"),
        "{text}"
    );
    // Released: the window now mixes pressed and released frames, so it is not quiet.
    let _ = d.on_tactile(10 * MS, &full_stream());
    let e = d.request_tare().unwrap_err();
    assert!(matches!(e, TareRefusal::Moving { axis: 'z', .. }), "{e}");
    assert!(!e.to_string().contains('\n'));
    for k in 11..15u64 {
        let _ = d.on_tactile(k * MS, &full_stream());
    }
    assert_eq!(d.request_tare(), Ok(14 * MS));
    let s = d.calibration().status();
    assert_eq!((s.tares_taken, s.tares_refused), (2, 3));
    assert!(s.last_refusal.as_deref().unwrap_or("").contains("moving"));
}

#[test]
fn a_tare_taken_under_load_is_seen_when_the_load_goes() {
    let mut d = tare_driver(CalibrationConfig::new(CalibrationMode::Tare));
    d.on_joint_state(0, &good_joints()).unwrap();
    for k in 0..5u64 {
        let _ = d.on_tactile(k * MS, &pressed(3000));
    }
    assert!(d.calibration().is_tared());
    assert_eq!(d.calibration().status().below_tare, 0);
    let f = d.on_tactile(5 * MS, &full_stream()).unwrap();
    assert!(!f.touching);
    assert_eq!(d.calibration().status().below_tare, 1);
}

#[test]
fn raw_calibration_keeps_the_counts_and_still_detects_contact() {
    let mut d = driver();
    d.on_joint_state(0, &good_joints()).unwrap();
    let l = d.layout().clone();
    let i = l.taxel_index(l.patch_for_sensor_pos(1).unwrap(), 0, 2);
    // Frames from the first message on, before any tare.
    let f = d.on_tactile(0, &full_stream()).unwrap();
    assert_eq!(f.data[i], raw(1, 0, 2) as f32 / 65535.0);
    for k in 1..5u64 {
        d.on_tactile(k * MS, &full_stream()).unwrap();
    }
    let f = d.on_tactile(5 * MS, &pressed(1000)).unwrap();
    assert!(f.touching);
    assert_eq!(f.data[i], (raw(1, 0, 2) + 1000) as f32 / 65535.0);
}

#[test]
fn a_taxel_response_multiplies_each_tared_taxel_by_its_matrix() {
    let l = layout();
    let taxels = l
        .patches()
        .iter()
        .map(|p| p.taxel_cells.len())
        .sum::<usize>();
    let mut r = tactile_core::TaxelResponse::identity("seed-9", taxels, [8000.0, 8000.0, 16000.0]);
    // Taxel 0 of the first patch (index_tip, sensor_pos 1): gain 2 on x, z leaking into y.
    r.taxels[0] = [[2.0, 0.0, 0.0], [0.0, 1.0, -0.5], [0.0, 0.0, 1.0]];
    let mut d = driver_with(DriverConfig {
        calibration: CalibrationConfig::new(CalibrationMode::Tare),
        response: Some(Arc::new(r.clone())),
        ..DriverConfig::default()
    });
    assert_eq!(d.calibration().response_hand(), Some("seed-9"));
    d.on_joint_state(0, &good_joints()).unwrap();
    for k in 0..4u64 {
        assert!(d.on_tactile(k * MS, &full_stream()).is_err());
    }
    d.on_tactile(4 * MS, &full_stream()).unwrap();
    let mut s = stream(1..=15);
    s.sensors[0].taxels[0].x += 100;
    s.sensors[0].taxels[0].y += 30;
    s.sensors[0].taxels[0].z += 400;
    s.sensors[1].taxels[3].z += 200;
    let f = d.on_tactile(5 * MS, &s.encode_cdr(Endian::Little)).unwrap();
    let p0 = l.patch_for_sensor_pos(1).unwrap();
    let at = |p, k, a| f.data[l.taxel_index(p, k, a)] * 65535.0;
    assert!((at(p0, 0, 0) - 200.0).abs() < 1e-2);
    assert!((at(p0, 0, 1) - (30.0 - 200.0)).abs() < 1e-2);
    assert!((at(p0, 0, 2) - 400.0).abs() < 1e-2);
    // The identity elsewhere.
    let p1 = l.patch_for_sensor_pos(2).unwrap();
    assert!((at(p1, 3, 2) - 200.0).abs() < 1e-2);
    assert_eq!(f.data.iter().take(864).filter(|v| **v != 0.0).count(), 4);

    // Refused in raw mode, and with the wrong number of taxels.
    let preset = l.preset(tactile_layout::DEFAULT_PRESET).unwrap().clone();
    let e = Driver::new(
        l.clone(),
        &preset,
        DriverConfig {
            response: Some(Arc::new(r.clone())),
            ..DriverConfig::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("taxel response") && e.contains("raw"), "{e}");
    r.taxels.pop();
    let e = Driver::new(
        l.clone(),
        &preset,
        DriverConfig {
            calibration: CalibrationConfig::new(CalibrationMode::Tare),
            response: Some(Arc::new(r)),
            ..DriverConfig::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("239 taxel matrices"), "{e}");
}

#[test]
fn the_drift_tracker_follows_the_offset_only_without_contact() {
    let mut c = CalibrationConfig::new(CalibrationMode::Tare);
    c.drift_time_constant_s = Some(1.0);
    let mut d = tare_driver(c);
    let l = d.layout().clone();
    let i = l.taxel_index(l.patch_for_sensor_pos(1).unwrap(), 0, 2);
    d.on_joint_state(0, &good_joints()).unwrap();
    for k in 0..5u64 {
        let _ = d.on_tactile(k * MS, &full_stream());
    }
    // A 300-count drift (below contact) held for 3 s in 10 ms steps: the offset follows to
    // within exp(-3) of it.
    let mut last = 0.0;
    for k in 0..300u64 {
        d.on_joint_state(5 * MS + k * 10 * MS, &good_joints())
            .unwrap();
        let f = d.on_tactile(5 * MS + k * 10 * MS, &pressed(300)).unwrap();
        last = f.data[i] * 65535.0;
    }
    assert!(last < 300.0 * 0.06, "{last}");
    // A contact does not move the offset.
    let before = last;
    for k in 300..400u64 {
        d.on_joint_state(5 * MS + k * 10 * MS, &good_joints())
            .unwrap();
        let f = d.on_tactile(5 * MS + k * 10 * MS, &pressed(3000)).unwrap();
        assert!(f.touching);
        last = f.data[i] * 65535.0 - 2700.0;
    }
    assert!((last - before).abs() < 1.0, "{last} {before}");
}

#[test]
fn bad_calibration_settings_are_refused_by_name() {
    let l = layout();
    let preset = l.preset(tactile_layout::DEFAULT_PRESET).unwrap().clone();
    let mut c = CalibrationConfig::new(CalibrationMode::Tare);
    c.window_frames = 1;
    let config = DriverConfig {
        calibration: c,
        ..DriverConfig::default()
    };
    let e = Driver::new(l, &preset, config).unwrap_err().to_string();
    assert!(e.contains("window_frames"), "{e}");
}

#[test]
fn frames_can_be_filled_in_place() {
    let mut d = driver();
    d.on_joint_state(0, &good_joints()).unwrap();
    let mut frame = HandFrame::zeros(d.layout());
    d.on_tactile_into(5, &full_stream(), &mut frame).unwrap();
    let again = d.on_tactile(5, &full_stream()).unwrap();
    assert_eq!(frame, again);
}

#[test]
fn every_error_message_is_one_line() {
    // Names from the input carry line breaks and quotes: the message must still be one line.
    let name = "evil\njoint\r\"x\"".to_string();
    let errors = [
        DriverError::Cdr {
            input: Input::Tactile,
            source: CdrError::Truncated {
                needed: 4,
                remaining: 1,
                at: 9,
            },
        },
        DriverError::Cdr {
            input: Input::Joints,
            source: CdrError::Deserializer {
                reason: "sequence longer than the limit".into(),
            },
        },
        DriverError::UnknownSensorPos { sensor_pos: 99 },
        DriverError::DuplicateSensorPos {
            sensor_pos: 1,
            patch: "index_tip".into(),
        },
        DriverError::TaxelCount {
            sensor_pos: 1,
            patch: "index_tip".into(),
            expected: 16,
            got: 3,
        },
        DriverError::MissingPatches {
            missing: 2,
            first: "thumb_tip".into(),
        },
        DriverError::NoJointState,
        DriverError::StaleJointState {
            age_ns: 1,
            limit_ns: 0,
        },
        DriverError::JointUnknown { name: name.clone() },
        DriverError::JointMissing { name: name.clone() },
        DriverError::JointDuplicate { name: name.clone() },
        DriverError::JointNotFinite {
            name: name.clone(),
            value: f64::NAN,
        },
        DriverError::JointLengths {
            names: 1,
            positions: 2,
        },
        DriverError::Uncalibrated { need: 5 },
        DriverError::Calibration {
            reason: "a tare of 880 values is needed".into(),
        },
        DriverError::TareLength {
            expected: 880,
            got: 3,
        },
        DriverError::UnsupportedLayout {
            layout: "two-axis".into(),
            channels: 2,
        },
    ];
    // Every variant once: a variant added to DriverError without a case here fails to
    // compile, and the count below fails if one is listed twice.
    let variant = |e: &DriverError| match e {
        DriverError::Cdr { input, .. } => match input {
            Input::Tactile => 0,
            Input::Joints => 1,
        },
        DriverError::UnknownSensorPos { .. } => 2,
        DriverError::DuplicateSensorPos { .. } => 3,
        DriverError::TaxelCount { .. } => 4,
        DriverError::MissingPatches { .. } => 5,
        DriverError::NoJointState => 6,
        DriverError::StaleJointState { .. } => 7,
        DriverError::JointUnknown { .. } => 8,
        DriverError::JointMissing { .. } => 9,
        DriverError::JointDuplicate { .. } => 10,
        DriverError::JointNotFinite { .. } => 11,
        DriverError::JointLengths { .. } => 12,
        DriverError::Uncalibrated { .. } => 13,
        DriverError::Calibration { .. } => 14,
        DriverError::TareLength { .. } => 15,
        DriverError::UnsupportedLayout { .. } => 16,
    };
    let kinds: std::collections::BTreeSet<i32> = errors.iter().map(variant).collect();
    assert_eq!(kinds.len(), errors.len());
    for e in &errors {
        let text = e.to_string();
        assert!(!text.contains('\n') && !text.contains('\r'), "{text:?}");
        assert!(!text.is_empty());
        assert!(!e.reason().as_str().is_empty());
    }
}

#[test]
fn a_given_tare_is_used_from_the_first_message_and_checked_for_length() {
    let mut d = tare_driver(CalibrationConfig::new(CalibrationMode::Tare));
    let l = d.layout().clone();
    assert_eq!(
        d.set_tare(&[0.0; 3], 0).unwrap_err().reason(),
        Reason::Config
    );
    // The raw counts of `full_stream` as the offset: its frames are all zero at once.
    let mut baseline = vec![0.0f32; l.map_len()];
    for (p, patch) in l.patches().iter().enumerate() {
        for k in 0..patch.taxels() {
            for axis in 0..3 {
                baseline[l.taxel_index(p, k, axis)] = raw(patch.sensor_pos, k, axis) as f32;
            }
        }
    }
    d.set_tare(&baseline, 0).unwrap();
    d.on_joint_state(0, &good_joints()).unwrap();
    let f = d.on_tactile(0, &full_stream()).unwrap();
    assert!(f.data[..864].iter().all(|v| *v == 0.0));
    assert_eq!(d.calibration().status().tare_stamp_ns, Some(0));
}

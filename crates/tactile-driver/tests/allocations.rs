//! Once its buffers have their sizes, the driver makes frames without allocating: the walk
//! over the message bytes (`tactile_driver::wire`), the pairing and the frame it fills.
//! This test binary counts the heap allocations of each thread.

use std::sync::Arc;

use tactile_driver::{Driver, DriverConfig, HandFrame};
use tactile_layout::Layout;
use tactile_msgs::cdr::Endian;
use tactile_msgs::sensor_msgs::msg::JointState;
use tactile_msgs::xela_server_ros2::msg::{Forces, SensStream, SensorFull, Taxel};
use tactile_msgs::RosMessage;

#[global_allocator]
static GLOBAL: tactile_alloc::Counting<std::alloc::System> =
    tactile_alloc::Counting::per_thread(std::alloc::System);

fn allocations() -> u64 {
    tactile_alloc::thread_allocations()
}

#[test]
fn frames_are_made_without_allocating_once_warm() {
    frames_without_allocating(DriverConfig::default());
}

/// Tared, and each taxel multiplied by its response matrix.
#[test]
fn tared_and_response_corrected_frames_are_made_without_allocating() {
    let layout = Layout::default_layout().unwrap();
    let taxels = layout.patches().iter().map(|p| p.taxels()).sum();
    let mut response =
        tactile_core::TaxelResponse::identity("test", taxels, [8000.0, 8000.0, 16000.0]);
    for m in &mut response.taxels {
        m[0][2] = -0.1;
        m[2][2] = 1.2;
    }
    frames_without_allocating(DriverConfig {
        calibration: tactile_driver::CalibrationConfig::new(tactile_driver::CalibrationMode::Tare),
        response: Some(Arc::new(response)),
        ..DriverConfig::default()
    });
}

fn frames_without_allocating(config: DriverConfig) {
    let layout = Arc::new(Layout::default_layout().unwrap());
    let preset = layout
        .preset(tactile_layout::DEFAULT_PRESET)
        .unwrap()
        .clone();
    let mut driver = Driver::new(layout.clone(), &preset, config).unwrap();
    // Ten different tactile messages (every patch, forces included, as xela_server_ros2
    // sends them) and joint states, encoded before counting.
    let tactile: Vec<Vec<u8>> = (0..10u16)
        .map(|k| {
            SensStream {
                sensors: layout
                    .patches()
                    .iter()
                    .map(|p| SensorFull {
                        message: u32::from(k),
                        time: f64::from(k) * 0.01,
                        model: "uSPa46".into(),
                        sensor_pos: p.sensor_pos,
                        taxels: (0..p.taxels() as u16)
                            .map(|t| Taxel {
                                x: 20_000 + k * 31 + t,
                                y: 21_000 + k * 17 + t,
                                z: 22_000 + k * 7 + t,
                            })
                            .collect(),
                        forces: (0..p.taxels())
                            .map(|_| Forces {
                                x: 0.1,
                                y: 0.2,
                                z: 0.3,
                            })
                            .collect(),
                    })
                    .collect(),
            }
            .encode_cdr(Endian::Little)
        })
        .collect();
    let joints: Vec<Vec<u8>> = (0..10)
        .map(|k| {
            JointState {
                name: preset.joint_names.clone(),
                position: (0..preset.joint_names.len())
                    .map(|i| 0.1 + 0.01 * (i + k) as f64)
                    .collect(),
                ..JointState::default()
            }
            .encode_cdr(Endian::Little)
        })
        .collect();
    let mut frame = HandFrame::zeros(&layout);
    let mut feed = |i: usize, frame: &mut HandFrame| {
        let t = 1_000_000_000 + i as u64 * 10_000_000;
        driver.on_joint_state(t, &joints[i % 10]).unwrap();
        driver.on_tactile_into(t + 1, &tactile[i % 10], frame)
    };
    // Warm, and tared where the calibration tares (its first quiet window).
    for i in 0..20 {
        let _ = feed(i, &mut frame);
    }
    let before = allocations();
    for i in 20..1020 {
        feed(i, &mut frame).unwrap();
    }
    assert_eq!(allocations() - before, 0, "allocations in 1 000 frames");
    assert!(driver.stats().frames >= 1000);
}

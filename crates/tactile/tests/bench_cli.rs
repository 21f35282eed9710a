//! `tactile bench`'s pieces the comparison script relies on: `predict` (fast and candle
//! agree), `plan` (the architecture JSON other implementations are built from), `latency`
//! (the fast path allocates nothing per call) and `accuracy`'s argument checks.

mod common;

use candle_core::Device;
use common::tactile;
use tactile_layout::Layout;
use tactile_model::{Arch, Model, NetConfig, Task};

fn read_f32(path: &std::path::Path) -> Vec<f32> {
    std::fs::read(path)
        .unwrap()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[test]
fn bench_predict_plan_and_latency() {
    let dir = tempfile::tempdir().unwrap();
    let layout = Layout::default_layout().unwrap();
    let labels: Vec<String> = (0..5).map(|i| format!("o{i}")).collect();
    let config = NetConfig {
        standardize: true,
        ..NetConfig::new(Arch::IX, labels.len())
    };
    let model = Model::new_random(&layout, config, Task::Object, labels, 3, &Device::Cpu).unwrap();
    let model_path = dir.path().join("m.safetensors");
    model.save(&model_path).unwrap();
    let frames: Vec<f32> = (0..4 * layout.len())
        .map(|i| ((i * 37) % 101) as f32 / 150.0)
        .collect();
    let frames_path = dir.path().join("frames.f32");
    let bytes: Vec<u8> = frames.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&frames_path, bytes).unwrap();

    let mut outs = Vec::new();
    for backend in ["fast", "candle", "fast-bf16"] {
        let out = dir.path().join(format!("{backend}.f32"));
        let st = tactile()
            .args(["bench", "predict", "--model"])
            .arg(&model_path)
            .args(["--backend", backend, "--frames"])
            .arg(&frames_path)
            .arg("--out")
            .arg(&out)
            .status()
            .unwrap();
        assert!(st.success(), "bench predict --backend {backend}");
        let p = read_f32(&out);
        assert_eq!(p.len(), 4 * 5);
        outs.push(p);
    }
    let diff = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    };
    assert!(diff(&outs[0], &outs[1]) <= 2e-5, "fast vs candle");
    assert!(diff(&outs[2], &outs[1]) <= 0.05, "bf16 vs candle");

    let out = tactile()
        .args(["bench", "plan", "--model"])
        .arg(&model_path)
        .output()
        .unwrap();
    assert!(out.status.success());
    let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(plan["arch"], "IX");
    assert_eq!(plan["convs"].as_array().unwrap().len(), 3);
    assert_eq!(plan["frame_len"], layout.len());
    let region = &plan["convs"][0]["regions"][0];
    let cells = region["cells"].as_array().unwrap().len() as u64;
    assert_eq!(
        cells,
        region["in_h"].as_u64().unwrap() * region["in_w"].as_u64().unwrap()
    );

    let out = tactile()
        .args(["bench", "latency", "--iters", "200", "--json", "--model"])
        .arg(&model_path)
        .output()
        .unwrap();
    assert!(out.status.success());
    let lat: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(lat["allocations_per_call"], 0.0, "{lat}");
    assert_eq!(lat["backend"], "fast", "{lat}");
    assert_eq!(lat["calls"], 200, "every asked iteration is timed: {lat}");
    let figure = |key: &str| {
        let v = lat[key].as_f64().unwrap_or(f64::NAN);
        assert!(v.is_finite() && v > 0.0, "{key}: {lat}");
        v
    };
    let (p50, p99, mean) = (figure("p50_us"), figure("p99_us"), figure("mean_us"));
    assert!(p50 <= p99, "p50 above p99: {lat}");
    // More than half of the calls took at least p50, so the mean is over half of it.
    assert!(mean > p50 / 2.0, "mean {mean} against p50 {p50}: {lat}");

    // Frames that are not whole frames are refused, not a panic.
    std::fs::write(&frames_path, [0u8; 10]).unwrap();
    let out = tactile()
        .args(["bench", "predict", "--model"])
        .arg(&model_path)
        .arg("--frames")
        .arg(&frames_path)
        .arg("--out")
        .arg(dir.path().join("x.f32"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a whole number"));
}

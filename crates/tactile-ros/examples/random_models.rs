//! Writes untrained (seeded random) object and properties models, for trying the daemon and
//! the demo before trained models exist.
//!
//! usage: cargo run -p tactile-ros --example random_models -- OUT_DIR label1,label2,...

use std::path::PathBuf;

use tactile_dataset::{Task, PROPERTY_LABELS};
use tactile_layout::Layout;
use tactile_model::{Arch, Model, NetConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(args.next().ok_or("usage: random_models OUT_DIR LABELS")?);
    let labels: Vec<String> = args
        .next()
        .ok_or("usage: random_models OUT_DIR LABELS")?
        .split(',')
        .map(str::to_string)
        .collect();
    std::fs::create_dir_all(&out)?;
    let layout = Layout::default_layout()?;
    let dev = candle_core::Device::Cpu;
    let cfg = NetConfig::new(Arch::IV, labels.len());
    Model::new_random(&layout, cfg, Task::Object, labels, 1, &dev)?
        .save(&out.join("random-object.safetensors"))?;
    let props = PROPERTY_LABELS.iter().map(|s| s.to_string()).collect();
    Model::new_random(
        &layout,
        NetConfig::new(Arch::IV, 9),
        Task::Properties,
        props,
        2,
        &dev,
    )?
    .save(&out.join("random-properties.safetensors"))?;
    println!("{}", out.display());
    Ok(())
}

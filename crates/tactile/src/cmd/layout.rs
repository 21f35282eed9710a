use std::io::Write;
use std::process::ExitCode;

use anyhow::Result;

use super::LayoutArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Layout name or path (same as --layout).
    #[arg(value_name = "NAME|PATH", conflicts_with = "layout")]
    name: Option<String>,
    #[command(flatten)]
    layout: LayoutArgs,
    /// Print JSON: name, hash, len and one entry per frame index.
    #[arg(long)]
    json: bool,
}

#[derive(serde::Serialize)]
struct LayoutJson<'a> {
    name: &'a str,
    hash: &'a str,
    preset: &'a str,
    len: usize,
    rows: usize,
    cols: usize,
    channels: &'a [String],
    entries: Vec<tactile_layout::Entry>,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let mut la = args.layout.clone();
    if let Some(n) = args.name {
        la.layout = n;
    }
    let (layout, preset) = la.load()?;
    let mut out = std::io::stdout().lock();
    if args.json {
        let doc = LayoutJson {
            name: layout.name(),
            hash: layout.hash(),
            preset: &preset.name,
            len: layout.len(),
            rows: layout.rows(),
            cols: layout.cols(),
            channels: layout.channels(),
            entries: layout.entries(&preset),
        };
        serde_json::to_writer_pretty(&mut out, &doc)?;
        writeln!(out)?;
        return Ok(ExitCode::SUCCESS);
    }
    writeln!(out, "layout  {}  ({})", layout.name(), layout.description())?;
    writeln!(out, "hash    {}", layout.hash())?;
    writeln!(
        out,
        "frame   {} values: hand map {} rows x {} cols x {} channels ({}) = {}, then {} joints",
        layout.len(),
        layout.rows(),
        layout.cols(),
        layout.channels().len(),
        layout.channels().join(", "),
        layout.map_len(),
        layout.joints().len()
    )?;
    writeln!(
        out,
        "preset  {}  tactile {}  joints {}",
        preset.name, preset.tactile_topic, preset.joint_topic
    )?;
    writeln!(out)?;
    writeln!(
        out,
        "{:<12} {:>10} {:>6} {:>8} {:>7}",
        "patch", "sensor_pos", "rows", "cols@", "taxels"
    )?;
    for p in layout.patches() {
        writeln!(
            out,
            "{:<12} {:>10} {:>6} {:>8} {:>7}",
            p.name,
            p.sensor_pos,
            format!("{}-{}", p.row, p.row + p.rows - 1),
            format!("{}-{}", p.col, p.col + p.cols - 1),
            p.taxels()
        )?;
    }
    writeln!(out)?;
    writeln!(
        out,
        "{:<6} {:<12} {:<10} {:>8} {:>8}",
        "index", "joint", "finger", "lower", "upper"
    )?;
    for (slot, j) in layout.joints().iter().enumerate() {
        writeln!(
            out,
            "{:<6} {:<12} {:<10} {:>8} {:>8}",
            layout.joint_index(slot),
            preset.joint_names[slot],
            format!("{} j{}", layout.fingers()[j.finger].name, j.joint),
            j.lower,
            j.upper
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

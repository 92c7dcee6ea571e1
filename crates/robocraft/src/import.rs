//! `robocraft import`: a rig's ROS 2 recording (MCAP) to an episode folder that `perceive
//! --data` and `train --on perceived` read as they read a rendered collection.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use robocraft_rig::{import, ImportProgress, Rig};

/// Arguments of `robocraft import`.
#[derive(Args)]
pub struct ImportArgs {
    /// The recording: an MCAP file of CDR-encoded ROS 2 messages (per camera an aligned depth
    /// and colour `sensor_msgs/Image`, or a coloured `sensor_msgs/PointCloud2`, with its
    /// `sensor_msgs/CameraInfo`; the end effector's
    /// `geometry_msgs/PoseStamped` or `tf2_msgs/TFMessage`; the opening as
    /// `sensor_msgs/JointState` or `std_msgs/Float64`).
    pub recording: PathBuf,
    /// The rig: topics, each camera's and the robot base's pose in the table frame, the
    /// fingers, the workspace (docs/cli.md shows one).
    #[arg(long)]
    pub rig: PathBuf,
    /// The episode folder to write (frame sets, tools.npy, episode.json, import.json).
    #[arg(long)]
    pub out: PathBuf,
    /// Print the import's report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs `robocraft import`.
pub fn run(args: &ImportArgs) -> Result<()> {
    let rig = Rig::read(&args.rig)?;
    let bar = ProgressBar::new_spinner();
    bar.set_style(
        ProgressStyle::with_template("{spinner} import {msg} · {elapsed}")
            .expect("a valid template"),
    );
    if args.json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let report = import(&args.recording, &rig, &args.out, &mut |p| match p {
        ImportProgress::Scanned(n) => bar.set_message(format!("scanning: {n} messages")),
        ImportProgress::Written { done, total } => {
            if bar.length() != Some(total as u64) {
                bar.set_style(
                    ProgressStyle::with_template(
                        "{spinner} import [{bar:30}] {pos}/{len} frame sets · {per_sec} · eta {eta}",
                    )
                    .expect("a valid template")
                    .progress_chars("=> "),
                );
                bar.set_length(total as u64);
            }
            bar.set_position(done as u64);
        }
    })
    .with_context(|| format!("importing {}", args.recording.display()))?;
    bar.finish_and_clear();
    let json = serde_json::to_string_pretty(&report)?;
    robocraft_geom::io::write_atomic(&args.out.join("import.json"), json.as_bytes())
        .with_context(|| format!("writing {}", args.out.join("import.json").display()))?;
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    eprintln!(
        "imported {} frame sets in {} grips from {} messages in {:.1} s ({:.1} frame sets/s) into {}",
        report.frame_sets,
        report.grips,
        report.messages,
        report.seconds,
        report.frame_sets as f64 / report.seconds.max(1e-9),
        args.out.display()
    );
    if !report.dropped.is_empty() {
        let lost: Vec<String> = report
            .dropped
            .iter()
            .map(|(t, n)| format!("{n} without {t}"))
            .collect();
        eprintln!("  frames dropped: {}", lost.join(", "));
    }
    if report.outside_grips > 0 {
        eprintln!(
            "  {} matched frames outside every grip (the arm travelling) not kept",
            report.outside_grips
        );
    }
    if let Some(t) = &report.truncated {
        eprintln!("  the recording is cut: {t}");
    }
    Ok(())
}

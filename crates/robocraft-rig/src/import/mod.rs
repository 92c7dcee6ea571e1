//! `robocraft import`: a ROS 2 recording (MCAP, CDR messages) to an episode folder like
//! `collect --render`'s. Two passes over the memory-mapped file: the first reads every stamp,
//! the camera calibrations, the gripper's poses and openings, matches them into frame sets and
//! finds the grips; the second decodes only the images of the frames kept and writes each
//! frame set as soon as its images are in, so memory holds a few frame sets, not the recording.

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use robocraft_data::{frame_dir, Episode, EpisodeMeta, FrameMeta, EPISODE_FORMAT};
use robocraft_geom::{Camera, Intrinsics};
use robocraft_rgbd::{write_frame_set, RgbdImage, ToolState};
use robocraft_sim::{FingerSpec, GripPhase, Scene};
use serde::Serialize;

use crate::config::{to_pose, Rig};
use crate::error::{Result, RigError};
use crate::grips::find_grips;
pub use crate::grips::grip_of_pose;
use crate::msgs::{Image, PointCloud2};

/// What an import did, for the report and `import.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ImportReport {
    /// Messages read.
    pub messages: usize,
    /// Frame sets matched (every rig stream within the tolerance of the first camera's depth).
    pub matched: usize,
    /// Frame sets written (those inside a grip).
    pub frame_sets: usize,
    /// Grips recovered from the gripper's opening.
    pub grips: usize,
    /// Reference frames dropped because a stream had no message within the tolerance, by
    /// the topic that lacked one.
    pub dropped: Vec<(String, usize)>,
    /// Matched frames outside every grip (the arm travelling with the gripper open), not kept.
    pub outside_grips: usize,
    /// Where and why reading stopped early, if the file is cut or damaged.
    pub truncated: Option<String>,
    /// Things a user should know (distortion ignored, …).
    pub warnings: Vec<String>,
    /// Wall-clock time, s.
    pub seconds: f64,
}

/// Progress of an import.
#[derive(Clone, Copy, Debug)]
pub enum ImportProgress {
    /// The first pass has read this many messages.
    Scanned(usize),
    /// The second pass has written `done` of `total` frame sets.
    Written {
        /// Frame sets written.
        done: usize,
        /// Frame sets to write.
        total: usize,
    },
}

mod scan;
use scan::{match_frames, message_error, open_stream, roles, scan, Scan};

/// Each camera of the rig with the intrinsics its `CameraInfo` gives.
fn cameras(rig: &Rig, scan: &Scan, report: &mut ImportReport) -> Result<Vec<Camera>> {
    rig.config
        .cameras
        .iter()
        .enumerate()
        .map(|(c, cam)| {
            let info = &scan.info[&c];
            if info.d.iter().any(|&v| v != 0.0) {
                report.warnings.push(format!(
                    "{}: distortion {:?} ignored; perception takes the images as rectified",
                    cam.info_topic, info.d
                ));
            }
            let camera = Camera {
                name: cam.name.clone(),
                intrinsics: Intrinsics {
                    width: info.width,
                    height: info.height,
                    fx: info.k[0] as f32,
                    fy: info.k[4] as f32,
                    cx: info.k[2] as f32,
                    cy: info.k[5] as f32,
                },
                world_from_camera: rig.table_from_camera[c],
                depth_scale: cam.depth_scale,
            };
            camera
                .validate()
                .map_err(|e| message_error(&cam.info_topic, info.header.stamp, e.to_string()))?;
            Ok(camera)
        })
        .collect()
}

/// Imports `recording` into the episode folder `out` (created; an episode already there is
/// replaced).
pub fn import(
    recording: &Path,
    rig: &Rig,
    out: &Path,
    progress: &mut dyn FnMut(ImportProgress),
) -> Result<ImportReport> {
    let start = Instant::now();
    let file =
        std::fs::File::open(recording).map_err(|e| RigError::file(recording, e.to_string()))?;
    // SAFETY: the file is only read; a recording changed by another process while it is
    // imported gives garbage messages, which decoding reports, not undefined behaviour in safe
    // code that only sees the bytes.
    let map = unsafe { memmap2::Mmap::map(&file) }
        .map_err(|e| RigError::file(recording, format!("cannot map: {e}")))?;
    let roles = roles(rig)?;
    let scan = scan(recording, &map, rig, &roles, progress)?;
    let mut report = ImportReport {
        messages: scan.messages,
        truncated: scan.truncated.clone(),
        ..ImportReport::default()
    };
    if let Some(t) = &report.truncated {
        tracing::warn!("{}: {t}; importing what was read", recording.display());
    }
    let frames = match_frames(&scan, rig, &mut report);
    let gaps: Vec<f64> = frames.iter().map(|f| f.gap).collect();
    let found = find_grips(&gaps, rig);
    if found.is_empty() {
        return Err(RigError::Empty(format!(
            "{}: no grip in the gripper's opening ({} matched frame sets; a grip is the gap \
             below {} m)",
            recording.display(),
            frames.len(),
            rig.config.opening - rig.config.grip_threshold
        )));
    }
    let cameras = cameras(rig, &scan, &mut report)?;

    // The frames kept, in order, with their grip and phase.
    let mut kept: Vec<(usize, usize, GripPhase)> = Vec::new();
    let mut grips = Vec::with_capacity(found.len());
    for (k, g) in found.iter().enumerate() {
        if let Some(s) = g.start {
            kept.push((s, k, GripPhase::Start));
        }
        for t in g.first..=g.last {
            let phase = if t <= g.closed {
                GripPhase::Close
            } else {
                GripPhase::Open
            };
            kept.push((t, k, phase));
        }
        let c = &frames[g.closed];
        grips.push(grip_of_pose(&c.table_from_grip, c.gap));
    }
    report.outside_grips = frames.len() - kept.len();
    report.grips = grips.len();
    let t0 = frames[kept[0].0].stamp;
    let spec = &rig.config.fingers;
    let tools: Vec<Vec<ToolState>> = kept
        .iter()
        .map(|&(t, _, _)| {
            rig.finger_poses(&frames[t].table_from_grip, frames[t].gap)
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    ToolState::finger(i, &to_pose(p), spec.shape, spec.radius, spec.length)
                })
                .collect()
        })
        .collect();

    // Second pass: the images of the kept frames, each set written once complete.
    let cams = cameras.len();
    let streams: Vec<usize> = rig
        .config
        .cameras
        .iter()
        .map(|c| c.streams().len())
        .collect();
    let per_set: usize = streams.iter().sum();
    let mut wanted: HashMap<usize, (usize, usize, usize)> = HashMap::new();
    for (k, &(t, _, _)) in kept.iter().enumerate() {
        for (c, pair) in frames[t].images.iter().enumerate() {
            for (i, &ordinal) in pair.iter().enumerate().take(streams[c]) {
                wanted.insert(ordinal, (k, c, i));
            }
        }
    }
    let mut pending: HashMap<usize, (Vec<RgbdImage>, usize)> = HashMap::new();
    let mut written = 0;
    for (ordinal, message) in open_stream(&map, recording)?.enumerate() {
        if written == kept.len() {
            break;
        }
        let Ok(message) = message else { break };
        let Some(&(k, c, i)) = wanted.get(&ordinal) else {
            continue;
        };
        let topic = message.channel.topic.as_str();
        let size = (cameras[c].intrinsics.width, cameras[c].intrinsics.height);
        if rig.config.cameras[c].points_topic.is_some() {
            let cloud = PointCloud2::decode(&message.data)
                .map_err(|e| message_error(topic, message.log_time as i64, e.0))?;
            let k_ = &cameras[c].intrinsics;
            let (depth, color) = cloud
                .project(
                    [size.0, size.1],
                    [k_.fx, k_.fy, k_.cx, k_.cy],
                    cameras[c].depth_scale,
                )
                .map_err(|e| message_error(topic, cloud.header.stamp, e))?;
            let entry = pending
                .entry(k)
                .or_insert_with(|| (vec![RgbdImage::default(); cams], 0));
            entry.0[c] = RgbdImage {
                width: size.0 as usize,
                height: size.1 as usize,
                depth,
                color,
            };
            entry.1 += 1;
        } else {
            let im = Image::decode(&message.data)
                .map_err(|e| message_error(topic, message.log_time as i64, e.0))?;
            if (im.width, im.height) != size {
                return Err(message_error(
                    topic,
                    im.header.stamp,
                    format!(
                        "is {}x{} but its camera info says {}x{} (depth must be aligned to colour)",
                        im.width, im.height, size.0, size.1
                    ),
                ));
            }
            let entry = pending
                .entry(k)
                .or_insert_with(|| (vec![RgbdImage::default(); cams], 0));
            let slot = &mut entry.0[c];
            slot.width = im.width as usize;
            slot.height = im.height as usize;
            if i == 0 {
                slot.depth = im
                    .depth_units(cameras[c].depth_scale)
                    .map_err(|e| message_error(topic, im.header.stamp, e))?;
            } else {
                slot.color = im
                    .rgb()
                    .map_err(|e| message_error(topic, im.header.stamp, e))?;
            }
            entry.1 += 1;
        }
        if pending.get(&k).is_some_and(|e| e.1 == per_set) {
            let (images, _) = pending.remove(&k).expect("pending");
            let refs: Vec<&RgbdImage> = images.iter().collect();
            write_frame_set(&frame_dir(out, k), &cameras, &refs, &tools[k])?;
            written += 1;
            progress(ImportProgress::Written {
                done: written,
                total: kept.len(),
            });
        }
    }
    if written < kept.len() {
        return Err(RigError::file(
            recording,
            format!(
                "only {written} of {} frame sets could be read back (the file changed or is cut \
                 inside a chunk)",
                kept.len()
            ),
        ));
    }
    report.frame_sets = written;

    let mut scene = Scene::default();
    let finger = FingerSpec {
        shape: spec.shape,
        radius: spec.radius,
        length: spec.length,
        ..FingerSpec::default()
    };
    scene.fingers = [finger.clone(), finger];
    scene.gripper.opening = rig.config.opening;
    let frames_meta: Vec<FrameMeta> = kept
        .iter()
        .zip(&tools)
        .map(|(&(t, grip, phase), tools)| FrameMeta {
            time: (frames[t].stamp - t0) as f64 * 1e-9,
            grip,
            phase,
            tools: tools.iter().map(|s| s.pose).collect(),
        })
        .collect();
    let tools_flat: Vec<f32> = frames_meta
        .iter()
        .flat_map(|f| f.tools.iter().flatten().copied())
        .collect();
    report.seconds = start.elapsed().as_secs_f64();
    let episode = Episode {
        meta: EpisodeMeta {
            format: EPISODE_FORMAT,
            scene,
            seed: None,
            episode: None,
            frame_sets: true,
            recording: Some(recording.file_name().map_or_else(
                || recording.display().to_string(),
                |n| n.to_string_lossy().into(),
            )),
            grips,
            particles: 0,
            tracked: Vec::new(),
            frames: frames_meta,
            substeps: 0,
            sim_seconds: 0.0,
            wall_seconds: report.seconds,
        },
        gt: Vec::new(),
        tools: tools_flat,
        gt_full: Vec::new(),
    };
    episode.write(out)?;
    Ok(report)
}

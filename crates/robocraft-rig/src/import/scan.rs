//! The first pass over a recording: every rig topic's stamps, the calibrations, poses and
//! openings, and their matching into frame sets.

use std::collections::HashMap;
use std::path::Path;

use mcap::read::Options;
use mcap::MessageStream;
use nalgebra::Isometry3;

use super::{ImportProgress, ImportReport};
use crate::config::{isometry, Rig};
use crate::error::{Result, RigError};
use crate::msgs::{
    header_stamp, CameraInfo, Float64, Image, JointState, Nanos, PointCloud2, PoseStamped,
    TfMessage,
};

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Role {
    Depth(usize),
    Color(usize),
    Points(usize),
    Info(usize),
    Pose,
    Opening,
}

/// One matched frame set.
#[derive(Clone, Debug)]
pub(super) struct Matched {
    pub(super) stamp: Nanos,
    /// Message ordinals of each camera's depth and colour image.
    pub(super) images: Vec<[usize; 2]>,
    pub(super) table_from_grip: Isometry3<f64>,
    pub(super) gap: f64,
}

/// What the first pass collects.
#[derive(Default)]
pub(super) struct Scan {
    pub(super) stamps: HashMap<usize, Vec<(Nanos, usize)>>,
    pub(super) info: HashMap<usize, CameraInfo>,
    pub(super) poses: Vec<(Nanos, Isometry3<f64>)>,
    pub(super) openings: Vec<(Nanos, f64)>,
    pub(super) messages: usize,
    pub(super) truncated: Option<String>,
}

fn expected_types(role: Role, rig: &Rig) -> &'static [&'static str] {
    match role {
        Role::Depth(_) | Role::Color(_) => &[Image::TYPE],
        Role::Points(_) => &[PointCloud2::TYPE],
        Role::Info(_) => &[CameraInfo::TYPE],
        Role::Pose => {
            if rig.config.gripper.tf_child_frame.is_some() {
                &[TfMessage::TYPE]
            } else {
                &[PoseStamped::TYPE]
            }
        }
        Role::Opening => &[JointState::TYPE, Float64::TYPE],
    }
}

/// The ROS 1-style `pkg/Type` names some writers use, read as ROS 2's `pkg/msg/Type`.
fn normalise_type(name: &str) -> String {
    match name.split('/').collect::<Vec<_>>()[..] {
        [pkg, ty] => format!("{pkg}/msg/{ty}"),
        _ => name.to_string(),
    }
}

pub(super) fn roles(rig: &Rig) -> Result<HashMap<String, Role>> {
    let mut map = HashMap::new();
    let mut add = |topic: &str, role: Role| -> Result<()> {
        if map.insert(topic.to_string(), role).is_some() {
            return Err(RigError::topic(topic, "is named twice in the rig"));
        }
        Ok(())
    };
    for (c, cam) in rig.config.cameras.iter().enumerate() {
        match &cam.points_topic {
            Some(points) => add(points, Role::Points(c))?,
            None => {
                add(&cam.depth_topic, Role::Depth(c))?;
                add(&cam.color_topic, Role::Color(c))?;
            }
        }
        add(&cam.info_topic, Role::Info(c))?;
    }
    add(&rig.config.gripper.pose_topic, Role::Pose)?;
    add(&rig.config.gripper.opening_topic, Role::Opening)?;
    Ok(map)
}

fn stream_key(role: Role) -> Option<usize> {
    match role {
        Role::Depth(c) | Role::Points(c) => Some(2 * c),
        Role::Color(c) => Some(2 * c + 1),
        _ => None,
    }
}

pub(super) fn message_error(topic: &str, stamp: Nanos, reason: impl Into<String>) -> RigError {
    RigError::Message {
        topic: topic.into(),
        stamp_s: stamp as f64 * 1e-9,
        reason: reason.into(),
    }
}

pub(super) fn open_stream<'a>(map: &'a [u8], path: &Path) -> Result<MessageStream<'a>> {
    if !map.starts_with(mcap::MAGIC) {
        return Err(RigError::file(
            path,
            "not an MCAP recording (no MCAP magic at its start)",
        ));
    }
    MessageStream::new_with_options(map, Options::IgnoreEndMagic.into())
        .map_err(|e| RigError::file(path, format!("not an MCAP recording: {e}")))
}

pub(super) fn scan(
    path: &Path,
    map: &[u8],
    rig: &Rig,
    roles: &HashMap<String, Role>,
    progress: &mut dyn FnMut(ImportProgress),
) -> Result<Scan> {
    let mut scan = Scan::default();
    let mut checked: HashMap<String, bool> = HashMap::new();
    let g = &rig.config.gripper;
    for (ordinal, message) in open_stream(map, path)?.enumerate() {
        let message = match message {
            Ok(m) => m,
            Err(e) => {
                scan.truncated = Some(format!(
                    "reading stopped after {} messages: {e}",
                    scan.messages
                ));
                break;
            }
        };
        scan.messages += 1;
        if scan.messages % 256 == 0 {
            progress(ImportProgress::Scanned(scan.messages));
        }
        let topic = message.channel.topic.as_str();
        let Some(&role) = roles.get(topic) else {
            continue;
        };
        if !checked.contains_key(topic) {
            let found = message
                .channel
                .schema
                .as_ref()
                .map(|s| normalise_type(&s.name))
                .unwrap_or_else(|| "no schema".into());
            let expected = expected_types(role, rig);
            if !expected.contains(&found.as_str()) {
                return Err(RigError::topic(
                    topic,
                    format!("carries {found}, the rig needs {}", expected.join(" or ")),
                ));
            }
            if message.channel.message_encoding != "cdr" {
                return Err(RigError::topic(
                    topic,
                    format!(
                        "is encoded as `{}`, not ROS 2's `cdr`",
                        message.channel.message_encoding
                    ),
                ));
            }
            checked.insert(topic.to_string(), true);
        }
        let data = &message.data[..];
        let fail = |e: crate::cdr::CdrError| message_error(topic, message.log_time as i64, e.0);
        match role {
            Role::Depth(_) | Role::Color(_) | Role::Points(_) => {
                let stamp = header_stamp(data).map_err(fail)?;
                let key = stream_key(role).expect("an image role");
                scan.stamps.entry(key).or_default().push((stamp, ordinal));
            }
            Role::Info(c) => {
                if let std::collections::hash_map::Entry::Vacant(v) = scan.info.entry(c) {
                    v.insert(CameraInfo::decode(data).map_err(fail)?);
                }
            }
            Role::Pose => {
                if let Some(child) = &g.tf_child_frame {
                    for t in TfMessage::decode(data).map_err(fail)?.transforms {
                        if &t.child_frame_id == child {
                            let p = isometry(topic, &t.transform)
                                .map_err(|e| message_error(topic, t.header.stamp, e.to_string()))?;
                            scan.poses.push((t.header.stamp, p));
                        }
                    }
                } else {
                    let m = PoseStamped::decode(data).map_err(fail)?;
                    let p = isometry(topic, &m.pose)
                        .map_err(|e| message_error(topic, m.header.stamp, e.to_string()))?;
                    scan.poses.push((m.header.stamp, p));
                }
            }
            Role::Opening => {
                let ty = message
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| normalise_type(&s.name));
                if ty.as_deref() == Some(Float64::TYPE) {
                    let v = Float64::decode(data).map_err(fail)?;
                    scan.openings.push((message.log_time as i64, v));
                } else {
                    let m = JointState::decode(data).map_err(fail)?;
                    let gap = if g.opening_joints.is_empty() {
                        m.position.iter().sum()
                    } else {
                        let mut sum = 0.0;
                        for j in &g.opening_joints {
                            let i = m.name.iter().position(|n| n == j).ok_or_else(|| {
                                message_error(
                                    topic,
                                    m.header.stamp,
                                    format!("has no joint `{j}` (it has {:?})", m.name),
                                )
                            })?;
                            sum += m.position.get(i).copied().ok_or_else(|| {
                                message_error(topic, m.header.stamp, "fewer positions than names")
                            })?;
                        }
                        sum
                    };
                    scan.openings.push((m.header.stamp, gap));
                }
            }
        }
    }
    // Every stream of the rig must be in the recording.
    for (topic, &role) in roles {
        let present = match role {
            Role::Info(c) => scan.info.contains_key(&c),
            Role::Pose => !scan.poses.is_empty(),
            Role::Opening => !scan.openings.is_empty(),
            r => scan
                .stamps
                .contains_key(&stream_key(r).expect("an image role")),
        };
        if !present {
            let cut = scan
                .truncated
                .as_ref()
                .map_or(String::new(), |t| format!(" ({t})"));
            return Err(RigError::topic(
                topic,
                format!("has no messages in the recording{cut}"),
            ));
        }
    }
    for v in scan.stamps.values_mut() {
        v.sort_unstable();
    }
    scan.poses.sort_by_key(|p| p.0);
    scan.openings.sort_by_key(|o| o.0);
    Ok(scan)
}

/// The index of the element of `sorted` nearest `stamp`, if within `tolerance`.
fn nearest<T>(sorted: &[(Nanos, T)], stamp: Nanos, tolerance: Nanos) -> Option<usize> {
    let i = sorted.partition_point(|e| e.0 < stamp);
    [i.checked_sub(1), (i < sorted.len()).then_some(i)]
        .into_iter()
        .flatten()
        .min_by_key(|&j| (sorted[j].0 - stamp).abs())
        .filter(|&j| (sorted[j].0 - stamp).abs() <= tolerance)
}

/// Matches every stream to the first camera's first stream (its depth or its points).
pub(super) fn match_frames(scan: &Scan, rig: &Rig, report: &mut ImportReport) -> Vec<Matched> {
    let tolerance = (rig.config.tolerance_s * 1e9).round() as Nanos;
    let cams = rig.config.cameras.len();
    let mut dropped: HashMap<String, usize> = HashMap::new();
    let mut out = Vec::new();
    for &(stamp, ordinal) in &scan.stamps[&0] {
        let mut images = vec![[ordinal, 0]; cams];
        let mut missing = Vec::new();
        for (c, cam) in rig.config.cameras.iter().enumerate() {
            for (k, topic) in cam.streams() {
                if c == 0 && k == 0 {
                    continue;
                }
                match nearest(&scan.stamps[&(2 * c + k)], stamp, tolerance) {
                    Some(j) => images[c][k] = scan.stamps[&(2 * c + k)][j].1,
                    None => missing.push(topic.to_string()),
                }
            }
        }
        let pose = nearest(&scan.poses, stamp, tolerance);
        let gap = nearest(&scan.openings, stamp, tolerance);
        if pose.is_none() {
            missing.push(rig.config.gripper.pose_topic.clone());
        }
        if gap.is_none() {
            missing.push(rig.config.gripper.opening_topic.clone());
        }
        if !missing.is_empty() {
            for t in missing {
                *dropped.entry(t).or_default() += 1;
            }
            continue;
        }
        let base_from_ee = scan.poses[pose.expect("matched")].1;
        out.push(Matched {
            stamp,
            images,
            table_from_grip: rig.table_from_base * base_from_ee * rig.ee_from_grip,
            gap: scan.openings[gap.expect("matched")].1,
        });
    }
    let mut dropped: Vec<(String, usize)> = dropped.into_iter().collect();
    dropped.sort();
    report.dropped = dropped;
    report.matched = out.len();
    out
}

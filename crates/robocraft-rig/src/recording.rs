//! Writing MCAP recordings: a rendered episode as a rig would have recorded it (each camera's
//! images, calibration, the gripper's pose and opening, stamped on a recording clock with each
//! camera's offset and jitter), for tests and demonstrations of `import`, and the channels a
//! plan is replayed on.

use std::collections::BTreeMap;
use std::path::Path;

use mcap::records::MessageHeader;
use mcap::WriteOptions;
use nalgebra::{Isometry3, Translation3, Vector3};
use robocraft_data::{frame_dir, Episode};
use robocraft_geom::io::write_atomic;
use robocraft_rgbd::FrameSet;

use crate::config::{from_pose, pose_array, Rig};
use crate::error::{Result, RigError};
use crate::msgs::{
    CameraInfo, Float64, Header, Image, JointState, Nanos, PointCloud2, PoseStamped, TfMessage,
    TransformStamped, FLOAT32,
};

/// An MCAP being written to memory, then to its file atomically.
pub struct McapOut {
    writer: mcap::Writer<std::io::Cursor<Vec<u8>>>,
    channels: BTreeMap<String, u16>,
    sequence: u32,
}

impl McapOut {
    /// An empty recording; `chunk_size` bytes a chunk (small chunks lose less when a file is
    /// cut).
    pub fn new(chunk_size: u64) -> Result<McapOut> {
        let writer = WriteOptions::new()
            .profile("ros2")
            .chunk_size(Some(chunk_size))
            .create(std::io::Cursor::new(Vec::new()))
            .map_err(|e| RigError::Recording(format!("cannot start an MCAP: {e}")))?;
        Ok(McapOut {
            writer,
            channels: BTreeMap::new(),
            sequence: 0,
        })
    }

    /// Writes `data` (CDR of `type_name`) on `topic` at `stamp`.
    pub fn write(&mut self, topic: &str, type_name: &str, stamp: Nanos, data: &[u8]) -> Result<()> {
        let id = match self.channels.get(topic) {
            Some(&id) => id,
            None => {
                let definition = crate::msgs::definition(type_name);
                let schema = self
                    .writer
                    .add_schema(type_name, "ros2msg", definition.as_bytes())
                    .map_err(|e| RigError::topic(topic, format!("cannot add the schema: {e}")))?;
                let id = self
                    .writer
                    .add_channel(schema, topic, "cdr", &BTreeMap::new())
                    .map_err(|e| RigError::topic(topic, format!("cannot add the channel: {e}")))?;
                self.channels.insert(topic.into(), id);
                id
            }
        };
        self.sequence += 1;
        let time = stamp.max(0) as u64;
        self.writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id: id,
                    sequence: self.sequence,
                    log_time: time,
                    publish_time: time,
                },
                data,
            )
            .map_err(|e| RigError::topic(topic, format!("cannot write a message: {e}")))
    }

    /// Finishes the file and writes it to `path` atomically.
    pub fn finish(mut self, path: &Path) -> Result<()> {
        self.writer
            .finish()
            .map_err(|e| RigError::file(path, format!("cannot finish the MCAP: {e}")))?;
        let bytes = self.writer.into_inner().into_inner();
        write_atomic(path, &bytes)?;
        Ok(())
    }
}

/// How a rendered episode is stamped and encoded as a recording.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordingOptions {
    /// The first frame's stamp, s since the clock's epoch.
    pub epoch_s: f64,
    /// Time between frames, s.
    pub frame_interval_s: f64,
    /// Each camera's constant clock offset, s (cycled over the cameras).
    pub camera_offsets_s: Vec<f64>,
    /// Largest per-message jitter, s (deterministic, uniform in ±jitter).
    pub jitter_s: f64,
    /// Frames (index) whose given camera's colour image is not written, as a dropped frame.
    pub dropped: Vec<(usize, usize)>,
    /// Publish the end effector as a `tf2_msgs/TFMessage` from `base` to this frame instead of
    /// a `PoseStamped`.
    pub tf_child_frame: Option<String>,
    /// Publish the opening as a `std_msgs/Float64` gap instead of a `JointState`.
    pub opening_as_float: bool,
}

impl Default for RecordingOptions {
    fn default() -> Self {
        RecordingOptions {
            epoch_s: 1_765_000_000.0,
            frame_interval_s: 1.0 / 10.0,
            camera_offsets_s: vec![0.0, 0.004, -0.003, 0.006],
            jitter_s: 0.002,
            dropped: Vec::new(),
            tf_child_frame: None,
            opening_as_float: false,
        }
    }
}

fn jitter(frame: usize, stream: usize, amplitude: f64) -> f64 {
    let mut z = (frame as u64) << 8 ^ stream as u64 ^ 0x9E37_79B9_7F4A_7C15;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    amplitude * (2.0 * (z >> 11) as f64 / (1u64 << 53) as f64 - 1.0)
}

/// The grip frame and surface gap of a frame's two finger poses (the inverse of
/// [`Rig::finger_poses`]).
pub fn grip_frame_of_fingers(
    fingers: &[[f32; 7]],
    radius: f32,
    length: f32,
) -> Result<(Isometry3<f64>, f64)> {
    if fingers.len() != 2 {
        return Err(RigError::Recording(format!(
            "{} fingers: a parallel gripper has two",
            fingers.len()
        )));
    }
    let poses: Vec<Isometry3<f64>> = fingers
        .iter()
        .map(|a| robocraft_geom::Pose::from_array7(a).map(|p| from_pose(&p)))
        .collect::<std::result::Result<_, _>>()?;
    let (c0, c1) = (poses[0].translation.vector, poses[1].translation.vector);
    let rotation = poses[0].rotation;
    let up = rotation * Vector3::z() * (0.5 * length as f64);
    let origin = 0.5 * (c0 + c1) - up;
    let gap = (c1 - c0).norm() - 2.0 * radius as f64;
    Ok((
        Isometry3::from_parts(Translation3::from(origin), rotation),
        gap,
    ))
}

/// An image's valid depth pixels as a coloured cloud in the camera's optical frame, as
/// RealSense's point-cloud filter publishes them (`x y z rgb`, FLOAT32, 16 bytes a point).
fn point_cloud(
    header: Header,
    image: &robocraft_rgbd::RgbdImage,
    k: &robocraft_geom::Intrinsics,
    scale: f32,
) -> PointCloud2 {
    let mut data = Vec::new();
    let mut n = 0u32;
    for (i, (&d, rgb)) in image.depth.iter().zip(&image.color).enumerate() {
        if d == 0 {
            continue;
        }
        let (u, v) = ((i % image.width) as f32, (i / image.width) as f32);
        let z = d as f32 / scale;
        let (x, y) = ((u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy);
        let packed = (rgb[0] as u32) << 16 | (rgb[1] as u32) << 8 | rgb[2] as u32;
        for w in [
            x.to_le_bytes(),
            y.to_le_bytes(),
            z.to_le_bytes(),
            packed.to_le_bytes(),
        ] {
            data.extend(w);
        }
        n += 1;
    }
    PointCloud2 {
        header,
        height: 1,
        width: n,
        fields: ["x", "y", "z", "rgb"]
            .iter()
            .enumerate()
            .map(|(i, f)| (f.to_string(), 4 * i as u32, FLOAT32, 1))
            .collect(),
        is_bigendian: false,
        point_step: 16,
        row_step: 16 * n,
        data,
        is_dense: true,
    }
}

/// Writes the rendered episode in `episode_dir` as a recording of `rig` to `out`: per frame
/// and camera a `16UC1` depth and an `rgb8` colour image (or, where the rig names a points
/// topic, a coloured `PointCloud2`) with their `CameraInfo`, the end
/// effector's `PoseStamped` in the robot base frame and the fingers' `JointState`, on `clock`.
pub fn write_recording(
    episode_dir: &Path,
    rig: &Rig,
    clock: &RecordingOptions,
    out: &Path,
) -> Result<()> {
    let episode = Episode::read(episode_dir)?;
    if !episode.meta.frame_sets {
        return Err(RigError::file(
            episode_dir,
            "has no rendered frame sets (collect with --render)",
        ));
    }
    let fingers = &episode.meta.scene.fingers[0];
    let base_from_table = rig.table_from_base.inverse();
    let grip_from_ee = rig.ee_from_grip.inverse();
    let joints = rig.finger_joints();
    // Chunks of 64 KiB: a cut file loses little more than its last frame.
    let mut mcap = McapOut::new(1 << 16)?;
    for (t, frame) in episode.meta.frames.iter().enumerate() {
        let set = FrameSet::read(&frame_dir(episode_dir, t))?;
        let base = clock.epoch_s + t as f64 * clock.frame_interval_s;
        let ns = |s: f64| (s * 1e9).round() as Nanos;
        for (c, cam) in rig.config.cameras.iter().enumerate() {
            let i = set
                .cameras
                .iter()
                .position(|k| k.name == cam.name)
                .ok_or_else(|| {
                    RigError::topic(
                        &cam.depth_topic,
                        format!("frame {t} has no camera `{}`", cam.name),
                    )
                })?;
            let image = set.images[i]
                .as_ref()
                .map_err(|e| RigError::Recording(e.to_string()))?;
            let k = &set.cameras[i].intrinsics;
            let offset = clock
                .camera_offsets_s
                .get(c % clock.camera_offsets_s.len().max(1))
                .copied()
                .unwrap_or(0.0);
            let header = |stream: usize, frame_id: &str| Header {
                stamp: ns(base + offset + jitter(t, 3 * c + stream, clock.jitter_s)),
                frame_id: frame_id.into(),
            };
            let optical = format!("{}_color_optical_frame", cam.name);
            let info = CameraInfo {
                header: header(0, &optical),
                height: k.height,
                width: k.width,
                distortion_model: "plumb_bob".into(),
                d: vec![0.0; 5],
                k: [
                    k.fx as f64,
                    0.0,
                    k.cx as f64,
                    0.0,
                    k.fy as f64,
                    k.cy as f64,
                    0.0,
                    0.0,
                    1.0,
                ],
                r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                p: [
                    k.fx as f64,
                    0.0,
                    k.cx as f64,
                    0.0,
                    0.0,
                    k.fy as f64,
                    k.cy as f64,
                    0.0,
                    0.0,
                    0.0,
                    1.0,
                    0.0,
                ],
            };
            mcap.write(
                &cam.info_topic,
                CameraInfo::TYPE,
                info.header.stamp,
                &info.encode(),
            )?;
            if let Some(points) = &cam.points_topic {
                if !clock.dropped.contains(&(t, c)) {
                    let scale = set.cameras[i].depth_scale;
                    let cloud = point_cloud(header(1, &optical), image, k, scale);
                    mcap.write(
                        points,
                        PointCloud2::TYPE,
                        cloud.header.stamp,
                        &cloud.encode(),
                    )?;
                }
                continue;
            }
            let depth = Image {
                header: header(1, &optical),
                height: k.height,
                width: k.width,
                encoding: "16UC1".into(),
                is_bigendian: false,
                step: 2 * k.width,
                data: image.depth.iter().flat_map(|d| d.to_le_bytes()).collect(),
            };
            mcap.write(
                &cam.depth_topic,
                Image::TYPE,
                depth.header.stamp,
                &depth.encode(),
            )?;
            if !clock.dropped.contains(&(t, c)) {
                let color = Image {
                    header: header(2, &optical),
                    height: k.height,
                    width: k.width,
                    encoding: "rgb8".into(),
                    is_bigendian: false,
                    step: 3 * k.width,
                    data: image.color.as_flattened().to_vec(),
                };
                mcap.write(
                    &cam.color_topic,
                    Image::TYPE,
                    color.header.stamp,
                    &color.encode(),
                )?;
            }
        }
        let (table_from_grip, gap) =
            grip_frame_of_fingers(&frame.tools, fingers.radius, fingers.length)?;
        let base_from_ee = base_from_table * table_from_grip * grip_from_ee;
        let stamp = ns(base + jitter(t, 1000, clock.jitter_s));
        let header = Header {
            stamp,
            frame_id: "base".into(),
        };
        if let Some(child) = &clock.tf_child_frame {
            // A TF message carries other transforms too; the import picks the named one.
            let tf = TfMessage {
                transforms: vec![
                    TransformStamped {
                        header: header.clone(),
                        child_frame_id: "camera_mount".into(),
                        transform: [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0],
                    },
                    TransformStamped {
                        header,
                        child_frame_id: child.clone(),
                        transform: pose_array(&base_from_ee),
                    },
                ],
            };
            mcap.write(
                &rig.config.gripper.pose_topic,
                TfMessage::TYPE,
                stamp,
                &tf.encode(),
            )?;
        } else {
            let pose = PoseStamped {
                header,
                pose: pose_array(&base_from_ee),
            };
            mcap.write(
                &rig.config.gripper.pose_topic,
                PoseStamped::TYPE,
                stamp,
                &pose.encode(),
            )?;
        }
        if clock.opening_as_float {
            mcap.write(
                &rig.config.gripper.opening_topic,
                Float64::TYPE,
                stamp,
                &Float64::encode(gap),
            )?;
            continue;
        }
        let n = joints.len() as f64;
        let state = JointState {
            header: Header {
                stamp,
                frame_id: String::new(),
            },
            name: joints.clone(),
            position: vec![gap / n; joints.len()],
            velocity: Vec::new(),
            effort: Vec::new(),
        };
        mcap.write(
            &rig.config.gripper.opening_topic,
            JointState::TYPE,
            stamp,
            &state.encode(),
        )?;
    }
    mcap.finish(out)
}

//! Tool particles: points on each finger's surface, moved with the finger's pose.
//!
//! The gripper enters the graph only through these points; their motion is given (by the
//! recorded finger poses, or by a grip's trajectory), the network predicts the object's.

use burn::prelude::*;
use nalgebra::Vector3;
use robocraft_geom::Pose;
use robocraft_sim::{FingerShape, FingerSpec, Grip, GripperSpec, GripperTrajectory};

use crate::config::GnnConfig;
use crate::error::{DynamicsError, Result};

/// Points on a finger's lower surface in the finger's frame (origin at the axis midpoint, z up
/// the axis): `tool_rings` rings of `ring_points` on the side, from the tip up, and the tip's
/// centre.
pub fn finger_points(config: &GnnConfig, finger: &FingerSpec) -> Vec<[f32; 3]> {
    let half = 0.5 * finger.length;
    let (ring_base, tip) = match finger.shape {
        FingerShape::Cylinder => (-half, -half),
        FingerShape::Capsule => (-half, -half - finger.radius),
    };
    let mut points = Vec::with_capacity(config.tool_points_per_finger());
    for k in 0..config.tool_rings {
        let z = ring_base + k as f32 * config.ring_spacing;
        // Alternate rings are turned by half a step so the points tile the surface.
        let turn = if k % 2 == 1 { 0.5 } else { 0.0 };
        for j in 0..config.ring_points {
            let phi = std::f32::consts::TAU * (j as f32 + turn) / config.ring_points as f32;
            points.push([finger.radius * phi.cos(), finger.radius * phi.sin(), z]);
        }
    }
    points.push([0.0, 0.0, tip]);
    points
}

/// The tool particles of both fingers, in each finger's frame, finger 0's first.
#[derive(Clone, Debug, PartialEq)]
pub struct ToolPoints {
    /// Points per finger, finger frame, m.
    pub local: [Vec<[f32; 3]>; 2],
}

impl ToolPoints {
    /// The points for `fingers` under `config`.
    pub fn new(config: &GnnConfig, fingers: &[FingerSpec; 2]) -> ToolPoints {
        ToolPoints {
            local: [
                finger_points(config, &fingers[0]),
                finger_points(config, &fingers[1]),
            ],
        }
    }

    /// Tool particles in all.
    pub fn len(&self) -> usize {
        self.local[0].len() + self.local[1].len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// World positions for the finger poses `[x, y, z, qw, qx, qy, qz]` of one frame.
    pub fn place(&self, poses: &[[f32; 7]]) -> Result<Vec<[f32; 3]>> {
        if poses.len() != 2 {
            return Err(DynamicsError::Data(format!(
                "a frame has {} finger poses; the model knows two fingers",
                poses.len()
            )));
        }
        let mut out = Vec::with_capacity(self.len());
        for (pose, local) in poses.iter().zip(&self.local) {
            let pose = Pose::from_array7(pose)?;
            for p in local {
                let w = pose.transform_point(&Vector3::new(p[0], p[1], p[2]));
                out.push([w.x, w.y, w.z]);
            }
        }
        Ok(out)
    }
}

/// Parameters of an upright grip, in the order of a row of [`grip_tool_trajectory`]'s input.
pub const GRIP_PARAMS: [&str; 5] = ["x", "y", "z", "rz", "d"];

/// The tool particles over a grip's frames as a differentiable function of its parameters.
///
/// `params` is `[B, 5]`: grip centre `x, y, z` (m, world), `rz` (rad) and the closed gap `d`
/// (m), for upright grips (`rx = ry = 0`). Returns `[B, frames + 1, M, 3]`: frame 0 is the open
/// gripper, then the closing and opening frames of [`GripperTrajectory`]. The result equals
/// [`ToolPoints::place`] on the trajectory's finger poses; gradients reach every parameter.
pub fn grip_tool_trajectory(
    params: Tensor<2>,
    tools: &ToolPoints,
    gripper: &GripperSpec,
    fingers: &[FingerSpec; 2],
) -> Tensor<4> {
    let device = params.device();
    let [b, _] = params.dims();
    let close = gripper.close_frames.max(1) as f32;
    let frames = gripper.close_frames + gripper.open_frames + 1;
    // gap_j = opening·a_j + d·c_j, from GripperTrajectory::gap_at at t = j·dt.
    let (mut a, mut c) = (Vec::with_capacity(frames), Vec::with_capacity(frames));
    for j in 0..frames {
        let (aj, cj) = if j <= gripper.close_frames {
            let f = j as f32 / close;
            (1.0 - f, f)
        } else {
            let f = ((j - gripper.close_frames) as f32 / close).min(1.0);
            (f, 1.0 - f)
        };
        a.push(aj);
        c.push(cj);
    }
    let col = |i: usize| params.clone().slice([0..b, i..i + 1]); // [B, 1]
    let (x, y, z, rz, d) = (col(0), col(1), col(2), col(3), col(4));
    let a = Tensor::<1>::from_floats(a.as_slice(), &device).reshape([1, frames]);
    let c = Tensor::<1>::from_floats(c.as_slice(), &device).reshape([1, frames]);
    let gap = a.mul_scalar(gripper.opening) + d.mul(c); // [B, F]
    let (cos, sin) = (rz.clone().cos(), rz.sin()); // [B, 1]
    let mut per_finger = Vec::with_capacity(2);
    for (i, local) in tools.local.iter().enumerate() {
        let sign = if i == 0 { -1.0 } else { 1.0 };
        let p = local.len();
        let flat: Vec<f32> = local.iter().flatten().copied().collect();
        let pts = Tensor::<1>::from_floats(flat.as_slice(), &device).reshape([1, 1, p, 3]);
        let px = pts
            .clone()
            .slice([0..1, 0..1, 0..p, 0..1])
            .reshape([1, 1, p]);
        let py = pts
            .clone()
            .slice([0..1, 0..1, 0..p, 1..2])
            .reshape([1, 1, p]);
        let pz = pts.slice([0..1, 0..1, 0..p, 2..3]).reshape([1, 1, p]);
        // Grip-frame coordinates of every point at every frame: [B, F, P].
        let centre_x = gap
            .clone()
            .mul_scalar(0.5)
            .add_scalar(fingers[i].radius)
            .mul_scalar(sign)
            .reshape([b, frames, 1]);
        let gx = centre_x + px;
        let gy = py.expand([b, frames, p]);
        let gz = pz
            .add_scalar(0.5 * fingers[i].length)
            .expand([b, frames, p]);
        let cos3 = cos.clone().reshape([b, 1, 1]);
        let sin3 = sin.clone().reshape([b, 1, 1]);
        let wx = gx.clone().mul(cos3.clone()) - gy.clone().mul(sin3.clone())
            + x.clone().reshape([b, 1, 1]);
        let wy = gx.mul(sin3) + gy.mul(cos3) + y.clone().reshape([b, 1, 1]);
        let wz = gz + z.clone().reshape([b, 1, 1]);
        per_finger.push(Tensor::stack::<4>(vec![wx, wy, wz], 3));
    }
    Tensor::cat(per_finger, 2)
}

/// Frames `0, k, 2k, …` of a trajectory `[B, F, M, 3]`: the states a model with
/// `time_step = k` steps through. Gradients pass to the frames kept.
pub fn every_time_step(traj: Tensor<4>, time_step: usize) -> Tensor<4> {
    if time_step <= 1 {
        return traj;
    }
    let frames = traj.dims()[1];
    let keep: Vec<i32> = (0..frames).step_by(time_step).map(|f| f as i32).collect();
    let index = Tensor::<1, Int>::from_ints(keep.as_slice(), &traj.device());
    traj.select(1, index)
}

/// The same trajectory on the CPU through the simulator's [`GripperTrajectory`]: `[frames + 1]`
/// sets of tool particles. The reference for [`grip_tool_trajectory`].
pub fn grip_tool_points(
    grip: &Grip,
    tools: &ToolPoints,
    gripper: &GripperSpec,
    fingers: &[FingerSpec; 2],
) -> Result<Vec<Vec<[f32; 3]>>> {
    let traj = GripperTrajectory::with_gripper(grip, gripper, fingers);
    (0..=traj.frames())
        .map(|j| {
            let poses = traj.poses_at(j as f32 * traj.frame_dt);
            tools.place(&[poses[0].to_array7(), poses[1].to_array7()])
        })
        .collect()
}

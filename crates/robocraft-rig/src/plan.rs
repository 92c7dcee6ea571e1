//! `robot_plan.json`: planned grips as end-effector waypoints in the robot base frame (approach
//! above the grip, descend, close to the gap, open, retreat), timed at the rig's speeds, and
//! the same as an MCAP of `PoseStamped` and `JointState` to replay in Foxglove.

use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use robocraft_geom::io::write_atomic;
use robocraft_sim::Grip;
use serde::{Deserialize, Serialize};

use crate::config::{isometry, pose_array, Rig};
use crate::error::{Result, RigError};
use crate::import::grip_of_pose;
use crate::msgs::{Header, JointState, PoseStamped};
use crate::recording::McapOut;

/// One waypoint: where the end effector is and how far the fingers are apart, at a time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// `approach`, `descend`, `close`, `open` or `retreat`.
    pub name: String,
    /// Seconds from the start of the plan.
    pub time_s: f64,
    /// End-effector position, robot base frame, m.
    pub position: [f64; 3],
    /// End-effector orientation, robot base frame, as ROS orders a quaternion `[x, y, z, w]`.
    pub orientation_xyzw: [f64; 4],
    /// Surface gap between the fingers, m.
    pub gripper_gap: f64,
}

/// One planned grip and its waypoints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannedGrip {
    /// The grip, table frame (DESIGN.md).
    pub grip: Grip,
    /// Its waypoints in order.
    pub waypoints: Vec<Waypoint>,
}

/// `robot_plan.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotPlan {
    /// The frame every waypoint is in.
    pub frame: String,
    /// The robot base in the table frame the plan was made with, `[x, y, z, qw, qx, qy, qz]`.
    pub table_from_base: [f64; 7],
    /// The grip frame in the end-effector frame, `[x, y, z, qw, qx, qy, qz]`.
    pub ee_from_grip: [f64; 7],
    /// The grips in execution order.
    pub grips: Vec<PlannedGrip>,
}

/// The grip frame of `grip` in the table frame, as the simulator places it.
pub fn table_from_grip(grip: &Grip) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), grip.rz as f64)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), grip.ry as f64)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), grip.rx as f64);
    Isometry3::from_parts(
        Translation3::new(grip.x as f64, grip.y as f64, grip.z as f64),
        rotation,
    )
}

impl RobotPlan {
    /// The waypoints of `grips` on `rig`, refused before anything is made when one leaves the
    /// workspace.
    pub fn new(grips: &[Grip], rig: &Rig) -> Result<RobotPlan> {
        let c = &rig.config;
        let base_from_table = rig.table_from_base.inverse();
        let grip_from_ee = rig.ee_from_grip.inverse();
        let mut time = 0.0;
        let mut out = Vec::with_capacity(grips.len());
        let mut last: Option<Vector3<f64>> = None;
        for (k, grip) in grips.iter().enumerate() {
            let at = table_from_grip(grip);
            let above = Isometry3::from_parts(
                Translation3::from(at.translation.vector + Vector3::z() * c.approach),
                at.rotation,
            );
            let ee =
                |table_from_grip: &Isometry3<f64>| base_from_table * table_from_grip * grip_from_ee;
            let open = c.opening as f64;
            let d = grip.d as f64;
            let steps = [
                ("approach", ee(&above), open),
                ("descend", ee(&at), open),
                ("close", ee(&at), d),
                ("open", ee(&at), open),
                ("retreat", ee(&above), open),
            ];
            let mut waypoints = Vec::with_capacity(steps.len());
            let mut gap = open;
            for (name, pose, g) in steps {
                let p = pose.translation.vector;
                if !c.workspace.contains(&p) {
                    return Err(RigError::Workspace {
                        grip: k,
                        waypoint: name.into(),
                        position: [p.x, p.y, p.z],
                        min: c.workspace.min,
                        max: c.workspace.max,
                    });
                }
                // Travel at the rig's speed, fingers at their own.
                let travel = last.map_or(0.0, |q| (p - q).norm() / c.speed);
                time += travel.max((g - gap).abs() / c.gap_speed);
                let q = pose.rotation.quaternion();
                waypoints.push(Waypoint {
                    name: name.into(),
                    time_s: time,
                    position: [p.x, p.y, p.z],
                    orientation_xyzw: [q.i, q.j, q.k, q.w],
                    gripper_gap: g,
                });
                last = Some(p);
                gap = g;
            }
            out.push(PlannedGrip {
                grip: *grip,
                waypoints,
            });
        }
        Ok(RobotPlan {
            frame: "robot base".into(),
            table_from_base: pose_array(&rig.table_from_base),
            ee_from_grip: pose_array(&rig.ee_from_grip),
            grips: out,
        })
    }

    /// The grips the waypoints execute, recovered as `import` recovers them: each grip's
    /// `close` waypoint (its pose and gap) through the plan's own frames.
    pub fn replay(&self) -> Result<Vec<Grip>> {
        let table_from_base = isometry("table_from_base", &self.table_from_base)?;
        let ee_from_grip = isometry("ee_from_grip", &self.ee_from_grip)?;
        self.grips
            .iter()
            .enumerate()
            .map(|(k, g)| {
                let w = g
                    .waypoints
                    .iter()
                    .find(|w| w.name == "close")
                    .ok_or_else(|| {
                        RigError::Recording(format!("grip {k} has no `close` waypoint"))
                    })?;
                let [x, y, z, w_] = w.orientation_xyzw;
                let base_from_ee = isometry(
                    &format!("grips[{k}].close"),
                    &[w.position[0], w.position[1], w.position[2], w_, x, y, z],
                )?;
                Ok(grip_of_pose(
                    &(table_from_base * base_from_ee * ee_from_grip),
                    w.gripper_gap,
                ))
            })
            .collect()
    }

    /// Writes `robot_plan.json` atomically.
    pub fn write_json(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("a plan serialises");
        write_atomic(path, text.as_bytes())?;
        Ok(())
    }

    /// Writes the waypoints as an MCAP: `/robocraft/ee_target` (`PoseStamped`, base frame) and
    /// `/robocraft/gripper` (`JointState`, the two finger joints at half the gap each).
    pub fn write_mcap(&self, path: &Path, rig: &Rig) -> Result<()> {
        let joints = rig.finger_joints();
        let mut mcap = McapOut::new(1 << 20)?;
        for w in self.grips.iter().flat_map(|g| &g.waypoints) {
            let stamp = (w.time_s * 1e9).round() as i64;
            let [x, y, z, qw] = w.orientation_xyzw;
            let pose = PoseStamped {
                header: Header {
                    stamp,
                    frame_id: "base".into(),
                },
                pose: [w.position[0], w.position[1], w.position[2], qw, x, y, z],
            };
            mcap.write(
                "/robocraft/ee_target",
                PoseStamped::TYPE,
                stamp,
                &pose.encode(),
            )?;
            let state = JointState {
                header: Header {
                    stamp,
                    frame_id: String::new(),
                },
                name: joints.clone(),
                position: vec![w.gripper_gap / joints.len() as f64; joints.len()],
                velocity: Vec::new(),
                effort: Vec::new(),
            };
            mcap.write(
                "/robocraft/gripper",
                JointState::TYPE,
                stamp,
                &state.encode(),
            )?;
        }
        mcap.finish(path)
    }
}

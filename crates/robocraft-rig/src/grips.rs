//! Grips in a recording: where the gripper's opening says a pinch was, and the grip the
//! gripper's pose at its tightest stands for.

use nalgebra::Isometry3;
use robocraft_sim::Grip;

use crate::config::Rig;

/// A grip found in the opening: its frames (among the matched) and the frame of least gap.
pub(crate) struct FoundGrip {
    /// The open frame before the grip, if any.
    pub start: Option<usize>,
    /// The first frame closing.
    pub first: usize,
    /// The frame of least gap.
    pub closed: usize,
    /// The last frame of the grip.
    pub last: usize,
}

/// The grips: maximal runs of frames whose gap is below the open gap by more than the rig's
/// threshold, each with the open frame before it as its start.
pub(crate) fn find_grips(gaps: &[f64], rig: &Rig) -> Vec<FoundGrip> {
    let closing = |g: f64| g < (rig.config.opening - rig.config.grip_threshold) as f64;
    let mut grips = Vec::new();
    let mut t = 0;
    while t < gaps.len() {
        if !closing(gaps[t]) {
            t += 1;
            continue;
        }
        let first = t;
        while t + 1 < gaps.len() && closing(gaps[t + 1]) {
            t += 1;
        }
        let last = t;
        let closed = (first..=last)
            .min_by(|&a, &b| gaps[a].total_cmp(&gaps[b]))
            .expect("a non-empty run");
        grips.push(FoundGrip {
            start: first.checked_sub(1),
            first,
            closed,
            last,
        });
        t += 1;
    }
    grips
}

/// The grip a pose of the grip frame and a gap stand for (`rz`, `ry`, `rx` as the simulator
/// composes them: `Rz · Ry · Rx`).
pub fn grip_of_pose(table_from_grip: &Isometry3<f64>, gap: f64) -> Grip {
    let (rx, ry, rz) = table_from_grip.rotation.euler_angles();
    let t = table_from_grip.translation.vector;
    Grip {
        x: t.x as f32,
        y: t.y as f32,
        z: t.z as f32,
        rz: rz as f32,
        d: gap as f32,
        rx: rx as f32,
        ry: ry as f32,
    }
}

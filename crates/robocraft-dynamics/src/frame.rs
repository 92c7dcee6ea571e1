//! A grip's own frame: the vertical through the grip's centre, x along the line from finger 0
//! to finger 1. Turning a grip's states into it makes every orientation of a grip the same
//! input, which the gripper's and the table's symmetry about the vertical allows.

/// A turn about the vertical through `centre` that takes world points into a grip's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GripFrame {
    /// The grip's centre, world, m (z unused: the turn is about the vertical).
    pub centre: [f32; 3],
    /// Cosine of the angle from world x to finger 0 → finger 1.
    pub cos: f32,
    /// Sine of that angle.
    pub sin: f32,
    /// Horizontal distance between the fingers' centroids, m (0 for the identity turn): how
    /// far a finger moves to turn the frame by a radian.
    pub span: f32,
}

impl GripFrame {
    /// The frame of the tool particles `tool` of one frame, finger 0's `per_finger` first.
    /// `None` where the fingers' centroids coincide in the horizontal plane.
    pub fn of_tool(tool: &[[f32; 3]], per_finger: usize) -> Option<GripFrame> {
        if per_finger == 0 || tool.len() < 2 * per_finger {
            return None;
        }
        let mean = |pts: &[[f32; 3]]| {
            let mut c = [0.0f64; 2];
            for p in pts {
                c[0] += f64::from(p[0]);
                c[1] += f64::from(p[1]);
            }
            [c[0] / pts.len() as f64, c[1] / pts.len() as f64]
        };
        let a = mean(&tool[..per_finger]);
        let b = mean(&tool[per_finger..2 * per_finger]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = dx.hypot(dy);
        if len.is_nan() || len <= 1e-9 {
            return None;
        }
        Some(GripFrame {
            centre: [
                ((a[0] + b[0]) * 0.5) as f32,
                ((a[1] + b[1]) * 0.5) as f32,
                0.0,
            ],
            cos: (dx / len) as f32,
            sin: (dy / len) as f32,
            span: len as f32,
        })
    }

    /// No turn.
    pub fn identity() -> GripFrame {
        GripFrame {
            centre: [0.0; 3],
            cos: 1.0,
            sin: 0.0,
            span: 0.0,
        }
    }

    /// A world point in the grip's frame.
    pub fn to_grip(&self, p: [f32; 3]) -> [f32; 3] {
        let v = self.vector_to_grip([p[0] - self.centre[0], p[1] - self.centre[1], p[2]]);
        [v[0] + self.centre[0], v[1] + self.centre[1], v[2]]
    }

    /// A point of the grip's frame in the world.
    pub fn to_world(&self, p: [f32; 3]) -> [f32; 3] {
        let v = self.vector_to_world([p[0] - self.centre[0], p[1] - self.centre[1], p[2]]);
        [v[0] + self.centre[0], v[1] + self.centre[1], v[2]]
    }

    /// A world vector (an offset, a gradient) in the grip's frame: the turn without the centre.
    pub fn vector_to_grip(&self, v: [f32; 3]) -> [f32; 3] {
        [
            self.cos * v[0] + self.sin * v[1],
            -self.sin * v[0] + self.cos * v[1],
            v[2],
        ]
    }

    /// A vector of the grip's frame in the world.
    pub fn vector_to_world(&self, v: [f32; 3]) -> [f32; 3] {
        [
            self.cos * v[0] - self.sin * v[1],
            self.sin * v[0] + self.cos * v[1],
            v[2],
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingers_end_on_x_and_the_turn_round_trips() {
        // Finger 0 at (1, 1), finger 1 at (1, 3): the grip closes along world y.
        let tool = [
            [1.0, 1.0, 0.2],
            [1.0, 1.0, 0.4],
            [1.0, 3.0, 0.2],
            [1.0, 3.0, 0.4],
        ];
        let f = GripFrame::of_tool(&tool, 2).expect("fingers apart");
        let a = f.to_grip(tool[0]);
        let b = f.to_grip(tool[2]);
        assert!(
            (a[1] - b[1]).abs() < 1e-6,
            "both fingers on one x line: {a:?} {b:?}"
        );
        assert!(b[0] > a[0], "finger 1 on +x of finger 0");
        assert_eq!(a[2], 0.2);
        let p = [0.3, -0.7, 0.05];
        let back = f.to_world(f.to_grip(p));
        for k in 0..3 {
            assert!((back[k] - p[k]).abs() < 1e-6);
        }
        assert!(GripFrame::of_tool(&[[0.0; 3]; 4], 2).is_none());
    }
}

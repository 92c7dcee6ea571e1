//! The grip action space: bounds relative to the object, and the unit box planners search in.

use std::f32::consts::PI;

use rand::Rng;
use robocraft_sim::{Grip, Scene};
use serde::{Deserialize, Serialize};

use crate::error::{PlannerError, Result};

/// Parameters of one grip, in the order of [`robocraft_dynamics::tools::GRIP_PARAMS`]:
/// `x, y, z` (m, world; `z` the fingertips' height above the table), `rz` (rad), `d` (m).
pub type GripParams = [f32; 5];

/// A plan: grips in execution order.
pub type Plan = Vec<GripParams>;

/// Index of `rz` in [`GripParams`]: the one periodic parameter.
pub const RZ: usize = 3;

/// A [`ActionSpace::center_reach`] that never binds: the simulation domain's side, m.
pub const UNLIMITED_REACH: f32 = 0.25;

/// Where grips may go. `Default` is the behaviour policy the training data was collected with
/// (robocraft-data's `GripPolicy`), so plans stay where the model has seen data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActionSpace {
    /// How far the grip centre may leave the object's footprint (the xy bounding box of its
    /// particles), m.
    pub center_margin: f32,
    /// How far the grip centre may be from the particles' centroid along x and y, m (the
    /// behaviour policy's ±1.5 cm: beyond it the learned model has seen no grip, and a planner
    /// exploits its errors there). The centre's range is the intersection of both.
    pub center_reach: f32,
    /// Range of the fingertips' height above the table, m; equal ends fix it (the training
    /// data's tips are 2 mm up).
    pub z: [f32; 2],
    /// Range of the closed gap between the fingers' surfaces, m (the training data's
    /// 1.5–3.5 cm, widened to lighter grips up to 4.5 cm; the opening is 8 cm).
    pub d: [f32; 2],
}

impl Default for ActionSpace {
    fn default() -> Self {
        ActionSpace {
            center_margin: 0.005,
            center_reach: 0.015,
            z: [0.002, 0.002],
            d: [0.015, 0.045],
        }
    }
}

impl ActionSpace {
    /// The space the shaping behaviour policy covers (robocraft-data's `ShapingPolicy`): centres
    /// anywhere over the footprint and 1 cm past its edge (no reach limit about the centroid),
    /// gaps from 0.5 cm to 6 cm, the default block's width.
    pub fn shaping() -> ActionSpace {
        ActionSpace {
            center_margin: 0.01,
            center_reach: UNLIMITED_REACH,
            z: [0.002, 0.002],
            d: [0.005, 0.06],
        }
    }

    /// Refuses ranges no grip fits.
    pub fn validate(&self, opening: f32) -> Result<()> {
        let bad = |s: String| Err(PlannerError::Config(s));
        for (name, v) in [
            ("center_margin", self.center_margin),
            ("center_reach", self.center_reach),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!(
                    "action space: {name} = {v} m must be finite and non-negative"
                ));
            }
        }
        for (name, r) in [("z", self.z), ("d", self.d)] {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] >= 0.0 && r[0] <= r[1]) {
                return bad(format!(
                    "action space: {name} = [{}, {}] m must be finite with 0 <= low <= high",
                    r[0], r[1]
                ));
            }
        }
        if self.d[1] > opening {
            return bad(format!(
                "action space: d reaches {} m, beyond the gripper's opening {opening} m",
                self.d[1]
            ));
        }
        Ok(())
    }

    /// The bounds for an object whose particles are `object` (world, m).
    pub fn bounds(&self, object: &[[f32; 3]]) -> Result<Bounds> {
        let (lo, hi) = robocraft_geom::points::bounds(object).ok_or_else(|| {
            PlannerError::Config("the object has no particles to bound grips by".into())
        })?;
        let n = object.len() as f32;
        let centroid: [f32; 2] =
            std::array::from_fn(|a| object.iter().map(|p| p[a]).sum::<f32>() / n);
        let (m, r) = (self.center_margin, self.center_reach);
        // The centroid lies inside the bounding box, so the two ranges always meet.
        let range = |a: usize| {
            (
                (lo[a] - m).max(centroid[a] - r),
                (hi[a] + m).min(centroid[a] + r),
            )
        };
        let ((x0, x1), (y0, y1)) = (range(0), range(1));
        Ok(Bounds {
            lo: [x0, y0, self.z[0], 0.0, self.d[0]],
            hi: [x1, y1, self.z[1], PI, self.d[1]],
            walls: None,
        })
    }
}

/// How far inside the walls [`Walls::project`] keeps an open finger, m: the simulator places
/// the fingers through a rotation whose rounding would otherwise put one a few nanometres
/// through a wall it only touches, and refuse the grip.
pub const WALL_SLACK: f32 = 1e-5;

/// The simulation domain's walls as they limit a grip's centre: the simulator refuses a grip
/// whose open fingers cross them, and an object spread toward a wall would otherwise let a
/// planner choose one.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Walls {
    /// The walls' lower x and y, world, m.
    pub lo: [f32; 2],
    /// Their upper x and y, m.
    pub hi: [f32; 2],
    /// How far an open finger's axis lies from the grip centre along the closing axis, m.
    pub offset: f32,
    /// The fingers' (larger) radius, m.
    pub radius: f32,
}

impl Walls {
    /// The walls of `scene`'s domain for its gripper and fingers.
    pub fn of(scene: &Scene) -> Walls {
        let (lo, hi) = scene.domain.interior();
        let radius = scene
            .fingers
            .iter()
            .map(|f| f.radius)
            .fold(0.0f32, f32::max);
        Walls {
            lo: [lo[0], lo[1]],
            hi: [hi[0], hi[1]],
            offset: 0.5 * scene.gripper.opening + radius,
            radius,
        }
    }

    /// Moves the centre of `p` the least that keeps both open fingers inside, for its `rz`, with
    /// [`WALL_SLACK`] to spare.
    pub fn project(&self, p: &mut GripParams) {
        let along = [p[RZ].cos().abs(), p[RZ].sin().abs()];
        for a in 0..2 {
            let reach = self.offset * along[a] + self.radius + WALL_SLACK;
            let (l, h) = (self.lo[a] + reach, self.hi[a] - reach);
            p[a] = p[a].min(h).max(l.min(h));
        }
    }
}

/// Box bounds on each grip's parameters; `rz` is periodic with period π (the fingers are
/// alike, so a grip turned by π is the same grip).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bounds {
    /// Lower ends, in [`GripParams`] order.
    pub lo: GripParams,
    /// Upper ends; `hi[RZ] - lo[RZ]` is the period π.
    pub hi: GripParams,
    /// Where set, every grip drawn from the box has its centre moved inside these walls for
    /// its turn ([`Walls::project`]); such a grip may then leave the box where the box reaches
    /// past them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub walls: Option<Walls>,
}

impl Bounds {
    /// Width of each range.
    pub fn span(&self) -> GripParams {
        std::array::from_fn(|i| self.hi[i] - self.lo[i])
    }

    /// Which parameters are free (a range of zero width fixes a parameter).
    pub fn free(&self) -> [bool; 5] {
        std::array::from_fn(|i| self.hi[i] > self.lo[i])
    }

    /// Grip parameters from unit coordinates (each in [0, 1]), inside the walls where set.
    pub fn from_unit(&self, u: &[f32; 5]) -> GripParams {
        let mut p = std::array::from_fn(|i| self.lo[i] + u[i] * (self.hi[i] - self.lo[i]));
        if let Some(walls) = &self.walls {
            walls.project(&mut p);
        }
        p
    }

    /// Unit coordinates of grip parameters.
    pub fn to_unit(&self, p: &GripParams) -> [f32; 5] {
        let span = self.span();
        std::array::from_fn(|i| {
            if span[i] > 0.0 {
                (p[i] - self.lo[i]) / span[i]
            } else {
                0.0
            }
        })
    }

    /// The nearest point of the unit box: `rz` wraps around, the others are clamped.
    pub fn project_unit(u: &mut [f32]) {
        for (i, v) in u.iter_mut().enumerate() {
            *v = if i % 5 == RZ {
                v.rem_euclid(1.0)
            } else {
                v.clamp(0.0, 1.0)
            };
        }
    }

    /// Whether `p` lies within the bounds (`rz` in `[lo, hi]`), with `tol` m or rad of slack.
    pub fn contains(&self, p: &GripParams, tol: f32) -> bool {
        (0..5).all(|i| p[i] >= self.lo[i] - tol && p[i] <= self.hi[i] + tol)
    }

    /// A uniformly drawn point of the unit box for a plan of `grips` grips.
    pub fn sample_unit(grips: usize, rng: &mut impl Rng) -> Vec<f32> {
        (0..5 * grips).map(|_| rng.random::<f32>()).collect()
    }

    /// The plan a flat vector of unit coordinates (5 per grip) stands for.
    pub fn plan_of(&self, u: &[f32]) -> Plan {
        u.chunks_exact(5)
            .map(|c| self.from_unit(&[c[0], c[1], c[2], c[3], c[4]]))
            .collect()
    }
}

/// The simulator's grip for parameters `p`.
pub fn grip_of(p: &GripParams) -> Grip {
    Grip::new(p[0], p[1], p[2], p[3], p[4])
}

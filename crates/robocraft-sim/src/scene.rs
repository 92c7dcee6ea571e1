//! Scenes: the domain, the object, the material, the fingers and the gripper's timing.

use std::path::{Path, PathBuf};

pub use robocraft_geom::FingerShape;
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::params::MpmParams;
use crate::solver::{GridSpec, TableContact};

/// The simulated box. Its floor is the table (z = 0) plus `boundary_cells` cells below it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Domain {
    /// Centre of the box in x and y, m.
    pub center_xy: [f32; 2],
    /// Edge length of the cubic box, m.
    pub size: f32,
    /// Grid cells per axis.
    pub cells: usize,
    /// Boundary layer of cells at each wall and below the table (PlasticineLab: 3).
    pub boundary_cells: usize,
}

impl Default for Domain {
    /// 64³ cells over 0.25 m, PlasticineLab's unit cube at 0.25 m per unit.
    fn default() -> Self {
        Domain {
            center_xy: [0.0, 0.0],
            size: 0.25,
            cells: 64,
            boundary_cells: 3,
        }
    }
}

impl Domain {
    /// Cell size, m.
    pub fn dx(&self) -> f32 {
        self.size / self.cells as f32
    }

    /// The grid of this domain.
    pub fn grid_spec(&self) -> GridSpec {
        let dx = self.dx();
        GridSpec {
            lower: [
                self.center_xy[0] - 0.5 * self.size,
                self.center_xy[1] - 0.5 * self.size,
                -(self.boundary_cells as f32) * dx,
            ],
            dx,
            cells: self.cells,
            boundary: self.boundary_cells,
        }
    }

    /// The region material and fingers may occupy, m: inside the wall layers, above the table.
    pub fn interior(&self) -> ([f32; 3], [f32; 3]) {
        let g = self.grid_spec();
        let inner = self.boundary_cells as f32 * g.dx;
        let outer = (self.cells - self.boundary_cells) as f32 * g.dx;
        (
            [g.lower[0] + inner, g.lower[1] + inner, 0.0],
            [g.lower[0] + outer, g.lower[1] + outer, g.lower[2] + outer],
        )
    }
}

/// How an object cloud file is turned into a solid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CloudFill {
    /// Fill the convex hull of the points.
    ConvexHull,
    /// Fill the union of balls around the points, of radius 1.5× their median nearest-neighbour
    /// spacing: right for dense interior samples of a non-convex shape (a letter).
    Balls,
}

/// The object's initial shape, world frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ObjectShape {
    /// An axis-aligned box.
    Cuboid {
        /// Edge lengths along x, y, z, m.
        size: [f32; 3],
        /// Centre, m.
        center: [f32; 3],
    },
    /// An upright cylinder.
    Cylinder {
        /// Radius, m.
        radius: f32,
        /// Height, m.
        height: f32,
        /// Centre, m.
        center: [f32; 3],
    },
    /// The solid filled inside a `.npy`/`.ply` point cloud (world frame, m).
    Cloud {
        /// The cloud file; relative paths are relative to the scene file.
        path: PathBuf,
        /// How the solid is built from the points.
        fill: CloudFill,
    },
}

/// The plasticine object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// Initial shape.
    pub shape: ObjectShape,
    /// Number of material points to aim for (the lattice gives about this many).
    pub particles: usize,
    /// Held in place (the paper's object is fixed by a rod): a sticky table. Otherwise the
    /// object rests on the table with `table_friction`.
    pub fixed: bool,
    /// Coulomb friction coefficient between a movable object and the table.
    pub table_friction: f32,
}

/// One finger.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FingerSpec {
    /// Tip geometry.
    pub shape: FingerShape,
    /// Radius, m.
    pub radius: f32,
    /// Length along the axis, m (for a capsule, of the axis segment between the caps).
    pub length: f32,
    /// Coulomb friction against the plasticine (PlasticineLab's primitive default 0.9).
    pub friction: f32,
}

impl Default for FingerSpec {
    fn default() -> Self {
        FingerSpec {
            shape: FingerShape::Cylinder,
            radius: 0.01,
            length: 0.08,
            friction: 0.9,
        }
    }
}

/// Timing of a grip and how the gripper travels between grips.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperSpec {
    /// Distance between the fingers' surfaces before a grip, m.
    pub opening: f32,
    /// Interval between recorded frames, s (a whole number of substeps).
    pub frame_dt: f32,
    /// Frames recorded while closing (the paper: 30).
    pub close_frames: usize,
    /// Frames recorded while opening, at the closing speed (the paper: 10).
    pub open_frames: usize,
    /// Speed of the unrecorded approach from above and of the withdrawal, m/s.
    pub travel_speed: f32,
    /// Distance between a finger and the material for the gripper to move freely, m.
    pub clearance: f32,
    /// Time the object is left alone after each grip, s, so its elastic rebound settles.
    pub settle_time: f32,
}

impl Default for GripperSpec {
    /// Frames of 4 ms: a 6 cm closing (the default opening to d = 2 cm) takes the 30 frames at
    /// 0.25 m/s per finger, the speed of the reference pinch.
    fn default() -> Self {
        GripperSpec {
            opening: 0.08,
            frame_dt: 0.004,
            close_frames: 30,
            open_frames: 10,
            travel_speed: 0.25,
            clearance: 0.004,
            settle_time: 0.02,
        }
    }
}

/// Everything needed to start a simulation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Name, for logs and episode files.
    pub name: String,
    /// The simulated box.
    pub domain: Domain,
    /// Material and solver constants.
    pub material: MpmParams,
    /// The object.
    pub object: ObjectSpec,
    /// The two fingers, the first on the −x side of the grip frame.
    pub fingers: [FingerSpec; 2],
    /// Grip timing.
    pub gripper: GripperSpec,
}

/// Names of the built-in scenes.
pub const PRESETS: [&str; 2] = ["default", "plasticinelab"];

impl Default for Scene {
    /// DESIGN.md's default: the paper's real setup, a 6 × 6 × 2.5 cm block held on the table.
    fn default() -> Self {
        Scene {
            name: "default".into(),
            domain: Domain::default(),
            material: MpmParams::default(),
            object: ObjectSpec {
                shape: ObjectShape::Cuboid {
                    size: [0.06, 0.06, 0.025],
                    center: [0.0, 0.0, 0.0125],
                },
                // Two particles per cell and axis (8 per cell), the usual MPM density.
                particles: 12_000,
                fixed: true,
                table_friction: 1.5,
            },
            fingers: [FingerSpec::default(), FingerSpec::default()],
            gripper: GripperSpec::default(),
        }
    }
}

impl Scene {
    /// The paper's simulated scene (RoboCraft `test_tasks.ipynb` on PlasticineLab) at 0.25 m
    /// per unit: a (0.25, 0.2, 0.25)-unit box of 20,000 particles, capsule fingers of radius
    /// 0.045 and height 0.2 with friction 1, yield stress 200, gravity 5, fingers 0.8 apart,
    /// 19 substeps of 1e-4 s per frame.
    pub fn plasticinelab() -> Scene {
        const UNIT: f32 = 0.25;
        // Stress scales as ρ·L²/T² = 1200 · 0.25², the factor that maps E 5e3 to 375 kPa.
        let stress = 1200.0 * UNIT * UNIT;
        let finger = FingerSpec {
            shape: FingerShape::Capsule,
            radius: 0.045 * UNIT,
            length: 0.2 * UNIT,
            friction: 1.0,
        };
        Scene {
            name: "plasticinelab".into(),
            domain: Domain::default(),
            material: MpmParams {
                yield_stress: 200.0 * stress,
                gravity: [0.0, 0.0, -5.0 * UNIT],
                ..MpmParams::default()
            },
            object: ObjectSpec {
                shape: ObjectShape::Cuboid {
                    size: [0.25 * UNIT, 0.25 * UNIT, 0.2 * UNIT],
                    center: [0.0, 0.0, 0.1 * UNIT],
                },
                particles: 20_000,
                fixed: true,
                table_friction: 100.0,
            },
            fingers: [finger.clone(), finger],
            gripper: GripperSpec {
                opening: (0.8 - 2.0 * 0.045) * UNIT,
                frame_dt: 19.0 * 1e-4,
                ..GripperSpec::default()
            },
        }
    }

    /// A built-in scene by name.
    pub fn preset(name: &str) -> Option<Scene> {
        match name {
            "default" => Some(Scene::default()),
            "plasticinelab" => Some(Scene::plasticinelab()),
            _ => None,
        }
    }

    /// A preset name or a JSON file.
    pub fn resolve(name_or_path: &str) -> Result<Scene> {
        if let Some(s) = Scene::preset(name_or_path) {
            return Ok(s);
        }
        let path = Path::new(name_or_path);
        if path.extension().is_some_and(|e| e == "json") || path.exists() {
            return Scene::load(path);
        }
        Err(SimError::Scene(format!(
            "`{name_or_path}` is neither a scene file nor a preset (presets: {})",
            PRESETS.join(", ")
        )))
    }

    /// Reads a scene from JSON; unknown fields are an error. A relative object cloud path is
    /// made relative to the scene file.
    pub fn load(path: &Path) -> Result<Scene> {
        let file_err = |reason: String| SimError::File {
            path: path.to_path_buf(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| file_err(e.to_string()))?;
        let mut scene: Scene =
            serde_json::from_str(&text).map_err(|e| file_err(format!("not a scene: {e}")))?;
        if let ObjectShape::Cloud { path: cloud, .. } = &mut scene.object.shape {
            if cloud.is_relative() {
                if let Some(dir) = path.parent() {
                    *cloud = dir.join(&*cloud);
                }
            }
        }
        scene.validate().map_err(|e| file_err(e.to_string()))?;
        Ok(scene)
    }

    /// Writes the scene as pretty JSON, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("a scene serialises");
        robocraft_geom::io::write_atomic(path, text.as_bytes())?;
        Ok(())
    }

    /// How the table treats the object.
    pub fn table_contact(&self) -> TableContact {
        if self.object.fixed {
            TableContact::Sticky
        } else {
            TableContact::Friction(self.object.table_friction)
        }
    }

    /// Substeps between two recorded frames.
    pub fn substeps_per_frame(&self) -> usize {
        (self.gripper.frame_dt / self.material.dt).round().max(1.0) as usize
    }

    /// Fastest speed a finger moves at, m/s.
    pub fn max_tool_speed(&self) -> f32 {
        let g = &self.gripper;
        let close = 0.5 * g.opening / (g.close_frames.max(1) as f32 * g.frame_dt);
        close.max(g.travel_speed)
    }

    /// Checks the scene is consistent and its time step stable.
    pub fn validate(&self) -> Result<()> {
        let bad = |why: String| Err(SimError::Scene(why));
        let d = &self.domain;
        if !(d.size.is_finite() && d.size > 0.0) {
            return bad(format!("domain.size {} m must be positive", d.size));
        }
        if d.cells < 8 || d.cells > 1024 {
            return bad(format!("domain.cells {} must lie in 8..=1024", d.cells));
        }
        if 2 * d.boundary_cells + 4 > d.cells || d.boundary_cells < 2 {
            return bad(format!(
                "domain.boundary_cells {} must be at least 2 and leave room inside {} cells",
                d.boundary_cells, d.cells
            ));
        }
        self.material.validate(d.dx(), self.max_tool_speed())?;
        let g = &self.gripper;
        let positive = [
            ("gripper.opening", g.opening),
            ("gripper.frame_dt", g.frame_dt),
            ("gripper.travel_speed", g.travel_speed),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} {v} must be positive"));
            }
        }
        if !(g.clearance.is_finite()
            && g.clearance >= 0.0
            && g.settle_time.is_finite()
            && g.settle_time >= 0.0)
        {
            return bad("gripper.clearance and gripper.settle_time must not be negative".into());
        }
        if g.close_frames == 0 {
            return bad("gripper.close_frames must be at least 1".into());
        }
        let ratio = g.frame_dt / self.material.dt;
        if (ratio - ratio.round()).abs() > 1e-3 * ratio.max(1.0) {
            return bad(format!(
                "gripper.frame_dt {} s is not a whole number of substeps of {} s",
                g.frame_dt, self.material.dt
            ));
        }
        for (i, f) in self.fingers.iter().enumerate() {
            if !(f.radius.is_finite() && f.radius > 0.0 && f.length.is_finite() && f.length > 0.0) {
                return bad(format!("fingers[{i}]: radius and length must be positive"));
            }
            if !(f.friction.is_finite() && f.friction >= 0.0) {
                return bad(format!("fingers[{i}].friction must not be negative"));
            }
        }
        let o = &self.object;
        if o.particles == 0 || o.particles > 10_000_000 {
            return bad(format!(
                "object.particles {} must lie in 1..=10,000,000",
                o.particles
            ));
        }
        if !(o.table_friction.is_finite() && o.table_friction >= 0.0) {
            return bad("object.table_friction must not be negative".into());
        }
        let (lo, hi) = d.interior();
        let check_box = |blo: [f32; 3], bhi: [f32; 3]| -> Result<()> {
            for a in 0..3 {
                if !(blo[a] >= lo[a] - 1e-6 && bhi[a] <= hi[a] + 1e-6) {
                    return Err(SimError::Scene(format!(
                        "the object [{:?}, {:?}] m does not fit inside the domain's interior \
                         [{:?}, {:?}] m",
                        blo, bhi, lo, hi
                    )));
                }
            }
            Ok(())
        };
        match &o.shape {
            ObjectShape::Cuboid { size, center } => {
                if size.iter().chain(center).any(|v| !v.is_finite())
                    || size.iter().any(|&s| s <= 0.0)
                {
                    return bad(format!(
                        "object cuboid size {size:?} must be positive and finite"
                    ));
                }
                check_box(
                    [0, 1, 2].map(|a| center[a] - 0.5 * size[a]),
                    [0, 1, 2].map(|a| center[a] + 0.5 * size[a]),
                )?;
            }
            ObjectShape::Cylinder {
                radius,
                height,
                center,
            } => {
                if !(radius.is_finite() && *radius > 0.0 && height.is_finite() && *height > 0.0)
                    || center.iter().any(|v| !v.is_finite())
                {
                    return bad("object cylinder radius and height must be positive".into());
                }
                check_box(
                    [
                        center[0] - radius,
                        center[1] - radius,
                        center[2] - 0.5 * height,
                    ],
                    [
                        center[0] + radius,
                        center[1] + radius,
                        center[2] + 0.5 * height,
                    ],
                )?;
            }
            ObjectShape::Cloud { .. } => {}
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_round_trip() {
        for name in PRESETS {
            let s = Scene::preset(name).unwrap();
            s.validate().unwrap();
            let text = serde_json::to_string(&s).unwrap();
            let back: Scene = serde_json::from_str(&text).unwrap();
            assert_eq!(s, back);
        }
        assert_eq!(Scene::default().substeps_per_frame(), 40);
        assert_eq!(Scene::plasticinelab().substeps_per_frame(), 19);
    }

    #[test]
    fn unknown_fields_are_rejected() {
        let mut v = serde_json::to_value(Scene::default()).unwrap();
        v["material"]["youngs_modulos"] = serde_json::json!(1.0);
        let err = serde_json::from_value::<Scene>(v).unwrap_err().to_string();
        assert!(err.contains("youngs_modulos"), "{err}");
    }

    #[test]
    fn object_outside_domain_is_refused() {
        let mut s = Scene::default();
        s.object.shape = ObjectShape::Cuboid {
            size: [0.06, 0.06, 0.025],
            center: [0.11, 0.0, 0.0125],
        };
        assert!(s
            .validate()
            .unwrap_err()
            .to_string()
            .contains("does not fit"));
    }
}

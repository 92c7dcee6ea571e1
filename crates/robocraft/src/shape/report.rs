//! What a shaping run writes: each grip's particles and picture, and `result.json`.

use std::path::Path;

use anyhow::{Context, Result};
use robocraft_geom::collider::finger_axis;
use robocraft_geom::metrics::{gap_closed, voxel_iou};
use robocraft_geom::Points;
use robocraft_planner::benchmark::TargetRow;
use robocraft_planner::{grip_of, ActionSpace, Combine, MpcResult, MpcStep};
use robocraft_shapes::TargetSpec;
use robocraft_sim::{FingerShape, GripperTrajectory, Scene};
use robocraft_world::Observe;
use serde::Serialize;

use super::Shaper;
use crate::plot::TopSide;

/// The top and side views of each grip's result over the target.
pub(super) struct Picture {
    target: Vec<[f32; 3]>,
    center: [f32; 3],
    /// World width both views show, m: 12 cm, or the target's span and 3 cm of table.
    extent: f32,
}

impl Picture {
    pub(super) fn new(target: &Points) -> Picture {
        let c = target.centroid().unwrap_or([0.0; 3]);
        let span = target
            .bounds()
            .map(|(lo, hi)| (hi[0] - lo[0]).max(hi[1] - lo[1]))
            .unwrap_or(0.0);
        Picture {
            target: target.to_vec(),
            center: [c[0], c[1], 0.0],
            extent: (span + 0.03).max(0.12),
        }
    }

    fn draw(&self, step: &MpcStep, scene: &Scene) -> crate::plot::Canvas {
        let mut view = TopSide::new(self.center, self.extent);
        view.dots(&self.target, [150, 150, 150], 4.0, 0.45);
        view.dots(&step.truth, [40, 90, 200], 3.0, 0.85);
        // The fingers where they closed.
        let traj = GripperTrajectory::new(&grip_of(&step.grip), scene);
        let poses = traj.finger_poses(traj.closed);
        for (pose, spec) in poses.iter().zip(&scene.fingers) {
            let [a, b] = finger_axis(pose, spec.length);
            let flat = matches!(spec.shape, FingerShape::Cylinder);
            for panel in [view.top, view.side] {
                view.canvas.finger(
                    &panel,
                    &[a.x, a.y, a.z],
                    &[b.x, b.y, b.z],
                    spec.radius,
                    flat,
                );
            }
        }
        view.finish(0.01)
    }
}

pub(super) fn write_step(
    out: &Path,
    k: usize,
    step: &MpcStep,
    picture: &Picture,
    scene: &Scene,
) -> Result<()> {
    Points::new(step.truth.clone())
        .write(&out.join(format!("grip_{k}.npy")))
        .with_context(|| format!("writing grip_{k}.npy"))?;
    Points::new(step.observed.clone())
        .write(&out.join(format!("grip_{k}_observed.npy")))
        .with_context(|| format!("writing grip_{k}_observed.npy"))?;
    if !step.predicted.is_empty() {
        Points::new(step.predicted.clone())
            .write(&out.join(format!("grip_{k}_predicted.npy")))
            .with_context(|| format!("writing grip_{k}_predicted.npy"))?;
    }
    picture
        .draw(step, scene)
        .write_png(&out.join(format!("grip_{k}.png")))
}

/// Per-grip record in result.json.
#[derive(Serialize)]
pub(super) struct GripRecord {
    pub(super) grip: [f32; 5],
    pub(super) planned_cost: Option<f64>,
    pub(super) planned_cost_s: Option<f64>,
    pub(super) observed_cost_s: f64,
    pub(super) cd: f64,
    pub(super) emd: f64,
    pub(super) hd: f64,
    pub(super) cd_s: f64,
    pub(super) emd_s: f64,
    pub(super) hd_s: f64,
    pub(super) plan_seconds: f64,
    pub(super) rollouts: f64,
    /// Candidate plans the grip field ranked besides the rollouts.
    pub(super) screened: usize,
    /// With `--verify`: the finalists' costs in the rebuilt simulator and under the model,
    /// spacings, the planner's best first, and which was executed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) verified: Option<serde_json::Value>,
    pub(super) execute_seconds: f64,
}

/// The voxel size of the IoU reading, m (RoboCook's 1 cm).
pub(crate) const IOU_CELL: f32 = 0.01;

/// result.json, and the line `--json` prints.
#[derive(Serialize, Clone)]
pub struct ShapeReport {
    /// The target's outcome as the benchmark's tables read it: final and untouched distances,
    /// the floor, the shares closed, the IoU, grips and planning times.
    #[serde(flatten)]
    pub(crate) row: TargetRow,
    pub(crate) planner: String,
    pub(crate) observe: String,
    pub(crate) model: Option<String>,
    /// How the models' costs combined, when there were several (`mean` or `worst`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) ensemble: Option<Combine>,
    /// Views each of the first model's predictions averaged (`--view-turns`, `--view-mirror`;
    /// 1: the network alone).
    pub(crate) views: usize,
    pub(crate) budget: f64,
    /// The planner's seed.
    pub(crate) seed: u64,
    /// Candidate plans the grip field ranked before each plan's random shooting (0: none).
    pub(crate) screen: usize,
    pub(crate) horizon: usize,
    /// The observed cost under which the loop stopped, spacings (`--stop`).
    pub(crate) stop: f64,
    /// The gain a plan had to promise, and the factor of the wider search before stopping.
    pub(crate) min_gain: f64,
    /// The rise of the observed cost that stopped the loop (`None`: off).
    pub(crate) stop_rise: Option<f64>,
    pub(crate) wider_budget: f64,
    /// Finalists physics chose among (`--verify`; 0: none).
    #[serde(default)]
    pub(crate) verify: usize,
    /// How far apart the finalists lay at least, a fraction of a grip parameter's range.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) verify_apart: Option<f32>,
    /// The shape cost the planner lowered.
    pub(crate) weights: robocraft_planner::CostWeights,
    /// Where grips could go.
    pub(crate) action_space: ActionSpace,
    pub(crate) spacing: f64,
    pub(crate) cd: f64,
    pub(crate) emd: f64,
    pub(crate) hd: f64,
    /// The untouched object's HD, spacings (written once, as the row's `initial_hd_s`).
    #[serde(skip)]
    pub(crate) initial_hd_s: f64,
    pub(crate) stopped: String,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub(crate) per_grip: Vec<serde_json::Value>,
}

impl ShapeReport {
    pub(crate) fn new(
        shaper: &Shaper,
        target: &TargetSpec,
        result: &MpcResult,
        floor: Option<robocraft_planner::Scores>,
    ) -> Result<ShapeReport> {
        let s = shaper.spacing;
        let f = result.final_scores();
        let i = result.initial_scores.in_spacings(s);
        let final_particles = result.steps.last().map_or(&result.initial, |st| &st.truth);
        let iou = voxel_iou(final_particles, target.points(), IOU_CELL)?;
        let initial_iou = voxel_iou(&result.initial, target.points(), IOU_CELL)?;
        let closed = |untouched: f64, end: f64, floor: Option<f64>| {
            floor.and_then(|fl| gap_closed(untouched, end, fl))
        };
        let per_grip = result
            .steps
            .iter()
            .map(|st| {
                let sc = st.scores.in_spacings(s);
                let finite = |v: f64| v.is_finite().then_some(v);
                serde_json::to_value(GripRecord {
                    grip: st.grip,
                    planned_cost: finite(st.planned_cost),
                    planned_cost_s: finite(st.planned_cost / s),
                    observed_cost_s: st.observed_cost / s,
                    cd: st.scores.cd,
                    emd: st.scores.emd,
                    hd: st.scores.hd,
                    cd_s: sc.cd,
                    emd_s: sc.emd,
                    hd_s: sc.hd,
                    plan_seconds: st.plan_seconds,
                    rollouts: st.spent,
                    screened: st.screened,
                    verified: st.verified.as_ref().map(|v| {
                        let spacings = |c: &[f64]| c.iter().map(|c| c / s).collect::<Vec<_>>();
                        serde_json::json!({
                            "costs_s": spacings(&v.costs),
                            "model_costs_s": spacings(&v.model_costs),
                            "chosen": v.chosen,
                        })
                    }),
                    execute_seconds: st.execute_seconds,
                })
                .expect("serialisable")
            })
            .collect();
        Ok(ShapeReport {
            row: TargetRow {
                target: target.name(),
                grips: result.steps.len(),
                cd_s: f.cd / s,
                emd_s: f.emd / s,
                hd_s: f.hd / s,
                initial_cd_s: i.cd,
                initial_emd_s: i.emd,
                initial_hd_s: Some(i.hd),
                floor_cd_s: floor.map(|fl| fl.cd / s),
                floor_emd_s: floor.map(|fl| fl.emd / s),
                closed_cd: closed(result.initial_scores.cd, f.cd, floor.map(|fl| fl.cd)),
                closed_emd: closed(result.initial_scores.emd, f.emd, floor.map(|fl| fl.emd)),
                iou: Some(iou),
                initial_iou: Some(initial_iou),
                plan_seconds: result.steps.iter().map(|st| st.plan_seconds).collect(),
            },
            planner: shaper.planner_name().to_string(),
            observe: match shaper.observe {
                Observe::Perception => "perception".into(),
                Observe::Gt => "gt".into(),
            },
            model: (!shaper.model_dirs.is_empty()).then(|| {
                let dirs: Vec<String> = shaper
                    .model_dirs
                    .iter()
                    .map(|d| d.display().to_string())
                    .collect();
                dirs.join(", ")
            }),
            ensemble: (shaper.models.len() > 1).then_some(shaper.combine),
            views: shaper
                .models
                .first()
                .map_or(1, |m| m.plain.config.view_count()),
            budget: shaper.planner.budget,
            seed: shaper.planner.seed,
            screen: if shaper.models.iter().any(|m| m.field().is_some()) {
                shaper.planner.screen
            } else {
                0
            },
            horizon: shaper.mpc.horizon,
            stop: shaper.mpc.stop_cost_spacings,
            min_gain: shaper.mpc.min_gain,
            stop_rise: shaper.mpc.stop_rise,
            wider_budget: shaper.mpc.wider_budget,
            verify: shaper.mpc.verify,
            verify_apart: (shaper.mpc.verify > 1).then_some(shaper.planner.finalist_separation),
            weights: shaper.mpc.weights,
            action_space: shaper.mpc.action_space.clone(),
            spacing: s,
            cd: f.cd,
            emd: f.emd,
            hd: f.hd,
            initial_hd_s: i.hd,
            stopped: result.stopped.clone(),
            per_grip,
        })
    }

    pub(crate) fn summary(&self) -> serde_json::Value {
        serde_json::json!({
            "cd": self.cd, "emd": self.emd, "hd": self.hd,
            "cd_s": self.row.cd_s, "emd_s": self.row.emd_s, "hd_s": self.row.hd_s,
            "grips": self.row.grips, "plan_seconds": self.row.plan_seconds,
            "closed_cd": self.row.closed_cd, "closed_emd": self.row.closed_emd,
            "iou": self.row.iou, "initial_iou": self.row.initial_iou,
        })
    }
}

//! `robocraft shape` and `robocraft benchmark`: closed-loop shaping toward targets.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use robocraft_dynamics::burn::prelude::Device;
use robocraft_dynamics::load_model;
use robocraft_geom::io::write_atomic;
use robocraft_geom::metrics::{gap_closed, voxel_iou};
use robocraft_geom::Points;
use robocraft_geom::PARTICLES;
use robocraft_planner::benchmark::{
    compare, comparison_markdown, BenchmarkTables, ComparisonRun, TargetRow, COMPARISON_SEEDS,
};
use robocraft_planner::{
    grip_of, ActionSpace, Combine, CostWeights, ModelObjective, Mpc, MpcConfig, MpcResult, MpcStep,
    Objective, PlanWith, Planner, PlannerConfig, PlannerKind, PlanningModel,
};
use robocraft_shapes::{resolve_target, sampling_floor, TargetParams, TargetSpec};
use robocraft_sim::objects::particle_spacing;
use robocraft_sim::{FingerShape, GripList, GripperTrajectory, Scene};
use robocraft_world::{reachable, Observe, World};
use serde::Serialize;

use crate::plot::TopSide;
use crate::targets::{contact_sheet, params_for_scene, parse_names, SheetItem, TargetSet};

/// Where `shape` looks for the shipped model when `--model` is not given: `models/default`
/// under the working directory, then under the source tree the binary was built from.
fn default_model() -> Result<PathBuf> {
    let candidates = [
        PathBuf::from("models/default"),
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default"),
    ];
    for c in &candidates {
        if c.join("config.json").is_file() {
            return Ok(c.clone());
        }
    }
    bail!(
        "no --model given and the shipped model is missing: looked for {} and {}",
        candidates[0].join("config.json").display(),
        candidates[1].join("config.json").display()
    )
}

/// Settings shared by `shape` and `benchmark`.
#[derive(Args, Clone)]
pub struct ShapeSettings {
    /// Model folder (default: the shipped `models/default`). Repeat it to plan with an
    /// ensemble (see --ensemble), about as many times slower as there are models.
    #[arg(long)]
    pub model: Vec<PathBuf>,
    /// How several models' costs of a plan combine: mean, or worst (a plan looks good only if
    /// every model predicts it does).
    #[arg(long, value_enum, default_value_t = EnsembleArg::Mean)]
    pub ensemble: EnsembleArg,
    /// Planner: rs-lbfgs (the paper's), rs, cem, gd, lbfgs, random (no model), or sim (random
    /// shooting through the MPM simulator itself).
    #[arg(long, value_enum, default_value_t = PlannerArg::RsLbfgs)]
    pub planner: PlannerArg,
    /// How the object is observed between grips: perception (cameras and the perception
    /// pipeline) or gt (the simulator's particles).
    #[arg(long, value_enum, default_value_t = ObserveArg::Perception)]
    pub observe: ObserveArg,
    /// Grips executed at most.
    #[arg(long, default_value_t = 5)]
    pub max_grips: usize,
    /// Grips planned ahead (default 2; 1 for the sim planner).
    #[arg(long)]
    pub horizon: Option<usize>,
    /// Rollouts each plan may spend (default 64, a gradient counting 2.5 by the host path and 4
    /// through burn; 8 simulations for the sim planner).
    #[arg(long)]
    pub budget: Option<f64>,
    /// Stop once the observed cost is under this many particle spacings (two samplings of one
    /// target score 0.63: 0.9·EMD 0.59 + 0.1·CD 1.02).
    #[arg(long, default_value_t = MpcConfig::default().stop_cost_spacings)]
    pub stop: f64,
    /// Grip only when the best plan is predicted to lower the observed cost by this fraction
    /// (0: always grip, as the paper does).
    #[arg(long, default_value_t = MpcConfig::default().min_gain)]
    pub min_gain: f64,
    /// Where grips may go: auto (the policy the model's training data was collected with,
    /// shaping where there is no model), centred (the paper's: centres within 1.5 cm of the
    /// centroid, gaps 1.5–4.5 cm) or shaping (centres anywhere over the footprint and 1 cm past
    /// it, gaps 0.5–6 cm).
    #[arg(long, value_enum, default_value_t = ActionSpaceArg::Auto)]
    pub action_space: ActionSpaceArg,
    /// How far a grip's centre may be from the object's centroid along x and y, m [default:
    /// the action space's].
    #[arg(long)]
    pub center_reach: Option<f32>,
    /// Planner seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A preset or scene JSON: the object that is shaped.
    #[arg(long, default_value = "default")]
    pub scene: String,
}

/// Arguments of `robocraft shape`.
#[derive(Args)]
pub struct ShapeArgs {
    /// A built-in target (A–Z, heart, star, cross, crescent, diamond), a reachable one
    /// (`reach-pinch`, … : `robocraft targets --set reachable`) or a `.npy`/`.ply` cloud.
    #[arg(long)]
    pub target: String,
    /// Folder for actions.json, result.json, the particles after each grip and the pictures.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub settings: ShapeSettings,
    /// Print the final metrics as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// One shaping run, everything it needs.
struct Shaper {
    scene: Scene,
    /// The learned models to plan with: one, several (an ensemble), or none.
    models: Vec<PlanningModel>,
    /// How several models' costs combine.
    combine: Combine,
    planner: PlannerConfig,
    use_sim: bool,
    mpc: MpcConfig,
    observe: Observe,
    spacing: f64,
    model_dirs: Vec<PathBuf>,
    /// How built-in targets are sized and sampled for the scene's object.
    target_params: TargetParams,
}

/// `--planner`: a planner through the learned model, or random shooting through the simulator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PlannerArg {
    /// Random shooting refined by L-BFGS (the paper's).
    RsLbfgs,
    /// Random shooting.
    Rs,
    /// The cross-entropy method.
    Cem,
    /// Projected gradient descent (Adam).
    Gd,
    /// Projected L-BFGS.
    Lbfgs,
    /// Uniform grips, no model.
    Random,
    /// Random shooting through the MPM simulator itself.
    Sim,
}

impl PlannerArg {
    /// The planner and whether it plans through the simulator.
    fn kind(self) -> (PlannerKind, bool) {
        match self {
            PlannerArg::RsLbfgs => (PlannerKind::RsLbfgs, false),
            PlannerArg::Rs => (PlannerKind::Rs, false),
            PlannerArg::Cem => (PlannerKind::Cem, false),
            PlannerArg::Gd => (PlannerKind::Gd, false),
            PlannerArg::Lbfgs => (PlannerKind::Lbfgs, false),
            PlannerArg::Random => (PlannerKind::Random, false),
            PlannerArg::Sim => (PlannerKind::Rs, true),
        }
    }
}

/// `--observe`: how the object is seen between grips.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ObserveArg {
    /// Cameras and the perception pipeline.
    Perception,
    /// The simulator's particles.
    Gt,
}

impl ObserveArg {
    fn name(self) -> &'static str {
        match self {
            ObserveArg::Perception => "perception",
            ObserveArg::Gt => "gt",
        }
    }
}

/// `--action-space`: where grips may go.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ActionSpaceArg {
    /// The space of the behaviour policy the model's data was collected with.
    Auto,
    /// The paper's behaviour policy's: grips near the centroid.
    Centred,
    /// The shaping policy's: grips anywhere on the object.
    Shaping,
}

/// The action space of the data a model was trained on: the shaping space where every
/// collection it names used the shaping policy, the centred one otherwise (also for a model that
/// records no collection: the paper's policy was the only one then).
fn space_of_model(config: &robocraft_dynamics::ModelConfig) -> ActionSpace {
    let collections = &config.provenance.collections;
    let shaping = !collections.is_empty()
        && collections
            .iter()
            .all(|c| matches!(c.policy, robocraft_data::GripPolicy::Shaping(_)));
    if shaping {
        ActionSpace::shaping()
    } else {
        ActionSpace::default()
    }
}

/// `--ensemble`: how several models' costs of a plan combine.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EnsembleArg {
    /// Their mean.
    Mean,
    /// The highest.
    Worst,
}

impl Shaper {
    fn new(settings: &ShapeSettings) -> Result<Shaper> {
        let scene = Scene::resolve(&settings.scene)
            .with_context(|| format!("loading the scene `{}`", settings.scene))?;
        let (kind, use_sim) = settings.planner.kind();
        let observe = match settings.observe {
            ObserveArg::Perception => Observe::Perception,
            ObserveArg::Gt => Observe::Gt,
        };
        let needs_model = !use_sim && kind != PlannerKind::Random;
        let model_dirs = if !needs_model {
            Vec::new()
        } else if settings.model.is_empty() {
            vec![default_model()?]
        } else {
            settings.model.clone()
        };
        let device = Device::flex().autodiff();
        let mut spaces = Vec::new();
        let models = model_dirs
            .iter()
            .map(|dir| {
                let (model, config) = load_model(dir, &device)
                    .with_context(|| format!("loading the model {}", dir.display()))?;
                spaces.push(space_of_model(&config));
                PlanningModel::new(model, &config, scene.gripper.clone())
                    .with_context(|| format!("planning with the model {}", dir.display()))
            })
            .collect::<Result<Vec<_>>>()?;
        let mut action_space = match settings.action_space {
            ActionSpaceArg::Centred => ActionSpace::default(),
            ActionSpaceArg::Shaping => ActionSpace::shaping(),
            // An ensemble plans where all its models have data.
            ActionSpaceArg::Auto if spaces.iter().any(|s| *s == ActionSpace::default()) => {
                ActionSpace::default()
            }
            ActionSpaceArg::Auto => ActionSpace::shaping(),
        };
        if let Some(reach) = settings.center_reach {
            action_space.center_reach = reach;
        }
        let spacing = particle_spacing(&scene.object, PARTICLES)
            .context("filling the scene's object to measure its volume")?;
        let planner = PlannerConfig {
            kind,
            budget: settings.budget.unwrap_or(if use_sim {
                8.0
            } else {
                PlannerConfig::default().budget
            }),
            seed: settings.seed,
            ..PlannerConfig::default()
        };
        planner
            .validate()
            .context("checking the planner settings")?;
        let mpc = MpcConfig {
            horizon: settings.horizon.unwrap_or(if use_sim { 1 } else { 2 }),
            max_grips: settings.max_grips,
            stop_cost_spacings: settings.stop,
            min_gain: settings.min_gain,
            action_space,
            ..MpcConfig::default()
        };
        mpc.action_space
            .validate(scene.gripper.opening)
            .context("checking --center-reach")?;
        let combine = match settings.ensemble {
            EnsembleArg::Mean => Combine::Mean,
            EnsembleArg::Worst => Combine::Worst,
        };
        let target_params = params_for_scene(&scene, PARTICLES, None, 0)?;
        Ok(Shaper {
            target_params,
            scene,
            models,
            combine,
            planner,
            use_sim,
            mpc,
            observe,
            spacing,
            model_dirs,
        })
    }

    fn planner_name(&self) -> &'static str {
        if self.use_sim {
            "sim"
        } else {
            self.planner.kind.name()
        }
    }

    fn target(&self, spec: &str) -> Result<TargetSpec> {
        let target = match reachable::sequence(spec) {
            Some(sequence) => {
                let sequence = sequence?;
                tracing::info!(target = %sequence.name, "simulating the target's grips");
                let r = reachable::reach(&sequence, &self.scene, PARTICLES, 0)
                    .with_context(|| format!("simulating the grips of `{spec}`"))?;
                TargetSpec::Reached {
                    name: r.name,
                    points: Points::new(r.points),
                    floor: r.floor,
                }
            }
            None => resolve_target(spec, &self.target_params)
                .with_context(|| format!("reading the target `{spec}`"))?,
        };
        if target.points().len() != PARTICLES {
            bail!(
                "the target `{spec}` has {} points; shaping compares {PARTICLES} particles (EMD needs equal counts)",
                target.points().len()
            );
        }
        Ok(target)
    }

    /// Shapes toward `target`, writing everything into `out`.
    fn run(&self, target: &TargetSpec, out: &Path, quiet: bool) -> Result<ShapeReport> {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let mut world = World::new(&self.scene, self.observe, PARTICLES, self.planner.seed)
            .context("starting the simulated world")?;
        let mpc = Mpc {
            config: self.mpc.clone(),
            planner: self.planner.clone(),
            plan_with: match (self.models.as_slice(), self.use_sim) {
                (_, true) => PlanWith::Simulator,
                // Only the random baseline comes without a model.
                ([], false) => PlanWith::Nothing,
                ([m], false) => PlanWith::Model(m),
                (all, false) => PlanWith::Ensemble(all, self.combine),
            },
            spacing: self.spacing,
        };
        let points = target.points();
        points
            .write(&out.join("target.npy"))
            .with_context(|| format!("writing {}", out.join("target.npy").display()))?;
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(self.mpc.max_grips as u64)
        };
        bar.set_style(
            ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} grips, {elapsed}")
                .expect("valid template"),
        );
        bar.set_message(format!("shaping {}", target.name()));
        let picture = Picture::new(points);
        let mut failure: Option<anyhow::Error> = None;
        let mut index = 0usize;
        let result = mpc
            .run(&mut world, points, &mut |s| {
                index += 1;
                if let Err(e) = write_step(out, index, s, &picture, &self.scene) {
                    failure.get_or_insert(e);
                }
                bar.inc(1);
            })
            .with_context(|| format!("shaping toward {}", target.name()))?;
        bar.finish_and_clear();
        if let Some(e) = failure {
            return Err(e);
        }
        Points::new(result.initial.clone())
            .write(&out.join("initial.npy"))
            .context("writing initial.npy")?;
        Points::new(result.initial_observed.clone())
            .write(&out.join("initial_observed.npy"))
            .context("writing initial_observed.npy")?;
        let floor = match target {
            TargetSpec::Builtin(t) => Some(
                sampling_floor(t, &self.target_params).context("sampling the target's floor")?,
            ),
            TargetSpec::Reached { floor, .. } => Some(*floor),
            TargetSpec::Cloud { .. } => None,
        };
        let report = ShapeReport::new(self, target, &result, floor)?;
        let actions = GripList {
            grips: result.steps.iter().map(|s| grip_of(&s.grip)).collect(),
        };
        write_json(&out.join("actions.json"), &actions)?;
        write_json(&out.join("result.json"), &report)?;
        Ok(report)
    }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    write_atomic(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

/// The top and side views of each grip's result over the target.
struct Picture {
    target: Vec<[f32; 3]>,
    center: [f32; 3],
    /// World width both views show, m: 12 cm, or the target's span and 3 cm of table.
    extent: f32,
}

impl Picture {
    fn new(target: &Points) -> Picture {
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
            let half = 0.5 * spec.length;
            let a = pose.transform_point(&nalgebra_point(0.0, 0.0, -half));
            let b = pose.transform_point(&nalgebra_point(0.0, 0.0, half));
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

fn nalgebra_point(x: f32, y: f32, z: f32) -> nalgebra::Vector3<f32> {
    nalgebra::Vector3::new(x, y, z)
}

fn write_step(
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
struct GripRecord {
    grip: [f32; 5],
    planned_cost: Option<f64>,
    planned_cost_s: Option<f64>,
    observed_cost_s: f64,
    cd: f64,
    emd: f64,
    hd: f64,
    cd_s: f64,
    emd_s: f64,
    hd_s: f64,
    plan_seconds: f64,
    rollouts: f64,
    execute_seconds: f64,
}

/// The voxel size of the IoU reading, m (RoboCook's 1 cm).
const IOU_CELL: f32 = 0.01;

/// result.json, and the line `--json` prints.
#[derive(Serialize, Clone)]
pub struct ShapeReport {
    /// The target's outcome as the benchmark's tables read it: final and untouched distances,
    /// the floor, the shares closed, the IoU, grips and planning times.
    #[serde(flatten)]
    row: TargetRow,
    planner: String,
    observe: String,
    model: Option<String>,
    /// How the models' costs combined, when there were several (`mean` or `worst`).
    #[serde(skip_serializing_if = "Option::is_none")]
    ensemble: Option<Combine>,
    budget: f64,
    horizon: usize,
    /// Where grips could go.
    action_space: ActionSpace,
    spacing: f64,
    cd: f64,
    emd: f64,
    hd: f64,
    initial_hd_s: f64,
    stopped: String,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    per_grip: Vec<serde_json::Value>,
}

impl ShapeReport {
    fn new(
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
            budget: shaper.planner.budget,
            horizon: shaper.mpc.horizon,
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

    fn summary(&self) -> serde_json::Value {
        serde_json::json!({
            "cd": self.cd, "emd": self.emd, "hd": self.hd,
            "cd_s": self.row.cd_s, "emd_s": self.row.emd_s, "hd_s": self.row.hd_s,
            "grips": self.row.grips, "plan_seconds": self.row.plan_seconds,
            "closed_cd": self.row.closed_cd, "closed_emd": self.row.closed_emd,
            "iou": self.row.iou, "initial_iou": self.row.initial_iou,
        })
    }
}

/// Runs `robocraft shape`.
pub fn run_shape(args: &ShapeArgs) -> Result<()> {
    let shaper = Shaper::new(&args.settings)?;
    let target = shaper.target(&args.target)?;
    let report = shaper.run(&target, &args.out, false)?;
    let row = &report.row;
    if args.json {
        println!("{}", report.summary());
    } else {
        eprintln!(
            "{}: {} grips with {}; CD {:.2} EMD {:.2} HD {:.2} spacings (from {:.2} {:.2} {:.2}); wrote {}",
            row.target,
            row.grips,
            report.planner,
            row.cd_s,
            row.emd_s,
            row.hd_s,
            row.initial_cd_s,
            row.initial_emd_s,
            report.initial_hd_s,
            args.out.display()
        );
        let share = |v: Option<f64>| v.map_or("unknown (no floor)".into(), |v| format!("{v:.2}"));
        eprintln!(
            "  gap closed: {} by CD, {} by EMD; voxel IoU at 1 cm {:.2} (from {:.2})",
            share(row.closed_cd),
            share(row.closed_emd),
            row.iou.unwrap_or(f64::NAN),
            row.initial_iou.unwrap_or(f64::NAN)
        );
    }
    Ok(())
}

/// Arguments of `robocraft benchmark`.
#[derive(Args)]
pub struct BenchmarkArgs {
    /// Folder for one sub-folder per target, results.json and results.md.
    #[arg(long)]
    pub out: PathBuf,
    /// Which target set: letters (26 letters and 5 shapes), reachable (shapes that committed
    /// grip sequences make in the simulator) or all.
    #[arg(long, value_enum, default_value_t = TargetSet::Letters)]
    pub set: TargetSet,
    /// `all` (the whole set) or comma-separated target names.
    #[arg(long, default_value = "all")]
    pub targets: String,
    /// The optimiser comparison: these planners (comma-separated, e.g. rs,cem,gd,lbfgs,rs-lbfgs)
    /// each plan from the initial object toward every target at the same budget, three seeds.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub planners: Vec<PlannerArg>,
    /// Only targets i with i % N = I (I/N), so shards on many machines fill one folder.
    #[arg(long, default_value = "0/1")]
    pub shard: robocraft_data::collect::Shard,
    #[command(flatten)]
    pub settings: ShapeSettings,
    /// Print results.json on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs `robocraft benchmark`.
pub fn run_benchmark(args: &BenchmarkArgs) -> Result<()> {
    let names = parse_names(&args.targets, args.set)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let shaper = Shaper::new(&args.settings)?;
    if !args.planners.is_empty() {
        return compare_planners(args, &shaper, &names);
    }
    let mine: Vec<&String> = names
        .iter()
        .enumerate()
        .filter(|(i, _)| args.shard.contains(*i))
        .map(|(_, n)| n)
        .collect();
    let total = Instant::now();
    for (k, name) in mine.iter().enumerate() {
        let dir = args.out.join(name.as_str());
        if dir.join("result.json").is_file() {
            tracing::info!(target = %name, "already shaped; skipped");
            continue;
        }
        let target = shaper.target(name)?;
        let t = Instant::now();
        let report = shaper.run(&target, &dir, true)?;
        eprintln!(
            "[{}/{}] {name}: CD {:.2} EMD {:.2} HD {:.2} spacings after {} grips ({:.0} s)",
            k + 1,
            mine.len(),
            report.row.cd_s,
            report.row.emd_s,
            report.row.hd_s,
            report.row.grips,
            t.elapsed().as_secs_f64()
        );
    }
    // The tables cover every target shaped in this folder, whichever shard shaped it.
    let mut rows: Vec<TargetRow> = Vec::new();
    for name in &names {
        let path = args.out.join(name).join("result.json");
        if let Ok(text) = std::fs::read_to_string(&path) {
            let row: TargetRow = serde_json::from_str(&text)
                .with_context(|| format!("reading {}", path.display()))?;
            rows.push(row);
        }
    }
    let tables = BenchmarkTables::new(rows);
    let results = serde_json::json!({
        "planner": shaper.planner_name(),
        "observe": args.settings.observe.name(),
        "budget": shaper.planner.budget,
        "seconds": total.elapsed().as_secs_f64(),
        "all": tables.all,
        "paper_five": tables.paper_five,
        "targets": tables.targets,
    });
    write_json(&args.out.join("results.json"), &results)?;
    let md = tables.markdown(
        &format!(
            "Shaping benchmark: planner {}, observe {}, budget {} rollouts",
            shaper.planner_name(),
            args.settings.observe.name(),
            shaper.planner.budget
        ),
        shaper.spacing,
    );
    write_atomic(&args.out.join("results.md"), md.as_bytes())
        .with_context(|| format!("writing {}", args.out.join("results.md").display()))?;
    results_sheet(&args.out, &tables.targets)?;
    if args.json {
        println!("{results}");
    } else {
        eprintln!(
            "wrote {} and results.md",
            args.out.join("results.json").display()
        );
    }
    Ok(())
}

/// `contact_sheet.png`: every shaped target's final particles over its target, from the top,
/// at one scale, with the share of the CD gap closed beside its name.
fn results_sheet(out: &Path, rows: &[TargetRow]) -> Result<()> {
    let mut clouds = Vec::new();
    for row in rows {
        let dir = out.join(&row.target);
        let read = |file: &str| -> Result<Vec<[f32; 3]>> {
            let path = dir.join(file);
            Ok(Points::read(&path)
                .with_context(|| format!("reading {}", path.display()))?
                .into_inner())
        };
        let last = if row.grips == 0 {
            "initial.npy".to_string()
        } else {
            format!("grip_{}.npy", row.grips)
        };
        let score = row.closed_cd.map(|c| format!("{c:+.2}"));
        clouds.push((row.target.clone(), score, read(&last)?, read("target.npy")?));
    }
    if clouds.is_empty() {
        return Ok(());
    }
    let items: Vec<SheetItem> = clouds
        .iter()
        .map(|(name, score, end, target)| SheetItem {
            name: name.clone(),
            points: end,
            outline: None,
            under: Some(target),
            score: score.clone(),
        })
        .collect();
    contact_sheet(&items)?.write_png(&out.join("contact_sheet.png"))
}

/// The optimiser comparison: every planner plans from the initial object toward each target
/// with the same budget; the model's cost of the best plan, and what executing it gives.
fn compare_planners(args: &BenchmarkArgs, shaper: &Shaper, names: &[String]) -> Result<()> {
    let kinds: Vec<PlannerKind> = args
        .planners
        .iter()
        .map(|p| match p.kind() {
            (_, true) => bail!("--planners compares planners through the learned model, not sim"),
            (k, false) => Ok(k),
        })
        .collect::<Result<_>>()?;
    let model = match shaper.models.as_slice() {
        [] => {
            bail!("the optimiser comparison plans through the learned model; give a model planner")
        }
        [m] => m,
        _ => bail!("the optimiser comparison plans through one model; give one --model"),
    };
    let world = World::new(&shaper.scene, Observe::Gt, PARTICLES, 0)?;
    let start = world.true_particles()?;
    let bounds = shaper.mpc.action_space.bounds(&start)?;
    let mut rows: Vec<ComparisonRun> = Vec::new();
    for name in names {
        let target = shaper.target(name)?;
        for &kind in &kinds {
            for &seed in &COMPARISON_SEEDS {
                let config = PlannerConfig {
                    kind,
                    seed,
                    ..shaper.planner.clone()
                };
                let mut objective = ModelObjective::new(
                    model,
                    &start,
                    target.points(),
                    shaper.mpc.horizon,
                    CostWeights::default(),
                )?;
                let outcome = config.plan(&mut objective, &bounds)?;
                let cost = if outcome.cost.is_finite() {
                    outcome.cost
                } else {
                    objective.costs(std::slice::from_ref(&outcome.plan))?[0]
                };
                eprintln!(
                    "{name} {} seed {seed}: model cost {:.3} spacings, {:.0} rollouts, {:.1} s",
                    kind.name(),
                    cost / shaper.spacing,
                    outcome.spent,
                    outcome.seconds
                );
                rows.push(ComparisonRun {
                    target: name.clone(),
                    planner: kind.name().to_string(),
                    seed,
                    cost,
                    cost_s: cost / shaper.spacing,
                    rollouts: outcome.spent,
                    seconds: outcome.seconds,
                    trace: outcome.trace,
                });
            }
        }
    }
    let names: Vec<&str> = kinds.iter().map(|k| k.name()).collect();
    let summary = compare(&rows, &names);
    let md = comparison_markdown(&summary, shaper.mpc.horizon, shaper.planner.budget);
    let results = serde_json::json!({"budget": shaper.planner.budget, "horizon": shaper.mpc.horizon, "summary": summary, "runs": rows});
    write_json(&args.out.join("comparison.json"), &results)?;
    write_atomic(&args.out.join("comparison.md"), md.as_bytes())
        .with_context(|| format!("writing {}", args.out.join("comparison.md").display()))?;
    if args.json {
        println!("{results}");
    } else {
        eprint!("{md}");
    }
    Ok(())
}

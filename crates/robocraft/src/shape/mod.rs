//! `robocraft shape`: closed-loop shaping toward a target, and the settings `benchmark` shares.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use robocraft_dynamics::burn::prelude::Device;
use robocraft_dynamics::{load_model, GripField};
use robocraft_geom::io::write_atomic;
use robocraft_geom::Points;
use robocraft_geom::PARTICLES;
use robocraft_planner::{
    grip_of, ActionSpace, Combine, CostWeights, Environment, Mpc, MpcConfig, PlanWith,
    PlannerConfig, PlannerError, PlannerKind, PlanningModel,
};
use robocraft_shapes::{resolve_target, sampling_floor, TargetParams, TargetSpec};
use robocraft_sim::objects::particle_spacing;
use robocraft_sim::{GripList, Scene};
use robocraft_world::{reachable, Observe, World};
use serde::Serialize;

mod report;

use report::{write_step, Picture};
pub(crate) use report::{ShapeReport, IOU_CELL};

use crate::targets::params_for_scene;

/// The committed grip sequence `spec` names, unless it names a built-in letter or shape first:
/// `cross` and `diamond` are both, and mean the letters' set's shapes; `reach-cross` the
/// reachable one.
fn reachable_sequence(spec: &str) -> Option<robocraft_world::Result<reachable::GripSequence>> {
    if robocraft_shapes::canonical_name(spec).is_some() {
        return None;
    }
    reachable::sequence(spec)
}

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
    #[command(flatten)]
    pub views: crate::dynamics::ViewArgs,
    /// Planner: cem (the cross-entropy method, its first round screened), rs-lbfgs (the
    /// paper's), rs, gd, lbfgs, random (no model), or sim (random shooting through the MPM
    /// simulator itself).
    #[arg(long, value_enum, default_value_t = PlannerArg::Cem)]
    pub planner: PlannerArg,
    /// How the object is observed between grips: perception (cameras and the perception
    /// pipeline) or gt (the simulator's particles).
    #[arg(long, value_enum, default_value_t = ObserveArg::Perception)]
    pub observe: ObserveArg,
    /// Grips executed at most (the paper's is 5).
    #[arg(long, default_value_t = MpcConfig::default().max_grips)]
    pub max_grips: usize,
    /// Grips planned ahead [default: 1; the paper's is 2].
    #[arg(long)]
    pub horizon: Option<usize>,
    /// Rollouts each plan may spend (default 256, a gradient counting 2.5 by the host path and 4
    /// through burn; 8 simulations for the sim planner).
    #[arg(long)]
    pub budget: Option<f64>,
    /// Candidate plans the model folder's grip field ranks before the random shooting (or
    /// CEM's first round, or the simulator planner) rolls the best of them out (`robocraft
    /// field`); 0, or a model folder without a field, samples them uniformly.
    #[arg(long, default_value_t = PlannerConfig::default().screen)]
    pub screen: usize,
    /// Stop once the observed cost is under this many particle spacings (two samplings of one
    /// target score 0.63: 0.9·EMD 0.59 + 0.1·CD 1.02).
    #[arg(long, default_value_t = MpcConfig::default().stop_cost_spacings)]
    pub stop: f64,
    /// Grip only when the best plan is predicted to lower the observed cost by this fraction
    /// (0: always grip, as the paper does).
    #[arg(long, default_value_t = MpcConfig::default().min_gain)]
    pub min_gain: f64,
    /// Stop once a grip raised the observed cost by more than this fraction of the cost before
    /// it, e.g. 0.02 (off: grip on regardless).
    #[arg(long, default_value = "off", value_parser = parse_stop_rise)]
    pub stop_rise: StopRise,
    /// Before `--min-gain` stops the loop, plan once more with this many times the budget, and
    /// stop only if that finds no gain either (1: stop at once).
    #[arg(long, default_value_t = MpcConfig::default().wider_budget)]
    pub wider_budget: f64,
    /// Let physics choose the grip among this many of the planner's best plans, each unlike
    /// the others: the simulator, rebuilt around the observed particles, runs each one's first
    /// grip, and the one it leaves nearest the target is executed (about 9 s a finalist on 2
    /// cores, its withdrawal and settling included). 0 or 1: the model's best.
    #[arg(long, default_value_t = MpcConfig::default().verify)]
    pub verify: usize,
    /// How far apart `--verify`'s finalists lie at least, as a fraction of one grip
    /// parameter's range (0.05: 4 mm of a grip centre's range, 9° of `rz`); larger values hand
    /// physics grips from other parts of the search.
    #[arg(long, default_value_t = PlannerConfig::default().finalist_separation)]
    pub verify_apart: f32,
    /// Weight of the Earth Mover's distance in the shape cost the planner lowers (the paper's
    /// 0.9). `--stop` is in the same weighted spacings.
    #[arg(long, default_value_t = CostWeights::default().emd)]
    pub emd_weight: f64,
    /// Weight of the Chamfer distance in the shape cost (the paper's 0.1).
    #[arg(long, default_value_t = CostWeights::default().cd)]
    pub cd_weight: f64,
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
    /// A real rig (`RIG.json`, as `import` takes): also write the executed grips as the robot's
    /// end-effector waypoints in its base frame, `robot_plan.json` and `robot_plan.mcap`
    /// (refused, naming the waypoint, when one leaves the rig's workspace).
    #[arg(long)]
    pub rig: Option<PathBuf>,
    /// With `--rig`, shape a real object instead of simulating: before each grip write
    /// `DIR/grip_<k>/robot_plan.json`, then wait for the rig's frame set after it in
    /// `DIR/grip_<k>/frames/` (the object before the first grip: `DIR/initial/frames/`) and
    /// perceive it.
    #[arg(long, requires = "rig")]
    pub frames: Option<PathBuf>,
    /// How long to wait for each of the rig's frame sets, s.
    #[arg(long, default_value_t = 600.0)]
    pub frame_timeout: f64,
    /// Print the final metrics as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// One shaping run, everything it needs.
pub(crate) struct Shaper {
    pub(crate) scene: Scene,
    /// The learned models to plan with: one, several (an ensemble), or none.
    pub(crate) models: Vec<PlanningModel>,
    /// How several models' costs combine.
    pub(crate) combine: Combine,
    pub(crate) planner: PlannerConfig,
    pub(crate) use_sim: bool,
    /// The grip field that screens the simulator planner's candidates (`--planner sim`): the
    /// first `--model` folder's, or the shipped model's.
    pub(crate) sim_field: Option<GripField>,
    pub(crate) mpc: MpcConfig,
    pub(crate) observe: Observe,
    pub(crate) spacing: f64,
    pub(crate) model_dirs: Vec<PathBuf>,
    /// How built-in targets are sized and sampled for the scene's object.
    pub(crate) target_params: TargetParams,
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
    pub(crate) fn kind(self) -> (PlannerKind, bool) {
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
    pub(crate) fn name(self) -> &'static str {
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

/// The flag of `shape` and `benchmark` that sets a [`PlannerConfig`] field, for errors to name;
/// `None` for a field no flag sets.
fn planner_flag(field: &str) -> Option<&'static str> {
    match field {
        "budget" => Some("--budget"),
        "finalist_separation" => Some("--verify-apart"),
        _ => None,
    }
}

/// The action space of the data a model was trained on: the shaping space where every
/// collection it and the models it was fine-tuned from name used the shaping policy, the centred
/// one otherwise (also for a model that records no collection: the paper's policy was the only
/// one then). A data root without `collect.json` names no collection, which is logged, since it
/// decides where `--action-space auto` lets the planner grip.
fn space_of_model(dir: &Path, config: &robocraft_dynamics::ModelConfig) -> ActionSpace {
    let mut collections = Vec::new();
    let mut unnamed = 0;
    let mut stage = Some(&config.provenance);
    while let Some(p) = stage {
        collections.extend(&p.collections);
        unnamed += p.data.len().saturating_sub(p.collections.len());
        stage = p.init_provenance.as_deref();
    }
    let shaping = !collections.is_empty()
        && collections
            .iter()
            .all(|c| matches!(c.policy, robocraft_data::GripPolicy::Shaping(_)));
    if unnamed > 0 {
        tracing::warn!(
            "{}: {unnamed} of its training runs' data roots had no collect.json, so no behaviour \
             policy is known for them; --action-space auto plans in the {} space by the \
             collections it does name ({}), and --action-space shaping or centred sets it",
            dir.display(),
            if shaping {
                "shaping"
            } else {
                "paper's centred"
            },
            collections.len()
        );
    }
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

/// `--stop-rise`: a fraction of the cost, or off.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StopRise(pub Option<f64>);

fn parse_stop_rise(text: &str) -> std::result::Result<StopRise, String> {
    if text == "off" {
        return Ok(StopRise(None));
    }
    match text.parse::<f64>() {
        Ok(rise) if rise >= 0.0 && rise.is_finite() => Ok(StopRise(Some(rise))),
        _ => Err(format!(
            "`{text}` is neither `off` nor a fraction of the cost of at least 0"
        )),
    }
}

impl Shaper {
    pub(crate) fn new(settings: &ShapeSettings) -> Result<Shaper> {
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
                let (mut model, mut config) = load_model(dir, &device)
                    .with_context(|| format!("loading the model {}", dir.display()))?;
                settings.views.apply(&mut model, &mut config, dir)?;
                spaces.push(space_of_model(dir, &config));
                let field = GripField::load(dir)
                    .with_context(|| format!("loading the grip field of {}", dir.display()))?;
                let planning = PlanningModel::new(model, &config, scene.gripper.clone())
                    .with_context(|| format!("planning with the model {}", dir.display()))?;
                Ok(planning.with_field(field))
            })
            .collect::<Result<Vec<_>>>()?;
        // The simulator plans without a model; without one to take a field from, it screens
        // nothing. Other planners never look for the shipped model here.
        let field_dir = if use_sim {
            settings
                .model
                .first()
                .cloned()
                .or_else(|| default_model().ok())
        } else {
            None
        };
        let sim_field = match field_dir {
            Some(dir) => GripField::load(&dir)
                .with_context(|| format!("loading the grip field of {}", dir.display()))?,
            None => None,
        };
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
            screen: settings.screen,
            finalist_separation: settings.verify_apart,
            ..PlannerConfig::default()
        };
        planner.validate().map_err(|e| {
            let what = match &e {
                PlannerError::Setting { field, .. } => planner_flag(field),
                _ => None,
            };
            let what = what.unwrap_or("the planner settings");
            anyhow::Error::new(e).context(format!("checking {what}"))
        })?;
        let mpc = MpcConfig {
            horizon: settings.horizon.unwrap_or(MpcConfig::default().horizon),
            max_grips: settings.max_grips,
            stop_cost_spacings: settings.stop,
            min_gain: settings.min_gain,
            stop_rise: settings.stop_rise.0,
            wider_budget: settings.wider_budget,
            verify: settings.verify,
            weights: CostWeights {
                emd: settings.emd_weight,
                cd: settings.cd_weight,
            },
            action_space,
        };
        mpc.weights
            .validate()
            .context("checking --emd-weight and --cd-weight")?;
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
            sim_field,
            mpc,
            observe,
            spacing,
            model_dirs,
        })
    }

    pub(crate) fn planner_name(&self) -> &'static str {
        if self.use_sim {
            "sim"
        } else {
            self.planner.kind.name()
        }
    }

    pub(crate) fn target(&self, spec: &str) -> Result<TargetSpec> {
        let target = match reachable_sequence(spec) {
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
    pub(crate) fn run(&self, target: &TargetSpec, out: &Path, quiet: bool) -> Result<ShapeReport> {
        let mut world = World::new(&self.scene, self.observe, PARTICLES, self.planner.seed)
            .context("starting the simulated world")?;
        self.run_in(&mut world, target, out, quiet)
    }

    /// Shapes toward `target` in `world` (the simulation, or a live rig).
    pub(crate) fn run_in(
        &self,
        world: &mut dyn Environment,
        target: &TargetSpec,
        out: &Path,
        quiet: bool,
    ) -> Result<ShapeReport> {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let mpc = Mpc {
            config: self.mpc.clone(),
            planner: self.planner.clone(),
            plan_with: match (self.models.as_slice(), self.use_sim) {
                (_, true) => PlanWith::Simulator(self.sim_field.as_ref()),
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
            .run(world, points, &mut |s| {
                index += 1;
                if let Err(e) = write_step(out, index, s, &picture, &self.scene) {
                    failure.get_or_insert(e);
                }
                if !quiet {
                    let sc = s.scores.in_spacings(self.spacing);
                    let line = format!(
                        "{} grip {index}: planned in {:.1} s ({} screened, {:.0} rollouts), \
                         executed in {:.1} s; now CD {:.2}, EMD {:.2} spacings",
                        target.name(),
                        s.plan_seconds,
                        s.screened,
                        s.spent,
                        s.execute_seconds,
                        sc.cd,
                        sc.emd
                    );
                    crate::print_above(&bar, line);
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

pub(crate) fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    write_atomic(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

/// Runs `robocraft shape`.
pub fn run_shape(args: &ShapeArgs) -> Result<()> {
    let rig = args
        .rig
        .as_deref()
        .map(robocraft_rig::Rig::read)
        .transpose()?;
    let shaper = Shaper::new(&args.settings)?;
    let target = shaper.target(&args.target)?;
    let report = match (&args.frames, &rig) {
        (Some(frames), Some(rig)) => {
            if !(args.frame_timeout.is_finite() && args.frame_timeout > 0.0) {
                bail!(
                    "--frame-timeout {} must be a positive number of seconds",
                    args.frame_timeout
                );
            }
            let mut live = robocraft_rig::LiveRig::new(
                rig.clone(),
                frames,
                shaper.scene.clone(),
                robocraft_perception::Perceiver::default(),
                std::time::Duration::from_secs_f64(args.frame_timeout),
            );
            shaper.run_in(&mut live, &target, &args.out, false)?
        }
        _ => shaper.run(&target, &args.out, false)?,
    };
    if let Some(rig) = &rig {
        let actions = args.out.join("actions.json");
        let grips = GripList::load(&actions)?.grips;
        let plan = robocraft_rig::RobotPlan::new(&grips, rig)
            .context("the executed grips as the robot's waypoints")?;
        plan.write_json(&args.out.join("robot_plan.json"))?;
        plan.write_mcap(&args.out.join("robot_plan.mcap"), rig)?;
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A fine-tune on data without `collect.json` plans where the data of the models it started
    /// from was collected; a model that names no collection at all, in the centred space.
    #[test]
    fn the_action_space_follows_the_collections_of_every_training_stage() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default");
        let shipped = robocraft_dynamics::ModelConfig::read(&dir.join("config.json")).unwrap();
        assert_eq!(space_of_model(&dir, &shipped), ActionSpace::shaping());
        let mut tuned = shipped.clone();
        tuned.provenance.init_provenance = Some(Box::new(shipped.provenance.clone()));
        tuned.provenance.collections.clear();
        assert_eq!(space_of_model(&dir, &tuned), ActionSpace::shaping());
        let mut none = tuned.clone();
        none.provenance.init_provenance = None;
        assert_eq!(space_of_model(&dir, &none), ActionSpace::default());
        let mut centred = shipped.clone();
        let mut first = shipped.provenance.clone();
        first.collections[0].policy = robocraft_data::GripPolicy::Centred(Default::default());
        first.init_provenance = None;
        centred.provenance.init_provenance = Some(Box::new(first));
        assert_eq!(space_of_model(&dir, &centred), ActionSpace::default());
    }

    #[test]
    fn a_name_of_both_sets_is_the_built_in_shape_and_the_prefix_picks_the_reachable_one() {
        for name in ["cross", "diamond", "C", "heart"] {
            assert!(reachable_sequence(name).is_none(), "{name}");
        }
        for name in ["reach-cross", "reach-diamond", "pinch", "reach-bar"] {
            assert!(reachable_sequence(name).is_some(), "{name}");
        }
    }
}

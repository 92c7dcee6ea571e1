//! `robocraft train`, `robocraft eval` and `robocraft field`: the learned dynamics.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use robocraft_dynamics::burn::prelude::Device;
use robocraft_dynamics::config::Source;
use robocraft_dynamics::train::{read_state, EpochRecord};
use robocraft_dynamics::{
    evaluate_ensemble, load_model, train, DynamicsData, FieldGrid, GnnConfig, GripField, LossKind,
    Reseed, TrainConfig, TrainEvent, TrainRun,
};

use crate::chart::{line_chart, Series};
use crate::plot::TopSide;

fn parse_loss(s: &str) -> Result<LossKind, String> {
    LossKind::parse(s).ok_or_else(|| format!("`{s}` is not a loss (cd, emd, mixed, hd, tracked)"))
}

fn parse_reseed(s: &str) -> Result<Reseed, String> {
    s.parse()
}

fn parse_source(s: &str) -> Result<Source, String> {
    match s {
        "gt" => Ok(Source::Gt),
        "perceived" => Ok(Source::Perceived),
        _ => Err(format!("`{s}` is neither gt nor perceived")),
    }
}

/// Arguments of `robocraft train`.
#[derive(Args)]
pub struct TrainArgs {
    /// Data roots (episode folders below them, at any depth); repeat for several.
    #[arg(long, required = true, num_args = 1..)]
    data: Vec<PathBuf>,
    /// Model folder to write (config.json, model.safetensors, checkpoint/, train_log.csv).
    #[arg(long)]
    out: PathBuf,
    /// Loss: cd, emd, mixed (0.9·EMD + 0.1·CD, the paper's), hd, or tracked (each particle
    /// against itself observed; --on gt only).
    #[arg(long, default_value = "mixed", value_parser = parse_loss)]
    loss: LossKind,
    /// Epochs.
    #[arg(long, default_value_t = TrainConfig::default().epochs)]
    epochs: usize,
    /// Particles to learn from: perceived (the paper's setting) or gt.
    #[arg(long = "on", default_value = "perceived", value_parser = parse_source)]
    source: Source,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    resume: bool,
    /// Seed of the weights, the split, the sample order and the noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Samples per step.
    #[arg(long, default_value_t = TrainConfig::default().batch)]
    batch: usize,
    /// Initial learning rate.
    #[arg(long, default_value_t = TrainConfig::default().lr)]
    lr: f64,
    /// Steps predicted per sample.
    #[arg(long, default_value_t = TrainConfig::default().seq_len)]
    seq_len: usize,
    /// At most this many training samples an epoch (0: all), for quick runs.
    #[arg(long, default_value_t = 0)]
    max_samples: usize,
    /// Gaussian noise on the input positions, as a fraction of a step's displacement standard
    /// deviation (the paper's 0.05).
    #[arg(long, default_value_t = TrainConfig::default().noise)]
    noise: f64,
    /// Message-passing steps [default: 2, or the --init model's or resumed run's].
    #[arg(long)]
    pstep: Option<usize>,
    /// Layers of the relation encoder [default: 3, the paper's, or the --init model's or
    /// resumed run's].
    #[arg(long, value_name = "LAYERS")]
    relation_layers: Option<usize>,
    /// Width of the relation encoder's layers, narrower than --hidden for cheaper steps
    /// [default: --hidden, or the --init model's or resumed run's].
    #[arg(long, value_name = "WIDTH")]
    relation_width: Option<usize>,
    /// Width of the network's hidden layers [default: 150, or the --init model's or resumed
    /// run's].
    #[arg(long)]
    hidden: Option<usize>,
    /// Recorded frames per model step (must divide a grip's 40 frames to plan with) [default: 1,
    /// or the --init model's or resumed run's].
    #[arg(long)]
    time_step: Option<usize>,
    /// Largest displacement of a particle in one model step, m, per axis [default: 5 mm times
    /// --time-step, or the --init model's or resumed run's].
    #[arg(long)]
    motion_bound: Option<f32>,
    /// Predict in each grip's own frame, the fingers closing along x, so that one network serves
    /// every orientation of a grip [default: off, or the --init model's or resumed run's]. A
    /// model trained without it may be fine-tuned into it (--init): the weights are the same,
    /// the inputs turn.
    #[arg(long)]
    grip_frame: bool,
    /// Fine-tune: start from this model folder's weights and normalisation statistics instead of
    /// fresh weights (its network is the one trained). The best model in --out is the initial
    /// one until an epoch beats its validation loss.
    #[arg(long, value_name = "MODEL_DIR")]
    init: Option<PathBuf>,
    /// Print the final state as JSON instead of a progress bar.
    #[arg(long)]
    json: bool,
}

/// Runs `robocraft train`.
pub fn run_train(args: &TrainArgs) -> Result<()> {
    // Unset network flags take the initial model's values, or a resumed run's own.
    let config_of = |dir: &Path| -> Result<GnnConfig> {
        Ok(
            robocraft_dynamics::ModelConfig::read(&dir.join(robocraft_dynamics::store::CONFIG))
                .with_context(|| format!("reading the model {}", dir.display()))?
                .gnn,
        )
    };
    let resumed = args.resume && args.out.join(robocraft_dynamics::store::CONFIG).is_file();
    let base = match &args.init {
        Some(dir) if !resumed => Some(config_of(dir)?),
        _ if resumed => Some(config_of(&args.out)?),
        _ => None,
    };
    let time_step = args
        .time_step
        .or(base.as_ref().map(|b| b.time_step))
        .unwrap_or(GnnConfig::default().time_step);
    let motion_bound = match (args.motion_bound, args.time_step, &base) {
        (Some(m), _, _) => m,
        (None, None, Some(b)) => b.motion_bound,
        (None, _, _) => GnnConfig::default().motion_bound * time_step.max(1) as f32,
    };
    let base = base.unwrap_or_default();
    let hidden = args.hidden.unwrap_or(base.hidden);
    // A width equal to --hidden is the default network, recorded as such.
    let relation_width = args
        .relation_width
        .or(base.relation_width)
        .filter(|&w| w != hidden);
    let run = TrainRun {
        data: args.data.clone(),
        out: args.out.clone(),
        gnn: GnnConfig {
            pstep: args.pstep.unwrap_or(base.pstep),
            hidden,
            relation_layers: args.relation_layers.unwrap_or(base.relation_layers),
            relation_width,
            time_step,
            motion_bound,
            grip_frame: args.grip_frame || base.grip_frame,
            ..base
        },
        train: TrainConfig {
            loss: args.loss,
            source: args.source,
            epochs: args.epochs,
            batch: args.batch,
            lr: args.lr,
            seq_len: args.seq_len,
            max_samples_per_epoch: args.max_samples,
            noise: args.noise,
            seed: args.seed,
            ..TrainConfig::default()
        },
        resume: args.resume,
        init: args.init.clone(),
        // The command as typed, without the binary's own path.
        command: Some(
            std::iter::once("robocraft".to_string())
                .chain(std::env::args().skip(1))
                .collect::<Vec<_>>()
                .join(" "),
        ),
    };
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} train [{bar:30}] {msg} · {pos}/{len} steps · {per_sec} · eta {eta}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    if args.json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let mut epochs = 0;
    let mut failure: Option<anyhow::Error> = None;
    let out = args.out.clone();
    let state = train(&run, &mut |event| match event {
        TrainEvent::Start {
            start_epoch,
            epochs: total,
            batches,
            episodes,
            degree,
            init_valid,
        } => {
            epochs = total;
            let mut line = format!(
                "train {} / valid {} / test {} episodes; {:.1} object and {:.2} tool relations a particle; from epoch {}",
                episodes.0, episodes.1, episodes.2, degree.0, degree.1, start_epoch + 1
            );
            if let (Some(v), Some(dir)) = (init_valid, &args.init) {
                line.push_str(&format!("; {} before training: valid {v:.3e}", dir.display()));
            }
            if args.json {
                tracing::info!("{line}");
            } else {
                eprintln!("{line}");
            }
            bar.set_length(batches as u64);
            bar.set_message(format!("epoch {}/{total}", start_epoch + 1));
        }
        TrainEvent::Batch { epoch, done, loss } => {
            bar.set_position(done as u64);
            if done % 10 == 0 {
                bar.set_message(format!("epoch {}/{epochs} loss {loss:.3e}", epoch + 1));
            }
        }
        TrainEvent::Epoch(record) => {
            let line = format!(
                "epoch {:>3}: train {:.3e}  valid {:.3e} (cd {:.3e}, emd {:.3e}, hd {:.3e})  lr {:.2e}  {:.0} s{}",
                record.epoch,
                record.train_loss,
                record.valid_loss,
                record.valid_cd,
                record.valid_emd,
                record.valid_hd,
                record.lr,
                record.seconds,
                if record.best { "  best" } else { "" }
            );
            crate::print_above(&bar, line);
            bar.reset();
            if let Err(e) = loss_picture(&out, &read_log(&out)) {
                failure.get_or_insert(e);
            }
        }
    })
    .with_context(|| format!("training into {}", args.out.display()))?;
    bar.finish_and_clear();
    if let Some(e) = failure {
        return Err(e);
    }
    loss_picture(&args.out, &state.log)?;
    if args.json {
        println!("{}", serde_json::to_string(&state)?);
    } else {
        let best = state
            .log
            .iter()
            .rev()
            .find(|r| r.best)
            .context("no epoch in the log")?;
        eprintln!(
            "{}: best epoch {} of {} (valid loss {:.3e}); log {}, curves {}",
            args.out.display(),
            best.epoch,
            state.epochs_done,
            best.valid_loss,
            args.out.join("train_log.csv").display(),
            args.out.join("loss.png").display()
        );
    }
    Ok(())
}

fn read_log(out: &Path) -> Vec<EpochRecord> {
    read_state(out)
        .ok()
        .flatten()
        .map(|s| s.log)
        .unwrap_or_default()
}

fn loss_picture(out: &Path, log: &[EpochRecord]) -> Result<()> {
    if log.is_empty() {
        return Ok(());
    }
    let mm = |f: &dyn Fn(&EpochRecord) -> f64| -> Vec<(f64, f64)> {
        log.iter().map(|r| (r.epoch as f64, 1e3 * f(r))).collect()
    };
    let train = mm(&|r| r.train_loss);
    let valid = mm(&|r| r.valid_loss);
    line_chart(
        &out.join("loss.png"),
        "Training",
        "Epoch",
        "Loss MM",
        &[
            Series {
                name: "Train",
                points: &train,
                color: [40, 90, 200],
            },
            Series {
                name: "Valid",
                points: &valid,
                color: [220, 90, 30],
            },
        ],
    )
}

/// The views a model's predictions average, over what its folder says (`eval`, `shape`,
/// `benchmark`).
#[derive(Args, Clone, Debug, Default)]
pub struct ViewArgs {
    /// Average each prediction over this many turns of the scene about the vertical (a full
    /// turn over N apart), each prediction turned back: the physics is the same under a turn
    /// and the network is not quite, so the turns err differently and their mean errs less, at
    /// N times the rollouts [default: the model folder's view_turns, 1 for the shipped model]
    #[arg(long)]
    pub view_turns: Option<usize>,
    /// With each turn its mirror image too (x → −x), twice the rollouts [default: the model
    /// folder's view_mirror, off]
    #[arg(long)]
    pub view_mirror: bool,
}

impl ViewArgs {
    /// Sets the views of a model just opened from `dir`: its network's settings and the
    /// folder's record of them, which stay one.
    pub fn apply(
        &self,
        model: &mut robocraft_dynamics::DynamicsModel,
        config: &mut robocraft_dynamics::ModelConfig,
        dir: &Path,
    ) -> Result<()> {
        let gnn = &mut model.config;
        if let Some(turns) = self.view_turns {
            gnn.view_turns = turns;
        }
        gnn.view_mirror |= self.view_mirror;
        gnn.validate()
            .with_context(|| format!("the views asked of the model {}", dir.display()))?;
        config.gnn = gnn.clone();
        Ok(())
    }
}

/// Arguments of `robocraft eval`.
#[derive(Args)]
pub struct EvalArgs {
    /// Model folder (with --resimulate, optional: it gives the split and the time step). Repeat
    /// it to score an ensemble: each predicted frame is the models' mean, as `shape --ensemble
    /// mean` predicts a plan; the split, the particles and the pictures' folder are the first
    /// model's.
    #[arg(long, required_unless_present = "resimulate")]
    model: Vec<PathBuf>,
    /// Score the simulator itself instead of a model, rebuilt before each grip: full (every
    /// simulated particle where the recording left it, at rest) or observed (a solid of the
    /// object's volume around the tracked particles a model sees). What physics explains from
    /// that state; --on gt only.
    #[arg(long, value_parser = parse_reseed)]
    resimulate: Option<Reseed>,
    /// Data root or episode folder.
    #[arg(long)]
    data: PathBuf,
    /// Which episodes: all, or the model's train, valid or test split (by episode name).
    #[arg(long, default_value = "all")]
    split: String,
    /// Particles to compare with: gt or perceived (default: what the model trained on).
    #[arg(long = "on", value_parser = parse_source)]
    source: Option<Source>,
    /// Folder for the pictures (default: MODEL/eval_<split>, with --resimulate
    /// MODEL/resimulate_<full|observed>_<split>; required without --model).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the metrics as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    views: ViewArgs,
}

/// Runs `robocraft eval`.
pub fn run_eval(args: &EvalArgs) -> Result<()> {
    let device = Device::flex();
    if args.resimulate.is_some() && args.model.len() > 1 {
        bail!("--resimulate scores the simulator: give at most one --model, for the split and time step");
    }
    let loaded = args
        .model
        .iter()
        .map(|dir| {
            let (mut model, mut config) = load_model(dir, &device)
                .with_context(|| format!("opening the model {}", dir.display()))?;
            args.views.apply(&mut model, &mut config, dir)?;
            Ok((model, config))
        })
        .collect::<Result<Vec<_>>>()?;
    let config = loaded.first().map(|(_, c)| c);
    let source = match (args.source, config) {
        (Some(s), _) => s,
        (None, Some(c)) if args.resimulate.is_none() => c.train.source,
        (None, _) => Source::Gt,
    };
    if args.resimulate.is_some() && source != Source::Gt {
        bail!("--resimulate scores against the simulator's particles: use --on gt");
    }
    let gnn = config.map_or_else(GnnConfig::default, |c| c.gnn.clone());
    let data = DynamicsData::open(std::slice::from_ref(&args.data), source, &gnn)
        .with_context(|| format!("reading {}", args.data.display()))?;
    for ((_, c), dir) in loaded.iter().zip(&args.model) {
        if args.resimulate.is_none() && data.fingers != c.fingers {
            bail!(
                "{}: the episodes' fingers differ from those the model {} was trained with",
                args.data.display(),
                dir.display()
            );
        }
    }
    let names = data.names();
    let provenance = |pick: fn(&robocraft_dynamics::ModelConfig) -> &Vec<String>| match config {
        Some(c) => Ok(Some(pick(c))),
        None => Err(anyhow::anyhow!(
            "--split {}: a split is the model's; give --model or use --split all",
            args.split
        )),
    };
    let wanted: Option<&Vec<String>> = match args.split.as_str() {
        "all" => None,
        "train" => provenance(|c| &c.provenance.train)?,
        "valid" => provenance(|c| &c.provenance.valid)?,
        "test" => provenance(|c| &c.provenance.test)?,
        other => bail!("--split {other}: expected all, train, valid or test"),
    };
    let episodes: Vec<usize> = (0..names.len())
        .filter(|&i| wanted.is_none_or(|w| w.contains(&names[i])))
        .collect();
    if episodes.is_empty() {
        bail!(
            "{}: none of its episodes is in the model's {} split",
            args.data.display(),
            args.split
        );
    }
    let bar = ProgressBar::new(episodes.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{spinner} eval [{bar:30}] {pos}/{len} episodes · eta {eta}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    if args.json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let report = match (args.resimulate, loaded.is_empty()) {
        (Some(reseed), _) => {
            // The time step of the model beside it, else the shipped model's keyframe of 4.
            let stride = config.map_or(4, |c| c.gnn.time_step.max(1));
            robocraft_dynamics::resim::evaluate(&data, &episodes, reseed, stride, &mut |done| {
                bar.set_position(done as u64)
            })?
        }
        (None, false) => {
            let models: Vec<_> = loaded.iter().map(|(m, _)| m).collect();
            evaluate_ensemble(&models, &data, &episodes, &mut |done| {
                bar.set_position(done as u64)
            })
            .context("scoring the models")?
        }
        (None, true) => unreachable!("clap requires --model without --resimulate"),
    };
    bar.finish_and_clear();
    let out = match (&args.out, args.model.first()) {
        (Some(out), _) => out.clone(),
        (None, Some(model)) => model.join(match args.resimulate {
            Some(Reseed::Full) => format!("resimulate_full_{}", args.split),
            Some(Reseed::Observed) => format!("resimulate_observed_{}", args.split),
            None => format!("eval_{}", args.split),
        }),
        (None, None) => bail!("--resimulate without --model needs --out for its pictures"),
    };
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let s = report.spacing;
    // Against perceived frames, part of any model's error belongs to the frames: what the
    // grip's first frame carried along the true motion scores (`eval-perception`).
    let floor = if source == Source::Perceived {
        let dirs: Vec<&Path> = episodes.iter().map(|&e| data.dirs[e].as_path()).collect();
        match crate::episodes::motion_floor(&dirs, gnn.time_step.max(1)) {
            Ok(f) => Some(f),
            Err(e) => {
                tracing::warn!("no motion floor beside the model's scores: {e:#}");
                None
            }
        }
    } else {
        None
    };
    let floor_hd: Vec<(f64, f64)> = floor.iter().flat_map(|f| f.hd_by_step()).collect();
    let curve = |f: &dyn Fn(&robocraft_dynamics::eval::HorizonRow) -> f64| -> Vec<(f64, f64)> {
        report
            .horizon
            .iter()
            .map(|r| (r.step as f64, f(r) / s))
            .collect()
    };
    let (cd, emd, hd) = (curve(&|r| r.cd), curve(&|r| r.emd), curve(&|r| r.hd));
    let mut series = vec![
        Series {
            name: "CD",
            points: &cd,
            color: [40, 90, 200],
        },
        Series {
            name: "EMD",
            points: &emd,
            color: [30, 160, 80],
        },
        Series {
            name: "HD",
            points: &hd,
            color: [220, 90, 30],
        },
    ];
    if !floor_hd.is_empty() {
        series.push(Series {
            name: "HD floor",
            points: &floor_hd,
            color: [240, 180, 130],
        });
    }
    line_chart(
        &out.join("error_horizon.png"),
        "Rollout error",
        "Frames predicted",
        "Spacings",
        &series,
    )?;
    for ex in &report.examples {
        let centre = centroid(&ex.observed);
        let mut pic = TopSide::new(centre, 0.09);
        pic.dots(&ex.observed, [40, 90, 220], 3.0, 0.8);
        pic.dots(&ex.predicted, [235, 120, 20], 2.0, 0.9);
        let mut canvas = pic.finish(0.01);
        canvas.text(12.0, 28.0, 20.0, "Observed", [40, 90, 220]);
        canvas.text(160.0, 28.0, 20.0, "Model", [235, 120, 20]);
        let path = out.join(format!(
            "{}_grip{}_step{:02}.png",
            ex.episode, ex.grip, ex.step
        ));
        canvas.write_png(&path)?;
    }
    let json = serde_json::json!({
        "cd": report.cd, "emd": report.emd, "hd": report.hd,
        "cd_std": report.cd_std, "emd_std": report.emd_std, "hd_std": report.hd_std,
        "cd_s": report.cd / s, "emd_s": report.emd / s, "hd_s": report.hd / s,
        "hd_parts": {"predicted": report.hd_parts[0], "observed": report.hd_parts[1]},
        "hd_parts_s": {"predicted": report.hd_parts[0] / s, "observed": report.hd_parts[1] / s},
        "still": {
            "cd": report.still[0], "emd": report.still[1], "hd": report.still[2],
            "hd_parts": {"predicted": report.still_hd_parts[0], "observed": report.still_hd_parts[1]},
        },
        "spacing": s, "frames": report.frames, "episodes": report.episodes, "grips": report.grips,
        "split": args.split, "on": source, "resimulate": args.resimulate, "models": args.model,
        "motion_floor": floor.as_ref().map(|f| f.json()),
        "motion_explained": report.motion_explained,
        "motion_explained_median": report.motion_explained_median,
        "motion_gain": report.motion_gain,
        "motion_alignment": report.motion_alignment,
        "per_grip": report.per_grip,
        "horizon": report.horizon,
    });
    robocraft_geom::io::write_atomic(
        &out.join("metrics.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    if args.json {
        println!("{json}");
    } else {
        eprintln!(
            "{} episodes, {} grips, {} predicted frames ({} split, against {})",
            report.episodes,
            report.grips,
            report.frames,
            args.split,
            source.file()
        );
        for (name, m, sd) in [
            ("CD ", report.cd, report.cd_std),
            ("EMD", report.emd, report.emd_std),
            ("HD ", report.hd, report.hd_std),
        ] {
            eprintln!(
                "  {name} {:.5} ± {:.5} m   {:.3} ± {:.3} spacings",
                m,
                sd,
                m / s,
                sd / s
            );
        }
        eprintln!(
            "  HD's parts: {:.3} from the worst predicted particle to the observed ones, {:.3} from the worst observed one to the predicted (spacings)",
            report.hd_parts[0] / s,
            report.hd_parts[1] / s
        );
        eprintln!(
            "  no motion at all (the state before the grip held): CD {:.3}, EMD {:.3}, HD {:.3} ({:.3} + {:.3}) spacings",
            report.still[0] / s,
            report.still[1] / s,
            report.still[2] / s,
            report.still_hd_parts[0] / s,
            report.still_hd_parts[1] / s
        );
        let last = |k: fn(&robocraft_dynamics::GripScore) -> f64| {
            report.per_grip.iter().map(k).sum::<f64>() / report.per_grip.len().max(1) as f64 / s
        };
        eprintln!(
            "  share of the grips' motion explained at their last frames (1 - EMD to the truth / EMD held still, pooled): {:.3}, median over grips {:.3} (EMD {:.3} against {:.3} held still, spacings)",
            report.motion_explained,
            report.motion_explained_median,
            last(|g| g.emd),
            last(|g| g.still_emd)
        );
        eprintln!(
            "  the predicted displacements against the true ones, particle by particle at the grips' last frames: gain {:.3} (the share of the true motion carried along it), alignment {:.3} (cosine)",
            report.motion_gain, report.motion_alignment
        );
        if let Some(f) = &floor {
            let m = f.mean();
            let s = f.spacing;
            eprintln!(
                "  motion floor of these frames (each grip's first carried along the true motion): CD {:.3}, EMD {:.3}, HD {:.3} ({:.3} + {:.3}) spacings",
                m.cd / s,
                m.emd / s,
                m.hd / s,
                m.hd_from_first / s,
                m.hd_from_second / s
            );
        }
        eprintln!(
            "  (spacing {:.2} mm) pictures in {}",
            1e3 * s,
            out.display()
        );
    }
    Ok(())
}

fn centroid(points: &[[f32; 3]]) -> [f32; 3] {
    let n = points.len().max(1) as f32;
    let s = points
        .iter()
        .fold([0.0f32; 3], |a, p| [a[0] + p[0], a[1] + p[1], a[2] + p[2]]);
    [s[0] / n, s[1] / n, s[2] / n]
}

/// Arguments of `robocraft field`.
#[derive(Args)]
pub struct FieldArgs {
    /// Data roots to fit on (episodes with simulator particles); repeat for several.
    #[arg(long, required = true, num_args = 1..)]
    data: Vec<PathBuf>,
    /// Model folder to write the field into (grip_field.json, grip_field.npy).
    #[arg(long)]
    model: PathBuf,
    /// Data roots to score the field on (episodes it was not fitted to); repeat for several.
    #[arg(long, num_args = 1..)]
    test: Vec<PathBuf>,
}

/// Runs `robocraft field`: fits the grip field, scores it on `--test`, writes it.
pub fn run_field(args: &FieldArgs) -> Result<()> {
    if !args.model.join("config.json").exists() {
        bail!(
            "{}: not a model folder (no config.json); the field goes beside a model's weights",
            args.model.display()
        );
    }
    let open = |root: &PathBuf| {
        robocraft_data::Dataset::open(root).with_context(|| format!("reading {}", root.display()))
    };
    let datasets = args.data.iter().map(open).collect::<Result<Vec<_>>>()?;
    let field = GripField::fit(&datasets, FieldGrid::default())?;
    let p = &field.provenance;
    println!(
        "grip field: {} grips of {} episodes, {} particle motions",
        p.grips, p.episodes, p.samples
    );
    for root in &args.test {
        let score = field.explained(&open(root)?)?;
        println!(
            "{}: {} grips, whole-grip EMD {:.2} mm (held still {:.2} mm), motion explained {:.3}",
            root.display(),
            score.grips,
            1e3 * score.emd,
            1e3 * score.still_emd,
            score.explained
        );
    }
    field
        .save(&args.model)
        .with_context(|| format!("writing the field into {}", args.model.display()))?;
    println!(
        "wrote {}",
        args.model.join(robocraft_dynamics::field::FIELD).display()
    );
    Ok(())
}

//! Training: Adam on rollouts of `seq_len` steps, split by episode, reduce-on-plateau, the best
//! model by validation loss, and a checkpoint every epoch that `resume` continues from exactly.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use robocraft_data::dataset::split_names;
use robocraft_data::SplitParams;
use serde::{Deserialize, Serialize};

use crate::config::{GnnConfig, ModelConfig, Provenance, TrainConfig, MODEL_FORMAT};
use crate::data::DynamicsData;
use crate::error::{DynamicsError, Result};
use crate::loss::set_losses;
use crate::model::{DynamicsModel, Gnn};
use crate::store::{save_model, CONFIG, WEIGHTS};

mod checkpoint;
use checkpoint::{check_resumable, epoch_tag, write_checkpoint};
pub use checkpoint::{read_state, write_log};

/// One epoch's line of `train_log.csv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    /// Epoch, from 1.
    pub epoch: usize,
    /// Mean training loss over the epoch's batches, m.
    pub train_loss: f64,
    /// Validation loss (the training loss on the validation episodes, no noise), m.
    pub valid_loss: f64,
    /// Validation Chamfer distance, mean over predicted steps, m.
    pub valid_cd: f64,
    /// Validation EMD, mean over predicted steps, m.
    pub valid_emd: f64,
    /// Validation Hausdorff distance, mean over predicted steps, m.
    pub valid_hd: f64,
    /// Learning rate used in the epoch.
    pub lr: f64,
    /// Wall-clock time of the epoch, s.
    pub seconds: f64,
    /// Whether this epoch's model is the best so far (and was written as `model.safetensors`).
    pub best: bool,
}

/// `checkpoint/state.json`: where training stands after the last finished epoch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainState {
    /// Epochs finished.
    pub epochs_done: usize,
    /// Learning rate for the next epoch.
    pub lr: f64,
    /// Best validation loss so far.
    pub best_valid: Option<f64>,
    /// Epochs since the validation loss last improved (for reduce-on-plateau).
    pub bad_epochs: usize,
    /// Every finished epoch.
    pub log: Vec<EpochRecord>,
}

/// What the training loop reports while it runs.
#[derive(Clone, Debug)]
pub enum TrainEvent<'a> {
    /// Training starts (or resumes) at `start_epoch` (from 0).
    Start {
        /// First epoch to run, from 0.
        start_epoch: usize,
        /// Epochs in all.
        epochs: usize,
        /// Gradient steps per epoch.
        batches: usize,
        /// Episodes per split (train, valid, test).
        episodes: (usize, usize, usize),
        /// Mean object→object and tool→object relations per particle in a sample of graphs.
        degree: (f64, f64),
        /// Validation loss of the `init` model before any step (a fresh run from `init` only).
        init_valid: Option<f64>,
    },
    /// A gradient step finished.
    Batch {
        /// Epoch, from 0.
        epoch: usize,
        /// Steps done in this epoch.
        done: usize,
        /// The step's loss.
        loss: f64,
    },
    /// An epoch finished and was checkpointed.
    Epoch(&'a EpochRecord),
}

/// A training run: the data, the folder, the settings.
#[derive(Clone, Debug)]
pub struct TrainRun {
    /// Data roots.
    pub data: Vec<PathBuf>,
    /// Model folder.
    pub out: PathBuf,
    /// Network.
    pub gnn: GnnConfig,
    /// Training.
    pub train: TrainConfig,
    /// Continue the run already in `out`.
    pub resume: bool,
    /// Start from this trained model folder's weights and normalisation (fine-tuning) instead of
    /// seeded weights; its network must be `gnn`. Ignored when resuming.
    pub init: Option<PathBuf>,
    /// The command line that started the run, recorded in the model's provenance.
    pub command: Option<String>,
}

/// The collection settings of each data root that has a `collect.json`.
fn collections(roots: &[PathBuf]) -> Result<Vec<crate::config::CollectionRecord>> {
    let mut out = Vec::new();
    for root in roots {
        let path = root.join("collect.json");
        if !path.is_file() {
            tracing::warn!(
                "{}: no collect.json, so the model records no behaviour policy for this data; \
                 the planner's `--action-space auto` judges where the model may grip by the \
                 policies it does record (the paper's centred space where it records none)",
                root.display()
            );
            continue;
        }
        let text = std::fs::read_to_string(&path)
            .map_err(|e| DynamicsError::Data(format!("{}: {e}", path.display())))?;
        let c: robocraft_data::CollectConfig = serde_json::from_str(&text).map_err(|e| {
            DynamicsError::Data(format!("{}: not collection settings: {e}", path.display()))
        })?;
        out.push(crate::config::CollectionRecord {
            root: root.display().to_string(),
            policy: c.policy,
            episodes: c.episodes,
            seed: c.seed,
            grips_per_episode: c.grips_per_episode,
        });
    }
    Ok(out)
}

/// Files of the checkpoint folder.
pub const CHECKPOINT: &str = "checkpoint";
/// The training log.
pub const TRAIN_LOG: &str = "train_log.csv";

fn io_err(path: &Path, e: impl std::fmt::Display) -> DynamicsError {
    DynamicsError::File {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

fn seeded(seed: u64, epoch: usize, stream: u64) -> ChaCha8Rng {
    let mut rng =
        ChaCha8Rng::seed_from_u64(seed ^ (epoch as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
    rng.set_stream(stream);
    rng
}

/// Trains a model as `run` says, reporting through `hook`. Returns the final state.
pub fn train(run: &TrainRun, hook: &mut dyn FnMut(TrainEvent)) -> Result<TrainState> {
    run.gnn.validate()?;
    run.train.validate()?;
    let cfg = &run.train;
    let mut data = DynamicsData::open(&run.data, cfg.source, &run.gnn)?;
    if run.gnn.grip_frame {
        let per_finger = run.gnn.tool_points_per_finger();
        for episode in &mut data.episodes {
            episode.turn_into_grip_frames(per_finger);
        }
    }
    let names = data.names();
    let split = split_names(
        &names,
        &SplitParams {
            valid: cfg.valid_fraction,
            test: cfg.test_fraction,
            seed: cfg.seed,
        },
    );
    if split.train.is_empty() {
        return Err(DynamicsError::Data("no training episodes".into()));
    }
    let pick = |idx: &[usize]| idx.iter().map(|&i| names[i].clone()).collect::<Vec<_>>();
    let ckpt = run.out.join(CHECKPOINT);
    let state_path = ckpt.join("state.json");
    let device = Device::flex().autodiff();
    // Weights only make sense with the statistics they were trained with, so a fine-tuning run
    // keeps its initial model's rather than computing its own. A resumed run has its own.
    let mut init = match &run.init {
        Some(dir) if !state_path.exists() => Some(initial_model(dir, &run.gnn, &device)?),
        _ => None,
    };
    if let Some((_, config)) = &init {
        let reused: Vec<&str> = split
            .train
            .iter()
            .map(|&i| names[i].as_str())
            .filter(|n| config.provenance.test.iter().any(|t| t == n))
            .collect();
        if !reused.is_empty() {
            tracing::warn!(
                "{} of the initial model's test episodes train this run ({}): its test scores \
                 on them no longer measure held-out data",
                reused.len(),
                reused.join(", ")
            );
        }
    }
    let normalization = match &init {
        Some((_, config)) => config.normalization.clone(),
        None => data.normalization(&split.train, run.gnn.time_step)?,
    };
    let mut model_config = ModelConfig {
        format: MODEL_FORMAT,
        gnn: run.gnn.clone(),
        normalization,
        train: cfg.clone(),
        fingers: data.fingers.clone(),
        provenance: Provenance {
            data: run.data.iter().map(|p| p.display().to_string()).collect(),
            train: pick(&split.train),
            valid: pick(&split.valid),
            test: pick(&split.test),
            version: env!("CARGO_PKG_VERSION").into(),
            init: run
                .init
                .as_ref()
                .filter(|_| init.is_some())
                .map(|p| p.display().to_string()),
            collections: collections(&run.data)?,
            command: run.command.clone(),
            init_provenance: init
                .as_ref()
                .map(|(_, config)| Box::new(config.provenance.clone())),
        },
    };

    let mut optimizer = AdamConfig::new().with_epsilon(1e-8).init();
    let fresh_from_init = init.is_some();
    let (mut gnn, mut state) = if state_path.exists() {
        if !run.resume {
            return Err(DynamicsError::Config(format!(
                "{} holds a training run; pass --resume to continue it or choose another folder",
                run.out.display()
            )));
        }
        let mut saved = ModelConfig::read(&run.out.join(CONFIG))?;
        check_resumable(&saved, &model_config, &run.out)?;
        // The run goes on with the statistics its weights were trained with, whatever a later
        // build would compute from the data; only the epoch count may have changed.
        saved.train.epochs = cfg.epochs;
        saved.write(&run.out.join(CONFIG))?;
        model_config = saved;
        let state: TrainState = serde_json::from_slice(
            &std::fs::read(&state_path).map_err(|e| io_err(&state_path, e))?,
        )
        .map_err(|e| io_err(&state_path, format!("not a training state: {e}")))?;
        let tag = epoch_tag(state.epochs_done);
        let model_path = ckpt.join(format!("{tag}.model.bpk"));
        let optim_path = ckpt.join(format!("{tag}.optim.bpk"));
        let bytes = std::fs::read(&model_path).map_err(|e| io_err(&model_path, e))?;
        let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes))
            .map_err(|e| io_err(&model_path, format!("not a checkpoint: {e:?}")))?;
        let gnn = Gnn::new(&run.gnn, &device)
            .try_load_record(record)
            .map_err(|e| io_err(&model_path, format!("does not match config.json: {e:?}")))?;
        let bytes = std::fs::read(&optim_path).map_err(|e| io_err(&optim_path, e))?;
        optimizer = optimizer
            .from_bytes(Bytes::from_bytes_vec(bytes))
            .map_err(|e| io_err(&optim_path, format!("not an optimizer state: {e:?}")))?;
        (gnn, state)
    } else {
        std::fs::create_dir_all(&ckpt).map_err(|e| io_err(&ckpt, e))?;
        model_config.write(&run.out.join(CONFIG))?;
        (
            match init.take() {
                Some((model, _)) => model.gnn,
                None => Gnn::seeded(&run.gnn, &device, cfg.seed),
            },
            TrainState {
                epochs_done: 0,
                lr: cfg.lr,
                best_valid: None,
                bad_epochs: 0,
                log: Vec::new(),
            },
        )
    };

    let time_step = run.gnn.time_step;
    let train_samples = data.samples(&split.train, cfg.seq_len, time_step);
    let valid_samples = data.samples(&split.valid, cfg.seq_len, time_step);
    if train_samples.is_empty() {
        return Err(DynamicsError::Data(format!(
            "no grip in the training episodes is longer than seq_len = {} steps of {} frames",
            cfg.seq_len, time_step
        )));
    }
    let per_epoch = if cfg.max_samples_per_epoch > 0 {
        train_samples.len().min(cfg.max_samples_per_epoch)
    } else {
        train_samples.len()
    };
    let batches = per_epoch.div_ceil(cfg.batch);
    let degree = sample_degree(&data, &train_samples, &run.gnn);
    // A fine-tuned model must beat the one it started from to replace it as the folder's best.
    let mut init_valid = None;
    if fresh_from_init {
        let start = DynamicsModel::new(
            gnn.valid(),
            run.gnn.clone(),
            model_config.normalization.clone(),
        );
        if let Some(v) = validate(&start, &data, &valid_samples, cfg)? {
            state.best_valid = Some(v.0);
            init_valid = Some(v.0);
            save_model(&run.out, &start, &model_config)?;
        }
    }
    hook(TrainEvent::Start {
        start_epoch: state.epochs_done,
        epochs: cfg.epochs,
        batches,
        episodes: (split.train.len(), split.valid.len(), split.test.len()),
        degree,
        init_valid,
    });
    let noise_sigma = model_config
        .normalization
        .displacement_std
        .map(|s| (s as f64 * cfg.noise) as f32);
    let need_emd = cfg.loss.weights().0 > 0.0;
    // The hand-derived path where it covers the network (BENCHMARKS.md); burn's autodiff else.
    let direct = crate::direct::supports(&run.gnn);

    for epoch in state.epochs_done..cfg.epochs {
        let started = Instant::now();
        let mut order = train_samples.clone();
        order.shuffle(&mut seeded(cfg.seed, epoch, 0));
        order.truncate(per_epoch);
        let mut noise_rng = seeded(cfg.seed, epoch, 1);
        let mut model =
            DynamicsModel::new(gnn, run.gnn.clone(), model_config.normalization.clone());
        let mut total = 0.0;
        for (i, chunk) in order.chunks(cfg.batch).enumerate() {
            let (past, tool, target) = data.batch(
                chunk,
                run.gnn.n_his,
                cfg.seq_len,
                time_step,
                (cfg.noise > 0.0).then_some((noise_sigma, &mut noise_rng)),
                &device,
            );
            let targets: Vec<Tensor<3>> = (0..cfg.seq_len)
                .map(|k| observed_step(&target, k))
                .collect();
            let (value, grads) = if direct {
                crate::direct::loss_and_gradients(
                    &model, &past, &tool, &targets, cfg.loss, need_emd,
                )?
            } else {
                let (pred, _) = model.rollout(past, tool, cfg.seq_len);
                let mut loss = Tensor::<1>::zeros([1], &device);
                for (p, t) in pred.into_iter().zip(targets) {
                    loss = loss + set_losses(p, t, need_emd)?.combined(cfg.loss);
                }
                let value = f64::from(loss.clone().into_scalar::<f32>());
                (
                    value,
                    GradientsParams::from_grads(loss.backward(), &model.gnn),
                )
            };
            if !value.is_finite() {
                return Err(DynamicsError::Data(format!(
                    "the loss became {value} at epoch {} step {}; lower the learning rate",
                    epoch + 1,
                    i + 1
                )));
            }
            model.gnn = optimizer.step(state.lr, model.gnn, grads);
            total += value;
            hook(TrainEvent::Batch {
                epoch,
                done: i + 1,
                loss: value,
            });
        }
        gnn = model.gnn;
        let eval_model = DynamicsModel::new(
            gnn.valid(),
            run.gnn.clone(),
            model_config.normalization.clone(),
        );
        let valid = validate(&eval_model, &data, &valid_samples, cfg)?;
        let train_loss = total / batches.max(1) as f64;
        // With no validation episodes the training loss stands in.
        let score = valid.map_or(train_loss, |v| v.0);
        let best = state.best_valid.is_none_or(|b| score < b);
        let lr = state.lr;
        if best {
            state.best_valid = Some(score);
            state.bad_epochs = 0;
            save_model(&run.out, &eval_model, &model_config)?;
        } else {
            state.bad_epochs += 1;
            if state.bad_epochs >= cfg.plateau_patience {
                state.lr *= cfg.plateau_factor;
                state.bad_epochs = 0;
            }
        }
        let (vl, vcd, vemd, vhd) = valid.unwrap_or((f64::NAN, f64::NAN, f64::NAN, f64::NAN));
        let record = EpochRecord {
            epoch: epoch + 1,
            train_loss,
            valid_loss: vl,
            valid_cd: vcd,
            valid_emd: vemd,
            valid_hd: vhd,
            lr,
            seconds: started.elapsed().as_secs_f64(),
            best,
        };
        state.log.push(record.clone());
        state.epochs_done = epoch + 1;
        write_checkpoint(&ckpt, &gnn, &optimizer, &state)?;
        write_log(&run.out.join(TRAIN_LOG), &state.log)?;
        hook(TrainEvent::Epoch(&record));
    }
    if !run.out.join(WEIGHTS).exists() {
        return Err(DynamicsError::Config(format!(
            "{}: no epoch ran (epochs = {}, {} already done)",
            run.out.display(),
            cfg.epochs,
            state.epochs_done
        )));
    }
    Ok(state)
}

/// The observed states `[B, N, 3]` of predicted step `k` from a batch's `[B, steps, N, 3]`.
fn observed_step(target: &Tensor<4>, k: usize) -> Tensor<3> {
    let [b, _, n, _] = target.dims();
    target
        .clone()
        .slice([0..b, k..k + 1, 0..n, 0..3])
        .reshape([b, n, 3])
}

/// Mean loss, CD, EMD and HD over the validation samples, or `None` without any.
fn validate(
    model: &DynamicsModel,
    data: &DynamicsData,
    samples: &[(usize, usize)],
    cfg: &TrainConfig,
) -> Result<Option<(f64, f64, f64, f64)>> {
    if samples.is_empty() {
        return Ok(None);
    }
    let device = model.device();
    let engine = crate::engine::Engine::for_model(model);
    let mut sums = [0.0f64; 4];
    let mut batches = 0usize;
    for chunk in samples.chunks(cfg.batch.max(8)) {
        let (past, tool, target) = data.batch(
            chunk,
            model.config.n_his,
            cfg.seq_len,
            model.config.time_step,
            None,
            &device,
        );
        let pred = engine.rollout(model, &past, &tool, cfg.seq_len);
        let mut step = [0.0f64; 4];
        for (k, p) in pred.into_iter().enumerate() {
            let l = set_losses(p, observed_step(&target, k), true)?;
            let scalar = |t: Tensor<1>| f64::from(t.into_scalar::<f32>());
            step[0] += scalar(l.combined(cfg.loss));
            step[1] += scalar(l.cd) / cfg.seq_len as f64;
            step[2] += scalar(l.emd) / cfg.seq_len as f64;
            step[3] += scalar(l.hd) / cfg.seq_len as f64;
        }
        for (s, v) in sums.iter_mut().zip(step) {
            *s += v * chunk.len() as f64;
        }
        batches += chunk.len();
    }
    let n = batches as f64;
    Ok(Some((sums[0] / n, sums[1] / n, sums[2] / n, sums[3] / n)))
}

fn sample_degree(data: &DynamicsData, samples: &[(usize, usize)], gnn: &GnnConfig) -> (f64, f64) {
    let mut rel = crate::graph::Relations::default();
    let stride = (samples.len() / 64).max(1);
    for &(e, t) in samples.iter().step_by(stride) {
        let ep = &data.episodes[e];
        crate::graph::build_relations(
            gnn,
            ep.object_at(t),
            ep.tool_at(t + gnn.time_step),
            0,
            &mut rel,
        );
    }
    crate::graph::mean_degree(&rel, gnn.particles)
}

/// The model in `dir` to fine-tune, on `device`; its network must be `gnn`, in its own frame
/// or in each grip's ([`GnnConfig::grip_frame`]): the frame turns the inputs, not the weights,
/// so a model may be fine-tuned into it.
fn initial_model(
    dir: &Path,
    gnn: &GnnConfig,
    device: &Device,
) -> Result<(DynamicsModel, ModelConfig)> {
    let (model, config) = crate::store::load_model(dir, device)?;
    let framed = GnnConfig {
        grip_frame: gnn.grip_frame,
        ..config.gnn.clone()
    };
    if &framed != gnn {
        return Err(DynamicsError::Config(format!(
            "{}: the network to train differs from this initial model's (gnn); train it with \
             the initial model's --pstep, --hidden, --relation-layers, --relation-width, \
             --time-step and --motion-bound",
            dir.join(CONFIG).display()
        )));
    }
    Ok((model, config))
}

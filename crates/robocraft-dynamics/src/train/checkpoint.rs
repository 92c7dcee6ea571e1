//! Checkpoints: the epoch's weights and optimizer state, `state.json` pointing at them, the
//! training log, and the checks that a resumed run is the same run.

use std::path::Path;

use burn::module::Module;

use super::{io_err, EpochRecord, TrainState, CHECKPOINT};
use crate::config::ModelConfig;
use crate::error::{DynamicsError, Result};
use crate::model::Gnn;
use crate::store::CONFIG;

pub(super) fn check_resumable(saved: &ModelConfig, now: &ModelConfig, out: &Path) -> Result<()> {
    let mut differ = Vec::new();
    if saved.gnn != now.gnn {
        differ.push("the network (gnn)");
    }
    let mut a = saved.train.clone();
    a.epochs = now.train.epochs;
    if a != now.train {
        differ.push("the training settings (train; only epochs may change)");
    }
    if saved.provenance.train != now.provenance.train
        || saved.provenance.valid != now.provenance.valid
    {
        differ.push("the episodes (provenance)");
    }
    if differ.is_empty() {
        Ok(())
    } else {
        Err(DynamicsError::Config(format!(
            "{}: cannot resume, {} differ from the run's config.json",
            out.join(CONFIG).display(),
            differ.join(", ")
        )))
    }
}

pub(super) fn epoch_tag(epochs_done: usize) -> String {
    format!("epoch_{epochs_done:04}")
}

/// Writes the epoch's weights and optimizer state under their own names, then `state.json`
/// pointing at them, then removes older ones: a crash at any point leaves a complete checkpoint.
pub(super) fn write_checkpoint(
    dir: &Path,
    gnn: &Gnn,
    optimizer: &burn::optim::ModuleOptimizer,
    state: &TrainState,
) -> Result<()> {
    let tag = epoch_tag(state.epochs_done);
    let model = gnn
        .clone()
        .into_record()
        .into_bytes()
        .map_err(|e| io_err(dir, format!("cannot serialise the weights: {e:?}")))?;
    robocraft_geom::io::write_atomic(&dir.join(format!("{tag}.model.bpk")), &model)?;
    let optim = optimizer
        .into_bytes()
        .map_err(|e| io_err(dir, format!("cannot serialise the optimizer: {e:?}")))?;
    robocraft_geom::io::write_atomic(&dir.join(format!("{tag}.optim.bpk")), &optim)?;
    let json = serde_json::to_vec_pretty(state).expect("state serialises");
    robocraft_geom::io::write_atomic(&dir.join("state.json"), &json)?;
    if let Ok(entries) = std::fs::read_dir(dir) {
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with("epoch_") && !name.starts_with(&tag) {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
    Ok(())
}

/// Writes `train_log.csv` atomically.
pub fn write_log(path: &Path, log: &[EpochRecord]) -> Result<()> {
    let mut text =
        String::from("epoch,train_loss,valid_loss,valid_cd,valid_emd,valid_hd,lr,seconds,best\n");
    for r in log {
        text.push_str(&format!(
            "{},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.3e},{:.1},{}\n",
            r.epoch,
            r.train_loss,
            r.valid_loss,
            r.valid_cd,
            r.valid_emd,
            r.valid_hd,
            r.lr,
            r.seconds,
            r.best
        ));
    }
    robocraft_geom::io::write_atomic(path, text.as_bytes())?;
    Ok(())
}

/// Reads `checkpoint/state.json` of a model folder, if training left one.
pub fn read_state(model_dir: &Path) -> Result<Option<TrainState>> {
    let path = model_dir.join(CHECKPOINT).join("state.json");
    if !path.exists() {
        return Ok(None);
    }
    let bytes = std::fs::read(&path).map_err(|e| io_err(&path, e))?;
    serde_json::from_slice(&bytes)
        .map(Some)
        .map_err(|e| io_err(&path, format!("not a training state: {e}")))
}

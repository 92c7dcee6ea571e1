//! Model folders: `model.safetensors` beside `config.json` (DESIGN.md "Files").

use std::path::Path;

use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};

use crate::config::ModelConfig;
use crate::error::{DynamicsError, Result};
use crate::model::{DynamicsModel, Gnn};

/// Weights file of a model folder.
pub const WEIGHTS: &str = "model.safetensors";
/// Settings file of a model folder.
pub const CONFIG: &str = "config.json";

/// The weights as safetensors bytes.
pub fn weights_bytes(gnn: &Gnn) -> Result<Vec<u8>> {
    let mut store = SafetensorsStore::from_bytes(None);
    gnn.save_into(&mut store)
        .map_err(|e| DynamicsError::Config(format!("cannot serialise the weights: {e}")))?;
    store
        .get_bytes()
        .map_err(|e| DynamicsError::Config(format!("cannot serialise the weights: {e}")))
}

/// Writes `bytes` of weights to `path` atomically.
pub fn write_weights(path: &Path, gnn: &Gnn) -> Result<()> {
    robocraft_geom::io::write_atomic(path, &weights_bytes(gnn)?)?;
    Ok(())
}

/// Loads weights for `config` from `path` onto `device`; every tensor must be there with the
/// shape `config` gives it.
pub fn read_weights(path: &Path, config: &ModelConfig, device: &Device) -> Result<Gnn> {
    let bytes = std::fs::read(path).map_err(|e| DynamicsError::File {
        path: path.to_path_buf(),
        reason: format!("cannot read: {e}"),
    })?;
    let mut gnn = Gnn::new(&config.gnn, device);
    let mut store = SafetensorsStore::from_bytes(Some(bytes));
    let result = gnn.load_from(&mut store).map_err(|e| DynamicsError::File {
        path: path.to_path_buf(),
        reason: format!("not weights of this model: {e}"),
    })?;
    if !result.errors.is_empty() || !result.missing.is_empty() || !result.unused.is_empty() {
        let mut why = Vec::new();
        if !result.missing.is_empty() {
            let names: Vec<&str> = result.missing.iter().map(|(p, _)| p.as_str()).collect();
            why.push(format!("missing {}", names.join(", ")));
        }
        if !result.unused.is_empty() {
            why.push(format!(
                "not in config.json's network: {}",
                result.unused.join(", ")
            ));
        }
        for e in &result.errors {
            why.push(format!("{e:?}"));
        }
        return Err(DynamicsError::File {
            path: path.to_path_buf(),
            reason: format!("does not match config.json: {}", why.join("; ")),
        });
    }
    Ok(gnn)
}

/// Writes a model folder: weights first, then `config.json`, each atomically.
pub fn save_model(dir: &Path, model: &DynamicsModel, config: &ModelConfig) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| DynamicsError::File {
        path: dir.to_path_buf(),
        reason: format!("cannot create: {e}"),
    })?;
    write_weights(&dir.join(WEIGHTS), &model.gnn)?;
    config.write(&dir.join(CONFIG))
}

/// Opens a model folder onto `device`.
pub fn load_model(dir: &Path, device: &Device) -> Result<(DynamicsModel, ModelConfig)> {
    if !dir.is_dir() {
        return Err(DynamicsError::File {
            path: dir.to_path_buf(),
            reason: "not a model folder (no such directory)".into(),
        });
    }
    let config_path = dir.join(CONFIG);
    if !config_path.exists() {
        return Err(DynamicsError::File {
            path: config_path,
            reason: "missing: a model folder holds config.json beside model.safetensors".into(),
        });
    }
    let config = ModelConfig::read(&config_path)?;
    let weights = dir.join(WEIGHTS);
    if !weights.exists() {
        return Err(DynamicsError::File {
            path: weights,
            reason: "missing: the model's weights".into(),
        });
    }
    let gnn = read_weights(&weights, &config, device)?;
    Ok((
        DynamicsModel::new(gnn, config.gnn.clone(), config.normalization.clone()),
        config,
    ))
}

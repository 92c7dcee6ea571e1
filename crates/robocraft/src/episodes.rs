//! Episode files that both perception's evaluation (`eval-perception`) and the model's
//! (`eval`) read: perceived frames, the object's particle spacing and the motion floor of
//! perceived frames, and the JSON records of their scores.

use std::path::Path;

use anyhow::{bail, Context, Result};
use robocraft_data::Episode;
use robocraft_geom::io::read_npy;
use robocraft_geom::metrics::EmdWorkspace;
use robocraft_perception::evaluation::{mean_scores, HorizonScores, MeanScores, MotionFloor};

/// The perceived particles of the paper's pipeline in an episode folder.
pub(crate) const PERCEIVED: &str = "perceived.npy";

/// `{cd, emd, hd, hd_parts}` means in metres and spacings, and the frame count.
pub(crate) fn scores_json(m: &MeanScores, spacing: f64) -> serde_json::Value {
    serde_json::json!({
        "cd": m.cd, "emd": m.emd, "hd": m.hd,
        "cd_s": m.cd / spacing, "emd_s": m.emd / spacing, "hd_s": m.hd / spacing,
        "hd_parts": {"predicted": m.hd_from_first, "observed": m.hd_from_second},
        "hd_parts_s": {
            "predicted": m.hd_from_first / spacing,
            "observed": m.hd_from_second / spacing,
        },
        "frames": m.frames,
    })
}

/// [`scores_json`] of a series' mean, with `horizon` (`[{step, cd_s, …}]`) when asked.
pub(crate) fn series_json(
    series: &[HorizonScores],
    spacing: f64,
    horizon: bool,
) -> serde_json::Value {
    let mut v = scores_json(&mean_scores(series.iter().map(|h| &h.scores)), spacing);
    if horizon {
        let rows = MotionFloor::by_horizon(series)
            .into_iter()
            .map(|(step, m)| {
                let mut row = scores_json(&m, spacing);
                row["step"] = serde_json::json!(step);
                row
            });
        v["horizon"] = serde_json::Value::Array(rows.collect());
    }
    v
}

/// `flat` (frames × `n` × 3) as one point list per frame.
pub(crate) fn frames_of(flat: &[f32], n: usize) -> Vec<Vec<[f32; 3]>> {
    flat.chunks(n * 3)
        .map(|f| f.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
        .collect()
}

/// The frames of a perceived-particle file (`perceived.npy`, `perceived_patch.npy`) of `ep`,
/// refused naming the file when its shape is not (frames, N, 3).
pub(crate) fn read_perceived(path: &Path, ep: &Episode) -> Result<Vec<Vec<[f32; 3]>>> {
    let p = read_npy(path)?;
    if p.shape.len() != 3 || p.shape[0] != ep.frames() || p.shape[2] != 3 {
        bail!(
            "{}: shape {:?}, expected ({}, N, 3)",
            path.display(),
            p.shape,
            ep.frames()
        );
    }
    Ok(frames_of(&p.data, p.shape[1]))
}

/// The particle spacing `(V / N)^(1/3)` of `ep`'s object and tracked particles, m.
pub(crate) fn object_spacing(ep: &Episode) -> Result<f64> {
    Ok(robocraft_sim::objects::particle_spacing(
        &ep.meta.scene.object,
        ep.tracked(),
    )?)
}

/// The motion floor of the perceived frames of some episodes: what a model that knew the true
/// motion scores against them.
pub(crate) struct PerceivedFloor {
    /// The carried first frame of each grip against its frames, every `step` frames.
    pub series: Vec<HorizonScores>,
    /// The object's particle spacing, m.
    pub spacing: f64,
}

impl PerceivedFloor {
    /// `eval-perception`'s `motion_floor` record, with `horizon`.
    pub fn json(&self) -> serde_json::Value {
        series_json(&self.series, self.spacing, true)
    }

    /// Its mean scores, m.
    pub fn mean(&self) -> MeanScores {
        mean_scores(self.series.iter().map(|h| &h.scores))
    }

    /// `(step, HD in spacings)` over the horizon.
    pub fn hd_by_step(&self) -> Vec<(f64, f64)> {
        MotionFloor::by_horizon(&self.series)
            .into_iter()
            .map(|(step, m)| (step as f64, m.hd / self.spacing))
            .collect()
    }
}

/// The motion floor of the perceived frames (`perceived.npy`) of the episodes in `dirs`, every
/// `step` frames of each grip from the state before it (as `eval` rolls a model out), as
/// `eval-perception` scores it.
pub(crate) fn motion_floor(dirs: &[&Path], step: usize) -> Result<PerceivedFloor> {
    let (mut floor, mut work, mut spacing) = (MotionFloor::default(), EmdWorkspace::new(), None);
    for dir in dirs {
        let ep = Episode::read(dir).with_context(|| format!("reading {}", dir.display()))?;
        let path = dir.join(PERCEIVED);
        let perceived = read_perceived(&path, &ep)?;
        let truth = frames_of(&ep.gt, ep.tracked());
        if spacing.is_none() {
            spacing = Some(object_spacing(&ep)?);
        }
        floor
            .add_episode(&perceived, &truth, &ep.grip_spans(), step, &mut work)
            .with_context(|| format!("{}: the motion floor", path.display()))?;
    }
    Ok(PerceivedFloor {
        series: floor.floor,
        spacing: spacing.context("no episode to score the motion floor on")?,
    })
}

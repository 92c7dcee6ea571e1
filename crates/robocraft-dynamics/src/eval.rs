//! Open-loop rollouts over whole grips, scored against the observed particles step by step.

use rayon::prelude::*;
use robocraft_geom::metrics::EmdWorkspace;
use serde::Serialize;

use crate::data::DynamicsData;
use crate::error::{DynamicsError, Result};
use crate::model::DynamicsModel;
use crate::tools::ToolPoints;

/// Mean metrics at one horizon (frames after the state before the grip).
#[derive(Clone, Debug, Serialize)]
pub struct HorizonRow {
    /// Frames predicted ahead: a multiple of the model's `time_step`.
    pub step: usize,
    /// Mean Chamfer distance, m.
    pub cd: f64,
    /// Mean EMD, m.
    pub emd: f64,
    /// Mean Hausdorff distance, m.
    pub hd: f64,
    /// Frames averaged.
    pub count: usize,
}

/// Predicted and observed particles of one frame, for pictures.
#[derive(Clone, Debug)]
pub struct Example {
    /// Episode name.
    pub episode: String,
    /// Grip index within the episode.
    pub grip: usize,
    /// Frames predicted ahead.
    pub step: usize,
    /// The model's particles, m.
    pub predicted: Vec<[f32; 3]>,
    /// The observed particles, m.
    pub observed: Vec<[f32; 3]>,
}

/// How much of one grip's motion a rollout explains, at the grip's last predicted frame.
#[derive(Clone, Debug, Serialize)]
pub struct GripScore {
    /// Episode name.
    pub episode: String,
    /// Grip index within the episode.
    pub grip: usize,
    /// Frames predicted ahead at the scored frame.
    pub step: usize,
    /// EMD of the prediction to the observed particles, m.
    pub emd: f64,
    /// EMD of the state before the grip held still to them, m: the motion to explain.
    pub still_emd: f64,
    /// `1 − emd / still_emd`: 1 for the true motion, 0 for none, below 0 for a prediction worse
    /// than holding still; `None` where the grip moved nothing (`still_emd` 0).
    pub explained: Option<f64>,
    /// How much of the true motion the prediction carries along it, particle by particle:
    /// `Σ p·t / Σ t·t` over the particles' predicted (`p`) and true (`t`) displacements from
    /// the state before the grip. 1 for the true motion, ½ for half of it, 0 for none, and
    /// blind to motion across the truth; `None` where the grip moved nothing. Particle `i` of
    /// a rollout is particle `i` of the state it started from, so this holds where the
    /// recording tracks its particles (`gt`, or perceived frames carried by `perceive --track`).
    pub gain: Option<f64>,
    /// The cosine between the predicted and the true displacement fields, particle by particle:
    /// 1 where the prediction moves every particle along its true motion, in proportion;
    /// `None` where either moved nothing.
    pub alignment: Option<f64>,
}

/// Sums over the particles of one grip's predicted (`p`) and true (`t`) displacements from the
/// state before it: `Σ p·t`, `Σ p·p`, `Σ t·t`, m².
fn displacement_products(
    first: &[[f32; 3]],
    predicted: &[[f32; 3]],
    truth: &[[f32; 3]],
) -> [f64; 3] {
    let mut sums = [0.0f64; 3];
    for ((a, p), t) in first.iter().zip(predicted).zip(truth) {
        for i in 0..3 {
            let dp = f64::from(p[i]) - f64::from(a[i]);
            let dt = f64::from(t[i]) - f64::from(a[i]);
            sums[0] += dp * dt;
            sums[1] += dp * dp;
            sums[2] += dt * dt;
        }
    }
    sums
}

/// `Σ p·t / Σ t·t` and `Σ p·t / √(Σ p·p · Σ t·t)` of [`displacement_products`], where defined.
fn gain_and_alignment([pt, pp, tt]: [f64; 3]) -> (Option<f64>, Option<f64>) {
    let gain = (tt > 0.0).then(|| pt / tt);
    let alignment = (pp > 0.0 && tt > 0.0).then(|| pt / (pp * tt).sqrt());
    (gain, alignment)
}

/// Accuracy of open-loop rollouts over every grip of a set of episodes.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    /// Mean Chamfer distance over all predicted frames, m.
    pub cd: f64,
    /// Mean EMD, m.
    pub emd: f64,
    /// Mean Hausdorff distance, m.
    pub hd: f64,
    /// Standard deviation of the per-frame CD, m.
    pub cd_std: f64,
    /// Standard deviation of the per-frame EMD, m.
    pub emd_std: f64,
    /// Standard deviation of the per-frame HD, m.
    pub hd_std: f64,
    /// `hd`'s two directed parts, means over the frames, m: the predicted particle farthest
    /// from every observed one (the model puts material where there is none), and the observed
    /// particle farthest from every predicted one (the model leaves it uncovered).
    pub hd_parts: [f64; 2],
    /// Predicted frames scored.
    pub frames: usize,
    /// Episodes rolled out.
    pub episodes: usize,
    /// Grips rolled out.
    pub grips: usize,
    /// Object particle spacing, m (the unit of the `_s` figures).
    pub spacing: f64,
    /// The same scores for a model that predicts no motion (the state before each grip held still):
    /// CD, EMD, HD means, m. What learning has to beat.
    pub still: [f64; 3],
    /// `still`'s HD in the two directed parts of `hd_parts`, m.
    pub still_hd_parts: [f64; 2],
    /// Means per horizon.
    pub horizon: Vec<HorizonRow>,
    /// The share of the grips' motion explained at their last frames, pooled: `1 − Σ emd /
    /// Σ still_emd` over [`EvalReport::per_grip`]. 1 for the true motion, 0 for none. Pooled
    /// rather than a mean of the grips' shares, which a grip that moves almost nothing (a light
    /// touch at an edge) sends anywhere.
    pub motion_explained: f64,
    /// The median of the grips' own shares ([`GripScore::explained`], grips that moved nothing
    /// left out).
    pub motion_explained_median: f64,
    /// [`GripScore::gain`] pooled over the grips' last frames (`Σ p·t / Σ t·t` over every
    /// grip's particles); 0 where no grip moved anything.
    pub motion_gain: f64,
    /// [`GripScore::alignment`] pooled the same way; 0 where no prediction moved anything.
    pub motion_alignment: f64,
    /// Each grip's last frame scored against holding still.
    pub per_grip: Vec<GripScore>,
    /// A few frames of the first grip, for pictures.
    #[serde(skip)]
    pub examples: Vec<Example>,
}

/// Rolls `model` out over every grip of `episodes` of `data`, starting from each grip's first
/// observed frame, and scores every predicted frame. `hook` hears each finished episode.
pub fn evaluate(
    model: &DynamicsModel,
    data: &DynamicsData,
    episodes: &[usize],
    hook: &mut dyn FnMut(usize),
) -> Result<EvalReport> {
    evaluate_ensemble(&[model], data, episodes, hook)
}

/// [`evaluate`] for an ensemble: each predicted frame is the mean of the models' particles (they
/// move the same particles, so they correspond), as a planner's ensemble predicts a plan. One
/// model scores as [`evaluate`] does, to the bit. `data` holds the first model's particles and
/// tool particles; the others must see the same ones and step over the same frames.
pub fn evaluate_ensemble(
    models: &[&DynamicsModel],
    data: &DynamicsData,
    episodes: &[usize],
    hook: &mut dyn FnMut(usize),
) -> Result<EvalReport> {
    let Some(first) = models.first() else {
        return Err(DynamicsError::Config("an ensemble needs a model".into()));
    };
    let stride = first.config.time_step.max(1);
    if let Some(other) = models.iter().find(|m| m.config.time_step.max(1) != stride) {
        return Err(DynamicsError::Config(format!(
            "the ensemble's models step over different frames ({stride} and {} a step): their \
             predictions do not fall on the same frames",
            other.config.time_step.max(1)
        )));
    }
    let sees = |m: &DynamicsModel| {
        (
            m.config.particles,
            ToolPoints::new(&m.config, &data.fingers),
        )
    };
    let seen = sees(first);
    if let Some(other) = models.iter().find(|m| sees(m) != seen) {
        return Err(DynamicsError::Config(format!(
            "the ensemble's models see different particles ({} object and {} tool particles, \
             and {} and {}): one set of episodes cannot feed both",
            seen.0,
            seen.1.len(),
            other.config.particles,
            sees(other).1.len()
        )));
    }
    let engines: Vec<_> = models
        .iter()
        .map(|m| crate::engine::Engine::for_model(m))
        .collect();
    let mut predict = |e: usize, s: usize, steps: usize| -> Result<Vec<Vec<[f32; 3]>>> {
        let mut each = models.iter().zip(&engines).map(|(model, engine)| {
            let his = model.config.n_his;
            let (past, tool, _) = data.batch(&[(e, s)], his, steps, stride, None, &model.device());
            engine.rollout_points(model, &past, &tool, steps)
        });
        let mut sum = each.next().expect("one model at least");
        if models.len() == 1 {
            return Ok(sum);
        }
        for frames in each {
            for (acc, frame) in sum.iter_mut().zip(&frames) {
                for (a, p) in acc.iter_mut().zip(frame) {
                    for k in 0..3 {
                        a[k] += p[k];
                    }
                }
            }
        }
        let k = models.len() as f32;
        for a in sum.iter_mut().flatten() {
            *a = a.map(|v| v / k);
        }
        Ok(sum)
    };
    evaluate_predictions(data, episodes, stride, &mut predict, hook)
}

/// [`evaluate`] for any predictor: `predict(episode, first_frame, steps)` gives the object's
/// particles after each of `steps` steps of `stride` frames from the state before a grip.
pub fn evaluate_predictions(
    data: &DynamicsData,
    episodes: &[usize],
    stride: usize,
    predict: &mut dyn FnMut(usize, usize, usize) -> Result<Vec<Vec<[f32; 3]>>>,
    hook: &mut dyn FnMut(usize),
) -> Result<EvalReport> {
    let stride = stride.max(1);
    let mut per_frame: Vec<(usize, [f64; 3])> = Vec::new();
    let mut still = [0.0f64; 3];
    let mut parts = [0.0f64; 2];
    let mut still_parts = [0.0f64; 2];
    let mut examples = Vec::new();
    let mut per_grip = Vec::new();
    let mut grips = 0;
    let mut products = [0.0f64; 3];
    for (done, &e) in episodes.iter().enumerate() {
        let ep = &data.episodes[e];
        let mut starts: Vec<usize> = ep.grip_start.clone();
        starts.dedup();
        for (g, &s) in starts.iter().enumerate() {
            let steps = (ep.grip_end[s] - s) / stride;
            if steps == 0 {
                continue;
            }
            grips += 1;
            let pred = predict(e, s, steps)?;
            if pred.len() != steps {
                return Err(crate::error::DynamicsError::Config(format!(
                    "the predictor gave {} frames for {steps} steps",
                    pred.len()
                )));
            }
            type FrameScores = ([f64; 3], [f64; 2], [f64; 3], [f64; 2]);
            let scores: Vec<Result<FrameScores>> = pred
                .par_iter()
                .enumerate()
                .map_init(EmdWorkspace::new, |work, (k, p)| {
                    let truth = ep.object_at(s + (k + 1) * stride);
                    let mut score = |p: &[[f32; 3]]| -> Result<([f64; 3], [f64; 2])> {
                        let (scores, parts) = work.scores_with_hd_parts(p, truth)?;
                        Ok((scores.to_array(), parts))
                    };
                    let (m, m_parts) = score(p)?;
                    let (st, st_parts) = score(ep.object_at(s))?;
                    Ok((m, m_parts, st, st_parts))
                })
                .collect();
            for (k, sc) in scores.into_iter().enumerate() {
                let (model_score, model_parts, still_score, st_parts) = sc?;
                per_frame.push(((k + 1) * stride, model_score));
                if k + 1 == steps {
                    let (emd, still_emd) = (model_score[1], still_score[1]);
                    let sums = displacement_products(
                        ep.object_at(s),
                        &pred[k],
                        ep.object_at(s + steps * stride),
                    );
                    for (acc, v) in products.iter_mut().zip(sums) {
                        *acc += v;
                    }
                    let (gain, alignment) = gain_and_alignment(sums);
                    per_grip.push(GripScore {
                        episode: ep.name.clone(),
                        grip: g,
                        step: steps * stride,
                        emd,
                        still_emd,
                        explained: (still_emd > 0.0).then(|| 1.0 - emd / still_emd),
                        gain,
                        alignment,
                    });
                }
                for (acc, v) in still.iter_mut().zip(still_score) {
                    *acc += v;
                }
                for (acc, v) in parts.iter_mut().zip(model_parts) {
                    *acc += v;
                }
                for (acc, v) in still_parts.iter_mut().zip(st_parts) {
                    *acc += v;
                }
            }
            if examples.is_empty() {
                for k in [steps / 4, steps / 2, 3 * steps / 4, steps] {
                    let k = k.max(1);
                    examples.push(Example {
                        episode: ep.name.clone(),
                        grip: g,
                        step: k * stride,
                        predicted: pred[k - 1].clone(),
                        observed: ep.object_at(s + k * stride).to_vec(),
                    });
                }
            }
        }
        hook(done + 1);
    }
    let n = per_frame.len().max(1) as f64;
    let mean = |i: usize| per_frame.iter().map(|(_, v)| v[i]).sum::<f64>() / n;
    let std = |i: usize, m: f64| {
        (per_frame
            .iter()
            .map(|(_, v)| (v[i] - m).powi(2))
            .sum::<f64>()
            / n)
            .sqrt()
    };
    let (cd, emd, hd) = (mean(0), mean(1), mean(2));
    let longest = per_frame.iter().map(|(k, _)| *k).max().unwrap_or(0);
    let mut horizon: Vec<HorizonRow> = (1..=longest)
        .map(|step| HorizonRow {
            step,
            cd: 0.0,
            emd: 0.0,
            hd: 0.0,
            count: 0,
        })
        .collect();
    for (k, v) in &per_frame {
        let row = &mut horizon[k - 1];
        row.cd += v[0];
        row.emd += v[1];
        row.hd += v[2];
        row.count += 1;
    }
    // With a time_step above 1 only every time_step-th frame is predicted.
    horizon.retain(|row| row.count > 0);
    for row in &mut horizon {
        let c = row.count.max(1) as f64;
        row.cd /= c;
        row.emd /= c;
        row.hd /= c;
    }
    let (moved, still_moved) = per_grip
        .iter()
        .fold((0.0, 0.0), |(a, b), g| (a + g.emd, b + g.still_emd));
    let motion_explained = if still_moved > 0.0 {
        1.0 - moved / still_moved
    } else {
        0.0
    };
    let mut shares: Vec<f64> = per_grip.iter().filter_map(|g| g.explained).collect();
    shares.sort_by(f64::total_cmp);
    let motion_explained_median = match shares.len() {
        0 => 0.0,
        n if n % 2 == 1 => shares[n / 2],
        n => 0.5 * (shares[n / 2 - 1] + shares[n / 2]),
    };
    let (motion_gain, motion_alignment) = gain_and_alignment(products);
    Ok(EvalReport {
        cd,
        emd,
        hd,
        cd_std: std(0, cd),
        emd_std: std(1, emd),
        hd_std: std(2, hd),
        hd_parts: parts.map(|v| v / n),
        frames: per_frame.len(),
        episodes: episodes.len(),
        grips,
        spacing: data.spacing,
        still: still.map(|v| v / n),
        still_hd_parts: still_parts.map(|v| v / n),
        horizon,
        motion_explained,
        motion_explained_median,
        motion_gain: motion_gain.unwrap_or(0.0),
        motion_alignment: motion_alignment.unwrap_or(0.0),
        per_grip,
        examples,
    })
}

//! The network's forward and backward passes written out on host buffers, for training and
//! planning.
//!
//! This computes the same function as [`DynamicsModel::rollout`] and its gradient, without the
//! autodiff graph. What that saves:
//! - `gemm` writes straight into reused buffers;
//! - a bias add and ReLU take one pass over a layer's output;
//! - the edges are sorted by receiver, so gathering a message, its ReLU and its sum into the
//!   receiver take one pass, and the backward pass needs no scatter.
//!
//! A rollout's gradient reaches the weights, and also the positions of the predicted states
//! that later steps start from. A planner, which needs only the inputs' gradients, keeps a
//! lighter tape ([`Taping::Inputs`]).
//!
//! Tests hold it to burn's predictions and gradients. Configurations it does not cover (the rigid
//! head) fall back to the autodiff path; see [`supports`].

use rayon::prelude::*;

use crate::config::{GnnConfig, Normalization};
use crate::graph::{build_relations, Relations};
use crate::model::DynamicsModel;

use kernels::{
    buffer, chain_forward, chain_forward_masks, object_rows_forward, recycle, relation_terms,
    split_rows, Link,
};
use relations::{message_nodes, message_sums, span, Edges};

/// Rows one pass of a chain of layers takes at a time, so that its activations stay in the
/// core's cache from one layer to the next.
const CHUNK: usize = 128;
/// Row ranges whose weight gradients are summed apart and then in order, so that the sums do
/// not depend on the number of threads.
const GROUPS: usize = 8;
/// Rows handled by one task of an element-wise pass.
const ROWS_PER_TASK: usize = 256;

/// Whether this path computes `config`'s network.
pub fn supports(config: &GnnConfig) -> bool {
    !config.rigid_head
}

/// Defines `$name`, which runs the `#[inline(always)]` function `$body` compiled for AVX2 and
/// FMA where the processor has them, and for the baseline elsewhere. Neither build contracts a
/// multiply and an add into one rounding, so both give the same bits.
macro_rules! two_builds {
    ($(#[$m:meta])* $vis:vis fn $name:ident => $body:ident ( $($a:ident : $t:ty),* $(,)? )) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name($($a: $t),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn wide($($a: $t),*) {
                    $body($($a),*)
                }
                if robocraft_geom::cpu::has_avx2_fma() {
                    // SAFETY: the processor has the features `wide` is compiled for.
                    return unsafe { wide($($a),*) };
                }
            }
            $body($($a),*)
        }
    };
}

mod backward;
mod kernels;
mod relations;
mod rollout;
mod weights;

pub(crate) use rollout::host_points;
pub use rollout::{loss_and_gradients, RolloutInputGrads, RolloutTape};
pub use weights::{burn_params, HostGnn, HostLinear};

/// What a step keeps for a backward pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Taping {
    /// Nothing: a forward-only prediction.
    Nothing,
    /// Enough for the gradients of the inputs, not the weights' (a planner's): of the
    /// relation encoder, whose activations are most of a tape, only where its ReLUs passed.
    Inputs,
    /// Enough for every gradient (training).
    Weights,
}

/// What one step's backward pass needs from its forward pass.
#[derive(Clone, Debug, Default)]
pub struct StepTape {
    b: usize,
    n: usize,
    v: usize,
    /// Kept for [`Taping::Inputs`]: no weight gradients can be taken.
    inputs_only: bool,
    /// No graph had contact and the gate held everything still: no network ran.
    skipped: bool,
    positions: Vec<[f32; 3]>,
    edges: Edges,
    node_in: Vec<f32>,
    /// The node encoder's layer outputs.
    node_act: Vec<Vec<f32>>,
    rel_in: Vec<f32>,
    /// The relation encoder's layer outputs, then the relation codes ([`Taping::Weights`]).
    rel_act: Vec<Vec<f32>>,
    /// Where the relation encoder's ReLUs passed, a bit an element ([`Taping::Inputs`]).
    rel_masks: Vec<Vec<u8>>,
    /// Per propagation step: which messages passed their ReLU (one byte an element), the
    /// aggregated messages (only for weight gradients), the effects out (the next step's
    /// effects in).
    passed: Vec<Vec<u8>>,
    aggregates: Vec<Vec<f32>>,
    effect_out: Vec<Vec<f32>>,
    /// The predictor's input (the object rows of the last effects), then its layer outputs.
    pred_act: Vec<Vec<f32>>,
    /// Whether each motion component was inside the bound (its gradient passes).
    inside: Vec<bool>,
    gate: Vec<f32>,
}

impl Drop for StepTape {
    fn drop(&mut self) {
        recycle(
            [
                std::mem::take(&mut self.node_in),
                std::mem::take(&mut self.rel_in),
            ]
            .into_iter()
            .chain(self.node_act.drain(..))
            .chain(self.rel_act.drain(..))
            .chain(self.aggregates.drain(..))
            .chain(self.effect_out.drain(..))
            .chain(self.pred_act.drain(..)),
        );
    }
}

impl StepTape {
    /// The relations the step used.
    pub fn relation_count(&self) -> usize {
        self.edges.len()
    }

    /// Bytes of the tape's arrays (their lengths: a buffer from the pool may hold more).
    pub fn bytes(&self) -> usize {
        fn held<T>(v: &[Vec<T>]) -> usize {
            v.iter().map(|x| x.len() * std::mem::size_of::<T>()).sum()
        }
        let f = std::mem::size_of::<f32>();
        (self.node_in.len() + self.rel_in.len() + self.gate.len()) * f
            + held(&self.node_act)
            + held(&self.rel_act)
            + held(&self.rel_masks)
            + held(&self.passed)
            + held(&self.aggregates)
            + held(&self.effect_out)
            + held(&self.pred_act)
            + self.positions.len() * std::mem::size_of::<[f32; 3]>()
            + self.inside.len()
            + self.edges.bytes()
    }
}

/// Gradients of one step's inputs.
#[derive(Clone, Debug, Default)]
pub struct StepInputGrads {
    /// `[B·N, 3]`: of the object's positions.
    pub object: Vec<[f32; 3]>,
    /// `[B·V, 3·n_his]`: of the history.
    pub history: Vec<f32>,
    /// `[B·M, 3]`: of the tool's positions at the next frame (the graph's tool nodes).
    pub tool: Vec<[f32; 3]>,
}

/// A model on the host: weights, settings and statistics.
#[derive(Clone, Debug)]
pub struct DirectModel {
    /// Weights.
    pub weights: HostGnn,
    /// Graph and network settings.
    pub config: GnnConfig,
    /// Input and output scales.
    pub normalization: Normalization,
}

fn links(layers: &[HostLinear], last_relu: bool) -> Vec<Link<'_>> {
    let n = layers.len();
    layers
        .iter()
        .enumerate()
        .map(|(i, l)| (l, i + 1 < n || last_relu))
        .collect()
}

impl DirectModel {
    /// A host copy of `model`.
    ///
    /// # Panics
    /// If the model's config is not [`supports`]ed.
    pub fn from_model(model: &DynamicsModel) -> DirectModel {
        DirectModel {
            weights: HostGnn::from_gnn(&model.gnn),
            config: model.config.clone(),
            normalization: model.normalization.clone(),
        }
    }

    fn relation_links(&self) -> Vec<Link<'_>> {
        let w = &self.weights;
        let mut l = links(&w.relation_encoder, true);
        l.push((&w.relation_code, false));
        l
    }

    /// One step, as [`DynamicsModel::step`]: `object` `[B·N]`, `tool_next` `[B·M]` positions in
    /// m, `history` `[B·V, 3·n_his]`. Returns the next object positions and the tape.
    pub fn step(
        &self,
        b: usize,
        object: &[[f32; 3]],
        tool_next: &[[f32; 3]],
        history: &[f32],
    ) -> (Vec<[f32; 3]>, StepTape) {
        self.step_taping(b, object, tool_next, history, Taping::Weights)
    }

    /// [`step`](Self::step), keeping what `taping` asks for.
    pub fn step_taping(
        &self,
        b: usize,
        object: &[[f32; 3]],
        tool_next: &[[f32; 3]],
        history: &[f32],
        taping: Taping,
    ) -> (Vec<[f32; 3]>, StepTape) {
        let cfg = &self.config;
        let w = &self.weights;
        let h = cfg.hidden;
        let n = object.len() / b;
        let m = tool_next.len() / b;
        let v = n + m;
        let rows = b * v;
        let his = 3 * cfg.n_his;
        assert_eq!(history.len(), rows * his, "history must be [B·V, 3·n_his]");

        let mut relations = Relations::default();
        for g in 0..b {
            build_relations(
                cfg,
                &object[g * n..(g + 1) * n],
                &tool_next[g * m..(g + 1) * m],
                g * v,
                &mut relations,
            );
        }
        let mut tape = StepTape::default();
        (tape.b, tape.n, tape.v) = (b, n, v);
        tape.inputs_only = taping != Taping::Weights;
        if cfg.gate_without_contact && !relations.contact.iter().any(|&c| c) {
            tape.skipped = true;
            return (object.to_vec(), tape);
        }
        let edges = Edges::new(&relations, rows);
        let mut positions = Vec::with_capacity(rows);
        for g in 0..b {
            positions.extend_from_slice(&object[g * n..(g + 1) * n]);
            positions.extend_from_slice(&tool_next[g * m..(g + 1) * m]);
        }

        // Node inputs: [object, tool, floor proximity, history].
        let ni = cfg.node_inputs();
        let mut node_in = buffer(rows * ni);
        for (r, row) in node_in.chunks_exact_mut(ni).enumerate() {
            let tool = r % v >= n;
            row[0] = f32::from(u8::from(!tool));
            row[1] = f32::from(u8::from(tool));
            row[2] = (1.0 - positions[r][2] / cfg.neighbor_radius).clamp(0.0, 1.0);
            row[3..].copy_from_slice(&history[r * his..(r + 1) * his]);
        }
        let node_act = chain_forward(&links(&w.node_encoder, true), &node_in, rows);
        let particle = node_act.last().expect("node encoder layers");

        // Relation inputs: [kind flags, offset / radius, its length].
        let e = edges.len();
        let mut rel_in = buffer(e * 6);
        rel_in
            .par_chunks_mut(6 * ROWS_PER_TASK)
            .enumerate()
            .for_each(|(c, chunk)| {
                for (j, row) in chunk.chunks_exact_mut(6).enumerate() {
                    let k = c * ROWS_PER_TASK + j;
                    let (r, s) = (edges.receivers[k] as usize, edges.senders[k] as usize);
                    let kind = edges.kinds[k] as usize;
                    row[0] = f32::from(u8::from(kind == 0));
                    row[1] = f32::from(u8::from(kind == 1));
                    let mut len2 = 0.0f32;
                    for a in 0..3 {
                        let d = (positions[r][a] - positions[s][a]) / cfg.neighbor_radius;
                        row[2 + a] = d;
                        len2 += d * d;
                    }
                    row[5] = (len2 + 1e-12).sqrt();
                }
            });
        let (rel_act, rel_masks, code) = if taping == Taping::Weights {
            let mut acts = chain_forward(&self.relation_links(), &rel_in, e);
            let code = acts.pop().expect("relation code");
            (acts, Vec::new(), code)
        } else {
            let keep = taping == Taping::Inputs;
            let (masks, code) = chain_forward_masks(&self.relation_links(), &rel_in, e, keep);
            (Vec::new(), masks, code)
        };
        let particle_code = chain_forward(&[(&w.particle_code, false)], particle, rows)
            .pop()
            .expect("one layer");

        let cuts = Edges::node_cuts(rows);
        let edge_cuts: Vec<usize> = cuts.iter().map(|&c| edges.receiver_start[c]).collect();
        for p in 0..cfg.pstep {
            let effect = if p == 0 {
                particle
            } else {
                &tape.effect_out[p - 1]
            };
            let rs = relation_terms(&w.relation_effects, effect, b, n, v);
            let mut aggregate = buffer(rows * h);
            aggregate.fill(0.0);
            // A forward-only pass keeps no record of the ReLUs: no backward pass reads it.
            let passed = if taping == Taping::Nothing {
                split_rows(&mut aggregate, h, &cuts)
                    .into_par_iter()
                    .enumerate()
                    .for_each(|(c, agg)| message_sums(span(&edges, &cuts, c, h), &rs, &code, agg));
                Vec::new()
            } else {
                let mut passed = vec![0u8; e * h];
                split_rows(&mut passed, h, &edge_cuts)
                    .into_par_iter()
                    .zip(split_rows(&mut aggregate, h, &cuts))
                    .enumerate()
                    .for_each(|(c, (passed, agg))| {
                        message_nodes(span(&edges, &cuts, c, h), &rs, &code, passed, agg)
                    });
                passed
            };
            let mut next = object_rows_forward(&w.particle_effect, &aggregate, b, n, v);
            next.par_chunks_mut(h * ROWS_PER_TASK)
                .zip(particle_code.par_chunks(h * ROWS_PER_TASK))
                .for_each(|(y, p)| {
                    y.iter_mut()
                        .zip(p)
                        .for_each(|(y, p)| *y = (*y + p).max(0.0))
                });
            recycle([rs]);
            tape.passed.push(passed);
            if taping == Taping::Weights {
                tape.aggregates.push(aggregate);
            } else {
                recycle([aggregate]);
            }
            tape.effect_out.push(next);
        }

        // The predictor on the object rows.
        let effect = tape.effect_out.last().unwrap_or(particle);
        let mut object_effect = Vec::with_capacity(b * n * h);
        for g in 0..b {
            object_effect.extend_from_slice(&effect[g * v * h..(g * v + n) * h]);
        }
        let pred = chain_forward(&links(&w.predictor, false), &object_effect, b * n);
        let raw = pred.last().expect("predictor output");
        let norm = &self.normalization;
        let bound = cfg.motion_bound;
        tape.gate = relations
            .contact
            .iter()
            .map(|&c| {
                if cfg.gate_without_contact && !c {
                    0.0
                } else {
                    1.0
                }
            })
            .collect();
        let mut inside = vec![false; b * n * 3];
        let mut next = object.to_vec();
        for (i, p) in next.iter_mut().enumerate() {
            for a in 0..3 {
                let motion = raw[i * 3 + a] * norm.displacement_std[a] + norm.displacement_mean[a];
                inside[i * 3 + a] = (-bound..=bound).contains(&motion);
                p[a] += motion.clamp(-bound, bound) * tape.gate[i / n];
            }
        }
        let mut pred_act = vec![object_effect];
        pred_act.extend(pred);
        tape.edges = edges;
        tape.positions = positions;
        tape.node_in = node_in;
        tape.node_act = node_act;
        tape.rel_in = rel_in;
        tape.rel_act = rel_act;
        if taping == Taping::Weights {
            tape.rel_act.push(code);
        } else {
            recycle([code]);
        }
        tape.rel_masks = rel_masks;
        tape.pred_act = pred_act;
        tape.inside = inside;
        (next, tape)
    }
}

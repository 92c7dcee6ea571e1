//! Rollouts of many steps, their backward passes, and the glue to burn's tensors.

use burn::optim::GradientsParams;
use burn::prelude::*;
use rayon::prelude::*;

use super::{DirectModel, HostGnn, StepTape, Taping};
use crate::frame::GripFrame;
use crate::model::DynamicsModel;

/// A rollout's predictions and what its backward pass needs.
#[derive(Clone, Debug)]
pub struct RolloutTape {
    b: usize,
    n: usize,
    m: usize,
    steps: Vec<StepTape>,
    /// Per step: which states fed each object-history slot (`j`: `(newer, older)`).
    history_states: Vec<Vec<(usize, usize)>>,
    /// The predicted states, `[B·N]` each.
    pub predictions: Vec<Vec<[f32; 3]>>,
    /// A grip-frame model's turns, with the world inputs the backward pass needs.
    turn: Option<Turned>,
    /// A model of several views: the views and the rollout of all of them, whose mean the
    /// predictions are.
    viewed: Option<Box<Viewed>>,
}

/// What a rollout of several views ran: the views' maps of (x, y) and their rollout, view by
/// view, each view's graphs in the caller's order.
#[derive(Clone, Debug)]
struct Viewed {
    views: Vec<[f32; 4]>,
    inner: RolloutTape,
}

/// `p` under the view `v` (x, y mapped, z kept).
fn view_point(v: &[f32; 4], p: [f32; 3]) -> [f32; 3] {
    [v[0] * p[0] + v[1] * p[1], v[2] * p[0] + v[3] * p[1], p[2]]
}

/// `p` under the inverse of the view `v`, which is orthogonal: its transpose.
fn unview_point(v: &[f32; 4], p: [f32; 3]) -> [f32; 3] {
    [v[0] * p[0] + v[2] * p[1], v[1] * p[0] + v[3] * p[1], p[2]]
}

/// `points` under each view in turn, one run after another.
fn view_runs(points: &[[f32; 3]], views: &[[f32; 4]]) -> Vec<[f32; 3]> {
    views
        .iter()
        .flat_map(|v| points.iter().map(move |&p| view_point(v, p)))
        .collect()
}

/// The views' runs of `points` (as [`view_runs`] lays them out) each taken back by its view's
/// inverse, summed point by point and times `scale`.
fn unview_sum(points: &[[f32; 3]], views: &[[f32; 4]], scale: f32) -> Vec<[f32; 3]> {
    let len = points.len() / views.len().max(1);
    (0..len)
        .map(|i| {
            let mut acc = [0.0f32; 3];
            for (j, v) in views.iter().enumerate() {
                let q = unview_point(v, points[j * len + i]);
                for a in 0..3 {
                    acc[a] += q[a];
                }
            }
            acc.map(|x| x * scale)
        })
        .collect()
}

/// What a grip-frame rollout turned: each graph's frame and the inputs in the world.
#[derive(Clone, Debug)]
struct Turned {
    frames: Vec<GripFrame>,
    past: Vec<[f32; 3]>,
    tool: Vec<[f32; 3]>,
}

/// Each graph's grip frame, from its tool particles' first frame (`tool` `[B, frames, M]`);
/// the identity turn where the fingers' centroids coincide.
fn graph_frames(b: usize, tool: &[[f32; 3]], frames: usize, per_finger: usize) -> Vec<GripFrame> {
    let m = tool.len() / (b * frames).max(1);
    (0..b)
        .map(|g| {
            let first = &tool[g * frames * m..(g * frames + 1) * m];
            GripFrame::of_tool(first, per_finger).unwrap_or_else(GripFrame::identity)
        })
        .collect()
}

/// `points`, `B` equal runs of them, each turned by its graph's `turn`.
fn turn_runs(
    points: &[[f32; 3]],
    frames: &[GripFrame],
    turn: impl Fn(&GripFrame, [f32; 3]) -> [f32; 3],
) -> Vec<[f32; 3]> {
    let run = points.len() / frames.len().max(1);
    points
        .iter()
        .enumerate()
        .map(|(i, &p)| turn(&frames[i / run], p))
        .collect()
}

/// `Σ ⟨g, ẑ × (p − c)⟩` over a graph's points: how a loss with gradient `g` changes as the
/// points `p` turn about the vertical through `c`.
fn turning(points: &[[f32; 3]], grads: &[[f32; 3]], c: [f32; 3]) -> f64 {
    points
        .iter()
        .zip(grads)
        .map(|(p, g)| {
            f64::from(g[0]) * -f64::from(p[1] - c[1]) + f64::from(g[1]) * f64::from(p[0] - c[0])
        })
        .sum()
}

impl RolloutTape {
    /// Bytes of the steps' tapes ([`StepTape::bytes`]).
    pub fn bytes(&self) -> usize {
        self.steps.iter().map(StepTape::bytes).sum::<usize>()
            + self.viewed.as_ref().map_or(0, |v| v.inner.bytes())
    }
}

impl DirectModel {
    /// Rolls out `steps` steps, as [`DynamicsModel::rollout`]: `object_past` `[B, n_his, N, 3]`
    /// and `tool` `[B, n_his + steps, M, 3]`, flattened.
    pub fn rollout(
        &self,
        b: usize,
        object_past: &[[f32; 3]],
        tool: &[[f32; 3]],
        steps: usize,
    ) -> RolloutTape {
        self.rollout_taping(b, object_past, tool, steps, Taping::Weights)
    }

    /// The states [`rollout`](Self::rollout) predicts, without keeping what a backward pass
    /// needs: each step's buffers are freed for the next.
    pub fn predict(
        &self,
        b: usize,
        object_past: &[[f32; 3]],
        tool: &[[f32; 3]],
        steps: usize,
    ) -> Vec<Vec<[f32; 3]>> {
        let his = self.config.n_his;
        if b < 2 * rayon::current_num_threads() {
            return self
                .rollout_taping(b, object_past, tool, steps, Taping::Nothing)
                .predictions;
        }
        // Graphs do not interact, and a batch's graphs are predicted as each alone (to the bit):
        // a thread carries whole graphs through every step, so each graph's buffers stay in its
        // core's cache and the threads never wait on one another within a step.
        let n = object_past.len() / (b * his);
        let m = tool.len() / (b * (his + steps));
        let alone: Vec<Vec<Vec<[f32; 3]>>> = (0..b)
            .into_par_iter()
            .map(|g| {
                let past = &object_past[g * his * n..(g + 1) * his * n];
                let frames = (his + steps) * m;
                let tool = &tool[g * frames..(g + 1) * frames];
                self.rollout_taping(1, past, tool, steps, Taping::Nothing)
                    .predictions
            })
            .collect();
        (0..steps)
            .map(|k| alone.iter().flat_map(|a| a[k].iter().copied()).collect())
            .collect()
    }

    /// [`rollout`](Self::rollout), keeping what `taping` asks for of each step: with
    /// [`Taping::Inputs`] (a planner's) the same predictions on about a quarter of the memory,
    /// and no weight gradients; with [`Taping::Nothing`] each step's buffers are freed for the
    /// next.
    ///
    /// A grip-frame model ([`GnnConfig::grip_frame`](crate::GnnConfig::grip_frame)) turns each
    /// graph into the frame of its tool's first frame, rolls out there, and turns the
    /// predictions back. A model of several views ([`GnnConfig::views`](crate::GnnConfig::views))
    /// rolls out every view of every graph in one batch and predicts their mean.
    pub fn rollout_taping(
        &self,
        b: usize,
        object_past: &[[f32; 3]],
        tool: &[[f32; 3]],
        steps: usize,
        taping: Taping,
    ) -> RolloutTape {
        // Most models have one view: no list to build for each rollout.
        if self.config.view_count() == 1 {
            return self.rollout_one_view(b, object_past, tool, steps, taping);
        }
        let views = self.config.views();
        let k = views.len();
        let inner = self.rollout_one_view(
            k * b,
            &view_runs(object_past, &views),
            &view_runs(tool, &views),
            steps,
            taping,
        );
        let scale = 1.0 / k as f32;
        let predictions = inner
            .predictions
            .iter()
            .map(|p| unview_sum(p, &views, scale))
            .collect();
        RolloutTape {
            b,
            n: inner.n,
            m: inner.m,
            steps: Vec::new(),
            history_states: Vec::new(),
            predictions,
            turn: None,
            viewed: Some(Box::new(Viewed { views, inner })),
        }
    }

    /// [`rollout_taping`](Self::rollout_taping) of the network's own view.
    fn rollout_one_view(
        &self,
        b: usize,
        object_past: &[[f32; 3]],
        tool: &[[f32; 3]],
        steps: usize,
        taping: Taping,
    ) -> RolloutTape {
        if !self.config.grip_frame {
            return self.rollout_in_frame(b, object_past, tool, steps, taping);
        }
        let frames = graph_frames(
            b,
            tool,
            self.config.n_his + steps,
            self.config.tool_points_per_finger(),
        );
        let past = turn_runs(object_past, &frames, GripFrame::to_grip);
        let turned_tool = turn_runs(tool, &frames, GripFrame::to_grip);
        let mut tape = self.rollout_in_frame(b, &past, &turned_tool, steps, taping);
        for p in &mut tape.predictions {
            *p = turn_runs(p, &frames, GripFrame::to_world);
        }
        // A backward pass needs the world inputs; a forward-only rollout keeps none.
        let keep = |v: &[[f32; 3]]| match taping {
            Taping::Nothing => Vec::new(),
            _ => v.to_vec(),
        };
        tape.turn = Some(Turned {
            frames,
            past: keep(object_past),
            tool: keep(tool),
        });
        tape
    }

    /// [`rollout_taping`](Self::rollout_taping) with the inputs as they are, in the network's
    /// own frame.
    fn rollout_in_frame(
        &self,
        b: usize,
        object_past: &[[f32; 3]],
        tool: &[[f32; 3]],
        steps: usize,
        taping: Taping,
    ) -> RolloutTape {
        let cfg = &self.config;
        let his = cfg.n_his;
        let n = object_past.len() / (b * his);
        let frames = his + steps;
        let m = tool.len() / (b * frames);
        assert_eq!(
            object_past.len(),
            b * his * n,
            "object_past must be [B, n_his, N, 3]"
        );
        assert_eq!(
            tool.len(),
            b * frames * m,
            "tool must cover n_his + steps frames"
        );
        let v = n + m;
        let tool_at = |g: usize, f: usize| &tool[(g * frames + f) * m..(g * frames + f + 1) * m];
        let mut states: Vec<Vec<[f32; 3]>> = (0..his)
            .map(|i| {
                (0..b)
                    .flat_map(|g| object_past[(g * his + i) * n..(g * his + i + 1) * n].to_vec())
                    .collect()
            })
            .collect();
        let norm = &self.normalization;
        let tool_scale = norm.tool_displacement_std.map(|s| 1.0 / s.max(1e-9));
        let object_scale = norm.displacement_std.map(|s| 1.0 / s.max(1e-9));
        let mut tape = RolloutTape {
            b,
            n,
            m,
            steps: Vec::with_capacity(steps),
            history_states: Vec::with_capacity(steps),
            predictions: Vec::with_capacity(steps),
            turn: None,
            viewed: None,
        };
        for k in 0..steps {
            let next = his + k;
            let current = states.len() - 1;
            let mut history = vec![0.0f32; b * v * 3 * his];
            let mut slots = Vec::new();
            if cfg.object_history {
                for j in 1..his {
                    slots.push((current + 1 - j, current - j));
                }
            }
            for g in 0..b {
                for i in 0..n {
                    let row = &mut history[(g * v + i) * 3 * his..(g * v + i + 1) * 3 * his];
                    for (j, &(newer, older)) in slots.iter().enumerate() {
                        for a in 0..3 {
                            row[3 * (j + 1) + a] = (states[newer][g * n + i][a]
                                - states[older][g * n + i][a])
                                * object_scale[a];
                        }
                    }
                }
                for t in 0..m {
                    let row =
                        &mut history[(g * v + n + t) * 3 * his..(g * v + n + t + 1) * 3 * his];
                    for j in 0..his {
                        let (a1, a0) = (tool_at(g, next - j)[t], tool_at(g, next - j - 1)[t]);
                        for a in 0..3 {
                            row[3 * j + a] = (a1[a] - a0[a]) * tool_scale[a];
                        }
                    }
                }
            }
            let tool_next: Vec<[f32; 3]> = (0..b).flat_map(|g| tool_at(g, next).to_vec()).collect();
            let (pred, step) = self.step_taping(b, &states[current], &tool_next, &history, taping);
            states.push(pred.clone());
            tape.predictions.push(pred);
            if taping != Taping::Nothing {
                tape.steps.push(step);
            }
            tape.history_states.push(slots);
        }
        tape
    }

    /// Backward of [`rollout`](Self::rollout): the weight gradients of a loss whose gradient
    /// with respect to prediction `k` is `g_predictions[k]` (`[B·N]`), through the later steps
    /// that start from it.
    ///
    /// # Panics
    /// If `tape` was not kept with [`Taping::Weights`].
    pub fn rollout_backward(&self, tape: &RolloutTape, g_predictions: &[Vec<[f32; 3]>]) -> HostGnn {
        let mut grads = self.weights.zeros_like();
        self.rollout_backward_into(tape, g_predictions, Some(&mut grads), false);
        grads
    }

    /// Backward of [`rollout`](Self::rollout) to its inputs only (no weight gradients, which a
    /// planner does not need): the gradients of the loss that
    /// [`rollout_backward`](Self::rollout_backward) describes with respect to `object_past` and
    /// `tool`, from a tape of [`Taping::Weights`] or, on less memory, [`Taping::Inputs`].
    pub fn rollout_input_gradients(
        &self,
        tape: &RolloutTape,
        g_predictions: &[Vec<[f32; 3]>],
    ) -> RolloutInputGrads {
        self.rollout_backward_into(tape, g_predictions, None, true)
    }

    /// The backward pass behind both: weight gradients into `grads` where given, the inputs'
    /// gradients where `want_inputs` (else empty).
    ///
    /// For a grip-frame rollout the gradients turn into the frames and back. The frame itself
    /// follows the tool, so the tool's gradient gains the part that turns the frame: the turn
    /// `∂/∂θ` of the rollout at a fixed frame is `J·P − ∂P/∂O·J·O − ∂P/∂T·J·T` (the rollout
    /// turns with its inputs, `J` the turn's generator), which reaches the tool's first frame
    /// through the fingers' centroids.
    fn rollout_backward_into(
        &self,
        tape: &RolloutTape,
        g_predictions: &[Vec<[f32; 3]>],
        grads: Option<&mut HostGnn>,
        want_inputs: bool,
    ) -> RolloutInputGrads {
        if let Some(viewed) = &tape.viewed {
            // The prediction is the mean of each view's taken back, so view j's own prediction
            // has the gradient of the mean under view j, over the number of views; an input's
            // gradient is the sum of its views' taken back.
            let views = &viewed.views;
            let scale = 1.0 / views.len() as f32;
            let g_views: Vec<Vec<[f32; 3]>> = g_predictions
                .iter()
                .map(|g| {
                    views
                        .iter()
                        .flat_map(|v| g.iter().map(move |&x| view_point(v, x).map(|y| y * scale)))
                        .collect()
                })
                .collect();
            let inner = self.rollout_backward_into(&viewed.inner, &g_views, grads, want_inputs);
            if !want_inputs {
                return inner;
            }
            return RolloutInputGrads {
                past: unview_sum(&inner.past, views, 1.0),
                tool: unview_sum(&inner.tool, views, 1.0),
            };
        }
        let Some(turn) = &tape.turn else {
            return self.backward_in_frame(tape, g_predictions, grads, want_inputs);
        };
        let frames = &turn.frames;
        let turned: Vec<Vec<[f32; 3]>> = g_predictions
            .iter()
            .map(|g| turn_runs(g, frames, GripFrame::vector_to_grip))
            .collect();
        let inner = self.backward_in_frame(tape, &turned, grads, want_inputs);
        if !want_inputs {
            return inner;
        }
        assert!(
            !turn.tool.is_empty(),
            "a grip-frame rollout's input gradients need a tape kept with Taping::Inputs or \
             Taping::Weights"
        );
        let past = turn_runs(&inner.past, frames, GripFrame::vector_to_world);
        let mut tool = turn_runs(&inner.tool, frames, GripFrame::vector_to_world);
        let (n, m) = (tape.n, tape.m);
        let his = self.config.n_his;
        let tool_frames = his + tape.steps.len();
        let per_finger = self.config.tool_points_per_finger();
        for (g, f) in frames.iter().enumerate() {
            if f.span <= 0.0 {
                continue; // the identity turn: no frame to follow
            }
            let c = f.centre;
            let (a, z) = (g * his * n, (g + 1) * his * n);
            let (ta, tz) = (g * tool_frames * m, (g + 1) * tool_frames * m);
            let mut d_theta = -turning(&turn.past[a..z], &past[a..z], c)
                - turning(&turn.tool[ta..tz], &tool[ta..tz], c);
            for (p, gp) in tape.predictions.iter().zip(g_predictions) {
                d_theta += turning(&p[g * n..(g + 1) * n], &gp[g * n..(g + 1) * n], c);
            }
            // θ = atan2(Δy, Δx) of Δ = finger 1's centroid less finger 0's, in the first frame:
            // ∂θ/∂Δ = (−sin, cos) / |Δ|, shared over each finger's points.
            let scale = d_theta / (f64::from(f.span) * per_finger as f64);
            let along = [-f64::from(f.sin) * scale, f64::from(f.cos) * scale];
            for (i, t) in tool[ta..ta + 2 * per_finger].iter_mut().enumerate() {
                let sign = if i < per_finger { -1.0 } else { 1.0 };
                t[0] += (sign * along[0]) as f32;
                t[1] += (sign * along[1]) as f32;
            }
        }
        RolloutInputGrads { past, tool }
    }

    /// [`rollout_backward_into`](Self::rollout_backward_into) in the network's own frame.
    fn backward_in_frame(
        &self,
        tape: &RolloutTape,
        g_predictions: &[Vec<[f32; 3]>],
        mut grads: Option<&mut HostGnn>,
        want_inputs: bool,
    ) -> RolloutInputGrads {
        let his = self.config.n_his;
        let steps = tape.steps.len();
        assert_eq!(
            g_predictions.len(),
            steps,
            "one gradient per predicted step (a rollout taped by `rollout`)"
        );
        let (b, n, m) = (tape.b, tape.n, tape.m);
        let frames = his + steps;
        // Gradients of the states; the first `his` are data and need none unless asked for.
        let mut g_states: Vec<Vec<[f32; 3]>> = vec![vec![[0.0; 3]; b * n]; his + steps];
        let mut g_tool = if want_inputs {
            vec![[0.0f32; 3]; b * frames * m]
        } else {
            Vec::new()
        };
        for (k, g) in g_predictions.iter().enumerate() {
            for (s, x) in g_states[his + k].iter_mut().zip(g) {
                for a in 0..3 {
                    s[a] += x[a];
                }
            }
        }
        let norm = &self.normalization;
        let object_scale = norm.displacement_std.map(|s| 1.0 / s.max(1e-9));
        let tool_scale = norm.tool_displacement_std.map(|s| 1.0 / s.max(1e-9));
        let v = n + m;
        let width = 3 * his;
        for k in (0..steps).rev() {
            let current = his + k - 1;
            let next = his + k;
            let g_next = std::mem::take(&mut g_states[next]);
            // Inputs matter only where they are predictions, or where the caller wants them.
            let inputs = want_inputs
                || current >= his
                || tape.history_states[k]
                    .iter()
                    .any(|&(newer, _)| newer >= his);
            let g = self.step_backward(&tape.steps[k], &g_next, grads.as_deref_mut(), inputs);
            if !inputs {
                continue;
            }
            for (s, x) in g_states[current].iter_mut().zip(&g.object) {
                for a in 0..3 {
                    s[a] += x[a];
                }
            }
            if g.history.is_empty() {
                continue;
            }
            for (j, &(newer, older)) in tape.history_states[k].iter().enumerate() {
                for gi in 0..b {
                    for i in 0..n {
                        let row = &g.history[(gi * v + i) * width..(gi * v + i + 1) * width];
                        for a in 0..3 {
                            let x = row[3 * (j + 1) + a] * object_scale[a];
                            g_states[newer][gi * n + i][a] += x;
                            g_states[older][gi * n + i][a] -= x;
                        }
                    }
                }
            }
            if !want_inputs {
                continue;
            }
            // The tool: its nodes' positions at `next`, and its displacements in the history
            // (slot `j` is frame `next - j` less frame `next - j - 1`).
            for gi in 0..b {
                let frame = |f: usize| (gi * frames + f) * m;
                for t in 0..m {
                    let gt = g.tool[gi * m + t];
                    let at = frame(next) + t;
                    g_tool[at].iter_mut().zip(gt).for_each(|(o, x)| *o += x);
                    let row = &g.history[(gi * v + n + t) * width..(gi * v + n + t + 1) * width];
                    for j in 0..his {
                        for a in 0..3 {
                            let x = row[3 * j + a] * tool_scale[a];
                            g_tool[frame(next - j) + t][a] += x;
                            g_tool[frame(next - j - 1) + t][a] -= x;
                        }
                    }
                }
            }
        }
        if !want_inputs {
            return RolloutInputGrads::default();
        }
        let mut past = Vec::with_capacity(b * his * n);
        for gi in 0..b {
            for state in &g_states[..his] {
                past.extend_from_slice(&state[gi * n..(gi + 1) * n]);
            }
        }
        RolloutInputGrads { past, tool: g_tool }
    }
}

/// Gradients of a rollout's inputs, laid out as [`DirectModel::rollout`] takes them.
#[derive(Clone, Debug, Default)]
pub struct RolloutInputGrads {
    /// `[B, n_his, N, 3]`: of `object_past`.
    pub past: Vec<[f32; 3]>,
    /// `[B, n_his + steps, M, 3]`: of `tool`.
    pub tool: Vec<[f32; 3]>,
}

/// Points of a `[.., K, 3]` tensor, in row-major order.
pub(crate) fn host_points<const D: usize>(t: &Tensor<D>) -> Vec<[f32; 3]> {
    let values: Vec<f32> = t.to_data().try_to_vec::<f32>().expect("float tensor");
    values.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// The loss of a training sample batch and its gradients, by the direct path: `model`'s
/// rollout of `past` `[B, n_his, N, 3]` and `tool` `[B, n_his + steps, M, 3]`, and the sum over
/// steps of `loss` against `targets[k]` `[B, N', 3]`. The losses themselves are burn's
/// ([`set_losses`](crate::loss::set_losses)), on the predictions as leaves.
pub fn loss_and_gradients(
    model: &DynamicsModel,
    past: &Tensor<4>,
    tool: &Tensor<4>,
    targets: &[Tensor<3>],
    loss: crate::config::LossKind,
    need_emd: bool,
) -> crate::error::Result<(f64, GradientsParams)> {
    let [b, _, n, _] = past.dims();
    let steps = targets.len();
    let direct = DirectModel::from_model(model);
    let tape = direct.rollout(b, &host_points(past), &host_points(tool), steps);
    let device = model.device();
    let predictions: Vec<Tensor<3>> = tape
        .predictions
        .iter()
        .map(|p| {
            let flat: Vec<f32> = p.iter().flatten().copied().collect();
            Tensor::<1>::from_floats(flat.as_slice(), &device)
                .reshape([b, n, 3])
                .require_grad()
        })
        .collect();
    let mut total = Tensor::<1>::zeros([1], &device);
    for (p, t) in predictions.iter().zip(targets) {
        total = total + crate::loss::set_losses(p.clone(), t.clone(), need_emd)?.combined(loss);
    }
    let value = f64::from(total.clone().into_scalar::<f32>());
    let grads = total.backward();
    let g_predictions: Vec<Vec<[f32; 3]>> = predictions
        .iter()
        .map(|p| {
            p.grad(&grads)
                .map_or_else(|| vec![[0.0; 3]; b * n], |g| host_points(&g))
        })
        .collect();
    let host = direct.rollout_backward(&tape, &g_predictions);
    Ok((value, host.to_gradients(&model.gnn)))
}

impl DirectModel {
    /// [`rollout`](Self::rollout) on tensors, as [`DynamicsModel::rollout`] returns its states
    /// (without gradients), for evaluation.
    pub fn rollout_tensors(
        &self,
        past: &Tensor<4>,
        tool: &Tensor<4>,
        steps: usize,
    ) -> Vec<Tensor<3>> {
        let [b, _, n, _] = past.dims();
        let device = past.device();
        self.predict(b, &host_points(past), &host_points(tool), steps)
            .iter()
            .map(|p| {
                let flat: Vec<f32> = p.iter().flatten().copied().collect();
                Tensor::<1>::from_floats(flat.as_slice(), &device).reshape([b, n, 3])
            })
            .collect()
    }
}

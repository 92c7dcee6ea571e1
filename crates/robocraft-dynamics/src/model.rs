//! The graph network (DPI-Net as RoboCraft configures it) and its autoregressive rollout.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;
use burn::tensor::IndexingUpdateOp;

use crate::config::{GnnConfig, Normalization};
use crate::graph::{build_relations, Relations};

/// Layers with ReLU between them (and after the last unless `last_relu` is false).
#[derive(Module, Debug)]
pub struct Mlp {
    /// The layers, input first.
    pub layers: Vec<Linear>,
}

impl Mlp {
    /// Layers of the given widths.
    pub fn new(widths: &[usize], device: &Device) -> Mlp {
        Mlp {
            layers: widths
                .windows(2)
                .map(|w| LinearConfig::new(w[0], w[1]).init(device))
                .collect(),
        }
    }

    /// Applies the layers.
    pub fn forward(&self, mut x: Tensor<2>, last_relu: bool) -> Tensor<2> {
        let n = self.layers.len();
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if i + 1 < n || last_relu {
                x = relu(x);
            }
        }
        x
    }
}

/// The network's weights.
///
/// The relation propagator of DPI-Net is one linear layer on the concatenation
/// `[relation code, receiver effect, sender effect]`; here it is split into three layers whose
/// sum is the same function, so the two effect terms are computed once per node and gathered to
/// the relations, and the relation-code term once per step rather than once per propagation.
#[derive(Module, Debug)]
pub struct Gnn {
    /// Node inputs to particle codes.
    pub node_encoder: Mlp,
    /// Relation inputs to relation codes.
    pub relation_encoder: Mlp,
    /// The relation propagator's term in the relation code.
    pub relation_code: Linear,
    /// Its term in the receiver's effect.
    pub relation_receiver: Linear,
    /// Its term in the sender's effect.
    pub relation_sender: Linear,
    /// The particle propagator's term in the particle code.
    pub particle_code: Linear,
    /// Its term in the aggregated relation effects.
    pub particle_effect: Linear,
    /// Effects to normalised motion.
    pub predictor: Mlp,
    /// Pooled effects to a rigid motion, when the config asks for it.
    pub rigid: Option<Mlp>,
}

impl Gnn {
    /// Fresh weights for `config` (PyTorch's default uniform initialisation).
    pub fn new(config: &GnnConfig, device: &Device) -> Gnn {
        let h = config.hidden;
        let plain = |i, o| LinearConfig::new(i, o).init(device);
        let unbiased = |i, o| LinearConfig::new(i, o).with_bias(false).init(device);
        let mut relation_widths = vec![config.edge_inputs()];
        let rh = config.relation_hidden();
        relation_widths.extend(std::iter::repeat_n(rh, config.relation_layers));
        Gnn {
            node_encoder: Mlp::new(&[config.node_inputs(), h, h, h], device),
            relation_encoder: Mlp::new(&relation_widths, device),
            relation_code: plain(rh, h),
            relation_receiver: unbiased(h, h),
            relation_sender: unbiased(h, h),
            particle_code: plain(h, h),
            particle_effect: unbiased(h, h),
            predictor: Mlp::new(&[h, h, h, 3], device),
            rigid: config.rigid_head.then(|| Mlp::new(&[h, h, h, 7], device)),
        }
    }

    /// The device the weights live on.
    pub fn device(&self) -> Device {
        self.particle_code.weight.val().device()
    }

    /// Fresh weights drawn from `seed` alone: PyTorch's default uniform ±1/√fan_in for every
    /// weight and bias. Burn's own generator is shared by the whole process, so two models
    /// initialised at once (threads, tests) would otherwise draw each other's numbers.
    pub fn seeded(config: &GnnConfig, device: &Device, seed: u64) -> Gnn {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut gnn = Gnn::new(config, device);
        let mut draw = |layer: &mut Linear| {
            let [fan_in, fan_out] = layer.weight.val().dims();
            let bound = 1.0 / (fan_in as f32).sqrt();
            let w: Vec<f32> = (0..fan_in * fan_out)
                .map(|_| rng.random_range(-bound..bound))
                .collect();
            layer.weight = burn::module::Param::from_tensor(
                Tensor::<1>::from_floats(w.as_slice(), device).reshape([fan_in, fan_out]),
            );
            if layer.bias.is_some() {
                let b: Vec<f32> = (0..fan_out)
                    .map(|_| rng.random_range(-bound..bound))
                    .collect();
                layer.bias = Some(burn::module::Param::from_tensor(Tensor::<1>::from_floats(
                    b.as_slice(),
                    device,
                )));
            }
        };
        let g = &mut gnn;
        for l in g.node_encoder.layers.iter_mut() {
            draw(l);
        }
        for l in g.relation_encoder.layers.iter_mut() {
            draw(l);
        }
        for l in [
            &mut g.relation_code,
            &mut g.relation_receiver,
            &mut g.relation_sender,
            &mut g.particle_code,
            &mut g.particle_effect,
        ] {
            draw(l);
        }
        for l in g.predictor.layers.iter_mut() {
            draw(l);
        }
        if let Some(rigid) = g.rigid.as_mut() {
            for l in rigid.layers.iter_mut() {
                draw(l);
            }
        }
        gnn
    }
}

/// A network with the settings and statistics it was trained with: what predicts.
#[derive(Clone, Debug)]
pub struct DynamicsModel {
    /// Weights.
    pub gnn: Gnn,
    /// Graph and network settings.
    pub config: GnnConfig,
    /// Input and output scales.
    pub normalization: Normalization,
}

/// One step's prediction and the relations it used.
#[derive(Clone, Debug)]
pub struct StepOutput {
    /// Object particles at the next step, `[B, N, 3]`, m.
    pub next: Tensor<3>,
    /// The relations built for this step.
    pub relations: Relations,
}

impl DynamicsModel {
    /// Wraps weights with their settings.
    pub fn new(gnn: Gnn, config: GnnConfig, normalization: Normalization) -> DynamicsModel {
        DynamicsModel {
            gnn,
            config,
            normalization,
        }
    }

    /// The device the weights live on.
    pub fn device(&self) -> Device {
        self.gnn.device()
    }

    /// The same model without gradient tracking, for evaluation.
    pub fn valid(&self) -> DynamicsModel {
        DynamicsModel {
            gnn: self.gnn.valid(),
            config: self.config.clone(),
            normalization: self.normalization.clone(),
        }
    }

    fn axis_tensor(&self, v: [f32; 3], device: &Device) -> Tensor<3> {
        Tensor::<1>::from_floats(v.as_slice(), device).reshape([1, 1, 3])
    }

    /// Predicts one step.
    ///
    /// `object` `[B, N, 3]` is the object now; `tool_next` `[B, M, 3]` the tool particles at the
    /// next step, where the fingers push to; `history` `[B, N + M, 3·n_his]` the normalised
    /// displacements of every node, slot 0 the step being predicted (zero for the object).
    /// Relations are built from the detached positions; gradients flow through the relations'
    /// offsets and the history to the positions and the tool. The inputs are taken in the
    /// network's own frame: a grip-frame model's [`rollout`](Self::rollout) turns them first.
    pub fn step(&self, object: Tensor<3>, tool_next: Tensor<3>, history: Tensor<3>) -> StepOutput {
        self.step_with(object, tool_next, history, None)
    }

    /// [`step`](Self::step) on given relations instead of ones built from the positions: the
    /// prediction is then a smooth function of the positions (for gradient checks, and for
    /// planners that hold the graph while they line-search).
    pub fn step_with(
        &self,
        object: Tensor<3>,
        tool_next: Tensor<3>,
        history: Tensor<3>,
        given: Option<&Relations>,
    ) -> StepOutput {
        let device = self.device();
        let config = &self.config;
        let [b, n, _] = object.dims();
        let [_, m, _] = tool_next.dims();
        let v = n + m;
        let h = config.hidden;

        let relations = match given {
            Some(r) => r.clone(),
            None => {
                let object_host = to_points(&object);
                let tool_host = to_points(&tool_next);
                let mut relations = Relations::default();
                for g in 0..b {
                    build_relations(
                        config,
                        &object_host[g * n..(g + 1) * n],
                        &tool_host[g * m..(g + 1) * m],
                        g * v,
                        &mut relations,
                    );
                }
                relations
            }
        };

        if config.gate_without_contact && !relations.contact.iter().any(|&c| c) {
            // Every graph's motion would be gated to zero: the same result without the network.
            return StepOutput {
                next: object,
                relations,
            };
        }

        let positions = Tensor::cat(vec![object.clone(), tool_next], 1).reshape([b * v, 3]);
        // Node inputs: [object, tool, floor proximity, history].
        let mut flags = vec![0.0f32; b * v * 2];
        for g in 0..b {
            for i in 0..v {
                flags[(g * v + i) * 2 + usize::from(i >= n)] = 1.0;
            }
        }
        let flags = Tensor::<1>::from_floats(flags.as_slice(), &device).reshape([b * v, 2]);
        let height = positions.clone().slice([0..b * v, 2..3]);
        let floor = height
            .div_scalar(config.neighbor_radius)
            .neg()
            .add_scalar(1.0)
            .clamp(0.0, 1.0);
        let history = history.reshape([b * v, 3 * config.n_his]);
        let node_inputs = Tensor::cat(vec![flags, floor, history], 1);
        let particle = self.gnn.node_encoder.forward(node_inputs, true);

        let e = relations.len();
        let mut effect = particle.clone();
        if e > 0 {
            let receivers = Tensor::<1, Int>::from_data(
                TensorData::new(relations.receivers.clone(), [e]),
                &device,
            );
            let senders = Tensor::<1, Int>::from_data(
                TensorData::new(relations.senders.clone(), [e]),
                &device,
            );
            let offset = (positions.clone().select(0, receivers.clone())
                - positions.select(0, senders.clone()))
            .div_scalar(config.neighbor_radius);
            let length = offset.clone().square().sum_dim(1).add_scalar(1e-12).sqrt();
            let mut kinds = vec![0.0f32; e * 2];
            for (i, k) in relations.kinds.iter().enumerate() {
                kinds[i * 2 + *k as usize] = 1.0;
            }
            let kinds = Tensor::<1>::from_floats(kinds.as_slice(), &device).reshape([e, 2]);
            let relation_inputs = Tensor::cat(vec![kinds, offset, length], 1);
            let code = self.gnn.relation_encoder.forward(relation_inputs, true);
            let code = self.gnn.relation_code.forward(code);
            let particle_code = self.gnn.particle_code.forward(particle);
            for _ in 0..config.pstep {
                let r = self
                    .gnn
                    .relation_receiver
                    .forward(effect.clone())
                    .select(0, receivers.clone());
                let s = self
                    .gnn
                    .relation_sender
                    .forward(effect.clone())
                    .select(0, senders.clone());
                // The fresh terms first, so the sums can reuse their buffers.
                let message = relu(r + s + code.clone());
                let aggregate = Tensor::<2>::zeros([b * v, h], &device).select_assign(
                    0,
                    receivers.clone(),
                    message,
                    IndexingUpdateOp::Add,
                );
                effect = relu(self.gnn.particle_effect.forward(aggregate) + particle_code.clone());
            }
        } else {
            let particle_code = self.gnn.particle_code.forward(particle);
            for _ in 0..config.pstep {
                effect = relu(particle_code.clone());
            }
        }

        let object_effect = effect.reshape([b, v, h]).slice([0..b, 0..n, 0..h]);
        let motion = self
            .gnn
            .predictor
            .forward(object_effect.clone().reshape([b * n, h]), false)
            .reshape([b, n, 3]);
        let norm = &self.normalization;
        let mut motion = motion.mul(self.axis_tensor(norm.displacement_std, &device))
            + self.axis_tensor(norm.displacement_mean, &device);
        if let Some(rigid) = &self.gnn.rigid {
            let pooled = object_effect.sum_dim(1).reshape([b, h]);
            let out = rigid.forward(pooled, false);
            motion = motion + self.rigid_motion(out, object.clone());
        }
        let bound = config.motion_bound;
        let mut motion = motion.clamp(-bound, bound);
        if config.gate_without_contact && relations.contact.iter().any(|c| !c) {
            let gate: Vec<f32> = relations
                .contact
                .iter()
                .map(|&c| f32::from(u8::from(c)))
                .collect();
            let gate = Tensor::<1>::from_floats(gate.as_slice(), &device).reshape([b, 1, 1]);
            motion = motion.mul(gate);
        }
        StepOutput {
            next: object + motion,
            relations,
        }
    }

    /// The displacement of every particle under the rigid motion `out` `[B, 7]` (a quaternion
    /// offset from identity and a normalised translation) about the object's centroid.
    fn rigid_motion(&self, out: Tensor<2>, object: Tensor<3>) -> Tensor<3> {
        let device = self.device();
        let [b, _, _] = object.dims();
        let identity = Tensor::<1>::from_floats([1.0f32, 0.0, 0.0, 0.0], &device).reshape([1, 4]);
        let q = out.clone().slice([0..b, 0..4]) + identity;
        let q = q
            .clone()
            .div(q.square().sum_dim(1).add_scalar(1e-12).sqrt());
        let c = |i: usize| q.clone().slice([0..b, i..i + 1]);
        let (w, x, y, z) = (c(0), c(1), c(2), c(3));
        let two = |t: Tensor<2>| t.mul_scalar(2.0);
        let one_minus = |t: Tensor<2>| t.mul_scalar(-2.0).add_scalar(1.0);
        // Transposed rotation, row-major: p_new = p · Rᵀ.
        let entries = vec![
            one_minus(y.clone().square() + z.clone().square()),
            two(x.clone() * y.clone() + w.clone() * z.clone()),
            two(x.clone() * z.clone() - w.clone() * y.clone()),
            two(x.clone() * y.clone() - w.clone() * z.clone()),
            one_minus(x.clone().square() + z.clone().square()),
            two(y.clone() * z.clone() + w.clone() * x.clone()),
            two(x.clone() * z.clone() + w.clone() * y.clone()),
            two(y.clone() * z.clone() - w.clone() * x.clone()),
            one_minus(x.clone().square() + y.clone().square()),
        ];
        let rotation_t = Tensor::cat(entries, 1).reshape([b, 3, 3]);
        let norm = &self.normalization;
        let translation = out
            .slice([0..b, 4..7])
            .reshape([b, 1, 3])
            .mul(self.axis_tensor(norm.displacement_std, &device))
            + self.axis_tensor(norm.displacement_mean, &device);
        let centre = object.clone().mean_dim(1); // [B, 1, 3]
        (object.clone() - centre.clone()).matmul(rotation_t) + centre + translation - object
    }

    /// Rolls the model out for `steps` steps.
    ///
    /// `object_past` `[B, n_his, N, 3]` holds the object's last `n_his` states, the current one
    /// last (only the current one is used unless `object_history` is on); `tool` `[B, n_his +
    /// steps, M, 3]` the tool particles from the same first frame to the last predicted one.
    /// Frames before a grip's start repeat its first frame. Returns the `steps` predicted
    /// states `[B, N, 3]` and the relations of each step.
    pub fn rollout(
        &self,
        object_past: Tensor<4>,
        tool: Tensor<4>,
        steps: usize,
    ) -> (Vec<Tensor<3>>, Vec<Relations>) {
        self.rollout_with(object_past, tool, steps, None)
    }

    /// [`rollout`](Self::rollout) on the given relations of each step (see
    /// [`step_with`](Self::step_with)).
    ///
    /// A grip-frame model turns each graph into the frame of its tool's first frame and the
    /// predictions back; the frame is a function of the tool particles, so gradients reach the
    /// tool through it too.
    pub fn rollout_with(
        &self,
        object_past: Tensor<4>,
        tool: Tensor<4>,
        steps: usize,
        given: Option<&[Relations]>,
    ) -> (Vec<Tensor<3>>, Vec<Relations>) {
        if !self.config.grip_frame {
            return self.rollout_in_frame(object_past, tool, steps, given);
        }
        let [b, his, n, _] = object_past.dims();
        let [_, frames, m, _] = tool.dims();
        let k = self.config.tool_points_per_finger();
        assert!(2 * k <= m, "a grip-frame model needs both fingers' points");
        let first = tool
            .clone()
            .slice([0..b, 0..1, 0..m, 0..2])
            .reshape([b, m, 2]);
        let c0 = first.clone().slice([0..b, 0..k, 0..2]).mean_dim(1);
        let c1 = first.slice([0..b, k..2 * k, 0..2]).mean_dim(1);
        let delta = c1.clone() - c0.clone();
        let len = delta.clone().square().sum_dim(2).add_scalar(1e-24).sqrt();
        // Fingers on one vertical give no direction: no turn, as `GripFrame::of_tool` falls back
        // to. Elsewhere `far` is 1 and the turn's values and gradients are the unit vector's.
        let far = len.clone().greater_elem(1e-9).float();
        let unit = delta / len;
        let turn = GraphTurn {
            centre: (c0 + c1).mul_scalar(0.5),
            cos: unit.clone().slice([0..b, 0..1, 0..1]) * far.clone()
                + far.clone().neg().add_scalar(1.0),
            sin: unit.slice([0..b, 0..1, 1..2]) * far,
        };
        let past = turn
            .to_grip(object_past.reshape([b, his * n, 3]))
            .reshape([b, his, n, 3]);
        let turned_tool = turn
            .to_grip(tool.reshape([b, frames * m, 3]))
            .reshape([b, frames, m, 3]);
        let (predictions, relations) = self.rollout_in_frame(past, turned_tool, steps, given);
        (
            predictions.into_iter().map(|p| turn.to_world(p)).collect(),
            relations,
        )
    }

    /// [`rollout_with`](Self::rollout_with) with the inputs as they are, in the network's own
    /// frame.
    fn rollout_in_frame(
        &self,
        object_past: Tensor<4>,
        tool: Tensor<4>,
        steps: usize,
        given: Option<&[Relations]>,
    ) -> (Vec<Tensor<3>>, Vec<Relations>) {
        let device = self.device();
        let [b, his, n, _] = object_past.dims();
        let [_, frames, m, _] = tool.dims();
        assert_eq!(his, self.config.n_his, "object_past must hold n_his states");
        assert!(
            frames >= his + steps,
            "tool must cover n_his + steps frames"
        );
        let tool_frame = |i: usize| {
            tool.clone()
                .slice([0..b, i..i + 1, 0..m, 0..3])
                .reshape([b, m, 3])
        };
        let mut states: Vec<Tensor<3>> = (0..his)
            .map(|i| {
                object_past
                    .clone()
                    .slice([0..b, i..i + 1, 0..n, 0..3])
                    .reshape([b, n, 3])
            })
            .collect();
        let tool_scale = self.axis_tensor(
            self.normalization
                .tool_displacement_std
                .map(|s| 1.0 / s.max(1e-9)),
            &device,
        );
        let object_scale = self.axis_tensor(
            self.normalization
                .displacement_std
                .map(|s| 1.0 / s.max(1e-9)),
            &device,
        );
        let mut predictions = Vec::with_capacity(steps);
        let mut relations = Vec::with_capacity(steps);
        for k in 0..steps {
            let next = his + k; // tool frame index of the state being predicted
            let tool_history: Vec<Tensor<3>> = (0..his)
                .map(|j| (tool_frame(next - j) - tool_frame(next - j - 1)).mul(tool_scale.clone()))
                .collect();
            let tool_history = Tensor::cat(tool_history, 2);
            let object_history = if self.config.object_history {
                let current = states.len() - 1;
                let mut slots = vec![Tensor::<3>::zeros([b, n, 3], &device)];
                for j in 1..his {
                    slots.push(
                        (states[current + 1 - j].clone() - states[current - j].clone())
                            .mul(object_scale.clone()),
                    );
                }
                Tensor::cat(slots, 2)
            } else {
                Tensor::<3>::zeros([b, n, 3 * his], &device)
            };
            let history = Tensor::cat(vec![object_history, tool_history], 1);
            let current = states.last().expect("n_his >= 1").clone();
            let out = self.step_with(current, tool_frame(next), history, given.map(|g| &g[k]));
            states.push(out.next.clone());
            predictions.push(out.next);
            relations.push(out.relations);
        }
        (predictions, relations)
    }
}

/// Each graph's turn into its grip frame ([`GripFrame`](crate::GripFrame) as tensors): `centre`
/// `[B, 1, 2]`, `cos` and `sin` `[B, 1, 1]`.
struct GraphTurn {
    centre: Tensor<3>,
    cos: Tensor<3>,
    sin: Tensor<3>,
}

impl GraphTurn {
    fn turn(&self, points: Tensor<3>, sign: f32) -> Tensor<3> {
        let [b, k, _] = points.dims();
        let xy = points.clone().slice([0..b, 0..k, 0..2]) - self.centre.clone();
        let x = xy.clone().slice([0..b, 0..k, 0..1]);
        let y = xy.slice([0..b, 0..k, 1..2]);
        let sin = self.sin.clone().mul_scalar(sign);
        let turned_x = x.clone() * self.cos.clone() + y.clone() * sin.clone();
        let turned_y = y * self.cos.clone() - x * sin;
        let turned = Tensor::cat(vec![turned_x, turned_y], 2) + self.centre.clone();
        Tensor::cat(vec![turned, points.slice([0..b, 0..k, 2..3])], 2)
    }

    /// World points `[B, K, 3]` in each graph's grip frame.
    fn to_grip(&self, points: Tensor<3>) -> Tensor<3> {
        self.turn(points, 1.0)
    }

    /// Points of each graph's grip frame in the world.
    fn to_world(&self, points: Tensor<3>) -> Tensor<3> {
        self.turn(points, -1.0)
    }
}

/// The rows of a `[B, K, 3]` tensor as points, read back from the device.
pub fn to_points(t: &Tensor<3>) -> Vec<[f32; 3]> {
    let data = t.to_data();
    let values: Vec<f32> = data.try_to_vec::<f32>().expect("float tensor");
    values.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// A `[B, K, 3]` tensor from `B` sets of `K` points.
pub fn from_points(sets: &[&[[f32; 3]]], device: &Device) -> Tensor<3> {
    let k = sets.first().map_or(0, |s| s.len());
    let flat: Vec<f32> = sets
        .iter()
        .flat_map(|s| {
            assert_eq!(s.len(), k, "point sets of one batch must be the same size");
            s.iter().flatten().copied()
        })
        .collect();
    Tensor::<1>::from_floats(flat.as_slice(), device).reshape([sets.len(), k, 3])
}

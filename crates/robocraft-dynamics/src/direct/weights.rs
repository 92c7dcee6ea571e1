//! The network's weights on the host, and their exchange with burn's modules.

use burn::module::{Param, ParamId};
use burn::nn::Linear;
use burn::optim::GradientsParams;
use burn::prelude::*;

use crate::model::Gnn;

/// One linear layer on the host: `y = x·w + b`. The weight is `[inputs, outputs]`, row-major,
/// as burn stores it.
#[derive(Clone, Debug)]
pub struct HostLinear {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// `[inputs, outputs]`, row-major.
    pub weight: Vec<f32>,
    /// `[outputs]`, if the layer has one.
    pub bias: Option<Vec<f32>>,
}

impl HostLinear {
    fn from_linear(layer: &Linear) -> HostLinear {
        let [inputs, outputs] = layer.weight.val().dims();
        let host = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().expect("f32 weights");
        HostLinear {
            inputs,
            outputs,
            weight: host(layer.weight.val()),
            bias: layer.bias.as_ref().map(|b| {
                b.val()
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32 weights")
            }),
        }
    }

    pub(super) fn zeros_like(&self) -> HostLinear {
        HostLinear {
            inputs: self.inputs,
            outputs: self.outputs,
            weight: vec![0.0; self.weight.len()],
            bias: self.bias.as_ref().map(|b| vec![0.0; b.len()]),
        }
    }

    fn register(&self, layer: &Linear, grads: &mut GradientsParams, device: &Device) {
        let t = Tensor::<1>::from_floats(self.weight.as_slice(), device)
            .reshape([self.inputs, self.outputs])
            .inner();
        grads.register(layer.weight.id, t);
        if let (Some(b), Some(p)) = (&self.bias, &layer.bias) {
            grads.register(p.id, Tensor::<1>::from_floats(b.as_slice(), device).inner());
        }
    }

    fn params(&self, layer: &Linear, out: &mut Vec<(ParamId, Vec<f32>)>) {
        out.push((layer.weight.id, self.weight.clone()));
        if let (Some(b), Some(p)) = (&self.bias, &layer.bias) {
            out.push((p.id, b.clone()));
        }
    }
}

/// The weights of a [`Gnn`] on the host, or gradients of the same shapes.
#[derive(Clone, Debug)]
pub struct HostGnn {
    /// Node encoder, input first.
    pub node_encoder: Vec<HostLinear>,
    /// Relation encoder, input first.
    pub relation_encoder: Vec<HostLinear>,
    /// The relation propagator's relation-code term.
    pub relation_code: HostLinear,
    /// Its receiver and sender terms side by side: `[hidden, 2·hidden]`.
    pub relation_effects: HostLinear,
    /// The particle propagator's particle-code term.
    pub particle_code: HostLinear,
    /// Its aggregated-effect term.
    pub particle_effect: HostLinear,
    /// Motion predictor, input first.
    pub predictor: Vec<HostLinear>,
}

fn side_by_side(a: &HostLinear, b: &HostLinear) -> HostLinear {
    let (i, o) = (a.inputs, a.outputs);
    let mut weight = Vec::with_capacity(i * 2 * o);
    for r in 0..i {
        weight.extend_from_slice(&a.weight[r * o..(r + 1) * o]);
        weight.extend_from_slice(&b.weight[r * o..(r + 1) * o]);
    }
    HostLinear {
        inputs: i,
        outputs: 2 * o,
        weight,
        bias: None,
    }
}

fn halves(ab: &HostLinear) -> (HostLinear, HostLinear) {
    let (i, o) = (ab.inputs, ab.outputs / 2);
    let mut a = Vec::with_capacity(i * o);
    let mut b = Vec::with_capacity(i * o);
    for r in 0..i {
        a.extend_from_slice(&ab.weight[r * 2 * o..r * 2 * o + o]);
        b.extend_from_slice(&ab.weight[r * 2 * o + o..(r + 1) * 2 * o]);
    }
    let make = |weight| HostLinear {
        inputs: i,
        outputs: o,
        weight,
        bias: None,
    };
    (make(a), make(b))
}

impl HostGnn {
    /// Copies the weights of `gnn`.
    ///
    /// # Panics
    /// If `gnn` has a rigid head (see [`supports`](super::supports)).
    pub fn from_gnn(gnn: &Gnn) -> HostGnn {
        assert!(gnn.rigid.is_none(), "the direct path has no rigid head");
        let all = |layers: &[Linear]| layers.iter().map(HostLinear::from_linear).collect();
        HostGnn {
            node_encoder: all(&gnn.node_encoder.layers),
            relation_encoder: all(&gnn.relation_encoder.layers),
            relation_code: HostLinear::from_linear(&gnn.relation_code),
            relation_effects: side_by_side(
                &HostLinear::from_linear(&gnn.relation_receiver),
                &HostLinear::from_linear(&gnn.relation_sender),
            ),
            particle_code: HostLinear::from_linear(&gnn.particle_code),
            particle_effect: HostLinear::from_linear(&gnn.particle_effect),
            predictor: all(&gnn.predictor.layers),
        }
    }

    /// The same shapes, all zero.
    pub fn zeros_like(&self) -> HostGnn {
        let all = |layers: &[HostLinear]| layers.iter().map(HostLinear::zeros_like).collect();
        HostGnn {
            node_encoder: all(&self.node_encoder),
            relation_encoder: all(&self.relation_encoder),
            relation_code: self.relation_code.zeros_like(),
            relation_effects: self.relation_effects.zeros_like(),
            particle_code: self.particle_code.zeros_like(),
            particle_effect: self.particle_effect.zeros_like(),
            predictor: all(&self.predictor),
        }
    }

    /// These values as gradients of `gnn`'s parameters, for burn's optimizers.
    pub fn to_gradients(&self, gnn: &Gnn) -> GradientsParams {
        let device = gnn.device();
        let mut grads = GradientsParams::new();
        let pairs = |host: &[HostLinear], layers: &[Linear], grads: &mut GradientsParams| {
            for (h, l) in host.iter().zip(layers) {
                h.register(l, grads, &device);
            }
        };
        pairs(&self.node_encoder, &gnn.node_encoder.layers, &mut grads);
        pairs(
            &self.relation_encoder,
            &gnn.relation_encoder.layers,
            &mut grads,
        );
        self.relation_code
            .register(&gnn.relation_code, &mut grads, &device);
        let (receiver, sender) = halves(&self.relation_effects);
        receiver.register(&gnn.relation_receiver, &mut grads, &device);
        sender.register(&gnn.relation_sender, &mut grads, &device);
        self.particle_code
            .register(&gnn.particle_code, &mut grads, &device);
        self.particle_effect
            .register(&gnn.particle_effect, &mut grads, &device);
        pairs(&self.predictor, &gnn.predictor.layers, &mut grads);
        grads
    }

    /// Every parameter of `gnn` with its value here, in a fixed order (for tests).
    pub fn params(&self, gnn: &Gnn) -> Vec<(ParamId, Vec<f32>)> {
        let mut out = Vec::new();
        let pairs = |host: &[HostLinear], layers: &[Linear], out: &mut Vec<_>| {
            for (h, l) in host.iter().zip(layers) {
                h.params(l, out);
            }
        };
        pairs(&self.node_encoder, &gnn.node_encoder.layers, &mut out);
        pairs(
            &self.relation_encoder,
            &gnn.relation_encoder.layers,
            &mut out,
        );
        self.relation_code.params(&gnn.relation_code, &mut out);
        let (receiver, sender) = halves(&self.relation_effects);
        receiver.params(&gnn.relation_receiver, &mut out);
        sender.params(&gnn.relation_sender, &mut out);
        self.particle_code.params(&gnn.particle_code, &mut out);
        self.particle_effect.params(&gnn.particle_effect, &mut out);
        pairs(&self.predictor, &gnn.predictor.layers, &mut out);
        out
    }
}

/// Ids and values of every parameter of `gnn` (or, with `grads`, their gradients; empty where
/// there is none), in [`HostGnn::params`]'s order (for tests).
pub fn burn_params(gnn: &Gnn, grads: Option<&GradientsParams>) -> Vec<(ParamId, Vec<f32>)> {
    fn values<const D: usize>(p: &Param<Tensor<D>>, grads: Option<&GradientsParams>) -> Vec<f32> {
        let data = match grads {
            Some(g) => g.get::<D>(p.id).map(|t| t.into_data()),
            None => Some(p.val().into_data()),
        };
        data.map_or_else(Vec::new, |d| d.try_to_vec::<f32>().expect("f32"))
    }
    let mut layers: Vec<&Linear> = Vec::new();
    layers.extend(gnn.node_encoder.layers.iter());
    layers.extend(gnn.relation_encoder.layers.iter());
    layers.extend([
        &gnn.relation_code,
        &gnn.relation_receiver,
        &gnn.relation_sender,
        &gnn.particle_code,
        &gnn.particle_effect,
    ]);
    layers.extend(gnn.predictor.layers.iter());
    let mut out = Vec::new();
    for l in layers {
        out.push((l.weight.id, values(&l.weight, grads)));
        if let Some(b) = &l.bias {
            out.push((b.id, values(b, grads)));
        }
    }
    out
}

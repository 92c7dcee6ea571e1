//! The network's forward and backward passes written out on host buffers, for training.
//!
//! This computes the same function as [`DynamicsModel::rollout`] and its gradient, without the
//! autodiff graph. What that saves:
//! - `gemm` writes straight into reused buffers;
//! - a bias add and ReLU take one pass over a layer's output;
//! - the edges are sorted by receiver, so gathering a message, its ReLU and its sum into the
//!   receiver take one pass, and the backward pass needs no scatter.
//!
//! A rollout's gradient reaches the weights, and also the positions of the predicted states
//! that later steps start from.
//!
//! Tests hold it to burn's predictions and gradients. Configurations it does not cover (the rigid
//! head) fall back to the autodiff path; see [`supports`].

use burn::module::{Param, ParamId};
use burn::nn::Linear;
use burn::optim::GradientsParams;
use burn::prelude::*;
use gemm::Parallelism;
use rayon::prelude::*;

use crate::config::{GnnConfig, Normalization};
use crate::graph::{build_relations, RelationKind, Relations};
use crate::model::{DynamicsModel, Gnn};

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

    fn zeros_like(&self) -> HostLinear {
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
    /// If `gnn` has a rigid head (see [`supports`]).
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

/// Buffers of dropped tapes. A step's large arrays come from here, already faulted in, and are
/// not zeroed: every caller of [`buffer`] overwrites all of its buffer.
static POOL: std::sync::Mutex<Vec<Vec<f32>>> = std::sync::Mutex::new(Vec::new());
/// Most buffers the pool keeps.
const POOL_BUFFERS: usize = 256;
/// Most elements the pool keeps in all (1 GiB of `f32`).
const POOL_ELEMENTS: usize = 1 << 28;

/// A buffer of `len` elements with unspecified (initialised) contents.
fn buffer(len: usize) -> Vec<f32> {
    let found = {
        let mut pool = POOL.lock().unwrap_or_else(|e| e.into_inner());
        let best = pool
            .iter()
            .enumerate()
            .filter(|(_, v)| v.capacity() >= len)
            .min_by_key(|(_, v)| v.capacity())
            .map(|(i, _)| i);
        best.map(|i| pool.swap_remove(i))
    };
    match found {
        Some(mut v) => {
            if v.len() >= len {
                v.truncate(len);
            } else {
                v.resize(len, 0.0);
            }
            v
        }
        None => vec![0.0; len],
    }
}

/// Returns buffers to the pool.
fn recycle(buffers: impl IntoIterator<Item = Vec<f32>>) {
    let mut pool = POOL.lock().unwrap_or_else(|e| e.into_inner());
    let mut held: usize = pool.iter().map(|v| v.capacity()).sum();
    for v in buffers {
        if pool.len() < POOL_BUFFERS
            && v.capacity() >= 1 << 14
            && held + v.capacity() <= POOL_ELEMENTS
        {
            held += v.capacity();
            pool.push(v);
        }
    }
}

/// `c (+)= op(a)·op(b)` on row-major matrices, on the calling thread: `a` is `[m, k]` (`[k, m]`
/// when `a_t`), `b` is `[k, n]` (`[n, k]` when `b_t`), `c` is `[m, n]`.
#[allow(clippy::too_many_arguments)]
fn matmul(
    m: usize,
    n: usize,
    k: usize,
    a: &[f32],
    a_t: bool,
    b: &[f32],
    b_t: bool,
    c: &mut [f32],
    accumulate: bool,
) {
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            c[..m * n].fill(0.0);
        }
        return;
    }
    let (a_rs, a_cs) = if a_t {
        (1, m as isize)
    } else {
        (k as isize, 1)
    };
    let (b_rs, b_cs) = if b_t {
        (1, k as isize)
    } else {
        (n as isize, 1)
    };
    // SAFETY: the assert above keeps every index the strides reach inside the slices, and `c`
    // does not alias `a` or `b` (it is borrowed mutably).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.as_ptr(),
            a_cs,
            a_rs,
            b.as_ptr(),
            b_cs,
            b_rs,
            1.0,
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

/// The first row of each of the [`GROUPS`] ranges of whole chunks, and `rows` last.
fn group_cuts(rows: usize) -> Vec<usize> {
    let chunks = rows.div_ceil(CHUNK);
    (0..=GROUPS)
        .map(|g| (chunks * g / GROUPS * CHUNK).min(rows))
        .collect()
}

/// Splits `rows` (of `width` columns) into consecutive pieces at the row boundaries `cuts`.
fn split_rows<'a>(mut rows: &'a mut [f32], width: usize, cuts: &[usize]) -> Vec<&'a mut [f32]> {
    let mut out = Vec::with_capacity(cuts.len().saturating_sub(1));
    for w in cuts.windows(2) {
        let (head, tail) = rows.split_at_mut((w[1] - w[0]) * width);
        out.push(head);
        rows = tail;
    }
    out
}

/// Per group, its piece of each of `arrays` (row widths `widths`).
fn group_pieces<'a>(
    arrays: &'a mut [Vec<f32>],
    widths: &[usize],
    cuts: &[usize],
) -> Vec<Vec<&'a mut [f32]>> {
    let mut pieces: Vec<Vec<&mut [f32]>> = (0..cuts.len() - 1).map(|_| Vec::new()).collect();
    for (a, &w) in arrays.iter_mut().zip(widths) {
        for (g, part) in split_rows(a, w, cuts).into_iter().enumerate() {
            pieces[g].push(part);
        }
    }
    pieces
}

/// A layer of a chain and whether ReLU follows it.
type Link<'a> = (&'a HostLinear, bool);

/// Defines `$name`, which runs the `#[inline(always)]` function `$body` compiled for AVX2 and
/// FMA where the processor has them, and for the baseline elsewhere. Neither build contracts a
/// multiply and an add into one rounding, so both give the same bits.
macro_rules! two_builds {
    ($(#[$m:meta])* fn $name:ident => $body:ident ( $($a:ident : $t:ty),* $(,)? )) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        fn $name($($a: $t),*) {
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

two_builds!(
    /// `y = x·w + b` (then ReLU) by rows, for a layer of few inputs.
    fn small_layer => small_layer_body(
        weight: &[f32], bias: Option<&[f32]>, ni: usize, no: usize, x: &[f32], y: &mut [f32],
        relu: bool,
    )
);
#[inline(always)]
fn small_layer_body(
    weight: &[f32],
    bias: Option<&[f32]>,
    ni: usize,
    no: usize,
    x: &[f32],
    y: &mut [f32],
    relu: bool,
) {
    for (y, x) in y.chunks_exact_mut(no).zip(x.chunks_exact(ni)) {
        match bias {
            Some(b) => y.copy_from_slice(b),
            None => y.fill(0.0),
        }
        for (i, &xi) in x.iter().enumerate() {
            let w = &weight[i * no..(i + 1) * no];
            y.iter_mut().zip(w).for_each(|(y, w)| *y += xi * w);
        }
        if relu {
            y.iter_mut().for_each(|y| *y = y.max(0.0));
        }
    }
}

two_builds!(
    /// Adds `bias` to every row of `y` and applies ReLU if asked.
    fn epilogue => epilogue_body(y: &mut [f32], width: usize, bias: Option<&[f32]>, relu: bool)
);
#[inline(always)]
fn epilogue_body(y: &mut [f32], width: usize, bias: Option<&[f32]>, relu: bool) {
    for row in y.chunks_exact_mut(width) {
        match (bias, relu) {
            (Some(b), true) => row
                .iter_mut()
                .zip(b)
                .for_each(|(y, b)| *y = (*y + b).max(0.0)),
            (Some(b), false) => row.iter_mut().zip(b).for_each(|(y, b)| *y += b),
            (None, true) => row.iter_mut().for_each(|y| *y = y.max(0.0)),
            (None, false) => {}
        }
    }
}

two_builds!(
    /// Zeroes `g` where the ReLU output `a` is zero (if given), then adds the column sums of `g`
    /// to `bias` (if given).
    fn mask_rows => mask_rows_body(
        g: &mut [f32], a: Option<&[f32]>, width: usize, bias: Option<&mut [f32]>,
    )
);
#[inline(always)]
fn mask_rows_body(g: &mut [f32], a: Option<&[f32]>, width: usize, bias: Option<&mut [f32]>) {
    if let Some(a) = a {
        g.iter_mut()
            .zip(a)
            .for_each(|(g, a)| *g = if *a > 0.0 { *g } else { 0.0 });
    }
    if let Some(bias) = bias {
        for row in g.chunks_exact(width) {
            bias.iter_mut().zip(row).for_each(|(b, g)| *b += g);
        }
    }
}

/// The nodes `start..end` of a pass over relations, and the hidden width.
#[derive(Clone, Copy)]
struct Span<'a> {
    edges: &'a Edges,
    start: usize,
    end: usize,
    h: usize,
}

fn span<'a>(edges: &'a Edges, cuts: &[usize], c: usize, h: usize) -> Span<'a> {
    Span {
        edges,
        start: cuts[c],
        end: cuts[c + 1],
        h,
    }
}

two_builds!(
    /// Messages into the nodes `start..end`: each received relation's `relu(receiver term +
    /// sender term + code)`, summed into the node's row of `agg`. `passed` gets which elements
    /// passed the ReLU. `passed` and `agg` start at the range's first relation and node.
    fn message_nodes => message_nodes_body(
        span: Span, rs: &[f32], code: &[f32],
        passed: &mut [u8], agg: &mut [f32],
    )
);
#[inline(always)]
fn message_nodes_body(span: Span, rs: &[f32], code: &[f32], passed: &mut [u8], agg: &mut [f32]) {
    let Span {
        edges,
        start,
        end,
        h,
    } = span;
    let first = edges.receiver_start[start];
    for node in start..end {
        let own = &rs[node * 2 * h..node * 2 * h + h];
        let sum = &mut agg[(node - start) * h..(node - start + 1) * h];
        for k in edges.received(node) {
            let s = edges.senders[k] as usize;
            let theirs = &rs[s * 2 * h + h..(s + 1) * 2 * h];
            let code = &code[k * h..(k + 1) * h];
            let mask = &mut passed[(k - first) * h..(k - first + 1) * h];
            for ((((x, m), o), t), c) in sum
                .iter_mut()
                .zip(mask.iter_mut())
                .zip(own)
                .zip(theirs)
                .zip(code)
            {
                let pre = o + t + c;
                *m = u8::from(pre > 0.0);
                *x += pre.max(0.0);
            }
        }
    }
}

two_builds!(
    /// Backward of [`message_nodes`] on the receivers' side: adds each relation's message
    /// gradient to its code's gradient `gc` (writes it there if `first`), and writes their sums,
    /// the receiver term's gradient, into the first half of each node's row of `grs`.
    fn receiver_nodes => receiver_nodes_body(
        span: Span, g_agg: &[f32], passed: &[u8],
        first: bool, gc: &mut [f32], grs: &mut [f32],
    )
);
#[inline(always)]
fn receiver_nodes_body(
    span: Span,
    g_agg: &[f32],
    passed: &[u8],
    first_pass: bool,
    gc: &mut [f32],
    grs: &mut [f32],
) {
    let Span {
        edges,
        start,
        end,
        h,
    } = span;
    let first = edges.receiver_start[start];
    for node in start..end {
        let ga = &g_agg[node * h..(node + 1) * h];
        let local = node - start;
        let own = &mut grs[local * 2 * h..local * 2 * h + h];
        own.fill(0.0);
        for k in edges.received(node) {
            let mask = &passed[k * h..(k + 1) * h];
            let gck = &mut gc[(k - first) * h..(k - first + 1) * h];
            let pairs = gck.iter_mut().zip(own.iter_mut()).zip(mask).zip(ga);
            if first_pass {
                for (((gc, o), m), g) in pairs {
                    let x = if *m != 0 { *g } else { 0.0 };
                    *gc = x;
                    *o += x;
                }
            } else {
                for (((gc, o), m), g) in pairs {
                    let x = if *m != 0 { *g } else { 0.0 };
                    *gc += x;
                    *o += x;
                }
            }
        }
    }
}

two_builds!(
    /// Backward of [`message_nodes`] on the senders' side: the sender term's gradient, into the
    /// second half of each node's row of `grs`.
    fn sender_nodes => sender_nodes_body(
        span: Span, g_agg: &[f32], passed: &[u8],
        grs: &mut [f32],
    )
);
#[inline(always)]
fn sender_nodes_body(span: Span, g_agg: &[f32], passed: &[u8], grs: &mut [f32]) {
    let Span {
        edges,
        start,
        end,
        h,
    } = span;
    for node in start..end {
        let local = node - start;
        let theirs = &mut grs[local * 2 * h + h..(local + 1) * 2 * h];
        theirs.fill(0.0);
        for &k in edges.sent(node) {
            let k = k as usize;
            let r = edges.receivers[k] as usize;
            let mask = &passed[k * h..(k + 1) * h];
            let ga = &g_agg[r * h..(r + 1) * h];
            for ((t, m), g) in theirs.iter_mut().zip(mask).zip(ga) {
                *t += if *m != 0 { *g } else { 0.0 };
            }
        }
    }
}

/// `y = x·w + b` (then ReLU) for `rows` rows, on the calling thread.
fn layer_forward(layer: &HostLinear, x: &[f32], rows: usize, relu: bool, y: &mut [f32]) {
    let (ni, no) = (layer.inputs, layer.outputs);
    let bias = layer.bias.as_deref();
    if ni <= 8 {
        // A few inputs (the relation encoder's six): a loop beats a product.
        small_layer(
            &layer.weight,
            bias,
            ni,
            no,
            &x[..rows * ni],
            &mut y[..rows * no],
            relu,
        );
    } else {
        matmul(rows, no, ni, x, false, &layer.weight, false, y, false);
        epilogue(&mut y[..rows * no], no, bias, relu);
    }
}

/// A chain of layers on `rows` rows of `x`: every layer's output, each chunk of rows carried
/// through all layers while it is in cache.
fn chain_forward(layers: &[Link], x: &[f32], rows: usize) -> Vec<Vec<f32>> {
    let widths: Vec<usize> = layers.iter().map(|(l, _)| l.outputs).collect();
    let mut acts: Vec<Vec<f32>> = widths.iter().map(|w| buffer(rows * w)).collect();
    let cuts = group_cuts(rows);
    let inputs = layers[0].0.inputs;
    group_pieces(&mut acts, &widths, &cuts)
        .into_par_iter()
        .enumerate()
        .for_each(|(g, mut outs)| {
            let start = cuts[g];
            let mut r = start;
            while r < cuts[g + 1] {
                let len = CHUNK.min(cuts[g + 1] - r);
                let local = r - start;
                for (i, &(layer, relu)) in layers.iter().enumerate() {
                    let (before, rest) = outs.split_at_mut(i);
                    let y = &mut rest[0][local * layer.outputs..(local + len) * layer.outputs];
                    let x = if i == 0 {
                        &x[r * inputs..(r + len) * inputs]
                    } else {
                        let w = layers[i - 1].0.outputs;
                        &before[i - 1][local * w..(local + len) * w]
                    };
                    layer_forward(layer, x, len, relu, y);
                }
                r += len;
            }
        });
    acts
}

/// Backward of [`chain_forward`]: `g_out` is the gradient of the last layer's output (before its
/// ReLU's mask). Adds the weight gradients to `grads` (none if it is empty: a planner needs only
/// the inputs') and returns the input's gradient if `want_input` (else an empty vector). `acts` are the forward outputs; one whose layer has no
/// ReLU may be empty, except as the next layer's input.
fn chain_backward(
    layers: &[Link],
    x: &[f32],
    acts: &[&[f32]],
    rows: usize,
    g_out: &[f32],
    grads: &mut [&mut HostLinear],
    want_input: bool,
) -> Vec<f32> {
    let inputs = layers[0].0.inputs;
    let widest = layers
        .iter()
        .map(|(l, _)| l.inputs.max(l.outputs))
        .max()
        .unwrap_or(0);
    let cuts = group_cuts(rows);
    let mut g_in = vec![if want_input {
        buffer(rows * inputs)
    } else {
        Vec::new()
    }];
    let in_pieces: Vec<Option<&mut [f32]>> = if want_input {
        group_pieces(&mut g_in, &[inputs], &cuts)
            .into_iter()
            .map(|mut v| v.pop())
            .collect()
    } else {
        (0..cuts.len() - 1).map(|_| None).collect()
    };
    let weights = !grads.is_empty();
    let partials: Vec<Vec<HostLinear>> = in_pieces
        .into_par_iter()
        .enumerate()
        .map(|(grp, mut g_in)| {
            let mut partial: Vec<HostLinear> = if weights {
                layers.iter().map(|(l, _)| l.zeros_like()).collect()
            } else {
                Vec::new()
            };
            let mut g = vec![0.0f32; CHUNK * widest];
            let mut dx = vec![0.0f32; CHUNK * widest];
            let start = cuts[grp];
            let mut r = start;
            while r < cuts[grp + 1] {
                let len = CHUNK.min(cuts[grp + 1] - r);
                let last = layers.last().expect("a layer").0.outputs;
                g[..len * last].copy_from_slice(&g_out[r * last..(r + len) * last]);
                for (i, &(layer, relu)) in layers.iter().enumerate().rev() {
                    let (ni, no) = (layer.inputs, layer.outputs);
                    let gs = &mut g[..len * no];
                    let a = relu.then(|| &acts[i][r * no..(r + len) * no]);
                    if let Some(p) = partial.get_mut(i) {
                        mask_rows(gs, a, no, p.bias.as_deref_mut());
                        let x = if i == 0 {
                            &x[r * inputs..(r + len) * inputs]
                        } else {
                            &acts[i - 1][r * ni..(r + len) * ni]
                        };
                        matmul(ni, no, len, x, true, gs, false, &mut p.weight, true);
                    } else {
                        mask_rows(gs, a, no, None);
                    }
                    if i > 0 || want_input {
                        matmul(len, ni, no, gs, false, &layer.weight, true, &mut dx, false);
                        std::mem::swap(&mut g, &mut dx);
                    }
                }
                if let Some(piece) = g_in.as_mut() {
                    let local = r - start;
                    piece[local * inputs..(local + len) * inputs]
                        .copy_from_slice(&g[..len * inputs]);
                }
                r += len;
            }
            partial
        })
        .collect();
    for partial in partials {
        for (grad, p) in grads.iter_mut().zip(&partial) {
            grad.weight
                .iter_mut()
                .zip(&p.weight)
                .for_each(|(a, b)| *a += b);
            if let (Some(a), Some(b)) = (grad.bias.as_mut(), p.bias.as_ref()) {
                a.iter_mut().zip(b).for_each(|(a, b)| *a += b);
            }
        }
    }
    g_in.pop().expect("one vector")
}

/// The one layer's gradient `pick` selects, as [`chain_backward`] takes it: none without `grads`.
fn one<'a>(
    grads: &'a mut Option<&mut HostGnn>,
    pick: impl FnOnce(&'a mut HostGnn) -> &'a mut HostLinear,
) -> Vec<&'a mut HostLinear> {
    grads.as_deref_mut().map(pick).into_iter().collect()
}

/// Zeroes `g` where the ReLU output `a` is zero (element-wise, in parallel).
fn relu_mask(g: &mut [f32], a: &[f32]) {
    g.par_chunks_mut(1 << 14)
        .zip(a.par_chunks(1 << 14))
        .for_each(|(g, a)| mask_rows(g, Some(a), a.len(), None));
}

/// Relations sorted by receiver, with both directions' adjacency.
#[derive(Clone, Debug, Default)]
struct Edges {
    receivers: Vec<u32>,
    senders: Vec<u32>,
    kinds: Vec<RelationKind>,
    /// Edges received by node `i`: `receiver_start[i] .. receiver_start[i + 1]`.
    receiver_start: Vec<usize>,
    /// Edges sent by node `i`: `by_sender[sender_start[i] .. sender_start[i + 1]]`.
    sender_start: Vec<usize>,
    by_sender: Vec<u32>,
}

impl Edges {
    fn new(relations: &Relations, nodes: usize) -> Edges {
        let e = relations.len();
        let count = |of: &[i64]| {
            let mut start = vec![0usize; nodes + 1];
            for &i in of {
                start[i as usize + 1] += 1;
            }
            for i in 0..nodes {
                start[i + 1] += start[i];
            }
            start
        };
        let receiver_start = count(&relations.receivers);
        let mut next = receiver_start.clone();
        let mut order = vec![0usize; e];
        for (k, &r) in relations.receivers.iter().enumerate() {
            order[next[r as usize]] = k;
            next[r as usize] += 1;
        }
        let receivers: Vec<u32> = order
            .iter()
            .map(|&k| relations.receivers[k] as u32)
            .collect();
        let senders: Vec<u32> = order.iter().map(|&k| relations.senders[k] as u32).collect();
        let kinds = order.iter().map(|&k| relations.kinds[k]).collect();
        let sender_start = count(&relations.senders);
        let mut next = sender_start.clone();
        let mut by_sender = vec![0u32; e];
        for (k, &s) in senders.iter().enumerate() {
            by_sender[next[s as usize]] = k as u32;
            next[s as usize] += 1;
        }
        Edges {
            receivers,
            senders,
            kinds,
            receiver_start,
            sender_start,
            by_sender,
        }
    }

    fn len(&self) -> usize {
        self.receivers.len()
    }

    /// Node ranges for the parallel passes over relations.
    fn node_cuts(nodes: usize) -> Vec<usize> {
        let mut cuts: Vec<usize> = (0..nodes).step_by(64).collect();
        cuts.push(nodes);
        cuts
    }

    fn received(&self, node: usize) -> std::ops::Range<usize> {
        self.receiver_start[node]..self.receiver_start[node + 1]
    }

    fn sent(&self, node: usize) -> &[u32] {
        &self.by_sender[self.sender_start[node]..self.sender_start[node + 1]]
    }
}

/// What one step's backward pass needs from its forward pass.
#[derive(Clone, Debug, Default)]
pub struct StepTape {
    b: usize,
    n: usize,
    v: usize,
    /// No graph had contact and the gate held everything still: no network ran.
    skipped: bool,
    positions: Vec<[f32; 3]>,
    edges: Edges,
    node_in: Vec<f32>,
    /// The node encoder's layer outputs.
    node_act: Vec<Vec<f32>>,
    rel_in: Vec<f32>,
    /// The relation encoder's layer outputs, then the relation codes.
    rel_act: Vec<Vec<f32>>,
    /// Per propagation step: which messages passed their ReLU (one byte an element), the
    /// aggregated messages, the effects out (the next step's effects in).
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
        let rel_act = chain_forward(&self.relation_links(), &rel_in, e);
        let code = rel_act.last().expect("relation code");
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
            let rs = chain_forward(&[(&w.relation_effects, false)], effect, rows)
                .pop()
                .expect("one layer");
            let mut passed = vec![0u8; e * h];
            let mut aggregate = vec![0.0f32; rows * h];
            let mut passed_parts = Vec::with_capacity(cuts.len());
            let mut rest = passed.as_mut_slice();
            for w in edge_cuts.windows(2) {
                let (head, tail) = rest.split_at_mut((w[1] - w[0]) * h);
                passed_parts.push(head);
                rest = tail;
            }
            passed_parts
                .into_par_iter()
                .zip(split_rows(&mut aggregate, h, &cuts))
                .enumerate()
                .for_each(|(c, (passed, agg))| {
                    message_nodes(span(&edges, &cuts, c, h), &rs, code, passed, agg)
                });
            let mut next = chain_forward(&[(&w.particle_effect, false)], &aggregate, rows)
                .pop()
                .expect("one layer");
            next.par_chunks_mut(h * ROWS_PER_TASK)
                .zip(particle_code.par_chunks(h * ROWS_PER_TASK))
                .for_each(|(y, p)| {
                    y.iter_mut()
                        .zip(p)
                        .for_each(|(y, p)| *y = (*y + p).max(0.0))
                });
            recycle([rs]);
            tape.passed.push(passed);
            tape.aggregates.push(aggregate);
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
        tape.pred_act = pred_act;
        tape.inside = inside;
        (next, tape)
    }

    /// Backward of [`step`](Self::step): adds the weight gradients to `grads` (skipped if
    /// `None`) and returns the gradients of the inputs, given `g_next` `[B·N]`, the gradient of
    /// the next positions. `inputs` false skips the inputs' gradients (when nothing upstream
    /// needs them).
    pub fn step_backward(
        &self,
        tape: &StepTape,
        g_next: &[[f32; 3]],
        mut grads: Option<&mut HostGnn>,
        inputs: bool,
    ) -> StepInputGrads {
        let cfg = &self.config;
        let w = &self.weights;
        let h = cfg.hidden;
        let (b, n, v) = (tape.b, tape.n, tape.v);
        let rows = b * v;
        let his = 3 * cfg.n_his;
        let mut out = StepInputGrads {
            object: g_next.to_vec(),
            history: Vec::new(),
            tool: Vec::new(),
        };
        if tape.skipped {
            if inputs {
                out.history = vec![0.0; rows * his];
                out.tool = vec![[0.0; 3]; rows - b * n];
            }
            return out;
        }
        let norm = &self.normalization;

        // Motion: clamp, gate and the output scale.
        let mut g_raw = vec![0.0f32; b * n * 3];
        for (i, gn) in g_next.iter().enumerate() {
            for a in 0..3 {
                if tape.inside[i * 3 + a] {
                    g_raw[i * 3 + a] = gn[a] * tape.gate[i / n] * norm.displacement_std[a];
                }
            }
        }
        let acts: Vec<&[f32]> = tape.pred_act[1..].iter().map(|a| a.as_slice()).collect();
        let mut layer_grads: Vec<&mut HostLinear> = grads
            .as_deref_mut()
            .map_or_else(Vec::new, |g| g.predictor.iter_mut().collect());
        let g_object = chain_backward(
            &links(&w.predictor, false),
            &tape.pred_act[0],
            &acts,
            b * n,
            &g_raw,
            &mut layer_grads,
            true,
        );
        let mut g_effect = vec![0.0f32; rows * h];
        for gi in 0..b {
            g_effect[gi * v * h..(gi * v + n) * h]
                .copy_from_slice(&g_object[gi * n * h..(gi + 1) * n * h]);
        }

        // Propagation, last step first.
        let edges = &tape.edges;
        let e = edges.len();
        let cuts = Edges::node_cuts(rows);
        let edge_cuts: Vec<usize> = cuts.iter().map(|&c| edges.receiver_start[c]).collect();
        let mut g_code = buffer(e * h);
        if cfg.pstep == 0 {
            g_code.fill(0.0);
        }
        let mut g_particle_code = vec![0.0f32; rows * h];
        let mut g_rs = vec![0.0f32; rows * 2 * h];
        for p in (0..cfg.pstep).rev() {
            relu_mask(&mut g_effect, &tape.effect_out[p]);
            g_particle_code
                .iter_mut()
                .zip(&g_effect)
                .for_each(|(a, g)| *a += g);
            let g_agg = chain_backward(
                &[(&w.particle_effect, false)],
                &tape.aggregates[p],
                &[&[]],
                rows,
                &g_effect,
                &mut one(&mut grads, |g| &mut g.particle_effect),
                true,
            );
            let passed = &tape.passed[p];
            // Receivers: their own term, and the relation codes.
            split_rows(&mut g_code, h, &edge_cuts)
                .into_par_iter()
                .zip(split_rows(&mut g_rs, 2 * h, &cuts))
                .enumerate()
                .for_each(|(c, (gc, grs))| {
                    let first = p + 1 == cfg.pstep;
                    receiver_nodes(span(edges, &cuts, c, h), &g_agg, passed, first, gc, grs)
                });
            // Senders: their term.
            split_rows(&mut g_rs, 2 * h, &cuts)
                .into_par_iter()
                .enumerate()
                .for_each(|(c, grs)| sender_nodes(span(edges, &cuts, c, h), &g_agg, passed, grs));
            g_effect = chain_backward(
                &[(&w.relation_effects, false)],
                if p == 0 {
                    tape.node_act.last().expect("node encoder layers")
                } else {
                    &tape.effect_out[p - 1]
                },
                &[&[]],
                rows,
                &g_rs,
                &mut one(&mut grads, |g| &mut g.relation_effects),
                true,
            );
        }
        // The particle code and the node encoder.
        let particle = tape.node_act.last().expect("node encoder layers");
        let dx = chain_backward(
            &[(&w.particle_code, false)],
            particle,
            &[&[]],
            rows,
            &g_particle_code,
            &mut one(&mut grads, |g| &mut g.particle_code),
            true,
        );
        g_effect.iter_mut().zip(&dx).for_each(|(a, d)| *a += d);
        let acts: Vec<&[f32]> = tape.node_act.iter().map(|a| a.as_slice()).collect();
        let mut layer_grads: Vec<&mut HostLinear> = grads
            .as_deref_mut()
            .map_or_else(Vec::new, |g| g.node_encoder.iter_mut().collect());
        let g_node_in = chain_backward(
            &links(&w.node_encoder, true),
            &tape.node_in,
            &acts,
            rows,
            &g_effect,
            &mut layer_grads,
            inputs,
        );

        // The relation encoder and codes.
        let acts: Vec<&[f32]> = tape.rel_act.iter().map(|a| a.as_slice()).collect();
        let mut layer_grads: Vec<&mut HostLinear> = grads.map_or_else(Vec::new, |g| {
            g.relation_encoder
                .iter_mut()
                .chain(std::iter::once(&mut g.relation_code))
                .collect()
        });
        let g_rel_in = chain_backward(
            &self.relation_links(),
            &tape.rel_in,
            &acts,
            e,
            &g_code,
            &mut layer_grads,
            inputs,
        );
        recycle([g_code]);
        if !inputs {
            return out;
        }

        // Inputs: floor proximity and history from the node inputs; offsets and lengths to the
        // positions of both ends of each relation.
        let mut g_positions = vec![[0.0f32; 3]; rows];
        let ni = cfg.node_inputs();
        out.history = vec![0.0; rows * his];
        for (r, gr) in g_node_in.chunks_exact(ni).enumerate() {
            let floor = 1.0 - tape.positions[r][2] / cfg.neighbor_radius;
            if (0.0..=1.0).contains(&floor) {
                g_positions[r][2] -= gr[2] / cfg.neighbor_radius;
            }
            out.history[r * his..(r + 1) * his].copy_from_slice(&gr[3..]);
        }
        let radius = cfg.neighbor_radius;
        let g_offset: Vec<[f32; 3]> = g_rel_in
            .par_chunks_exact(6)
            .zip(tape.rel_in.par_chunks_exact(6))
            .map(|(g, x)| [0, 1, 2].map(|a| (g[2 + a] + g[5] * x[2 + a] / x[5]) / radius))
            .collect();
        for (node, gp) in g_positions.iter_mut().enumerate() {
            for d in &g_offset[edges.received(node)] {
                gp.iter_mut().zip(d).for_each(|(g, d)| *g += d);
            }
            for &k in edges.sent(node) {
                let d = &g_offset[k as usize];
                gp.iter_mut().zip(d).for_each(|(g, d)| *g -= d);
            }
        }
        out.tool = Vec::with_capacity(rows - b * n);
        for gi in 0..b {
            for i in 0..n {
                let gp = g_positions[gi * v + i];
                out.object[gi * n + i]
                    .iter_mut()
                    .zip(gp)
                    .for_each(|(o, g)| *o += g);
            }
            out.tool
                .extend_from_slice(&g_positions[gi * v + n..(gi + 1) * v]);
        }
        out
    }
}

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
        self.rollout_keeping(b, object_past, tool, steps, true)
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
        self.rollout_keeping(b, object_past, tool, steps, false)
            .predictions
    }

    /// [`rollout`](Self::rollout), keeping each step's tape only if `keep` (a forward-only
    /// rollout frees each step's buffers for the next).
    fn rollout_keeping(
        &self,
        b: usize,
        object_past: &[[f32; 3]],
        tool: &[[f32; 3]],
        steps: usize,
        keep: bool,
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
            let (pred, step) = self.step(b, &states[current], &tool_next, &history);
            states.push(pred.clone());
            tape.predictions.push(pred);
            if keep {
                tape.steps.push(step);
            }
            tape.history_states.push(slots);
        }
        tape
    }

    /// Backward of [`rollout`](Self::rollout): the weight gradients of a loss whose gradient
    /// with respect to prediction `k` is `g_predictions[k]` (`[B·N]`), through the later steps
    /// that start from it.
    pub fn rollout_backward(&self, tape: &RolloutTape, g_predictions: &[Vec<[f32; 3]>]) -> HostGnn {
        let mut grads = self.weights.zeros_like();
        self.rollout_backward_into(tape, g_predictions, Some(&mut grads), false);
        grads
    }

    /// Backward of [`rollout`](Self::rollout) to its inputs only (no weight gradients, which a
    /// planner does not need): the gradients of the loss that [`rollout_backward`]
    /// (Self::rollout_backward) describes with respect to `object_past` and `tool`.
    pub fn rollout_input_gradients(
        &self,
        tape: &RolloutTape,
        g_predictions: &[Vec<[f32; 3]>],
    ) -> RolloutInputGrads {
        self.rollout_backward_into(tape, g_predictions, None, true)
    }

    /// The backward pass behind both: weight gradients into `grads` where given, the inputs'
    /// gradients where `want_inputs` (else empty).
    fn rollout_backward_into(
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

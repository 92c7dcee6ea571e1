//! Dense kernels: the buffer pool, matrix products, and chains of layers forward and back.

use gemm::Parallelism;
use rayon::prelude::*;

use super::{HostGnn, HostLinear, CHUNK, GROUPS};

/// Buffers of dropped tapes. A step's large arrays come from here, already faulted in, and are
/// not zeroed: every caller of [`buffer`] overwrites all of its buffer.
static POOL: std::sync::Mutex<Vec<Vec<f32>>> = std::sync::Mutex::new(Vec::new());
/// Most buffers the pool keeps.
const POOL_BUFFERS: usize = 256;
/// Most elements the pool keeps in all (1 GiB of `f32`).
const POOL_ELEMENTS: usize = 1 << 28;

/// A buffer of `len` elements with unspecified (initialised) contents.
pub(super) fn buffer(len: usize) -> Vec<f32> {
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
pub(super) fn recycle(buffers: impl IntoIterator<Item = Vec<f32>>) {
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
    let a_strides = if a_t { (1, m) } else { (k, 1) };
    let b_strides = if b_t { (1, k) } else { (n, 1) };
    gemm_strided(m, n, k, a, a_strides, b, b_strides, c, n, accumulate);
}

/// `c = a·b` on row-major matrices whose rows of `b` and `c` are `ldb` and `ldc` apart, on the
/// calling thread: `a` is `[m, k]`, `b` `[k, n]` and `c` `[m, n]` within their strides.
#[allow(clippy::too_many_arguments)]
fn matmul_strided(
    m: usize,
    n: usize,
    k: usize,
    a: &[f32],
    b: &[f32],
    ldb: usize,
    c: &mut [f32],
    ldc: usize,
) {
    assert!(n <= ldb && n <= ldc);
    gemm_strided(m, n, k, a, (k, 1), b, (ldb, 1), c, ldc, false);
}

/// The one call into gemm: `c (+)= a·b`, `a` `[m, k]` and `b` `[k, n]` with their (row, column)
/// strides, `c` `[m, n]` with rows `ldc` apart.
#[allow(clippy::too_many_arguments)]
fn gemm_strided(
    m: usize,
    n: usize,
    k: usize,
    a: &[f32],
    (a_rs, a_cs): (usize, usize),
    b: &[f32],
    (b_rs, b_cs): (usize, usize),
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            c.chunks_mut(ldc).take(m).for_each(|row| row[..n].fill(0.0));
        }
        return;
    }
    let last = |rs: usize, cs: usize, rows: usize, cols: usize| (rows - 1) * rs + (cols - 1) * cs;
    assert!(
        last(a_rs, a_cs, m, k) < a.len()
            && last(b_rs, b_cs, k, n) < b.len()
            && last(ldc, 1, m, n) < c.len()
    );
    // SAFETY: the assert above keeps every index the strides reach inside the slices, and `c`
    // does not alias `a` or `b` (it is borrowed mutably).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            ldc as isize,
            accumulate,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

/// `x·w` of an unbiased `layer` on the object rows of `b` graphs of `v` rows, the first `n` of
/// each objects, `[B·V, outputs]`; `tools` fills each graph's tool rows from their inputs.
fn graph_products(
    layer: &HostLinear,
    x: &[f32],
    (b, n, v): (usize, usize, usize),
    tools: impl Fn(&[f32], &mut [f32]) + Sync,
) -> Vec<f32> {
    let (ni, no) = (layer.inputs, layer.outputs);
    assert!(layer.bias.is_none(), "an unbiased layer");
    assert_eq!(x.len(), b * v * ni);
    let mut y = buffer(b * v * no);
    y.par_chunks_mut(v * no)
        .zip(x.par_chunks(v * ni))
        .for_each(|(y, x)| {
            let (objects, rest) = y.split_at_mut(n * no);
            matmul(n, no, ni, x, false, &layer.weight, false, objects, false);
            tools(&x[n * ni..], rest);
        });
    y
}

/// The relation terms of every node of `b` graphs of `v` nodes, the first `n` of each objects:
/// `x·w`, `w` the unbiased receiver and sender terms side by side (`[h, 2h]`), `[B·V, 2h]`. A
/// tool node receives no relation, so only its sender half is computed; its receiver half is 0.
pub(super) fn relation_terms(
    layer: &HostLinear,
    x: &[f32],
    b: usize,
    n: usize,
    v: usize,
) -> Vec<f32> {
    let (h, two) = (layer.inputs, layer.outputs);
    assert_eq!(two, 2 * h, "receiver and sender terms side by side");
    graph_products(layer, x, (b, n, v), |x, tools| {
        let m = tools.len() / two;
        if m > 0 {
            tools
                .chunks_exact_mut(two)
                .for_each(|row| row[..h].fill(0.0));
            matmul_strided(m, h, h, x, &layer.weight[h..], two, &mut tools[h..], two);
        }
    })
}

/// `x·w` of an unbiased `layer` on the object rows of `b` graphs of `v` rows, the first `n` of
/// each objects, `[B·V, outputs]`. A tool row's input is its aggregated messages, which are 0
/// (a tool node receives no relation), so its output is 0 without a product.
pub(super) fn object_rows_forward(
    layer: &HostLinear,
    x: &[f32],
    b: usize,
    n: usize,
    v: usize,
) -> Vec<f32> {
    graph_products(layer, x, (b, n, v), |x, tools| {
        debug_assert!(x.iter().all(|&a| a == 0.0), "a tool row received");
        tools.fill(0.0);
    })
}

/// The first row of each of the [`GROUPS`] ranges of whole chunks, and `rows` last.
fn group_cuts(rows: usize) -> Vec<usize> {
    let chunks = rows.div_ceil(CHUNK);
    (0..=GROUPS)
        .map(|g| (chunks * g / GROUPS * CHUNK).min(rows))
        .collect()
}

/// Splits `rows` (of `width` columns) into consecutive pieces at the row boundaries `cuts`.
pub(super) fn split_rows<'a, T>(
    mut rows: &'a mut [T],
    width: usize,
    cuts: &[usize],
) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(cuts.len().saturating_sub(1));
    for w in cuts.windows(2) {
        let (head, tail) = rows.split_at_mut((w[1] - w[0]) * width);
        out.push(head);
        rows = tail;
    }
    out
}

/// Per group, its piece of each of `arrays` (row widths `widths`).
fn group_pieces<'a, T>(
    arrays: &'a mut [Vec<T>],
    widths: &[usize],
    cuts: &[usize],
) -> Vec<Vec<&'a mut [T]>> {
    let mut pieces: Vec<Vec<&mut [T]>> = (0..cuts.len() - 1).map(|_| Vec::new()).collect();
    for (a, &w) in arrays.iter_mut().zip(widths) {
        for (g, part) in split_rows(a, w, cuts).into_iter().enumerate() {
            pieces[g].push(part);
        }
    }
    pieces
}

/// A layer of a chain and whether ReLU follows it.
pub(super) type Link<'a> = (&'a HostLinear, bool);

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
    if no % 8 == 0 {
        // Eight outputs at a time held in registers across the inputs: the same sums in the
        // same order as below, without a pass over the row for each input.
        for (y, x) in y.chunks_exact_mut(no).zip(x.chunks_exact(ni)) {
            for (o, y) in y.chunks_exact_mut(8).enumerate() {
                let mut acc = [0.0f32; 8];
                if let Some(b) = bias {
                    acc.copy_from_slice(&b[8 * o..8 * o + 8]);
                }
                for (i, &xi) in x.iter().enumerate() {
                    let w = &weight[i * no + 8 * o..i * no + 8 * o + 8];
                    for (a, w) in acc.iter_mut().zip(w) {
                        *a += xi * w;
                    }
                }
                if relu {
                    acc.iter_mut().for_each(|a| *a = a.max(0.0));
                }
                y.copy_from_slice(&acc);
            }
        }
        return;
    }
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

/// Where a layer's ReLU passed: its outputs, or one bit an element (1: passed), each row in
/// [`mask_bytes`] bytes, its element `j` at bit `j % 8` of byte `j / 8`.
#[derive(Clone, Copy)]
pub(super) enum Passed<'a> {
    Outputs(&'a [f32]),
    Mask(&'a [u8]),
}

/// Bytes of one row of `width` elements' mask bits.
pub(super) fn mask_bytes(width: usize) -> usize {
    width.div_ceil(8)
}

two_builds!(
    /// Zeroes `g` where the ReLU did not pass (if given), then adds the column sums of `g` to
    /// `bias` (if given).
    pub(super) fn mask_rows => mask_rows_body(
        g: &mut [f32], a: Option<Passed>, width: usize, bias: Option<&mut [f32]>,
    )
);
#[inline(always)]
fn mask_rows_body(g: &mut [f32], a: Option<Passed>, width: usize, bias: Option<&mut [f32]>) {
    match a {
        Some(Passed::Outputs(a)) => g
            .iter_mut()
            .zip(a)
            .for_each(|(g, a)| *g = if *a > 0.0 { *g } else { 0.0 }),
        Some(Passed::Mask(m)) => {
            for (row, bits) in g
                .chunks_exact_mut(width)
                .zip(m.chunks_exact(mask_bytes(width)))
            {
                for (eight, &byte) in row.chunks_mut(8).zip(bits) {
                    for (j, g) in eight.iter_mut().enumerate() {
                        if (byte >> j) & 1 == 0 {
                            *g = 0.0;
                        }
                    }
                }
            }
        }
        None => {}
    }
    if let Some(bias) = bias {
        for row in g.chunks_exact(width) {
            bias.iter_mut().zip(row).for_each(|(b, g)| *b += g);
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
pub(super) fn chain_forward(layers: &[Link], x: &[f32], rows: usize) -> Vec<Vec<f32>> {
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

/// [`chain_forward`] keeping, of the layers before the last, only where each ReLU passed (one
/// bit an element, as [`Passed::Mask`]; empty where `keep` is false or the layer has no ReLU),
/// and the last layer's outputs: all an input-only backward pass needs, a 32nd of the bytes.
/// The outputs are the ones [`chain_forward`] computes, to the bit.
pub(super) fn chain_forward_masks(
    layers: &[Link],
    x: &[f32],
    rows: usize,
    keep: bool,
) -> (Vec<Vec<u8>>, Vec<f32>) {
    let (last, hidden) = layers.split_last().expect("a layer");
    let widths: Vec<usize> = hidden
        .iter()
        .map(|&(l, relu)| {
            if keep && relu {
                mask_bytes(l.outputs)
            } else {
                0
            }
        })
        .collect();
    let mut masks: Vec<Vec<u8>> = widths.iter().map(|w| vec![0u8; rows * w]).collect();
    let no = last.0.outputs;
    let mut out = vec![buffer(rows * no)];
    let widest = layers.iter().map(|(l, _)| l.outputs).max().unwrap_or(0);
    let cuts = group_cuts(rows);
    let inputs = layers[0].0.inputs;
    group_pieces(&mut masks, &widths, &cuts)
        .into_par_iter()
        .zip(group_pieces(&mut out, &[no], &cuts))
        .enumerate()
        .for_each(|(g, (mut mask_parts, mut out_part))| {
            let out_part = &mut out_part[0];
            // The hidden layers' outputs ping-pong between two chunk-sized buffers.
            let mut a = vec![0.0f32; CHUNK * widest];
            let mut y = vec![0.0f32; CHUNK * widest];
            let start = cuts[g];
            let mut r = start;
            while r < cuts[g + 1] {
                let len = CHUNK.min(cuts[g + 1] - r);
                let local = r - start;
                for (i, &(layer, relu)) in layers.iter().enumerate() {
                    let x = if i == 0 {
                        &x[r * inputs..(r + len) * inputs]
                    } else {
                        &a[..len * layer.inputs]
                    };
                    let w = layer.outputs;
                    if i == hidden.len() {
                        layer_forward(
                            layer,
                            x,
                            len,
                            relu,
                            &mut out_part[local * w..(local + len) * w],
                        );
                        continue;
                    }
                    layer_forward(layer, x, len, relu, &mut y[..len * w]);
                    let wb = widths[i];
                    if wb > 0 {
                        let bits = &mut mask_parts[i][local * wb..(local + len) * wb];
                        for (bits, y) in bits.chunks_exact_mut(wb).zip(y[..len * w].chunks_exact(w))
                        {
                            for (byte, eight) in bits.iter_mut().zip(y.chunks(8)) {
                                *byte = eight
                                    .iter()
                                    .enumerate()
                                    .fold(0u8, |b, (j, y)| b | (u8::from(*y > 0.0) << j));
                            }
                        }
                    }
                    std::mem::swap(&mut a, &mut y);
                }
                r += len;
            }
        });
    (masks, out.pop().expect("one buffer"))
}

/// What a chain's backward pass has of its forward pass, per layer.
#[derive(Clone, Copy)]
pub(super) enum Taped<'a> {
    /// The layers' outputs: enough for weight gradients. One whose layer has no ReLU may be
    /// empty, except as the next layer's input.
    Outputs(&'a [&'a [f32]]),
    /// Where each ReLU passed ([`chain_forward_masks`], a bit an element): input gradients
    /// only. Empty for a layer without ReLU.
    Masks(&'a [&'a [u8]]),
}

/// Backward of [`chain_forward`]: `g_out` is the gradient of the last layer's output (before its
/// ReLU's mask). Adds the weight gradients to `grads` (none if it is empty: a planner needs only
/// the inputs') and returns the input's gradient if `want_input` (else an empty vector). `acts`
/// is what the forward pass kept; `x`, its input, is read only for weight gradients.
///
/// # Panics
/// If weight gradients are asked for from [`Taped::Masks`].
pub(super) fn chain_backward(
    layers: &[Link],
    x: &[f32],
    acts: Taped,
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
    assert!(
        !weights || matches!(acts, Taped::Outputs(_)),
        "weight gradients need the layers' outputs, not only their masks"
    );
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
                    let a = relu.then(|| match acts {
                        Taped::Outputs(a) => Passed::Outputs(&a[i][r * no..(r + len) * no]),
                        Taped::Masks(m) => {
                            let wb = mask_bytes(no);
                            Passed::Mask(&m[i][r * wb..(r + len) * wb])
                        }
                    });
                    if let Some(p) = partial.get_mut(i) {
                        mask_rows(gs, a, no, p.bias.as_deref_mut());
                        let x = match (i, acts) {
                            (0, _) => &x[r * inputs..(r + len) * inputs],
                            (_, Taped::Outputs(a)) => &a[i - 1][r * ni..(r + len) * ni],
                            (_, Taped::Masks(_)) => unreachable!("asserted above"),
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
pub(super) fn one<'a>(
    grads: &'a mut Option<&mut HostGnn>,
    pick: impl FnOnce(&'a mut HostGnn) -> &'a mut HostLinear,
) -> Vec<&'a mut HostLinear> {
    grads.as_deref_mut().map(pick).into_iter().collect()
}

/// Zeroes `g` where the ReLU output `a` is zero (element-wise, in parallel).
pub(super) fn relu_mask(g: &mut [f32], a: &[f32]) {
    g.par_chunks_mut(1 << 14)
        .zip(a.par_chunks(1 << 14))
        .for_each(|(g, a)| mask_rows(g, Some(Passed::Outputs(a)), a.len(), None));
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A layer of few inputs gives the bits of the plainest loop, eight outputs at a time or not.
    #[test]
    fn a_small_layer_is_the_plain_sums_to_the_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for (ni, no) in [(6usize, 16usize), (6, 64), (3, 12), (8, 8)] {
            let rows = 37;
            let mut draw =
                |k: usize| -> Vec<f32> { (0..k).map(|_| rng.random_range(-1.0f32..1.0)).collect() };
            let (weight, bias, x) = (draw(ni * no), draw(no), draw(rows * ni));
            for (with_bias, relu) in [(true, true), (false, false)] {
                let b = with_bias.then_some(bias.as_slice());
                let mut y = vec![f32::NAN; rows * no];
                small_layer(&weight, b, ni, no, &x, &mut y, relu);
                for r in 0..rows {
                    for o in 0..no {
                        let mut v = b.map_or(0.0, |b| b[o]);
                        for i in 0..ni {
                            v += x[r * ni + i] * weight[i * no + o];
                        }
                        let v = if relu { v.max(0.0) } else { v };
                        assert_eq!(y[r * no + o].to_bits(), v.to_bits(), "{ni}→{no}, row {r}");
                    }
                }
            }
        }
    }

    /// The relation terms and the object rows' products are the whole layer's rows, to the bit,
    /// where they are computed, and 0 where a tool node would only ever have had 0.
    #[test]
    fn tool_rows_skip_only_what_they_never_use() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (h, b, n, v) = (64usize, 3usize, 37usize, 45usize);
        let mut draw =
            |k: usize| -> Vec<f32> { (0..k).map(|_| rng.random_range(-1.0f32..1.0)).collect() };
        let layer = |weight: Vec<f32>, outputs: usize| HostLinear {
            inputs: h,
            outputs,
            weight,
            bias: None,
        };
        let (terms, effect) = (layer(draw(h * 2 * h), 2 * h), layer(draw(h * h), h));
        let x = draw(b * v * h);
        let whole = |l: &HostLinear, x: &[f32]| {
            let mut y = vec![0.0; b * v * l.outputs];
            matmul(
                b * v,
                l.outputs,
                h,
                x,
                false,
                &l.weight,
                false,
                &mut y,
                false,
            );
            y
        };
        let (got, want) = (relation_terms(&terms, &x, b, n, v), whole(&terms, &x));
        for r in 0..b * v {
            for o in 0..2 * h {
                let k = r * 2 * h + o;
                let (tool, receiver) = (r % v >= n, o < h);
                let expected = if tool && receiver { 0.0 } else { want[k] };
                assert_eq!(got[k].to_bits(), expected.to_bits(), "row {r}, output {o}");
            }
        }
        // A tool row's aggregated messages are 0.
        let mut agg = x.clone();
        for r in (0..b * v).filter(|r| r % v >= n) {
            agg[r * h..(r + 1) * h].fill(0.0);
        }
        let (got, want) = (
            object_rows_forward(&effect, &agg, b, n, v),
            whole(&effect, &agg),
        );
        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
            assert_eq!(g, w, "element {k}");
            if (k / h) % v < n {
                assert_eq!(g.to_bits(), w.to_bits(), "element {k}");
            }
        }
    }
}

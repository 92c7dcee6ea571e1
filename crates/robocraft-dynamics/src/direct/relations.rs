//! Relations sorted by receiver, and the message-passing kernels over them.

use crate::graph::{RelationKind, Relations};

/// The nodes `start..end` of a pass over relations, and the hidden width.
#[derive(Clone, Copy)]
pub(super) struct Span<'a> {
    edges: &'a Edges,
    start: usize,
    end: usize,
    h: usize,
}

pub(super) fn span<'a>(edges: &'a Edges, cuts: &[usize], c: usize, h: usize) -> Span<'a> {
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
    pub(super) fn message_nodes => message_nodes_body(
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
    /// [`message_nodes`] for a forward-only pass: the same sums, with no record of which
    /// elements passed the ReLU.
    pub(super) fn message_sums => message_sums_body(
        span: Span, rs: &[f32], code: &[f32], agg: &mut [f32],
    )
);
#[inline(always)]
fn message_sums_body(span: Span, rs: &[f32], code: &[f32], agg: &mut [f32]) {
    let Span {
        edges,
        start,
        end,
        h,
    } = span;
    for node in start..end {
        let own = &rs[node * 2 * h..node * 2 * h + h];
        let sum = &mut agg[(node - start) * h..(node - start + 1) * h];
        for k in edges.received(node) {
            let s = edges.senders[k] as usize;
            let theirs = &rs[s * 2 * h + h..(s + 1) * 2 * h];
            let code = &code[k * h..(k + 1) * h];
            for (((x, o), t), c) in sum.iter_mut().zip(own).zip(theirs).zip(code) {
                *x += (o + t + c).max(0.0);
            }
        }
    }
}

two_builds!(
    /// Backward of [`message_nodes`] on the receivers' side: adds each relation's message
    /// gradient to its code's gradient `gc` (writes it there if `first`), and writes their sums,
    /// the receiver term's gradient, into the first half of each node's row of `grs`.
    pub(super) fn receiver_nodes => receiver_nodes_body(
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
    pub(super) fn sender_nodes => sender_nodes_body(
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

/// Relations sorted by receiver, with both directions' adjacency.
#[derive(Clone, Debug, Default)]
pub(super) struct Edges {
    pub(super) receivers: Vec<u32>,
    pub(super) senders: Vec<u32>,
    pub(super) kinds: Vec<RelationKind>,
    /// Edges received by node `i`: `receiver_start[i] .. receiver_start[i + 1]`.
    pub(super) receiver_start: Vec<usize>,
    /// Edges sent by node `i`: `by_sender[sender_start[i] .. sender_start[i + 1]]`.
    pub(super) sender_start: Vec<usize>,
    pub(super) by_sender: Vec<u32>,
}

impl Edges {
    /// Bytes the edge lists hold.
    pub(super) fn bytes(&self) -> usize {
        let u = std::mem::size_of::<u32>();
        let z = std::mem::size_of::<usize>();
        (self.receivers.len() + self.senders.len() + self.by_sender.len()) * u
            + self.kinds.len() * std::mem::size_of::<RelationKind>()
            + (self.receiver_start.len() + self.sender_start.len()) * z
    }

    pub(super) fn new(relations: &Relations, nodes: usize) -> Edges {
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

    pub(super) fn len(&self) -> usize {
        self.receivers.len()
    }

    /// Node ranges for the parallel passes over relations.
    pub(super) fn node_cuts(nodes: usize) -> Vec<usize> {
        let mut cuts: Vec<usize> = (0..nodes).step_by(64).collect();
        cuts.push(nodes);
        cuts
    }

    pub(super) fn received(&self, node: usize) -> std::ops::Range<usize> {
        self.receiver_start[node]..self.receiver_start[node + 1]
    }

    pub(super) fn sent(&self, node: usize) -> &[u32] {
        &self.by_sender[self.sender_start[node]..self.sender_start[node + 1]]
    }
}

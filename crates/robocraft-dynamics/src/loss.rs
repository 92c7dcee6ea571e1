//! Losses between predicted and observed particle sets without correspondence: Chamfer, exact
//! EMD and Hausdorff (DESIGN.md "Metrics"); and, for tracked particles, the mean distance of
//! each particle to itself observed.
//!
//! Each loss picks its pairs on the detached positions (nearest neighbours, the optimal
//! assignment, the farthest nearest pair) and differentiates the distances of those pairs, which
//! is the gradient of the metric wherever the pairing is unique.

use burn::prelude::*;
use rayon::prelude::*;
use robocraft_geom::EmdWorkspace;

use crate::config::LossKind;
use crate::error::Result;
use crate::model::to_points;

/// The three metrics of one batch, averaged over its sets, as tensors that carry gradients.
#[derive(Clone, Debug)]
pub struct SetLosses {
    /// Chamfer distance, m.
    pub cd: Tensor<1>,
    /// Earth Mover's distance, m.
    pub emd: Tensor<1>,
    /// Hausdorff distance, m.
    pub hd: Tensor<1>,
    /// Mean distance of prediction `i` to observed particle `i`, m (zero where the sets differ
    /// in size).
    pub tracked: Tensor<1>,
}

impl SetLosses {
    /// The weighted sum `kind` trains on.
    pub fn combined(&self, kind: LossKind) -> Tensor<1> {
        let (we, wc, wh, wt) = kind.weights();
        self.emd.clone().mul_scalar(we)
            + self.cd.clone().mul_scalar(wc)
            + self.hd.clone().mul_scalar(wh)
            + self.tracked.clone().mul_scalar(wt)
    }
}

/// Pairs chosen on the host for one set.
struct Pairs {
    assignment: Vec<usize>,
    pred_to_target: Vec<usize>,
    target_to_pred: Vec<usize>,
    worst_pred: usize,
    worst_target: usize,
}

fn nearest(from: &[[f32; 3]], to: &[[f32; 3]]) -> (Vec<usize>, Vec<f32>) {
    from.iter()
        .map(|p| {
            let mut best = (0usize, f32::INFINITY);
            for (j, q) in to.iter().enumerate() {
                let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                if d < best.1 {
                    best = (j, d);
                }
            }
            best
        })
        .unzip()
}

fn argmax(v: &[f32]) -> usize {
    v.iter()
        .enumerate()
        .fold(
            (0, f32::NEG_INFINITY),
            |b, (i, &x)| if x > b.1 { (i, x) } else { b },
        )
        .0
}

fn pairs(pred: &[[f32; 3]], target: &[[f32; 3]], need_emd: bool) -> Result<Pairs> {
    let (pred_to_target, d_pt) = nearest(pred, target);
    let (target_to_pred, d_tp) = nearest(target, pred);
    let assignment = if need_emd {
        EmdWorkspace::new().emd(pred, target)?.assignment
    } else {
        Vec::new()
    };
    Ok(Pairs {
        assignment,
        pred_to_target,
        target_to_pred,
        worst_pred: argmax(&d_pt),
        worst_target: argmax(&d_tp),
    })
}

fn distances(a: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
    (a - b).square().sum_dim(1).add_scalar(1e-12).sqrt()
}

/// CD, EMD and HD between `pred` `[B, N, 3]` (differentiable) and `target` `[B, N', 3]`
/// (constant), each averaged over the batch. EMD needs `N = N'` and is computed only when
/// `need_emd` (it is the costly one); otherwise it is zero.
pub fn set_losses(pred: Tensor<3>, target: Tensor<3>, need_emd: bool) -> Result<SetLosses> {
    let device = pred.device();
    let [b, n, _] = pred.dims();
    let [_, nt, _] = target.dims();
    let pred_host = to_points(&pred);
    let target_host = to_points(&target);
    let per_set: Vec<Pairs> = (0..b)
        .into_par_iter()
        .map(|g| {
            pairs(
                &pred_host[g * n..(g + 1) * n],
                &target_host[g * nt..(g + 1) * nt],
                need_emd && n == nt,
            )
        })
        .collect::<Result<_>>()?;
    let pred = pred.reshape([b * n, 3]);
    let target = target.reshape([b * nt, 3]).detach();
    let index = |v: Vec<i64>| {
        let len = v.len();
        Tensor::<1, Int>::from_data(TensorData::new(v, [len]), &device)
    };
    let global = |f: &dyn Fn(&Pairs) -> &[usize], scale: usize| -> Vec<i64> {
        per_set
            .iter()
            .enumerate()
            .flat_map(|(g, p)| f(p).iter().map(move |&j| (g * scale + j) as i64))
            .collect()
    };
    let pt = index(global(&|p| &p.pred_to_target, nt));
    let tp = index(global(&|p| &p.target_to_pred, n));
    let cd = distances(pred.clone(), target.clone().select(0, pt)).mean()
        + distances(target.clone(), pred.clone().select(0, tp)).mean();
    // One row per set: the set's offset times `scale` plus the row `f` picks.
    let per_row = |f: &dyn Fn(&Pairs) -> usize, scale: usize| -> Tensor<1, Int> {
        index(
            per_set
                .iter()
                .enumerate()
                .map(|(g, p)| (g * scale + f(p)) as i64)
                .collect(),
        )
    };
    let worst_pred = per_row(&|p| p.worst_pred, n);
    let worst_pred_match = per_row(&|p| p.pred_to_target[p.worst_pred], nt);
    let worst_target = per_row(&|p| p.worst_target, nt);
    let worst_target_match = per_row(&|p| p.target_to_pred[p.worst_target], n);
    let hd = distances(
        pred.clone().select(0, worst_pred),
        target.clone().select(0, worst_pred_match),
    )
    .mean()
        + distances(
            target.clone().select(0, worst_target),
            pred.clone().select(0, worst_target_match),
        )
        .mean();
    let tracked = if n == nt {
        distances(pred.clone(), target.clone()).mean()
    } else {
        Tensor::<1>::zeros([1], &device)
    };
    let emd = if need_emd && n == nt {
        let matched = index(global(&|p| &p.assignment, nt));
        distances(pred, target.select(0, matched)).mean()
    } else {
        Tensor::<1>::zeros([1], &device)
    };
    Ok(SetLosses {
        cd,
        emd,
        hd,
        tracked,
    })
}

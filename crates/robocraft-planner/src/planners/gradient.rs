//! The gradient planners over the unit box: projected Adam and L-BFGS with a backtracking line
//! search, both through the objective's gradients.

use super::{PlannerConfig, Search};
use crate::action::{Bounds, RZ};
use crate::error::{PlannerError, Result};

pub(super) fn gradient_descent(
    search: &mut Search<'_>,
    config: &PlannerConfig,
    starts: Vec<(Vec<f32>, Option<f64>)>,
) -> Result<()> {
    let mut xs: Vec<Vec<f32>> = starts.into_iter().map(|(u, _)| u).collect();
    let dims = 5 * search.grips;
    let (beta1, beta2, eps) = (0.9f64, 0.999f64, 1e-8f64);
    let mut m = vec![vec![0.0f64; dims]; xs.len()];
    let mut v = vec![vec![0.0f64; dims]; xs.len()];
    let mut t = 0;
    loop {
        let k = xs.len().min(search.gradients_left());
        if k == 0 {
            break;
        }
        xs.truncate(k);
        let Some((_, grads)) = search.gradients(&xs)? else {
            return Err(PlannerError::Config(
                "gradient descent needs an objective with gradients (the learned model)".into(),
            ));
        };
        t += 1;
        for (s, g) in grads.iter().enumerate() {
            for i in 0..dims {
                let gi = g[i] as f64;
                m[s][i] = beta1 * m[s][i] + (1.0 - beta1) * gi;
                v[s][i] = beta2 * v[s][i] + (1.0 - beta2) * gi * gi;
                let mh = m[s][i] / (1.0 - beta1.powi(t));
                let vh = v[s][i] / (1.0 - beta2.powi(t));
                xs[s][i] -= (config.gd_learning_rate * mh / (vh.sqrt() + eps)) as f32;
            }
            Bounds::project_unit(&mut xs[s]);
        }
    }
    Ok(())
}

/// One L-BFGS run's state.
struct Lbfgs {
    x: Vec<f32>,
    f: f64,
    g: Vec<f32>,
    pairs: Vec<(Vec<f64>, Vec<f64>)>,
    done: bool,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl Lbfgs {
    /// The two-loop recursion: `-H·g`, scaled on the first step to `first` unit-box units.
    fn direction(&self, first: f64) -> Vec<f64> {
        let g: Vec<f64> = self.g.iter().map(|&v| v as f64).collect();
        if self.pairs.is_empty() {
            let norm = g.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-12);
            return g.iter().map(|v| -first * v / norm).collect();
        }
        let mut q = g;
        let mut alphas = Vec::with_capacity(self.pairs.len());
        for (s, y) in self.pairs.iter().rev() {
            let rho = 1.0 / dot(y, s);
            let a = rho * dot(s, &q);
            for (qi, yi) in q.iter_mut().zip(y) {
                *qi -= a * yi;
            }
            alphas.push((rho, a));
        }
        let (s, y) = self.pairs.last().expect("not empty");
        let gamma = dot(s, y) / dot(y, y);
        for v in q.iter_mut() {
            *v *= gamma;
        }
        for ((s, y), (rho, a)) in self.pairs.iter().zip(alphas.into_iter().rev()) {
            let b = rho * dot(y, &q);
            for (qi, si) in q.iter_mut().zip(s) {
                *qi += (a - b) * si;
            }
        }
        q.iter().map(|v| -v).collect()
    }
}

pub(super) fn lbfgs(
    search: &mut Search<'_>,
    config: &PlannerConfig,
    starts: Vec<(Vec<f32>, Option<f64>)>,
    more: &mut dyn FnMut() -> Option<Vec<f32>>,
) -> Result<()> {
    let no_gradients = || {
        PlannerError::Config("L-BFGS needs an objective with gradients (the learned model)".into())
    };
    let k = starts.len().min(search.gradients_left());
    if k == 0 {
        return Ok(());
    }
    let xs: Vec<Vec<f32>> = starts.into_iter().take(k).map(|(u, _)| u).collect();
    let (fs, gs) = search.gradients(&xs)?.ok_or_else(no_gradients)?;
    let mut runs: Vec<Lbfgs> = xs
        .into_iter()
        .zip(fs)
        .zip(gs)
        .map(|((x, f), g)| Lbfgs {
            x,
            f,
            g,
            pairs: Vec::new(),
            done: false,
        })
        .collect();
    loop {
        // Stalled runs start again from new points while the budget allows.
        let stalled: Vec<usize> = (0..runs.len()).filter(|&i| runs[i].done).collect();
        let fresh: Vec<Vec<f32>> = stalled
            .iter()
            .take(search.gradients_left().saturating_sub(1))
            .map_while(|_| more())
            .collect();
        if !fresh.is_empty() {
            let (fs, gs) = search.gradients(&fresh)?.ok_or_else(no_gradients)?;
            for (((&i, x), f), g) in stalled.iter().zip(fresh).zip(fs).zip(gs) {
                runs[i] = Lbfgs {
                    x,
                    f,
                    g,
                    pairs: Vec::new(),
                    done: false,
                };
            }
        }
        // A line search over every active run at once, so each round is one batch.
        let active: Vec<usize> = (0..runs.len()).filter(|&i| !runs[i].done).collect();
        if active.is_empty() {
            break;
        }
        let directions: Vec<Vec<f64>> = active
            .iter()
            .map(|&i| runs[i].direction(config.lbfgs_first_step))
            .collect();
        // The trial steps of every active run in one batch: the direction scaled by 1, ½, ¼…
        // The cost is rugged at small scales (the graph is rebuilt from the positions, the EMD
        // pairs switch), so the best decreasing trial is taken rather than the first that
        // passes a sufficient-decrease test.
        let trials_per_run = config.line_search_trials + 1;
        // Trials the budget still affords; the best of them counts even when no gradient can
        // follow it.
        let per_run =
            ((search.left() / active.len() as f64).floor().max(0.0) as usize).min(trials_per_run);
        if per_run == 0 {
            break;
        }
        let mut trials: Vec<Vec<f32>> = Vec::with_capacity(active.len() * per_run);
        for (a, &i) in active.iter().enumerate() {
            for t in 0..per_run {
                let step = 0.5f64.powi(t as i32);
                let mut u: Vec<f32> = runs[i]
                    .x
                    .iter()
                    .zip(&directions[a])
                    .map(|(&x, &d)| x + (step * d) as f32)
                    .collect();
                Bounds::project_unit(&mut u);
                trials.push(u);
            }
        }
        let costs = search.costs(&trials)?;
        let mut accepted: Vec<Option<Vec<f32>>> = vec![None; active.len()];
        for (a, &i) in active.iter().enumerate() {
            let mut best = runs[i].f;
            for t in 0..per_run {
                let c = costs[a * per_run + t];
                if c.is_finite() && c < best {
                    best = c;
                    accepted[a] = Some(trials[a * per_run + t].clone());
                }
            }
        }
        let moved: Vec<(usize, Vec<f32>)> = active
            .iter()
            .zip(accepted)
            .filter_map(|(&i, u)| u.map(|u| (i, u)))
            .collect();
        for &i in &active {
            if !moved.iter().any(|(j, _)| *j == i) {
                // No decrease along this direction: restart from the gradient once, then stop.
                if runs[i].pairs.is_empty() {
                    runs[i].done = true;
                } else {
                    runs[i].pairs.clear();
                }
            }
        }
        if moved.is_empty() {
            continue;
        }
        if search.gradients_left() < moved.len() {
            break;
        }
        let us: Vec<Vec<f32>> = moved.iter().map(|(_, u)| u.clone()).collect();
        let (fs, gs) = search.gradients(&us)?.ok_or_else(no_gradients)?;
        for (((i, u), f), g) in moved.into_iter().zip(fs).zip(gs) {
            let run = &mut runs[i];
            let s: Vec<f64> = (0..u.len())
                .map(|d| unit_delta(d, u[d], run.x[d]))
                .collect();
            let y: Vec<f64> = g
                .iter()
                .zip(&run.g)
                .map(|(&a, &b)| a as f64 - b as f64)
                .collect();
            if dot(&s, &y) > 1e-12 {
                run.pairs.push((s, y));
                if run.pairs.len() > config.lbfgs_memory {
                    run.pairs.remove(0);
                }
            }
            run.x = u;
            run.f = f;
            run.g = g;
        }
    }
    Ok(())
}

/// `a - b` of unit coordinate `i`; `rz` may have wrapped around (never by more than half a
/// period in one step).
fn unit_delta(i: usize, a: f32, b: f32) -> f64 {
    let d = (a - b) as f64;
    if i % 5 != RZ {
        d
    } else if d > 0.5 {
        d - 1.0
    } else if d < -0.5 {
        d + 1.0
    } else {
        d
    }
}

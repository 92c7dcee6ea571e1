//! Exact linear assignment on a dense square cost matrix: Jonker & Volgenant (1987), "A shortest
//! augmenting path algorithm for dense and sparse linear assignment problems".
//!
//! Column reduction with reduction transfer, then a Dijkstra-style shortest augmenting path for
//! every row left free. The dual prices stay feasible throughout, so the result is optimal.
//!
//! JV's optional augmenting row reduction (an auction-like middle phase) is left out on purpose:
//! on point-cloud distance matrices its bids bounce between near-equal columns, and it measured
//! 2.7× slower overall on the anchors' 300- and 1000-point cases (BENCHMARKS.md).

/// Scratch memory for [`solve`], reused across calls so hot loops (training, planning) allocate once.
#[derive(Default, Debug)]
pub struct LapWorkspace {
    x: Vec<usize>,
    y: Vec<usize>,
    v: Vec<f64>,
    d: Vec<f64>,
    pred: Vec<usize>,
    cols: Vec<usize>,
    free: Vec<usize>,
    unique: Vec<bool>,
}

const NONE: usize = usize::MAX;

impl LapWorkspace {
    /// A new, empty workspace.
    pub fn new() -> Self {
        Self::default()
    }

    /// Solves the assignment problem for the row-major `n × n` matrix `cost` and returns, for
    /// each row, the column assigned to it. Costs must be finite.
    ///
    /// # Shapes
    /// `cost`: `n * n`, row `i` at `cost[i * n..(i + 1) * n]`.
    pub fn solve(&mut self, n: usize, cost: &[f64]) -> &[usize] {
        assert_eq!(cost.len(), n * n, "cost matrix must be n × n");
        self.x.clear();
        self.x.resize(n, NONE);
        self.y.clear();
        self.y.resize(n, NONE);
        self.v.clear();
        self.v.resize(n, f64::INFINITY);
        self.d.clear();
        self.d.resize(n, 0.0);
        self.pred.clear();
        self.pred.resize(n, 0);
        self.cols.clear();
        self.cols.resize(n, 0);
        self.free.clear();
        self.unique.clear();
        self.unique.resize(n, true);
        if n == 0 {
            return &self.x;
        }
        if n == 1 {
            self.x[0] = 0;
            return &self.x;
        }
        self.column_reduction(n, cost);
        let free = std::mem::take(&mut self.free);
        for &row in &free {
            self.augment(n, cost, row);
        }
        self.free = free;
        &self.x
    }

    /// Column reduction and reduction transfer: every column takes its cheapest row, rows that
    /// got exactly one column move their slack onto it, the rest are free.
    fn column_reduction(&mut self, n: usize, cost: &[f64]) {
        let (x, y, v) = (&mut self.x, &mut self.y, &mut self.v);
        for i in 0..n {
            let row = &cost[i * n..(i + 1) * n];
            for j in 0..n {
                if row[j] < v[j] {
                    v[j] = row[j];
                    y[j] = i;
                }
            }
        }
        for j in (0..n).rev() {
            let i = y[j];
            if x[i] == NONE {
                x[i] = j;
            } else {
                self.unique[i] = false;
                y[j] = NONE;
            }
        }
        for i in 0..n {
            if x[i] == NONE {
                self.free.push(i);
            } else if self.unique[i] {
                let j = x[i];
                let row = &cost[i * n..(i + 1) * n];
                let mut min = f64::INFINITY;
                for (k, (&c, &vk)) in row.iter().zip(v.iter()).enumerate() {
                    if k != j {
                        min = min.min(c - vk);
                    }
                }
                v[j] -= min;
            }
        }
    }

    /// Finds a shortest augmenting path from `start` (Dijkstra on reduced costs) and flips it.
    fn augment(&mut self, n: usize, cost: &[f64], start: usize) {
        let (x, y, v, d, pred, cols) = (
            &mut self.x,
            &mut self.y,
            &mut self.v,
            &mut self.d,
            &mut self.pred,
            &mut self.cols,
        );
        let start_row = &cost[start * n..(start + 1) * n];
        for j in 0..n {
            cols[j] = j;
            d[j] = start_row[j] - v[j];
            pred[j] = start;
        }
        // cols[..ready] are settled, cols[ready..lo] wait to be scanned at distance `mind`,
        // cols[lo..hi] ... are the current todo list, cols[hi..] are unreached.
        let mut lo = 0usize;
        let mut hi = 0usize;
        let mut ready = 0usize;
        let mut sink = NONE;
        let mut mind = 0.0;
        while sink == NONE {
            if lo == hi {
                ready = lo;
                // Collect the columns at the new minimum distance into cols[lo..hi].
                hi = lo + 1;
                mind = d[cols[lo]];
                let first = hi;
                for k in first..n {
                    let j = cols[k];
                    let dj = d[j];
                    if dj <= mind {
                        if dj < mind {
                            hi = lo;
                            mind = dj;
                        }
                        cols[k] = cols[hi];
                        cols[hi] = j;
                        hi += 1;
                    }
                }
                for &j in &cols[lo..hi] {
                    if y[j] == NONE {
                        sink = j;
                        break;
                    }
                }
            }
            if sink != NONE {
                break;
            }
            // Scan the todo columns: relax through the rows assigned to them.
            while lo != hi {
                let j = cols[lo];
                lo += 1;
                let i = y[j];
                let row = &cost[i * n..(i + 1) * n];
                let h = row[j] - v[j] - mind;
                let mut k = hi;
                while k < n {
                    let j = cols[k];
                    let reduced = row[j] - v[j] - h;
                    if reduced < d[j] {
                        d[j] = reduced;
                        pred[j] = i;
                        if reduced == mind {
                            if y[j] == NONE {
                                sink = j;
                                break;
                            }
                            cols[k] = cols[hi];
                            cols[hi] = j;
                            hi += 1;
                        }
                    }
                    k += 1;
                }
                if sink != NONE {
                    break;
                }
            }
        }
        // Update the prices of the settled columns.
        for &j in &cols[..ready] {
            v[j] += d[j] - mind;
        }
        // Flip the path back to `start`.
        let mut j = sink;
        loop {
            let i = pred[j];
            y[j] = i;
            let previous = x[i];
            x[i] = j;
            if i == start {
                break;
            }
            j = previous;
        }
    }
}

/// Solves one assignment problem with a fresh workspace; see [`LapWorkspace::solve`].
pub fn solve(n: usize, cost: &[f64]) -> Vec<usize> {
    LapWorkspace::new().solve(n, cost).to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn total(n: usize, cost: &[f64], a: &[usize]) -> f64 {
        (0..n).map(|i| cost[i * n + a[i]]).sum()
    }

    fn brute_force(n: usize, cost: &[f64]) -> f64 {
        fn rec(n: usize, cost: &[f64], row: usize, used: &mut Vec<bool>, acc: f64, best: &mut f64) {
            if row == n {
                *best = best.min(acc);
                return;
            }
            for j in 0..n {
                if !used[j] {
                    used[j] = true;
                    rec(n, cost, row + 1, used, acc + cost[row * n + j], best);
                    used[j] = false;
                }
            }
        }
        let mut best = f64::INFINITY;
        rec(n, cost, 0, &mut vec![false; n], 0.0, &mut best);
        best
    }

    fn is_permutation(a: &[usize]) -> bool {
        let mut seen = vec![false; a.len()];
        a.iter()
            .all(|&j| j < a.len() && !std::mem::replace(&mut seen[j], true))
    }

    #[test]
    fn optimal_against_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut ws = LapWorkspace::new();
        for trial in 0..400 {
            let n = 1 + trial % 8;
            // Integers in a small range give many ties; floats give none.
            let cost: Vec<f64> = if trial % 2 == 0 {
                (0..n * n).map(|_| rng.random_range(0..4) as f64).collect()
            } else {
                (0..n * n).map(|_| rng.random::<f64>()).collect()
            };
            let a = ws.solve(n, &cost).to_vec();
            assert!(is_permutation(&a), "{a:?}");
            let best = brute_force(n, &cost);
            assert!(
                (total(n, &cost, &a) - best).abs() < 1e-12,
                "trial {trial}: {} vs {best}",
                total(n, &cost, &a)
            );
        }
    }

    #[test]
    fn constant_and_identity_like_matrices() {
        let n = 50;
        let a = solve(n, &vec![1.0; n * n]);
        assert!(is_permutation(&a));
        let cost: Vec<f64> = (0..n * n)
            .map(|k| if k / n == k % n { 0.0 } else { 1.0 })
            .collect();
        assert_eq!(solve(n, &cost), (0..n).collect::<Vec<_>>());
        assert!(solve(0, &[]).is_empty());
    }
}

//! Planners behind one trait: random shooting, CEM, projected gradient descent (Adam), L-BFGS
//! with a backtracking line search, and the paper's default, random shooting refined by L-BFGS.
//!
//! All of them search the unit box of [`Bounds`] (5 coordinates per grip), so one step size fits
//! every parameter, and all stop at the same budget of rollouts, so they compare at equal cost.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::action::{Bounds, Plan, RZ};
use crate::error::{PlannerError, Result};
use crate::objective::Objective;

mod gradient;
use gradient::{gradient_descent, lbfgs};

/// The planners by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlannerKind {
    /// Uniform grips, no model (a baseline).
    Random,
    /// Random shooting: the best of uniform samples.
    Rs,
    /// The cross-entropy method.
    Cem,
    /// Projected gradient descent with Adam from random starts.
    Gd,
    /// Projected L-BFGS with a backtracking line search from random starts.
    Lbfgs,
    /// Random shooting, its best few refined by L-BFGS (the paper's default).
    RsLbfgs,
}

impl PlannerKind {
    /// Every planner, in the order of the optimiser comparison.
    pub const ALL: [PlannerKind; 6] = [
        PlannerKind::Random,
        PlannerKind::Rs,
        PlannerKind::Cem,
        PlannerKind::Gd,
        PlannerKind::Lbfgs,
        PlannerKind::RsLbfgs,
    ];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            PlannerKind::Random => "random",
            PlannerKind::Rs => "rs",
            PlannerKind::Cem => "cem",
            PlannerKind::Gd => "gd",
            PlannerKind::Lbfgs => "lbfgs",
            PlannerKind::RsLbfgs => "rs-lbfgs",
        }
    }

    /// Parses a command-line name.
    pub fn parse(s: &str) -> Option<PlannerKind> {
        PlannerKind::ALL.into_iter().find(|k| k.name() == s)
    }
}

/// Budgets and settings of every planner. `Default` plans a two-grip look-ahead in about 10 s on
/// two cores with the shipped model (a two-grip forward rollout about 40 ms in batches of 64):
/// CEM whose first population of 64 is the best of 2048 random plans ranked by the model's grip
/// field, then three more rounds of 64 from its refitted Gaussian. It closes as much of the
/// benchmark's gap as the paper's random shooting with L-BFGS, and more of the paper's five, in
/// three quarters of the time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Which planner.
    pub kind: PlannerKind,
    /// Rollouts each plan may spend (a gradient evaluation counts as the objective's
    /// `gradient_cost`). 256: with the shipped model on 2 cores, a few seconds a plan of one grip
    /// by CEM and about 10 s a plan of two (BENCHMARKS.md); the paper's planner spends 320 × 3
    /// simulations and L-BFGS.
    pub budget: f64,
    /// Seed; a plan is a deterministic function of it and the inputs.
    pub seed: u64,
    /// CEM: refits of the sampling distribution.
    pub cem_iterations: usize,
    /// CEM: fraction of each population kept as elites.
    pub cem_elite_fraction: f64,
    /// CEM: initial standard deviation, unit-box units.
    pub cem_initial_std: f64,
    /// Gradient descent and L-BFGS: random starts.
    pub starts: usize,
    /// Gradient descent: Adam's step size, unit-box units.
    pub gd_learning_rate: f64,
    /// L-BFGS: correction pairs remembered.
    pub lbfgs_memory: usize,
    /// L-BFGS: length of the first step, unit-box units.
    pub lbfgs_first_step: f64,
    /// L-BFGS: halvings of the step a line search tries (all in one batch) besides the full
    /// step.
    pub line_search_trials: usize,
    /// RS + L-BFGS: share of the budget spent on random shooting.
    pub rs_share: f64,
    /// RS + L-BFGS: best samples refined.
    pub refine: usize,
    /// RS, RS + L-BFGS and CEM: candidate plans ranked by the objective's cheap screen (the
    /// model folder's grip field), of which the best are rolled out as the random shooting's
    /// samples or CEM's first population. 2048: about 1 s a plan on 2 cores, outside the
    /// budget. Fewer than the samples, or an objective without a screen, draws the samples
    /// uniformly (CEM: from its initial Gaussian).
    pub screen: usize,
    /// The best plans to report beside the best ([`PlanOutcome::finalists`]), each unlike the
    /// others, for a second judge to choose from; 0 reports none.
    pub finalists: usize,
    /// How far apart finalists lie at least, as a fraction of one free parameter's range
    /// (0.05: 4 mm of a grip centre's 8 cm, 9° of `rz`): a finalist differs from every better
    /// one by more than this along some free parameter.
    pub finalist_separation: f32,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            kind: PlannerKind::Cem,
            budget: 256.0,
            seed: 0,
            cem_iterations: 4,
            cem_elite_fraction: 0.125,
            cem_initial_std: 0.3,
            starts: 1,
            gd_learning_rate: 0.05,
            lbfgs_memory: 5,
            lbfgs_first_step: 0.1,
            line_search_trials: 3,
            rs_share: 0.5,
            refine: 1,
            screen: 2048,
            finalists: 0,
            finalist_separation: 0.05,
        }
    }
}

impl PlannerConfig {
    /// Refuses settings no planner can run with.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, value: &dyn std::fmt::Display, rule: &'static str| {
            Err(PlannerError::Setting {
                field,
                value: value.to_string(),
                rule,
            })
        };
        if !(self.budget.is_finite() && self.budget >= 1.0) {
            return bad("budget", &self.budget, "be at least 1 rollout");
        }
        for (field, v) in [
            ("cem_iterations", self.cem_iterations),
            ("starts", self.starts),
            ("refine", self.refine),
        ] {
            if v == 0 {
                return bad(field, &v, "be at least 1");
            }
        }
        if !(self.cem_elite_fraction > 0.0 && self.cem_elite_fraction <= 1.0) {
            return bad(
                "cem_elite_fraction",
                &self.cem_elite_fraction,
                "lie in (0, 1]",
            );
        }
        if !(self.rs_share > 0.0 && self.rs_share < 1.0) {
            return bad("rs_share", &self.rs_share, "lie in (0, 1)");
        }
        if !(self.finalist_separation >= 0.0 && self.finalist_separation < 1.0) {
            return bad(
                "finalist_separation",
                &self.finalist_separation,
                "lie in [0, 1) (a fraction of a free parameter's range)",
            );
        }
        for (field, v) in [
            ("cem_initial_std", self.cem_initial_std),
            ("gd_learning_rate", self.gd_learning_rate),
            ("lbfgs_first_step", self.lbfgs_first_step),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, &v, "be positive");
            }
        }
        Ok(())
    }
}

/// The best cost found after so many rollouts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TracePoint {
    /// Rollouts spent.
    pub spent: f64,
    /// Best cost so far, m.
    pub best: f64,
}

/// What a planner found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanOutcome {
    /// The best plan.
    pub plan: Plan,
    /// Its cost under the objective, m (NaN for the random baseline, which evaluates nothing).
    pub cost: f64,
    /// Rollouts spent.
    pub spent: f64,
    /// Wall time, s.
    pub seconds: f64,
    /// Best cost over the search.
    pub trace: Vec<TracePoint>,
    /// Candidate plans ranked by the objective's screen (not counted in `spent`).
    #[serde(default)]
    pub screened: usize,
    /// With [`PlannerConfig::finalists`] K, the K lowest-cost plans evaluated, best first, each
    /// differing from every better one by more than [`PlannerConfig::finalist_separation`] of
    /// some free parameter's range; the first is [`PlanOutcome::plan`].
    #[serde(skip)]
    pub finalists: Vec<(Plan, f64)>,
}

/// A planner: finds a plan of the objective's horizon within `bounds`.
pub trait Planner {
    /// Its name.
    fn name(&self) -> &'static str;
    /// Plans.
    fn plan(&self, objective: &mut dyn Objective, bounds: &Bounds) -> Result<PlanOutcome>;
}

impl Planner for PlannerConfig {
    fn name(&self) -> &'static str {
        self.kind.name()
    }

    fn plan(&self, objective: &mut dyn Objective, bounds: &Bounds) -> Result<PlanOutcome> {
        self.validate()?;
        let start = Instant::now();
        let mut search = Search::new(objective, *bounds, self.budget);
        search.keep_evaluated = self.finalists > 0;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        match self.kind {
            PlannerKind::Random => {
                let u = Bounds::sample_unit(search.grips, &mut rng);
                search.best_u = u;
            }
            PlannerKind::Rs => {
                random_shooting(&mut search, self.budget, self.screen, &mut rng)?;
            }
            PlannerKind::Cem => cem(&mut search, self, &mut rng)?,
            PlannerKind::Gd => {
                let starts = search.random_starts(self.starts, &mut rng);
                gradient_descent(&mut search, self, starts)?;
            }
            PlannerKind::Lbfgs => {
                let starts = search.random_starts(self.starts, &mut rng);
                let grips = search.grips;
                let mut more = || Some(Bounds::sample_unit(grips, &mut rng));
                lbfgs(&mut search, self, starts, &mut more)?;
            }
            PlannerKind::RsLbfgs => {
                let samples = random_shooting(
                    &mut search,
                    self.rs_share * self.budget,
                    self.screen,
                    &mut rng,
                )?;
                let mut ranked: Vec<(f64, Vec<f32>)> = samples;
                ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
                let mut ranked = ranked.into_iter().map(|(c, u)| (u, Some(c)));
                let starts: Vec<(Vec<f32>, Option<f64>)> =
                    ranked.by_ref().take(self.refine).collect();
                // A run that stalls is replaced by the next best sample.
                let mut more = || ranked.next().map(|(u, _)| u);
                lbfgs(&mut search, self, starts, &mut more)?;
            }
        }
        if search.best_u.is_empty() {
            return Err(PlannerError::Config(format!(
                "the budget of {} rollouts allows no evaluation for {}",
                self.budget,
                self.kind.name()
            )));
        }
        let finalists = search.finalists(self.finalists, self.finalist_separation);
        Ok(PlanOutcome {
            plan: search.bounds.plan_of(&search.best_u),
            cost: search.best,
            spent: search.objective.spent(),
            seconds: start.elapsed().as_secs_f64(),
            trace: search.trace,
            screened: search.screened,
            finalists,
        })
    }
}

/// Costs of points of the unit box and the gradients there.
type CostsAndGradients = (Vec<f64>, Vec<Vec<f32>>);

/// An objective seen through the unit box, with the budget and the best plan so far.
struct Search<'a> {
    objective: &'a mut dyn Objective,
    bounds: Bounds,
    grips: usize,
    budget: f64,
    free: Vec<bool>,
    best: f64,
    best_u: Vec<f32>,
    trace: Vec<TracePoint>,
    screened: usize,
    /// Whether to keep every evaluation, for the finalists.
    keep_evaluated: bool,
    /// Every finite evaluation, when kept.
    evaluated: Vec<(f64, Vec<f32>)>,
}

impl<'a> Search<'a> {
    fn new(objective: &'a mut dyn Objective, bounds: Bounds, budget: f64) -> Search<'a> {
        let grips = objective.horizon();
        let free = (0..5 * grips).map(|i| bounds.free()[i % 5]).collect();
        let budget = budget + objective.spent();
        Search {
            objective,
            bounds,
            grips,
            budget,
            free,
            best: f64::NAN,
            best_u: Vec::new(),
            trace: Vec::new(),
            screened: 0,
            keep_evaluated: false,
            evaluated: Vec::new(),
        }
    }

    /// Up to `k` of the evaluated plans, lowest cost first, each apart from every better one
    /// by more than `separation` along some free parameter.
    fn finalists(&self, k: usize, separation: f32) -> Vec<(Plan, f64)> {
        let mut ranked: Vec<&(f64, Vec<f32>)> = self.evaluated.iter().collect();
        ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut kept: Vec<&(f64, Vec<f32>)> = Vec::new();
        for candidate in ranked {
            if kept.len() == k {
                break;
            }
            // `rz` wraps around: 0 and 1 of its unit range are one angle.
            let apart = |other: &&(f64, Vec<f32>)| {
                candidate
                    .1
                    .iter()
                    .zip(&other.1)
                    .zip(&self.free)
                    .enumerate()
                    .any(|(i, ((a, b), &free))| {
                        let d = (a - b).abs();
                        let d = if i % 5 == crate::action::RZ {
                            d.min(1.0 - d)
                        } else {
                            d
                        };
                        free && d > separation
                    })
            };
            if kept.iter().all(apart) {
                kept.push(candidate);
            }
        }
        kept.into_iter()
            .map(|(c, u)| (self.bounds.plan_of(u), *c))
            .collect()
    }

    fn left(&self) -> f64 {
        self.budget - self.objective.spent()
    }

    /// How many forward evaluations the budget still allows.
    fn forward_left(&self) -> usize {
        (self.left() + 1e-9).floor().max(0.0) as usize
    }

    /// How many gradient evaluations the budget still allows.
    fn gradients_left(&self) -> usize {
        (self.left() / self.objective.gradient_cost() + 1e-9)
            .floor()
            .max(0.0) as usize
    }

    fn random_starts(&self, k: usize, rng: &mut ChaCha8Rng) -> Vec<(Vec<f32>, Option<f64>)> {
        (0..k)
            .map(|_| (Bounds::sample_unit(self.grips, rng), None))
            .collect()
    }

    fn note(&mut self, us: &[Vec<f32>], costs: &[f64]) {
        for (u, &c) in us.iter().zip(costs) {
            if c.is_finite() && (self.best.is_nan() || c < self.best) {
                self.best = c;
                self.best_u = u.clone();
            }
            if self.keep_evaluated && c.is_finite() {
                self.evaluated.push((c, u.clone()));
            }
        }
        self.trace.push(TracePoint {
            spent: self.objective.spent(),
            best: self.best,
        });
    }

    fn costs(&mut self, us: &[Vec<f32>]) -> Result<Vec<f64>> {
        let plans: Vec<Plan> = us.iter().map(|u| self.bounds.plan_of(u)).collect();
        let costs = self.objective.costs(&plans)?;
        self.note(us, &costs);
        Ok(costs)
    }

    /// Costs and gradients in unit-box coordinates (zero along fixed parameters).
    fn gradients(&mut self, us: &[Vec<f32>]) -> Result<Option<CostsAndGradients>> {
        let plans: Vec<Plan> = us.iter().map(|u| self.bounds.plan_of(u)).collect();
        let Some((costs, grads)) = self.objective.costs_and_gradients(&plans)? else {
            return Ok(None);
        };
        self.note(us, &costs);
        let span = self.bounds.span();
        let unit = grads
            .iter()
            .map(|g| {
                g.iter()
                    .flatten()
                    .enumerate()
                    .map(|(i, &v)| {
                        if self.free[i] && v.is_finite() {
                            v * span[i % 5]
                        } else {
                            0.0
                        }
                    })
                    .collect()
            })
            .collect();
        Ok(Some((costs, unit)))
    }
}

/// The best `budget` of `screen` uniform samples by the objective's screen (or `budget` uniform
/// samples where it has none, or `screen` is no more), rolled out.
fn random_shooting(
    search: &mut Search<'_>,
    budget: f64,
    screen: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<(f64, Vec<f32>)>> {
    let n = ((budget + 1e-9).floor() as usize).min(search.forward_left());
    let mut us: Vec<Vec<f32>> = (0..n)
        .map(|_| Bounds::sample_unit(search.grips, rng))
        .collect();
    if screen > n && n > 0 {
        let more: Vec<Vec<f32>> = (n..screen)
            .map(|_| Bounds::sample_unit(search.grips, rng))
            .collect();
        let candidates: Vec<Vec<f32>> = us.iter().cloned().chain(more).collect();
        if let Some(best) = best_by_screen(search, candidates, n)? {
            us = best;
        }
    }
    let costs = search.costs(&us)?;
    Ok(costs.into_iter().zip(us).collect())
}

/// The best `n` of `candidates` (points of the unit box) by the objective's screen, ties to the
/// earlier; `None` where the objective has no screen.
fn best_by_screen(
    search: &mut Search<'_>,
    candidates: Vec<Vec<f32>>,
    n: usize,
) -> Result<Option<Vec<Vec<f32>>>> {
    let plans: Vec<Plan> = candidates
        .iter()
        .map(|u| search.bounds.plan_of(u))
        .collect();
    let Some(rank) = search.objective.screen(&plans)? else {
        return Ok(None);
    };
    let mut order: Vec<usize> = (0..candidates.len()).collect();
    order.sort_by(|&a, &b| rank[a].total_cmp(&rank[b]).then(a.cmp(&b)));
    search.screened += candidates.len();
    Ok(Some(
        order[..n.min(order.len())]
            .iter()
            .map(|&i| candidates[i].clone())
            .collect(),
    ))
}

/// Stream of the generator that draws CEM's screened candidates, apart from its Gaussian
/// draws, so that a CEM without a screen samples as it always did.
const CEM_SCREEN_STREAM: u64 = 0x4345_4d53;

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn cem(search: &mut Search<'_>, config: &PlannerConfig, rng: &mut ChaCha8Rng) -> Result<()> {
    let dims = 5 * search.grips;
    let population = (search.forward_left() / config.cem_iterations).max(1);
    let elites =
        ((population as f64 * config.cem_elite_fraction).round() as usize).clamp(1, population);
    let mut mean = vec![0.5f64; dims];
    let mut std = vec![config.cem_initial_std; dims];
    // With a screen, the first population is the screen's best of `screen` uniform plans.
    let mut first = None;
    if config.screen > population {
        let mut draws = rng.clone();
        draws.set_stream(CEM_SCREEN_STREAM);
        let candidates = (0..config.screen)
            .map(|_| Bounds::sample_unit(search.grips, &mut draws))
            .collect();
        first = best_by_screen(search, candidates, population)?;
    }
    for _ in 0..config.cem_iterations {
        let n = population.min(search.forward_left());
        if n == 0 {
            break;
        }
        let us: Vec<Vec<f32>> = match first.take() {
            Some(mut screened) => {
                screened.truncate(n);
                screened
            }
            None => (0..n)
                .map(|_| {
                    let mut u: Vec<f32> = (0..dims)
                        .map(|i| (mean[i] + std[i] * gaussian(rng)) as f32)
                        .collect();
                    Bounds::project_unit(&mut u);
                    u
                })
                .collect(),
        };
        let costs = search.costs(&us)?;
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| costs[a].total_cmp(&costs[b]));
        let elite: Vec<&Vec<f32>> = order.iter().take(elites).map(|&i| &us[i]).collect();
        for i in 0..dims {
            if i % 5 == RZ {
                // rz is periodic: the circular mean, and deviations taken around it.
                let (s, c) = elite.iter().fold((0.0, 0.0), |(s, c), u| {
                    let a = std::f64::consts::TAU * u[i] as f64;
                    (s + a.sin(), c + a.cos())
                });
                let m = (s.atan2(c) / std::f64::consts::TAU).rem_euclid(1.0);
                let var = elite
                    .iter()
                    .map(|u| {
                        let d = (u[i] as f64 - m + 0.5).rem_euclid(1.0) - 0.5;
                        d * d
                    })
                    .sum::<f64>()
                    / elite.len() as f64;
                mean[i] = m;
                std[i] = var.sqrt().max(0.02);
            } else {
                let m = elite.iter().map(|u| u[i] as f64).sum::<f64>() / elite.len() as f64;
                let var = elite.iter().map(|u| (u[i] as f64 - m).powi(2)).sum::<f64>()
                    / elite.len() as f64;
                mean[i] = m;
                std[i] = var.sqrt().max(0.02);
            }
        }
    }
    Ok(())
}

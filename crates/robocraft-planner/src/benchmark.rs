//! The shaping benchmark's tables: each target's outcome, their summaries over all targets and
//! over the paper's five, and the optimiser comparison, with their Markdown.

use serde::{Deserialize, Serialize};

pub use robocraft_geom::metrics::mean_std;

use crate::planners::TracePoint;

/// The paper's five targets.
pub const PAPER_FIVE: [&str; 5] = ["C", "E", "Y", "Z", "heart"];

/// The seeds each planner plans with in the optimiser comparison.
pub const COMPARISON_SEEDS: [u64; 3] = [0, 1, 2];

/// One target's shaping outcome: the fields of its `result.json` the tables read. Distances
/// are in particle spacings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetRow {
    /// The target's name.
    pub target: String,
    /// Grips executed.
    pub grips: usize,
    /// Final CD, EMD and HD of the true particles against the target.
    pub cd_s: f64,
    /// Final EMD.
    pub emd_s: f64,
    /// Final HD.
    pub hd_s: f64,
    /// The untouched object's CD.
    pub initial_cd_s: f64,
    /// The untouched object's EMD.
    pub initial_emd_s: f64,
    /// The untouched object's HD, where recorded.
    #[serde(default)]
    pub initial_hd_s: Option<f64>,
    /// The target's sampling floor (CD), where known.
    #[serde(default)]
    pub floor_cd_s: Option<f64>,
    /// The target's sampling floor (EMD), where known.
    #[serde(default)]
    pub floor_emd_s: Option<f64>,
    /// The share of the gap closed by CD (DESIGN.md's `closed`), where the floor is known.
    #[serde(default)]
    pub closed_cd: Option<f64>,
    /// The share of the gap closed by EMD.
    #[serde(default)]
    pub closed_emd: Option<f64>,
    /// Voxel IoU at 1 cm after the grips.
    #[serde(default)]
    pub iou: Option<f64>,
    /// Voxel IoU at 1 cm untouched.
    #[serde(default)]
    pub initial_iou: Option<f64>,
    /// Planning time of each grip, s.
    pub plan_seconds: Vec<f64>,
}

/// One executed grip's scores as a run's `result.json` records them (`per_grip`), in
/// particle spacings: what a cut of the run reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GripScores {
    /// The observed cost the grip was planned from.
    pub observed_cost_s: f64,
    /// CD of the true particles after the grip.
    pub cd_s: f64,
    /// EMD after the grip.
    pub emd_s: f64,
    /// HD after the grip.
    pub hd_s: f64,
    /// Planning time, s.
    pub plan_seconds: f64,
}

/// Where a finished run is cut to read what it would have scored had it stopped earlier. The
/// loop decides each grip from what it has seen so far, so with a one-grip horizon a run cut
/// after `k` grips is the run of at most `k` grips, and a run cut by a rise is the run with
/// that `stop_rise`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Cut {
    /// After at most this many grips.
    Grips(usize),
    /// Before the first grip whose observed cost exceeds (1 + this) times the cost the
    /// previous grip was planned from (`MpcConfig::stop_rise`).
    Rise(f64),
    /// Before the first grip planned from an observed cost under this many spacings
    /// (`MpcConfig::stop_cost_spacings`); a run made under a higher one is not lengthened.
    Cost(f64),
}

impl Cut {
    /// Grips a run of `per_grip` keeps.
    pub fn keeps(&self, per_grip: &[GripScores]) -> usize {
        match *self {
            Cut::Grips(k) => k.min(per_grip.len()),
            Cut::Rise(rise) => (1..per_grip.len())
                .find(|&g| {
                    per_grip[g].observed_cost_s > (1.0 + rise) * per_grip[g - 1].observed_cost_s
                })
                .unwrap_or(per_grip.len()),
            Cut::Cost(stop) => per_grip
                .iter()
                .position(|g| g.observed_cost_s < stop)
                .unwrap_or(per_grip.len()),
        }
    }

    /// The words for a heading.
    pub fn describe(&self) -> String {
        match *self {
            Cut::Grips(1) => "cut after its first grip".into(),
            Cut::Grips(k) => format!("cut after at most {k} grips"),
            Cut::Rise(rise) => format!(
                "cut where the observed cost rose more than {} %",
                100.0 * rise
            ),
            Cut::Cost(stop) => format!("cut where the observed cost fell under {stop} spacings"),
        }
    }
}

impl TargetRow {
    /// This run's row had it stopped after its first `keep` grips, whose scores `per_grip`
    /// holds; `iou` is the voxel IoU of the state after them.
    /// A cut to no grip reads as the untouched object.
    pub fn cut(&self, per_grip: &[GripScores], keep: usize, iou: Option<f64>) -> TargetRow {
        let keep = keep.min(per_grip.len());
        let (cd_s, emd_s, hd_s) = match keep.checked_sub(1).map(|i| &per_grip[i]) {
            Some(g) => (g.cd_s, g.emd_s, g.hd_s),
            None if self.grips == 0 => (self.cd_s, self.emd_s, self.hd_s),
            None => (
                self.initial_cd_s,
                self.initial_emd_s,
                self.initial_hd_s.unwrap_or(f64::NAN),
            ),
        };
        let closed = |untouched: f64, end: f64, floor: Option<f64>| {
            floor.and_then(|fl| robocraft_geom::metrics::gap_closed(untouched, end, fl))
        };
        TargetRow {
            target: self.target.clone(),
            grips: keep,
            cd_s,
            emd_s,
            hd_s,
            closed_cd: closed(self.initial_cd_s, cd_s, self.floor_cd_s),
            closed_emd: closed(self.initial_emd_s, emd_s, self.floor_emd_s),
            iou,
            plan_seconds: per_grip[..keep].iter().map(|g| g.plan_seconds).collect(),
            ..self.clone()
        }
    }
}

/// Means and standard deviations over a set of targets.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Targets summarised.
    pub targets: usize,
    /// `closed` by CD over the targets whose floor is known.
    pub closed_cd: (f64, f64),
    /// `closed` by EMD.
    pub closed_emd: (f64, f64),
    /// Voxel IoU after and untouched.
    pub iou: (f64, f64),
    /// Voxel IoU untouched.
    pub initial_iou: (f64, f64),
    /// Final CD, EMD, HD, spacings.
    pub cd_s: (f64, f64),
    /// Final EMD.
    pub emd_s: (f64, f64),
    /// Final HD.
    pub hd_s: (f64, f64),
    /// Untouched CD.
    pub initial_cd_s: (f64, f64),
    /// Untouched EMD.
    pub initial_emd_s: (f64, f64),
    /// Planning time over every grip, s.
    pub plan_seconds: (f64, f64),
}

impl Summary {
    /// The summary of `rows`.
    pub fn of<'a>(rows: impl IntoIterator<Item = &'a TargetRow>) -> Summary {
        let rows: Vec<&TargetRow> = rows.into_iter().collect();
        let col =
            |f: fn(&TargetRow) -> f64| mean_std(&rows.iter().map(|r| f(r)).collect::<Vec<_>>());
        let opt = |f: fn(&TargetRow) -> Option<f64>| {
            mean_std(&rows.iter().filter_map(|r| f(r)).collect::<Vec<_>>())
        };
        let plans: Vec<f64> = rows.iter().flat_map(|r| r.plan_seconds.clone()).collect();
        Summary {
            targets: rows.len(),
            closed_cd: opt(|r| r.closed_cd),
            closed_emd: opt(|r| r.closed_emd),
            iou: opt(|r| r.iou),
            initial_iou: opt(|r| r.initial_iou),
            cd_s: col(|r| r.cd_s),
            emd_s: col(|r| r.emd_s),
            hd_s: col(|r| r.hd_s),
            initial_cd_s: col(|r| r.initial_cd_s),
            initial_emd_s: col(|r| r.initial_emd_s),
            plan_seconds: mean_std(&plans),
        }
    }
}

/// The benchmark's tables over every target shaped in a folder.
#[derive(Clone, Debug, Serialize)]
pub struct BenchmarkTables {
    /// Over all targets.
    pub all: Summary,
    /// Over the paper's five.
    pub paper_five: Summary,
    /// Each target.
    pub targets: Vec<TargetRow>,
}

fn pm(v: (f64, f64)) -> String {
    format!("{:.3} ± {:.3}", v.0, v.1)
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

fn num(v: Option<f64>) -> String {
    v.map_or("–".into(), |v| format!("{v:.3}"))
}

impl BenchmarkTables {
    /// The tables of `targets`.
    pub fn new(targets: Vec<TargetRow>) -> BenchmarkTables {
        BenchmarkTables {
            all: Summary::of(&targets),
            paper_five: Summary::of(
                targets
                    .iter()
                    .filter(|r| PAPER_FIVE.contains(&r.target.as_str())),
            ),
            targets,
        }
    }

    /// The summaries to tabulate, all targets' labelled `all`: the paper's five only where the
    /// folder has one of them (a mean over none is no figure).
    fn summaries<'a>(&'a self, all: &'a str) -> impl Iterator<Item = (&'a str, &'a Summary)> {
        [(all, &self.all), ("C, E, Y, Z, heart", &self.paper_five)]
            .into_iter()
            .filter(|(_, s)| s.targets > 0)
    }

    /// `results.md`: the share of the gap closed first, then each target. `title` heads it;
    /// `spacing` is the particle spacing, m.
    pub fn markdown(&self, title: &str, spacing: f64) -> String {
        let mut md = format!("# {title}\n\n");
        md.push_str(
            "The share of the gap to the target closed (`closed`: 0 untouched, 1 at the target's \
             sampling floor, below 0 worse than untouched), by CD and by EMD, and voxel IoU at 1 cm:\n\n\
             | targets | closed (CD) | closed (EMD) | IoU after | IoU before |\n|---|---|---|---|---|\n",
        );
        for (label, s) in self.summaries("all") {
            md.push_str(&format!(
                "| {label} ({}) | {} | {} | {} | {} |\n",
                s.targets,
                pm(s.closed_cd),
                pm(s.closed_emd),
                pm(s.iou),
                pm(s.initial_iou)
            ));
        }
        md.push_str(&format!(
            "\nPer target; distances in particle spacings ({:.2} mm), final true state against the \
             target.\n\n| target | grips | closed (CD) | closed (EMD) | IoU | CD | EMD | HD | CD before \
             | EMD before | CD floor | EMD floor | plan s/grip |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
            spacing * 1e3
        ));
        for r in &self.targets {
            // A target shaped with no grip planned none to time.
            let plan = if r.grips == 0 {
                "–".to_string()
            } else {
                format!("{:.1}", mean_std(&r.plan_seconds).0)
            };
            md.push_str(&format!(
                "| {} | {} | {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {} | {} | {plan} |\n",
                r.target,
                r.grips,
                num(r.closed_cd),
                num(r.closed_emd),
                num(r.iou),
                r.cd_s,
                r.emd_s,
                r.hd_s,
                r.initial_cd_s,
                r.initial_emd_s,
                num(r.floor_cd_s),
                num(r.floor_emd_s),
            ));
        }
        for (label, s) in self.summaries("mean") {
            md.push_str(&format!(
                "| **{label}** ({} targets) | | {} | {} | {} | {} | {} | {} | {} | {} | | | {} |\n",
                s.targets,
                pm(s.closed_cd),
                pm(s.closed_emd),
                pm(s.iou),
                pm(s.cd_s),
                pm(s.emd_s),
                pm(s.hd_s),
                pm(s.initial_cd_s),
                pm(s.initial_emd_s),
                pm(s.plan_seconds)
            ));
        }
        md
    }
}

/// Across planner seeds, the mean and standard deviation of each seed's mean over a set of
/// targets: the spread a single run cannot show.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SeedSpread {
    /// Targets in each seed's mean.
    pub targets: usize,
    /// `closed` by CD.
    pub closed_cd: (f64, f64),
    /// `closed` by EMD.
    pub closed_emd: (f64, f64),
    /// Voxel IoU after the grips.
    pub iou: (f64, f64),
    /// Mean planning time a grip, s.
    pub plan_seconds: (f64, f64),
}

impl SeedSpread {
    fn of(summaries: &[&Summary]) -> SeedSpread {
        let col =
            |f: fn(&Summary) -> f64| mean_std(&summaries.iter().map(|s| f(s)).collect::<Vec<_>>());
        SeedSpread {
            targets: summaries.first().map_or(0, |s| s.targets),
            closed_cd: col(|s| s.closed_cd.0),
            closed_emd: col(|s| s.closed_emd.0),
            iou: col(|s| s.iou.0),
            plan_seconds: col(|s| s.plan_seconds.0),
        }
    }
}

/// One benchmark run with each of several planner seeds, over the targets every seed shaped.
#[derive(Clone, Debug, Serialize)]
pub struct SeedTables {
    /// The planner seeds, in run order.
    pub seeds: Vec<u64>,
    /// The targets shaped under every seed, the first seed's order: the ones summarised.
    pub targets: Vec<String>,
    /// Targets some seed has not shaped (yet), left out of every figure.
    pub incomplete: Vec<String>,
    /// Each seed's tables over `targets`, in `seeds`' order.
    pub per_seed: Vec<BenchmarkTables>,
    /// Over all of `targets`.
    pub all: SeedSpread,
    /// Over the paper's five among them (none: no figure).
    pub paper_five: SeedSpread,
}

impl SeedTables {
    /// The tables of `runs`: each seed with the rows of the targets it shaped.
    pub fn new(runs: Vec<(u64, Vec<TargetRow>)>) -> SeedTables {
        let has = |rows: &[TargetRow], name: &str| rows.iter().any(|r| r.target == name);
        let mut targets = Vec::new();
        let mut incomplete = Vec::new();
        for (_, rows) in &runs {
            for r in rows {
                let name = &r.target;
                if targets.contains(name) || incomplete.contains(name) {
                    continue;
                }
                if runs.iter().all(|(_, rows)| has(rows, name)) {
                    targets.push(name.clone());
                } else {
                    incomplete.push(name.clone());
                }
            }
        }
        let seeds: Vec<u64> = runs.iter().map(|(s, _)| *s).collect();
        let per_seed: Vec<BenchmarkTables> = runs
            .into_iter()
            .map(|(_, rows)| {
                // Every seed's rows in one order, so the per-target table lines them up.
                let kept: Vec<TargetRow> = targets
                    .iter()
                    .filter_map(|t| rows.iter().find(|r| &r.target == t).cloned())
                    .collect();
                BenchmarkTables::new(kept)
            })
            .collect();
        let all: Vec<&Summary> = per_seed.iter().map(|t| &t.all).collect();
        let five: Vec<&Summary> = per_seed.iter().map(|t| &t.paper_five).collect();
        SeedTables {
            seeds,
            targets,
            incomplete,
            all: SeedSpread::of(&all),
            paper_five: SeedSpread::of(&five),
            per_seed,
        }
    }

    /// `results.md` of the seeds: the set means across seeds first, each seed's beside them,
    /// then each target's `closed` by seed. `title` heads it.
    pub fn markdown(&self, title: &str) -> String {
        let seeds = self
            .seeds
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join(", ");
        let mut md = format!("# {title}\n\n");
        md.push_str(&format!(
            "Planner seeds {seeds}, each a whole benchmark in its own folder (`seed-S/`). `closed` \
             (0 untouched, 1 at the target's sampling floor), by CD and by EMD, and voxel IoU at \
             1 cm: each seed's mean over the targets, then the mean ± standard deviation of those \
             means across seeds.\n\n| targets | closed (CD) | closed (EMD) | IoU after | plan \
             s/grip | each seed, CD / EMD |\n|---|---|---|---|---|---|\n"
        ));
        let sets = [
            (
                "all",
                &self.all,
                self.per_seed.iter().map(|t| &t.all).collect::<Vec<_>>(),
            ),
            (
                "C, E, Y, Z, heart",
                &self.paper_five,
                self.per_seed.iter().map(|t| &t.paper_five).collect(),
            ),
        ];
        for (label, spread, each) in sets {
            if spread.targets == 0 {
                continue;
            }
            let each = each
                .iter()
                .map(|s| {
                    format!(
                        "{} / {}",
                        num(finite(s.closed_cd.0)),
                        num(finite(s.closed_emd.0))
                    )
                })
                .collect::<Vec<_>>()
                .join("; ");
            md.push_str(&format!(
                "| {label} ({}) | {} | {} | {} | {} | {each} |\n",
                spread.targets,
                pm(spread.closed_cd),
                pm(spread.closed_emd),
                pm(spread.iou),
                pm(spread.plan_seconds),
            ));
        }
        if !self.incomplete.is_empty() {
            md.push_str(&format!(
                "\nLeft out, not shaped under every seed: {}.\n",
                self.incomplete.join(", ")
            ));
        }
        let heads: String = self.seeds.iter().map(|s| format!(" seed {s} |")).collect();
        let rule = "---|".repeat(self.seeds.len());
        md.push_str(&format!(
            "\nPer target, `closed` by CD then by EMD under each seed, and their mean:\n\n| target \
             |{heads} mean (CD) |{heads} mean (EMD) |\n|---|{rule}---|{rule}---|\n"
        ));
        for (i, target) in self.targets.iter().enumerate() {
            let rows: Vec<&TargetRow> = self.per_seed.iter().map(|t| &t.targets[i]).collect();
            let mut line = format!("| {target} |");
            for pick in [|r: &TargetRow| r.closed_cd, |r: &TargetRow| r.closed_emd] {
                let values: Vec<Option<f64>> = rows.iter().map(|r| pick(r)).collect();
                for v in &values {
                    line.push_str(&format!(" {} |", num(*v)));
                }
                let known: Vec<f64> = values.iter().flatten().copied().collect();
                let mean = (!known.is_empty()).then(|| mean_std(&known).0);
                line.push_str(&format!(" {} |", num(mean)));
            }
            md.push_str(&line);
            md.push('\n');
        }
        md
    }
}

/// One plan of the optimiser comparison.
#[derive(Clone, Debug, Serialize)]
pub struct ComparisonRun {
    /// The target.
    pub target: String,
    /// The planner's name.
    pub planner: String,
    /// Its seed.
    pub seed: u64,
    /// The model's cost of the best plan, m.
    pub cost: f64,
    /// The same in particle spacings.
    pub cost_s: f64,
    /// Rollouts spent.
    pub rollouts: f64,
    /// Planning time, s.
    pub seconds: f64,
    /// The best cost after so many rollouts.
    pub trace: Vec<TracePoint>,
}

/// One planner's mean over the comparison's targets and seeds.
#[derive(Clone, Debug, Serialize)]
pub struct ComparisonRow {
    /// The planner's name.
    pub planner: String,
    /// Mean cost, spacings.
    pub cost_s: f64,
    /// Its standard deviation.
    pub std: f64,
    /// Mean planning time, s.
    pub seconds: f64,
}

/// Each planner's row, in the order `planners` names them.
pub fn compare(runs: &[ComparisonRun], planners: &[&str]) -> Vec<ComparisonRow> {
    planners
        .iter()
        .map(|&p| {
            let sel: Vec<&ComparisonRun> = runs.iter().filter(|r| r.planner == p).collect();
            let (cost_s, std) = mean_std(&sel.iter().map(|r| r.cost_s).collect::<Vec<_>>());
            let (seconds, _) = mean_std(&sel.iter().map(|r| r.seconds).collect::<Vec<_>>());
            ComparisonRow {
                planner: p.to_string(),
                cost_s,
                std,
                seconds,
            }
        })
        .collect()
}

/// `comparison.md`: each planner's mean cost, its spread and its time.
pub fn comparison_markdown(rows: &[ComparisonRow], horizon: usize, budget: f64) -> String {
    let mut md = format!(
        "# Optimiser comparison: model cost (0.9·EMD + 0.1·CD, particle spacings) of the best \
         {horizon}-grip plan from the initial block, budget {budget} rollouts, seeds 0–2\n\n\
         | planner | mean cost | std | mean s |\n|---|---|---|---|\n"
    );
    for r in rows {
        md.push_str(&format!(
            "| {} | {:.3} | {:.3} | {:.1} |\n",
            r.planner, r.cost_s, r.std, r.seconds
        ));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(target: &str, closed: Option<f64>, cd: f64) -> TargetRow {
        TargetRow {
            target: target.into(),
            grips: 2,
            cd_s: cd,
            emd_s: 1.0,
            hd_s: 4.0,
            initial_cd_s: 2.0,
            initial_emd_s: 1.5,
            initial_hd_s: Some(4.5),
            floor_cd_s: closed.map(|_| 1.0),
            floor_emd_s: closed.map(|_| 0.6),
            closed_cd: closed,
            closed_emd: closed,
            iou: Some(0.5),
            initial_iou: Some(0.4),
            plan_seconds: vec![1.0, 3.0],
        }
    }

    #[test]
    fn summaries_leave_out_unknown_shares_and_the_paper_five_are_picked_by_name() {
        let t = BenchmarkTables::new(vec![
            row("C", Some(0.5), 1.5),
            row("A", Some(0.1), 1.9),
            row("my_cloud", None, 1.7),
        ]);
        assert_eq!(t.all.targets, 3);
        assert!((t.all.closed_cd.0 - 0.3).abs() < 1e-12);
        assert!((t.all.cd_s.0 - 1.7).abs() < 1e-12);
        assert_eq!(t.paper_five.targets, 1);
        assert_eq!(t.paper_five.closed_cd, (0.5, 0.0));
        assert_eq!(t.all.plan_seconds, (2.0, 1.0));
        let md = t.markdown("Shaping", 0.0067);
        assert!(md.find("closed (CD)").unwrap() < md.find("| C | 2 |").unwrap());
        assert!(md.contains("| my_cloud | 2 | – | – |"), "{md}");
        assert!(Summary::of(&[]).closed_cd.0.is_nan());
        // A folder without any of the paper's five has no row for them.
        let digits =
            BenchmarkTables::new(vec![row("7", Some(0.5), 1.5)]).markdown("Shaping", 0.0067);
        assert!(
            !digits.contains("heart") && !digits.contains("NaN"),
            "{digits}"
        );
        assert!(digits.contains("| all (1) |"), "{digits}");
    }

    #[test]
    fn seeds_are_averaged_over_the_targets_every_seed_shaped() {
        let seeds = SeedTables::new(vec![
            (0, vec![row("C", Some(0.2), 1.5), row("A", Some(0.4), 1.9)]),
            // Another order, and one target the first seed lacks.
            (
                1,
                vec![
                    row("A", Some(0.6), 1.9),
                    row("B", Some(0.9), 1.0),
                    row("C", Some(0.4), 1.5),
                ],
            ),
        ]);
        assert_eq!(seeds.seeds, vec![0, 1]);
        assert_eq!(seeds.targets, vec!["C".to_string(), "A".to_string()]);
        assert_eq!(seeds.incomplete, vec!["B".to_string()]);
        // Seed means 0.3 and 0.5: their mean 0.4, their spread 0.1.
        assert!((seeds.all.closed_cd.0 - 0.4).abs() < 1e-12);
        assert!((seeds.all.closed_cd.1 - 0.1).abs() < 1e-12);
        assert_eq!(seeds.all.targets, 2);
        // The paper's five among them is the C alone: 0.2 and 0.4.
        assert_eq!(seeds.paper_five.targets, 1);
        assert!((seeds.paper_five.closed_emd.0 - 0.3).abs() < 1e-12);
        assert!((seeds.paper_five.closed_emd.1 - 0.1).abs() < 1e-12);
        let md = seeds.markdown("Seeds");
        assert!(md.contains("| all (2) | 0.400 ± 0.100 |"), "{md}");
        assert!(md.contains("0.300 / 0.300; 0.500 / 0.500"), "{md}");
        assert!(
            md.contains("Left out, not shaped under every seed: B."),
            "{md}"
        );
        // Per target, seed columns in seed order, then the mean; CD first, then EMD.
        assert!(
            md.contains("| A | 0.400 | 0.600 | 0.500 | 0.400 | 0.600 | 0.500 |"),
            "{md}"
        );
        // A set with none of the paper's five has no row for them and no NaN.
        let digits = SeedTables::new(vec![
            (3, vec![row("7", Some(0.5), 1.5)]),
            (4, vec![row("7", None, 1.5)]),
        ]);
        let md = digits.markdown("Digits");
        assert!(!md.contains("heart") && !md.contains("NaN"), "{md}");
        assert!(md.contains("| 7 | 0.500 | – | 0.500 |"), "{md}");
    }

    fn grip(observed_cost_s: f64, cd_s: f64) -> GripScores {
        GripScores {
            observed_cost_s,
            cd_s,
            emd_s: cd_s - 0.5,
            hd_s: 3.0,
            plan_seconds: cd_s,
        }
    }

    #[test]
    fn a_cut_keeps_the_grips_before_it_and_scores_the_state_they_left() {
        // Observed costs 2.0, 1.9, 1.95 (a 2.6 % rise), 1.7 before the four grips.
        let per_grip = [
            grip(2.0, 1.9),
            grip(1.9, 1.95),
            grip(1.95, 1.7),
            grip(1.7, 1.6),
        ];
        assert_eq!(Cut::Grips(2).keeps(&per_grip), 2);
        assert_eq!(Cut::Grips(9).keeps(&per_grip), 4);
        // The rise before the third grip stops a rule of 2 %, not one of 3 %.
        assert_eq!(Cut::Rise(0.02).keeps(&per_grip), 2);
        assert_eq!(Cut::Rise(0.03).keeps(&per_grip), 4);
        assert_eq!(Cut::Rise(0.0).keeps(&[]), 0);
        // A stop cost of 1.92 spacings ends the run before the grip planned from 1.9.
        assert_eq!(Cut::Cost(1.92).keeps(&per_grip), 1);
        assert_eq!(Cut::Cost(1.8).keeps(&per_grip), 3);
        assert_eq!(Cut::Cost(1.0).keeps(&per_grip), 4);
        assert_eq!(Cut::Cost(9.0).keeps(&per_grip), 0);

        let mut full = row("C", Some(0.0), 1.6);
        full.grips = 4;
        full.initial_cd_s = 2.0;
        full.floor_cd_s = Some(1.0);
        full.initial_emd_s = 1.5;
        full.floor_emd_s = Some(0.5);
        let cut = full.cut(&per_grip, 2, Some(0.6));
        assert_eq!(
            (cut.grips, cut.cd_s, cut.emd_s, cut.hd_s),
            (2, 1.95, 1.45, 3.0)
        );
        // CD 2.0 → 1.95 of the gap to 1.0; EMD 1.5 → 1.45 of the gap to 0.5.
        assert!((cut.closed_cd.unwrap() - 0.05).abs() < 1e-12);
        assert!((cut.closed_emd.unwrap() - 0.05).abs() < 1e-12);
        assert_eq!((cut.iou, cut.initial_iou), (Some(0.6), Some(0.4)));
        assert_eq!(cut.plan_seconds, vec![1.9, 1.95]);
        // Cut at its last grip, a run scores as it ended.
        let whole = full.cut(&per_grip, 4, full.iou);
        assert_eq!((whole.grips, whole.cd_s), (4, 1.6));
        assert!((whole.closed_cd.unwrap() - 0.4).abs() < 1e-12);
        // A run that never gripped stays as it is; a cut to no grip is the untouched object.
        let mut none = row("O", Some(0.0), 2.0);
        none.grips = 0;
        none.emd_s = none.initial_emd_s;
        none.plan_seconds.clear();
        assert_eq!(none.cut(&[], 0, none.iou), none);
        let untouched = full.cut(&per_grip, 0, Some(0.4));
        assert_eq!((untouched.cd_s, untouched.closed_cd), (2.0, Some(0.0)));
        assert_eq!(untouched.hd_s, 4.5);
    }

    #[test]
    fn a_result_file_of_an_older_run_reads_without_the_new_fields() {
        let text = r#"{"target": "Z", "grips": 5, "cd_s": 1.4, "emd_s": 1.3, "hd_s": 4.3,
            "initial_cd_s": 1.86, "initial_emd_s": 1.91, "plan_seconds": [6.0], "planner": "rs"}"#;
        let r: TargetRow = serde_json::from_str(text).unwrap();
        assert_eq!((r.closed_cd, r.iou), (None, None));
    }

    #[test]
    fn the_comparison_averages_each_planner() {
        let run = |planner: &str, cost_s: f64| ComparisonRun {
            target: "C".into(),
            planner: planner.into(),
            seed: 0,
            cost: cost_s * 0.0067,
            cost_s,
            rollouts: 16.0,
            seconds: 2.0,
            trace: Vec::new(),
        };
        let rows = compare(
            &[run("rs", 1.0), run("rs", 2.0), run("cem", 3.0)],
            &["rs", "cem"],
        );
        assert_eq!((rows[0].cost_s, rows[0].std), (1.5, 0.5));
        assert_eq!(rows[1].cost_s, 3.0);
        assert!(comparison_markdown(&rows, 2, 16.0).contains("| rs | 1.500 | 0.500 | 2.0 |"));
    }
}

//! `robocraft benchmark`: every target of a set shaped, tabulated and drawn on one sheet, or the
//! optimiser comparison.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use robocraft_geom::io::write_atomic;
use robocraft_geom::metrics::voxel_iou;
use robocraft_geom::Points;
use robocraft_geom::PARTICLES;
use robocraft_planner::benchmark::{
    compare, comparison_markdown, BenchmarkTables, ComparisonRun, Cut, GripScores, SeedTables,
    TargetRow, COMPARISON_SEEDS,
};
use robocraft_planner::{ModelObjective, Objective, Planner, PlannerConfig, PlannerKind};
use robocraft_world::{Observe, World};

use crate::shape::{write_json, PlannerArg, ShapeSettings, Shaper, IOU_CELL};
use crate::targets::{contact_sheet, parse_names, SheetItem, TargetSet};

/// Arguments of `robocraft benchmark`.
#[derive(Args)]
pub struct BenchmarkArgs {
    /// Folder for one sub-folder per target, results.json and results.md.
    #[arg(long)]
    pub out: PathBuf,
    /// Which target set: letters (26 letters and 5 shapes), reachable (shapes that committed
    /// grip sequences make in the simulator), digits (glyphs no default was tuned on) or all.
    #[arg(long, value_enum, default_value_t = TargetSet::Letters)]
    pub set: TargetSet,
    /// `all` (the whole set) or comma-separated target names.
    #[arg(long, default_value = "all")]
    pub targets: String,
    /// The optimiser comparison: these planners (comma-separated, e.g. rs,cem,gd,lbfgs,rs-lbfgs)
    /// each plan from the initial object toward every target at the same budget, three seeds.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub planners: Vec<PlannerArg>,
    /// Repeat the whole benchmark with each of these planner seeds (comma-separated, e.g.
    /// 0,1,2; instead of --seed), each in `seed-S/` under --out, and tabulate the mean and
    /// spread across seeds in --out's results.md and results.json.
    #[arg(long, value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// Only targets i with i % N = I (I/N), so shards on many machines fill one folder.
    #[arg(long, default_value = "0/1")]
    pub shard: robocraft_data::collect::Shard,
    #[command(flatten)]
    pub settings: ShapeSettings,
    /// Shape nothing: tabulate the runs already in --out (each seed's folder with --seeds) as
    /// if each had stopped after at most K grips, into results-first-K-grips.md and .json. With
    /// one grip planned ahead (the default) that is the benchmark at --max-grips K.
    #[arg(long, value_name = "K", conflicts_with_all = ["cut_rise", "cut_stop"])]
    pub cut_grips: Option<usize>,
    /// Shape nothing: tabulate the runs already in --out as if each had stopped once a grip
    /// raised the observed cost by more than this fraction (what --stop-rise does), into
    /// results-rise-X.md and .json.
    #[arg(long, value_name = "FRACTION", conflicts_with = "cut_stop")]
    pub cut_rise: Option<f64>,
    /// Shape nothing: tabulate the runs already in --out as if each had stopped before the
    /// first grip planned from an observed cost under this many spacings (what --stop does;
    /// runs made under a higher --stop are not lengthened), into results-stop-X.md and .json.
    #[arg(long, value_name = "SPACINGS")]
    pub cut_stop: Option<f64>,
    /// Print results.json on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs `robocraft benchmark`.
pub fn run_benchmark(args: &BenchmarkArgs) -> Result<()> {
    let names = parse_names(&args.targets, args.set)?;
    if let Some(cut) = cut_of(args)? {
        return tabulate_cut(args, &names, cut);
    }
    if !args.seeds.is_empty() {
        return run_seeds(args, &names);
    }
    let shaper = Shaper::new(&args.settings)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    if !args.planners.is_empty() {
        return compare_planners(args, &shaper, &names);
    }
    let (_, results) = shape_set(args, &shaper, &names, &args.out)?;
    if args.json {
        println!("{results}");
    } else {
        eprintln!(
            "wrote {} and results.md",
            args.out.join("results.json").display()
        );
    }
    Ok(())
}

/// Every target of this shard shaped into `out` (those already there skipped), then the
/// folder's tables, results.json, results.md and contact sheet over whatever it holds.
fn shape_set(
    args: &BenchmarkArgs,
    shaper: &Shaper,
    names: &[String],
    out: &Path,
) -> Result<(BenchmarkTables, serde_json::Value)> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mine: Vec<&String> = names
        .iter()
        .enumerate()
        .filter(|(i, _)| args.shard.contains(*i))
        .map(|(_, n)| n)
        .collect();
    let total = Instant::now();
    for (k, name) in mine.iter().enumerate() {
        let dir = out.join(name.as_str());
        if dir.join("result.json").is_file() {
            tracing::info!(target = %name, "already shaped; skipped");
            continue;
        }
        let target = shaper.target(name)?;
        let t = Instant::now();
        let report = shaper.run(&target, &dir, true)?;
        eprintln!(
            "[{}/{}] {name}: CD {:.2} EMD {:.2} HD {:.2} spacings after {} grips ({:.0} s)",
            k + 1,
            mine.len(),
            report.row.cd_s,
            report.row.emd_s,
            report.row.hd_s,
            report.row.grips,
            t.elapsed().as_secs_f64()
        );
    }
    // The tables cover every target shaped in this folder, whichever shard shaped it.
    let mut rows: Vec<TargetRow> = Vec::new();
    for name in names {
        let path = out.join(name).join("result.json");
        if let Ok(text) = std::fs::read_to_string(&path) {
            let row: TargetRow = serde_json::from_str(&text)
                .with_context(|| format!("reading {}", path.display()))?;
            rows.push(row);
        }
    }
    let tables = BenchmarkTables::new(rows);
    let results = serde_json::json!({
        "planner": shaper.planner_name(),
        "observe": args.settings.observe.name(),
        "budget": shaper.planner.budget,
        "seconds": total.elapsed().as_secs_f64(),
        "all": tables.all,
        "paper_five": tables.paper_five,
        "targets": tables.targets,
    });
    write_json(&out.join("results.json"), &results)?;
    let md = tables.markdown(&title(args, shaper), shaper.spacing);
    write_atomic(&out.join("results.md"), md.as_bytes())
        .with_context(|| format!("writing {}", out.join("results.md").display()))?;
    results_sheet(out, &tables.targets)?;
    Ok((tables, results))
}

fn title(args: &BenchmarkArgs, shaper: &Shaper) -> String {
    format!(
        "Shaping benchmark: planner {}, observe {}, budget {} rollouts",
        shaper.planner_name(),
        args.settings.observe.name(),
        shaper.planner.budget
    )
}

/// `--seeds`: the benchmark once per planner seed, each in `seed-S/`, and the spread across
/// them in --out.
fn run_seeds(args: &BenchmarkArgs, names: &[String]) -> Result<()> {
    if !args.planners.is_empty() {
        bail!("--seeds repeats the benchmark; the optimiser comparison (--planners) has its own seeds");
    }
    let mut unique = args.seeds.clone();
    unique.sort_unstable();
    unique.dedup();
    if unique.len() != args.seeds.len() {
        bail!("--seeds names a seed twice: {:?}", args.seeds);
    }
    // One shaper, its settings checked before anything is written; only the planner's seed
    // changes from run to run.
    let mut shaper = Shaper::new(&args.settings)?;
    let heading = title(args, &shaper);
    let total = Instant::now();
    let mut runs = Vec::new();
    for (k, &seed) in args.seeds.iter().enumerate() {
        shaper.planner.seed = seed;
        eprintln!("seed {seed} ({}/{})", k + 1, args.seeds.len());
        let dir = args.out.join(format!("seed-{seed}"));
        let (tables, _) = shape_set(args, &shaper, names, &dir)?;
        runs.push((seed, tables.targets));
    }
    let seeds = SeedTables::new(runs);
    let results = serde_json::json!({
        "seconds": total.elapsed().as_secs_f64(),
        "seeds": seeds,
    });
    write_json(&args.out.join("results.json"), &results)?;
    let md = seeds.markdown(&format!("{heading}, {} planner seeds", args.seeds.len()));
    write_atomic(&args.out.join("results.md"), md.as_bytes())
        .with_context(|| format!("writing {}", args.out.join("results.md").display()))?;
    if args.json {
        println!("{results}");
    } else {
        eprint!("{md}");
    }
    Ok(())
}

/// The cut `--cut-grips`, `--cut-rise` or `--cut-stop` asks for, checked.
fn cut_of(args: &BenchmarkArgs) -> Result<Option<Cut>> {
    match (args.cut_grips, args.cut_rise, args.cut_stop) {
        (Some(0), _, _) => bail!("--cut-grips 0 keeps no grip; cut after at least 1"),
        (Some(k), _, _) => Ok(Some(Cut::Grips(k))),
        (None, Some(r), _) if !(r >= 0.0 && r.is_finite()) => {
            bail!("--cut-rise {r}: the rise is a fraction of the cost, at least 0")
        }
        (None, Some(r), _) => Ok(Some(Cut::Rise(r))),
        (None, None, Some(c)) if !(c >= 0.0 && c.is_finite()) => {
            bail!("--cut-stop {c}: the stop cost is a number of spacings, at least 0")
        }
        (None, None, Some(c)) => Ok(Some(Cut::Cost(c))),
        (None, None, None) => Ok(None),
    }
}

/// `--cut-grips`, `--cut-rise`, `--cut-stop`: the runs already in --out (or its `seed-S/` folders), each
/// cut where `cut` says, tabulated beside the full results.
fn tabulate_cut(args: &BenchmarkArgs, names: &[String], cut: Cut) -> Result<()> {
    if !args.planners.is_empty() {
        bail!("--cut-grips, --cut-rise and --cut-stop tabulate shaping runs, not the optimiser comparison (--planners)");
    }
    let stem = match cut {
        Cut::Grips(k) => format!("results-first-{k}-grips"),
        Cut::Rise(r) => format!("results-rise-{r}"),
        Cut::Cost(c) => format!("results-stop-{c}"),
    };
    let folders: Vec<(Option<u64>, PathBuf)> = if args.seeds.is_empty() {
        vec![(None, args.out.clone())]
    } else {
        args.seeds
            .iter()
            .map(|&s| (Some(s), args.out.join(format!("seed-{s}"))))
            .collect()
    };
    let mut runs = Vec::new();
    let mut spacing = None;
    let mut setting = String::new();
    for (seed, dir) in &folders {
        let mut rows = Vec::new();
        for name in names {
            let target_dir = dir.join(name);
            let path = target_dir.join("result.json");
            if !path.is_file() {
                continue;
            }
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("reading {}", path.display()))?;
            let run: CutSource = serde_json::from_str(&text)
                .with_context(|| format!("reading {} as a shaping result", path.display()))?;
            if run.per_grip.len() != run.row.grips {
                bail!(
                    "{}: {} grips but {} per-grip records; it cannot be cut",
                    path.display(),
                    run.row.grips,
                    run.per_grip.len()
                );
            }
            if run.horizon > 1 {
                tracing::warn!(
                    file = %path.display(),
                    horizon = run.horizon,
                    "planned more than one grip ahead: the cut's last grip looked past the cut"
                );
            }
            if let (Cut::Cost(cut), Some(stop)) = (cut, run.stop) {
                if cut < stop {
                    tracing::warn!(
                        file = %path.display(),
                        stop,
                        "made under a higher --stop: where that stopped the run, the cut does not \
                         lengthen it"
                    );
                }
            }
            spacing.get_or_insert(run.spacing);
            if setting.is_empty() {
                setting = format!("planner {}, budget {} rollouts", run.planner, run.budget);
            }
            let keep = cut.keeps(&run.per_grip);
            let iou = cut_iou(&target_dir, keep)?;
            rows.push(run.row.cut(&run.per_grip, keep, Some(iou)));
        }
        if rows.is_empty() {
            bail!(
                "{} holds no shaping result of the targets asked for; run the benchmark first",
                dir.display()
            );
        }
        runs.push((*seed, rows));
    }
    let title = format!("Shaping benchmark, {setting}, {}", cut.describe());
    let (results, md) = if args.seeds.is_empty() {
        let rows = runs.pop().map(|(_, rows)| rows).unwrap_or_default();
        let tables = BenchmarkTables::new(rows);
        let md = tables.markdown(&title, spacing.unwrap_or(f64::NAN));
        let json = serde_json::json!({
            "cut": cut, "all": tables.all, "paper_five": tables.paper_five, "targets": tables.targets,
        });
        (json, md)
    } else {
        let runs = runs
            .into_iter()
            .map(|(seed, rows)| (seed.unwrap_or_default(), rows))
            .collect();
        let seeds = SeedTables::new(runs);
        let md = seeds.markdown(&format!("{title}, {} planner seeds", args.seeds.len()));
        (serde_json::json!({"cut": cut, "seeds": seeds}), md)
    };
    write_json(&args.out.join(format!("{stem}.json")), &results)?;
    let md_path = args.out.join(format!("{stem}.md"));
    write_atomic(&md_path, md.as_bytes())
        .with_context(|| format!("writing {}", md_path.display()))?;
    if args.json {
        println!("{results}");
    } else {
        eprint!("{md}");
    }
    Ok(())
}

/// The fields of a target's `result.json` a cut reads.
#[derive(serde::Deserialize)]
struct CutSource {
    #[serde(flatten)]
    row: TargetRow,
    #[serde(default)]
    per_grip: Vec<GripScores>,
    horizon: usize,
    /// `--stop`, where the run recorded it.
    #[serde(default)]
    stop: Option<f64>,
    spacing: f64,
    planner: String,
    budget: f64,
}

/// Voxel IoU of a run's state after `keep` grips against its target.
fn cut_iou(dir: &Path, keep: usize) -> Result<f64> {
    let read = |file: String| -> Result<Points> {
        let path = dir.join(&file);
        Points::read(&path).with_context(|| format!("reading {}", path.display()))
    };
    let state = match keep {
        0 => read("initial.npy".into())?,
        k => read(format!("grip_{k}.npy"))?,
    };
    let target = read("target.npy".into())?;
    Ok(voxel_iou(&state, &target, IOU_CELL)?)
}

/// `contact_sheet.png`: every shaped target's final particles over its target, from the top,
/// at one scale, with the share of the CD gap closed beside its name.
fn results_sheet(out: &Path, rows: &[TargetRow]) -> Result<()> {
    let mut clouds = Vec::new();
    for row in rows {
        let dir = out.join(&row.target);
        let read = |file: &str| -> Result<Vec<[f32; 3]>> {
            let path = dir.join(file);
            Ok(Points::read(&path)
                .with_context(|| format!("reading {}", path.display()))?
                .into_inner())
        };
        let last = if row.grips == 0 {
            "initial.npy".to_string()
        } else {
            format!("grip_{}.npy", row.grips)
        };
        let score = row.closed_cd.map(|c| format!("{c:+.2}"));
        clouds.push((row.target.clone(), score, read(&last)?, read("target.npy")?));
    }
    if clouds.is_empty() {
        return Ok(());
    }
    let items: Vec<SheetItem> = clouds
        .iter()
        .map(|(name, score, end, target)| SheetItem {
            name: name.clone(),
            points: end,
            outline: None,
            under: Some(target),
            score: score.clone(),
        })
        .collect();
    contact_sheet(&items)?.write_png(&out.join("contact_sheet.png"))
}

/// The optimiser comparison: every planner plans from the initial object toward each target
/// with the same budget; the model's cost of the best plan, and what executing it gives.
fn compare_planners(args: &BenchmarkArgs, shaper: &Shaper, names: &[String]) -> Result<()> {
    let kinds: Vec<PlannerKind> = args
        .planners
        .iter()
        .map(|p| match p.kind() {
            (_, true) => bail!("--planners compares planners through the learned model, not sim"),
            (k, false) => Ok(k),
        })
        .collect::<Result<_>>()?;
    let model = match shaper.models.as_slice() {
        [] => {
            bail!("the optimiser comparison plans through the learned model; give a model planner")
        }
        [m] => m,
        _ => bail!("the optimiser comparison plans through one model; give one --model"),
    };
    let world = World::new(&shaper.scene, Observe::Gt, PARTICLES, 0)?;
    let start = world.true_particles()?;
    let mut bounds = shaper.mpc.action_space.bounds(&start)?;
    bounds.walls = Some(robocraft_planner::Walls::of(&shaper.scene));
    let mut rows: Vec<ComparisonRun> = Vec::new();
    for name in names {
        let target = shaper.target(name)?;
        for &kind in &kinds {
            for &seed in &COMPARISON_SEEDS {
                let config = PlannerConfig {
                    kind,
                    seed,
                    ..shaper.planner.clone()
                };
                let mut objective = ModelObjective::new(
                    model,
                    &start,
                    target.points(),
                    shaper.mpc.horizon,
                    shaper.mpc.weights,
                )?;
                let outcome = config.plan(&mut objective, &bounds)?;
                let cost = if outcome.cost.is_finite() {
                    outcome.cost
                } else {
                    objective.costs(std::slice::from_ref(&outcome.plan))?[0]
                };
                eprintln!(
                    "{name} {} seed {seed}: model cost {:.3} spacings, {:.0} rollouts, {:.1} s",
                    kind.name(),
                    cost / shaper.spacing,
                    outcome.spent,
                    outcome.seconds
                );
                rows.push(ComparisonRun {
                    target: name.clone(),
                    planner: kind.name().to_string(),
                    seed,
                    cost,
                    cost_s: cost / shaper.spacing,
                    rollouts: outcome.spent,
                    seconds: outcome.seconds,
                    trace: outcome.trace,
                });
            }
        }
    }
    let names: Vec<&str> = kinds.iter().map(|k| k.name()).collect();
    let summary = compare(&rows, &names);
    let md = comparison_markdown(&summary, shaper.mpc.horizon, shaper.planner.budget);
    let results = serde_json::json!({"budget": shaper.planner.budget, "horizon": shaper.mpc.horizon, "summary": summary, "runs": rows});
    write_json(&args.out.join("comparison.json"), &results)?;
    write_atomic(&args.out.join("comparison.md"), md.as_bytes())
        .with_context(|| format!("writing {}", args.out.join("comparison.md").display()))?;
    if args.json {
        println!("{results}");
    } else {
        eprint!("{md}");
    }
    Ok(())
}

//! `robocraft targets --out DIR [--set letters|reachable|digits|all]`: the benchmark's target
//! clouds.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use robocraft_geom::io::write_atomic;
use robocraft_geom::metrics::Scores;
use robocraft_shapes::{
    build_targets, canonical_name, digit_names, sampling_floor, target_names, Target, TargetParams,
};
use robocraft_sim::objects::fill_object;
use robocraft_sim::{Grip, Scene};
use robocraft_world::reachable;
use serde::Serialize;

use crate::plot::{Canvas, Panel};

/// Which targets: the 26 letters and 5 shapes, the shapes fixed grip sequences reach, the
/// digits, or all of them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TargetSet {
    /// The 26 letters and 5 other shapes.
    Letters,
    /// The shapes the committed grip sequences make in the simulator.
    Reachable,
    /// The ten digits: glyphs built by the letters' rule that no default was tuned on.
    Digits,
    /// All three sets.
    All,
}

impl TargetSet {
    /// The set's target names, letters first.
    pub fn names(self) -> Vec<String> {
        match self {
            TargetSet::Letters => target_names(),
            TargetSet::Reachable => reachable::names(),
            TargetSet::Digits => digit_names(),
            TargetSet::All => target_names()
                .into_iter()
                .chain(reachable::names())
                .chain(digit_names())
                .collect(),
        }
    }
}

/// The canonical name of any target, letter, shape or reachable, if `name` is one.
pub fn any_target_name(name: &str) -> Option<String> {
    canonical_name(name).or_else(|| {
        reachable::sequence(name).map(|_| {
            let bare = name.strip_prefix(reachable::PREFIX).unwrap_or(name);
            format!("{}{bare}", reachable::PREFIX)
        })
    })
}

/// `names` (comma-separated) resolved to canonical target names, or every name of `set` for
/// `all`.
pub fn parse_names(spec: &str, set: TargetSet) -> Result<Vec<String>> {
    if spec == "all" {
        return Ok(set.names());
    }
    spec.split(',')
        .map(|n| {
            any_target_name(n.trim()).with_context(|| {
                format!(
                    "`{n}` is not a target; valid names: all, {}",
                    TargetSet::All.names().join(", ")
                )
            })
        })
        .collect()
}

/// Arguments of `robocraft targets`.
#[derive(Args)]
pub struct TargetsArgs {
    /// Folder to write `<name>.npy`, `targets.json` and `contact_sheet.png` to.
    #[arg(long)]
    pub out: PathBuf,
    /// Particles per target (the paper's 300).
    #[arg(long, default_value_t = robocraft_geom::PARTICLES)]
    pub particles: usize,
    /// A preset or scene JSON whose object gives the targets' volume and centre.
    #[arg(long, default_value = "default")]
    pub scene: String,
    /// Height every target is extruded to, m (default: the scene's object's, so each target
    /// covers the object's volume over its height; 0.0213 gives the reference's 0.065² m²).
    #[arg(long)]
    pub height: Option<f64>,
    /// Seed of the interior samples.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Which set: letters (26 letters and 5 shapes), reachable (the shapes committed grip
    /// sequences make in the simulator, a minute each to simulate), digits (0–9, glyphs built
    /// by the letters' rule that no default was tuned on) or all.
    #[arg(long, value_enum, default_value_t = TargetSet::Letters)]
    pub set: TargetSet,
    /// Only these targets, comma-separated (the whole set otherwise).
    #[arg(long, default_value = "all")]
    pub targets: String,
    /// Print the index (targets.json) on stdout.
    #[arg(long)]
    pub json: bool,
}

/// `targets.json`: what was built and from what.
#[derive(Serialize)]
struct Index {
    scene: String,
    /// Object volume every target has, m³.
    volume: f64,
    /// World xy of every target's area centroid, m.
    center: [f64; 2],
    /// Extrusion height every target has, m.
    height: f64,
    particles: usize,
    seed: u64,
    targets: Vec<Entry>,
}

#[derive(Serialize)]
struct Entry {
    name: String,
    file: String,
    /// Extrusion height, m (letters and shapes).
    #[serde(skip_serializing_if = "Option::is_none")]
    height: Option<f64>,
    /// Outline area, m² (letters and shapes).
    #[serde(skip_serializing_if = "Option::is_none")]
    area: Option<f64>,
    /// Larger side of the bounding box from the top, m.
    span: f64,
    /// The target against a fresh sample of itself (the next seed): CD, EMD and HD, m. What a
    /// perfect shape scores; shaping's `closed` is measured against it.
    floor: Scores,
    /// The grips that make it (reachable targets).
    #[serde(skip_serializing_if = "Option::is_none")]
    grips: Option<Vec<Grip>>,
}

/// Larger side of a target's outline's bounding box, m.
fn span(t: &Target) -> f64 {
    let (lo, hi) = t.outline.bounds();
    (hi[0] - lo[0]).max(hi[1] - lo[1])
}

/// Larger side of the points' bounding box from the top, m.
fn points_span(points: &[[f32; 3]]) -> f64 {
    robocraft_geom::points::bounds(points).map_or(0.0, |(lo, hi)| {
        f64::from((hi[0] - lo[0]).max(hi[1] - lo[1]))
    })
}

/// The centre of the points' bounding box from the top, m.
fn points_center(points: &[[f32; 3]]) -> (f32, f32) {
    robocraft_geom::points::bounds(points).map_or((0.0, 0.0), |(lo, hi)| {
        (0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]))
    })
}

/// One target on a sheet: its name, its points, and its outline where it has one.
pub struct SheetItem<'a> {
    /// The panel's title.
    pub name: String,
    /// Particles drawn over the panel, coloured by height.
    pub points: &'a [[f32; 3]],
    /// A built-in target, whose surface is drawn beneath.
    pub outline: Option<&'a Target>,
    /// Particles drawn as light disks beneath (a shaping result's target); `points` are then
    /// drawn as dark dots over them.
    pub under: Option<&'a [[f32; 3]]>,
    /// A number shown at the title's right (a result's share of the gap closed).
    pub score: Option<String>,
}

/// The parameters a scene's object implies: its volume (as the simulator fills it), its height
/// unless `height` (m) is given, and its centre (the given centre of a box or cylinder, the
/// particles' centroid for a cloud).
pub fn params_for_scene(
    scene: &Scene,
    particles: usize,
    height: Option<f64>,
    seed: u64,
) -> Result<TargetParams> {
    let filled = fill_object(&scene.object.shape, scene.object.particles)
        .context("filling the scene's object to measure its volume")?;
    let [cx, cy] = filled.center_xy(&scene.object.shape);
    Ok(TargetParams {
        height: height.unwrap_or(filled.height(&scene.object.shape) as f64),
        volume: filled.volume() as f64,
        center: [cx as f64, cy as f64],
        particles,
        seed,
        ..TargetParams::default()
    })
}

/// Builds and writes the targets.
pub fn run(args: &TargetsArgs) -> Result<()> {
    let scene = Scene::resolve(&args.scene)
        .with_context(|| format!("loading the scene `{}`", args.scene))?;
    let params = params_for_scene(&scene, args.particles, args.height, args.seed)?;
    let names = parse_names(&args.targets, args.set)?;
    let (letters, reached): (Vec<String>, Vec<String>) =
        names.into_iter().partition(|n| canonical_name(n).is_some());
    let targets = build_targets(&letters, &params).context("building the targets")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut entries = Vec::new();
    for t in &targets {
        let file = format!("{}.npy", t.name);
        t.points
            .write(&args.out.join(&file))
            .with_context(|| format!("writing target {}", t.name))?;
        tracing::info!(target = %t.name, span = span(t), "wrote");
        entries.push(Entry {
            name: t.name.clone(),
            file,
            height: Some(t.height),
            area: Some(t.outline.area()),
            span: span(t),
            floor: sampling_floor(t, &params)
                .with_context(|| format!("sampling the floor of target {}", t.name))?,
            grips: None,
        });
    }
    let reached = reach_all(&reached, &scene, args.particles, args.seed)?;
    for (r, grips) in &reached {
        let file = format!("{}.npy", r.name);
        robocraft_geom::Points::new(r.points.clone())
            .write(&args.out.join(&file))
            .with_context(|| format!("writing target {}", r.name))?;
        entries.push(Entry {
            name: r.name.clone(),
            file,
            height: None,
            area: None,
            span: points_span(&r.points),
            floor: r.floor,
            grips: Some(grips.clone()),
        });
    }
    let items: Vec<SheetItem> = targets
        .iter()
        .map(|t| SheetItem {
            name: t.name.clone(),
            points: &t.points,
            outline: Some(t),
            under: None,
            score: None,
        })
        .chain(reached.iter().map(|(r, _)| SheetItem {
            name: r.name.clone(),
            points: &r.points,
            outline: None,
            under: None,
            score: None,
        }))
        .collect();
    contact_sheet(&items)?.write_png(&args.out.join("contact_sheet.png"))?;
    let index = Index {
        scene: scene.name.clone(),
        volume: params.volume,
        center: params.center,
        height: params.height,
        particles: params.particles,
        seed: params.seed,
        targets: entries,
    };
    if index.targets.is_empty() {
        bail!("no target selected");
    }
    let json = serde_json::to_string_pretty(&index)?;
    let path = args.out.join("targets.json");
    write_atomic(&path, json.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    if args.json {
        println!("{}", serde_json::to_string(&index)?);
    } else {
        eprintln!(
            "wrote {} targets of {:.1} cm³ ({} particles each) to {}",
            index.targets.len(),
            params.volume * 1e6,
            params.particles,
            args.out.display()
        );
    }
    Ok(())
}

/// Simulates each reachable target's grips, one after another (each simulation is parallel).
fn reach_all(
    names: &[String],
    scene: &Scene,
    particles: usize,
    seed: u64,
) -> Result<Vec<(reachable::Reached, Vec<Grip>)>> {
    if names.is_empty() {
        return Ok(Vec::new());
    }
    let bar = indicatif::ProgressBar::new(names.len() as u64).with_style(
        indicatif::ProgressStyle::with_template(
            "reaching targets {bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}] {msg}",
        )
        .expect("a valid template"),
    );
    let mut out = Vec::new();
    for name in names {
        bar.set_message(name.clone());
        let sequence = reachable::sequence(name)
            .with_context(|| format!("`{name}` is not a reachable target"))??;
        let reached = reachable::reach(&sequence, scene, particles, seed)
            .with_context(|| format!("simulating the grips of {name}"))?;
        tracing::info!(target = %name, grips = sequence.grips.len(), "reached");
        out.push((reached, sequence.grips));
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(out)
}

/// Panel side, px, and the least world width a panel shows, m.
const PANEL: usize = 180;
const PANEL_EXTENT: f32 = 0.09;
const LABEL: usize = 26;
/// The label's height with a score line under the name.
const SCORED_LABEL: usize = 46;

/// Targets (or results over their targets) from the top on one sheet, named, all at one scale
/// that shows the longest whole: a built-in target's surface (light blue) and its particles
/// coloured by height (darker is lower), or a result's particles (dark dots) over its target's
/// (light disks).
pub fn contact_sheet(items: &[SheetItem]) -> Result<Canvas> {
    let extent = items
        .iter()
        .map(|t| {
            let own = points_span(t.points);
            let under = t.under.map_or(0.0, points_span);
            own.max(under) as f32 + 0.01
        })
        .fold(PANEL_EXTENT, f32::max);
    let cols = 8.min(items.len()).max(1);
    let rows = items.len().div_ceil(cols);
    let label = if items.iter().any(|t| t.score.is_some()) {
        SCORED_LABEL
    } else {
        LABEL
    };
    let mut canvas = Canvas::new(cols * PANEL, rows * (PANEL + label), [250, 250, 248]);
    for (i, t) in items.iter().enumerate() {
        let (col, row) = (i % cols, i / cols);
        let origin = (col * PANEL, row * (PANEL + label));
        let center = match (t.outline, t.under) {
            (Some(o), _) => {
                let c = o.outline.centroid();
                (c[0] as f32, c[1] as f32)
            }
            (None, Some(u)) => points_center(u),
            (None, None) => points_center(t.points),
        };
        let panel = Panel {
            origin: (origin.0, origin.1 + label),
            size: PANEL,
            axes: (0, 1),
            center,
            extent,
        };
        canvas.rect(
            origin.0 + 2,
            origin.1 + label,
            PANEL - 4,
            PANEL - 2,
            [214, 214, 210],
        );
        if let Some(o) = t.outline {
            let grid = o.view_grid(0.0004, 0.01);
            canvas.top_view(&panel, &o.particle_view(&grid), [120, 160, 235], 0.6);
        }
        match t.under {
            Some(u) => {
                canvas.disks(&panel, u, 0.003, [190, 205, 235]);
                canvas.disks(&panel, t.points, 0.0011, [25, 60, 150]);
            }
            None => canvas.particles(&panel, t.points, 2, true),
        }
        if let Some(score) = &t.score {
            canvas.text(
                origin.0 as f32 + 8.0,
                origin.1 as f32 + 40.0,
                18.0,
                score,
                [40, 40, 40],
            );
        }
        canvas.text(
            origin.0 as f32 + 8.0,
            origin.1 as f32 + 20.0,
            19.0,
            &t.name,
            [40, 40, 40],
        );
        canvas.scale_bar(&panel, 0.01);
    }
    Ok(canvas)
}

//! `robocraft targets --out DIR [--particles N] [--scene NAME]`: the benchmark's target clouds.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use robocraft_geom::io::write_atomic;
use robocraft_geom::metrics::Scores;
use robocraft_shapes::{
    build_targets, canonical_name, sampling_floor, target_names, Target, TargetParams,
};
use robocraft_sim::objects::fill_object;
use robocraft_sim::Scene;
use serde::Serialize;

use crate::plot::{Canvas, Lettering, Panel};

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
    /// Only these targets, comma-separated (all 31 otherwise).
    #[arg(long, value_delimiter = ',')]
    pub targets: Vec<String>,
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
    /// Extrusion height, m.
    height: f64,
    /// Outline area, m².
    area: f64,
    /// Larger side of the outline's bounding box, m.
    span: f64,
    /// The target against a fresh sample of itself (the next seed): CD, EMD and HD, m. What a
    /// perfect shape scores; shaping's `closed` is measured against it.
    floor: Scores,
}

/// Larger side of a target's outline's bounding box, m.
fn span(t: &Target) -> f64 {
    let (lo, hi) = t.outline.bounds();
    (hi[0] - lo[0]).max(hi[1] - lo[1])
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
    let names = if args.targets.is_empty() {
        target_names()
    } else {
        let mut names = Vec::new();
        for n in &args.targets {
            match canonical_name(n) {
                Some(c) => names.push(c),
                None => bail!(
                    "`{n}` is not a target; valid names: {}",
                    target_names().join(", ")
                ),
            }
        }
        names
    };
    let targets = build_targets(&names, &params).context("building the targets")?;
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
            height: t.height,
            area: t.outline.area(),
            span: span(t),
            floor: sampling_floor(t, &params)
                .with_context(|| format!("sampling the floor of target {}", t.name))?,
        });
    }
    contact_sheet(&targets)?.write_png(&args.out.join("contact_sheet.png"))?;
    let index = Index {
        scene: scene.name.clone(),
        volume: params.volume,
        center: params.center,
        height: params.height,
        particles: params.particles,
        seed: params.seed,
        targets: entries,
    };
    let json = serde_json::to_string_pretty(&index)?;
    let path = args.out.join("targets.json");
    write_atomic(&path, json.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    if args.json {
        println!("{}", serde_json::to_string(&index)?);
    } else {
        eprintln!(
            "wrote {} targets of {:.1} cm³ ({} particles each) to {}",
            targets.len(),
            params.volume * 1e6,
            params.particles,
            args.out.display()
        );
    }
    Ok(())
}

/// Panel side, px, and the least world width a panel shows, m.
const PANEL: usize = 180;
const PANEL_EXTENT: f32 = 0.09;
const LABEL: usize = 26;

/// All targets from the top on one sheet: the surface their particles make (light) and the
/// particles coloured by height (darker is lower), named, all at one scale that shows the
/// longest whole.
fn contact_sheet(targets: &[Target]) -> Result<Canvas> {
    let extent = targets
        .iter()
        .map(|t| span(t) as f32 + 0.01)
        .fold(PANEL_EXTENT, f32::max);
    let cols = 8.min(targets.len()).max(1);
    let rows = targets.len().div_ceil(cols);
    let mut canvas = Canvas::new(cols * PANEL, rows * (PANEL + LABEL), [250, 250, 248]);
    let letters = Lettering::new()?;
    for (i, t) in targets.iter().enumerate() {
        let (col, row) = (i % cols, i / cols);
        let origin = (col * PANEL, row * (PANEL + LABEL));
        let panel = Panel {
            origin: (origin.0, origin.1 + LABEL),
            size: PANEL,
            axes: (0, 1),
            center: {
                let c = t.outline.centroid();
                (c[0] as f32, c[1] as f32)
            },
            extent,
        };
        canvas.rect(
            origin.0 + 2,
            origin.1 + LABEL,
            PANEL - 4,
            PANEL - 2,
            [214, 214, 210],
        );
        let grid = t.view_grid(0.0004, 0.01);
        canvas.top_view(&panel, &t.particle_view(&grid), [120, 160, 235], 0.6);
        canvas.particles(&panel, &t.points, 2, true);
        letters.draw(
            &mut canvas,
            origin.0 as f64 + 8.0,
            origin.1 as f64 + 20.0,
            14.0,
            &t.name,
            [40, 40, 40],
        );
        canvas.scale_bar(&panel, 0.01);
    }
    Ok(canvas)
}

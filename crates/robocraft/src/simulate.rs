//! `robocraft simulate --grips G.json --out DIR [--scene S] [--particles N] [--png] [--json]`.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use robocraft_data::{record_episode, GripSource, RecordEvent, RecordSpec, TRACKED};
use robocraft_sim::grip::finger_shape;
use robocraft_sim::{ColliderShape, GripList, GripPhase, Scene};

use crate::plot::{Canvas, TopSide};

/// Arguments of `robocraft simulate`.
#[derive(Args)]
pub struct SimulateArgs {
    /// Grip sequence, `{"grips": [{"x", "y", "z", "rz", "d"}, ...]}` (world frame, m, rad).
    #[arg(long)]
    pub grips: PathBuf,
    /// Episode folder to write.
    #[arg(long)]
    pub out: PathBuf,
    /// A preset (default, plasticinelab) or a scene JSON file.
    #[arg(long, default_value = "default")]
    pub scene: String,
    /// Material points to fill the object with (the scene's count otherwise).
    #[arg(long)]
    pub particles: Option<usize>,
    /// Write a top and a side view after each grip to DIR/png/.
    #[arg(long)]
    pub png: bool,
    /// Print {"particles", "substeps", "frames", "sim_seconds", "wall_seconds"} on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs the grips and writes the episode.
pub fn run(args: &SimulateArgs) -> Result<()> {
    let mut scene = Scene::resolve(&args.scene)
        .with_context(|| format!("loading the scene `{}`", args.scene))?;
    if let Some(n) = args.particles {
        if n == 0 {
            bail!("--particles must be at least 1");
        }
        scene.object.particles = n;
    }
    let grips = GripList::load(&args.grips)?.grips;
    if grips.is_empty() {
        bail!("{}: the grip list is empty", args.grips.display());
    }
    for (i, g) in grips.iter().enumerate() {
        g.validate(i, &scene)
            .with_context(|| format!("checking {}", args.grips.display()))?;
    }
    let per_grip = scene.gripper.close_frames + scene.gripper.open_frames;
    let total_frames = 1 + per_grip * grips.len();
    tracing::info!(grips = grips.len(), frames = total_frames, "simulating");

    let bar = ProgressBar::new(total_frames as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} simulate [{bar:30}] {pos}/{len} frames {per_sec} eta {eta}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    if args.json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let png_dir = args.out.join("png");
    if args.png {
        std::fs::create_dir_all(&png_dir)
            .with_context(|| format!("creating {}", png_dir.display()))?;
    }

    let mut view: Option<View> = None;
    let mut closed_fingers = None;
    let spec = RecordSpec {
        scene: &scene,
        grips: GripSource::Fixed(&grips),
        seed: None,
        episode: None,
        tracked: TRACKED,
    };
    let episode = record_episode(&spec, &mut |event| {
        match event {
            RecordEvent::Frame(info, mpm) => {
                if view.is_none() {
                    view = Some(View::around(&mpm.positions()));
                }
                // The pictures show the fingers where they closed most, over the material after.
                if info.phase == GripPhase::Close {
                    closed_fingers = Some(info.fingers);
                }
                bar.inc(1);
            }
            RecordEvent::GripEnd { grip, mpm } => {
                if args.png {
                    let path = png_dir.join(format!("grip_{grip:02}.png"));
                    let fingers = closed_fingers
                        .map(|f| [0, 1].map(|i| finger_shape(&f[i], &scene.fingers[i])));
                    let v = view.expect("frame 0 precedes the first grip's end");
                    v.draw(&mpm.positions(), fingers.as_ref())
                        .write_png(&path)
                        .map_err(|e| format!("{e:#}"))?;
                }
            }
        }
        Ok(())
    })
    .context("simulating")?;
    bar.finish_and_clear();
    let wall = episode.meta.wall_seconds;
    let (substeps, sim_seconds) = (episode.meta.substeps, episode.meta.sim_seconds);
    let n_all = episode.meta.particles;
    episode
        .write(&args.out)
        .with_context(|| format!("writing the episode to {}", args.out.display()))?;
    let summary = serde_json::json!({
        "particles": n_all,
        "substeps": substeps,
        "frames": episode.frames(),
        "sim_seconds": sim_seconds,
        "wall_seconds": wall,
    });
    if args.json {
        println!("{summary}");
    } else {
        eprintln!(
            "{} frames of {} particles ({} substeps, {:.3} s simulated) in {:.1} s -> {}",
            episode.frames(),
            n_all,
            substeps,
            sim_seconds,
            wall,
            args.out.display()
        );
    }
    Ok(())
}

/// A fixed framing for all pictures of an episode: the initial object with a margin.
#[derive(Clone, Copy)]
struct View {
    center: [f32; 3],
    extent: f32,
}

impl View {
    fn around(points: &[[f32; 3]]) -> View {
        let (lo, hi) = robocraft_geom::points::bounds(points).unwrap_or(([0.0; 3], [0.0; 3]));
        let center = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
        let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max) + 0.05;
        View { center, extent }
    }

    fn draw(&self, points: &[[f32; 3]], fingers: Option<&[ColliderShape; 2]>) -> Canvas {
        let mut views = TopSide::new(self.center, self.extent);
        views.particles(points);
        if let Some(fingers) = fingers {
            for f in fingers {
                let (a, b, r, flat) = match f {
                    ColliderShape::Capsule(c) => (c.a, c.b, c.radius, false),
                    ColliderShape::Cylinder(c) => (c.a, c.b, c.radius, true),
                };
                let (a, b) = (a.into(), b.into());
                views.canvas.finger(&views.top, &a, &b, r, flat);
                views.canvas.finger(&views.side, &a, &b, r, flat);
            }
        }
        views.finish(0.01)
    }
}

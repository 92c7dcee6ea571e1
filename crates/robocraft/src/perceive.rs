//! `robocraft perceive` (one frame set, or every frame of a data root) and
//! `robocraft eval-perception` (the paper's Table I).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use robocraft_data::{frame_dir, Dataset, Episode};
use robocraft_geom::io::write_npy;
use robocraft_geom::metrics::EmdWorkspace;
use robocraft_geom::Points;
use robocraft_perception::evaluation::{step_chamfers, MotionFloor, STEP_LAGS};
use robocraft_perception::{Method, Perceiver, PerceptionParams, SurfaceMethod, TrackingParams};
use robocraft_rgbd::FrameSet;

use robocraft_geom::metrics::mean_std;

use crate::episodes::{frames_of, object_spacing, read_perceived, series_json, PERCEIVED};
use crate::plot::TopSide;

/// Which particles to make.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// The paper's: surface of object and fingers, shape and physics priors.
    Crop,
    /// The paper's patch-based baseline.
    Patch,
}

impl MethodArg {
    fn method(self) -> Method {
        match self {
            MethodArg::Crop => Method::Crop,
            MethodArg::Patch => Method::Patch,
        }
    }

    /// The per-episode output file of this method.
    fn file(self) -> &'static str {
        match self {
            MethodArg::Crop => PERCEIVED,
            MethodArg::Patch => "perceived_patch.npy",
        }
    }
}

/// Arguments of `robocraft perceive`.
#[derive(Args)]
pub struct PerceiveArgs {
    /// One RGBD frame set (cameras.json, <cam>_depth.png, <cam>_color.png, tools.json).
    #[arg(required_unless_present = "data", conflicts_with = "data")]
    pub frames: Option<PathBuf>,
    /// Particles out (.npy, (300, 3), world frame, m); with a frame set only.
    #[arg(long, requires = "frames")]
    pub out: Option<PathBuf>,
    /// The previous frame's particles, for the physics prior.
    #[arg(long, requires = "frames")]
    pub prev: Option<PathBuf>,
    /// Write a picture of each stage's output (top and side views) to DIR.
    #[arg(long, requires = "frames")]
    pub png: Option<PathBuf>,
    /// Every frame of every rendered episode under DIR, to perceived.npy (perceived_patch.npy).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// The paper's method (crop) or its patch-based baseline.
    #[arg(long, value_enum, default_value_t = MethodArg::Crop)]
    pub method: MethodArg,
    /// The surface of the crop method: space carving of the depth images (default, measured
    /// the better) or the paper's Poisson reconstruction of the oriented points.
    #[arg(long, value_enum, default_value_t = SurfaceArg::Carving)]
    pub surface: SurfaceArg,
    /// Carry the particles from frame to frame (moved with the shape's moments, then Lloyd
    /// iterations) instead of the paper's fresh farthest point sample each frame; crop only.
    #[arg(long)]
    pub track: bool,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
}

/// The crop method's surface.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SurfaceArg {
    /// Space carving of the four depth images.
    Carving,
    /// Poisson indicator of the object's and fingers' oriented points.
    Poisson,
}

/// Runs `perceive`.
pub fn run(args: &PerceiveArgs) -> Result<()> {
    let mut params = PerceptionParams::default();
    if args.surface == SurfaceArg::Poisson {
        params.surface = SurfaceMethod::Poisson(Default::default());
    }
    if args.track {
        if args.method != MethodArg::Crop {
            bail!("--track carries the crop method's particles; the patch baseline has none");
        }
        params.tracking = Some(TrackingParams::default());
    }
    let perceiver = Perceiver::new(params)?;
    match (&args.frames, &args.data) {
        (Some(frames), None) => one(args, &perceiver, frames),
        (None, Some(data)) => all(args, &perceiver, data),
        _ => bail!("give a frame set or --data DIR"),
    }
}

fn one(args: &PerceiveArgs, perceiver: &Perceiver, frames: &Path) -> Result<()> {
    let out = args
        .out
        .as_ref()
        .context("--out P.npy is needed with a frame set")?;
    let start = Instant::now();
    let set = FrameSet::read(frames).with_context(|| format!("reading {}", frames.display()))?;
    let prev = match &args.prev {
        Some(p) => Some(Points::read(p).context("reading --prev")?),
        None => None,
    };
    let result = perceiver
        .perceive(&set, prev.as_ref(), args.method.method())
        .with_context(|| format!("perceiving {}", frames.display()))?;
    for w in &result.warnings {
        tracing::warn!("{w}");
    }
    result
        .particles
        .write(out)
        .with_context(|| format!("writing {}", out.display()))?;
    let seconds = start.elapsed().as_secs_f64();
    if let Some(dir) = &args.png {
        stage_pictures(dir, &result)
            .with_context(|| format!("writing pictures to {}", dir.display()))?;
    }
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "particles": result.particles.len(),
                "object_points": result.stages.object.len(),
                "finger_points": result.stages.finger_points.len(),
                "used_previous": result.used_previous,
                "warnings": result.warnings,
                "seconds": seconds,
                "stage_ms": result.stages.times_ms.iter().map(|(k, v)| serde_json::json!({"stage": k, "ms": v})).collect::<Vec<_>>(),
            })
        );
    } else {
        eprintln!(
            "{} particles from {} object points in {:.0} ms -> {}",
            result.particles.len(),
            result.stages.object.len(),
            seconds * 1e3,
            out.display()
        );
    }
    Ok(())
}

/// Top and side views of each stage.
fn stage_pictures(dir: &Path, r: &robocraft_perception::Perception) -> Result<()> {
    std::fs::create_dir_all(dir)?;
    let s = &r.stages;
    let (lo, hi) = s.object.bounds().unwrap_or(([0.0; 3], [0.0; 3]));
    let center = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
    let extent = (0..2).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max) + 0.08;
    let draw = |name: &str, points: &[[f32; 3]], colors: Option<&[[u8; 3]]>| -> Result<()> {
        let mut views = TopSide::new(center, extent);
        match colors {
            Some(c) => views.colored_points(points, c),
            None => views.particles(points),
        }
        views.finish(0.01).write_png(&dir.join(name))
    };
    draw("1_merged.png", &s.merged.points, Some(&s.merged.colors))?;
    draw(
        "2_table_removed.png",
        &s.cropped.points,
        Some(&s.cropped.colors),
    )?;
    let mut seg: Vec<[f32; 3]> = s.object.to_vec();
    let mut seg_c = vec![[40, 90, 215]; s.object.len()];
    seg.extend(s.finger_points.iter());
    seg_c.extend(std::iter::repeat_n([210, 40, 40], s.finger_points.len()));
    draw("3_object_and_fingers.png", &seg, Some(&seg_c))?;
    // The same points for a viewer (MeshLab, Open3D) or another surface reconstruction.
    robocraft_geom::io::write_ply(
        &dir.join("3_object_and_fingers.ply"),
        &robocraft_geom::io::PlyCloud {
            points: Points::new(seg.clone()),
            colors: Some(seg_c.clone()),
            normals: None,
        },
        robocraft_geom::io::PlyEncoding::BinaryLittleEndian,
    )?;
    if !s.surface.is_empty() {
        draw("4_surface.png", &s.surface, None)?;
        draw("5_samples.png", &s.samples, None)?;
    }
    draw("6_particles.png", &r.particles, None)
}

fn rendered_episodes(data: &Path) -> Result<(Dataset, Vec<usize>)> {
    let ds = Dataset::open(data).with_context(|| format!("opening {}", data.display()))?;
    let rendered: Vec<usize> = (0..ds.len())
        .filter(|&i| ds.episodes[i].meta.frame_sets)
        .collect();
    if rendered.is_empty() {
        bail!(
            "{}: no episode has rendered frame sets (collect with --render)",
            data.display()
        );
    }
    Ok((ds, rendered))
}

/// The rendered episodes of `data` that also have the simulator's particles to score against.
fn scored_episodes(data: &Path) -> Result<(Dataset, Vec<usize>)> {
    let (ds, rendered) = rendered_episodes(data)?;
    let scored: Vec<usize> = rendered
        .into_iter()
        .filter(|&i| ds.episodes[i].has_ground_truth())
        .collect();
    if scored.is_empty() {
        bail!(
            "{}: no episode has the simulator's particles to score perception against (recorded \
             episodes have none)",
            data.display()
        );
    }
    Ok((ds, scored))
}

fn all(args: &PerceiveArgs, perceiver: &Perceiver, data: &Path) -> Result<()> {
    let (ds, rendered) = rendered_episodes(data)?;
    let file = args.method.file();
    let todo: Vec<usize> = rendered
        .iter()
        .copied()
        .filter(|&i| !ds.dirs[i].join(file).is_file())
        .collect();
    let frames: usize = todo.iter().map(|&i| ds.episodes[i].frames()).sum();
    let bar = ProgressBar::new(frames as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} perceive [{bar:30}] {msg} · {pos}/{len} frames · {per_sec} · eta {eta}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    if args.json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let mut warnings = 0usize;
    let start = Instant::now();
    for (n, &i) in todo.iter().enumerate() {
        bar.set_message(format!(
            "episodes {}/{}",
            n + (rendered.len() - todo.len()),
            rendered.len()
        ));
        let dir = &ds.dirs[i];
        let ep = &ds.episodes[i];
        let mut out: Vec<f32> = Vec::with_capacity(ep.frames() * 900);
        let mut prev: Option<Points> = None;
        for t in 0..ep.frames() {
            let fdir = frame_dir(dir, t);
            let set =
                FrameSet::read(&fdir).with_context(|| format!("reading {}", fdir.display()))?;
            let r = perceiver
                .perceive(&set, prev.as_ref(), args.method.method())
                .with_context(|| format!("perceiving {}", fdir.display()))?;
            for w in &r.warnings {
                bar.suspend(|| eprintln!("warning: {}: {w}", fdir.display()));
                warnings += 1;
            }
            out.extend(r.particles.to_flat());
            prev = Some(r.particles);
            bar.inc(1);
        }
        let n_particles = out.len() / (3 * ep.frames());
        write_npy(&dir.join(file), &[ep.frames(), n_particles, 3], &out)
            .with_context(|| format!("writing {}", dir.join(file).display()))?;
    }
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    let report = serde_json::json!({
        "episodes": todo.len(),
        "skipped": rendered.len() - todo.len(),
        "frames": frames,
        "seconds": seconds,
        "warnings": warnings,
    });
    if args.json {
        println!("{report}");
    } else {
        eprintln!(
            "perceived {frames} frames of {} episodes ({} already done) in {seconds:.1} s",
            todo.len(),
            rendered.len() - todo.len()
        );
    }
    Ok(())
}

/// Arguments of `robocraft eval-perception`.
#[derive(Args)]
pub struct EvalPerceptionArgs {
    /// A data root (or one episode) perceived with `robocraft perceive --data`.
    #[arg(long)]
    pub data: PathBuf,
    /// Frames a model step spans (the training's `--time-step`) for the motion floor: each
    /// grip's first perceived frame carried along the true motion, scored every this many
    /// frames against the perceived frames, as `eval` scores a model.
    #[arg(long, default_value_t = 4)]
    pub time_step: usize,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Default)]
struct Acc {
    /// Perceived against true particles, frame by frame, m.
    cd: Vec<f64>,
    emd: Vec<f64>,
    hd: Vec<f64>,
    /// CD between frames `STEP_LAGS[k]` apart within an episode, all such pairs.
    step_cd: [Vec<f64>; 2],
    floor: MotionFloor,
}

/// CD between each pair of frames `STEP_LAGS` apart, appended to `step_cd`.
fn push_step_cds(frames: &[Vec<[f32; 3]>], step_cd: &mut [Vec<f64>; 2]) -> Result<()> {
    for (out, cds) in step_cd.iter_mut().zip(step_chamfers(frames)?) {
        out.extend(cds);
    }
    Ok(())
}

/// `step<lag>_cd` (m) and `step<lag>_cd_s` (spacings), the mean over all frame pairs.
fn insert_step_cds(r: &mut serde_json::Value, step_cd: &[Vec<f64>; 2], spacing: f64) {
    for (lag, v) in STEP_LAGS.iter().zip(step_cd) {
        let m = if v.is_empty() {
            f64::NAN
        } else {
            mean_std(v).0
        };
        r[format!("step{lag}_cd")] = serde_json::json!(m);
        r[format!("step{lag}_cd_s")] = serde_json::json!(m / spacing);
    }
}

/// Runs `eval-perception`: CD, EMD and HD between perceived and true particles, both methods,
/// how far each moves from frame to frame (the true particles' own motion beside them), and
/// the motion floor: what a model that knew the true motion scores against these frames.
pub fn eval(args: &EvalPerceptionArgs) -> Result<()> {
    if args.time_step == 0 {
        bail!("--time-step must be at least 1 frame");
    }
    let (ds, rendered) = scored_episodes(&args.data)?;
    let mut results = serde_json::Map::new();
    let mut spacing = None;
    let mut true_step_cd: [Vec<f64>; 2] = Default::default();
    let mut truths = Vec::with_capacity(rendered.len());
    for &i in &rendered {
        let ep: &Episode = &ds.episodes[i];
        let frames = frames_of(&ep.gt, ep.tracked());
        push_step_cds(&frames, &mut true_step_cd)?;
        truths.push(frames);
    }
    let mut work = EmdWorkspace::new();
    for method in [MethodArg::Crop, MethodArg::Patch] {
        let mut acc = Acc::default();
        for (&i, truth) in rendered.iter().zip(&truths) {
            let path = ds.dirs[i].join(method.file());
            if !path.is_file() {
                continue;
            }
            let ep: &Episode = &ds.episodes[i];
            let perceived = read_perceived(&path, ep)?;
            if spacing.is_none() {
                spacing = Some(object_spacing(ep)?);
            }
            for (t, (a, b)) in perceived.iter().zip(truth).enumerate() {
                let sc = work
                    .scores(a, b)
                    .with_context(|| format!("{}: frame {t}", path.display()))?;
                acc.cd.push(sc.cd);
                acc.emd.push(sc.emd);
                acc.hd.push(sc.hd);
            }
            push_step_cds(&perceived, &mut acc.step_cd)?;
            acc.floor
                .add_episode(
                    &perceived,
                    truth,
                    &ep.grip_frames(),
                    args.time_step,
                    &mut work,
                )
                .with_context(|| format!("{}: the motion floor", path.display()))?;
        }
        if acc.cd.is_empty() {
            continue;
        }
        let s = spacing.expect("set with the first episode");
        let (cd, cd_std) = mean_std(&acc.cd);
        let (e, e_std) = mean_std(&acc.emd);
        let (hd, hd_std) = mean_std(&acc.hd);
        let mut r = serde_json::json!({
            "cd": cd, "cd_std": cd_std, "emd": e, "emd_std": e_std, "hd": hd, "hd_std": hd_std,
            "cd_s": cd / s, "cd_s_std": cd_std / s, "emd_s": e / s, "emd_s_std": e_std / s,
            "hd_s": hd / s, "hd_s_std": hd_std / s,
            "frames": acc.cd.len(),
        });
        insert_step_cds(&mut r, &acc.step_cd, s);
        r["motion_floor"] = series_json(&acc.floor.floor, s, true);
        r["one_step_floor"] = series_json(&acc.floor.one_step, s, false);
        r["still"] = series_json(&acc.floor.still, s, false);
        results.insert(format!("{method:?}").to_lowercase(), r);
    }
    if results.is_empty() {
        bail!(
            "{}: no perceived.npy or perceived_patch.npy (run robocraft perceive --data first)",
            args.data.display()
        );
    }
    let s = spacing.unwrap_or(0.0);
    let mut truth = serde_json::json!({});
    insert_step_cds(&mut truth, &true_step_cd, s);
    if args.json {
        let mut obj = results.clone();
        obj.insert("spacing".into(), serde_json::json!(s));
        obj.insert("time_step".into(), serde_json::json!(args.time_step));
        obj.insert("true".into(), truth);
        println!("{}", serde_json::Value::Object(obj));
    } else {
        eprintln!(
            "particle spacing s = {:.2} mm; against the true particles:",
            s * 1e3
        );
        eprintln!(
            "method  frames  CD (mm)        EMD (mm)       HD (mm)         CD / s         EMD / s        HD / s"
        );
        for (name, r) in &results {
            let g = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
            eprintln!(
                "{name:<7} {:>6}  {:.2} ± {:.2}    {:.2} ± {:.2}    {:.2} ± {:.2}    {:.3} ± {:.3}  {:.3} ± {:.3}  {:.3} ± {:.3}",
                r["frames"],
                g("cd") * 1e3,
                g("cd_std") * 1e3,
                g("emd") * 1e3,
                g("emd_std") * 1e3,
                g("hd") * 1e3,
                g("hd_std") * 1e3,
                g("cd_s"),
                g("cd_s_std"),
                g("emd_s"),
                g("emd_s_std"),
                g("hd_s"),
                g("hd_s_std")
            );
        }
        eprintln!("frame to frame, CD / s between frames 1 and 4 apart:");
        let rows = results.iter().map(|(k, v)| (k.as_str(), v));
        for (name, r) in rows.chain(std::iter::once(("true", &truth))) {
            let g = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
            eprintln!("{name:<7} {:.3} / {:.3}", g("step1_cd_s"), g("step4_cd_s"));
        }
        eprintln!(
            "against the perceived frames, every {} frames of each grip from its first, CD / EMD / HD / s:",
            args.time_step
        );
        for (name, r) in &results {
            for (what, key) in [
                (
                    "carried along the true motion: a model that knew it",
                    "motion_floor",
                ),
                ("held still", "still"),
                (
                    "the previous scored frame carried one step along the true motion",
                    "one_step_floor",
                ),
            ] {
                let g = |k: &str| r[key][k].as_f64().unwrap_or(f64::NAN);
                let part = |k: &str| r[key]["hd_parts_s"][k].as_f64().unwrap_or(f64::NAN);
                eprintln!(
                    "{name:<7} {:.3} / {:.3} / {:.3} ({:.3} + {:.3})  {what}",
                    g("cd_s"),
                    g("emd_s"),
                    g("hd_s"),
                    part("predicted"),
                    part("observed")
                );
            }
            let by_step: Vec<String> = r["motion_floor"]["horizon"]
                .as_array()
                .into_iter()
                .flatten()
                .map(|row| {
                    format!(
                        "{} {:.2}",
                        row["step"],
                        row["hd_s"].as_f64().unwrap_or(f64::NAN)
                    )
                })
                .collect();
            eprintln!(
                "{name:<7} the motion floor's HD / s by frames since the grip's first: {}",
                by_step.join(", ")
            );
        }
    }
    Ok(())
}

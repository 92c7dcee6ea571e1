//! `robocraft collect --episodes N --out DIR [--seed S] [--shard I/N] [--render]
//! [--grips-per-episode K] [--policy P]`: random-grip data collection.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::SyncSender;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use robocraft_data::{
    collect_shared, frame_dir, CollectConfig, CollectEvent, CollectSummary, GripPolicy, HookError,
    Shard,
};
use robocraft_render::noise::mix;
use robocraft_render::{default_rig, RenderParams, Renderer, RigParams, SceneState};
use robocraft_rgbd::{write_frame_set, ToolState};
use robocraft_sim::Scene;

/// Arguments of `robocraft collect`.
#[derive(Args)]
pub struct CollectArgs {
    /// Episodes in the whole collection (the paper's 50: 6,000 frames).
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// Folder to write `episode_<i>/` folders and `collect.json` into.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed: episode i's grips come from (seed, i) alone.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run only episodes i with i % N == I (e.g. 0/4 … 3/4 on four machines).
    #[arg(long, default_value = "0/1")]
    pub shard: Shard,
    /// Render each frame's four RGBD views to `episode_<i>/frames/<t>/`.
    #[arg(long)]
    pub render: bool,
    /// Grips per episode (the policy's: 5 for `shaping`, the paper's 3 for `centred`).
    #[arg(long)]
    pub grips_per_episode: Option<usize>,
    /// The behaviour policy: `shaping` (grips anywhere on the object's footprint and 1 cm
    /// past it, closing from 0.5 cm up to its width, each drawn from the state the last one
    /// left), `centred` (the paper's: within 1.5 cm of the centre, closing to 1.5–3.5 cm), or a
    /// policy JSON file (`{"kind": "shaping", "margin": …}`; `collect.json`'s `"policy"`).
    #[arg(long, default_value = "shaping")]
    pub policy: String,
    /// A preset or scene JSON file.
    #[arg(long, default_value = "default")]
    pub scene: String,
    /// Material points to fill the object with (the scene's count otherwise).
    #[arg(long)]
    pub particles: Option<usize>,
    /// Episodes simulated at once, each on its share of the cores (0: one per core). One
    /// simulation leaves part of two cores idle (phase barriers, serial binning); two
    /// single-threaded ones keep both busy. Any value gives the same data.
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// Print the run's totals as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Times of the rendering thread, s.
#[derive(Default)]
struct RenderTimes {
    render: f64,
    encode: f64,
}

/// Work for the rendering thread.
enum Job {
    /// Render one frame and write its frame set to `dir`.
    Frame {
        dir: PathBuf,
        positions: Vec<[f32; 3]>,
        particle_volume: f32,
        tools: Vec<ToolState>,
        noise_seed: u64,
    },
    /// Answer once every earlier frame is on disk, with the first error if one failed.
    Flush(std::sync::mpsc::Sender<Result<(), HookError>>),
}

/// Renders and writes frames until the channel closes. After a failure it skips frames and
/// reports the failure at the next flush.
fn render_worker(mut renderer: Renderer, inbox: std::sync::mpsc::Receiver<Job>) -> RenderTimes {
    let rig = renderer.cameras().to_vec();
    let mut times = RenderTimes::default();
    let mut failure: Option<HookError> = None;
    for job in inbox {
        match job {
            Job::Frame {
                dir,
                positions,
                particle_volume,
                tools,
                noise_seed,
            } => {
                if failure.is_some() {
                    continue;
                }
                let result = (|| -> Result<(), HookError> {
                    let shapes = tools
                        .iter()
                        .map(|t| t.shape())
                        .collect::<Result<Vec<_>, _>>()?;
                    let t0 = Instant::now();
                    let images = renderer.render(
                        &SceneState {
                            particles: &positions,
                            particle_volume,
                            fingers: &shapes,
                        },
                        noise_seed,
                    )?;
                    let t1 = Instant::now();
                    write_frame_set(&dir, &rig, &images, &tools)?;
                    times.render += (t1 - t0).as_secs_f64();
                    times.encode += t1.elapsed().as_secs_f64();
                    Ok(())
                })();
                if let Err(e) = result {
                    failure = Some(e);
                }
            }
            Job::Flush(reply) => {
                let _ = reply.send(failure.take().map_or(Ok(()), Err));
            }
        }
    }
    times
}

/// How a job that stopped because another failed reports it.
const STOPPED: &str = "stopped because another episode failed";

/// Handles one event of a simulation job: progress, and each frame handed to the renderer.
fn on_event(
    event: CollectEvent<'_>,
    args: &CollectArgs,
    scene: &Scene,
    jobs: &SyncSender<Job>,
    bar: &ProgressBar,
    done: &AtomicUsize,
    mine: usize,
) -> Result<(), HookError> {
    match event {
        CollectEvent::Skipped { frames, .. } => {
            let n = done.fetch_add(1, Ordering::Relaxed) + 1;
            // Skipped frames are not throughput: move the bar without counting them.
            bar.set_length(bar.length().unwrap_or(0).saturating_sub(frames as u64));
            bar.set_message(format!("episodes {n}/{mine}"));
        }
        CollectEvent::Started { episode, .. } => {
            tracing::info!(episode, "recording");
        }
        CollectEvent::Frame {
            episode,
            dir,
            info,
            mpm,
        } => {
            if args.render {
                let tools: Vec<ToolState> = info
                    .fingers
                    .iter()
                    .zip(&scene.fingers)
                    .enumerate()
                    .map(|(k, (pose, spec))| {
                        ToolState::finger(k, pose, spec.shape, spec.radius, spec.length)
                    })
                    .collect();
                // Each frame's noise from (seed, episode, frame): shards render alike.
                let noise_seed = mix(mix(args.seed ^ mix(episode as u64)) ^ info.index as u64);
                jobs.send(Job::Frame {
                    dir: frame_dir(dir, info.index),
                    positions: mpm.positions(),
                    particle_volume: mpm.particle_volume(),
                    tools,
                    noise_seed,
                })
                .map_err(|_| "the rendering thread stopped")?;
            }
            bar.inc(1);
        }
        CollectEvent::Recorded { .. } => {
            if args.render {
                // The episode's completion mark must follow its frame sets: the flush answers
                // once every frame sent before it (of any job) is on disk.
                let (reply, answer) = std::sync::mpsc::channel();
                jobs.send(Job::Flush(reply))
                    .map_err(|_| "the rendering thread stopped")?;
                answer
                    .recv()
                    .map_err(|_| "the rendering thread stopped")??;
            }
        }
        CollectEvent::Finished {
            episode, seconds, ..
        } => {
            let n = done.fetch_add(1, Ordering::Relaxed) + 1;
            bar.set_message(format!("episodes {n}/{mine}"));
            tracing::info!(episode, seconds, "episode written");
        }
    }
    Ok(())
}

/// A policy by name (`shaping`, `centred`) or from a JSON file.
pub fn resolve_policy(name: &str) -> Result<GripPolicy> {
    match name {
        "shaping" => Ok(GripPolicy::default()),
        "centred" => Ok(GripPolicy::centred()),
        path => {
            let text = std::fs::read_to_string(path).with_context(|| {
                format!("--policy `{path}` is neither `shaping`, `centred` nor a readable file")
            })?;
            serde_json::from_str(&text).with_context(|| format!("{path} is not a grip policy"))
        }
    }
}

/// Runs the collection.
pub fn run(args: &CollectArgs) -> Result<()> {
    let mut scene = Scene::resolve(&args.scene)
        .with_context(|| format!("loading the scene `{}`", args.scene))?;
    if let Some(n) = args.particles {
        anyhow::ensure!(n > 0, "--particles must be at least 1");
        scene.object.particles = n;
    }
    let policy = resolve_policy(&args.policy)?;
    let grips_per_episode = args
        .grips_per_episode
        .unwrap_or_else(|| policy.default_grips_per_episode());
    let config = CollectConfig {
        episodes: args.episodes,
        seed: args.seed,
        grips_per_episode,
        policy,
        scene: scene.clone(),
        render: args.render,
    };
    config
        .validate()
        .context("checking the collection settings")?;
    let renderer = if args.render {
        let cameras = default_rig(&RigParams::default()).context("building the camera rig")?;
        Some(Renderer::new(cameras, RenderParams::default()).context("building the renderer")?)
    } else {
        None
    };
    let mine = (0..args.episodes)
        .filter(|&i| args.shard.contains(i))
        .count();
    let per_grip = scene.gripper.close_frames + scene.gripper.open_frames;
    let frames_each = 1 + per_grip * grips_per_episode;
    let bar = ProgressBar::new((mine * frames_each) as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} collect [{bar:30}] {msg} · {pos}/{len} frames · {per_sec} · eta {eta}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    if args.json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let done = AtomicUsize::new(0);
    bar.set_message(format!("episodes 0/{mine}"));
    let cores = rayon::current_num_threads();
    let jobs = if args.jobs == 0 { cores } else { args.jobs }.clamp(1, mine.max(1));
    let threads_per_job = (cores / jobs).max(1);
    tracing::info!(jobs, threads_per_job, "simulating episodes in parallel");
    // The job whose episode failed first; the others stop at their next event.
    let first_failure = AtomicUsize::new(usize::MAX);
    // The jobs take this shard's episodes one at a time as they finish the last.
    let next = AtomicUsize::new(0);
    let start = Instant::now();
    // Frames are rendered and written on a worker thread while the simulators run on: they
    // leave part of the cores idle, which rendering fills. The channel is short, so a slow
    // disk holds the simulation back instead of memory filling up.
    let (jobs_tx, inbox) = std::sync::mpsc::sync_channel::<Job>(4);
    let (summaries, times) = std::thread::scope(|scope| -> Result<_> {
        // Rendering gets its own pool: sharing the simulator's, a worker that stole a frame's
        // shading held a substep's phase back until it was done (3 episodes: 72 s against
        // 83–88 s shared).
        let worker = renderer
            .map(|r| -> Result<_> {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(cores)
                    .thread_name(|i| format!("render-{i}"))
                    .build()
                    .context("starting the rendering threads")?;
                Ok(scope.spawn(move || pool.install(|| render_worker(r, inbox))))
            })
            .transpose()?;
        let runners: Vec<_> = (0..jobs)
            .map(|j| {
                let (tx, bar, done, first_failure, next, scene, config) = (
                    jobs_tx.clone(),
                    bar.clone(),
                    &done,
                    &first_failure,
                    &next,
                    &scene,
                    &config,
                );
                scope.spawn(move || -> Result<_> {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(threads_per_job)
                        .thread_name(move |i| format!("sim-{j}-{i}"))
                        .build()
                        .context("starting the simulation threads")?;
                    let mut hook = |event: CollectEvent<'_>| -> Result<(), HookError> {
                        if first_failure.load(Ordering::Relaxed) != usize::MAX {
                            return Err(STOPPED.into());
                        }
                        on_event(event, args, scene, &tx, &bar, done, mine)
                    };
                    let r = pool
                        .install(|| collect_shared(&args.out, config, args.shard, next, &mut hook));
                    if r.is_err() {
                        let _ = first_failure.compare_exchange(
                            usize::MAX,
                            j,
                            Ordering::Relaxed,
                            Ordering::Relaxed,
                        );
                    }
                    Ok(r)
                })
            })
            .collect();
        drop(jobs_tx);
        let mut summaries = Vec::with_capacity(jobs);
        for r in runners {
            summaries.push(r.join().expect("a simulation thread does not panic")?);
        }
        let times = match worker {
            Some(w) => w.join().expect("the rendering thread does not panic"),
            None => RenderTimes::default(),
        };
        Ok((summaries, times))
    })?;
    // The first job's failure is the cause; the others' are its consequence.
    let first = first_failure.load(Ordering::Relaxed);
    let mut summary = CollectSummary::default();
    let mut cause = None;
    for (j, s) in summaries.into_iter().enumerate() {
        match s {
            Ok(s) => summary.add(&s),
            Err(e) if j == first => cause = Some(e),
            Err(_) => {}
        }
    }
    let summary = match cause {
        Some(e) => Err(e),
        None => Ok(summary),
    };
    let summary = summary.with_context(|| format!("collecting into {}", args.out.display()))?;
    bar.finish_and_clear();
    let wall = start.elapsed().as_secs_f64();
    let report = serde_json::json!({
        "recorded": summary.recorded,
        "skipped": summary.skipped,
        "frames": summary.frames,
        "wall_seconds": wall,
        "simulation_seconds": summary.simulation_seconds,
        "render_seconds": times.render,
        "encode_seconds": times.encode,
    });
    if args.json {
        println!("{report}");
    } else {
        eprintln!(
            "{} episodes recorded ({} frames), {} already complete, in {:.1} s: simulation {:.1} s, rendering {:.1} s, PNG encoding and writing {:.1} s -> {}",
            summary.recorded,
            summary.frames,
            summary.skipped,
            wall,
            summary.simulation_seconds,
            times.render,
            times.encode,
            args.out.display()
        );
    }
    Ok(())
}

//! Perception accuracy on a rendered episode for a few parameter settings:
//! `cargo run --release -p robocraft-perception --example tune -- EPISODE_DIR [FRAMES...]`.

use robocraft_data::{frame_dir, Episode};
use robocraft_geom::metrics::{chamfer, emd};
use robocraft_perception::{CarvingParams, Method, Perceiver, PerceptionParams, SurfaceMethod};
use robocraft_rgbd::FrameSet;

type Tweak = fn(&mut PerceptionParams);

fn carving(p: &mut PerceptionParams) -> &mut CarvingParams {
    match &mut p.surface {
        SurfaceMethod::Carving(c) => c,
        _ => unreachable!(),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dir = std::path::PathBuf::from(&args[0]);
    let frames: Vec<usize> = if args.len() > 1 {
        args[1..].iter().map(|a| a.parse().unwrap()).collect()
    } else {
        vec![0, 10, 20, 30, 35, 40, 60, 80, 100, 120]
    };
    let ep = Episode::read(&dir).unwrap();
    let variants: Vec<(&str, Method, Tweak)> = vec![
        ("default", Method::Crop, |_| {}),
        ("strong only", Method::Crop, |p| carving(p).weak_votes = 99),
        ("weak 1.5mm/2", Method::Crop, |p| {
            carving(p).weak_margin = 0.0015
        }),
        ("weak 0.5mm/2", Method::Crop, |p| {
            carving(p).weak_margin = 0.0005
        }),
        ("voxel 1.5mm", Method::Crop, |p| carving(p).voxel = 0.0015),
        ("poisson", Method::Crop, |p| {
            p.surface = SurfaceMethod::Poisson(Default::default())
        }),
        ("patch", Method::Patch, |_| {}),
    ];
    let sets: Vec<FrameSet> = frames
        .iter()
        .map(|&t| FrameSet::read(&frame_dir(&dir, t)).unwrap())
        .collect();
    let s = 0.0067;
    for (name, method, tweak) in &variants {
        let mut p = PerceptionParams::default();
        tweak(&mut p);
        let perceiver = Perceiver::new(p).unwrap();
        let (mut cd, mut e) = (0.0, 0.0);
        for (k, &t) in frames.iter().enumerate() {
            let r = perceiver.perceive(&sets[k], None, *method).unwrap();
            let g: Vec<[f32; 3]> = ep.frame(t).chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
            cd += chamfer(&r.particles, &g).unwrap();
            e += emd(&r.particles, &g).unwrap().distance;
        }
        let n = frames.len() as f64;
        println!(
            "{name:<14}: CD {:.2} mm ({:.3} s)  EMD {:.2} mm ({:.3} s)",
            cd / n * 1e3,
            cd / n / s,
            e / n * 1e3,
            e / n / s
        );
    }
}

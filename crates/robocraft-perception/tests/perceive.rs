//! Known solids rendered through the real renderer (noise on), with fingers occluding them,
//! perceived back to 300 particles and compared with the solids' own particles.
//!
//! The bound: two different 300-point farthest-point samplings of one solid are about one
//! particle spacing apart in Chamfer distance even when both are exact (measured: a perfect
//! uniform sampling of the default block, reduced by FPS, scores CD 1.02 s and EMD 0.56 s
//! against the simulator's tracked particles). We allow 25 % over that for CD, and hold EMD to
//! the perception target of 0.85 s.

use nalgebra::Vector3;
use robocraft_geom::metrics::{chamfer, emd};
use robocraft_geom::ops::farthest_point_sampling;
use robocraft_geom::{Points, Pose};
use robocraft_perception::{Method, Perceiver, PerceptionParams};
use robocraft_render::{default_rig, RenderParams, Renderer, RigParams, SceneState};
use robocraft_rgbd::{FrameSet, RgbdImage, ToolState};
use robocraft_sim::objects::fill_object;
use robocraft_sim::scene::{FingerShape, ObjectShape};

/// A solid's material points and the rest volume each stands for.
struct Solid {
    particles: Vec<[f32; 3]>,
    volume: f32,
}

fn filled(shape: ObjectShape) -> Solid {
    let f = fill_object(&shape, 12_000).unwrap();
    Solid {
        particles: f.positions,
        volume: f.particle_volume,
    }
}

fn block() -> Solid {
    filled(ObjectShape::Cuboid {
        size: [0.06, 0.06, 0.025],
        center: [0.0, 0.0, 0.0125],
    })
}

fn cylinder() -> Solid {
    filled(ObjectShape::Cylinder {
        radius: 0.035,
        height: 0.025,
        center: [0.0, 0.0, 0.0125],
    })
}

/// The block with a groove 2 cm wide and 1.2 cm deep across it along y, as a pinch leaves.
fn grooved() -> Solid {
    let mut b = block();
    b.particles.retain(|p| !(p[0].abs() < 0.01 && p[2] > 0.013));
    b
}

/// A vertical finger with its axis at (x, y), tip `tip` m above the table.
fn finger(x: f32, y: f32, tip: f32) -> ToolState {
    ToolState {
        name: "finger".into(),
        shape: FingerShape::Cylinder,
        radius: 0.01,
        length: 0.08,
        pose: Pose::from_rz(0.0, Vector3::new(x, y, tip + 0.04)).to_array7(),
    }
}

fn frame_set(solid: &Solid, tools: &[ToolState]) -> FrameSet {
    let cameras = default_rig(&RigParams::default()).unwrap();
    let mut r = Renderer::new(cameras.clone(), RenderParams::default()).unwrap();
    let shapes: Vec<_> = tools.iter().map(|t| t.shape().unwrap()).collect();
    let images: Vec<RgbdImage> = r
        .render(
            &SceneState {
                particles: &solid.particles,
                particle_volume: solid.volume,
                fingers: &shapes,
            },
            11,
        )
        .unwrap()
        .into_iter()
        .cloned()
        .collect();
    FrameSet {
        cameras,
        images: images.into_iter().map(Ok).collect(),
        tools: tools.to_vec(),
    }
}

fn truth(solid: &Solid) -> Vec<[f32; 3]> {
    let idx = farthest_point_sampling(&solid.particles, 300, 0).unwrap();
    idx.iter().map(|&i| solid.particles[i]).collect()
}

fn score(solid: &Solid, tools: &[ToolState], method: Method) -> (f64, f64) {
    let set = frame_set(solid, tools);
    let got = Perceiver::default().perceive(&set, None, method).unwrap();
    assert!(got.warnings.is_empty(), "{:?}", got.warnings);
    assert_eq!(got.particles.len(), 300);
    let t = truth(solid);
    let s = (solid.volume * solid.particles.len() as f32 / 300.0).cbrt() as f64;
    (
        chamfer(&got.particles, &t).unwrap() / s,
        emd(&got.particles, &t).unwrap().distance / s,
    )
}

const CD_BOUND: f64 = 1.25;
const EMD_BOUND: f64 = 0.85;

#[test]
fn a_block_with_a_finger_beside_it_and_one_in_front() {
    // One finger touching the +x face, one standing between camera 0 and the block.
    let tools = [finger(0.04, 0.0, 0.002), finger(0.05, 0.05, 0.002)];
    let (cd, e) = score(&block(), &tools, Method::Crop);
    eprintln!("block: CD {cd:.3} s, EMD {e:.3} s");
    assert!(cd < CD_BOUND && e < EMD_BOUND, "CD {cd:.3} s, EMD {e:.3} s");
}

#[test]
fn a_cylinder_with_fingers() {
    let tools = [finger(0.0, 0.045, 0.002), finger(-0.05, -0.05, 0.002)];
    let (cd, e) = score(&cylinder(), &tools, Method::Crop);
    eprintln!("cylinder: CD {cd:.3} s, EMD {e:.3} s");
    assert!(cd < CD_BOUND && e < EMD_BOUND, "CD {cd:.3} s, EMD {e:.3} s");
}

#[test]
fn a_grooved_block_with_the_fingers_in_the_groove_beats_the_patch_baseline() {
    // The fingers still stand in the groove they pressed, hiding it from the cameras.
    let tools = [finger(0.0, 0.018, 0.014), finger(0.0, -0.018, 0.014)];
    let solid = grooved();
    let (cd, e) = score(&solid, &tools, Method::Crop);
    let (pcd, pe) = score(&solid, &tools, Method::Patch);
    eprintln!("grooved: CD {cd:.3} s, EMD {e:.3} s; patch CD {pcd:.3} s, EMD {pe:.3} s");
    assert!(cd < CD_BOUND && e < EMD_BOUND, "CD {cd:.3} s, EMD {e:.3} s");
    // The convex hull fills the groove; the crop method keeps it open.
    assert!(e < pe, "crop EMD {e:.3} s vs patch {pe:.3} s");
}

#[test]
fn a_missing_or_empty_camera_is_left_out_with_a_warning() {
    let solid = block();
    let mut set = frame_set(&solid, &[finger(0.05, 0.05, 0.002)]);
    set.images[1] = Err(robocraft_rgbd::RgbdError::File {
        path: "frames/0007/cam1_color.png".into(),
        reason: "truncated or corrupt PNG".into(),
    });
    if let Ok(im) = &mut set.images[2] {
        im.depth.iter_mut().for_each(|d| *d = 0);
    }
    let got = Perceiver::default()
        .perceive(&set, None, Method::Crop)
        .unwrap();
    assert_eq!(got.warnings.len(), 2, "{:?}", got.warnings);
    assert!(got.warnings[0].contains("cam1") && got.warnings[0].contains("cam1_color.png"));
    assert!(got.warnings[1].contains("cam2") && got.warnings[1].contains("no reading"));
    let t = truth(&solid);
    let s = 0.0067;
    assert!(
        chamfer(&got.particles, &t).unwrap() / s < 1.5,
        "two cameras still see the block"
    );
}

#[test]
fn no_object_colour_and_no_depth_are_errors_naming_the_stage() {
    // Only the fingers are in view: nothing is blue.
    let empty = Solid {
        particles: vec![],
        volume: 1e-9,
    };
    let set = frame_set(&empty, &[finger(0.0, 0.0, 0.002)]);
    let e = Perceiver::default()
        .perceive(&set, None, Method::Crop)
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("colour mask:"), "{e}");
    // Every depth image empty.
    let mut set = frame_set(&block(), &[]);
    for im in set.images.iter_mut().flatten() {
        im.depth.iter_mut().for_each(|d| *d = 0);
    }
    let e = Perceiver::default()
        .perceive(&set, None, Method::Crop)
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("back-projection:") && e.contains("no camera"),
        "{e}"
    );
}

#[test]
fn the_physics_prior_fills_from_the_previous_frame_only_when_the_fingers_are_off() {
    let solid = block();
    let prev = Points::new(truth(&solid));
    let far = [finger(0.09, 0.0, 0.002)];
    let set = frame_set(&solid, &far);
    let got = Perceiver::default()
        .perceive(&set, Some(&prev), Method::Crop)
        .unwrap();
    assert!(got.used_previous);
    let touching = [finger(0.04, 0.0, 0.002)];
    let set = frame_set(&solid, &touching);
    let got = Perceiver::default()
        .perceive(&set, Some(&prev), Method::Crop)
        .unwrap();
    assert!(!got.used_previous);
    let _ = PerceptionParams::default();
}

#[test]
fn depth_that_sees_through_everything_encloses_nothing() {
    // Every camera measures a surface 65 m away: each voxel is free space.
    let solid = block();
    let set = frame_set(&solid, &[]);
    let images: Vec<RgbdImage> = set
        .images
        .iter()
        .map(|im| {
            let mut im = im.as_ref().unwrap().clone();
            im.depth.iter_mut().for_each(|d| *d = u16::MAX);
            im
        })
        .collect();
    let refs: Vec<Option<&RgbdImage>> = images.iter().map(Some).collect();
    let object = Points::new(truth(&solid));
    let e = robocraft_perception::pipeline::carve(
        &set.cameras,
        &refs,
        &object,
        &robocraft_perception::ColorParams::default(),
        &robocraft_perception::CarvingParams::default(),
        false,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.starts_with("carving:") && e.contains("enclose no volume"),
        "{e}"
    );
}

#[test]
fn carving_grid_is_world_aligned_only_for_tracking() {
    // Fresh perception keeps the paper's grid, cornered at the object's points; tracking puts
    // the corner on the world's voxel lattice, so a still object keeps its voxels.
    let solid = block();
    let set = frame_set(&solid, &[]);
    let refs: Vec<Option<&RgbdImage>> = set.images.iter().map(|im| im.as_ref().ok()).collect();
    // Off the lattice on purpose: the corner then differs between the two grids.
    let object = Points::new(
        truth(&solid)
            .into_iter()
            .map(|p| [p[0] + 0.00037, p[1] - 0.00041, p[2]])
            .collect(),
    );
    let params = robocraft_perception::CarvingParams::default();
    let color = robocraft_perception::ColorParams::default();
    let carve = |aligned| {
        robocraft_perception::pipeline::carve(
            &set.cameras,
            &refs,
            &object,
            &color,
            &params,
            aligned,
        )
        .unwrap()
    };
    let (lo, _) = object.bounds().unwrap();
    let fresh = carve(false);
    let tracked = carve(true);
    for (a, &corner) in lo.iter().enumerate().take(2) {
        assert_eq!(fresh.lo[a], corner - params.padding, "axis {a}");
        let cells = tracked.lo[a] / params.voxel;
        assert!((cells - cells.round()).abs() < 1e-3, "axis {a}: {cells}");
        let shift = fresh.lo[a] - tracked.lo[a];
        assert!((0.0..params.voxel).contains(&shift), "axis {a}: {shift}");
    }
    assert_eq!((fresh.lo[2], tracked.lo[2]), (0.0, 0.0));
    // Both enclose the block's volume to within a voxel layer's worth.
    let volume = |o: &robocraft_perception::pipeline::Occupancy| {
        o.inside.iter().filter(|&&v| v).count() as f32 * o.voxel.powi(3)
    };
    let (vf, vt) = (volume(&fresh), volume(&tracked));
    assert!((vf - vt).abs() < 0.1 * vf, "fresh {vf} m³, tracked {vt} m³");
}

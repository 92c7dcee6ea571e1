//! The renderer against geometry it must reproduce: a known box back-projected from its depth,
//! a finger occluding the object, the noise model's statistics, and frame sets on disk.

use nalgebra::Vector3;
use robocraft_geom::sdf::{Cuboid, Sdf};
use robocraft_geom::{Camera, Pose};
use robocraft_render::{default_rig, NoiseParams, RenderParams, Renderer, RigParams, SceneState};
use robocraft_rgbd::{RgbdImage, ToolState};
use robocraft_sim::objects::fill_object;
use robocraft_sim::scene::{FingerShape, ObjectShape};

const BOX_SIZE: [f32; 3] = [0.06, 0.06, 0.025];
const BOX_CENTER: [f32; 3] = [0.0, 0.0, 0.0125];

fn box_particles() -> (Vec<[f32; 3]>, f32) {
    let filled = fill_object(
        &ObjectShape::Cuboid {
            size: BOX_SIZE,
            center: BOX_CENTER,
        },
        12_000,
    )
    .unwrap();
    (filled.positions, filled.particle_volume)
}

fn ideal() -> RenderParams {
    RenderParams {
        noise: NoiseParams::off(),
        ..RenderParams::default()
    }
}

fn render(
    params: RenderParams,
    particles: &[[f32; 3]],
    volume: f32,
    fingers: &[ToolState],
    seed: u64,
) -> (Vec<Camera>, Vec<RgbdImage>) {
    let cameras = default_rig(&RigParams::default()).unwrap();
    let mut r = Renderer::new(cameras.clone(), params).unwrap();
    let shapes: Vec<_> = fingers.iter().map(|t| t.shape().unwrap()).collect();
    let images = r
        .render(
            &SceneState {
                particles,
                particle_volume: volume,
                fingers: &shapes,
            },
            seed,
        )
        .unwrap()
        .into_iter()
        .cloned()
        .collect();
    (cameras, images)
}

fn the_box() -> Cuboid {
    Cuboid {
        world_from_box: Pose::new(Default::default(), Vector3::from(BOX_CENTER)),
        half_extents: Vector3::new(BOX_SIZE[0] / 2.0, BOX_SIZE[1] / 2.0, BOX_SIZE[2] / 2.0),
    }
}

/// Pixels whose ray meets the analytic box grown by `margin` m (ray-box slab test).
fn box_pixels(camera: &Camera, margin: f32) -> Vec<bool> {
    let k = camera.intrinsics;
    let lo: Vec<f32> = (0..3)
        .map(|a| BOX_CENTER[a] - BOX_SIZE[a] / 2.0 - margin)
        .collect();
    let hi: Vec<f32> = (0..3)
        .map(|a| BOX_CENTER[a] + BOX_SIZE[a] / 2.0 + margin)
        .collect();
    let eye = camera.world_from_camera.translation;
    let mut out = vec![false; (k.width * k.height) as usize];
    for v in 0..k.height {
        for u in 0..k.width {
            let d = camera.back_project(u as f32, v as f32, 1.0) - eye;
            let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
            for a in 0..3 {
                let (p, q) = ((lo[a] - eye[a]) / d[a], (hi[a] - eye[a]) / d[a]);
                t0 = t0.max(p.min(q));
                t1 = t1.min(p.max(q));
            }
            out[(v * k.width + u) as usize] = t0 <= t1;
        }
    }
    out
}

#[test]
fn a_box_depth_back_projects_onto_its_visible_faces() {
    let (particles, volume) = box_particles();
    let (cameras, images) = render(ideal(), &particles, volume, &[], 0);
    let cuboid = the_box();
    for (camera, image) in cameras.iter().zip(&images) {
        let cloud = camera.back_project_depth(&image.depth).unwrap();
        let (mut seen, mut worst) = (0usize, 0.0f32);
        let mut object_pixels = vec![false; image.depth.len()];
        for (p, &px) in cloud.points_in_world.iter().zip(&cloud.pixels) {
            let p = Vector3::from(*p);
            if p.z < 0.0015 {
                // The table, within quantisation.
                assert!(p.z.abs() < 0.0015, "{}: table point {p:?}", camera.name);
                continue;
            }
            object_pixels[px as usize] = true;
            seen += 1;
            worst = worst.max(cuboid.distance(&p).abs());
        }
        assert!(
            worst < 0.002,
            "{}: a point {worst} m off the box",
            camera.name
        );
        // The whole of each visible face is there: every ray that meets the box shrunk by 2 mm
        // reads the object (the surface's edges are rounded by under that).
        let core = box_pixels(camera, -0.002);
        let missed = (0..core.len())
            .filter(|&j| core[j] && !object_pixels[j])
            .count();
        assert_eq!(
            missed, 0,
            "{}: {missed} pixels of the box read as table",
            camera.name
        );
        assert!(seen > 5000, "{}: only {seen} object pixels", camera.name);
        eprintln!(
            "{}: {seen} box pixels, worst {:.2} mm",
            camera.name,
            worst * 1e3
        );
    }
}

/// A flat finger standing on the table between camera 0 and the object.
fn occluding_finger(camera: &Camera) -> ToolState {
    let eye = camera.world_from_camera.translation;
    let toward = Vector3::new(eye.x, eye.y, 0.0).normalize();
    let pos = toward * 0.06;
    ToolState {
        name: "finger_0".into(),
        shape: FingerShape::Cylinder,
        radius: 0.01,
        length: 0.08,
        pose: Pose::from_rz(0.0, Vector3::new(pos.x, pos.y, 0.04)).to_array7(),
    }
}

#[test]
fn a_finger_in_front_occludes_the_object() {
    let (particles, volume) = box_particles();
    let cameras = default_rig(&RigParams::default()).unwrap();
    let finger = occluding_finger(&cameras[0]);
    let (_, bare) = render(ideal(), &particles, volume, &[], 0);
    let (_, with) = render(
        ideal(),
        &particles,
        volume,
        std::slice::from_ref(&finger),
        0,
    );
    // The pixel of the box's centre at its top, seen by camera 0, and the finger at that pixel.
    let cam = &cameras[0];
    let k = cam.intrinsics;
    let p = cam.project(&Vector3::new(0.0, 0.0, 0.02)).unwrap();
    let i = (p.v.round() as u32 * k.width + p.u.round() as u32) as usize;
    let blue = |c: [u8; 3]| c[2] > 120 && c[0] < 90;
    let red = |c: [u8; 3]| c[0] > 100 && c[2] < 80;
    assert!(
        blue(bare[0].color[i]),
        "without the finger the object shows: {:?}",
        bare[0].color[i]
    );
    assert!(
        red(with[0].color[i]),
        "the finger hides it: {:?}",
        with[0].color[i]
    );
    let shape = finger.shape().unwrap();
    let hit = cam.back_project(p.u.round(), p.v.round(), with[0].depth[i] as f32 / 1000.0);
    let d = match shape {
        robocraft_sim::ColliderShape::Cylinder(c) => c.distance(&hit),
        _ => unreachable!(),
    };
    assert!(
        d.abs() < 0.0015,
        "the depth there is the finger's surface ({d} m off)"
    );
    assert!(with[0].depth[i] < bare[0].depth[i]);
    // Over the whole image: every pixel that changed shows the finger, nearer than before.
    let mut changed = 0;
    for j in 0..with[0].depth.len() {
        if with[0].color[j] != bare[0].color[j] {
            changed += 1;
            assert!(
                red(with[0].color[j]) || with[0].color[j][0] > with[0].color[j][2],
                "pixel {j}"
            );
            if with[0].depth[j] > 0 && bare[0].depth[j] > 0 {
                assert!(with[0].depth[j] <= bare[0].depth[j], "pixel {j} moved away");
            }
        }
    }
    assert!(changed > 1000, "{changed}");
}

#[test]
fn noise_has_the_models_statistics_and_follows_the_seed() {
    let (particles, volume) = box_particles();
    let (_, clean) = render(ideal(), &particles, volume, &[], 0);
    let (_, a) = render(RenderParams::default(), &particles, volume, &[], 7);
    let (_, a2) = render(RenderParams::default(), &particles, volume, &[], 7);
    let (_, b) = render(RenderParams::default(), &particles, volume, &[], 8);
    assert_eq!(a, a2, "the same seed gives the same images");
    assert_ne!(a[0].depth, b[0].depth);
    let noise = NoiseParams::default();
    // Normalised depth error on the table between 0.35 and 0.45 m, where nothing has an edge.
    let (mut sum2, mut count, mut dropped, mut valid) = (0.0f64, 0usize, 0usize, 0usize);
    for (c, n) in clean.iter().zip(&a) {
        for j in 0..c.depth.len() {
            let z = c.depth[j] as f64 / 1000.0;
            if c.depth[j] == 0 || !(0.35..0.45).contains(&z) {
                continue;
            }
            valid += 1;
            if n.depth[j] == 0 {
                dropped += 1;
                continue;
            }
            let sigma = noise.depth_sigma as f64 * (z / noise.reference_depth as f64).powi(2);
            // Both images are quantised to 1 mm: add the quantisation's variance, 1/12 mm², twice.
            let var = sigma * sigma + 2.0 * 1e-6 / 12.0;
            let e = (n.depth[j] as f64 - c.depth[j] as f64) / 1000.0;
            sum2 += e * e / var;
            count += 1;
        }
    }
    let std = (sum2 / count as f64).sqrt();
    assert!(
        (0.85..1.15).contains(&std),
        "normalised depth error std {std:.3} over {count} pixels"
    );
    assert!(
        dropped * 100 < valid,
        "{dropped} of {valid} flat table pixels dropped"
    );
    // Edges lose readings: pixels of the box's outline that read in the clean image.
    let edges: Vec<usize> = (1..clean[0].depth.len() - 1)
        .filter(|&j| {
            let (d, e) = (clean[0].depth[j] as i32, clean[0].depth[j + 1] as i32);
            d > 0 && e > 0 && (d - e).abs() > 15
        })
        .collect();
    let lost = edges.iter().filter(|&&j| a[0].depth[j] == 0).count() as f64 / edges.len() as f64;
    assert!(
        (0.3..0.7).contains(&lost),
        "{:.2} of {} edge pixels dropped",
        lost,
        edges.len()
    );
    // Colour noise of the configured size, and the colour kept where depth dropped.
    let mut csum = 0.0f64;
    let mut cn = 0;
    for j in 0..clean[1].color.len() {
        if clean[1].depth[j] > 0 {
            for k in 0..3 {
                let e = a[1].color[j][k] as f64 - clean[1].color[j][k] as f64;
                csum += e * e;
                cn += 1;
            }
        }
    }
    let cstd = (csum / cn as f64).sqrt();
    assert!(
        (noise.color_sigma as f64 - 0.3..noise.color_sigma as f64 + 0.4).contains(&cstd),
        "colour noise std {cstd:.2}"
    );
}

#[test]
fn rendering_does_not_depend_on_the_thread_count() {
    let (particles, volume) = box_particles();
    let cameras = default_rig(&RigParams::default()).unwrap();
    let finger = occluding_finger(&cameras[0]);
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                render(
                    RenderParams::default(),
                    &particles,
                    volume,
                    std::slice::from_ref(&finger),
                    3,
                )
                .1
            })
    };
    assert_eq!(run(1), run(3));
}

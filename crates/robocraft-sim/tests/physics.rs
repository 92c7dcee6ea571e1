//! Physical invariants of the simulator, and its pinch against an independent MLS-MPM.

use std::collections::HashSet;
use std::path::Path;

use robocraft_geom::io::read_npy;
use robocraft_sim::grip::finger_shape;
use robocraft_sim::{
    Collider, ColliderShape, Event, Grip, GripperTrajectory, MpmParams, ObjectShape, Scene,
    SimError, Simulator,
};

/// A golden cloud of `tests/data` (see its README): missing or unreadable, the test fails.
fn testdata(name: &str) -> Vec<[f32; 3]> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name);
    let a = read_npy(&path)
        .unwrap_or_else(|e| panic!("the golden file {} is unreadable: {e}", path.display()));
    a.data.chunks(3).map(|c| [c[0], c[1], c[2]]).collect()
}

fn centre_pinch() -> Grip {
    Grip::new(0.0, 0.0, 0.002, 0.0, 0.02)
}

fn occupied_voxels(points: &[[f32; 3]], size: f32) -> usize {
    points
        .iter()
        .map(|p| p.map(|v| (v / size).floor() as i32))
        .collect::<HashSet<_>>()
        .len()
}

#[test]
fn mass_is_conserved_and_momentum_changes_by_gravity_alone() {
    let mut scene = Scene::default();
    // A block in mid-air, far from walls and table, with a random velocity field.
    scene.object.shape = ObjectShape::Cuboid {
        size: [0.04, 0.04, 0.02],
        center: [0.0, 0.0, 0.1],
    };
    scene.object.particles = 3000;
    let mut sim = Simulator::new(&scene).unwrap();
    let mut seed = 12345u32;
    for p in sim.mpm_mut().particles_mut() {
        for v in p.v.iter_mut() {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            *v = ((seed >> 8) as f32 / 16_777_216.0 - 0.5) * 0.2;
        }
    }
    let n = sim.mpm().particles().len();
    let mass = sim.mpm().particle_mass() as f64 * n as f64;
    let p0 = sim.mpm().momentum();
    let steps = 200;
    sim.step(steps, &[]).unwrap();
    assert_eq!(sim.mpm().particles().len(), n);
    let grid_mass = sim.mpm().grid_mass();
    assert!(
        (grid_mass / mass - 1.0).abs() < 1e-5,
        "grid mass {grid_mass} vs {mass}"
    );
    let p1 = sim.mpm().momentum();
    let t = steps as f64 * scene.material.dt as f64;
    let expected = [0.0, 0.0, mass * -9.81 * t];
    let scale = (0..3)
        .map(|a| (p1[a] - p0[a]).abs())
        .fold(mass * 9.81 * t, f64::max);
    for a in 0..3 {
        let change = p1[a] - p0[a];
        assert!(
            (change - expected[a]).abs() < 1e-4 * scale,
            "axis {a}: momentum changed by {change}, gravity gives {}",
            expected[a]
        );
    }
}

#[test]
fn default_block_rests_on_the_table() {
    let mut scene = Scene::default();
    scene.object.particles = 6000;
    let mut sim = Simulator::new(&scene).unwrap();
    let before = sim.mpm().positions();
    let one_second = (1.0 / scene.material.dt).round() as usize;
    sim.step(one_second, &[]).unwrap();
    let after = sim.mpm().positions();
    let worst = before
        .iter()
        .zip(&after)
        .map(|(a, b)| robocraft_geom::points::dist2(a, b).sqrt())
        .fold(0.0f32, f32::max);
    assert!(
        worst < 5e-4,
        "a particle moved {:.3} mm in 1 s at rest",
        worst * 1e3
    );
}

/// The lowest particle height, m, at the end of closing a centred 2 cm pinch.
fn lowest_when_closed(scene: &Scene) -> f32 {
    let mut sim = Simulator::new(scene).unwrap();
    let mut lowest = f32::INFINITY;
    sim.run_grips(&[centre_pinch()], &mut |e| {
        if let Event::Frame(info, mpm) = e {
            if info.index == scene.gripper.close_frames {
                lowest = mpm
                    .positions()
                    .iter()
                    .fold(f32::INFINITY, |m, p| m.min(p[2]));
            }
        }
    })
    .unwrap();
    lowest
}

#[test]
fn a_pinch_does_not_push_material_into_the_table() {
    // The fingers squeeze the material down as well as aside; the table must hold it, sticky
    // (the held block) or with Coulomb friction (a block resting on the table).
    let sticky = Scene::default();
    let mut coulomb = Scene::default();
    coulomb.object.fixed = false;
    for (name, scene) in [("sticky", sticky), ("coulomb", coulomb)] {
        let lowest = lowest_when_closed(&scene);
        eprintln!("{name} table: lowest particle {:.3} mm", lowest * 1e3);
        assert!(
            lowest > -0.2e-3,
            "{name} table: a particle {:.2} mm under the table at the end of closing",
            -lowest * 1e3
        );
    }
}

/// Fraction of the particles deeper than `depth` (m) inside either finger at the closed pose.
fn inside_closed_fingers(scene: &Scene, grip: &Grip, points: &[[f32; 3]], depth: f32) -> f32 {
    let traj = GripperTrajectory::new(grip, scene);
    let closed = traj.finger_poses(grip.d);
    let shapes: Vec<ColliderShape> = (0..2)
        .map(|i| finger_shape(&closed[i], &scene.fingers[i]))
        .collect();
    let inside = points
        .iter()
        .filter(|p| shapes.iter().any(|s| s.distance(p) < -depth))
        .count();
    inside as f32 / points.len() as f32
}

/// Half-width of the pinched waist: the 98th percentile of |x| of particles in the strip between
/// the fingers' axes, above the fingertips.
fn waist(points: &[[f32; 3]]) -> f32 {
    let mut xs: Vec<f32> = points
        .iter()
        .filter(|p| p[1].abs() < 0.003 && p[2] > 0.004)
        .map(|p| p[0].abs())
        .collect();
    xs.sort_by(|a, b| a.total_cmp(b));
    xs[(xs.len() as f32 * 0.98) as usize]
}

fn strip_fraction(points: &[[f32; 3]]) -> f32 {
    let strip: Vec<_> = points.iter().filter(|p| p[1].abs() < 0.004).collect();
    let inner = strip
        .iter()
        .filter(|p| p[0].abs() > 0.013 && p[0].abs() < 0.027)
        .count();
    inner as f32 / strip.len() as f32
}

#[test]
fn pinch_carves_a_lasting_groove_like_the_reference() {
    let scene = Scene::default();
    let grip = centre_pinch();
    let mut sim = Simulator::new(&scene).unwrap();
    let before = sim.mpm().positions();
    let mut closed = None;
    sim.run_grips(&[grip], &mut |e| {
        if let Event::Frame(info, mpm) = e {
            if info.index == scene.gripper.close_frames {
                closed = Some(mpm.positions());
            }
        }
    })
    .unwrap();
    let closed = closed.unwrap();
    let after = sim.mpm().positions();
    // The fingers' closed volume is emptied. Elastic rebound (under a millimetre) and the
    // collider's 0.86 mm soft layer leave a rim of material just inside that volume: 3.9 % of
    // the particles here and 4.1 % in the independent reference, so "carved" is counted
    // 1.5 mm (under one particle spacing, 2 mm) inside the fingers' surface.
    let inside_before = inside_closed_fingers(&scene, &grip, &before, 0.0015);
    let inside_after = inside_closed_fingers(&scene, &grip, &after, 0.0015);
    assert!(
        inside_before > 0.05,
        "{:.2} % inside before",
        inside_before * 100.0
    );
    assert!(
        inside_after < 0.01,
        "{:.2} % inside after",
        inside_after * 100.0
    );
    let reference = testdata("pinch_center_after.npy");
    let ours = inside_closed_fingers(&scene, &grip, &after, 0.0);
    let theirs = inside_closed_fingers(&scene, &grip, &reference, 0.0);
    assert!(
        (ours - theirs).abs() < 0.01,
        "rim inside the fingers: {ours} here, {theirs} in the reference"
    );

    let (v0, v1) = (
        occupied_voxels(&before, 0.002),
        occupied_voxels(&after, 0.002),
    );
    assert!(
        (v1 as f32 / v0 as f32 - 1.0).abs() < 0.05,
        "occupied volume changed from {v0} to {v1} voxels"
    );

    // Depth pinched on each side, and how much of it came back after the fingers left.
    let (w0, wc, w1) = (waist(&before), waist(&closed), waist(&after));
    let depth = w0 - wc;
    let recovery = (w1 - wc) / depth;
    assert!(depth > 0.015, "pinched only {:.1} mm", depth * 1e3);
    assert!(
        recovery < 0.10,
        "recovered {:.1} % of the {:.1} mm pinch",
        recovery * 100.0,
        depth * 1e3
    );

    // The independent Taichi reference (shared/testdata/sim): 0.46 -> 0.12, CD 3.1 mm.
    let (f0, f1) = (strip_fraction(&before), strip_fraction(&after));
    assert!(f0 > 0.4 && f1 < 0.2, "strip fraction {f0} -> {f1}");
    // Two samplings of one shape are a Chamfer distance apart by their spacing alone, so the
    // pinched blocks are compared against that floor (the pinch itself moves the block 3 mm).
    let ref_before = testdata("pinch_center_before.npy");
    let ref_after = testdata("pinch_center_after.npy");
    let floor = robocraft_geom::chamfer(&before, &ref_before).unwrap();
    let cd = robocraft_geom::chamfer(&after, &ref_after).unwrap();
    let moved = robocraft_geom::chamfer(&before, &after).unwrap();
    eprintln!(
        "CD floor {:.2} mm, to the reference after {:.2} mm, moved {:.2} mm",
        floor * 1e3,
        cd * 1e3,
        moved * 1e3
    );
    assert!(
        cd < floor + 0.3e-3,
        "Chamfer to the reference's pinched block {:.2} mm (sampling floor {:.2} mm)",
        cd * 1e3,
        floor * 1e3
    );
    assert!(
        (moved - 3.1e-3).abs() < 0.8e-3,
        "the pinch moved the block {:.2} mm, the reference 3.1 mm",
        moved * 1e3
    );
}

#[test]
fn movable_block_pushed_by_one_finger_moves_rigidly() {
    let mut scene = Scene::default();
    scene.object.particles = 3000;
    scene.object.fixed = false;
    scene.object.table_friction = 0.3;
    let mut sim = Simulator::new(&scene).unwrap();
    let before = sim.mpm().positions();
    let finger = &scene.fingers[0];
    let speed = 0.1;
    let dt = scene.material.dt;
    // Start just clear of the block's −x face, push along +x for 1.5 cm.
    let steps = (0.015 / (speed * dt)) as usize + (0.002 / (speed * dt)) as usize;
    for s in 0..steps {
        let x = -0.03 - finger.radius - 0.002 + speed * dt * s as f32;
        let shape = ColliderShape::Cylinder(robocraft_geom::Cylinder {
            a: [x, 0.0, 0.003].into(),
            b: [x, 0.0, 0.003 + finger.length].into(),
            radius: finger.radius,
        });
        sim.step(
            1,
            &[Collider {
                shape,
                velocity: [speed, 0.0, 0.0],
                friction: finger.friction,
            }],
        )
        .unwrap();
    }
    sim.step(300, &[]).unwrap();
    let after = sim.mpm().positions();
    let (r, t, rms) = kabsch(&before, &after);
    let shift = t[0];
    assert!(shift > 0.008, "the block moved only {:.2} mm", shift * 1e3);
    assert!(
        rms < 0.15 * shift,
        "deformation {:.2} mm rms for a {:.1} mm push",
        rms * 1e3,
        shift * 1e3
    );
    assert!(r > 0.99, "rotation cosine {r}");
}

/// Best rigid fit of `b` to `a` (same order): cosine of the rotation angle about z, the
/// centroid shift, and the residual RMS, m.
fn kabsch(a: &[[f32; 3]], b: &[[f32; 3]]) -> (f64, [f64; 3], f64) {
    use nalgebra::{Matrix3, Vector3};
    let n = a.len() as f64;
    let ca = a.iter().fold(Vector3::zeros(), |s, p| {
        s + Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    }) / n;
    let cb = b.iter().fold(Vector3::zeros(), |s, p| {
        s + Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    }) / n;
    let mut h = Matrix3::zeros();
    for (p, q) in a.iter().zip(b) {
        let pa = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - ca;
        let qb = Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64) - cb;
        h += pa * qb.transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let rot = vt.transpose() * d * u.transpose();
    let mut ss = 0.0;
    for (p, q) in a.iter().zip(b) {
        let pa = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - ca;
        let qb = Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64) - cb;
        ss += (rot * pa - qb).norm_squared();
    }
    let shift = cb - ca;
    (rot[(0, 0)], [shift.x, shift.y, shift.z], (ss / n).sqrt())
}

#[test]
fn unstable_parameters_are_refused() {
    let mut scene = Scene {
        material: MpmParams {
            dt: 4e-4,
            ..MpmParams::default()
        },
        ..Scene::default()
    };
    scene.gripper.frame_dt = 4e-3;
    match Simulator::new(&scene) {
        Err(SimError::Unstable(msg)) => assert!(msg.contains("exceeds the stable step"), "{msg}"),
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("an unstable time step was accepted"),
    }
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let mut scene = Scene::default();
    scene.object.particles = 2000;
    scene.gripper.close_frames = 6;
    scene.gripper.open_frames = 2;
    let run = |threads: usize| -> Vec<u32> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sim = Simulator::new(&scene).unwrap();
            let mut frames = Vec::new();
            sim.run_grips(&[centre_pinch()], &mut |e| {
                if let Event::Frame(_, mpm) = e {
                    frames.extend(mpm.particles().iter().flat_map(|p| p.x.map(f32::to_bits)));
                }
            })
            .unwrap();
            frames
        })
    };
    let one = run(1);
    assert!(one == run(2), "1 and 2 threads differ");
    assert!(one == run(3), "1 and 3 threads differ");
}

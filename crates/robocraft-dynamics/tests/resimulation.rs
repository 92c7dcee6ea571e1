//! The simulator rebuilt before each grip as a predictor: exact where nothing is lost, a
//! positive share of the motion from the observation alone, and refusals.

use robocraft_data::Episode;
use robocraft_dynamics::config::Source;
use robocraft_dynamics::{DynamicsData, GnnConfig, Reseed, Resimulator};
use robocraft_sim::objects::{fill_around, fill_object};
use robocraft_sim::{Grip, Scene};

mod common;
use common::coarse_episode;

/// A two-grip episode on a coarse block: a pinch across x, then one across y off centre.
fn two_grips(root: &std::path::Path) {
    coarse_episode(
        root,
        &[
            Grip::new(0.0, 0.0, 0.002, 0.1, 0.03),
            Grip::new(0.008, -0.004, 0.002, 1.6, 0.025),
        ],
    );
}

#[test]
fn rebuilt_from_everything_the_first_grip_is_the_recording_and_later_ones_nearly() {
    let dir = tempfile::tempdir().unwrap();
    two_grips(dir.path());
    let data = DynamicsData::open(&[dir.path().into()], Source::Gt, &GnnConfig::default()).unwrap();
    let ep = &data.episodes[0];
    let resim = Resimulator::new(
        Episode::read(&dir.path().join("episode_0000")).unwrap(),
        Reseed::Full,
    )
    .unwrap();
    // The first grip starts from the scene's own object: the simulator is deterministic, so
    // every recorded frame and the settled end come back to the bit.
    let rows = ep.grip_end[0];
    assert_eq!(rows, 40);
    let predicted = resim.predict(0, ep.object_at(0), rows).unwrap();
    assert_eq!(predicted.len(), rows);
    for (j, p) in predicted.iter().enumerate() {
        assert_eq!(p.as_slice(), ep.object_at(j + 1), "row {}", j + 1);
    }
    // The second grip from the settled particles at rest: the strain and motion the recording
    // carried are lost, so not exact, but most of the motion is explained.
    let report =
        robocraft_dynamics::resim::evaluate(&data, &[0], Reseed::Full, 4, &mut |_| {}).unwrap();
    assert_eq!(report.grips, 2);
    assert!((report.per_grip[0].explained.unwrap() - 1.0).abs() < 1e-12);
    let second = report.per_grip[1].explained.unwrap();
    assert!(second > 0.8 && second < 1.0, "{second}");
}

#[test]
fn rebuilt_from_the_tracked_particles_it_explains_part_of_the_motion() {
    let dir = tempfile::tempdir().unwrap();
    two_grips(dir.path());
    let data = DynamicsData::open(&[dir.path().into()], Source::Gt, &GnnConfig::default()).unwrap();
    let full =
        robocraft_dynamics::resim::evaluate(&data, &[0], Reseed::Full, 4, &mut |_| {}).unwrap();
    let observed =
        robocraft_dynamics::resim::evaluate(&data, &[0], Reseed::Observed, 4, &mut |_| {}).unwrap();
    assert_eq!(observed.horizon.len(), 10);
    assert!(
        observed.motion_explained > 0.3 && observed.motion_explained < full.motion_explained,
        "observed {} against full {}",
        observed.motion_explained,
        full.motion_explained
    );
}

#[test]
fn a_solid_rebuilt_around_the_block_has_its_volume_and_bounds() {
    let scene = Scene::default();
    let block = fill_object(&scene.object.shape, scene.object.particles).unwrap();
    let idx = robocraft_geom::ops::farthest_point_sampling(&block.positions, 300, 0).unwrap();
    let seen: Vec<[f32; 3]> = idx.iter().map(|&i| block.positions[i]).collect();
    let solid = fill_around(&seen, block.volume(), 12_000).unwrap();
    assert_eq!(solid.positions.len(), 12_000);
    assert!((solid.volume() - block.volume()).abs() < 1e-3 * block.volume());
    let (lo, hi) = robocraft_geom::points::bounds(&solid.positions).unwrap();
    // Within a few millimetres of the 6 × 6 × 2.5 cm block (the spacing of 300 is 6.7 mm).
    for a in 0..2 {
        assert!(
            (lo[a] + 0.03).abs() < 0.004 && (hi[a] - 0.03).abs() < 0.004,
            "{lo:?} {hi:?}"
        );
    }
    assert!(
        lo[2] >= 0.0 && (hi[2] - 0.025).abs() < 0.004,
        "{lo:?} {hi:?}"
    );
    // Of the same volume as the block, so the share inside it is its overlap with the block:
    // the level set of the points' density keeps the block's faces to within a few millimetres.
    let inside = solid
        .positions
        .iter()
        .filter(|p| p[0].abs() <= 0.03 && p[1].abs() <= 0.03 && p[2] <= 0.025)
        .count();
    assert!(
        inside as f64 > 0.92 * 12_000.0,
        "{inside} of 12000 inside the block"
    );
    // Deterministic.
    assert_eq!(
        fill_around(&seen, block.volume(), 12_000)
            .unwrap()
            .positions,
        solid.positions
    );
}

#[test]
fn bad_states_and_recordings_are_refused() {
    let scene = Scene::default();
    let block = fill_object(&scene.object.shape, 2000).unwrap();
    let few = &block.positions[..3];
    let err = fill_around(few, block.volume(), 2000)
        .unwrap_err()
        .to_string();
    assert!(err.contains("3 points"), "{err}");
    let mut nan = block.positions[..300].to_vec();
    nan[7][1] = f32::NAN;
    let err = fill_around(&nan, block.volume(), 2000)
        .unwrap_err()
        .to_string();
    assert!(err.contains("not finite"), "{err}");
    let err = fill_around(&block.positions[..300], 0.0, 2000)
        .unwrap_err()
        .to_string();
    assert!(err.contains("positive"), "{err}");
    // Two points a metre apart cannot enclose the block's volume between them.
    let far = [
        [0.0, 0.0, 0.01],
        [0.0, 0.0, 0.011],
        [0.001, 0.0, 0.01],
        [0.1, 0.1, 0.01],
    ];
    assert!(fill_around(&far, block.volume(), 2000).is_err());

    let dir = tempfile::tempdir().unwrap();
    two_grips(dir.path());
    let ep = Episode::read(&dir.path().join("episode_0000")).unwrap();
    let resim = Resimulator::new(ep.clone(), Reseed::Observed).unwrap();
    let err = resim
        .predict(0, &block.positions[..200], 40)
        .unwrap_err()
        .to_string();
    assert!(err.contains("200 particles"), "{err}");
    let err = resim
        .predict(5, &block.positions[..300], 40)
        .unwrap_err()
        .to_string();
    assert!(err.contains("grip 5"), "{err}");
    let mut recorded = ep;
    recorded.meta.tracked.clear();
    recorded.gt.clear();
    let err = Resimulator::new(recorded, Reseed::Full)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("gt.npy"), "{err}");
}

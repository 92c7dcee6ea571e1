//! The reachable target set: its committed grip sequences are executable and cover the block,
//! and a target is what its grips make.

use robocraft_geom::metrics::Scores;
use robocraft_sim::{Scene, Simulator};
use robocraft_world::reachable::{self, PREFIX};

#[test]
fn the_sequences_are_many_short_valid_and_cover_the_whole_block() {
    let scene = Scene::default();
    let sequences = reachable::sequences().unwrap();
    assert!(sequences.len() >= 12, "{} sequences", sequences.len());
    let names = reachable::names();
    assert_eq!(names.len(), sequences.len());
    let mut seen = std::collections::HashSet::new();
    let mut reach = [0.0f32; 4];
    for (s, name) in sequences.iter().zip(&names) {
        assert_eq!(&s.name, name);
        assert!(s.name.starts_with(PREFIX));
        assert!(seen.insert(s.name.clone()), "{} twice", s.name);
        assert!(
            (2..=5).contains(&s.grips.len()),
            "{}: {} grips",
            s.name,
            s.grips.len()
        );
        for (i, g) in s.grips.iter().enumerate() {
            g.validate(i, &scene)
                .unwrap_or_else(|e| panic!("{}: {e}", s.name));
            reach[0] = reach[0].min(g.x);
            reach[1] = reach[1].max(g.x);
            reach[2] = reach[2].min(g.y);
            reach[3] = reach[3].max(g.y);
        }
        // Found with or without the prefix.
        let bare = name.strip_prefix(PREFIX).unwrap();
        assert_eq!(reachable::sequence(bare).unwrap().unwrap(), *s);
    }
    assert!(reachable::sequence("reach-nothing").is_none());
    // Grip centres reach 1.8 cm or more from the 6 cm block's centre on every side, beyond the
    // ±1.5 cm of the paper's behaviour policy.
    assert!(reach[0] <= -0.018 && reach[1] >= 0.018, "x reach {reach:?}");
    assert!(reach[2] <= -0.018 && reach[3] >= 0.018, "y reach {reach:?}");
}

#[test]
fn a_reachable_target_is_its_grips_end_state_sampled() {
    let scene = Scene::default();
    // The two-grip centred pinch.
    let sequence = &reachable::sequence("reach-pinch").unwrap().unwrap();
    assert_eq!(sequence.grips.len(), 2);
    let reached = reachable::reach(sequence, &scene, 300, 0).unwrap();
    assert_eq!(reached.name, sequence.name);
    assert_eq!(reached.points.len(), 300);

    // The same end state, by an independent run of the same grips.
    let mut sim = Simulator::new(&scene).unwrap();
    sim.run_grips(&sequence.grips, &mut |_| {}).unwrap();
    let all = sim.mpm().positions();
    for p in &reached.points {
        assert!(all.contains(p), "{p:?} is not a particle of the end state");
    }
    // Each particle is in the sample at most once.
    let mut sorted: Vec<_> = reached.points.iter().map(|p| p.map(f32::to_bits)).collect();
    sorted.sort();
    sorted.dedup();
    assert_eq!(sorted.len(), 300);

    // The floor is a real distance between two samplings (about one particle spacing by CD, as
    // the letters' is), and the shape differs from the untouched block by clearly more than
    // it: the target is worth reaching. Measured: CD 1.25 and EMD 1.64 times the floor (the
    // letters' untouched block: 1.6 and 2.4).
    assert!(reached.floor.cd > 0.0 && reached.floor.emd > 0.0);
    let untouched = Simulator::new(&scene).unwrap().mpm().positions();
    let idx = robocraft_geom::ops::farthest_point_sampling(&untouched, 300, 0).unwrap();
    let block: Vec<_> = idx.into_iter().map(|i| untouched[i]).collect();
    let gap = Scores::of(&block, &reached.points).unwrap();
    assert!(
        gap.cd > 1.15 * reached.floor.cd && gap.emd > 1.4 * reached.floor.emd,
        "untouched {gap:?} against floor {:?}",
        reached.floor
    );
}

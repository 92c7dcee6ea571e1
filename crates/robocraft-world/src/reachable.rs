//! The reachable target set: the shapes that fixed grip sequences make in the simulator from the
//! scene's object at rest. A loop that found those grips again would reach each target's floor,
//! so the set separates what the planner misses from what the action space cannot make.
//!
//! The sequences are committed as grip lists (`reachable/NAME.json`, the format `simulate
//! --grips` reads) and compiled in, so every build scores the same set.

use robocraft_geom::metrics::Scores;
use robocraft_geom::ops::farthest_point_sampling;
use robocraft_sim::{Grip, GripList, Scene, Simulator};

use crate::{Result, WorldError};

/// What every reachable target's name starts with, so it never clashes with a letter or shape.
pub const PREFIX: &str = "reach-";

/// The committed sequences, by name (without [`PREFIX`]).
const SOURCES: &[(&str, &str)] = &[
    ("pinch", include_str!("../reachable/pinch.json")),
    ("bar", include_str!("../reachable/bar.json")),
    ("square", include_str!("../reachable/square.json")),
    ("diamond", include_str!("../reachable/diamond.json")),
    ("waist", include_str!("../reachable/waist.json")),
    ("notch", include_str!("../reachable/notch.json")),
    ("wedge", include_str!("../reachable/wedge.json")),
    ("twist", include_str!("../reachable/twist.json")),
    ("corners", include_str!("../reachable/corners.json")),
    ("offset", include_str!("../reachable/offset.json")),
    ("cross", include_str!("../reachable/cross.json")),
    ("step", include_str!("../reachable/step.json")),
    ("s-bend", include_str!("../reachable/s-bend.json")),
    ("five", include_str!("../reachable/five.json")),
];

/// A named grip sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct GripSequence {
    /// The target's name, with [`PREFIX`].
    pub name: String,
    /// The grips, in execution order.
    pub grips: Vec<Grip>,
}

/// The names of the reachable targets, with [`PREFIX`], in a fixed order.
pub fn names() -> Vec<String> {
    SOURCES
        .iter()
        .map(|(n, _)| format!("{PREFIX}{n}"))
        .collect()
}

/// The sequence of `name` (with or without [`PREFIX`]), or `None` where it is not one.
pub fn sequence(name: &str) -> Option<Result<GripSequence>> {
    let bare = name.strip_prefix(PREFIX).unwrap_or(name);
    SOURCES
        .iter()
        .find(|(n, _)| *n == bare)
        .map(|(n, json)| parse(n, json))
}

/// Every sequence, in [`names`]' order.
pub fn sequences() -> Result<Vec<GripSequence>> {
    SOURCES.iter().map(|(n, json)| parse(n, json)).collect()
}

fn parse(name: &str, json: &str) -> Result<GripSequence> {
    let list: GripList = serde_json::from_str(json).map_err(|e| {
        WorldError::Sequence(format!("reachable/{name}.json is not a grip list: {e}"))
    })?;
    Ok(GripSequence {
        name: format!("{PREFIX}{name}"),
        grips: list.grips,
    })
}

/// A reachable target: its particles and its sampling floor.
#[derive(Clone, Debug)]
pub struct Reached {
    /// The target's name.
    pub name: String,
    /// `particles` of the simulated end state, by farthest point sampling from a start that
    /// `seed` picks, m.
    pub points: Vec<[f32; 3]>,
    /// Those against the same end state sampled from the start that `seed + 1` picks.
    pub floor: Scores,
}

/// The first index of a farthest point sampling of `n` points, drawn from `seed` (SplitMix64),
/// so that a target's sample differs from the one the benchmark takes of its result (index 0).
fn start_index(seed: u64, n: usize) -> usize {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z % n.max(1) as u64) as usize
}

/// Runs `sequence` in `scene` from its object at rest and samples the end state into a target
/// of `particles` points. Deterministic: the simulator is.
pub fn reach(
    sequence: &GripSequence,
    scene: &Scene,
    particles: usize,
    seed: u64,
) -> Result<Reached> {
    let mut sim = Simulator::new(scene)?;
    sim.run_grips(&sequence.grips, &mut |_| {})?;
    let all = sim.mpm().positions();
    let sample = |s: u64| -> Result<Vec<[f32; 3]>> {
        let idx = farthest_point_sampling(&all, particles, start_index(s, all.len()))?;
        Ok(idx.into_iter().map(|i| all[i]).collect())
    };
    let points = sample(seed)?;
    let other = sample(seed.wrapping_add(1))?;
    let floor = Scores::of(&points, &other)?;
    Ok(Reached {
        name: sequence.name.clone(),
        points,
        floor,
    })
}

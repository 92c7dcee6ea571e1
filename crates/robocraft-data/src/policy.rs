//! Behaviour policies of data collection: the paper's random grips around the object's centre,
//! and a shaping policy whose grips cover the whole object as it deforms.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use robocraft_sim::{Grip, Scene};
use serde::{Deserialize, Serialize};

use crate::episode::DataError;

/// How a collection chooses its grips; `collect.json` and a model's provenance record it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum GripPolicy {
    /// The paper's: every grip drawn in advance around the object's initial centre.
    Centred(CentredPolicy),
    /// For shaping: each grip drawn from the state the previous one left, anywhere on the
    /// object's footprint or just past its edge, closing up to the object's width.
    Shaping(ShapingPolicy),
}

impl Default for GripPolicy {
    fn default() -> Self {
        GripPolicy::Shaping(ShapingPolicy::default())
    }
}

/// Ranges the paper's random grips are drawn from, uniformly. `Default` follows the reference's
/// simulated data: its final finger gaps of 0.06–0.14 of a 0.25-wide block are 24–56 % of the
/// block's width, 1.5–3.5 cm of our 6 cm block.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CentredPolicy {
    /// Largest offset of the grip centre from the object's centre along x and along y, m.
    pub center_offset: f32,
    /// Range of the grip's rotation about z, rad: [0, π) covers every grip once, since a grip
    /// turned by π is the same grip.
    pub rz: (f32, f32),
    /// Range of the closest distance between the fingers' surfaces, m.
    pub d: (f32, f32),
    /// Fingertip height above the table, m: the fingers on the object's plane, as the paper
    /// records.
    pub z: f32,
}

impl Default for CentredPolicy {
    fn default() -> Self {
        CentredPolicy {
            center_offset: 0.015,
            rz: (0.0, std::f32::consts::PI),
            d: (0.015, 0.035),
            z: 0.002,
        }
    }
}

/// The shaping policy. A grip's centre is uniform over the object's footprint (the xy points
/// within `margin` of a particle's xy, so centres just past an edge have one finger push that
/// side in while the other meets air), `rz` is uniform in its range, and the closed gap `d` is
/// uniform from `d_min` up to the object's width along the closing line through the centre.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShapingPolicy {
    /// How far past the footprint's edge a grip centre may lie, m (a finger's radius).
    pub margin: f32,
    /// Range of the grip's rotation about z, rad.
    pub rz: (f32, f32),
    /// Smallest closed gap between the fingers' surfaces, m.
    pub d_min: f32,
    /// Half-width of the band about the closing line whose particles give the object's width
    /// there, m (a finger's radius).
    pub band: f32,
    /// Fingertip height above the table, m.
    pub z: f32,
}

impl Default for ShapingPolicy {
    fn default() -> Self {
        ShapingPolicy {
            margin: 0.01,
            rz: (0.0, std::f32::consts::PI),
            d_min: 0.005,
            band: 0.01,
            z: 0.002,
        }
    }
}

impl GripPolicy {
    /// The paper's policy.
    pub fn centred() -> GripPolicy {
        GripPolicy::Centred(CentredPolicy::default())
    }

    /// Grips an episode of this policy has unless told otherwise: the paper's 3, and 5 for
    /// shaping so that states several grips deep are in the data.
    pub fn default_grips_per_episode(&self) -> usize {
        match self {
            GripPolicy::Centred(_) => 3,
            GripPolicy::Shaping(_) => 5,
        }
    }

    /// Refuses empty or inverted ranges and grips the scene's gripper cannot make, naming the
    /// field.
    pub fn validate(&self, scene: &Scene) -> Result<(), DataError> {
        let bad = |m: String| Err(DataError::Config(format!("grip policy: {m}")));
        let non_negative = |name: &str, v: f32| {
            if v >= 0.0 && v.is_finite() {
                Ok(())
            } else {
                bad(format!("{name} = {v} m must be finite and >= 0"))
            }
        };
        let interval = |rz: (f32, f32)| {
            if rz.0 <= rz.1 && rz.0.is_finite() && rz.1.is_finite() {
                Ok(())
            } else {
                bad(format!("rz = {rz:?} rad is not an interval"))
            }
        };
        let opening = scene.gripper.opening;
        match self {
            GripPolicy::Centred(p) => {
                non_negative("center_offset", p.center_offset)?;
                interval(p.rz)?;
                if !(0.0 < p.d.0 && p.d.0 <= p.d.1 && p.d.1 < opening) {
                    return bad(format!(
                        "d = {:?} m must lie in (0, the opening {opening} m)",
                        p.d
                    ));
                }
                non_negative("z", p.z)
            }
            GripPolicy::Shaping(p) => {
                non_negative("margin", p.margin)?;
                interval(p.rz)?;
                if !(p.d_min > 0.0 && p.d_min < opening) {
                    return bad(format!(
                        "d_min = {} m must lie in (0, the opening {opening} m)",
                        p.d_min
                    ));
                }
                if !(p.band > 0.0 && p.band.is_finite()) {
                    return bad(format!("band = {} m must be positive", p.band));
                }
                non_negative("z", p.z)
            }
        }
    }

    /// The episode's own random stream, from `(seed, episode)` alone, so any subset of
    /// episodes, on any machine, draws the same grips.
    pub fn episode_rng(seed: u64, episode: usize) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(episode as u64);
        rng
    }

    /// The next grip of an episode. `center` is the object's initial xy centre (the centred
    /// policy grips about it), `particles` the object now (world, m; the shaping policy grips
    /// where it is). The shaping policy redraws a grip the scene's gripper cannot make (an open
    /// finger through the domain's walls, say), so its grips always run.
    pub fn next_grip(
        &self,
        rng: &mut ChaCha8Rng,
        center: [f32; 2],
        particles: &[[f32; 3]],
        scene: &Scene,
    ) -> Grip {
        let mut uniform = |lo: f32, hi: f32| lo + (hi - lo) * rng.random::<f32>();
        match self {
            GripPolicy::Centred(p) => {
                let x = center[0] + uniform(-p.center_offset, p.center_offset);
                let y = center[1] + uniform(-p.center_offset, p.center_offset);
                let rz = uniform(p.rz.0, p.rz.1);
                let d = uniform(p.d.0, p.d.1);
                Grip::new(x, y, p.z, rz, d)
            }
            GripPolicy::Shaping(p) => {
                let opening = scene.gripper.opening;
                let mut draw = || {
                    let [x, y] = footprint_point(&mut uniform, particles, p.margin, center);
                    let rz = uniform(p.rz.0, p.rz.1);
                    let width = width_along(particles, [x, y], rz, p.band);
                    // Strictly inside the opening, which a grip's validation requires.
                    let d_max = width.clamp(p.d_min, opening * 0.999);
                    let d = uniform(p.d_min, d_max);
                    Grip::new(x, y, p.z, rz, d)
                };
                let mut grip = draw();
                // Only a grip near the walls is redrawn; most of the footprint is far from them.
                for _ in 0..1000 {
                    if grip.validate(0, scene).is_ok() {
                        break;
                    }
                    grip = draw();
                }
                grip
            }
        }
    }
}

/// A point uniform over the xy points within `margin` of a particle's xy, by rejection from
/// the footprint's bounding box grown by `margin`. `fallback` is returned for an empty cloud.
fn footprint_point(
    uniform: &mut impl FnMut(f32, f32) -> f32,
    particles: &[[f32; 3]],
    margin: f32,
    fallback: [f32; 2],
) -> [f32; 2] {
    let Some(first) = particles.first() else {
        return fallback;
    };
    let (mut lo, mut hi) = ([first[0], first[1]], [first[0], first[1]]);
    for p in particles {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let r2 = margin * margin;
    // The footprint of any solid fills a good share of its grown box; the cap only guards a
    // degenerate cloud (then a particle's own xy is taken).
    for _ in 0..10_000 {
        let q = [
            uniform(lo[0] - margin, hi[0] + margin),
            uniform(lo[1] - margin, hi[1] + margin),
        ];
        let near = particles.iter().any(|p| {
            let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
            dx * dx + dy * dy <= r2
        });
        if near {
            return q;
        }
    }
    let i = ((uniform(0.0, 1.0) * particles.len() as f32) as usize).min(particles.len() - 1);
    [particles[i][0], particles[i][1]]
}

/// The object's extent, m, along the closing direction `rz` through `center`, over the
/// particles within `band` of that line (all particles where none are).
pub fn width_along(particles: &[[f32; 3]], center: [f32; 2], rz: f32, band: f32) -> f32 {
    let (s, c) = rz.sin_cos();
    let extent = |only_band: bool| {
        let mut range = (f32::INFINITY, f32::NEG_INFINITY);
        for p in particles {
            let (dx, dy) = (p[0] - center[0], p[1] - center[1]);
            if only_band && (-s * dx + c * dy).abs() > band {
                continue;
            }
            let along = c * dx + s * dy;
            range = (range.0.min(along), range.1.max(along));
        }
        range.1 - range.0
    };
    let w = extent(true);
    if w.is_finite() {
        w
    } else {
        extent(false).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn block(n: usize) -> Vec<[f32; 3]> {
        // A 6 × 6 cm footprint on a regular grid, 2 cm tall.
        let mut pts = Vec::new();
        for i in 0..n {
            for j in 0..n {
                let u = |k: usize| -0.03 + 0.06 * k as f32 / (n - 1) as f32;
                pts.push([u(i), u(j), 0.01]);
            }
        }
        pts
    }

    #[test]
    fn centred_grips_depend_on_seed_and_episode_only_and_stay_in_range() {
        let p = GripPolicy::centred();
        let scene = Scene::default();
        // Drawn in advance: the centred policy does not look at the state.
        let grips = |seed, ep, n, center| -> Vec<Grip> {
            let mut rng = GripPolicy::episode_rng(seed, ep);
            (0..n)
                .map(|_| p.next_grip(&mut rng, center, &[], &scene))
                .collect()
        };
        let a = grips(3, 17, 3, [0.0, 0.0]);
        assert_eq!(a, grips(3, 17, 3, [0.0, 0.0]));
        assert_ne!(a, grips(3, 18, 3, [0.0, 0.0]));
        assert_ne!(a, grips(4, 17, 3, [0.0, 0.0]));
        // The first grips of a longer list are the same grips.
        assert_eq!(a[..2], grips(3, 17, 2, [0.0, 0.0])[..]);
        let far = grips(1, 0, 500, [0.01, -0.01]);
        for (i, g) in far.iter().enumerate() {
            assert!((g.x - 0.01).abs() <= 0.015 && (g.y + 0.01).abs() <= 0.015);
            assert!((0.0..std::f32::consts::PI).contains(&g.rz));
            assert!((0.015..=0.035).contains(&g.d));
            g.validate(i, &scene).unwrap();
        }
    }

    #[test]
    fn shaping_grips_cover_the_footprint_and_its_margin_and_close_up_to_the_width() {
        let p = GripPolicy::default();
        let GripPolicy::Shaping(sp) = &p else {
            unreachable!()
        };
        let scene = Scene::default();
        let pts = block(31);
        let mut rng = GripPolicy::episode_rng(5, 2);
        let grips: Vec<Grip> = (0..2000)
            .map(|_| p.next_grip(&mut rng, [0.0, 0.0], &pts, &scene))
            .collect();
        let (mut outside, mut corners, mut wide) = (0, [0usize; 4], 0);
        for (i, g) in grips.iter().enumerate() {
            g.validate(i, &scene).unwrap();
            // Within the margin of the footprint: the square grown by 1 cm, corners rounded.
            let ex = (g.x.abs() - 0.03).max(0.0);
            let ey = (g.y.abs() - 0.03).max(0.0);
            assert!(
                (ex * ex + ey * ey).sqrt() <= sp.margin + 1e-4,
                "grip {i} at ({}, {}) is off the grown footprint",
                g.x,
                g.y
            );
            if ex > 0.0 || ey > 0.0 {
                outside += 1;
            }
            corners[(g.x > 0.0) as usize * 2 + (g.y > 0.0) as usize] += 1;
            assert!((0.0..std::f32::consts::PI).contains(&g.rz));
            let width = width_along(&pts, [g.x, g.y], g.rz, sp.band);
            assert!(g.d >= sp.d_min && g.d <= width.max(sp.d_min) + 1e-6);
            if g.d > 0.045 {
                wide += 1;
            }
        }
        // The grown footprint is 64 cm² of which 28 cm² past the edge: about 0.44 of the
        // centres lie outside the block.
        let share = outside as f32 / grips.len() as f32;
        assert!(
            (0.35..0.52).contains(&share),
            "{share} of centres past the edge"
        );
        for (q, c) in corners.iter().enumerate() {
            assert!(*c > 400, "quadrant {q} got {c} of 2000 centres");
        }
        assert!(wide > 100, "only {wide} grips closed to more than 4.5 cm");
    }

    #[test]
    fn shaping_grips_follow_the_object() {
        // A block moved 5 cm along x is gripped where it now is.
        let p = GripPolicy::default();
        let scene = Scene::default();
        let pts: Vec<[f32; 3]> = block(21)
            .iter()
            .map(|q| [q[0] + 0.02, q[1], q[2]])
            .collect();
        let mut rng = GripPolicy::episode_rng(0, 0);
        for i in 0..500 {
            let g = p.next_grip(&mut rng, [0.0, 0.0], &pts, &scene);
            assert!((-0.02..=0.06).contains(&g.x), "x = {}", g.x);
            g.validate(i, &scene).unwrap();
        }
        // Near the domain's walls, grips whose open fingers would cross them are redrawn.
        let (_, hi) = scene.domain.interior();
        let near_wall: Vec<[f32; 3]> = block(21)
            .iter()
            .map(|q| [q[0] + hi[0] - 0.06, q[1], q[2]])
            .collect();
        for i in 0..200 {
            let g = p.next_grip(&mut rng, [0.0, 0.0], &near_wall, &scene);
            g.validate(i, &scene).unwrap();
        }
        // Same stream, same state, same grips.
        let draw = |seed| {
            let mut rng = GripPolicy::episode_rng(seed, 4);
            p.next_grip(&mut rng, [0.0, 0.0], &pts, &scene)
        };
        assert_eq!(draw(9), draw(9));
        assert_ne!(draw(9), draw(10));
    }

    #[test]
    fn width_along_measures_the_band_through_the_centre() {
        let pts = block(61);
        assert!((width_along(&pts, [0.0, 0.0], 0.0, 0.005) - 0.06).abs() < 1e-5);
        let diag = width_along(&pts, [0.0, 0.0], std::f32::consts::FRAC_PI_4, 0.001);
        assert!((diag - 0.06 * 2f32.sqrt()).abs() < 2e-3, "{diag}");
        // A line past the block's corner misses it: the whole extent is used.
        let off = width_along(&pts, [0.06, 0.06], 0.0, 0.001);
        assert!((off - 0.06).abs() < 1e-5, "{off}");
    }

    #[test]
    fn bad_settings_are_refused_naming_the_field() {
        let scene = Scene::default();
        let centred = |f: fn(&mut CentredPolicy)| {
            let mut p = CentredPolicy::default();
            f(&mut p);
            GripPolicy::Centred(p)
                .validate(&scene)
                .unwrap_err()
                .to_string()
        };
        let shaping = |f: fn(&mut ShapingPolicy)| {
            let mut p = ShapingPolicy::default();
            f(&mut p);
            GripPolicy::Shaping(p)
                .validate(&scene)
                .unwrap_err()
                .to_string()
        };
        assert!(centred(|p| p.d = (0.02, 0.2)).contains("d = "));
        assert!(centred(|p| p.center_offset = -1.0).contains("center_offset"));
        assert!(shaping(|p| p.margin = f32::NAN).contains("margin"));
        assert!(shaping(|p| p.d_min = 0.0).contains("d_min"));
        assert!(shaping(|p| p.d_min = 0.09).contains("d_min"));
        assert!(shaping(|p| p.rz = (1.0, 0.0)).contains("rz"));
        assert!(shaping(|p| p.band = 0.0).contains("band"));
        assert!(shaping(|p| p.z = -0.001).contains("z = "));
        GripPolicy::default().validate(&scene).unwrap();
        GripPolicy::centred().validate(&scene).unwrap();
    }

    #[test]
    fn policies_round_trip_through_json_and_unknown_fields_are_refused() {
        for p in [GripPolicy::default(), GripPolicy::centred()] {
            let text = serde_json::to_string(&p).unwrap();
            assert_eq!(serde_json::from_str::<GripPolicy>(&text).unwrap(), p);
        }
        let text = r#"{"kind": "shaping", "margin": 0.01, "rz": [0, 3], "d_min": 0.005,
            "band": 0.01, "z": 0.002, "speed": 1}"#;
        let e = serde_json::from_str::<GripPolicy>(text)
            .unwrap_err()
            .to_string();
        assert!(e.contains("speed"), "{e}");
    }
}

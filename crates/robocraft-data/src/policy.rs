//! The behaviour policy of data collection: random grips around the object, as the paper's.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use robocraft_sim::{Grip, Scene};

use crate::episode::DataError;

/// Ranges the random grips are drawn from, uniformly. `Default` follows the reference's
/// simulated data: its final finger gaps of 0.06–0.14 of a 0.25-wide block are 24–56 % of the
/// block's width, 1.5–3.5 cm of our 6 cm block.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripPolicy {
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

impl Default for GripPolicy {
    fn default() -> Self {
        GripPolicy {
            center_offset: 0.015,
            rz: (0.0, std::f32::consts::PI),
            d: (0.015, 0.035),
            z: 0.002,
        }
    }
}

impl GripPolicy {
    /// Refuses empty or inverted ranges and grips the scene's gripper cannot make.
    pub fn validate(&self, scene: &Scene) -> Result<(), DataError> {
        let bad = |m: String| Err(DataError::Config(format!("grip policy: {m}")));
        if !(self.center_offset >= 0.0 && self.center_offset.is_finite()) {
            return bad(format!(
                "center_offset {} m must be >= 0",
                self.center_offset
            ));
        }
        if !(self.rz.0 <= self.rz.1 && self.rz.0.is_finite() && self.rz.1.is_finite()) {
            return bad(format!("rz range {:?} is not an interval", self.rz));
        }
        if !(0.0 < self.d.0 && self.d.0 <= self.d.1 && self.d.1 < scene.gripper.opening) {
            return bad(format!(
                "d range {:?} m must lie in (0, the opening {} m)",
                self.d, scene.gripper.opening
            ));
        }
        if !(self.z >= 0.0 && self.z.is_finite()) {
            return bad(format!("z {} m must be >= 0", self.z));
        }
        Ok(())
    }

    /// The grips of episode `episode`, from `(seed, episode)` alone: the episode's own ChaCha
    /// stream, so any subset of episodes, on any machine, draws the same grips.
    pub fn episode_grips(
        &self,
        seed: u64,
        episode: usize,
        center: [f32; 2],
        count: usize,
    ) -> Vec<Grip> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(episode as u64);
        let mut uniform = |lo: f32, hi: f32| lo + (hi - lo) * rng.random::<f32>();
        (0..count)
            .map(|_| {
                let x = center[0] + uniform(-self.center_offset, self.center_offset);
                let y = center[1] + uniform(-self.center_offset, self.center_offset);
                let rz = uniform(self.rz.0, self.rz.1);
                let d = uniform(self.d.0, self.d.1);
                Grip::new(x, y, self.z, rz, d)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grips_depend_on_seed_and_episode_only_and_stay_in_range() {
        let p = GripPolicy::default();
        let a = p.episode_grips(3, 17, [0.0, 0.0], 3);
        assert_eq!(a, p.episode_grips(3, 17, [0.0, 0.0], 3));
        assert_ne!(a, p.episode_grips(3, 18, [0.0, 0.0], 3));
        assert_ne!(a, p.episode_grips(4, 17, [0.0, 0.0], 3));
        // The first grips of a longer list are the same grips.
        assert_eq!(a[..2], p.episode_grips(3, 17, [0.0, 0.0], 2)[..]);
        let scene = Scene::default();
        for (i, g) in p.episode_grips(1, 0, [0.01, -0.01], 500).iter().enumerate() {
            assert!((g.x - 0.01).abs() <= 0.015 && (g.y + 0.01).abs() <= 0.015);
            assert!((0.0..std::f32::consts::PI).contains(&g.rz));
            assert!((0.015..=0.035).contains(&g.d));
            g.validate(i, &scene).unwrap();
        }
    }

    #[test]
    fn bad_ranges_are_refused() {
        let scene = Scene::default();
        let p = GripPolicy {
            d: (0.02, 0.2),
            ..GripPolicy::default()
        };
        let e = p.validate(&scene).unwrap_err().to_string();
        assert!(e.contains("d range"), "{e}");
    }
}

//! Material and solver constants, SI units.

use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};

/// Constants of the MLS-MPM solver and of the plasticine it simulates.
///
/// `Default` is PlasticineLab's material (`plb/config/default_config.py`: E 5e3, ν 0.2,
/// yield 50, ρ 1, dt 1e-4, 64³ cells over the unit cube) read at 0.25 m per unit and
/// ρ = 1200 kg/m³ (Play-Doh's density). Stress scales as ρ·L²/T², ×75 here, which keeps the
/// dimensionless von Mises threshold `yield / 2μ ≈ 0.012` on log strain, so the material keeps
/// a pinched groove exactly as PlasticineLab's does.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpmParams {
    /// Young's modulus E, Pa (PlasticineLab 5e3 × 75).
    pub youngs_modulus: f32,
    /// Poisson's ratio ν, dimensionless (PlasticineLab 0.2).
    pub poisson_ratio: f32,
    /// von Mises yield stress, Pa (PlasticineLab 50 × 75).
    pub yield_stress: f32,
    /// Density ρ, kg/m³ (Play-Doh is about 1.2 g/cm³).
    pub density: f32,
    /// Time step of one substep, s (PlasticineLab 1e-4 at 64³ cells).
    pub dt: f32,
    /// Gravity, m/s², world frame (z up).
    pub gravity: [f32; 3],
    /// Lower clamp of the singular values of F before the log-strain return mapping,
    /// dimensionless (PlasticineLab 0.05): keeps `ln σ` finite under extreme compression.
    pub min_singular_value: f32,
    /// Softness of the fingers' collision layer, 1/m (PlasticineLab 666 per unit = 2664 /m):
    /// a grid node at distance `s` outside a finger is projected with weight `exp(-softness·s)`,
    /// applied where that weight exceeds 0.1 (within 0.86 mm).
    pub collider_softness: f32,
}

impl Default for MpmParams {
    fn default() -> Self {
        MpmParams {
            youngs_modulus: 375e3,
            poisson_ratio: 0.2,
            yield_stress: 3.75e3,
            density: 1200.0,
            dt: 1e-4,
            gravity: [0.0, 0.0, -9.81],
            min_singular_value: 0.05,
            collider_softness: 2664.0,
        }
    }
}

/// Largest fraction of the stability bounds the time step may use.
pub const STABILITY_SAFETY: f32 = 1.0;

impl MpmParams {
    /// Lamé's first parameter λ, Pa.
    pub fn lambda(&self) -> f32 {
        let (e, nu) = (self.youngs_modulus, self.poisson_ratio);
        e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    }

    /// Shear modulus μ, Pa.
    pub fn mu(&self) -> f32 {
        self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))
    }

    /// Speed of pressure waves `√((λ + 2μ)/ρ)`, m/s.
    pub fn wave_speed(&self) -> f32 {
        ((self.lambda() + 2.0 * self.mu()) / self.density).sqrt()
    }

    /// Largest stable time step on cells of size `dx` (m), for material and tools moving at up
    /// to `max_speed` (m/s): the elastic-wave bound `dx / c` and the CFL bound `dx / v`.
    pub fn max_stable_dt(&self, dx: f32, max_speed: f32) -> f32 {
        let elastic = dx / self.wave_speed();
        let cfl = if max_speed > 0.0 {
            dx / max_speed
        } else {
            f32::INFINITY
        };
        STABILITY_SAFETY * elastic.min(cfl)
    }

    /// Refuses constants that are not physical or a time step the solver cannot run stably.
    pub fn validate(&self, dx: f32, max_speed: f32) -> Result<()> {
        let bad = |field: &str, why: String| Err(SimError::Params(format!("{field}: {why}")));
        let finite = [
            ("youngs_modulus", self.youngs_modulus),
            ("poisson_ratio", self.poisson_ratio),
            ("yield_stress", self.yield_stress),
            ("density", self.density),
            ("dt", self.dt),
            ("min_singular_value", self.min_singular_value),
            ("collider_softness", self.collider_softness),
        ];
        for (name, v) in finite {
            if !v.is_finite() {
                return bad(name, format!("{v} is not a finite number"));
            }
        }
        if self.gravity.iter().any(|g| !g.is_finite()) {
            return bad("gravity", format!("{:?} is not finite", self.gravity));
        }
        if self.youngs_modulus <= 0.0 {
            return bad(
                "youngs_modulus",
                format!("{} Pa must be positive", self.youngs_modulus),
            );
        }
        if !(0.0..0.5).contains(&self.poisson_ratio) {
            return bad(
                "poisson_ratio",
                format!("{} must lie in [0, 0.5)", self.poisson_ratio),
            );
        }
        if self.yield_stress <= 0.0 {
            return bad(
                "yield_stress",
                format!("{} Pa must be positive", self.yield_stress),
            );
        }
        if self.density <= 0.0 {
            return bad(
                "density",
                format!("{} kg/m³ must be positive", self.density),
            );
        }
        if !(self.min_singular_value > 0.0 && self.min_singular_value < 1.0) {
            return bad(
                "min_singular_value",
                format!("{} must lie in (0, 1)", self.min_singular_value),
            );
        }
        if self.collider_softness < 0.0 {
            return bad(
                "collider_softness",
                format!("{} must not be negative", self.collider_softness),
            );
        }
        let limit = self.max_stable_dt(dx, max_speed);
        if !(self.dt > 0.0 && self.dt <= limit) {
            return Err(SimError::Unstable(format!(
                "dt = {:.3e} s exceeds the stable step {:.3e} s for cells of {:.2} mm \
                 (elastic waves at {:.1} m/s need dt < dx/c = {:.3e} s; tools at {:.2} m/s need \
                 dt < dx/v = {:.3e} s); lower dt, soften the material or coarsen the grid",
                self.dt,
                limit,
                dx * 1e3,
                self.wave_speed(),
                dx / self.wave_speed(),
                max_speed,
                if max_speed > 0.0 {
                    dx / max_speed
                } else {
                    f32::INFINITY
                },
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_matches_plasticinelab_in_si() {
        let p = MpmParams::default();
        // The dimensionless von Mises threshold of PlasticineLab: 50 / (2 · 5e3 / 2.4).
        let plb = 50.0 / (2.0 * (5e3 / (2.0 * 1.2)));
        assert!((p.yield_stress / (2.0 * p.mu()) - plb).abs() < 1e-6);
        let dx = 0.25 / 64.0;
        assert!(
            (dx / p.wave_speed() - 2.0e-4).abs() < 0.3e-4,
            "{}",
            dx / p.wave_speed()
        );
        p.validate(dx, 1.0).unwrap();
    }

    #[test]
    fn unstable_step_is_refused_with_reason() {
        let p = MpmParams {
            dt: 5e-4,
            ..MpmParams::default()
        };
        let err = p.validate(0.25 / 64.0, 0.3).unwrap_err().to_string();
        assert!(err.contains("dt = 5.000e-4"), "{err}");
        let stiff = MpmParams {
            youngs_modulus: 5e7,
            ..MpmParams::default()
        };
        assert!(stiff.validate(0.25 / 64.0, 0.3).is_err());
        let bad = MpmParams {
            poisson_ratio: 0.5,
            ..MpmParams::default()
        };
        assert!(bad
            .validate(0.25 / 64.0, 0.3)
            .unwrap_err()
            .to_string()
            .contains("poisson_ratio"));
    }
}

//! The depth camera's imperfections: range noise, quantisation, dropped pixels, colour noise.

use crate::error::{RenderError, Result};

/// A RealSense-like noise model. `Default` is on; [`NoiseParams::off`] renders ideal images.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseParams {
    /// Whether any noise is added.
    pub enabled: bool,
    /// Standard deviation of the depth noise at `reference_depth`, m. Stereo depth error grows
    /// with the square of the distance; the D415 gives about 1 mm at 0.4 m.
    pub depth_sigma: f32,
    /// Depth at which `depth_sigma` holds, m.
    pub reference_depth: f32,
    /// A pixel whose depth differs from a 4-neighbour's by more than this is on a depth edge, m.
    pub edge_jump: f32,
    /// Probability that a depth-edge pixel has no reading (stereo occlusion and flying pixels).
    pub edge_dropout: f32,
    /// Angle between the view ray and the surface normal from which readings start to drop, rad.
    pub grazing_start: f32,
    /// Angle at which every reading is dropped, rad; in between the probability rises linearly.
    pub grazing_end: f32,
    /// Standard deviation of the colour noise per channel, 8-bit levels.
    pub color_sigma: f32,
}

impl Default for NoiseParams {
    fn default() -> Self {
        NoiseParams {
            enabled: true,
            depth_sigma: 0.001,
            reference_depth: 0.4,
            edge_jump: 0.01,
            edge_dropout: 0.5,
            grazing_start: 75f32.to_radians(),
            grazing_end: 87f32.to_radians(),
            color_sigma: 2.0,
        }
    }
}

impl NoiseParams {
    /// No noise: ideal depth (still quantised to the depth image's unit) and colour.
    pub fn off() -> NoiseParams {
        NoiseParams {
            enabled: false,
            ..NoiseParams::default()
        }
    }

    /// Refuses values that are not probabilities, distances or angles.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, reason: String| Err(RenderError::InvalidParameter { name, reason });
        if !(self.depth_sigma >= 0.0 && self.reference_depth > 0.0) {
            return bad(
                "depth_sigma",
                "needs sigma >= 0 and a positive reference depth".into(),
            );
        }
        if !(0.0..=1.0).contains(&self.edge_dropout) {
            return bad(
                "edge_dropout",
                format!("{} is not a probability", self.edge_dropout),
            );
        }
        if !(self.edge_jump > 0.0 && self.edge_jump.is_finite()) {
            return bad(
                "edge_jump",
                format!("{} m must be positive", self.edge_jump),
            );
        }
        if !(0.0 <= self.grazing_start && self.grazing_start < self.grazing_end) {
            return bad("grazing_start", "needs 0 <= start < end".into());
        }
        if !(self.color_sigma >= 0.0 && self.color_sigma.is_finite()) {
            return bad("color_sigma", format!("{} must be >= 0", self.color_sigma));
        }
        Ok(())
    }
}

/// SplitMix64: a counter-based generator, so each pixel's noise depends only on (seed, camera,
/// pixel) and not on the order pixels are visited in.
#[inline]
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A standard normal variate, approximated by the sum of four uniforms (Irwin–Hall) taken from
/// the four 16-bit parts of a hash: within 1 % of a Gaussian's spread and cheap per pixel.
#[inline]
pub fn normal(h: u64) -> f32 {
    let s = (h & 0xffff) + ((h >> 16) & 0xffff) + ((h >> 32) & 0xffff) + (h >> 48);
    (s as f32 / 65535.0 - 2.0) * 3f32.sqrt()
}

/// A uniform variate in [0, 1) from a hash.
#[inline]
pub fn uniform(h: u64) -> f32 {
    (h >> 40) as f32 / (1u64 << 24) as f32
}

//! Cropping to an axis-aligned box.

use rayon::prelude::*;

/// Indices of the points inside the box `[lo, hi]` (inclusive), ascending.
pub fn crop_box(points: &[[f32; 3]], lo: [f32; 3], hi: [f32; 3]) -> Vec<usize> {
    let inside = |p: &[f32; 3]| (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]);
    points
        .par_iter()
        .enumerate()
        .with_min_len(4096)
        .filter(|(_, p)| inside(p))
        .map(|(i, _)| i)
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn keeps_inside_points_in_order() {
        let pts = [
            [0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [0.5, 0.5, 1.0],
            [0.5, -0.1, 0.5],
        ];
        assert_eq!(super::crop_box(&pts, [0.0; 3], [1.0; 3]), vec![0, 2]);
    }
}

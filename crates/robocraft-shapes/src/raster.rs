//! Top views: targets and particle clouds as binary masks on a grid over the table.

use crate::outline::Outline;

/// How a particle cloud is drawn as a surface from above.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParticleView {
    /// Closing radius, m: gaps between particles narrower than twice this are filled. 5 mm
    /// bridges the gaps of 300 particles over the default object (spacing 6.7 mm, about four
    /// layers deep) seen from above, while filling little of a letter's notches: the targets,
    /// as tall as the block, match their glyphs with mean IoU 0.952 (0.858 at 4 mm, 0.956 at
    /// 6 mm, whose worst letter is worse).
    pub closing: f64,
    /// Growth after the closing, m: it gives back the scallops the closing cuts between the
    /// outermost particles. 0.7 mm gave the targets' particle views the best agreement with their
    /// glyphs (mean IoU 0.937 against 0.898 without it).
    pub growth: f64,
}

impl Default for ParticleView {
    fn default() -> Self {
        ParticleView {
            closing: 0.005,
            growth: 0.0007,
        }
    }
}

/// A binary image over the table seen from above. Row 0 is the largest y, so the image reads as
/// the table does from above with x to the right.
#[derive(Clone, Debug, PartialEq)]
pub struct TopView {
    /// World xy of the left edge and top edge (largest y), m.
    pub origin: [f64; 2],
    /// Pixel side, m.
    pub pixel: f64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major cells, `true` where the shape is.
    pub mask: Vec<bool>,
}

impl TopView {
    /// An empty view covering `[lo, hi]` with `pixel`-sized cells.
    pub fn empty(lo: [f64; 2], hi: [f64; 2], pixel: f64) -> TopView {
        let width = ((hi[0] - lo[0]) / pixel).ceil().max(1.0) as usize;
        let height = ((hi[1] - lo[1]) / pixel).ceil().max(1.0) as usize;
        TopView {
            origin: [lo[0], hi[1]],
            pixel,
            width,
            height,
            mask: vec![false; width * height],
        }
    }

    /// World xy of a cell's centre.
    pub fn center_of(&self, col: usize, row: usize) -> [f64; 2] {
        [
            self.origin[0] + (col as f64 + 0.5) * self.pixel,
            self.origin[1] - (row as f64 + 0.5) * self.pixel,
        ]
    }

    /// The cell holding a world point, if it is on the view.
    pub fn cell_of(&self, p: [f64; 2]) -> Option<(usize, usize)> {
        let c = ((p[0] - self.origin[0]) / self.pixel).floor();
        let r = ((self.origin[1] - p[1]) / self.pixel).floor();
        (c >= 0.0 && r >= 0.0 && (c as usize) < self.width && (r as usize) < self.height)
            .then_some((c as usize, r as usize))
    }

    /// The same grid with every cell set by `inside` at its centre.
    pub fn fill(&self, inside: impl Fn([f64; 2]) -> bool) -> TopView {
        let mut v = self.clone();
        for row in 0..v.height {
            for col in 0..v.width {
                v.mask[row * v.width + col] = inside(self.center_of(col, row));
            }
        }
        v
    }

    /// An outline's view on this grid.
    pub fn of_outline(&self, outline: &Outline) -> TopView {
        self.fill(|p| outline.contains(p))
    }

    /// The top view of a particle cloud as a surface would look from above: the union of discs of
    /// `radius` about the particles' xy, then eroded by `radius` again (a morphological closing).
    /// Gaps between neighbours under `2 radius` close, but the outer edge stays at the outermost
    /// particles instead of growing a disc's width past them.
    pub fn of_particles(&self, points: &[[f32; 3]], radius: f64) -> TopView {
        let mut seeds = vec![false; self.mask.len()];
        for p in points {
            if let Some((c, r)) = self.cell_of([p[0] as f64, p[1] as f64]) {
                seeds[r * self.width + c] = true;
            }
        }
        let r2 = (radius / self.pixel).powi(2);
        let near = squared_distance_transform(&seeds, self.width, self.height);
        let dilated: Vec<bool> = near.iter().map(|&d| d <= r2).collect();
        let outside: Vec<bool> = dilated.iter().map(|&d| !d).collect();
        let far = squared_distance_transform(&outside, self.width, self.height);
        let mut v = self.clone();
        v.mask = far.iter().map(|&d| d > r2).collect();
        v
    }

    /// A cloud's top view: [`Self::of_particles`] with `view.closing`, grown by `view.growth`.
    pub fn of_cloud(&self, points: &[[f32; 3]], view: ParticleView) -> TopView {
        self.of_particles(points, view.closing).grown(view.growth)
    }

    /// The view dilated by `distance` m.
    pub fn grown(&self, distance: f64) -> TopView {
        let d = squared_distance_transform(&self.mask, self.width, self.height);
        let r2 = (distance / self.pixel).powi(2);
        let mut v = self.clone();
        v.mask = d.iter().map(|&x| x <= r2).collect();
        v
    }

    /// Cells set.
    pub fn count(&self) -> usize {
        self.mask.iter().filter(|&&m| m).count()
    }

    /// Area of the set cells, m².
    pub fn area(&self) -> f64 {
        self.count() as f64 * self.pixel * self.pixel
    }

    /// Intersection over union with a view on the same grid (1 when both are empty).
    pub fn iou(&self, other: &TopView) -> f64 {
        assert_eq!(
            (self.width, self.height),
            (other.width, other.height),
            "IoU needs views on one grid"
        );
        let (mut inter, mut union) = (0usize, 0usize);
        for (a, b) in self.mask.iter().zip(&other.mask) {
            inter += (*a && *b) as usize;
            union += (*a || *b) as usize;
        }
        if union == 0 {
            1.0
        } else {
            inter as f64 / union as f64
        }
    }
}

/// Squared Euclidean distance, in cells, from every cell to the nearest `true` cell (exact, by
/// Felzenszwalb and Huttenlocher's separable lower envelope of parabolas). Cells past the edge
/// count as `false`; with no `true` cell at all every distance is infinite.
pub fn squared_distance_transform(seeds: &[bool], width: usize, height: usize) -> Vec<f64> {
    let mut grid: Vec<f64> = seeds
        .iter()
        .map(|&s| if s { 0.0 } else { f64::INFINITY })
        .collect();
    let mut f = Vec::new();
    let mut out = Vec::new();
    for col in 0..width {
        f.clear();
        f.extend((0..height).map(|r| grid[r * width + col]));
        envelope_1d(&f, &mut out);
        for r in 0..height {
            grid[r * width + col] = out[r];
        }
    }
    for row in 0..height {
        f.clear();
        f.extend_from_slice(&grid[row * width..(row + 1) * width]);
        envelope_1d(&f, &mut out);
        grid[row * width..(row + 1) * width].copy_from_slice(&out);
    }
    grid
}

/// One dimension of the distance transform: `out[q] = min_p (q − p)² + f[p]`.
fn envelope_1d(f: &[f64], out: &mut Vec<f64>) {
    let n = f.len();
    out.clear();
    out.resize(n, f64::INFINITY);
    let finite: Vec<usize> = (0..n).filter(|&p| f[p].is_finite()).collect();
    if finite.is_empty() {
        return;
    }
    // Parabola apexes v and the boundaries z between them, over the finite samples only.
    let mut v: Vec<usize> = Vec::with_capacity(finite.len());
    let mut z: Vec<f64> = Vec::with_capacity(finite.len() + 1);
    let meet = |q: usize, p: usize| {
        ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q as f64 - p as f64))
    };
    for &q in &finite {
        while let Some(&p) = v.last() {
            let s = meet(q, p);
            if s <= *z.last().expect("one boundary per apex") {
                v.pop();
                z.pop();
            } else {
                break;
            }
        }
        if v.is_empty() {
            v.push(q);
            z.push(f64::NEG_INFINITY);
        } else {
            let s = meet(q, *v.last().expect("checked non-empty"));
            v.push(q);
            z.push(s);
        }
    }
    let mut k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while k + 1 < v.len() && z[k + 1] < q as f64 {
            k += 1;
        }
        let d = q as f64 - v[k] as f64;
        *o = d * d + f[v[k]];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_transform_matches_brute_force() {
        let (w, h) = (23, 17);
        let seeds: Vec<bool> = (0..w * h).map(|i| (i * 7919) % 37 == 0).collect();
        let d = squared_distance_transform(&seeds, w, h);
        for r in 0..h {
            for c in 0..w {
                let mut best = f64::INFINITY;
                for (i, _) in seeds.iter().enumerate().filter(|(_, &s)| s) {
                    let (sr, sc) = ((i / w) as f64, (i % w) as f64);
                    best = best.min((sr - r as f64).powi(2) + (sc - c as f64).powi(2));
                }
                assert_eq!(d[r * w + c], best, "cell ({c}, {r})");
            }
        }
    }

    #[test]
    fn no_seed_is_infinitely_far() {
        let d = squared_distance_transform(&[false; 12], 4, 3);
        assert!(d.iter().all(|x| x.is_infinite()));
    }

    #[test]
    fn closing_fills_between_particles_and_keeps_the_edge() {
        let view = TopView::empty([-0.02, -0.02], [0.02, 0.02], 0.0002);
        // A 2 cm square of particles 3 mm apart.
        let mut pts = Vec::new();
        for i in 0..=6 {
            for j in 0..=6 {
                pts.push([-0.009 + 0.003 * i as f32, -0.009 + 0.003 * j as f32, 0.0]);
            }
        }
        let closed = view.of_particles(&pts, 0.003);
        // Nothing grows past the outermost particles (one cell of snapping allowed)...
        let hull = view.fill(|p| p[0].abs() <= 0.0092 && p[1].abs() <= 0.0092);
        assert_eq!(
            closed.iou(&hull),
            closed.count() as f64 / hull.count() as f64
        );
        // ...and everything inside them is filled but the scallops a 3 mm disc cuts between
        // neighbours 3 mm apart (3 − √(3² − 1.5²) = 0.4 mm deep) and a cell of snapping.
        let inner = view.fill(|p| p[0].abs() <= 0.0083 && p[1].abs() <= 0.0083);
        assert_eq!(
            inner.iou(&closed),
            inner.count() as f64 / closed.count() as f64
        );
    }
}

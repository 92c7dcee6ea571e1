//! Where target outlines come from: the shipped glyph font and five drawn shapes.

use std::f64::consts::PI;

use crate::error::{Result, ShapeError};
use crate::outline::{signed_area, Outline};

/// The glyph font shipped with the crate (DejaVu Sans Bold cut to A–Z and 0–9; see
/// `assets/README.md`).
pub const GLYPH_FONT: &[u8] = include_bytes!("../assets/RobocraftGlyphs-Bold.ttf");

/// The five targets that are not letters.
pub const OTHER_SHAPES: [&str; 5] = ["heart", "star", "cross", "crescent", "diamond"];

/// Line segments per quadratic Bézier when flattening glyph outlines. DejaVu's curves span at most
/// a quarter turn, so 8 segments keep the chord error under 0.05 % of the letter's size.
const QUAD_SEGMENTS: usize = 8;
/// Line segments per cubic Bézier (TrueType has none, but an OpenType font could).
const CUBIC_SEGMENTS: usize = 12;
/// Vertices of curved drawn shapes (heart, crescent arcs).
const CURVE_VERTICES: usize = 128;

/// Collects a glyph's contours as polygons, flattening its curves.
#[derive(Default)]
struct ContourBuilder {
    contours: Vec<Vec<[f64; 2]>>,
    current: Vec<[f64; 2]>,
}

impl ContourBuilder {
    fn last(&self) -> [f64; 2] {
        *self.current.last().unwrap_or(&[0.0, 0.0])
    }
}

impl ttf_parser::OutlineBuilder for ContourBuilder {
    fn move_to(&mut self, x: f32, y: f32) {
        if !self.current.is_empty() {
            self.contours.push(std::mem::take(&mut self.current));
        }
        self.current.push([x as f64, y as f64]);
    }

    fn line_to(&mut self, x: f32, y: f32) {
        self.current.push([x as f64, y as f64]);
    }

    fn quad_to(&mut self, x1: f32, y1: f32, x: f32, y: f32) {
        let p0 = self.last();
        let (p1, p2) = ([x1 as f64, y1 as f64], [x as f64, y as f64]);
        for i in 1..=QUAD_SEGMENTS {
            let t = i as f64 / QUAD_SEGMENTS as f64;
            let u = 1.0 - t;
            self.current.push([
                u * u * p0[0] + 2.0 * u * t * p1[0] + t * t * p2[0],
                u * u * p0[1] + 2.0 * u * t * p1[1] + t * t * p2[1],
            ]);
        }
    }

    fn curve_to(&mut self, x1: f32, y1: f32, x2: f32, y2: f32, x: f32, y: f32) {
        let p0 = self.last();
        let p = [
            [x1 as f64, y1 as f64],
            [x2 as f64, y2 as f64],
            [x as f64, y as f64],
        ];
        for i in 1..=CUBIC_SEGMENTS {
            let t = i as f64 / CUBIC_SEGMENTS as f64;
            let u = 1.0 - t;
            let w = [u * u * u, 3.0 * u * u * t, 3.0 * u * t * t, t * t * t];
            self.current.push([
                w[0] * p0[0] + w[1] * p[0][0] + w[2] * p[1][0] + w[3] * p[2][0],
                w[0] * p0[1] + w[1] * p[0][1] + w[2] * p[1][1] + w[3] * p[2][1],
            ]);
        }
    }

    fn close(&mut self) {
        if !self.current.is_empty() {
            self.contours.push(std::mem::take(&mut self.current));
        }
    }
}

/// Every contour of a capital letter or digit, holes included, in font units (y up), as the font
/// has them.
pub fn glyph_contours(letter: char) -> Result<Vec<Vec<[f64; 2]>>> {
    let face = ttf_parser::Face::parse(GLYPH_FONT, 0)
        .map_err(|e| ShapeError::Font(format!("cannot parse the shipped font: {e}")))?;
    let id = face
        .glyph_index(letter)
        .ok_or_else(|| ShapeError::Font(format!("the font has no glyph for `{letter}`")))?;
    let mut builder = ContourBuilder::default();
    face.outline_glyph(id, &mut builder)
        .ok_or_else(|| ShapeError::Font(format!("the glyph of `{letter}` has no outline")))?;
    ttf_parser::OutlineBuilder::close(&mut builder);
    Ok(builder.contours)
}

/// A capital letter's or digit's outline with only its outer contours, as the paper's targets: a
/// hole (in A, B, D, O, P, Q, R, 0, 4, 6, 8, 9) would be a tunnel through the dough that no pinch
/// can make.
///
/// Outer contours and holes wind opposite ways; the largest contour is always outer, so the
/// contours winding as it does are the outer ones, whatever convention the font follows.
pub fn glyph_outline(letter: char) -> Result<Outline> {
    let contours = glyph_contours(letter)?;
    let largest = contours
        .iter()
        .map(|c| signed_area(c))
        .max_by(|a, b| a.abs().total_cmp(&b.abs()))
        .ok_or_else(|| ShapeError::Font(format!("the glyph of `{letter}` is empty")))?;
    let outer = contours
        .into_iter()
        .filter(|c| signed_area(c).signum() == largest.signum())
        .collect();
    Ok(Outline::new(outer))
}

fn circle_arc(center: [f64; 2], radius: f64, from: f64, to: f64, n: usize) -> Vec<[f64; 2]> {
    (0..=n)
        .map(|i| {
            let a = from + (to - from) * i as f64 / n as f64;
            [center[0] + radius * a.cos(), center[1] + radius * a.sin()]
        })
        .collect()
}

/// The classic parametric heart, x = 16 sin³t, y = 13 cos t − 5 cos 2t − 2 cos 3t − cos 4t.
fn heart() -> Outline {
    let pts = (0..CURVE_VERTICES)
        .map(|i| {
            let t = 2.0 * PI * i as f64 / CURVE_VERTICES as f64;
            [
                16.0 * t.sin().powi(3),
                13.0 * t.cos() - 5.0 * (2.0 * t).cos() - 2.0 * (3.0 * t).cos() - (4.0 * t).cos(),
            ]
        })
        .collect();
    Outline::new(vec![pts])
}

/// Inner-to-outer radius of the star. A regular pentagram's 0.382 gives arms too thin to pinch;
/// 0.5 keeps five clear points with arms about as wide as a finger.
pub const STAR_INNER_RATIO: f64 = 0.5;

/// A five-pointed star, one point up, outer radius 1.
fn star() -> Outline {
    let pts = (0..10)
        .map(|i| {
            let r = if i % 2 == 0 { 1.0 } else { STAR_INNER_RATIO };
            let a = PI / 2.0 + PI * i as f64 / 5.0;
            [r * a.cos(), r * a.sin()]
        })
        .collect();
    Outline::new(vec![pts])
}

/// Arm width of the cross as a fraction of its span: a plus of five equal squares.
pub const CROSS_ARM: f64 = 1.0 / 3.0;

/// A plus sign spanning [−1/2, 1/2]² with arms `CROSS_ARM` wide.
fn cross() -> Outline {
    let (a, b) = (CROSS_ARM / 2.0, 0.5);
    Outline::new(vec![vec![
        [a, -b],
        [a, -a],
        [b, -a],
        [b, a],
        [a, a],
        [a, b],
        [-a, b],
        [-a, a],
        [-b, a],
        [-b, -a],
        [-a, -a],
        [-a, -b],
    ]])
}

/// Crescent geometry: the unit disc minus a disc of this radius centred this far to the right.
pub const CRESCENT_CUT: (f64, f64) = (0.85, 0.55);

/// A crescent opening to the right: the unit disc minus the disc `CRESCENT_CUT`.
fn crescent() -> Outline {
    let (r2, d) = CRESCENT_CUT;
    // The circles meet at x = (d² + 1 − r2²) / 2d.
    let x = (d * d + 1.0 - r2 * r2) / (2.0 * d);
    let y = (1.0 - x * x).sqrt();
    let outer_from = y.atan2(x);
    let inner_at = y.atan2(x - d);
    let mut pts = circle_arc(
        [0.0, 0.0],
        1.0,
        outer_from,
        2.0 * PI - outer_from,
        CURVE_VERTICES,
    );
    // Back along the cut circle from the lower meeting point through its leftmost point.
    let mut inner = circle_arc(
        [d, 0.0],
        r2,
        2.0 * PI - inner_at,
        inner_at,
        CURVE_VERTICES / 2,
    );
    inner.remove(0);
    inner.pop();
    pts.extend(inner);
    Outline::new(vec![pts])
}

/// Width-to-height of the diamond (a rhombus standing on a point).
pub const DIAMOND_ASPECT: f64 = 0.7;

/// A rhombus of height 1 and width `DIAMOND_ASPECT`.
fn diamond() -> Outline {
    let w = DIAMOND_ASPECT / 2.0;
    Outline::new(vec![vec![[0.0, -0.5], [w, 0.0], [0.0, 0.5], [-w, 0.0]]])
}

/// The outline of a non-letter target by name.
pub fn shape_outline(name: &str) -> Option<Outline> {
    Some(match name {
        "heart" => heart(),
        "star" => star(),
        "cross" => cross(),
        "crescent" => crescent(),
        "diamond" => diamond(),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_letter_and_digit_has_an_outline() {
        for c in ('A'..='Z').chain('0'..='9') {
            let o = glyph_outline(c).unwrap();
            assert!(o.area() > 0.0, "{c}");
        }
    }

    #[test]
    fn holes_are_dropped_and_counted() {
        // DejaVu Sans Bold: B and 8 have two counters, the others one; C, X and 7 none.
        let holes =
            |c| glyph_contours(c).unwrap().len() - glyph_outline(c).unwrap().contours().len();
        for (c, n) in [
            ('A', 1),
            ('B', 2),
            ('D', 1),
            ('O', 1),
            ('P', 1),
            ('Q', 1),
            ('R', 1),
            ('C', 0),
            ('X', 0),
            ('0', 1),
            ('4', 1),
            ('6', 1),
            ('8', 2),
            ('9', 1),
            ('7', 0),
        ] {
            assert_eq!(holes(c), n, "{c}");
        }
    }

    #[test]
    fn drawn_shapes_have_their_analytic_areas() {
        let star_area = 5.0 * STAR_INNER_RATIO * (PI / 5.0).sin();
        assert!((star().area() - star_area).abs() < 1e-12);
        let arm = CROSS_ARM;
        assert!((cross().area() - (2.0 * arm - arm * arm)).abs() < 1e-12);
        assert!((diamond().area() - DIAMOND_ASPECT / 2.0).abs() < 1e-12);
        // The heart's area by Green's theorem on its parametrisation is 180π.
        assert!((heart().area() - 180.0 * PI).abs() / (180.0 * PI) < 1e-3);
        // Crescent: unit disc minus the lens shared with the cut disc.
        let (r2, d) = CRESCENT_CUT;
        let lens = 1.0 * ((d * d + 1.0 - r2 * r2) / (2.0 * d)).acos()
            + r2 * r2 * ((d * d + r2 * r2 - 1.0) / (2.0 * d * r2)).acos()
            - 0.5 * ((-d + 1.0 + r2) * (d + 1.0 - r2) * (d - 1.0 + r2) * (d + 1.0 + r2)).sqrt();
        let want = PI - lens;
        assert!(
            (crescent().area() - want).abs() / want < 2e-3,
            "{} vs {want}",
            crescent().area()
        );
    }
}

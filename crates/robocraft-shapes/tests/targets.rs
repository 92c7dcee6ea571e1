//! Targets against references that do not share the crate's geometry code: the glyphs (letters
//! and digits) against ab_glyph's own rasteriser of the shipped font, the drawn shapes against
//! their analytic inside tests.

use std::f64::consts::PI;

use ab_glyph::{Font, FontRef, PxScale};
use robocraft_shapes::sources::{CRESCENT_CUT, CROSS_ARM, DIAMOND_ASPECT, STAR_INNER_RATIO};
use robocraft_shapes::{
    build_target, digit_names, resolve_target, target_names, Target, TargetParams, TopView,
    GLYPH_FONT,
};

/// A letter rasterised by ab_glyph at about 800 px per letter height, with its coverage
/// thresholded at one half. `filled` has the counters (holes) filled in; `holes` is just them.
struct GlyphRaster {
    width: usize,
    height: usize,
    /// Pixel coordinates of the raster's top-left corner, px (y down from the baseline).
    min: [f64; 2],
    /// Pixels per font unit.
    px_per_unit: f64,
    filled: Vec<bool>,
    holes: Vec<bool>,
}

impl GlyphRaster {
    fn new(letter: char) -> GlyphRaster {
        let font = FontRef::try_from_slice(GLYPH_FONT).unwrap();
        let id = font.glyph_id(letter);
        let bounds = font.outline(id).unwrap().bounds;
        // ab_glyph keeps unscaled bounds with y flipped, so take the magnitude.
        let px_per_unit = 800.0 / (bounds.max.y - bounds.min.y).abs() as f64;
        let scale = PxScale::from((px_per_unit * font.height_unscaled() as f64) as f32);
        let glyph = id.with_scale_and_position(scale, ab_glyph::point(0.0, 0.0));
        let outlined = font.outline_glyph(glyph).unwrap();
        let b = outlined.px_bounds();
        // One pixel of background all round, so a flood fill from the corner reaches all of it.
        let (width, height) = (b.width() as usize + 2, b.height() as usize + 2);
        let mut ink = vec![false; width * height];
        outlined.draw(|x, y, c| {
            if c >= 0.5 {
                ink[(y as usize + 1) * width + x as usize + 1] = true;
            }
        });
        let mut outside = vec![false; width * height];
        let mut stack = vec![0usize];
        outside[0] = true;
        while let Some(i) = stack.pop() {
            let (x, y) = (i % width, i / width);
            let mut visit = |j: usize| {
                if !ink[j] && !outside[j] {
                    outside[j] = true;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < width {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - width);
            }
            if y + 1 < height {
                visit(i + width);
            }
        }
        let filled: Vec<bool> = outside.iter().map(|o| !o).collect();
        let holes = (0..width * height).map(|i| filled[i] && !ink[i]).collect();
        GlyphRaster {
            width,
            height,
            min: [b.min.x as f64 - 1.0, b.min.y as f64 - 1.0],
            px_per_unit,
            filled,
            holes,
        }
    }

    /// The raster cell under a point given in font units (y up).
    fn cell(&self, font_point: [f64; 2]) -> Option<usize> {
        let x = (font_point[0] * self.px_per_unit - self.min[0]).floor();
        let y = (-font_point[1] * self.px_per_unit - self.min[1]).floor();
        (x >= 0.0 && y >= 0.0 && (x as usize) < self.width && (y as usize) < self.height)
            .then(|| y as usize * self.width + x as usize)
    }

    fn filled_at(&self, target: &Target, world: [f64; 2]) -> bool {
        self.cell(target.placement.invert(world))
            .is_some_and(|i| self.filled[i])
    }

    /// Font-unit area of one raster pixel.
    fn pixel_area(&self) -> f64 {
        (1.0 / self.px_per_unit).powi(2)
    }
}

/// The analytic inside test of a drawn shape, in its source units.
fn shape_inside(name: &str, p: [f64; 2]) -> bool {
    let [x, y] = p;
    match name {
        "cross" => {
            let (a, b) = (CROSS_ARM / 2.0, 0.5);
            (x.abs() <= a && y.abs() <= b) || (x.abs() <= b && y.abs() <= a)
        }
        "diamond" => x.abs() / (DIAMOND_ASPECT / 2.0) + y.abs() / 0.5 <= 1.0,
        "crescent" => {
            let (r2, d) = CRESCENT_CUT;
            x * x + y * y <= 1.0 && (x - d).powi(2) + y * y > r2 * r2
        }
        "star" => {
            // Inside the star polygon: within the edge joining the tip and the inner vertex
            // of the sector the point's angle falls in.
            let r = (x * x + y * y).sqrt();
            let a = (y.atan2(x) - PI / 2.0).rem_euclid(2.0 * PI / 5.0);
            let a = a.min(2.0 * PI / 5.0 - a); // 0 at a tip, π/5 at an inner vertex
            let (tip, inner) = (
                [1.0, 0.0],
                [
                    STAR_INNER_RATIO * (PI / 5.0).cos(),
                    STAR_INNER_RATIO * (PI / 5.0).sin(),
                ],
            );
            let q = [r * a.cos(), r * a.sin()];
            // Same side of the tip–inner edge as the centre.
            let cross = |p: [f64; 2]| {
                (inner[0] - tip[0]) * (p[1] - tip[1]) - (inner[1] - tip[1]) * (p[0] - tip[0])
            };
            cross(q) * cross([0.0, 0.0]) >= 0.0
        }
        "heart" => {
            // The curve is y(t) over x(t) = 16 sin³t; inside between its upper and lower branch
            // at this x, found by bisection on t of each branch.
            if x.abs() > 16.0 {
                return false;
            }
            let t_of = |lo: f64, hi: f64| {
                let (mut lo, mut hi) = (lo, hi);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if 16.0 * mid.sin().powi(3) < x.abs() {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                0.5 * (lo + hi)
            };
            let yv = |t: f64| {
                13.0 * t.cos() - 5.0 * (2.0 * t).cos() - 2.0 * (3.0 * t).cos() - (4.0 * t).cos()
            };
            // On [0, π/2] x grows (upper branch), on [π/2, π] it shrinks (lower branch).
            let upper = yv(t_of(0.0, PI / 2.0));
            let lower = yv(PI - t_of(0.0, PI / 2.0));
            y <= upper && y >= lower
        }
        _ => unreachable!("{name}"),
    }
}

/// The reference top view of a target: the glyph's own raster, or the analytic shape.
fn reference_view(target: &Target, view: &TopView) -> TopView {
    match letter_of(target) {
        Some(c) => {
            let raster = GlyphRaster::new(c);
            view.fill(|p| raster.filled_at(target, p))
        }
        None => view.fill(|p| shape_inside(&target.name, target.placement.invert(p))),
    }
}

fn letter_of(target: &Target) -> Option<char> {
    let mut chars = target.name.chars();
    match (chars.next(), chars.next()) {
        (Some(c), None) => Some(c),
        _ => None,
    }
}

/// The 31 benchmark targets and the ten digits.
fn all_targets() -> Vec<Target> {
    target_names()
        .iter()
        .chain(digit_names().iter())
        .map(|n| build_target(n, &TargetParams::default()).unwrap())
        .collect()
}

/// Pixel of the comparison views, m (0.2 mm: a few hundred pixels across a letter).
const PIXEL: f64 = 0.0002;

#[test]
fn top_views_match_the_glyph_rasters() {
    let mut particle_ious = Vec::new();
    for t in all_targets() {
        let grid = t.view_grid(PIXEL, 0.01);
        let reference = reference_view(&t, &grid);
        let solid = t.solid_view(&grid).iou(&reference);
        assert!(solid >= 0.9, "{}: solid top view IoU {solid:.3}", t.name);
        let particles = t.particle_view(&grid).iou(&reference);
        // 300 particles blur sharp corners and notches; measured worst 0.907 (W), mean 0.952, for
        // targets as tall as the block.
        assert!(
            particles >= 0.88,
            "{}: particle top view IoU {particles:.3}",
            t.name
        );
        particle_ious.push(particles);
    }
    let mean = particle_ious.iter().sum::<f64>() / particle_ious.len() as f64;
    assert!(mean >= 0.94, "mean particle top view IoU {mean:.3}");
}

#[test]
fn volume_equals_the_objects_by_an_independent_area() {
    let params = TargetParams::default();
    for t in all_targets() {
        let reference_area = match letter_of(&t) {
            Some(c) => {
                let r = GlyphRaster::new(c);
                let cells = r.filled.iter().filter(|&&f| f).count() as f64;
                cells * r.pixel_area() * t.placement.scale.powi(2)
            }
            None => {
                let grid = t.view_grid(0.0001, 0.001);
                reference_view(&t, &grid).area()
            }
        };
        let volume = reference_area * t.height;
        let err = (volume - params.volume).abs() / params.volume;
        assert!(
            err < 0.02,
            "{}: volume {volume:e} m³ vs the object's {:e} ({:.2} %)",
            t.name,
            params.volume,
            100.0 * err
        );
    }
}

#[test]
fn particles_lie_inside_the_extruded_outline() {
    for t in all_targets() {
        assert_eq!(t.points.len(), 300, "{}", t.name);
        let raster = letter_of(&t).map(GlyphRaster::new);
        for (i, p) in t.points.iter().enumerate() {
            let xy = [p[0] as f64, p[1] as f64];
            assert!(
                t.outline.contains(xy),
                "{} particle {i} {p:?} outside the outline",
                t.name
            );
            assert!(
                p[2] >= 0.0 && p[2] as f64 <= t.height + 1e-6,
                "{} particle {i} z {}",
                t.name,
                p[2]
            );
            // Within a reference pixel of the glyph's raster (its edge is ±½ pixel), or within
            // 50 µm of the analytic shape (the sagitta of the polygon's chords on its arcs).
            let tol = match &raster {
                Some(r) => 1.5 / r.px_per_unit * t.placement.scale,
                None => 5e-5,
            };
            let inside_reference = [[0.0, 0.0], [tol, 0.0], [-tol, 0.0], [0.0, tol], [0.0, -tol]]
                .iter()
                .map(|d| [xy[0] + d[0], xy[1] + d[1]])
                .any(|q| match &raster {
                    Some(r) => r.filled_at(&t, q),
                    None => shape_inside(&t.name, t.placement.invert(q)),
                });
            assert!(
                inside_reference,
                "{} particle {i} {p:?} outside the reference",
                t.name
            );
        }
        // The solid is sampled to its top and from the table.
        let (lo, hi) = t.points.bounds().unwrap();
        assert!(
            lo[2] < 0.003 && hi[2] as f64 > t.height - 0.003,
            "{}: z {}..{} of {}",
            t.name,
            lo[2],
            hi[2],
            t.height
        );
    }
}

#[test]
fn glyphs_with_holes_keep_only_the_outer_contour() {
    let params = TargetParams::default();
    for c in ['A', 'B', 'D', 'O', 'P', 'Q', 'R', '0', '4', '6', '8', '9'] {
        let t = build_target(&c.to_string(), &params).unwrap();
        let r = GlyphRaster::new(c);
        let hole_cells = r.holes.iter().filter(|&&h| h).count();
        assert!(hole_cells > 0, "{c}: the font's glyph has a counter");
        // Every counter pixel is inside the target, and the solid is filled there.
        let mut particles_in_holes = 0;
        for p in t.points.iter() {
            let cell = r.cell(t.placement.invert([p[0] as f64, p[1] as f64]));
            particles_in_holes += cell.is_some_and(|i| r.holes[i]) as usize;
        }
        let px = 1.0 / r.px_per_unit;
        for (i, _) in r.holes.iter().enumerate().filter(|(_, &h)| h) {
            let font = [
                (r.min[0] + (i % r.width) as f64 + 0.5) * px,
                -(r.min[1] + (i / r.width) as f64 + 0.5) * px,
            ];
            assert!(
                t.outline.contains(t.placement.apply(font)),
                "{c}: counter pixel {i} is outside the target"
            );
        }
        assert!(
            particles_in_holes > 0,
            "{c}: no particle where the counter was"
        );
    }
}

#[test]
fn output_is_deterministic_and_follows_the_seed() {
    let params = TargetParams::default();
    for name in ["A", "W", "star"] {
        let a = build_target(name, &params).unwrap();
        let b = build_target(name, &params).unwrap();
        assert_eq!(a.points.to_flat(), b.points.to_flat(), "{name}");
        let other = build_target(
            name,
            &TargetParams {
                seed: 1,
                ..params.clone()
            },
        )
        .unwrap();
        assert_ne!(
            a.points.to_flat(),
            other.points.to_flat(),
            "{name}: the seed is unused"
        );
    }
}

#[test]
fn placement_follows_the_objects_centre_and_height() {
    let params = TargetParams {
        center: [0.03, -0.02],
        height: 0.02,
        volume: 4.0e-5,
        particles: 200,
        ..TargetParams::default()
    };
    let t = build_target("heart", &params).unwrap();
    let c = t.outline.centroid();
    assert!(
        (c[0] - 0.03).abs() < 1e-9 && (c[1] + 0.02).abs() < 1e-9,
        "{c:?}"
    );
    assert_eq!(t.height, 0.02);
    assert!((t.outline.area() - 2.0e-3).abs() < 1e-12);
    assert!((t.volume() - 4.0e-5).abs() < 1e-12);
    let (_, hi) = t.points.bounds().unwrap();
    assert!(hi[2] <= 0.02 && hi[2] > 0.017, "top {}", hi[2]);
    assert_eq!(t.points.len(), 200);
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("robocraft-shapes-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A `.npy` float32 file of any shape, written by hand so the test does not trust our writer.
fn write_npy(path: &std::path::Path, shape: &[usize], data: &[f32]) {
    let shape_s = shape.iter().map(|s| format!("{s},")).collect::<String>();
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({shape_s}), }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend((header.len() as u16).to_le_bytes());
    bytes.extend(header.as_bytes());
    for v in data {
        bytes.extend(v.to_le_bytes());
    }
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn resolve_names_files_and_bad_input() {
    let params = TargetParams::default();
    let t = resolve_target("q", &params).unwrap();
    assert_eq!(t.name(), "Q");
    assert_eq!(t.points().len(), 300);

    let e = resolve_target("triangle", &params).unwrap_err().to_string();
    assert!(
        e.contains("`triangle` is not a target") && e.contains("A, B") && e.contains("heart"),
        "{e}"
    );

    let dir = temp_dir("resolve");
    let good = dir.join("goal.npy");
    write_npy(&good, &[2, 3], &[0.0, 0.0, 0.0, 0.01, 0.0, 0.0]);
    let t = resolve_target(good.to_str().unwrap(), &params).unwrap();
    assert_eq!((t.name().as_str(), t.points().len()), ("goal", 2));

    let flat = dir.join("flat.npy");
    write_npy(&flat, &[2, 2], &[0.0; 4]);
    let e = resolve_target(flat.to_str().unwrap(), &params)
        .unwrap_err()
        .to_string();
    assert!(e.contains("flat.npy"), "{e}");

    let nan = dir.join("nan.npy");
    write_npy(&nan, &[2, 3], &[0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0]);
    let e = resolve_target(nan.to_str().unwrap(), &params)
        .unwrap_err()
        .to_string();
    assert!(e.contains("nan.npy") && e.contains("non-finite"), "{e}");

    let missing = dir.join("missing.npy");
    let e = resolve_target(missing.to_str().unwrap(), &params)
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.npy"), "{e}");
    std::fs::remove_dir_all(dir).ok();
}

//! Small raster pictures of particles and fingers, written as PNG.

use std::path::Path;
use std::sync::OnceLock;

use ab_glyph::{point, Font, FontRef, PxScale, ScaleFont};
use anyhow::{Context, Result};
use robocraft_geom::io::write_atomic;

/// An RGB image.
pub struct Canvas {
    width: usize,
    height: usize,
    pixels: Vec<[u8; 3]>,
}

/// A projection of world space onto one panel of a canvas.
#[derive(Clone, Copy)]
pub struct Panel {
    /// Pixel origin of the panel (left, top).
    pub origin: (usize, usize),
    /// Panel size, pixels.
    pub size: usize,
    /// World axes shown horizontally and vertically (0 = x, 1 = y, 2 = z).
    pub axes: (usize, usize),
    /// World coordinates of the panel centre on those axes, m.
    pub center: (f32, f32),
    /// Width of the panel in world units, m.
    pub extent: f32,
}

impl Panel {
    fn pixel_of(&self, p: &[f32; 3]) -> (f32, f32) {
        let s = self.size as f32 / self.extent;
        let u = (p[self.axes.0] - self.center.0) * s + 0.5 * self.size as f32;
        let v = 0.5 * self.size as f32 - (p[self.axes.1] - self.center.1) * s;
        (u + self.origin.0 as f32, v + self.origin.1 as f32)
    }
}

impl Canvas {
    /// A canvas filled with `background`.
    pub fn new(width: usize, height: usize, background: [u8; 3]) -> Canvas {
        Canvas {
            width,
            height,
            pixels: vec![background; width * height],
        }
    }

    pub(crate) fn blend(&mut self, x: i64, y: i64, color: [u8; 3], alpha: f32) {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return;
        }
        let px = &mut self.pixels[y as usize * self.width + x as usize];
        for c in 0..3 {
            px[c] = (px[c] as f32 * (1.0 - alpha) + color[c] as f32 * alpha).round() as u8;
        }
    }

    /// Fills a rectangle, pixels.
    pub fn rect(&mut self, x0: usize, y0: usize, w: usize, h: usize, color: [u8; 3]) {
        for y in y0..(y0 + h).min(self.height) {
            for x in x0..(x0 + w).min(self.width) {
                self.pixels[y * self.width + x] = color;
            }
        }
    }

    /// Particles as dots coloured by their coordinate along the panel's depth axis, nearest on
    /// top.
    pub fn particles(
        &mut self,
        panel: &Panel,
        points: &[[f32; 3]],
        depth_axis: usize,
        toward_viewer: bool,
    ) {
        let mut order: Vec<usize> = (0..points.len()).collect();
        let key = |i: usize| {
            if toward_viewer {
                points[i][depth_axis]
            } else {
                -points[i][depth_axis]
            }
        };
        order.sort_by(|&a, &b| key(a).total_cmp(&key(b)));
        let (lo, hi) = points
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), p| {
                (l.min(p[depth_axis]), h.max(p[depth_axis]))
            });
        let span = (hi - lo).max(1e-6);
        let radius = (panel.size as f32 / 400.0 * 1.6).max(1.0);
        for i in order {
            let (u, v) = panel.pixel_of(&points[i]);
            let mut t = (points[i][depth_axis] - lo) / span;
            if !toward_viewer {
                t = 1.0 - t;
            }
            // Dark to light blue: nearer is lighter.
            let color = [
                (20.0 + 110.0 * t) as u8,
                (60.0 + 130.0 * t) as u8,
                (140.0 + 115.0 * t) as u8,
            ];
            let r = radius.ceil() as i64;
            for dy in -r..=r {
                for dx in -r..=r {
                    if (dx * dx + dy * dy) as f32 <= radius * radius {
                        self.blend(u as i64 + dx, v as i64 + dy, color, 1.0);
                    }
                }
            }
        }
    }

    /// A finger: the points within `radius` of the projected axis segment `a`–`b`; with
    /// `flat` ends (a cylinder) only those beside the segment.
    pub fn finger(&mut self, panel: &Panel, a: &[f32; 3], b: &[f32; 3], radius: f32, flat: bool) {
        let (ua, va) = panel.pixel_of(a);
        let (ub, vb) = panel.pixel_of(b);
        let r = radius * panel.size as f32 / panel.extent;
        let (x0, x1) = (ua.min(ub) - r, ua.max(ub) + r);
        let (y0, y1) = (va.min(vb) - r, va.max(vb) + r);
        let (dx, dy) = (ub - ua, vb - va);
        let len2 = dx * dx + dy * dy;
        for y in y0.floor() as i64..=y1.ceil() as i64 {
            for x in x0.floor() as i64..=x1.ceil() as i64 {
                let (px, py) = (x as f32 - ua, y as f32 - va);
                let raw = if len2 > 0.0 {
                    (px * dx + py * dy) / len2
                } else {
                    0.0
                };
                // Seen end-on (top view) a flat end is a disc, so only clip a visible length.
                if flat && len2 > 4.0 && !(0.0..=1.0).contains(&raw) {
                    continue;
                }
                let t = raw.clamp(0.0, 1.0);
                let (ex, ey) = (px - t * dx, py - t * dy);
                if ex * ex + ey * ey <= r * r {
                    self.blend(x, y, [215, 40, 40], 0.55);
                }
            }
        }
    }

    /// Points as flat disks of `radius` m in one colour (a footprint: overlapping disks merge).
    pub fn disks(&mut self, panel: &Panel, points: &[[f32; 3]], radius: f32, color: [u8; 3]) {
        let r = radius * panel.size as f32 / panel.extent;
        let ri = r.ceil() as i64;
        for p in points {
            let (u, v) = panel.pixel_of(p);
            for dy in -ri..=ri {
                for dx in -ri..=ri {
                    if (dx * dx + dy * dy) as f32 <= r * r {
                        self.blend(u as i64 + dx, v as i64 + dy, color, 1.0);
                    }
                }
            }
        }
    }

    /// A scale bar of `length` m at the panel's lower left corner.
    pub fn scale_bar(&mut self, panel: &Panel, length: f32) {
        let px = (length * panel.size as f32 / panel.extent).round() as usize;
        let x0 = panel.origin.0 + 10;
        let y0 = panel.origin.1 + panel.size - 14;
        self.rect(x0, y0, px, 3, [30, 30, 30]);
    }

    /// A canvas of `width` × `height` pixels from rows of RGB bytes, top down.
    pub fn from_rgb(width: usize, height: usize, rgb: &[u8]) -> Canvas {
        Canvas {
            width,
            height,
            pixels: rgb.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect(),
        }
    }

    /// Writes the canvas as an 8-bit RGB PNG, atomically.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut writer = enc.write_header().context("encoding a PNG")?;
            let flat: Vec<u8> = self.pixels.iter().flatten().copied().collect();
            writer.write_image_data(&flat).context("encoding a PNG")?;
        }
        write_atomic(path, &bytes).with_context(|| format!("writing {}", path.display()))?;
        Ok(())
    }
}

/// The labels' font: DejaVu Sans cut down to printable ASCII (see `assets/README.md`).
pub const SANS: &[u8] = include_bytes!("../assets/RobocraftSans.ttf");

/// The parsed label font, shared by the canvases and the charts.
pub fn sans() -> &'static FontRef<'static> {
    static FONT: OnceLock<FontRef<'static>> = OnceLock::new();
    // The font is part of the binary and checked by a unit test, so parsing cannot fail at run time.
    FONT.get_or_init(|| FontRef::try_from_slice(SANS).expect("the shipped label font parses"))
}

impl Canvas {
    /// Writes `text`, anti-aliased, its baseline at pixel row `baseline` from column `left`,
    /// `size` px to the em (capitals are about 0.73 of it).
    pub fn text(&mut self, left: f32, baseline: f32, size: f32, text: &str, color: [u8; 3]) {
        let font = sans().as_scaled(PxScale::from(size));
        let mut x = left;
        let mut previous = None;
        for ch in text.chars() {
            let id = font.glyph_id(ch);
            if let Some(p) = previous {
                x += font.kern(p, id);
            }
            previous = Some(id);
            let glyph = id.with_scale_and_position(size, point(x, baseline));
            x += font.h_advance(id);
            if let Some(outline) = sans().outline_glyph(glyph) {
                let min = outline.px_bounds().min;
                outline.draw(|gx, gy, coverage| {
                    self.blend(
                        min.x as i64 + gx as i64,
                        min.y as i64 + gy as i64,
                        color,
                        coverage.clamp(0.0, 1.0),
                    )
                });
            }
        }
    }
}

impl Canvas {
    /// Tints the cells of a top view: `view` cells are mapped through `panel` (top view axes).
    pub fn top_view(
        &mut self,
        panel: &Panel,
        view: &robocraft_shapes::TopView,
        color: [u8; 3],
        alpha: f32,
    ) {
        let s = panel.size as f32 / panel.extent;
        let x0 = panel.origin.0 as i64;
        let y0 = panel.origin.1 as i64;
        for py in 0..panel.size as i64 {
            for px in 0..panel.size as i64 {
                let wx = panel.center.0 + (px as f32 + 0.5 - 0.5 * panel.size as f32) / s;
                let wy = panel.center.1 - (py as f32 + 0.5 - 0.5 * panel.size as f32) / s;
                if let Some((c, r)) = view.cell_of([wx as f64, wy as f64]) {
                    if view.mask[r * view.width + c] {
                        self.blend(x0 + px, y0 + py, color, alpha);
                    }
                }
            }
        }
    }
}

impl Canvas {
    /// Points drawn in their own colours, one pixel each, farthest first along the panel's
    /// depth (the axis not shown), so nearer points cover farther ones.
    pub fn colored_points(&mut self, panel: &Panel, points: &[[f32; 3]], colors: &[[u8; 3]]) {
        let depth = 3 - panel.axes.0 - panel.axes.1;
        let mut order: Vec<usize> = (0..points.len()).collect();
        // Top view: higher is nearer; side view (looking along +y): smaller y is nearer.
        if depth == 2 {
            order.sort_by(|&a, &b| points[a][2].total_cmp(&points[b][2]));
        } else {
            order.sort_by(|&a, &b| points[b][depth].total_cmp(&points[a][depth]));
        }
        for i in order {
            let (u, v) = panel.pixel_of(&points[i]);
            let (x, y) = (u as i64, v as i64);
            let inside = |x: i64, y: i64| {
                x >= panel.origin.0 as i64
                    && y >= panel.origin.1 as i64
                    && x < (panel.origin.0 + panel.size) as i64
                    && y < (panel.origin.1 + panel.size) as i64
            };
            if inside(x, y) {
                self.blend(x, y, colors[i], 1.0);
            }
        }
    }
}

/// A top view and a side view (looking along +y, the table a little above the bottom edge)
/// side by side, both of a world region of width `extent` about `center`.
pub struct TopSide {
    /// The picture.
    pub canvas: Canvas,
    /// The top view (x right, y up).
    pub top: Panel,
    /// The side view (x right, z up).
    pub side: Panel,
}

impl TopSide {
    /// Panel side, px.
    const SIZE: usize = 420;

    /// Empty views with the table drawn in the side view.
    pub fn new(center: [f32; 3], extent: f32) -> TopSide {
        let size = Self::SIZE;
        let mut canvas = Canvas::new(2 * size + 10, size, [238, 238, 238]);
        canvas.rect(size, 0, 10, size, [255, 255, 255]);
        let top = Panel {
            origin: (0, 0),
            size,
            axes: (0, 1),
            center: (center[0], center[1]),
            extent,
        };
        let side = Panel {
            origin: (size + 10, 0),
            size,
            axes: (0, 2),
            center: (center[0], 0.4 * extent),
            extent,
        };
        let s = side.size as f32 / side.extent;
        let table_row = (0.5 * side.size as f32 + side.center.1 * s)
            .round()
            .clamp(0.0, side.size as f32) as usize;
        canvas.rect(
            side.origin.0,
            table_row,
            size,
            size.saturating_sub(table_row),
            [190, 190, 190],
        );
        TopSide { canvas, top, side }
    }

    /// Particles in both views, coloured by depth.
    pub fn particles(&mut self, points: &[[f32; 3]]) {
        self.canvas.particles(&self.top, points, 2, true);
        self.canvas.particles(&self.side, points, 1, false);
    }

    /// Points as discs of `radius` px in one colour in both views, blended at `alpha`.
    pub fn dots(&mut self, points: &[[f32; 3]], color: [u8; 3], radius: f32, alpha: f32) {
        for panel in [self.top, self.side] {
            for p in points {
                let (u, v) = panel.pixel_of(p);
                let r = radius.ceil() as i64;
                for dy in -r..=r {
                    for dx in -r..=r {
                        if (dx * dx + dy * dy) as f32 <= radius * radius {
                            self.canvas
                                .blend(u as i64 + dx, v as i64 + dy, color, alpha);
                        }
                    }
                }
            }
        }
    }

    /// Points in their own colours in both views.
    pub fn colored_points(&mut self, points: &[[f32; 3]], colors: &[[u8; 3]]) {
        self.canvas.colored_points(&self.top, points, colors);
        self.canvas.colored_points(&self.side, points, colors);
    }

    /// Scale bars of `length` m, and the finished picture.
    pub fn finish(mut self, length: f32) -> Canvas {
        self.canvas.scale_bar(&self.top, length);
        self.canvas.scale_bar(&self.side, length);
        self.canvas
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_font_has_every_printable_ascii_glyph() {
        let font = sans();
        for ch in ' '..='~' {
            assert_ne!(font.glyph_id(ch).0, 0, "no glyph for {ch:?}");
        }
    }

    #[test]
    fn text_inks_inside_its_line_only() {
        let mut canvas = Canvas::new(120, 40, [255, 255, 255]);
        canvas.text(4.0, 30.0, 20.0, "Loss 0.5", [0, 0, 0]);
        let inked: Vec<(usize, usize)> = (0..40)
            .flat_map(|y| (0..120).map(move |x| (x, y)))
            .filter(|&(x, y)| canvas.pixels[y * 120 + x] != [255, 255, 255])
            .collect();
        assert!(inked.len() > 100, "only {} pixels inked", inked.len());
        // Nothing below the baseline (no descenders in the text) nor above a capital's height.
        assert!(inked.iter().all(|&(_, y)| (30 - 16..=30).contains(&y)));
    }
}

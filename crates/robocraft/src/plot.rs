//! Small raster pictures of particles and fingers, written as PNG.

use std::path::Path;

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

/// 3 × 5 bitmaps of the characters numbers need, rows top down, bit 2 the left column.
const DIGITS: &[(char, [u8; 5])] = &[
    ('0', [7, 5, 5, 5, 7]),
    ('1', [2, 6, 2, 2, 7]),
    ('2', [7, 1, 7, 4, 7]),
    ('3', [7, 1, 7, 1, 7]),
    ('4', [5, 5, 7, 1, 1]),
    ('5', [7, 4, 7, 1, 7]),
    ('6', [7, 4, 7, 5, 7]),
    ('7', [7, 1, 1, 1, 1]),
    ('8', [7, 5, 7, 5, 7]),
    ('9', [7, 5, 7, 1, 7]),
    ('.', [0, 0, 0, 0, 2]),
    ('+', [0, 2, 7, 2, 0]),
    ('-', [0, 0, 7, 0, 0]),
];

impl Canvas {
    /// A number (digits, sign, point) in a blocky 3 × 5 font of `scale` px a cell, its top left
    /// at pixel (`left`, `top`); other characters leave a space.
    pub fn number(&mut self, left: usize, top: usize, scale: usize, text: &str, color: [u8; 3]) {
        let mut x = left;
        for ch in text.chars() {
            if let Some((_, rows)) = DIGITS.iter().find(|(c, _)| *c == ch) {
                for (r, bits) in rows.iter().enumerate() {
                    for c in 0..3 {
                        if bits & (4 >> c) != 0 {
                            self.rect(x + c * scale, top + r * scale, scale, scale, color);
                        }
                    }
                }
            }
            x += 4 * scale;
        }
    }
}

/// Text in the capitals of the shipped letter font (other characters leave a space).
pub struct Lettering {
    /// Per letter: contours in font units, y up.
    glyphs: Vec<Vec<Vec<[f64; 2]>>>,
    /// Font units of a capital's height.
    cap_height: f64,
}

impl Lettering {
    /// Loads the 26 capitals.
    pub fn new() -> Result<Lettering> {
        let glyphs = ('A'..='Z')
            .map(robocraft_shapes::letter_contours)
            .collect::<Result<Vec<_>, _>>()
            .context("loading the letter font")?;
        let cap_height = glyphs[(b'H' - b'A') as usize]
            .iter()
            .flatten()
            .map(|p| p[1])
            .fold(0.0, f64::max);
        Ok(Lettering { glyphs, cap_height })
    }

    /// Writes `text` upper-cased with its baseline at pixel row `baseline`, starting at column
    /// `left`, capitals `height` px tall, filled even-odd so counters stay open.
    pub fn draw(
        &self,
        canvas: &mut Canvas,
        left: f64,
        baseline: f64,
        height: f64,
        text: &str,
        color: [u8; 3],
    ) {
        let s = height / self.cap_height;
        let mut x = left;
        for ch in text.chars().map(|c| c.to_ascii_uppercase()) {
            if !ch.is_ascii_uppercase() {
                x += 0.4 * height;
                continue;
            }
            let contours = &self.glyphs[(ch as u8 - b'A') as usize];
            let (lo, hi) = contours.iter().flatten().fold(
                ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
                |(lo, hi), p| {
                    (
                        [lo[0].min(p[0]), lo[1].min(p[1])],
                        [hi[0].max(p[0]), hi[1].max(p[1])],
                    )
                },
            );
            for py in (baseline - hi[1] * s).floor() as i64..=(baseline - lo[1] * s).ceil() as i64 {
                for px in (x + 0.0).floor() as i64..=(x + (hi[0] - lo[0]) * s).ceil() as i64 {
                    // Pixel centre in font units.
                    let fx = (px as f64 + 0.5 - x) / s + lo[0];
                    let fy = (baseline - (py as f64 + 0.5)) / s;
                    let mut inside = false;
                    for c in contours {
                        let n = c.len();
                        let mut j = n - 1;
                        for i in 0..n {
                            let (a, b) = (c[i], c[j]);
                            if (a[1] > fy) != (b[1] > fy)
                                && fx < a[0] + (fy - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
                            {
                                inside = !inside;
                            }
                            j = i;
                        }
                    }
                    if inside {
                        canvas.blend(px, py, color, 1.0);
                    }
                }
            }
            x += (hi[0] - lo[0]) * s + 0.15 * height;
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

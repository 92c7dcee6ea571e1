//! Line charts (training curves, error against horizon) drawn on a [`Canvas`].

use std::path::Path;

use anyhow::Result;

use crate::plot::{Canvas, Lettering};

/// A 3 × 5 pixel font for the tick labels: digits, point, minus.
fn glyph(c: char) -> Option<[u8; 5]> {
    Some(match c {
        '0' => [0b111, 0b101, 0b101, 0b101, 0b111],
        '1' => [0b010, 0b110, 0b010, 0b010, 0b111],
        '2' => [0b111, 0b001, 0b111, 0b100, 0b111],
        '3' => [0b111, 0b001, 0b111, 0b001, 0b111],
        '4' => [0b101, 0b101, 0b111, 0b001, 0b001],
        '5' => [0b111, 0b100, 0b111, 0b001, 0b111],
        '6' => [0b111, 0b100, 0b111, 0b101, 0b111],
        '7' => [0b111, 0b001, 0b010, 0b010, 0b010],
        '8' => [0b111, 0b101, 0b111, 0b101, 0b111],
        '9' => [0b111, 0b101, 0b111, 0b001, 0b111],
        '.' => [0b000, 0b000, 0b000, 0b000, 0b010],
        '-' => [0b000, 0b000, 0b111, 0b000, 0b000],
        _ => return None,
    })
}

fn number(canvas: &mut Canvas, x: usize, y: usize, scale: usize, text: &str, right_align: bool) {
    let w = text.chars().count() * 4 * scale;
    let x0 = if right_align { x.saturating_sub(w) } else { x };
    for (k, c) in text.chars().enumerate() {
        if let Some(rows) = glyph(c) {
            for (r, bits) in rows.iter().enumerate() {
                for col in 0..3 {
                    if bits & (0b100 >> col) != 0 {
                        canvas.rect(
                            x0 + (k * 4 + col) * scale,
                            y + r * scale,
                            scale,
                            scale,
                            [40, 40, 40],
                        );
                    }
                }
            }
        }
    }
}

fn tick_label(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let digits = (2 - v.abs().log10().floor() as i64).clamp(0, 6) as usize;
    format!("{v:.digits$}")
}

/// One line of a chart.
pub struct Series<'a> {
    /// Legend name.
    pub name: &'a str,
    /// Points (x, y).
    pub points: &'a [(f64, f64)],
    /// Colour.
    pub color: [u8; 3],
}

/// A chart with linear axes from zero (y) and from the data's range (x), ticks labelled with
/// numbers, a title and axis names in capitals, and a legend of coloured bars with names.
pub fn line_chart(
    path: &Path,
    title: &str,
    x_name: &str,
    y_name: &str,
    series: &[Series],
) -> Result<()> {
    let (w, h) = (900usize, 560usize);
    let (left, right, top, bottom) = (110usize, 30usize, 70usize, 80usize);
    let mut canvas = Canvas::new(w, h, [255, 255, 255]);
    let finite = |v: f64| v.is_finite();
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(|p| finite(p.0) && finite(p.1))
        .collect();
    let (x_lo, x_hi) = all
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
            (l.min(p.0), h.max(p.0))
        });
    let y_hi = all.iter().fold(0.0f64, |m, p| m.max(p.1)) * 1.08;
    let (x_lo, x_hi) = if x_lo < x_hi {
        (x_lo, x_hi)
    } else {
        (x_lo - 1.0, x_lo + 1.0)
    };
    let y_hi = if y_hi > 0.0 { y_hi } else { 1.0 };
    let (pw, ph) = (w - left - right, h - top - bottom);
    let to_px = |p: (f64, f64)| -> (f64, f64) {
        (
            left as f64 + (p.0 - x_lo) / (x_hi - x_lo) * pw as f64,
            (top + ph) as f64 - p.1 / y_hi * ph as f64,
        )
    };
    // Grid and ticks.
    for k in 0..=5 {
        let y = top + ph - k * ph / 5;
        canvas.rect(left, y, pw, 1, [225, 225, 225]);
        number(
            &mut canvas,
            left - 8,
            y.saturating_sub(5),
            2,
            &tick_label(y_hi * k as f64 / 5.0),
            true,
        );
        let x = left + k * pw / 5;
        canvas.rect(x, top, 1, ph, [235, 235, 235]);
        let xv = x_lo + (x_hi - x_lo) * k as f64 / 5.0;
        number(
            &mut canvas,
            x.saturating_sub(10),
            top + ph + 8,
            2,
            &tick_label(xv),
            false,
        );
    }
    canvas.rect(left, top, 2, ph, [60, 60, 60]);
    canvas.rect(left, top + ph, pw, 2, [60, 60, 60]);
    for s in series {
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|p| finite(p.0) && finite(p.1))
            .map(to_px)
            .collect();
        for pair in pts.windows(2) {
            let (a, b) = (pair[0], pair[1]);
            let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
            for i in 0..=steps {
                let t = i as f64 / steps as f64;
                let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
                canvas.rect(
                    (x - 1.0).max(0.0) as usize,
                    (y - 1.0).max(0.0) as usize,
                    3,
                    3,
                    s.color,
                );
            }
        }
        for p in &pts {
            canvas.rect(
                (p.0 - 3.0).max(0.0) as usize,
                (p.1 - 3.0).max(0.0) as usize,
                7,
                7,
                s.color,
            );
        }
    }
    let font = Lettering::new()?;
    font.draw(&mut canvas, left as f64, 40.0, 22.0, title, [20, 20, 20]);
    font.draw(
        &mut canvas,
        (left + pw / 2 - 60) as f64,
        (h - 22) as f64,
        16.0,
        x_name,
        [40, 40, 40],
    );
    font.draw(
        &mut canvas,
        10.0,
        (top - 12) as f64,
        14.0,
        y_name,
        [40, 40, 40],
    );
    let mut lx = left + pw.saturating_sub(260);
    for s in series {
        let name = s.name;
        canvas.rect(lx, top + 14, 22, 6, s.color);
        font.draw(
            &mut canvas,
            (lx + 28) as f64,
            (top + 22) as f64,
            12.0,
            name,
            [40, 40, 40],
        );
        lx += 30 + 12 * name.len();
    }
    canvas.write_png(path)
}

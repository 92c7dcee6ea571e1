//! Line charts (training curves, error against horizon), drawn with `plotters`.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{anyhow, Result};
use plotters::prelude::*;

use crate::plot::{Canvas, SANS};

/// One line of a chart.
pub struct Series<'a> {
    /// Legend name.
    pub name: &'a str,
    /// Points (x, y).
    pub points: &'a [(f64, f64)],
    /// Colour.
    pub color: [u8; 3],
}

/// Makes the shipped font plotters' `sans-serif`, so charts need no system fonts.
fn register_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, SANS).is_ok()
    });
    if !ok {
        return Err(anyhow!(
            "the shipped label font is not a valid TrueType file"
        ));
    }
    Ok(())
}

/// The x range of the finite points, widened to a unit around a single value.
fn x_range(points: &[(f64, f64)]) -> (f64, f64) {
    let (lo, hi) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
            (l.min(p.0), h.max(p.0))
        });
    match (lo.is_finite(), lo < hi) {
        (true, true) => (lo, hi),
        (true, false) => (lo - 1.0, lo + 1.0),
        _ => (0.0, 1.0),
    }
}

/// A chart with a linear y axis from zero and an x axis over the data, a title, axis names,
/// and a legend; non-finite points are left out. Written as PNG, atomically.
pub fn line_chart(
    path: &Path,
    title: &str,
    x_name: &str,
    y_name: &str,
    series: &[Series],
) -> Result<()> {
    register_font()?;
    let (w, h) = (900u32, 560u32);
    let finite: Vec<Vec<(f64, f64)>> = series
        .iter()
        .map(|s| {
            s.points
                .iter()
                .copied()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .collect()
        })
        .collect();
    let all: Vec<(f64, f64)> = finite.iter().flatten().copied().collect();
    let (x_lo, x_hi) = x_range(&all);
    let y_hi = all.iter().fold(0.0f64, |m, p| m.max(p.1)) * 1.08;
    let y_hi = if y_hi > 0.0 { y_hi } else { 1.0 };
    // Epochs and frame counts read as whole numbers.
    let integral = all.iter().all(|p| p.0.fract() == 0.0);
    let x_label = |v: &f64| {
        if integral && v.fract() == 0.0 {
            format!("{v:.0}")
        } else {
            format!("{v}")
        }
    };
    let fail = |e: &dyn std::fmt::Display| anyhow!("drawing the chart {}: {e}", path.display());
    let mut rgb = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 28))
            .margin(24)
            .x_label_area_size(56)
            .y_label_area_size(84)
            .build_cartesian_2d(x_lo..x_hi, 0.0..y_hi)
            .map_err(|e| fail(&e))?;
        chart
            .configure_mesh()
            .x_desc(x_name)
            .y_desc(y_name)
            .x_label_formatter(&x_label)
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 18))
            .light_line_style(RGBColor(238, 238, 238))
            .draw()
            .map_err(|e| fail(&e))?;
        for (s, points) in series.iter().zip(&finite) {
            let color = RGBColor(s.color[0], s.color[1], s.color[2]);
            chart
                .draw_series(LineSeries::new(
                    points.iter().copied(),
                    color.stroke_width(2),
                ))
                .map_err(|e| fail(&e))?
                .label(s.name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(4))
                });
            chart
                .draw_series(points.iter().map(|&p| Circle::new(p, 3, color.filled())))
                .map_err(|e| fail(&e))?;
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 16))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()
            .map_err(|e| fail(&e))?;
        root.present().map_err(|e| fail(&e))?;
    }
    Canvas::from_rgb(w as usize, h as usize, &rgb).write_png(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chart_is_drawn_with_its_lines_and_written() {
        let dir = std::env::temp_dir().join(format!("robocraft-chart-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("chart.png");
        let points: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, (i * i) as f64)).collect();
        let gaps = [(0.0, f64::NAN), (1.0, 2.0)];
        line_chart(
            &path,
            "Training",
            "Epoch",
            "Loss",
            &[
                Series {
                    name: "Train",
                    points: &points,
                    color: [40, 90, 200],
                },
                Series {
                    name: "Valid",
                    points: &gaps,
                    color: [220, 90, 30],
                },
            ],
        )
        .unwrap();
        let decoder =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (900, 560));
        let blue = buf.chunks_exact(3).filter(|p| p == &[40, 90, 200]).count();
        let orange = buf.chunks_exact(3).filter(|p| p == &[220, 90, 30]).count();
        assert!(blue > 500, "{blue} pixels of the first line");
        assert!(orange > 30, "{orange} pixels of the second series");
        std::fs::remove_dir_all(&dir).ok();
    }
}

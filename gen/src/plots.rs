//! SVG plots (plotters, SVG backend only: text is SVG `<text>`, no system fonts needed):
//! the Pareto front of `qforge explore`, and the plots of every design folder.

use crate::explore::Sweep;
use plotters::prelude::*;

/// Plot size in pixels.
pub const SIZE: (u32, u32) = (800, 480);

const OPT: RGBColor = RGBColor(0x1f, 0x77, 0xb4);
const UNI: RGBColor = RGBColor(0xd6, 0x27, 0x28);
const GREY: RGBColor = RGBColor(0x80, 0x80, 0x80);

/// A plot that failed to draw (plotters errors only on a broken backend) becomes an SVG
/// that says so, so a report still renders.
fn or_note(svg: Result<String, String>, what: &str) -> String {
    svg.unwrap_or_else(|e| {
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\"><text x=\"10\" y=\"20\">{what}: {}</text></svg>\n",
            SIZE.0,
            SIZE.1,
            escape(&e)
        )
    })
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

/// `[lo, hi]` widened by a log factor, for a log axis holding `v` (positive values only).
fn log_range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite() && *x > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(a, b), x| (a.min(x), b.max(x)));
    if !lo.is_finite() {
        return (1e-6, 1.0);
    }
    if hi <= lo * 1.0001 {
        return (lo / 2.0, hi * 2.0);
    }
    (lo / 1.3, hi * 1.3)
}

fn lin_range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-12 * hi.abs().max(1.0)).max(1e-300);
    if hi - lo < 1e-300 {
        return (lo - 1.0, hi + 1.0);
    }
    (lo - pad, hi + pad)
}

/// `pareto.svg`: DSP blocks against measured RMS error (log axis), optimized vs uniform,
/// with the budget of each point as a grey marker; rows without a design are left out of
/// the plot (they are in `pareto.csv`).
pub fn pareto(s: &Sweep) -> String {
    or_note(pareto_inner(s), "pareto")
}

fn pareto_inner(s: &Sweep) -> Result<String, String> {
    let series = |k: &str| -> Vec<(f64, f64)> {
        let mut v: Vec<(f64, f64)> = s
            .rows
            .iter()
            .filter(|r| r.kind == k)
            .filter_map(|r| Some((r.measured_rms?, r.dsp_blocks? as f64)))
            .filter(|(x, _)| *x > 0.0)
            .collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        v
    };
    let (o, u) = (series("optimized"), series("uniform"));
    let (x0, x1) = log_range(o.iter().chain(&u).map(|p| p.0).chain(s.budgets.iter().copied()));
    let ymax = o.iter().chain(&u).map(|p| p.1).fold(1.0, f64::max) * 1.1;
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut ch = ChartBuilder::on(&root)
            .caption(
                format!("{}: cost against bit-true error", s.name),
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(56)
            .build_cartesian_2d((x0..x1).log_scale(), 0.0..ymax)
            .map_err(err)?;
        ch.configure_mesh()
            .x_desc("measured RMS error (worst output)")
            .y_desc("DSP blocks")
            .x_label_formatter(&|x| format!("{x:.0e}"))
            .draw()
            .map_err(err)?;
        for (pts, color, name) in [(&o, OPT, "optimized"), (&u, UNI, "uniform")] {
            ch.draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            ch.draw_series(pts.iter().map(|&p| Circle::new(p, 4, color.filled())))
                .map_err(err)?;
        }
        ch.draw_series(
            s.budgets
                .iter()
                .map(|&b| Cross::new((b, ymax * 0.02), 4, GREY.stroke_width(1))),
        )
        .map_err(err)?
        .label("budget points")
        .legend(|(x, y)| Cross::new((x + 10, y), 4, GREY.stroke_width(1)));
        ch.configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.9))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(out)
}

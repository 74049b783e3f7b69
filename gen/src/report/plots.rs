//! SVG plots (plotters, SVG backend only: text is SVG `<text>`, no system fonts needed),
//! the one plotting stack of qforge: the plots of every design folder, the log-log plots of
//! `qforge analyze` ([`loglog`]), and the drawing helpers the Pareto front of `qforge
//! explore` shares.

use plotters::prelude::*;

/// Plot size in pixels.
pub const SIZE: (u32, u32) = (800, 480);

pub(crate) const OPT: RGBColor = RGBColor(0x1f, 0x77, 0xb4);
pub(crate) const UNI: RGBColor = RGBColor(0xd6, 0x27, 0x28);
pub(crate) const GREY: RGBColor = RGBColor(0x80, 0x80, 0x80);

/// A plot that failed to draw (plotters errors only on a broken backend) becomes an SVG
/// that says so, so a report still renders.
pub(crate) fn or_note(svg: Result<String, String>, what: &str) -> String {
    svg.unwrap_or_else(|e| {
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\"><text x=\"10\" y=\"20\">{what}: {}</text></svg>\n",
            SIZE.0,
            SIZE.1,
            escape(&e)
        )
    })
}

pub(crate) fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// A tick label: at most three significant digits, trailing zeros dropped, plain from 1e-3
/// to 1e3 and in `e` notation outside (`0`, `0.025`, `50`, `1.5e5`, `2e-6`), so labels stay
/// short and neighbours never print alike.
pub(crate) fn tick(x: &f64) -> String {
    let x = *x;
    if x == 0.0 || !x.is_finite() {
        return if x == 0.0 { "0".into() } else { x.to_string() };
    }
    let trim = |m: &str| -> String {
        if m.contains('.') {
            m.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            m.to_string()
        }
    };
    let a = x.abs();
    if (1e-3..1e3).contains(&a) {
        let decimals = (2 - a.log10().floor() as i32).max(0) as usize;
        return trim(&format!("{x:.decimals$}"));
    }
    let e = format!("{x:.2e}");
    match e.split_once('e') {
        Some((m, p)) => format!("{}e{p}", trim(m)),
        None => e,
    }
}

/// Tick labels per axis: few enough that the widest labels of [`tick`] never touch.
pub(crate) const TICKS: usize = 6;

pub(crate) fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

/// Draws an SVG of `size` pixels: a white canvas handed to `draw`, then the finished text.
pub(crate) fn render_svg(
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, plotters::coord::Shift>) -> Result<(), String>,
) -> Result<String, String> {
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, size).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        draw(&root)?;
        root.present().map_err(err)?;
    }
    Ok(out)
}

/// `[lo, hi]` widened by a log factor, for a log axis holding `v` (positive values only).
pub(crate) fn log_range(v: impl Iterator<Item = f64>) -> (f64, f64) {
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

pub(crate) fn lin_range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08)
        .max(1e-12 * hi.abs().max(1.0))
        .max(1e-300);
    if hi - lo < 1e-300 {
        return (lo - 1.0, hi + 1.0);
    }
    (lo - pad, hi + pad)
}

/// One curve of a [`loglog`] plot.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// `(x, y)` points; non-positive and non-finite values are left out (log axes).
    pub points: Vec<(f64, f64)>,
}

/// Line colours of [`loglog`], in series order (then again from the first).
const PALETTE: [RGBColor; 6] = [
    OPT,
    UNI,
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x8c, 0x56, 0x4b),
];

/// A short line in `color`, the legend mark of a line series.
pub(crate) fn legend_line(color: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
}

/// Draws the legend of `ch` (black border, near-white background) at `pos`.
pub(crate) fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    ch: &mut ChartContext<'a, DB, CT>,
    pos: SeriesLabelPosition,
) -> Result<(), String> {
    ch.configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.9))
        .position(pos)
        .draw()
        .map_err(err)
}

/// A log-log line plot (the plots of `qforge analyze`: PSD, resolution, transfer).
pub fn loglog(title: &str, xlabel: &str, ylabel: &str, series: &[Series]) -> String {
    or_note(loglog_inner(title, xlabel, ylabel, series), "log-log plot")
}

fn loglog_inner(
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
) -> Result<String, String> {
    let shown: Vec<Vec<(f64, f64)>> = series
        .iter()
        .map(|s| {
            s.points
                .iter()
                .copied()
                .filter(|(x, y)| *x > 0.0 && *y > 0.0 && x.is_finite() && y.is_finite())
                .collect()
        })
        .collect();
    let (x0, x1) = log_range(shown.iter().flatten().map(|p| p.0));
    let (y0, y1) = log_range(shown.iter().flatten().map(|p| p.1));
    render_svg(SIZE, |root| {
        let mut ch = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(err)?;
        ch.configure_mesh()
            .x_desc(xlabel)
            .y_desc(ylabel)
            .x_labels(TICKS)
            .x_label_formatter(&tick)
            .y_labels(TICKS)
            .y_label_formatter(&tick)
            .draw()
            .map_err(err)?;
        for (i, (s, pts)) in series.iter().zip(&shown).enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            ch.draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(1)))
                .map_err(err)?
                .label(s.name.as_str())
                .legend(legend_line(color));
        }
        draw_legend(&mut ch, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

// ---------------------------------------------------------------------------------------
// Design plots

use crate::flow::Outcome;
use crate::math::lti::StateSpace;
use crate::math::spectrum::{welch, WelchOptions};
use crate::realize::float_datapath::FloatDatapath;
use nalgebra::{Complex, DMatrix};

/// Frequency points of the response plots (log-spaced up to Nyquist).
pub const FREQ_POINTS: usize = 240;
/// Segment length of the error PSD (Welch, Hann window, half overlap).
pub const PSD_SEGMENT: usize = 256;

/// Log-spaced frequencies (Hz) from `fs / 2 * 1e-4` to Nyquist.
pub fn frequencies(fs: f64, n: usize) -> Vec<f64> {
    let (lo, hi) = ((fs / 2.0) * 1e-4, fs / 2.0);
    (0..n)
        .map(|i| lo * (hi / lo).powf(i as f64 / (n - 1).max(1) as f64))
        .collect()
}

fn db20(x: f64) -> f64 {
    20.0 * x.max(1e-300).log10()
}

/// Magnitude (dB), quantized-minus-float difference (dB of |H_q - H|) and phase (degrees)
/// of the path `input -> output`, float reference vs quantized coefficients.
pub fn bode(
    float: &StateSpace,
    quantized: &StateSpace,
    fs: f64,
    input: usize,
    output: usize,
    title: &str,
) -> String {
    or_note(
        bode_inner(float, quantized, fs, input, output, title),
        "bode",
    )
}

fn bode_inner(
    float: &StateSpace,
    quantized: &StateSpace,
    fs: f64,
    i: usize,
    o: usize,
    title: &str,
) -> Result<String, String> {
    let f = frequencies(fs, FREQ_POINTS);
    let mut mf = Vec::new();
    let mut mq = Vec::new();
    let mut md = Vec::new();
    let mut pf = Vec::new();
    let mut pq = Vec::new();
    for &hz in &f {
        let w = 2.0 * std::f64::consts::PI * hz / fs;
        let (Some(hf), Some(hq)) = (float.frequency_response(w), quantized.frequency_response(w))
        else {
            continue;
        };
        let (a, b) = (hf[(o, i)], hq[(o, i)]);
        mf.push((hz, db20(a.norm())));
        mq.push((hz, db20(b.norm())));
        md.push((hz, db20((b - a).norm())));
        pf.push((hz, a.arg().to_degrees()));
        pq.push((hz, b.arg().to_degrees()));
    }
    let (x0, x1) = (f[0], fs / 2.0);
    render_svg((SIZE.0, SIZE.1 * 2), |root| {
        let root = root.titled(title, ("sans-serif", 20)).map_err(err)?;
        let panels = root.split_evenly((2, 1));
        // Magnitude and the difference share the dB axis.
        let (y0, y1) = lin_range(
            mf.iter()
                .chain(&mq)
                .chain(&md)
                .map(|p| p.1)
                .filter(|v| *v > -400.0),
        );
        freq_panel(
            &panels[0],
            (x0, x1),
            (y0, y1),
            "magnitude (dB)",
            &[
                (&mf, OPT, "float reference"),
                (&mq, UNI, "quantized coefficients"),
                (&md, GREY, "|quantized - float| (dB)"),
            ],
        )?;
        freq_panel(
            &panels[1],
            (x0, x1),
            (-180.0, 180.0),
            "phase (degrees)",
            &[(&pf, OPT, "float phase"), (&pq, UNI, "quantized phase")],
        )?;
        Ok(())
    })
}

/// A curve of a plot panel: its points, colour and legend text.
type Line<'a> = (&'a [(f64, f64)], RGBColor, &'a str);

/// One Bode panel: `lines` over a log frequency axis `x` (Hz) and a linear axis `y`, with
/// the legend at the lower left.
fn freq_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    x: (f64, f64),
    y: (f64, f64),
    ylabel: &str,
    lines: &[Line<'_>],
) -> Result<(), String> {
    let mut ch = ChartBuilder::on(area)
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d((x.0..x.1).log_scale(), y.0..y.1)
        .map_err(err)?;
    ch.configure_mesh()
        .x_desc("frequency (Hz)")
        .y_desc(ylabel)
        .x_labels(TICKS)
        .x_label_formatter(&tick)
        .draw()
        .map_err(err)?;
    for &(pts, color, name) in lines {
        ch.draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
            .map_err(err)?
            .label(name)
            .legend(legend_line(color));
    }
    draw_legend(&mut ch, SeriesLabelPosition::LowerLeft)
}

/// Zeros of the SISO path `input -> output`: the roots of the numerator
/// `charpoly(A - b c) - charpoly(A) + d charpoly(A)` (no zeros at infinity).
pub fn zeros(ss: &StateSpace, input: usize, output: usize) -> Vec<Complex<f64>> {
    let n = ss.n_states();
    let b = ss.b.column(input).into_owned();
    let c = ss.c.row(output).into_owned();
    let d = ss.d[(output, input)];
    let charpoly = |m: &DMatrix<f64>| -> Option<Vec<f64>> {
        let ev = crate::math::linalg::eigenvalues(m).ok()?;
        crate::math::c2d::poly_from_roots(&ev).ok()
    };
    let (Some(pa), Some(pb)) = (charpoly(&ss.a), charpoly(&(&ss.a - &b * &c))) else {
        return Vec::new();
    };
    // Coefficients, highest power first, degree n.
    let mut num: Vec<f64> = (0..=n).map(|k| pb[k] - pa[k] + d * pa[k]).collect();
    let scale = num.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    while num.len() > 1 && num[0].abs() <= 1e-9 * scale {
        num.remove(0);
    }
    if num.len() < 2 || scale == 0.0 {
        return Vec::new();
    }
    crate::math::roots::poly_roots(&num)
        .map(|r| r.flat())
        .unwrap_or_default()
}

/// Pole-zero map, float vs quantized, with the unit circle and the `pole_radius_max` circle.
pub fn pole_zero(
    float: &StateSpace,
    quantized: &StateSpace,
    pole_radius_max: Option<f64>,
    title: &str,
) -> String {
    or_note(
        pole_zero_inner(float, quantized, pole_radius_max, title),
        "pole-zero",
    )
}

fn pole_zero_inner(
    float: &StateSpace,
    quantized: &StateSpace,
    rmax: Option<f64>,
    title: &str,
) -> Result<String, String> {
    let pts = |v: Vec<Complex<f64>>| v.into_iter().map(|z| (z.re, z.im)).collect::<Vec<_>>();
    let allz = |ss: &StateSpace| {
        let mut z = Vec::new();
        for o in 0..ss.n_outputs() {
            for i in 0..ss.n_inputs() {
                z.extend(zeros(ss, i, o));
            }
        }
        z
    };
    let (pf, pq) = (
        pts(float.poles().unwrap_or_default()),
        pts(quantized.poles().unwrap_or_default()),
    );
    let (zf, zq) = (pts(allz(float)), pts(allz(quantized)));
    let lim = pf
        .iter()
        .chain(&pq)
        .chain(&zf)
        .chain(&zq)
        .map(|p| p.0.abs().max(p.1.abs()))
        .filter(|v| v.is_finite())
        .fold(1.0f64, f64::max)
        .min(4.0)
        * 1.1;
    render_svg((SIZE.1 + 160, SIZE.1 + 40), |root| {
        let mut ch = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(-lim..lim, -lim..lim)
            .map_err(err)?;
        ch.configure_mesh()
            .x_desc("real")
            .y_desc("imaginary")
            .draw()
            .map_err(err)?;
        let circle = |r: f64| {
            (0..=180).map(move |k| {
                let t = k as f64 / 180.0 * 2.0 * std::f64::consts::PI;
                (r * t.cos(), r * t.sin())
            })
        };
        ch.draw_series(LineSeries::new(circle(1.0), BLACK.stroke_width(1)))
            .map_err(err)?
            .label("unit circle")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        if let Some(r) = rmax {
            ch.draw_series(LineSeries::new(circle(r), GREY.stroke_width(1)))
                .map_err(err)?
                .label(format!("pole_radius_max {r}"))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], GREY));
        }
        ch.draw_series(pf.iter().map(|&p| Cross::new(p, 6, OPT.stroke_width(2))))
            .map_err(err)?
            .label("float poles")
            .legend(|(x, y)| Cross::new((x + 10, y), 5, OPT.stroke_width(2)));
        ch.draw_series(pq.iter().map(|&p| Cross::new(p, 4, UNI.stroke_width(1))))
            .map_err(err)?
            .label("quantized poles")
            .legend(|(x, y)| Cross::new((x + 10, y), 4, UNI.stroke_width(1)));
        ch.draw_series(zf.iter().map(|&p| Circle::new(p, 6, OPT.stroke_width(2))))
            .map_err(err)?
            .label("float zeros")
            .legend(|(x, y)| Circle::new((x + 10, y), 5, OPT.stroke_width(2)));
        ch.draw_series(zq.iter().map(|&p| Circle::new(p, 4, UNI.stroke_width(1))))
            .map_err(err)?
            .label("quantized zeros")
            .legend(|(x, y)| Circle::new((x + 10, y), 4, UNI.stroke_width(1)));
        draw_legend(&mut ch, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// Bit-true minus float output error on the verification noise, per output (`[output][k]`).
pub fn noise_errors(
    design: &qforge_model::Design,
    float: &StateSpace,
) -> Result<Vec<Vec<f64>>, String> {
    let f: Vec<qforge_model::Format> = design.inputs.iter().map(|p| p.format).collect();
    let st = crate::check::measure::Stimulus::new(
        "noise",
        f.len(),
        crate::check::measure::uniform_noise(
            &f,
            crate::check::measure::DEFAULT_NOISE_SAMPLES,
            crate::check::measure::DEFAULT_SEED,
        ),
    );
    let mut sim = qforge_model::Simulator::new(design).map_err(|e| e.to_string())?;
    let out = sim.run(&st.codes).map_err(|e| e.to_string())?;
    let y = float.simulate(&st.to_real(&f));
    let p = design.outputs.len();
    Ok((0..p)
        .map(|o| {
            (0..st.samples())
                .map(|k| design.outputs[o].format.to_real(out[k * p + o]) - y[k][o])
                .collect()
        })
        .collect())
}

/// Histogram of the bit-true error against the predicted distribution (normal with the
/// predicted mean and RMS).
pub fn error_histogram(e: &[f64], predicted_rms: f64, predicted_mean: f64, title: &str) -> String {
    or_note(
        histogram_inner(e, predicted_rms, predicted_mean, title),
        "histogram",
    )
}

fn histogram_inner(e: &[f64], rms: f64, mean: f64, title: &str) -> Result<String, String> {
    let bins = 60usize;
    let sd = (rms * rms - mean * mean).max(rms * rms * 1e-6).sqrt();
    let (mut lo, mut hi) = (mean - 4.5 * sd, mean + 4.5 * sd);
    for x in e {
        lo = lo.min(*x);
        hi = hi.max(*x);
    }
    if hi <= lo {
        hi = lo + 1e-12;
    }
    let w = (hi - lo) / bins as f64;
    let mut h = vec![0usize; bins];
    for x in e {
        h[(((x - lo) / w) as usize).min(bins - 1)] += 1;
    }
    let n = e.len().max(1) as f64;
    let dens: Vec<f64> = h.iter().map(|c| *c as f64 / (n * w)).collect();
    let pdf: Vec<(f64, f64)> = (0..=200)
        .map(|k| {
            let x = lo + (hi - lo) * k as f64 / 200.0;
            let z = (x - mean) / sd;
            (
                x,
                (-0.5 * z * z).exp() / (sd * (2.0 * std::f64::consts::PI).sqrt()),
            )
        })
        .collect();
    let ymax = dens
        .iter()
        .copied()
        .chain(pdf.iter().map(|p| p.1))
        .fold(0.0, f64::max)
        * 1.1;
    render_svg(SIZE, |root| {
        let mut ch = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .build_cartesian_2d(lo..hi, 0.0..ymax.max(1e-300))
            .map_err(err)?;
        ch.configure_mesh()
            .x_desc("bit-true minus float")
            .y_desc("probability density")
            .x_labels(TICKS)
            .x_label_formatter(&tick)
            .y_labels(TICKS)
            .y_label_formatter(&tick)
            .draw()
            .map_err(err)?;
        ch.draw_series(dens.iter().enumerate().map(|(k, d)| {
            let x = lo + k as f64 * w;
            Rectangle::new([(x, 0.0), (x + w, *d)], OPT.mix(0.5).filled())
        }))
        .map_err(err)?
        .label(format!("measured ({} samples)", e.len()))
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], OPT.mix(0.5).filled()));
        ch.draw_series(LineSeries::new(pdf, UNI.stroke_width(2)))
            .map_err(err)?
            .label(format!("predicted: mean {mean:.2e}, RMS {rms:.2e}"))
            .legend(legend_line(UNI));
        draw_legend(&mut ch, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// One-sided PSD ([`welch`]: Hann window, half overlap, each segment's mean removed, every
/// full `PSD_SEGMENT`-sample segment averaged) in units^2/Hz, at the frequencies
/// `k fs / PSD_SEGMENT`, `k = 1 .. PSD_SEGMENT/2` (DC left out: the log axis has no room
/// for it); empty when `e` is shorter than a segment.
pub fn psd(e: &[f64], fs: f64) -> Vec<(f64, f64)> {
    let mut opt = WelchOptions {
        segment: PSD_SEGMENT,
        averages: 1,
        overlap: 0.5,
    };
    opt.averages = opt.available(e.len()).max(1);
    match welch(e, fs, &opt) {
        Ok(p) => p.freq.into_iter().zip(p.value).skip(1).collect(),
        Err(_) => Vec::new(),
    }
}

/// The error PSD against the predicted noise floor (the predicted variance spread flat
/// over `[0, fs/2]`: `predicted_rms^2 / (fs/2)`).
pub fn error_psd(e: &[f64], fs: f64, predicted_rms: f64, title: &str) -> String {
    or_note(psd_inner(e, fs, predicted_rms, title), "psd")
}

fn psd_inner(e: &[f64], fs: f64, rms: f64, title: &str) -> Result<String, String> {
    let p: Vec<(f64, f64)> = psd(e, fs)
        .into_iter()
        .map(|(f, v)| (f, 10.0 * v.max(1e-300).log10()))
        .collect();
    let floor = 10.0 * (rms * rms / (fs / 2.0)).max(1e-300).log10();
    let (y0, y1) = lin_range(p.iter().map(|x| x.1).chain([floor]));
    let (x0, x1) = (fs / PSD_SEGMENT as f64, fs / 2.0);
    render_svg(SIZE, |root| {
        let mut ch = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d((x0..x1).log_scale(), y0..y1)
            .map_err(err)?;
        ch.configure_mesh()
            .x_desc("frequency (Hz)")
            .y_desc("error PSD (dB re 1 unit^2/Hz)")
            .x_labels(TICKS)
            .x_label_formatter(&tick)
            .draw()
            .map_err(err)?;
        ch.draw_series(LineSeries::new(p, OPT.stroke_width(2)))
            .map_err(err)?
            .label("measured (Welch)")
            .legend(legend_line(OPT));
        ch.draw_series(LineSeries::new(
            vec![(x0, floor), (x1, floor)],
            UNI.stroke_width(2),
        ))
        .map_err(err)?
        .label("predicted noise floor (predicted RMS, flat)")
        .legend(legend_line(UNI));
        draw_legend(&mut ch, SeriesLabelPosition::LowerRight)?;
        Ok(())
    })
}

fn file_safe(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Every plot of a design folder: `(file name under plots/, title, svg)`, in a fixed order:
/// per path `bode_<in>_<out>.svg`, per path with `[[budget.response]]` limits
/// `response_<in>_<out>.svg`, then `pole_zero.svg`, then per output
/// `error_hist_<out>.svg` and `error_psd_<out>.svg`.
pub fn design_plots(o: &Outcome, pole_radius_max: Option<f64>) -> Vec<(String, String, String)> {
    let d = &o.solution.design;
    let float = o.datapath.node_system().map(|s| s.io_system());
    let quant = FloatDatapath::from_design(d)
        .node_system()
        .map(|s| s.io_system());
    let (Ok(float), Ok(quant)) = (float, quant) else {
        return Vec::new();
    };
    let fs = d.sample_rate_hz;
    let mut v = Vec::new();
    for (oi, op) in d.outputs.iter().enumerate() {
        for (ii, ip) in d.inputs.iter().enumerate() {
            let t = format!(
                "{} -> {}: float vs quantized coefficients",
                ip.name, op.name
            );
            v.push((
                format!("bode_{}_{}.svg", file_safe(&ip.name), file_safe(&op.name)),
                t.clone(),
                bode(&float, &quant, fs, ii, oi, &t),
            ));
        }
    }
    for (oi, op) in d.outputs.iter().enumerate() {
        for (ii, ip) in d.inputs.iter().enumerate() {
            let lim: Vec<&crate::analyze::response::ResponseResult> = o
                .solution
                .response
                .iter()
                .filter(|r| r.input == ip.name && r.output == op.name)
                .collect();
            if lim.is_empty() {
                continue;
            }
            let t = format!(
                "{} -> {}: magnitude response and [[budget.response]] mask",
                ip.name, op.name
            );
            v.push((
                format!(
                    "response_{}_{}.svg",
                    file_safe(&ip.name),
                    file_safe(&op.name)
                ),
                t.clone(),
                response_mask(&float, &quant, fs, ii, oi, &lim, &t),
            ));
        }
    }
    let t = "poles and zeros: float vs quantized".to_string();
    v.push((
        "pole_zero.svg".into(),
        t.clone(),
        pole_zero(&float, &quant, pole_radius_max, &t),
    ));
    if let Ok(errs) = noise_errors(d, &float) {
        for (oi, op) in d.outputs.iter().enumerate() {
            let a = &o.solution.analysis.outputs[oi];
            let t = format!("{}: bit-true error on uniform noise", op.name);
            v.push((
                format!("error_hist_{}.svg", file_safe(&op.name)),
                t.clone(),
                error_histogram(&errs[oi], a.predicted_rms, a.predicted_mean, &t),
            ));
            let t = format!("{}: error PSD", op.name);
            v.push((
                format!("error_psd_{}.svg", file_safe(&op.name)),
                t.clone(),
                error_psd(&errs[oi], fs, a.predicted_rms, &t),
            ));
        }
    }
    v
}

/// Mask colour of the frequency-response limits.
const MASK: RGBColor = RGBColor(0x2c, 0xa0, 0x2c);

/// Points of each panel of the response-mask plot.
pub const MASK_POINTS: usize = 1500;

/// The mask of one limit over `[lo, hi]` Hz as line segments `(f, dB)`, given the float and
/// quantized magnitudes `(f, float dB, quantized dB)` sampled on the band.
fn mask_lines(
    r: &crate::analyze::response::ResponseResult,
    pts: &[(f64, f64, f64)],
) -> Vec<Vec<(f64, f64)>> {
    let (lo, hi) = (r.band_hz[0], r.band_hz[1]);
    let inband: Vec<&(f64, f64, f64)> = pts.iter().filter(|p| p.0 >= lo && p.0 <= hi).collect();
    match r.key.as_str() {
        "ripple_db" => {
            let top = inband.iter().map(|p| p.2).fold(f64::NEG_INFINITY, f64::max);
            vec![
                vec![(lo, top), (hi, top)],
                vec![(lo, top - r.limit_db), (hi, top - r.limit_db)],
            ]
        }
        "attenuation_db" => {
            let y = r.reference_gain_db - r.limit_db;
            vec![vec![(lo, y), (hi, y)]]
        }
        _ => vec![
            inband.iter().map(|p| (p.0, p.1 + r.limit_db)).collect(),
            inband.iter().map(|p| (p.0, p.1 - r.limit_db)).collect(),
        ],
    }
}

/// `response_<in>_<out>.svg`: the float and quantized-coefficient magnitude responses of one
/// path with the `[[budget.response]]` masks, over the whole range (linear frequency) and
/// zoomed on each limited band (up to four), each zoom titled with its limit, measured and
/// predicted values.
pub fn response_mask(
    float: &StateSpace,
    quantized: &StateSpace,
    fs: f64,
    input: usize,
    output: usize,
    limits: &[&crate::analyze::response::ResponseResult],
    title: &str,
) -> String {
    or_note(
        response_mask_inner(float, quantized, fs, input, output, limits, title),
        "response mask",
    )
}

/// One path of the response-mask plot: the float and quantized systems, the sample rate
/// and the path `input i -> output o`.
struct MaskPath<'a> {
    float: &'a StateSpace,
    quantized: &'a StateSpace,
    fs: f64,
    i: usize,
    o: usize,
}

impl MaskPath<'_> {
    /// `(f, float dB, quantized dB)` at [`MASK_POINTS`] frequencies over `[lo, hi]` Hz.
    fn sample(&self, lo: f64, hi: f64) -> Vec<(f64, f64, f64)> {
        let (i, o) = (self.i, self.o);
        (0..MASK_POINTS)
            .filter_map(|k| {
                let hz = lo + (hi - lo) * k as f64 / (MASK_POINTS - 1) as f64;
                let w = 2.0 * std::f64::consts::PI * hz / self.fs;
                let (hf, hq) = (
                    self.float.frequency_response(w)?,
                    self.quantized.frequency_response(w)?,
                );
                Some((hz, db20(hf[(o, i)].norm()), db20(hq[(o, i)].norm())))
            })
            .collect()
    }
}

/// One panel of the response-mask plot over `[lo, hi]` Hz (linear axis): the float and
/// quantized magnitudes and the masks of `shown`.
fn mask_panel(
    panel: &DrawingArea<SVGBackend, plotters::coord::Shift>,
    path: &MaskPath<'_>,
    lo: f64,
    hi: f64,
    caption: String,
    shown: &[&crate::analyze::response::ResponseResult],
) -> Result<(), String> {
    let pts = path.sample(lo, hi);
    let masks: Vec<Vec<(f64, f64)>> = shown
        .iter()
        .flat_map(|r| mask_lines(r, &path.sample(r.band_hz[0], r.band_hz[1])))
        .map(|m| m.into_iter().filter(|p| p.0 >= lo && p.0 <= hi).collect())
        .collect();
    let peak = pts
        .iter()
        .map(|p| p.1.max(p.2))
        .fold(f64::NEG_INFINITY, f64::max);
    let (y0, y1) = lin_range(
        pts.iter()
            .flat_map(|p| [p.1, p.2])
            .chain(masks.iter().flatten().map(|p| p.1))
            .filter(|v| *v > peak - 160.0),
    );
    let mut ch = ChartBuilder::on(panel)
        .caption(caption, ("sans-serif", 15))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(lo..hi, y0..y1)
        .map_err(err)?;
    ch.configure_mesh()
        .x_desc("frequency (Hz)")
        .y_desc("magnitude (dB)")
        .x_labels(TICKS)
        .x_label_formatter(&tick)
        .draw()
        .map_err(err)?;
    let clip = |v: f64| v.max(y0);
    for (k, color, name) in [
        (1usize, OPT, "float reference"),
        (2, UNI, "quantized coefficients"),
    ] {
        ch.draw_series(LineSeries::new(
            pts.iter()
                .map(|p| (p.0, clip(if k == 1 { p.1 } else { p.2 }))),
            color.stroke_width(2),
        ))
        .map_err(err)?
        .label(name)
        .legend(legend_line(color));
    }
    for (n, m) in masks.iter().enumerate() {
        let s = ch
            .draw_series(LineSeries::new(m.iter().copied(), MASK.stroke_width(3)))
            .map_err(err)?;
        if n == 0 {
            s.label("mask ([[budget.response]])")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], MASK.stroke_width(3)));
        }
    }
    draw_legend(&mut ch, SeriesLabelPosition::LowerLeft)?;
    Ok(())
}

fn response_mask_inner(
    float: &StateSpace,
    quantized: &StateSpace,
    fs: f64,
    i: usize,
    o: usize,
    limits: &[&crate::analyze::response::ResponseResult],
    title: &str,
) -> Result<String, String> {
    let path = MaskPath {
        float,
        quantized,
        fs,
        i,
        o,
    };
    let zooms: Vec<&&crate::analyze::response::ResponseResult> = limits.iter().take(4).collect();
    let panels_n = 1 + zooms.len();
    render_svg((SIZE.0, SIZE.1 * panels_n as u32), |root| {
        let root = root.titled(title, ("sans-serif", 20)).map_err(err)?;
        let panels = root.split_evenly((panels_n, 1));
        mask_panel(
            &panels[0],
            &path,
            0.0,
            fs / 2.0,
            "whole range".into(),
            limits,
        )?;
        for (p, r) in panels[1..].iter().zip(&zooms) {
            let (lo, hi) = (r.band_hz[0], r.band_hz[1]);
            let pad = (hi - lo) * 0.1;
            let caption = format!(
                "#{} {} {} dB on [{:.4e}, {:.4e}] Hz: measured {:.4} dB, predicted {:.4}, float {:.4}: {}",
                r.index,
                r.key,
                r.limit_db,
                lo,
                hi,
                r.measured_db,
                r.predicted_db,
                r.float_db,
                if r.met { "met" } else { "NOT met" }
            );
            mask_panel(
                p,
                &path,
                (lo - pad).max(0.0),
                (hi + pad).min(fs / 2.0),
                caption,
                &[**r],
            )?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::tick;

    #[test]
    fn tick_labels_are_short_and_distinct() {
        let cases = [
            (0.0, "0"),
            (0.025, "0.025"),
            (50.0, "50"),
            (-20.0, "-20"),
            (150000.0, "1.5e5"),
            (2e-6, "2e-6"),
            (1234.5, "1.23e3"),
            (999.0, "999"),
            (0.0011, "0.0011"),
        ];
        for (x, want) in cases {
            assert_eq!(tick(&x), want, "{x}");
        }
        let labels: Vec<String> = (0..11).map(|k| tick(&(k as f64 * 5e4))).collect();
        for w in labels.windows(2) {
            assert_ne!(w[0], w[1]);
        }
    }
}

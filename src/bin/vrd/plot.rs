//! SVG plots: stacked panels of line series, drawn with plotters.

use std::path::Path;

use anyhow::{anyhow, Result};
use plotters::prelude::*;

/// One line of a panel.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// One panel: a title, axis labels and its lines.
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

/// A phase as engineers name it: A, B, C, … (past Z, its number from 1).
pub fn phase_label(j: usize) -> String {
    if j < 26 {
        char::from(b'A' + j as u8).to_string()
    } else {
        (j + 1).to_string()
    }
}

/// Most points drawn per series: two per pixel of the 900-pixel width.
const MAX_POINTS: usize = 1800;

/// `points` reduced to what a picture can show: above `max`, each run of points keeps its lowest and
/// its highest (in their order), so peaks and the envelope survive and the file stays small.
pub fn decimate(points: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if points.len() <= max || max < 2 {
        return points.to_vec();
    }
    let bucket = points.len().div_ceil(max / 2);
    let mut out = Vec::with_capacity(max + 2);
    for chunk in points.chunks(bucket) {
        let lo = chunk.iter().enumerate().min_by(|a, b| a.1 .1.total_cmp(&b.1 .1));
        let hi = chunk.iter().enumerate().max_by(|a, b| a.1 .1.total_cmp(&b.1 .1));
        if let (Some((a, pa)), Some((b, pb))) = (lo, hi) {
            if a <= b {
                out.extend([*pa, *pb]);
            } else {
                out.extend([*pb, *pa]);
            }
        }
    }
    out
}

/// A series to draw: its index (for its colour and dash), the series, its finite points.
type Drawn<'a> = (usize, &'a Series, Vec<(f64, f64)>);

/// Width of the legend column beside each panel (pixels), outside the traces.
const LEGEND_W: u32 = 190;

/// `points` without the non-finite ones (a series of NaN, say a reference the run did not have, is
/// not drawn at all).
fn finite(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect()
}

/// The value of a series that does not vary (to 1e-9 of its size), if it does not.
fn constant_value(points: &[(f64, f64)]) -> Option<f64> {
    let (lo, hi) = points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    (hi - lo <= 1e-9 * lo.abs().max(hi.abs()).max(1e-300)).then_some(0.5 * (lo + hi))
}

/// A number for a legend: 4 significant digits.
fn short(v: f64) -> String {
    if v != 0.0 && (v.abs() >= 1e5 || v.abs() < 1e-3) {
        format!("{v:.3e}")
    } else {
        let digits = (3 - v.abs().max(1e-300).log10().floor() as i32).clamp(0, 6) as usize;
        format!("{v:.digits$}")
    }
}

/// Draw `panels` one above the other into an SVG file. Each panel's legend sits in a column beside
/// it; only series with something to draw are listed; a series that does not vary is listed with
/// its value ("= 3.142, constant") and the axis is widened around it; every second series is dashed,
/// so that curves drawn over each other stay distinguishable.
pub fn draw(path: &Path, panels: &[Panel]) -> Result<()> {
    let height = 260 * panels.len() as u32;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900 + LEGEND_W, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("plot: {e}"))?;
        let areas = root.split_evenly((panels.len(), 1));
        for (area, panel) in areas.iter().zip(panels) {
            let (plot_area, legend_area) = area.split_horizontally(900);
            let drawn: Vec<Drawn> = panel
                .series
                .iter()
                .enumerate()
                .filter_map(|(k, s)| {
                    let pts = finite(&s.points);
                    (!pts.is_empty()).then_some((k, s, pts))
                })
                .collect();
            let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for (_, _, pts) in &drawn {
                for &(x, y) in pts {
                    x0 = x0.min(x);
                    x1 = x1.max(x);
                    y0 = y0.min(y);
                    y1 = y1.max(y);
                }
            }
            if drawn.is_empty() {
                (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
            }
            if !(x1 > x0) {
                x1 = x0 + 1.0;
            }
            // An axis that shows the data: a constant panel gets a range around its value (its ticks
            // would otherwise all read the same number).
            let (y0, y1) = if y1 - y0 <= 1e-9 * y0.abs().max(y1.abs()).max(1e-300) {
                let c = 0.5 * (y0 + y1);
                let half = if c != 0.0 { 0.1 * c.abs() } else { 1.0 };
                (c - half, c + half)
            } else {
                let pad = 0.05 * (y1 - y0);
                (y0 - pad, y1 + pad)
            };
            let mut chart = ChartBuilder::on(&plot_area)
                .caption(&panel.title, ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(32)
                .y_label_area_size(64)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| anyhow!("plot: {e}"))?;
            chart
                .configure_mesh()
                .x_desc(&panel.x_label)
                .y_desc(&panel.y_label)
                .draw()
                .map_err(|e| anyhow!("plot: {e}"))?;
            for (row, (k, s, pts)) in drawn.iter().enumerate() {
                let style = COLORS[k % COLORS.len()].stroke_width(2);
                let dashed = k % 2 == 1;
                let pts = decimate(pts, MAX_POINTS);
                if dashed {
                    chart.draw_series(DashedLineSeries::new(pts, 8, 5, style)).map_err(|e| anyhow!("plot: {e}"))?;
                } else {
                    chart.draw_series(LineSeries::new(pts, style)).map_err(|e| anyhow!("plot: {e}"))?;
                }
                let y = 40 + 18 * row as i32;
                let sample: Vec<Vec<(i32, i32)>> = if dashed {
                    vec![vec![(6, y), (14, y)], vec![(19, y), (27, y)]]
                } else {
                    vec![vec![(6, y), (27, y)]]
                };
                for seg in sample {
                    legend_area.draw(&PathElement::new(seg, style)).map_err(|e| anyhow!("plot: {e}"))?;
                }
                let label = match constant_value(&s.points) {
                    Some(v) => format!("{} = {}, constant", s.label, short(v)),
                    None => s.label.clone(),
                };
                legend_area
                    .draw(&Text::new(label, (32, y - 7), ("sans-serif", 13)))
                    .map_err(|e| anyhow!("plot: {e}"))?;
            }
        }
        root.present().map_err(|e| anyhow!("plot: {e}"))?;
    }
    crate::output::write_atomic(path, &[], svg.as_bytes())
}

/// A motor's static characteristics (`vrd plot`), from its model, within its flux and current limits:
/// flux linkage against current at positions from alignment to non-alignment; torque against
/// position (one phase, from alignment) at fractions of the top current; incremental and chord
/// inductance against position at a small current.
pub fn motor(m: &vr_drive::core::Motor<vr_drive::core::Magnetics>, path: &Path) -> Result<()> {
    use vr_drive::core::{MagneticModel, PhaseGeometry};
    let kind = m.geometry().kind();
    let tu = kind.torque_unit();
    let mag = m.magnetics();
    let period = m.period();
    // The top current: the motor's current limit, or the current at the flux limit where it is smallest.
    let top = m.current_limit_a().unwrap_or_else(|| {
        (0..72).map(|k| mag.current(period * k as f64 / 72.0, m.flux_limit_wb())).fold(f64::INFINITY, f64::min)
    });
    let cap = |x: f64, i: f64| mag.flux_at_current(x, i).min(m.flux_limit_wb());
    let (deg, scale) = match kind {
        vr_drive::core::MotionKind::Rotating => ("°", 180.0 / std::f64::consts::PI),
        vr_drive::core::MotionKind::Linear => ("mm", 1e3),
    };
    let flux = (0..=4)
        .map(|k| {
            let x = 0.5 * period * k as f64 / 4.0;
            let points = (0..=100)
                .map(|n| {
                    let i = top * n as f64 / 100.0;
                    (i, cap(x, i))
                })
                .collect();
            Series { label: format!("{:.1}{deg} from alignment", x * scale), points }
        })
        .collect();
    let torque = [0.25, 0.5, 0.75, 1.0]
        .iter()
        .map(|f| {
            let i = top * f;
            let points = (0..=360)
                .map(|n| {
                    let x = period * n as f64 / 360.0;
                    (x * scale, mag.torque(x, cap(x, i)))
                })
                .collect();
            Series { label: format!("{i:.3} A"), points }
        })
        .collect();
    // Chord inductance Phi / i at a current, over a step.
    let chord = |i: f64| Series {
        label: format!("chord Phi/i at {i:.3} A"),
        points: (0..=360)
            .map(|n| {
                let x = period * n as f64 / 360.0;
                (x * scale, cap(x, i) / i)
            })
            .collect(),
    };
    let inductance = vec![chord(0.02 * top), chord(top)];
    draw(
        path,
        &[
            Panel {
                title: format!("{}: flux linkage against current", m.name()),
                x_label: "current (A)".into(),
                y_label: "flux linkage (Wb)".into(),
                series: flux,
            },
            Panel {
                title: "static torque of one phase against position".into(),
                x_label: format!("position from alignment ({deg})"),
                y_label: tu.into(),
                series: torque,
            },
            Panel {
                title: "inductance against position".into(),
                x_label: format!("position from alignment ({deg})"),
                y_label: "H".into(),
                series: inductance,
            },
        ],
    )
}

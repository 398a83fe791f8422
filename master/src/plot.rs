//! The line plots of `cosim report` (`crate::report`) and `cosim study` (`crate::study`): panels
//! of line series on a grid, one PNG each (plotters' bitmap backend), with the axis ticks a person
//! writes ([`tick_label`]) and one palette.

use plotters::prelude::*;
use std::path::Path;

pub fn perr<E: std::fmt::Display>(e: E) -> String {
    format!("plot: {e}")
}

/// Line colours (the matplotlib "tab10" cycle).
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

pub fn color(k: usize) -> RGBColor {
    PALETTE[k % PALETTE.len()]
}

/// The finite range of `v` padded by 5 % ((0, 1) when there is none).
pub fn range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite())
        .fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
    if lo > hi {
        return (0.0, 1.0);
    }
    let pad = 0.05 * (hi - lo).max(1e-9);
    (lo - pad, hi + pad)
}

/// An axis tick as a person writes it: at most 3 significant digits, no floating-point noise
/// (0.30000000000000004 -> "0.3", 9.99999999999e-5 -> "1e-4", 1500 -> "1500", 2.5e-7 -> "2.5e-7").
pub fn tick_label(x: f64) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    if x == 0.0 {
        return "0".into();
    }
    let trim = |s: String| -> String {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    let mut e = x.abs().log10().floor() as i32;
    let mut m = x / 10f64.powi(e);
    // Round the mantissa to 3 digits; 9.995 rounds up into the next decade.
    m = (m * 100.0).round() / 100.0;
    if m.abs() >= 10.0 {
        m /= 10.0;
        e += 1;
    }
    if (-3..=5).contains(&e) {
        let v = m * 10f64.powi(e);
        trim(format!("{v:.*}", (2 - e).max(0) as usize))
    } else {
        format!("{}e{e}", trim(format!("{m:.2}")))
    }
}

/// One line of a panel.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend entry (None: not in the legend).
    pub label: Option<String>,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    pub width: u32,
    pub dashed: bool,
}

impl Series {
    /// A solid 2-pixel line in the legend.
    pub fn line(label: &str, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Series {
            label: Some(label.to_string()),
            points,
            color,
            width: 2,
            dashed: false,
        }
    }
}

/// A chart: title, axis labels, lines.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

/// Draw `panels` on a `grid` (rows, columns) of `cell` pixels each into the PNG `path`.
pub fn draw(
    path: &Path,
    grid: (usize, usize),
    cell: (u32, u32),
    panels: &[Panel],
) -> Result<(), String> {
    let root = BitMapBackend::new(path, (cell.0 * grid.1 as u32, cell.1 * grid.0 as u32))
        .into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let areas = root.split_evenly(grid);
    let caption = if panels.len() == 1 { 22 } else { 18 };
    for (area, p) in areas.iter().zip(panels) {
        let (x0, x1) = range(p.series.iter().flat_map(|s| s.points.iter().map(|q| q.0)));
        let (y0, y1) = range(p.series.iter().flat_map(|s| s.points.iter().map(|q| q.1)));
        let mut ch = ChartBuilder::on(area)
            .caption(p.title.as_str(), ("sans-serif", caption))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(perr)?;
        ch.configure_mesh()
            .x_desc(p.x_label.as_str())
            .y_desc(p.y_label.as_str())
            .x_label_formatter(&|x| tick_label(*x))
            .y_label_formatter(&|y| tick_label(*y))
            .draw()
            .map_err(perr)?;
        for s in &p.series {
            let style = s.color.stroke_width(s.width);
            let a = if s.dashed {
                ch.draw_series(DashedLineSeries::new(s.points.iter().copied(), 6, 4, style))
                    .map_err(perr)?
            } else {
                ch.draw_series(LineSeries::new(s.points.iter().copied(), style))
                    .map_err(perr)?
            };
            if let Some(l) = &s.label {
                a.label(l.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            }
        }
        if p.series.iter().any(|s| s.label.is_some()) {
            ch.configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(perr)?;
        }
    }
    root.present().map_err(perr)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tick labels the issue quotes, and the usual ones, as a person writes them.
    #[test]
    fn tick_labels_are_round() {
        for (x, want) in [
            (0.30000000000000004, "0.3"),
            (9.99999999999e-5, "1e-4"),
            (1e-7, "1e-7"),
            (2.5e-7, "2.5e-7"),
            (0.001, "0.001"),
            (120.0, "120"),
            (-35.5, "-35.5"),
            (1500.0, "1500"),
            (0.0, "0"),
            (1.2345678, "1.23"),
            (3e6, "3e6"),
            (0.09999999999999999, "0.1"),
        ] {
            assert_eq!(tick_label(x), want, "tick of {x}");
        }
    }

    /// Two panels with solid, dashed and unlabelled lines render to a PNG.
    #[test]
    fn panels_render() {
        let dir = std::env::temp_dir().join(format!("cosim-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pts: Vec<(f64, f64)> = (0..50).map(|i| (i as f64, (i as f64).sin())).collect();
        let mut dashed = Series::line("b", pts.clone(), color(1));
        dashed.dashed = true;
        let mut quiet = Series::line("c", pts.clone(), color(2));
        quiet.label = None;
        let p = Panel {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![Series::line("a", pts, color(0)), dashed, quiet],
        };
        let f = dir.join("p.png");
        draw(&f, (1, 2), (300, 200), &[p.clone(), p]).unwrap();
        assert!(std::fs::metadata(&f).unwrap().len() > 1000);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

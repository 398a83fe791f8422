//! Traces of a four-chamber `cosim run` over time from its timeseries.csv, one PNG with 3 x 1
//! panels, as a cardiologist reads a catheter / echo record: the left-heart pressures (p_LV, p_LA,
//! p_SysArt) with the right-heart ones (p_RV, p_RA, p_PulArt), the four cavity volumes, and the
//! valve flows (mitral E and A waves, aortic ejection, tricuspid, pulmonary). Works on a run still
//! in progress.
//!
//!     cargo run --release -p heart --example plot_traces -- results/four-chamber-coarse/timeseries.csv traces.png

use plotters::prelude::*;

#[path = "support/timeseries.rs"]
mod timeseries;
use timeseries::{Timeseries, span};

/// One panel: title, unit, (label, values, colour) per curve.
type Panel<'a> = (&'a str, &'a str, Vec<(&'a str, Vec<f64>, RGBColor)>);

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let ts = Timeseries::read(&a[1]);
    let col = |n: &str| ts.col(n);
    let t = col("time");
    let (t0, t1) = (t[0], t[t.len() - 1].max(t[0] + 1e-3));
    let root = BitMapBackend::new(&a[2], (1500, 1200)).into_drawing_area();
    root.fill(&WHITE).unwrap();
    let areas = root.split_evenly((3, 1));
    let panels: [Panel; 3] = [
        (
            "pressures (mmHg)",
            "mmHg",
            vec![
                ("p_LV", col("p_LV"), RED),
                ("p_LA", col("p_LA"), MAGENTA),
                ("p_SysArt", col("circulation.p_SysArt"), BLACK),
                ("p_RV", col("p_RV"), BLUE),
                ("p_RA", col("p_RA"), CYAN),
                (
                    "p_PulArt",
                    col("circulation.p_PulArt"),
                    RGBColor(120, 120, 120),
                ),
            ],
        ),
        (
            "volumes (mL)",
            "mL",
            vec![
                ("V_LV", col("heart.V_LV"), RED),
                ("V_LA", col("heart.V_LA"), MAGENTA),
                ("V_RV", col("heart.V_RV"), BLUE),
                ("V_RA", col("heart.V_RA"), CYAN),
            ],
        ),
        (
            "valve flows (mL/s)",
            "mL/s",
            vec![
                ("Q_Mitral", col("circulation.Q_Mitral"), MAGENTA),
                ("Q_Aortic", col("circulation.Q_Aortic"), RED),
                ("Q_Tricuspid", col("circulation.Q_Tricuspid"), CYAN),
                ("Q_Pulmonary", col("circulation.Q_Pulmonary"), BLUE),
            ],
        ),
    ];
    for (area, (title, unit, series)) in areas.iter().zip(panels) {
        let (y0, y1) = span(series.iter().flat_map(|(_, v, _)| v.iter().copied()));
        let mut ch = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(t0..t1, y0..y1)
            .unwrap();
        ch.configure_mesh()
            .x_desc("t (s)")
            .y_desc(unit)
            .draw()
            .unwrap();
        for (name, v, c) in series {
            ch.draw_series(LineSeries::new(
                t.iter().copied().zip(v).filter(|(_, y)| y.is_finite()),
                c.stroke_width(2),
            ))
            .unwrap()
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        ch.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .unwrap();
    }
    root.present().unwrap();
}

//! PV loops of the four chambers and the mitral / tricuspid AVPD from a `cosim run` results
//! folder's timeseries.csv (columns p_<C>, heart.V_<C>, heart.AVPD_Mitral, heart.AVPD_Tricuspid),
//! one PNG with 2 x 3 panels; works on a run still in progress.
//!
//!     cargo run --release -p heart --example plot_pv -- results/four-chamber-coarse/timeseries.csv pv.png

use plotters::prelude::*;

#[path = "support/timeseries.rs"]
mod timeseries;
use timeseries::{Timeseries, span};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let ts = Timeseries::read(&a[1]);
    let col = |n: &str| ts.col(n);
    let t = col("time");
    let root = BitMapBackend::new(&a[2], (1500, 900)).into_drawing_area();
    root.fill(&WHITE).unwrap();
    let areas = root.split_evenly((2, 3));
    let t_end = t.last().copied().unwrap_or(0.0);
    for (k, c) in ["LV", "RV", "LA", "RA"].iter().enumerate() {
        let v = col(&format!("heart.V_{c}"));
        let p = col(&format!("p_{c}"));
        let (x0, x1) = span(v.iter().copied());
        let (y0, y1) = span(p.iter().copied());
        let mut ch = ChartBuilder::on(&areas[k])
            .caption(
                format!("{c} PV loop (t = 0 .. {t_end:.3} s)"),
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(x0..x1, y0..y1)
            .unwrap();
        ch.configure_mesh()
            .x_desc("V (mL)")
            .y_desc("p (mmHg)")
            .draw()
            .unwrap();
        ch.draw_series(LineSeries::new(
            v.iter().copied().zip(p.iter().copied()),
            BLUE.stroke_width(2),
        ))
        .unwrap();
        ch.draw_series(std::iter::once(Circle::new((v[0], p[0]), 5, RED.filled())))
            .unwrap();
    }
    // AVPD and volumes over time
    let am = col("heart.AVPD_Mitral");
    let at = col("heart.AVPD_Tricuspid");
    let (y0, y1) = span(am.iter().chain(&at).copied());
    let mut ch = ChartBuilder::on(&areas[4])
        .caption("AVPD (mm, towards the base +)", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_end.max(1e-3), y0..y1)
        .unwrap();
    ch.configure_mesh().x_desc("t (s)").draw().unwrap();
    for (s, colr, name) in [(&am, RED, "mitral"), (&at, BLUE, "tricuspid")] {
        ch.draw_series(LineSeries::new(
            t.iter().copied().zip(s.iter().copied()),
            colr.stroke_width(2),
        ))
        .unwrap()
        .label(name)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colr));
    }
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .unwrap();
    let vs: Vec<(Vec<f64>, RGBColor, &str)> =
        [("LV", RED), ("RV", BLUE), ("LA", GREEN), ("RA", MAGENTA)]
            .iter()
            .map(|(c, k)| (col(&format!("heart.V_{c}")), *k, *c))
            .collect();
    let (y0, y1) = span(vs.iter().flat_map(|s| s.0.iter().copied()));
    let mut ch = ChartBuilder::on(&areas[5])
        .caption("volumes (mL)", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_end.max(1e-3), y0..y1)
        .unwrap();
    ch.configure_mesh().x_desc("t (s)").draw().unwrap();
    for (s, colr, name) in &vs {
        let colr = *colr;
        ch.draw_series(LineSeries::new(
            t.iter().copied().zip(s.iter().copied()),
            colr.stroke_width(2),
        ))
        .unwrap()
        .label(*name)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colr));
    }
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .unwrap();
    root.present().unwrap();
}

//! fig:EDPVR of the four chambers: pressure against volume of each cavity from the CSV of the
//! `init` example (`fraction,p_<C>_mmHg...,V_<C>_mL...`), one PNG.
//!
//!     cargo run --release -p heart --example plot_edpvr -- edpvr.csv edpvr.png

use plotters::prelude::*;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let (inp, out) = (&a[1], &a[2]);
    let text = std::fs::read_to_string(inp).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    let chambers: Vec<&str> = head
        .iter()
        .filter_map(|h| h.strip_prefix("p_").and_then(|s| s.strip_suffix("_mmHg")))
        .collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let series: Vec<(&str, Vec<(f64, f64)>)> = chambers
        .iter()
        .map(|c| {
            let (ip, iv) = (col(&format!("p_{c}_mmHg")), col(&format!("V_{c}_mL")));
            (*c, rows.iter().map(|r| (r[iv], r[ip])).collect())
        })
        .collect();
    let xs = series.iter().flat_map(|s| s.1.iter().map(|p| p.0));
    let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    let y1 = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.1))
        .fold(0.0, f64::max);
    let root = BitMapBackend::new(out, (700, 500)).into_drawing_area();
    root.fill(&WHITE).unwrap();
    let mut ch = ChartBuilder::on(&root)
        .caption(
            "EDPVR: inflation of the unloaded four-chamber heart",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d((x0 - 5.0)..(x1 + 5.0), 0.0..(y1 * 1.1))
        .unwrap();
    ch.configure_mesh()
        .x_desc("V (mL)")
        .y_desc("p (mmHg)")
        .draw()
        .unwrap();
    let colors = [RED, BLUE, GREEN, MAGENTA];
    for (k, (c, pts)) in series.iter().enumerate() {
        let col = colors[k % 4];
        ch.draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
            .unwrap()
            .label(*c)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col));
        ch.draw_series(pts.iter().map(|p| Circle::new(*p, 3, col.filled())))
            .unwrap();
    }
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .unwrap();
    root.present().unwrap();
}

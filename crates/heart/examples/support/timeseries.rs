//! A `cosim run` timeseries.csv read into named columns, for the plotting examples (plot_pv,
//! plot_traces). Rows that are not whole (a run still writing) are dropped.

pub struct Timeseries {
    head: Vec<String>,
    rows: Vec<Vec<f64>>,
}

impl Timeseries {
    pub fn read(path: &str) -> Timeseries {
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let mut lines = text.lines();
        let head: Vec<String> = lines
            .next()
            .unwrap_or_else(|| panic!("{path}: empty"))
            .split(',')
            .map(str::to_string)
            .collect();
        let rows = lines
            .map(|l| {
                l.split(',')
                    .map(|x| x.parse().unwrap_or(f64::NAN))
                    .collect::<Vec<f64>>()
            })
            .filter(|r| r.len() == head.len())
            .collect();
        Timeseries { head, rows }
    }

    /// The column named `n`; panics naming it when absent.
    pub fn col(&self, n: &str) -> Vec<f64> {
        let i = self
            .head
            .iter()
            .position(|h| h == n)
            .unwrap_or_else(|| panic!("no column {n}"));
        self.rows.iter().map(|r| r[i]).collect()
    }
}

/// The finite values' range, widened by 5 % on each side (at least 1e-3 wide).
pub fn span(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (a, b) = v
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    let d = (b - a).max(1e-3) * 0.05;
    (a - d, b + d)
}

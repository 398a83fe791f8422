//! Results-folder report (`report.md`, PNG plots) from `timeseries.csv`, `coupling.csv` and
//! `meta.toml`; `cosim report DIR` regenerates it from the files alone.
//!
//! Per-beat indicators, for beat k on [t0 + k T, t0 + (k+1) T] (T the cycle length) and each
//! chamber C with pressure p_C and heart volume V_C:
//!
//! ```text
//!   EDV = max V_C,  ESV = min V_C,  SV = EDV - ESV,  EF = SV / EDV,  peak p = max p_C,  min p = min p_C
//! ```
//!
//! Atrial systole (the paper, fig:LASystole and tab:LASystole): from the sinus stimulus
//! (t_s = beat start + `atrial_systole_start`) to peak atrial systole, "the time when the maximal
//! output of blood volume is reached", i.e. the minimum of V_A on [t_s, t_s + window]:
//!
//! ```text
//!   SV_A = V_A(t_s) - min V_A,     EF_A = SV_A / V_A(t_s)
//! ```

pub use crate::plot::tick_label;
use crate::plot::{self, Panel, Series};
use crate::results::write_atomic;
pub use crate::results::{Meta, Table, tidy_time};
use plotters::style::RGBColor;
use serde::Serialize;
use std::path::Path;

/// Indicators of one chamber in one beat.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct BeatMetrics {
    pub beat: usize,
    pub edv: f64,
    pub esv: f64,
    pub sv: f64,
    pub ef: f64,
    pub p_max: f64,
    pub p_min: f64,
    /// Atria only: volume at the stimulus, minimum, its time (s in the beat), SV and EF of atrial systole.
    pub a_v_start: f64,
    pub a_v_min: f64,
    pub a_t_min: f64,
    pub a_sv: f64,
    pub a_ef: f64,
}

/// Per-beat indicators of one chamber from time, pressure and volume samples.
pub fn beat_metrics(
    t: &[f64],
    p: &[f64],
    v: &[f64],
    t0: f64,
    period: f64,
    a_start: f64,
    a_window: f64,
) -> Vec<BeatMetrics> {
    let mut out = Vec::new();
    let Some(&t_last) = t.last() else { return out };
    let eps = 1e-9 * period;
    let mut k = 0;
    loop {
        let s = t0 + k as f64 * period;
        let e = s + period;
        if e > t_last + eps {
            break;
        }
        let idx: Vec<usize> = (0..t.len())
            .filter(|&i| t[i] >= s - eps && t[i] <= e + eps)
            .collect();
        if idx.len() < 3 {
            break;
        }
        let mut m = BeatMetrics {
            beat: k + 1,
            ..Default::default()
        };
        m.edv = idx.iter().map(|&i| v[i]).fold(f64::MIN, f64::max);
        m.esv = idx.iter().map(|&i| v[i]).fold(f64::MAX, f64::min);
        m.sv = m.edv - m.esv;
        m.ef = 100.0 * m.sv / m.edv;
        m.p_max = idx.iter().map(|&i| p[i]).fold(f64::MIN, f64::max);
        m.p_min = idx.iter().map(|&i| p[i]).fold(f64::MAX, f64::min);
        let ts = s + a_start;
        let ai: Vec<usize> = idx
            .iter()
            .copied()
            .filter(|&i| t[i] >= ts - eps && t[i] <= ts + a_window + eps)
            .collect();
        if let Some(&i0) = ai.first() {
            m.a_v_start = v[i0];
            let (imin, vmin) = ai
                .iter()
                .map(|&i| (i, v[i]))
                .fold((i0, f64::MAX), |acc, x| if x.1 < acc.1 { x } else { acc });
            m.a_v_min = vmin;
            m.a_t_min = t[imin] - s;
            m.a_sv = m.a_v_start - vmin;
            m.a_ef = 100.0 * m.a_sv / m.a_v_start;
        }
        out.push(m);
        k += 1;
    }
    out
}

/// Per-beat indicators of every chamber of a results folder: (chamber, metrics).
/// Per-beat indicators of each chamber: (chamber label, one entry per full beat).
pub type ChamberMetrics = Vec<(String, Vec<BeatMetrics>)>;

pub fn folder_metrics(dir: &Path) -> Result<(Meta, ChamberMetrics), String> {
    let meta = Meta::read(&dir.join("meta.toml"))?;
    let ts = Table::read(&dir.join("timeseries.csv"))?;
    let mut res = Vec::new();
    if let Some(period) = meta.cycle_length {
        let t = ts.col("time").ok_or("timeseries.csv has no time column")?;
        let a_win = meta.atrial_systole_window.unwrap_or(period / 3.0);
        for c in &meta.metric_chambers() {
            let (Some(p), Some(v)) = (ts.col(&c.pressure), ts.col(&c.volume)) else {
                continue;
            };
            res.push((
                c.name.clone(),
                beat_metrics(
                    t,
                    p,
                    v,
                    meta.start_time,
                    period,
                    meta.atrial_systole_start,
                    a_win,
                ),
            ));
        }
    }
    Ok((meta, res))
}

fn fmt(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.2}")
    } else {
        "-".into()
    }
}

/// Write report.md (and plots) for a results folder.
pub fn write_report(dir: &Path) -> Result<(), String> {
    let (meta, metrics) = folder_metrics(dir)?;
    let ts = Table::read(&dir.join("timeseries.csv"))?;
    let cp = Table::read(&dir.join("coupling.csv")).ok();
    let mut md = String::new();
    let name = Path::new(&meta.scene)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    md += &format!("# cosim report: {name}\n\n");
    if let Some(d) = &meta.description {
        md += &format!("{d}\n\n");
    }
    md += &format!(
        "- scene: `{}`\n- FMUs: {}\n",
        meta.scene,
        meta.fmus
            .iter()
            .map(|f| format!("`{f}`"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    md += &format!("- communication step: {} ms", meta.step * 1e3);
    if let Some(t) = meta.tolerance {
        md += &format!(", coupling tolerance: {t:e} mL");
    }
    md += &format!(
        "\n- simulated: {} s to {} s in {} steps; wall time {:.3} s",
        tidy_time(meta.start_time),
        tidy_time(meta.end_time),
        meta.steps,
        meta.wall_s
    );
    if let Some(c) = meta.cycle_length {
        let beats = (meta.end_time - meta.start_time) / c;
        if beats > 0.0 {
            md += &format!(" ({:.1} ms per beat)", 1e3 * meta.wall_s / beats);
        }
    }
    md += "\n";
    match (&meta.stopped, &meta.terminated) {
        (Some(s), _) => {
            md += &format!(
                "\n**Stopped:** {s} (see `diagnosis.txt`; results up to the last accepted step are kept)\n"
            )
        }
        (None, Some(t)) => md += &format!("\n{t}.\n"),
        _ => {}
    }
    if meta.heart.is_some() {
        md += "\n## Coupling\n\n";
        md += &format!(
            "| accepted (sub)steps | mean tries per step | max residual (mL) | rollbacks | FD Jacobian steps |\n| --- | --- | --- | --- | --- |\n| {} | {:.3} | {:.2e} | {} | {} |\n",
            meta.substeps,
            meta.mean_iterations,
            meta.max_residual_ml,
            meta.rollbacks,
            meta.fd_steps
        );
        if let Some(cp) = &cp
            && let Some(h) = cp.col("h")
        {
            let halved = h.iter().filter(|&&x| x < meta.step * (1.0 - 1e-9)).count();
            if halved > 0 {
                md += &format!("\n{halved} substeps ran with a halved step.\n");
            }
        }
        for n in &meta.notes {
            md += &format!("\n- {n}");
        }
        md += "\n";
        if let Some(circ) = &meta.circulation {
            if let Some(vt) = ts.col(&format!("{circ}.V_total")) {
                let v0 = vt[0];
                let dev = vt.iter().map(|x| (x - v0).abs()).fold(0.0, f64::max);
                md += &format!(
                    "\nTotal blood volume `{circ}.V_total`: {v0:.6} mL at the start, max deviation {dev:.2e} mL.\n"
                );
            }
            match meta.limit_cycle_at {
                Some(t) => {
                    md += &format!(
                        "\nLimit cycle (|SV_diff| < threshold at a cycle end) reached at t = {t} s.\n"
                    )
                }
                None => md += "\nLimit cycle criterion not met during the run.\n",
            }
            if let Some(sd) = ts.col(&format!("{circ}.SV_diff_last_cycle")) {
                md += &format!(
                    "SV_diff at the last cycle end: {:.4} mL (criterion: |SV_diff| below the circulation's SV_diff_threshold).\n",
                    sd.last().copied().unwrap_or(f64::NAN)
                );
            } else if let Some(sd) = ts.col(&format!("{circ}.SV_diff")) {
                md += &format!(
                    "Last SV_diff: {:.4} mL.\n",
                    sd.last().copied().unwrap_or(f64::NAN)
                );
            }
        }
    }
    for (c, ms) in &metrics {
        if ms.is_empty() {
            continue;
        }
        md += &format!(
            "\n## {c}\n\n| beat | EDV (mL) | ESV (mL) | SV (mL) | EF (%) | peak p (mmHg) | min p (mmHg) |\n| --- | --- | --- | --- | --- | --- | --- |\n"
        );
        for m in ms {
            md += &format!(
                "| {} | {} | {} | {} | {} | {} | {} |\n",
                m.beat,
                fmt(m.edv),
                fmt(m.esv),
                fmt(m.sv),
                fmt(m.ef),
                fmt(m.p_max),
                fmt(m.p_min)
            );
        }
        if meta.atria.contains(c) {
            md += &format!(
                "\nAtrial systole of the {c} (stimulus at beat start + {} s to the volume minimum):\n\n| beat | V at stimulus (mL) | V min (mL) | t of min in beat (s) | SV (mL) | EF (%) |\n| --- | --- | --- | --- | --- | --- |\n",
                meta.atrial_systole_start
            );
            for m in ms {
                md += &format!(
                    "| {} | {} | {} | {:.3} | {} | {} |\n",
                    m.beat,
                    fmt(m.a_v_start),
                    fmt(m.a_v_min),
                    m.a_t_min,
                    fmt(m.a_sv),
                    fmt(m.a_ef)
                );
            }
        }
    }
    if meta.plots && !meta.metric_chambers().is_empty() && meta.heart.is_some() {
        plot_folder(dir, &meta, &ts)?;
        md += "\n## Plots\n\n![pressures](pressures.png)\n\n![volumes](volumes.png)\n\n![PV loops](pv_loops.png)\n";
    } else if meta.plots && meta.heart.is_none() {
        plot_outputs(dir, &meta, &ts)?;
        md += "\n## Plots\n\n![outputs](outputs.png)\n";
    }
    write_atomic(&dir.join("report.md"), md.as_bytes())
}

/// The colour of series k, faded towards white by `fade` (0: full colour).
fn faded(k: usize, fade: f64) -> RGBColor {
    let RGBColor(r, g, b) = plot::color(k);
    let f = |c: u8| (c as f64 + (255.0 - c as f64) * fade).round() as u8;
    RGBColor(f(r), f(g), f(b))
}

/// Time traces of (label, y) series into one PNG.
fn traces(
    path: &Path,
    title: &str,
    ylabel: &str,
    t: &[f64],
    series: &[(String, &[f64])],
) -> Result<(), String> {
    let panel = Panel {
        title: title.into(),
        x_label: "t (s)".into(),
        y_label: ylabel.into(),
        series: series
            .iter()
            .enumerate()
            .map(|(k, (name, y))| {
                Series::line(
                    name,
                    t.iter().copied().zip(y.iter().copied()).collect(),
                    plot::color(k),
                )
            })
            .collect(),
    };
    plot::draw(path, (1, 1), (1000, 500), &[panel])
}

fn plot_folder(dir: &Path, meta: &Meta, ts: &Table) -> Result<(), String> {
    let t = ts.col("time").ok_or("no time column")?;
    let mut ps = Vec::new();
    let mut vs = Vec::new();
    for c in &meta.metric_chambers() {
        if let (Some(p), Some(v)) = (ts.col(&c.pressure), ts.col(&c.volume)) {
            ps.push((c.name.clone(), p));
            vs.push((c.name.clone(), v));
        }
    }
    traces(
        &dir.join("pressures.png"),
        "Chamber pressures",
        "p (mmHg)",
        t,
        &ps,
    )?;
    traces(
        &dir.join("volumes.png"),
        "Chamber volumes",
        "V (mL)",
        t,
        &vs,
    )?;
    // PV loops: one panel per chamber, all beats thin, the last full beat bold.
    let last_start = meta.cycle_length.map(|c| {
        let nb = ((meta.end_time - meta.start_time) / c + 1e-9).floor();
        meta.start_time + (nb - 1.0).max(0.0) * c
    });
    let mut panels = Vec::new();
    for (k, ((c, p), (_, v))) in ps.iter().zip(&vs).enumerate().take(4) {
        let mut all = Series::line(
            c,
            v.iter().copied().zip(p.iter().copied()).collect(),
            faded(k, 0.7),
        );
        all.label = None;
        all.width = 1;
        let mut series = vec![all];
        if let (Some(ls), Some(cl)) = (last_start, meta.cycle_length) {
            let pts: Vec<(f64, f64)> = (0..t.len())
                .filter(|&i| t[i] >= ls - 1e-9 && t[i] <= ls + cl + 1e-9)
                .map(|i| (v[i], p[i]))
                .collect();
            let mut last = Series::line(c, pts, plot::color(k));
            last.label = None;
            last.width = 3;
            series.push(last);
        }
        panels.push(Panel {
            title: format!("{c} PV loop"),
            x_label: "V (mL)".into(),
            y_label: "p (mmHg)".into(),
            series,
        });
    }
    plot::draw(&dir.join("pv_loops.png"), (2, 2), (500, 400), &panels)
}

/// Uncoupled runs: every recorded column against time, one panel each (at most 8).
fn plot_outputs(dir: &Path, meta: &Meta, ts: &Table) -> Result<(), String> {
    let t = ts.col("time").ok_or("no time column")?;
    let names: Vec<&String> = ts
        .header
        .iter()
        .filter(|h| h.as_str() != "time")
        .take(8)
        .collect();
    if names.is_empty() {
        return Ok(());
    }
    let panels: Vec<Panel> = names
        .iter()
        .enumerate()
        .map(|(k, n)| {
            let y = ts.col(n).expect("header name");
            let unit = meta
                .units
                .get(n.as_str())
                .map(String::as_str)
                .unwrap_or("1");
            let mut s = Series::line(
                n,
                t.iter().copied().zip(y.iter().copied()).collect(),
                plot::color(k),
            );
            s.label = None;
            Panel {
                title: n.to_string(),
                x_label: "t (s)".into(),
                y_label: format!("{} ({unit})", n.rsplit('.').next().unwrap_or(n)),
                series: vec![s],
            }
        })
        .collect();
    plot::draw(
        &dir.join("outputs.png"),
        (names.len(), 1),
        (1000, 260),
        &panels,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic beat with known extremes: V = 100 - 50 sin^2(pi t / T) has EDV 100, ESV 50,
    /// EF 50 %; an atrial trace V = 60 - 20 sin(pi t / 0.2) on [0, 0.2] has its minimum 40 at 0.1 s.
    #[test]
    fn beat_metrics_of_known_curves() {
        let n = 1201;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.001).collect();
        let v: Vec<f64> = t
            .iter()
            .map(|&s| 100.0 - 50.0 * (std::f64::consts::PI * s / 1.2).sin().powi(2))
            .collect();
        let p: Vec<f64> = t
            .iter()
            .map(|&s| 10.0 + 100.0 * (std::f64::consts::PI * s / 1.2).sin().powi(2))
            .collect();
        let m = beat_metrics(&t, &p, &v, 0.0, 1.2, 0.0, 0.4);
        assert_eq!(m.len(), 1);
        assert!((m[0].edv - 100.0).abs() < 1e-9 && (m[0].esv - 50.0).abs() < 1e-6);
        assert!((m[0].ef - 50.0).abs() < 1e-4);
        assert!((m[0].p_max - 110.0).abs() < 1e-6 && (m[0].p_min - 10.0).abs() < 1e-9);
        let va: Vec<f64> = t
            .iter()
            .map(|&s| {
                if s < 0.2 {
                    60.0 - 20.0 * (std::f64::consts::PI * s / 0.2).sin()
                } else {
                    60.0 + (s - 0.2)
                }
            })
            .collect();
        let a = beat_metrics(&t, &p, &va, 0.0, 1.2, 0.0, 0.4);
        assert!((a[0].a_v_start - 60.0).abs() < 1e-12);
        assert!((a[0].a_v_min - 40.0).abs() < 1e-9);
        assert!((a[0].a_t_min - 0.1).abs() < 1e-9);
        assert!((a[0].a_ef - 100.0 * 20.0 / 60.0).abs() < 1e-6);
    }
}

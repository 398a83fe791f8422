//! `cosim convergence`: error against run time over communication steps and coupling
//! tolerances (issue 3, item 6).
//!
//! The scene is run at each step of `steps` (with the scene's tolerance) and at each tolerance of
//! `tols` (with the scene's step); the reference is the finest step with the finest tolerance.
//! For the last full beat, the error of SV, EF and peak pressure of every chamber is taken
//! against the reference (max over chambers: relative for SV and peak p, absolute percentage
//! points for EF) and shown next to the wall time, as `convergence.md`, `convergence.csv` and the
//! work-precision plot `work_precision.png`.

use crate::report::{BeatMetrics, folder_metrics};
use crate::run::{RunOptions, run_scene};
use crate::scene::LoadedScene;
use plotters::prelude::*;
use std::path::Path;

#[derive(Debug, Clone)]
pub struct ConvRow {
    pub sweep: &'static str,
    pub step: f64,
    pub tol: f64,
    pub wall_s: f64,
    pub ms_per_beat: f64,
    pub mean_tries: f64,
    pub err_sv: f64,
    pub err_ef: f64,
    pub err_p: f64,
    pub ok: bool,
}

fn last_beat(dir: &Path) -> Result<Vec<(String, BeatMetrics)>, String> {
    let (_, m) = folder_metrics(dir)?;
    Ok(m.into_iter()
        .filter_map(|(c, b)| b.last().map(|x| (c, *x)))
        .collect())
}

fn errors(run: &[(String, BeatMetrics)], reference: &[(String, BeatMetrics)]) -> (f64, f64, f64) {
    let (mut e_sv, mut e_ef, mut e_p) = (0.0f64, 0.0f64, 0.0f64);
    for (c, m) in run {
        if let Some((_, r)) = reference.iter().find(|(rc, _)| rc == c) {
            e_sv = e_sv.max(((m.sv - r.sv) / r.sv).abs() * 100.0);
            e_ef = e_ef.max((m.ef - r.ef).abs());
            e_p = e_p.max(((m.p_max - r.p_max) / r.p_max).abs() * 100.0);
        }
    }
    (e_sv, e_ef, e_p)
}

pub fn convergence(
    scene: &LoadedScene,
    steps: &[f64],
    tols: &[f64],
    beats: Option<u32>,
    out: &Path,
) -> Result<Vec<ConvRow>, String> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let base_tol = scene
        .scene
        .coupling
        .as_ref()
        .map(|c| c.tolerance)
        .unwrap_or(1e-7);
    let base_step = scene.scene.run.step;
    let h_ref = steps.iter().copied().fold(f64::MAX, f64::min);
    let tol_ref = tols.iter().copied().fold(base_tol, f64::min);
    let cycle = scene
        .scene
        .run
        .cycle_length
        .ok_or("cosim convergence needs run.cycle_length")?;
    let run =
        |h: f64, tol: f64, name: String| -> Result<(f64, f64, bool, std::path::PathBuf), String> {
            let dir = out.join(name);
            let o = RunOptions {
                out: Some(dir.clone()),
                step: Some(h),
                tolerance: Some(tol),
                beats,
                no_report: true,
                ..Default::default()
            };
            let s = run_scene(scene, &o)?;
            eprintln!(
                "  h = {} ms, tol = {tol:e} mL: {:.2} s wall, {:.2} tries/step{}",
                h * 1e3,
                s.wall_s,
                s.mean_iterations,
                if s.ok() { "" } else { " (stopped)" }
            );
            Ok((s.wall_s, s.mean_iterations, s.ok(), dir))
        };
    eprintln!("reference run:");
    let (_, _, ok, ref_dir) = run(h_ref, tol_ref, "reference".into())?;
    if !ok {
        return Err(
            "the reference run (finest step and tolerance) stopped; see its diagnosis.txt".into(),
        );
    }
    let reference = last_beat(&ref_dir)?;
    let t_sim = beats
        .map(|b| b as f64 * cycle)
        .unwrap_or(scene.end_time() - scene.scene.run.start_time);
    let mut rows = Vec::new();
    let mut cases: Vec<(&'static str, f64, f64)> =
        steps.iter().map(|&h| ("step", h, base_tol)).collect();
    cases.extend(tols.iter().map(|&t| ("tolerance", base_step, t)));
    for (sweep, h, tol) in cases {
        let (wall, tries, ok, dir) = run(h, tol, format!("{sweep}_h{}ms_tol{tol:e}", h * 1e3))?;
        let (e_sv, e_ef, e_p) = if ok {
            errors(&last_beat(&dir)?, &reference)
        } else {
            (f64::NAN, f64::NAN, f64::NAN)
        };
        rows.push(ConvRow {
            sweep,
            step: h,
            tol,
            wall_s: wall,
            ms_per_beat: 1e3 * wall / (t_sim / cycle),
            mean_tries: tries,
            err_sv: e_sv,
            err_ef: e_ef,
            err_p: e_p,
            ok,
        });
    }
    let mut md = format!(
        "# Convergence: {}\n\nReference: h = {} ms, tolerance {tol_ref:e} mL. Errors of the last full beat, max over chambers \
         (SV and peak p relative, EF in percentage points).\n\n| sweep | h (ms) | tol (mL) | wall (s) | ms/beat | tries/step | SV err (%) | EF err (pp) | peak p err (%) |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
        scene.path.display(),
        h_ref * 1e3
    );
    let mut csv = String::from(
        "sweep,h_s,tol_mL,wall_s,ms_per_beat,tries_per_step,err_sv_pct,err_ef_pp,err_p_pct,ok\n",
    );
    for r in &rows {
        md += &format!(
            "| {} | {} | {:e} | {:.3} | {:.1} | {:.2} | {:.2e} | {:.2e} | {:.2e} |{}\n",
            r.sweep,
            r.step * 1e3,
            r.tol,
            r.wall_s,
            r.ms_per_beat,
            r.mean_tries,
            r.err_sv,
            r.err_ef,
            r.err_p,
            if r.ok { "" } else { " stopped |" }
        );
        csv += &format!(
            "{},{},{},{},{},{},{},{},{},{}\n",
            r.sweep,
            r.step,
            r.tol,
            r.wall_s,
            r.ms_per_beat,
            r.mean_tries,
            r.err_sv,
            r.err_ef,
            r.err_p,
            r.ok
        );
    }
    md += "\n![work-precision](work_precision.png)\n";
    std::fs::write(out.join("convergence.md"), md).map_err(|e| e.to_string())?;
    std::fs::write(out.join("convergence.csv"), csv).map_err(|e| e.to_string())?;
    plot(&out.join("work_precision.png"), &rows).map_err(|e| format!("plot: {e}"))?;
    Ok(rows)
}

fn plot(path: &Path, rows: &[ConvRow]) -> Result<(), Box<dyn std::error::Error>> {
    let pts = |sw: &str| -> Vec<(f64, f64)> {
        rows.iter()
            .filter(|r| r.sweep == sw && r.ok && r.err_sv > 0.0 && r.err_sv.is_finite())
            .map(|r| (r.wall_s.max(1e-4), r.err_sv))
            .collect()
    };
    let all: Vec<(f64, f64)> = pts("step").into_iter().chain(pts("tolerance")).collect();
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    if all.is_empty() {
        root.present()?;
        return Ok(());
    }
    let (x0, x1) = all
        .iter()
        .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let (y0, y1) = all
        .iter()
        .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.1), a.1.max(p.1)));
    let mut ch = ChartBuilder::on(&root)
        .caption(
            "Work-precision: SV error of the last beat vs wall time",
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(85)
        .build_cartesian_2d(
            (x0 / 1.5..x1 * 1.5).log_scale(),
            (y0 / 3.0..y1 * 3.0).log_scale(),
        )?;
    // Round tick labels (plotters prints 0.30000000000000004 and 9.99999999999e-5 on log axes).
    ch.configure_mesh()
        .x_desc("wall time (s)")
        .y_desc("max SV error (%)")
        .x_label_formatter(&|x| crate::report::tick_label(*x))
        .y_label_formatter(&|y| crate::report::tick_label(*y))
        .draw()?;
    for (sw, col) in [("step", RED), ("tolerance", BLUE)] {
        let p = pts(sw);
        ch.draw_series(LineSeries::new(p.clone(), col.stroke_width(2)))?
            .label(format!("{sw} sweep"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
        ch.draw_series(p.into_iter().map(|q| Circle::new(q, 4, col.filled())))?;
    }
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

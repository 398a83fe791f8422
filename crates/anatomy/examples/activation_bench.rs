//! Benchmark of the study cases' activation (issue 11, docs/performance-anatomy.md): times each
//! stage of `WholeHeartActivation::new` on its own (EP-mesh refinement, atrial and ventricular
//! fields, lesions) and the ten cases of tab:LASystole, with the process CPU time beside the wall
//! time.
//!
//! `cargo run -p anatomy --release --example activation_bench -- [MESH.msh] [EP levels] [tol ms]`

use anatomy::Heart;
use anatomy::case_activation::{ActivationCase, ActivationOptions, WholeHeartActivation};
use anatomy::ldrb::LdrbAngles;
use anatomy::lesions::LesionParams;
use fem::clock::process_cpu_s;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| anatomy::meshes_dir().join("heart_default.msh"));
    let levels: u32 = args.get(2).map_or(Ok(1), |s| s.parse())?;
    let tol_ms: f64 = args
        .get(3)
        .map_or(Ok(ActivationOptions::default().tol_ms), |s| s.parse())?;
    let h = Heart::load(&path)?;
    let stage = |name: &str, t: Instant, c: f64| {
        println!(
            "{name:<44} wall {:6.2} s  cpu {:6.2} s",
            t.elapsed().as_secs_f64(),
            process_cpu_s() - c
        )
    };
    // the stages of the set-up, one by one (the same calls as WholeHeartActivation::new)
    let (t, c) = (Instant::now(), process_cpu_s());
    let (ep, _) = h.ep_heart(levels)?;
    stage("refine", t, c);
    let (t, c) = (Instant::now(), process_cpu_s());
    ep.atrial_fields()?;
    stage("atrial fields", t, c);
    let (t, c) = (Instant::now(), process_cpu_s());
    ep.ventricular_fields(&LdrbAngles::PAPER)?;
    stage("ventricular fields", t, c);
    let (t, c) = (Instant::now(), process_cpu_s());
    ep.lesions(&LesionParams::default())?;
    stage("lesions", t, c);
    drop(ep);
    // the benchmark: set-up and the ten cases
    let (t0, c0) = (Instant::now(), process_cpu_s());
    let w = WholeHeartActivation::new(
        &h,
        ActivationOptions {
            ep_levels: levels,
            tol_ms,
            ..Default::default()
        },
    )?;
    stage("set-up (WholeHeartActivation::new)", t0, c0);
    let (t, c) = (Instant::now(), process_cpu_s());
    let cases = ActivationCase::study_cases();
    let res = w.run_all(&cases)?;
    stage("ten cases (run_all)", t, c);
    stage("set-up + ten cases", t0, c0);
    // the same cases at a tight tolerance (1e-6 ms), for the error of the one benchmarked
    const TIGHT: f64 = 1e-6;
    if tol_ms > TIGHT {
        let w0 = WholeHeartActivation::new(
            &h,
            ActivationOptions {
                ep_levels: levels,
                tol_ms: TIGHT,
                ..Default::default()
            },
        )?;
        let mut worst: f64 = 0.0;
        for (r, r0) in res.iter().zip(w0.run_all(&cases)?) {
            for (a, b) in r.ep_node_times.iter().zip(&r0.ep_node_times) {
                if a.is_finite() || b.is_finite() {
                    worst = worst.max((a - b).abs());
                }
            }
        }
        println!(
            "largest node-time difference, tol {tol_ms} vs {TIGHT} ms: {:.2e} ms",
            worst * 1e3
        );
    }
    for r in &res {
        println!(
            "  {:<12} AT {:5.2} IT {:5.2} LA last {:8.3} ms",
            r.case.name(),
            100.0 * r.summary.at,
            100.0 * r.summary.it,
            1e3 * r.summary.la_last
        );
    }
    Ok(())
}

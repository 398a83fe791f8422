//! Initialization of the four-chamber solid (paper sec. "Simulation setup and initialization"):
//! unload all four cavities together from the diastatic pressures (LV, LA 8; RV, RA 4 mmHg),
//! then inflate the unloaded reference back in `N` equal increments, writing the EDPVR of each
//! chamber (fig:EDPVR) as CSV and the unloading history on stderr.
//!
//!     cargo run --release -p heart --example init -- [mesh.msh] [OUT.csv] [TOL_M=1e-5] [N=8]
//!
//! The body's calibration from the environment (defaults: the paper's): `FC_FORMULATION=ANP`,
//! `FC_MU` (Pa), `FC_ALPHA`, `FC_TENSION_ONLY=f`; `FC_INFLATE_ONLY=1` only inflates the input
//! geometry to the diastatic pressures (the first inflation of the unloading) and reports it.

use heart::{BodyConfig, HeartBody, HeartSolid};
use std::time::Instant;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let path = a.get(1).cloned().unwrap_or_else(|| {
        anatomy::meshes_dir()
            .join("heart_coarse.msh")
            .display()
            .to_string()
    });
    let out = a.get(2).cloned().unwrap_or("edpvr.csv".into());
    let tol: f64 = a.get(3).map_or(1e-5, |s| s.parse().unwrap());
    let n: usize = a.get(4).map_or(8, |s| s.parse().unwrap());
    let env = |k: &str| std::env::var(k).ok();
    let mut cfg = BodyConfig::default();
    if env("FC_FORMULATION").as_deref() == Some("ANP") {
        cfg.formulation = mechanics::Formulation::AveragedNodalPressure;
    }
    if let Some(m) = env("FC_MU") {
        cfg.myocardium.mu = m.parse().unwrap();
    }
    if let Some(a) = env("FC_ALPHA") {
        cfg.myocardium.alpha = a.parse().unwrap();
    }
    if env("FC_TENSION_ONLY").as_deref() == Some("f") {
        cfg.myocardium.tension_only = [true, false, false];
    }
    eprintln!(
        "body: {:?}, myocardium mu {} alpha {} tension-only {:?}",
        cfg.formulation, cfg.myocardium.mu, cfg.myocardium.alpha, cfg.myocardium.tension_only
    );
    let body = HeartBody::load(&path, &cfg).unwrap();
    if env("FC_INFLATE_ONLY").is_some() {
        let p = heart::unload::diastatic_pressures(&body);
        let mut s = HeartSolid::new(body).unwrap();
        for steps in [4, 16] {
            let w = Instant::now();
            let r = s.inflate(&p, steps);
            eprintln!(
                "inflation to the diastatic pressures in {steps} increments: {:?} ({:.0} s), V {:?} mL",
                r.as_ref().map(|r| (r.iterations, r.halvings, r.load_steps)),
                w.elapsed().as_secs_f64(),
                s.volumes()
                    .iter()
                    .map(|v| (v * 1e8).round() / 100.0)
                    .collect::<Vec<_>>()
            );
            if r.is_ok() {
                break;
            }
            s = HeartSolid::new(s.body.clone()).unwrap();
        }
        return;
    }
    let p = heart::unload::diastatic_pressures(&body);
    let w = Instant::now();
    let un = heart::unload::unload_with(
        &body.mesh.nodes,
        &body.mesh.tets,
        &p,
        tol,
        30,
        4,
        |x| Ok(HeartSolid::with_reference(body.clone(), x)?.problem),
        |h| {
            eprintln!(
                "  iterate: error {:.3e} m, w {:.3}, min vol ratio {:.3}, {} Newton its, V_ref {:?} mL ({:.0} s)",
                h.error,
                h.relaxation,
                h.min_volume_ratio,
                h.newton_iterations,
                h.reference_volumes
                    .iter()
                    .map(|v| (v * 1e6 * 100.0).round() / 100.0)
                    .collect::<Vec<_>>(),
                w.elapsed().as_secs_f64()
            )
        },
    )
    .unwrap();
    for (k, h) in un.history.iter().enumerate() {
        eprintln!(
            "unloading iterate {k}: error {:.3e} m, reference volumes {:?} mL, {} Newton iterations",
            h.error,
            h.reference_volumes
                .iter()
                .map(|v| (v * 1e6 * 100.0).round() / 100.0)
                .collect::<Vec<_>>(),
            h.newton_iterations
        );
    }
    eprintln!("unloading: {:.1} s", w.elapsed().as_secs_f64());
    let w = Instant::now();
    let mut s = HeartSolid::with_reference(body, un.nodes).unwrap();
    let pts = heart::unload::edpvr(&mut s, &p, n).unwrap();
    eprintln!("EDPVR ({n} increments): {:.1} s", w.elapsed().as_secs_f64());
    let csv = heart::unload::edpvr_csv(&s.body.chambers, &pts);
    std::fs::write(&out, &csv).unwrap();
    print!("{csv}");
}

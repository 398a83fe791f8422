//! Initialization of the four-chamber solid (paper sec. "Simulation setup and initialization"):
//! unload all four cavities together from the diastatic pressures (LV, LA 8; RV, RA 4 mmHg),
//! then inflate the unloaded reference back in `N` equal increments, writing the EDPVR of each
//! chamber (fig:EDPVR) as CSV and the unloading history on stderr.
//!
//!     cargo run --release -p heart --example init -- [mesh.msh] [OUT.csv] [TOL_M=1e-5] [N=8]
//!
//! The body's calibration from the environment (defaults: the paper's): `FC_FORMULATION=ANP`,
//! `FC_ANP_THETA` (ANP stabilization), `FC_MU` (Pa), `FC_ALPHA`, `FC_TENSION_ONLY=f`; `FC_INFLATE_ONLY=1` only inflates the input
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
    if let Some(t) = env("FC_ANP_THETA") {
        cfg.anp_stabilization = t.parse().unwrap();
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
        let s = HeartSolid::new(body.clone()).unwrap();
        eprintln!(
            "ANP corners outside their node's patch (tets, corners, nodes): {:?}",
            s.problem.anp_split_corners()
        );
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
            if let Ok(r) = &r {
                for c in &r.cutbacks {
                    eprintln!("  cutback {c}");
                }
            }
            worst_tets(&s);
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

/// The tets with the smallest and largest J = vol(x) / vol(X) of the current state: region, J,
/// centroid (mm).
fn worst_tets(s: &HeartSolid) {
    let m = &s.body.mesh;
    let u = &s.problem.state().u;
    let vol = |e: usize, d: bool| {
        let x: Vec<[f64; 3]> = m.tets[e]
            .iter()
            .map(|&a| {
                let a = a as usize;
                let p = m.nodes[a];
                if d {
                    [p[0] + u[3 * a], p[1] + u[3 * a + 1], p[2] + u[3 * a + 2]]
                } else {
                    p
                }
            })
            .collect();
        let d = |i: usize, k: usize| x[i][k] - x[0][k];
        (d(1, 1) * d(2, 2) - d(1, 2) * d(2, 1)) * d(3, 0)
            + (d(1, 2) * d(2, 0) - d(1, 0) * d(2, 2)) * d(3, 1)
            + (d(1, 0) * d(2, 1) - d(1, 1) * d(2, 0)) * d(3, 2)
    };
    let mut j: Vec<(f64, usize)> = (0..m.n_tets())
        .map(|e| (vol(e, true) / vol(e, false), e))
        .collect();
    j.sort_by(|a, b| a.0.total_cmp(&b.0));
    let show = |(jj, e): (f64, usize)| {
        let c = m.tets[e].iter().fold([0.0; 3], |c, &a| {
            let p = m.nodes[a as usize];
            [c[0] + p[0] / 4e-3, c[1] + p[1] / 4e-3, c[2] + p[2] / 4e-3]
        });
        let r = m
            .region_names
            .get(&m.regions[e])
            .cloned()
            .unwrap_or_default();
        eprintln!(
            "  tet {e} {r}: J {jj:.3} at ({:.1}, {:.1}, {:.1}) mm",
            c[0], c[1], c[2]
        );
    };
    eprintln!("smallest J:");
    j.iter().take(5).for_each(|&x| show(x));
    eprintln!("largest J:");
    j.iter().rev().take(3).for_each(|&x| show(x));
}

//! First Newmark steps of the four-chamber solid: the control case's activation times
//! (`anatomy::case_activation`), inflation from the input geometry to the diastatic pressures,
//! then `STEPS` Newmark steps of `DT` from `T0` at fixed cavity pressures (no circulation),
//! printing per step the volumes, AVPD (mitral, tricuspid; relative to the start) and the cost
//! split. CSV on stdout.
//!
//!     cargo run --release -p heart --example beat -- [mesh.msh] [STEPS=3] [T0=0.16] [DT=0.001]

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
    let steps: usize = a.get(2).map_or(3, |s| s.parse().unwrap());
    let t0: f64 = a.get(3).map_or(0.16, |s| s.parse().unwrap());
    let dt: f64 = a.get(4).map_or(1e-3, |s| s.parse().unwrap());
    let w = Instant::now();
    let (t_a, ablated) = heart::activation::case_times(
        &path,
        &anatomy::case_activation::ActivationCase::control(),
        Default::default(),
    )
    .unwrap();
    eprintln!("activation: {:.1} s", w.elapsed().as_secs_f64());
    let cfg = BodyConfig {
        lesions: ablated.iter().any(|&b| b).then_some(ablated),
        ..Default::default()
    };
    let body = HeartBody::load(&path, &cfg).unwrap();
    let mut s = HeartSolid::new(body).unwrap();
    s.set_activation_times(t_a).unwrap();
    let p = heart::unload::diastatic_pressures(&s.body);
    let w = Instant::now();
    let rep = s.inflate(&p, 4).unwrap();
    eprintln!(
        "inflation: {:.1} s, {} iterations, assembly {:.1} s, factor+solve {:.1} s",
        w.elapsed().as_secs_f64(),
        rep.iterations,
        rep.assembly_s,
        rep.factor_s
    );
    s.set_time(t0);
    let (m0, tr0) = s.annulus_displacement();
    println!(
        "step,t_s,V_LV_mL,V_RV_mL,V_LA_mL,V_RA_mL,AVPD_mitral_mm,AVPD_tricuspid_mm,iterations,assembly_s,factor_solve_s,wall_s"
    );
    for k in 0..steps {
        let w = Instant::now();
        match s.step(dt, &p) {
            Ok(r) => {
                let v = s.volumes();
                let (m, tr) = s.annulus_displacement();
                println!(
                    "{k},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{},{:.2},{:.2},{:.2}",
                    s.problem.state().t,
                    v[0] * 1e6,
                    v[1] * 1e6,
                    v[2] * 1e6,
                    v[3] * 1e6,
                    (m - m0) * 1e3,
                    (tr - tr0) * 1e3,
                    r.iterations,
                    r.assembly_s,
                    r.factor_s,
                    w.elapsed().as_secs_f64()
                );
            }
            Err(e) => {
                eprintln!("step {k} failed (state kept): {e}");
                break;
            }
        }
    }
}

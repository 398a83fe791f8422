//! Initialization of the four-chamber solid (paper sec. "Simulation setup and initialization"):
//! unload all four cavities together from the diastatic pressures (LV, LA 8; RV, RA 4 mmHg),
//! then inflate the unloaded reference back in `N` equal increments, writing the EDPVR of each
//! chamber (fig:EDPVR) as CSV and the unloading history on stderr.
//!
//!     cargo run --release -p heart --example init -- [mesh.msh] [OUT.csv] [TOL_M=1e-5] [N=8]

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
    let body = HeartBody::load(&path, &BodyConfig::default()).unwrap();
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

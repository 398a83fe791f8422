//! Cost of the four-chamber body on a mesh (default models/meshes/heart_coarse.msh): set-up
//! (fibres, body, solid), one assembly, a static inflation to the diastatic pressures (Newton
//! iterations, assembly and factor+solve time), one N x N compliance (factor + N solves).
//!
//!     cargo run --release -p heart --example cost [-- mesh.msh [P1|ANP]]

use heart::{BodyConfig, HeartBody, HeartSolid};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).cloned().unwrap_or_else(|| {
        anatomy::meshes_dir()
            .join("heart_coarse.msh")
            .display()
            .to_string()
    });
    let mut cfg = BodyConfig::default();
    if args.get(2).map(|s| s.as_str()) == Some("ANP") {
        cfg.formulation = mechanics::Formulation::AveragedNodalPressure;
    }
    let t0 = Instant::now();
    let body = HeartBody::load(&path, &cfg).unwrap();
    let t_body = t0.elapsed().as_secs_f64();
    println!(
        "mesh {path}: {} nodes, {} tets, {} contact pairs; load + fibres + body {t_body:.2} s",
        body.mesh.n_nodes(),
        body.mesh.n_tets(),
        body.contact.as_ref().map_or(0, |c| c.n_pairs())
    );
    let t1 = Instant::now();
    let mut solid = HeartSolid::new(body).unwrap();
    println!(
        "solid (pattern, symbolic factorization): {:.2} s, {} dofs, nnz {}",
        t1.elapsed().as_secs_f64(),
        solid.problem.n_dofs(),
        solid.problem.pattern().nnz()
    );
    let v0 = solid.volumes();
    println!(
        "V0 (mL): {:?}",
        v0.iter().map(|v| v * 1e6).collect::<Vec<_>>()
    );
    let p = heart::unload::diastatic_pressures(&solid.body);
    let u = vec![0.0; solid.problem.n_dofs()];
    let loads = mechanics::Loads {
        pressures: p.clone(),
        activation: mechanics::Activation::None,
    };
    let t2 = Instant::now();
    let n_as = 3;
    for _ in 0..n_as {
        let _ = solid.problem.tangent_raw(&u, &loads).unwrap();
    }
    println!(
        "assembly (residual + tangent): {:.3} s",
        t2.elapsed().as_secs_f64() / n_as as f64
    );
    let t3 = Instant::now();
    match solid.inflate(&p, 1) {
        Ok(rep) => {
            let it = rep.iterations.max(1) as f64;
            println!(
                "inflation to diastatic pressures: {:.2} s wall, {} iterations, {} load steps, assembly {:.2} s, factor+solve {:.2} s; per iteration: assembly {:.3} s, factor+solve {:.3} s",
                t3.elapsed().as_secs_f64(),
                rep.iterations,
                rep.load_steps,
                rep.assembly_s,
                rep.factor_s,
                rep.assembly_s / it,
                rep.factor_s / it
            );
            println!("  cutbacks: {:?}", rep.cutbacks);
            println!("  residuals: {:?}", rep.histories.last());
            println!(
                "V (mL): {:?}",
                solid.volumes().iter().map(|v| v * 1e6).collect::<Vec<_>>()
            );
            let t4 = Instant::now();
            let c = solid.compliance().unwrap();
            println!(
                "compliance (factor + {} solves): {:.2} s; dV/dp (mL/mmHg): {:?}",
                c.len(),
                t4.elapsed().as_secs_f64(),
                c.iter()
                    .map(|r| r.iter().map(|v| v * 1e6 * heart::MMHG).collect::<Vec<_>>())
                    .collect::<Vec<_>>()
            );
        }
        Err(e) => println!(
            "inflation failed after {:.2} s: {e}",
            t3.elapsed().as_secs_f64()
        ),
    }
}

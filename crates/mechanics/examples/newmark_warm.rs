//! Where the modified-Newton warm start and the lagged factorization pay in Newmark steps:
//! `newmark_warm [NT NU NV] [STEPS]`. Land problem 2 geometry (Guccione C = 10 kPa, b = 1,
//! kappa = 1e7 Pa, base fixed), STEPS Newmark steps of 1 ms with the endocardial pressure ramped
//! by 100 Pa per step, each step tried twice (a coupling iteration: second try at +1% pressure
//! from the restored state, as the strong coupling does), for three Newton variants: fresh
//! factorization every iteration, `reuse_first_factorization` (modified first iteration), and
//! `lagged_krylov_max` = 10 (GMRES preconditioned by the held factorization). Prints totals.
use fem::generate::land_ellipsoid;
use mechanics::laws::{Law, Usyk};
use mechanics::*;
use std::collections::BTreeMap;
use std::time::Instant;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let d: Vec<usize> = if a.len() >= 4 {
        a[1..4].iter().map(|s| s.parse().unwrap()).collect()
    } else {
        vec![2, 16, 32]
    };
    let steps: usize = a.get(4).map_or(20, |s| s.parse().unwrap());
    for (name, reuse, lag) in [
        ("fresh", false, 0),
        ("reuse_first", true, 0),
        ("lagged10", false, 10),
        ("both", true, 10),
    ] {
        let e = land_ellipsoid(d[0], d[1], d[2], 90.0, -90.0);
        let mut materials = BTreeMap::new();
        materials.insert(
            1,
            Material {
                law: Law::Usyk(Usyk::guccione(10e3, 1.0, 1.0, 1.0, 1e7)),
                density: 1082.0,
                active: None,
            },
        );
        let cfg = ProblemConfig {
            formulation: Formulation::P1,
            materials,
            bcs: Bcs {
                dirichlet: vec![(3, [true; 3])],
                pressure_surfaces: vec![vec![1]],
                springs: None,
            },
            active_form: mechanics::active::ActiveForm::Plain,
            dynamics: Dynamics::default(),
            newton: NewtonOptions {
                reuse_first_factorization: reuse,
                lagged_krylov_max: lag,
                ..Default::default()
            },
        };
        let mut p = MechanicsProblem::new(e.mesh, cfg).unwrap();
        let t = Instant::now();
        let (mut its, mut fac, mut prod, mut reused, mut lagged) = (0, 0, 0, 0, 0);
        let (mut asm, mut fs) = (0.0, 0.0);
        for k in 0..steps {
            let pr = 100.0 * (k + 1) as f64;
            let s0 = p.save_state();
            for (i, f) in [1.01, 1.0].iter().enumerate() {
                if i > 0 {
                    p.restore_state(&s0);
                }
                let l = Loads {
                    pressures: vec![pr * f],
                    activation: Activation::None,
                };
                let r = p.newmark_step(1e-3, &l).expect("newmark step");
                its += r.iterations;
                fac += r.factorizations;
                prod += r.krylov_iterations;
                reused += r.reused_factorizations;
                lagged += r.lagged_solves;
                asm += r.assembly_s;
                fs += r.factor_s;
            }
        }
        println!(
            "{name:12} {} tets: {its} Newton its, {fac} factorizations, {prod} GMRES products, \
             {reused} modified first its, {lagged} lagged solves; assembly {asm:.2} s, factor + \
             solve {fs:.2} s, wall {:.2} s, V = {:.6e} m^3",
            p.mesh.n_tets(),
            t.elapsed().as_secs_f64(),
            p.cavity_volume(0)
        );
    }
}

//! Cost of one Newton iteration on the coarse four-chamber mesh (models/meshes/heart_coarse.msh):
//! `heart_iteration [MSH] [LAG]`. Every region gets the myocardium law (Usyk, tab:PassiveMech;
//! identity fibre frames: a timing case, not a physiological one), the `dirichlet` surface is
//! clamped and the four endocardial surfaces carry 1 kPa (LV), 0.5 kPa (RV), 0.3 kPa (atria) in
//! one load step. Prints the Newton totals and the per-iteration assembly and factor + solve
//! times (RAYON_NUM_THREADS / faer's global parallelism pick the threads).
use mechanics::active::ActiveForm;
use mechanics::laws::{Law, Usyk};
use mechanics::*;
use std::collections::BTreeMap;
use std::time::Instant;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let path = a
        .get(1)
        .cloned()
        .unwrap_or("models/meshes/heart_coarse.msh".into());
    let lag: usize = a.get(2).map_or(0, |s| s.parse().unwrap());
    let t = Instant::now();
    let mut mesh = fem::gmsh::read_msh(&path).expect("mesh");
    mesh.fibres = None;
    let read_s = t.elapsed().as_secs_f64();
    let mut materials = BTreeMap::new();
    for tag in mesh.region_names.keys() {
        materials.insert(
            *tag,
            Material {
                law: Law::Usyk(Usyk::myocardium()),
                density: 1082.0,
                active: None,
            },
        );
    }
    let tag = |n: &str| mesh.boundary_tag(n).expect("surface tag");
    let bcs = Bcs {
        dirichlet: vec![(tag("dirichlet"), [true; 3])],
        pressure_surfaces: ["LV_endo", "RV_endo", "LA_endo", "RA_endo"]
            .iter()
            .map(|n| vec![tag(n)])
            .collect(),
        springs: None,
    };
    let n_tets = mesh.n_tets();
    let n_nodes = mesh.n_nodes();
    let cfg = ProblemConfig {
        formulation: Formulation::P1,
        materials,
        bcs,
        active_form: ActiveForm::Plain,
        dynamics: Dynamics::default(),
        newton: NewtonOptions {
            lagged_krylov_max: lag,
            ..Default::default()
        },
    };
    let t = Instant::now();
    let mut p = MechanicsProblem::new(mesh, cfg).expect("problem");
    let setup_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let rep = p
        .solve_static(
            &Loads {
                pressures: vec![1e3, 0.5e3, 0.3e3, 0.3e3],
                activation: Activation::None,
            },
            1,
        )
        .expect("solve");
    let solve_s = t.elapsed().as_secs_f64();
    let its = rep.iterations.max(1) as f64;
    println!(
        "{n_tets} tets, {n_nodes} nodes, {} dofs, nnz {}: read {read_s:.2} s, setup {setup_s:.2} s",
        p.n_dofs(),
        p.pattern().nnz()
    );
    println!(
        "{} Newton its ({} factorizations, {} GMRES products, {} lagged), solve {solve_s:.2} s: \
         per iteration {:.3} s (assembly {:.3} s, factor + solve {:.3} s); history {:?}",
        rep.iterations,
        rep.factorizations,
        rep.krylov_iterations,
        rep.lagged_solves,
        solve_s / its,
        rep.assembly_s / its,
        rep.factor_s / its,
        rep.histories
    );
}

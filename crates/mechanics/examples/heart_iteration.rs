//! Cost of one Newton iteration on the coarse four-chamber mesh (models/meshes/heart_coarse.msh):
//! `heart_iteration [MSH] [LAG]`. Every region gets the myocardium law (Usyk, tab:PassiveMech;
//! identity fibre frames: a timing case, not a physiological one), the `dirichlet` surface is
//! clamped and the myocardial parts of the four endocardial surfaces carry 1 kPa (LV), 0.5 kPa (RV), 0.3 kPa (atria) in
//! one load step. Prints the Newton totals and the per-iteration assembly and factor + solve
//! times (RAYON_NUM_THREADS / faer's global parallelism pick the threads).
use fem::clock::process_cpu_s;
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
    // the lids of the cavity surfaces close the valve and vein openings and are not tet faces:
    // load only the myocardial part of each endocardium
    for c in ["LV", "RV", "LA", "RA"] {
        let (endo, lid) = (
            mesh.boundary_tag(&format!("{c}_endo")).expect("endo tag"),
            mesh.boundary_tag(&format!("{c}_lid")).expect("lid tag"),
        );
        let key = |t: &[u32; 3]| {
            let mut k = *t;
            k.sort_unstable();
            k
        };
        let lids: std::collections::BTreeSet<[u32; 3]> = mesh
            .boundary
            .iter()
            .filter(|(_, g)| *g == lid)
            .map(|(t, _)| key(t))
            .collect();
        mesh.boundary
            .retain(|(t, g)| *g != endo || !lids.contains(&key(t)));
    }
    // drop the nodes of no tet (the lid disks' own nodes) and the triangles that use them
    let mut new_id = vec![u32::MAX; mesh.nodes.len()];
    let mut nodes = Vec::new();
    for t in &mesh.tets {
        for &a in t {
            if new_id[a as usize] == u32::MAX {
                new_id[a as usize] = nodes.len() as u32;
                nodes.push(mesh.nodes[a as usize]);
            }
        }
    }
    for t in mesh.tets.iter_mut() {
        *t = t.map(|a| new_id[a as usize]);
    }
    mesh.boundary
        .retain(|(t, _)| t.iter().all(|&a| new_id[a as usize] != u32::MAX));
    for (t, _) in mesh.boundary.iter_mut() {
        *t = t.map(|a| new_id[a as usize]);
    }
    mesh.nodes = nodes;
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
    let (t, c) = (Instant::now(), process_cpu_s());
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
    let solve_cpu = process_cpu_s() - c;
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
    println!(
        "solve CPU {solve_cpu:.2} s over {} iterations ({} in failed increments): {:.3} s CPU per iteration",
        rep.iterations + rep.failed_iterations,
        rep.failed_iterations,
        solve_cpu / (rep.iterations + rep.failed_iterations).max(1) as f64
    );
    // one iteration's parts at the solution, 3 times each (min wall; the machine is shared):
    // residual + tangent assembly, LDL^T of the (symmetrized) tangent and one solve
    let u = p.state().u.clone();
    let loads = Loads {
        pressures: vec![1e3, 0.5e3, 0.3e3, 0.3e3],
        activation: Activation::None,
    };
    let mut ldlt = fem::solver::Ldlt::new(p.pattern()).unwrap();
    let (mut wa, mut wf, mut ca, mut cf) = (f64::MAX, f64::MAX, f64::MAX, f64::MAX);
    for _ in 0..3 {
        let (t, c) = (Instant::now(), process_cpu_s());
        let (r, mut kv) = p.tangent_raw(&u, &loads).unwrap();
        wa = wa.min(t.elapsed().as_secs_f64());
        ca = ca.min(process_cpu_s() - c);
        let (t, c) = (Instant::now(), process_cpu_s());
        let kt: Vec<f64> = p
            .pattern()
            .to_matrix(&kv)
            .transpose()
            .to_col_major()
            .unwrap()
            .val()
            .to_vec();
        for (a, b) in kv.iter_mut().zip(&kt) {
            *a = 0.5 * (*a + b);
        }
        fem::solver::apply_dirichlet(p.pattern(), &mut kv, None, p.fixed(), None);
        ldlt.factor(&kv).unwrap();
        let mut x = r.clone();
        ldlt.solve_in_place(&mut x).unwrap();
        wf = wf.min(t.elapsed().as_secs_f64());
        cf = cf.min(process_cpu_s() - c);
    }
    println!(
        "parts (min of 3): assembly {wa:.3} s wall / {ca:.2} s CPU, symmetrize + LDL^T + solve \
         {wf:.3} s wall / {cf:.2} s CPU; one iteration {:.3} s wall / {:.2} s CPU",
        wa + wf,
        ca + cf
    );
}

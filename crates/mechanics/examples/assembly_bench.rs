//! Cost of the P1 element assembly on an LV-sized mesh: `assembly_bench [N_T N_U N_V] [REPS]`.
//! The Land ellipsoid with 4 x 16 x 24 cells (9216 tets, the default LV scene's count), Usyk
//! myocardium (tab:PassiveMech) with helix fibres, eq:Sa active tension at t = 0.25 s, 1 kPa on
//! the endocardium, a smooth displacement (a few % strain). Times `MechanicsProblem::residual`
//! and `tangent_raw` (wall and CPU per call; RAYON_NUM_THREADS picks the threads) and prints
//! checksums of R and K so that kernels can be compared for identical results.
use fem::clock::process_cpu_s;
use mechanics::active::{ActiveForm, ActiveParams};
use mechanics::laws::{Law, Usyk};
use mechanics::*;
use std::collections::BTreeMap;
use std::time::Instant;

fn main() {
    let a: Vec<usize> = std::env::args()
        .skip(1)
        .map(|s| s.parse().expect("integer"))
        .collect();
    let (nt, nu, nv) = if a.len() >= 3 {
        (a[0], a[1], a[2])
    } else {
        (4, 16, 24)
    };
    let reps = a.get(3).copied().unwrap_or(20);
    let e = fem::generate::land_ellipsoid(nt, nu, nv, 60.0, -60.0);
    let mesh = e.mesh;
    let endo = mesh.boundary_tag("endo").unwrap();
    let base = mesh.boundary_tag("base").unwrap();
    let mut materials = BTreeMap::new();
    for tag in mesh
        .regions
        .iter()
        .copied()
        .collect::<std::collections::BTreeSet<_>>()
    {
        materials.insert(
            tag,
            Material {
                law: Law::Usyk(Usyk::myocardium()),
                density: 1082.0,
                active: Some(ActiveParams::lv()),
            },
        );
    }
    let cfg = ProblemConfig {
        formulation: Formulation::P1,
        materials,
        bcs: Bcs {
            dirichlet: vec![(base, [true; 3])],
            pressure_surfaces: vec![vec![endo]],
            springs: None,
        },
        active_form: ActiveForm::OverLambdaSquared,
        dynamics: Dynamics::default(),
        newton: NewtonOptions::default(),
    };
    let n_tets = mesh.n_tets();
    let nodes = mesh.nodes.clone();
    let mut p = MechanicsProblem::new(mesh, cfg).expect("problem");
    p.set_activation_times(vec![0.0; n_tets]).unwrap();
    let u: Vec<f64> = nodes
        .iter()
        .flat_map(|x| {
            [
                0.03 * x[0] + 0.01 * x[2],
                -0.02 * x[1] + 0.005 * x[0],
                0.04 * x[2] + 0.01 * x[1],
            ]
        })
        .collect();
    let loads = Loads {
        pressures: vec![1000.0],
        activation: Activation::Time(0.25),
    };
    let mut best = [f64::INFINITY; 2];
    let mut cpu = [0.0; 2];
    let (mut rs, mut ks) = (0.0, 0.0);
    for _ in 0..reps {
        let (t, c) = (Instant::now(), process_cpu_s());
        let r = p.residual(&u, &loads).unwrap();
        best[0] = best[0].min(t.elapsed().as_secs_f64());
        cpu[0] += process_cpu_s() - c;
        rs = r
            .iter()
            .enumerate()
            .map(|(i, x)| x * (1.0 + (i % 7) as f64))
            .sum();
        let (t, c) = (Instant::now(), process_cpu_s());
        let (_, k) = p.tangent_raw(&u, &loads).unwrap();
        best[1] = best[1].min(t.elapsed().as_secs_f64());
        cpu[1] += process_cpu_s() - c;
        ks = k
            .iter()
            .enumerate()
            .map(|(i, x)| x * (1.0 + (i % 11) as f64))
            .sum();
    }
    println!(
        "{n_tets} tets, {} dofs, {reps} reps: residual {:.2} ms wall (min), {:.2} ms CPU (mean); \
         tangent {:.2} ms wall (min), {:.2} ms CPU (mean); {:.2} us/tet tangent",
        p.n_dofs(),
        1e3 * best[0],
        1e3 * cpu[0] / reps as f64,
        1e3 * best[1],
        1e3 * cpu[1] / reps as f64,
        1e6 * best[1] / n_tets as f64
    );
    println!("checksum R {rs:.12e} K {ks:.12e}");
}

//! The benchmark problem of the mechanics examples `assembly_bench` and `step_parts`: the Land
//! ellipsoid with `N_T N_U N_V` cells (default 4 x 16 x 24, the default LV scene's 9216 tets),
//! Usyk myocardium (tab:PassiveMech) with helix fibres, eq:Sa active tension at t = 0.25 s,
//! 1 kPa on the endocardium, the base fixed, and a smooth displacement (a few % strain).
use mechanics::active::{ActiveForm, ActiveParams};
use mechanics::laws::{Law, Usyk};
use mechanics::*;
use std::collections::BTreeMap;

pub struct LvBench {
    pub problem: MechanicsProblem,
    pub u: Vec<f64>,
    pub loads: Loads,
    pub n_tets: usize,
    /// calls per timed part (fourth argument, default 20)
    pub reps: usize,
}

/// The problem in `formulation`, its size and repetitions from `[N_T N_U N_V] [REPS]`.
pub fn lv_bench(formulation: Formulation) -> LvBench {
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
    let mesh = fem::generate::land_ellipsoid(nt, nu, nv, 60.0, -60.0).mesh;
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
        formulation,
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
    let mut problem = MechanicsProblem::new(mesh, cfg).expect("problem");
    problem.set_activation_times(vec![0.0; n_tets]).unwrap();
    let u = nodes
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
    LvBench {
        problem,
        u,
        loads,
        n_tets,
        reps,
    }
}

/// Weighted sums of a residual and of tangent values, to compare kernels for identical results.
pub fn checksum(v: &[f64], period: usize) -> f64 {
    v.iter()
        .enumerate()
        .map(|(i, x)| x * (1.0 + (i % period) as f64))
        .sum()
}

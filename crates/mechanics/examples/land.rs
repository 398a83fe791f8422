//! Run single Land benchmark cases: `cargo run --release -p mechanics --example land -- P LEVEL FORM [KAPPA_OVER_C] [STEPS]`
use mechanics::Formulation;
use mechanics::bench::land;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let problem: u8 = a[1].parse().unwrap();
    let level: usize = a[2].parse().unwrap();
    let f = if a[3] == "anp" {
        Formulation::AveragedNodalPressure
    } else {
        Formulation::P1
    };
    let k: f64 = a.get(4).map_or(1000.0, |s| s.parse().unwrap());
    let steps: usize = a.get(5).map_or(10, |s| s.parse().unwrap());
    // Newton options from the environment: LS=1 line search, LAG=n lagged GMRES products,
    // KRYLOV=0 (inexact symmetrized tangent), GROW=n, MAXIT=n
    let env = |k: &str, d: usize| std::env::var(k).map_or(d, |s| s.parse().unwrap());
    let newton = mechanics::NewtonOptions {
        line_search: env("LS", 0) == 1,
        lagged_krylov_max: env("LAG", 0),
        krylov: env("KRYLOV", 1) == 1,
        symmetrize_tangent: true,
        grow_below: env("GROW", 8),
        max_iter: env("MAXIT", 60),
        ..Default::default()
    };
    let o = if problem == 1 {
        match std::env::var("DIMS") {
            Ok(d) => {
                let v: Vec<usize> = d.split(',').map(|x| x.parse().unwrap()).collect();
                land::problem1_with(level, [v[0], v[1], v[2]], f, k, steps, newton)
            }
            Err(_) => land::problem1_with(level, land::beam_dims(level), f, k, steps, newton),
        }
    } else {
        let dims = match std::env::var("DIMS") {
            Ok(d) => {
                let v: Vec<usize> = d.split(',').map(|x| x.parse().unwrap()).collect();
                (v[0], v[1], v[2])
            }
            Err(_) if problem == 3 => land::problem3_dims(level),
            Err(_) => land::ellipsoid_dims(level),
        };
        land::ellipsoid_problem(problem, level, dims, f, k, steps)
    }
    .unwrap();
    if std::env::var("HIST").is_ok() {
        for h in &o.report.histories {
            println!(
                "{:?}",
                h.iter().map(|x| format!("{x:.2e}")).collect::<Vec<_>>()
            );
        }
    }
    for c in &o.report.cutbacks {
        println!("cutback {c}");
    }
    for r in &o.rows {
        println!(
            "P{} L{} tets {} {:?} {} = {:.4} mm",
            r.problem, r.level, r.n_tets, r.formulation, r.quantity, r.value_mm
        );
    }
    println!(
        "newton its {} halvings {} steps {} factorizations {} gmres {} lagged {} assembly {:.2}s factor+solve {:.2}s wall {:.2}s",
        o.report.iterations,
        o.report.halvings,
        o.report.load_steps,
        o.report.factorizations,
        o.report.krylov_iterations,
        o.report.lagged_solves,
        o.report.assembly_s,
        o.report.factor_s,
        o.wall_s
    );
}

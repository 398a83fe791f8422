//! First Newmark steps of the four-chamber solid: the control case's activation times
//! (`anatomy::case_activation`), inflation from the input geometry to the diastatic pressures,
//! then `STEPS` Newmark steps of `DT` from `T0` at fixed cavity pressures (no circulation),
//! printing per step the volumes, AVPD (mitral, tricuspid; relative to the start) and the cost
//! split. CSV on stdout.
//!
//!     cargo run --release -p heart --example beat -- [mesh.msh] [STEPS=3] [T0=0.16] [DT=0.001]
//!
//! Default: the `heart::dynamics` stepper (generalized-alpha rho_inf 0.5, lagged LDL^T + GMRES)
//! with the 4 x 4 dV/dp of each step; `MECHANICS=1`: `MechanicsProblem::newmark_step` (Newmark
//! 0.3 / 0.6; `LAG=N` sets its `lagged_krylov_max`).

use fem::clock::process_cpu_s;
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
    let mut cfg = BodyConfig {
        lesions: ablated.iter().any(|&b| b).then_some(ablated),
        ..Default::default()
    };
    if let Ok(l) = std::env::var("LAG") {
        cfg.newton.lagged_krylov_max = l.parse().unwrap();
    }
    let body = HeartBody::load(&path, &cfg).unwrap();
    let mut s = HeartSolid::new(body).unwrap();
    s.set_activation_times(t_a).unwrap();
    let p = heart::unload::diastatic_pressures(&s.body);
    // the inflated state is cached (raw f64 of u) in $BEAT_CACHE if set
    let cache = std::env::var("BEAT_CACHE").ok();
    let cached: Option<Vec<f64>> = cache.as_ref().and_then(|f| std::fs::read(f).ok()).map(|b| {
        b.chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect()
    });
    match cached.filter(|u| u.len() == s.problem.n_dofs()) {
        Some(u) => {
            let mut st = s.problem.save_state();
            st.u = u;
            st.loads.pressures = p.clone();
            s.problem.restore_state(&st);
            eprintln!("inflated state read from the cache");
        }
        None => {
            let w = Instant::now();
            let rep = s.inflate(&p, 4).unwrap();
            eprintln!(
                "inflation: {:.1} s, {} iterations, assembly {:.1} s, factor+solve {:.1} s",
                w.elapsed().as_secs_f64(),
                rep.iterations,
                rep.assembly_s,
                rep.factor_s
            );
            if let Some(f) = &cache {
                let b: Vec<u8> = s
                    .problem
                    .state()
                    .u
                    .iter()
                    .flat_map(|x| x.to_le_bytes())
                    .collect();
                std::fs::write(f, b).unwrap();
            }
        }
    }
    s.set_time(t0);
    let (m0, tr0) = s.annulus_displacement();
    println!(
        "step,t_s,V_LV_mL,V_RV_mL,V_LA_mL,V_RA_mL,AVPD_mitral_mm,AVPD_tricuspid_mm,iterations,factorizations,gmres_products,halvings,assembly_s,factor_solve_s,dvdp_s,wall_s,cpu_s"
    );
    if std::env::var("MECHANICS").is_ok() {
        mechanics_steps(&mut s, steps, dt, &p, m0, tr0);
        return;
    }
    // the crates/heart step solver (generalized-alpha, lagged LDL^T + GMRES), with the 4 x 4
    // dV/dp of every step (what the coupling master asks for)
    let mut st = s
        .stepper(heart::dynamics::StepOptions {
            alpha1: s.body.problem.dynamics.alpha1,
            ..Default::default()
        })
        .unwrap();
    let mut state = s.problem.save_state();
    let loads = mechanics::Loads {
        pressures: p.clone(),
        activation: mechanics::Activation::None,
    };
    state.loads = loads;
    for k in 0..steps {
        let w = Instant::now();
        let cpu0 = process_cpu_s();
        let c0 = st.counters;
        let mut l = state.loads.clone();
        l.activation = mechanics::Activation::Time(state.t + dt);
        match st.step(&s.problem, &state, dt, &l) {
            Ok(info) => {
                eprintln!(
                    "step {k}: |G| {:?}",
                    info.residuals
                        .iter()
                        .map(|r| format!("{r:.2e}"))
                        .collect::<Vec<_>>()
                );
                state = info.state;
                let t1 = Instant::now();
                let _c = st.dvolume_dpressure(&s.problem, &state).unwrap();
                let dvdp_s = t1.elapsed().as_secs_f64();
                let v = st.volumes(&s.problem, &state.u);
                s.problem.set_displacement(state.u.clone());
                let (m, tr) = s.annulus_displacement();
                let c = st.counters;
                println!(
                    "{k},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{},{},{},{},{:.2},{:.2},{:.2},{:.2},{:.2}",
                    state.t,
                    v[0] * 1e6,
                    v[1] * 1e6,
                    v[2] * 1e6,
                    v[3] * 1e6,
                    (m - m0) * 1e3,
                    (tr - tr0) * 1e3,
                    info.iterations,
                    c.factorizations - c0.factorizations,
                    c.gmres_products - c0.gmres_products,
                    c.halvings - c0.halvings,
                    c.assembly_s - c0.assembly_s,
                    c.factor_s + c.krylov_s - c0.factor_s - c0.krylov_s,
                    dvdp_s,
                    w.elapsed().as_secs_f64(),
                    process_cpu_s() - cpu0
                );
            }
            Err(e) => {
                eprintln!("step {k} failed (state kept): {e}");
                break;
            }
        }
    }
    eprintln!("{:?}", st.counters);
}

/// The same steps with `MechanicsProblem::newmark_step` (Newmark, full or lagged Newton: `LAG`).
fn mechanics_steps(s: &mut HeartSolid, steps: usize, dt: f64, p: &[f64], m0: f64, tr0: f64) {
    for k in 0..steps {
        let w = Instant::now();
        match s.step(dt, p) {
            Ok(r) => {
                let v = s.volumes();
                let (m, tr) = s.annulus_displacement();
                println!(
                    "{k},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{},{},{},0,{:.2},{:.2},0,{:.2},0",
                    s.problem.state().t,
                    v[0] * 1e6,
                    v[1] * 1e6,
                    v[2] * 1e6,
                    v[3] * 1e6,
                    (m - m0) * 1e3,
                    (tr - tr0) * 1e3,
                    r.iterations,
                    r.factorizations,
                    r.krylov_iterations,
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

//! Cost of the four-chamber step solver without the master: the scene's body (activation,
//! contact, generalized-alpha, Rayleigh alpha2; no unloading, to start fast) inflated to LV, RV,
//! LA, RA 8/4/8/4 mmHg, then STEPS steps of H s from t = 0 (atrial systole) as the coupling
//! master drives them: a first try at pressures off by a little, its N x N dV/dp, a second try
//! at the "converged" pressures (a ramp), accepted. Prints the step solver's counters and the
//! wall / CPU (user + sys) time of the tries and of the dV/dp requests, and the last volumes
//! (for comparing variants of the solver: they must agree to the Newton tolerance).
//!
//!     cargo run --release -p fmu-heart3d --example fourchamber_steps -- [SCENE] [STEPS=10] [H=0.004]
//!
//! `CACHE=file`: the inflated displacement is read from (or written to) that file. Solver
//! variants for A/B runs: `DVDP_RTOL=x`,
//! `LAG=n` (`StepOptions::lag_max`), `SEQ=1` (faer's sequential kernels).

use fem::clock::process_cpu_s;
use heart3d::scene::HeartScene;
use mechanics::{Activation, Loads};
use std::path::Path;
use std::time::Instant;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let scene = a.get(1).cloned().unwrap_or_else(|| {
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../models/scenes/four-chamber-coarse.toml"
        )
        .into()
    });
    let steps: usize = a.get(2).map_or(10, |s| s.parse().unwrap());
    let h: f64 = a.get(3).map_or(0.004, |s| s.parse().unwrap());
    let sc = HeartScene::load(Path::new(&scene)).unwrap();
    let mut spec = *sc.body.expect("a four-chamber scene");
    spec.unloading = false;
    spec.output = None;
    spec.vtu_interval = 0.0;
    let (w0, c0) = (Instant::now(), process_cpu_s());
    let mut fc = heart3d::fourchamber::FourChamber::new(spec).unwrap();
    let env = |k: &str| std::env::var(k).ok();
    if let Some(v) = env("DVDP_RTOL") {
        fc.stepper.opts.dvdp_rtol = v.parse().unwrap();
    }
    if let Some(v) = env("LAG") {
        fc.stepper.opts.lag_max = v.parse().unwrap();
    }
    if env("SEQ").is_some() {
        faer::set_global_parallelism(faer::Par::Seq);
    }
    eprintln!("{:?}", fc.stepper.opts);
    let p0 = [8.0, 4.0, 8.0, 4.0];
    let mmhg = heart::MMHG;
    let cache = std::env::var("CACHE").ok();
    let cached: Option<Vec<f64>> = cache.as_ref().and_then(|f| std::fs::read(f).ok()).map(|b| {
        b.chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect()
    });
    let mut state = match cached.filter(|u| u.len() == fc.solid.problem.n_dofs()) {
        Some(u) => {
            let mut st = fc.solid.problem.save_state();
            st.u = u;
            st.t = 0.0;
            st.loads = Loads {
                pressures: p0.iter().map(|p| p * mmhg).collect(),
                activation: Activation::Time(0.0),
            };
            st
        }
        None => {
            let (st, _, _) = fc.initial_state(&p0, 0.0).unwrap();
            if let Some(f) = &cache {
                let b: Vec<u8> = st.u.iter().flat_map(|x| x.to_le_bytes()).collect();
                std::fs::write(f, b).unwrap();
            }
            st
        }
    };
    eprintln!(
        "set-up + inflation: {:.1} s wall, {:.1} s CPU; {} dofs, pattern nnz {}",
        w0.elapsed().as_secs_f64(),
        process_cpu_s() - c0,
        fc.solid.problem.n_dofs(),
        fc.solid.problem.pattern().nnz()
    );
    let rate = [10.0, 5.0, 15.0, 5.0]; // mmHg/s
    let off = [0.05, -0.03, 0.04, -0.02]; // mmHg: the first try's error
    let (mut try_w, mut try_c, mut dv_w, mut dv_c) = (0.0, 0.0, 0.0, 0.0);
    let c_start = fc.stepper.counters;
    let mut v = vec![];
    let mut dvdp = vec![];
    for k in 0..steps {
        let t = (k + 1) as f64 * h;
        let p: Vec<f64> = (0..4).map(|i| p0[i] + rate[i] * t).collect();
        let p1: Vec<f64> = (0..4).map(|i| p[i] + off[i]).collect();
        let (w, c) = (Instant::now(), process_cpu_s());
        let (s1, _) = fc.step(&state, h, &p1).unwrap();
        try_w += w.elapsed().as_secs_f64();
        try_c += process_cpu_s() - c;
        let (w, c) = (Instant::now(), process_cpu_s());
        dvdp = fc.dvdp(&s1).unwrap();
        dv_w += w.elapsed().as_secs_f64();
        dv_c += process_cpu_s() - c;
        let (w, c) = (Instant::now(), process_cpu_s());
        let (s2, v2) = fc.step(&state, h, &p).unwrap();
        try_w += w.elapsed().as_secs_f64();
        try_c += process_cpu_s() - c;
        state = s2;
        v = v2;
    }
    let c = fc.stepper.counters;
    println!("steps {steps} of {h} s (2 tries + 1 dV/dp each)");
    println!("tries: {try_w:.2} s wall, {try_c:.2} s CPU");
    println!("dV/dp: {dv_w:.2} s wall, {dv_c:.2} s CPU");
    println!(
        "counters: solves {}, iterations {}, assemblies {}, residuals {}, factorizations {}, gmres products {}, block solves {}, halvings {}",
        c.solves - c_start.solves,
        c.iterations - c_start.iterations,
        c.assemblies - c_start.assemblies,
        c.residuals - c_start.residuals,
        c.factorizations - c_start.factorizations,
        c.gmres_products - c_start.gmres_products,
        c.block_solves - c_start.block_solves,
        c.halvings - c_start.halvings
    );
    println!(
        "wall split: assembly {:.2} s, factorization {:.2} s, krylov {:.2} s",
        c.assembly_s - c_start.assembly_s,
        c.factor_s - c_start.factor_s,
        c.krylov_s - c_start.krylov_s
    );
    println!("last V (mL): {v:.9?}");
    println!("last dV/dp (mL/mmHg): {dvdp:.9?}");
}

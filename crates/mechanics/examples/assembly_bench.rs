//! Cost of the P1 element assembly on an LV-sized mesh: `assembly_bench [N_T N_U N_V] [REPS]`.
//! The Land ellipsoid with 4 x 16 x 24 cells (9216 tets, the default LV scene's count), Usyk
//! myocardium (tab:PassiveMech) with helix fibres, eq:Sa active tension at t = 0.25 s, 1 kPa on
//! the endocardium, a smooth displacement (a few % strain). Times `MechanicsProblem::residual`
//! and `tangent_raw` (wall and CPU per call; RAYON_NUM_THREADS picks the threads) and prints
//! checksums of R and K so that kernels can be compared for identical results.
use fem::clock::process_cpu_s;
use mechanics::*;
use std::time::Instant;
#[path = "support/lv_bench.rs"]
mod lv_bench;
use lv_bench::{LvBench, checksum, lv_bench};

fn main() {
    let LvBench {
        problem: p,
        u,
        loads,
        n_tets,
        reps,
    } = lv_bench(Formulation::P1);
    let mut best = [f64::INFINITY; 2];
    let mut cpu = [0.0; 2];
    let (mut rs, mut ks) = (0.0, 0.0);
    for _ in 0..reps {
        let (t, c) = (Instant::now(), process_cpu_s());
        let r = p.residual(&u, &loads).unwrap();
        best[0] = best[0].min(t.elapsed().as_secs_f64());
        cpu[0] += process_cpu_s() - c;
        rs = checksum(&r, 7);
        let (t, c) = (Instant::now(), process_cpu_s());
        let (_, k) = p.tangent_raw(&u, &loads).unwrap();
        best[1] = best[1].min(t.elapsed().as_secs_f64());
        cpu[1] += process_cpu_s() - c;
        ks = checksum(&k, 11);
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

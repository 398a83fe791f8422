//! Cost of the parts of one step of the heart's step solver (`heart::dynamics`) on the default LV
//! scene's mesh size in the ANP formulation: `step_parts [N_T N_U N_V] [REPS]`. The Land ellipsoid
//! with 4 x 16 x 24 cells, Usyk myocardium with helix fibres, eq:Sa at t = 0.25 s, 1 kPa on the
//! endocardium, a smooth displacement; K_G = (1 - af) K + c0 M as in a 2 ms generalized-alpha step.
//! Times (wall min and CPU mean per call; RAYON_NUM_THREADS picks the threads): the residual, the
//! residual + tangent, one LDL^T factorization of the symmetric part, one triangular solve with
//! faer's global parallelism and with `Par::Seq`, one product K_G x. Checksums compare kernels.
use fem::clock::process_cpu_s;
use fem::solver::Ldlt;
use mechanics::*;
use std::time::Instant;
#[path = "support/lv_bench.rs"]
mod lv_bench;
use lv_bench::{LvBench, checksum, lv_bench};

fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, f64, T) {
    let mut best = f64::INFINITY;
    let c = process_cpu_s();
    let mut out = None;
    for _ in 0..reps {
        let t = Instant::now();
        out = Some(f());
        best = best.min(t.elapsed().as_secs_f64());
    }
    (
        1e3 * best,
        1e3 * (process_cpu_s() - c) / reps as f64,
        out.unwrap(),
    )
}

fn main() {
    let stale: f64 = std::env::var("STALE").map_or(0.995, |s| s.parse().unwrap());
    let LvBench {
        problem: mut p,
        u,
        loads,
        n_tets,
        reps,
    } = lv_bench(Formulation::AveragedNodalPressure);
    let (rw, rc, r) = time(reps, || p.residual(&u, &loads).unwrap());
    let (kw, kc, (_, k)) = time(reps, || p.tangent_raw(&u, &loads).unwrap());
    let (rs, ks) = (checksum(&r, 7), checksum(&k, 11));
    // K_G of a generalized-alpha step (rho_inf 0.5: af 1/3, am 0, beta 4/9), h = 2 ms
    let (af, beta, h) = (1.0 / 3.0, 4.0 / 9.0, 2e-3);
    let cm = 1.0 / (beta * h * h) * (1.0 + (1.0 - af) * 500.0 * (5.0 / 6.0) * h);
    let mass = p.mass_matrix().to_vec();
    let pat = p.pattern().clone();
    let mut kg: Vec<f64> = k
        .iter()
        .zip(&mass)
        .map(|(k, m)| (1.0 - af) * k + cm * m)
        .collect();
    fem::solver::apply_dirichlet(&pat, &mut kg, None, p.fixed(), None);
    let ts = pat.transpose_slots();
    let sym: Vec<f64> = kg
        .iter()
        .zip(&ts)
        .map(|(v, &t)| 0.5 * (v + kg[t]))
        .collect();
    let mut ldlt = Ldlt::new(&pat).unwrap();
    let (fw, fc, _) = time(reps.min(5), || ldlt.factor(&sym).unwrap());
    let n = pat.n_dofs;
    let b: Vec<f64> = (0..n).map(|i| ((i * 7919) % 101) as f64 - 50.0).collect();
    let (sw, sc, x1) = time(reps, || {
        let mut x = b.clone();
        ldlt.solve_in_place(&mut x).unwrap();
        x
    });
    let par = faer::get_global_parallelism();
    faer::set_global_parallelism(faer::Par::Seq);
    let (qw, qc, x2) = time(reps, || {
        let mut x = b.clone();
        ldlt.solve_in_place(&mut x).unwrap();
        x
    });
    faer::set_global_parallelism(par);
    let dx = x1
        .iter()
        .zip(&x2)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let (mw, mc, _) = time(reps, || {
        let mut y = vec![0.0; n];
        pat.mul_vec(&kg, &b, &mut y);
        y
    });
    // single-precision factor of the same matrix (a preconditioner only)
    let sym32: Vec<f32> = sym.iter().map(|&v| v as f32).collect();
    let (f32w, f32c, (sym_c, vals32)) = time(reps.min(5), || factor32(&pat, &sym32));
    let (s32w, s32c, x3) = time(reps, || solve32(&sym_c, &vals32, &b));
    let rel32 = x3
        .iter()
        .zip(&x1)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt()
        / x1.iter().map(|a| a * a).sum::<f64>().sqrt();
    // GMRES products to 1e-8 |b| on K_G with the f64 and f32 factors, fresh and of a K_G at 0.95 u
    let gm = |m: &dyn Fn(&mut [f64])| {
        mechanics::krylov::gmres(
            &b,
            1e-8 * b.iter().map(|x| x * x).sum::<f64>().sqrt(),
            200,
            50,
            |x, y| pat.mul_vec(&kg, x, y),
            |v| {
                m(v);
                Ok::<(), ()>(())
            },
        )
        .unwrap()
        .1
        .iterations
    };
    let g64 = gm(&|v| ldlt.solve_in_place(v).unwrap());
    let g32 = gm(&|v| {
        let x = solve32(&sym_c, &vals32, v);
        v.copy_from_slice(&x)
    });
    let u2: Vec<f64> = u.iter().map(|x| stale * x).collect();
    let loads2 = Loads {
        pressures: vec![1000.0 + 2e3 * (1.0 - stale)],
        activation: Activation::Time(0.25 + 0.2 * (1.0 - stale)),
    };
    let (_, k2) = p.tangent_raw(&u2, &loads2).unwrap();
    let mut kg2: Vec<f64> = k2
        .iter()
        .zip(&mass)
        .map(|(k, m)| (1.0 - af) * k + cm * m)
        .collect();
    fem::solver::apply_dirichlet(&pat, &mut kg2, None, p.fixed(), None);
    let sym2: Vec<f64> = kg2
        .iter()
        .zip(&ts)
        .map(|(v, &t)| 0.5 * (v + kg2[t]))
        .collect();
    let mut ldlt2 = Ldlt::new(&pat).unwrap();
    ldlt2.factor(&sym2).unwrap();
    let sym2_32: Vec<f32> = sym2.iter().map(|&v| v as f32).collect();
    let (c2, v2) = factor32(&pat, &sym2_32);
    let s64 = gm(&|v| ldlt2.solve_in_place(v).unwrap());
    let s32 = gm(&|v| {
        let x = solve32(&c2, &v2, v);
        v.copy_from_slice(&x)
    });
    println!(
        "{n_tets} tets, {n} system dofs, nnz {}, factor entries {}, {} threads, {reps} reps (ms: wall min / CPU mean)",
        pat.nnz(),
        ldlt.factor_len(),
        rayon::current_num_threads()
    );
    println!("residual        {rw:8.2} / {rc:8.2}");
    println!("residual+tangent{kw:8.2} / {kc:8.2}");
    println!("LDL^T factor    {fw:8.2} / {fc:8.2}");
    println!("solve ({par:?})  {sw:8.2} / {sc:8.2}");
    println!("solve (Seq)     {qw:8.2} / {qc:8.2}   max |x_par - x_seq| {dx:.2e}");
    println!("LDL^T f32 factor{f32w:8.2} / {f32c:8.2}");
    println!("solve f32 (Seq) {s32w:8.2} / {s32c:8.2}   |x32 - x64| / |x64| {rel32:.2e}");
    println!(
        "GMRES products to 1e-8: fresh f64 {g64}, f32 {g32}; stale (K_G at 0.95 u) f64 {s64}, f32 {s32}"
    );
    println!("K_G x           {mw:8.2} / {mc:8.2}");
    println!("checksum R {rs:.12e} K {ks:.12e}");
}

type Sym = faer::sparse::linalg::cholesky::SymbolicCholesky<usize>;

fn factor32(pat: &fem::pattern::Pattern, vals: &[f32]) -> (Sym, Vec<f32>) {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::sparse::linalg::cholesky::{SymmetricOrdering, factorize_symbolic_cholesky};
    let sym = factorize_symbolic_cholesky(
        pat.symbolic.as_ref(),
        faer::Side::Lower,
        SymmetricOrdering::Amd,
        Default::default(),
    )
    .unwrap();
    let mut l = vec![0f32; sym.len_val()];
    let a = faer::sparse::SparseColMatRef::new(pat.symbolic.as_ref(), vals);
    let mut buf = MemBuffer::new(
        sym.factorize_numeric_ldlt_scratch::<f32>(faer::Par::Seq, Default::default()),
    );
    sym.factorize_numeric_ldlt(
        &mut l,
        a,
        faer::Side::Lower,
        Default::default(),
        faer::Par::Seq,
        MemStack::new(&mut buf),
        Default::default(),
    )
    .unwrap();
    (sym, l)
}

fn solve32(sym: &Sym, l: &[f32], b: &[f64]) -> Vec<f64> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    let mut x: Vec<f32> = b.iter().map(|&v| v as f32).collect();
    let n = x.len();
    let mut buf = MemBuffer::new(sym.solve_in_place_scratch::<f32>(1, faer::Par::Seq));
    faer::sparse::linalg::cholesky::LdltRef::new(sym, l).solve_in_place_with_conj(
        faer::Conj::No,
        faer::MatMut::from_column_major_slice_mut(&mut x, n, 1),
        faer::Par::Seq,
        MemStack::new(&mut buf),
    );
    x.iter().map(|&v| v as f64).collect()
}

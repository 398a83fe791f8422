//! The four-chamber N x N dV/dp at the diastatic pressures against central differences of static
//! re-solves (dp = 0.1 mmHg per cavity, Newton rtol 1e-10): the check of `tests/cavities.rs` on
//! the real mesh (too slow for the suite: 9 static solves).
//!
//!     cargo run --release -p heart --example dvdp_fd -- [mesh.msh]

use heart::{BodyConfig, HeartBody, HeartSolid, MMHG};

fn main() {
    let path = std::env::args().nth(1).unwrap_or_else(|| {
        anatomy::meshes_dir()
            .join("heart_coarse.msh")
            .display()
            .to_string()
    });
    let mut cfg = BodyConfig::default();
    cfg.newton.rtol = 1e-10;
    let body = HeartBody::load(&path, &cfg).unwrap();
    let mut s = HeartSolid::new(body).unwrap();
    let p0 = heart::unload::diastatic_pressures(&s.body);
    s.inflate(&p0, 4).unwrap();
    let c = s.compliance().unwrap();
    let st = s.problem.save_state();
    let n = p0.len();
    let dp = 0.1 * MMHG;
    let mut fd = vec![vec![0.0; n]; n];
    for l in 0..n {
        let mut v = [vec![], vec![]];
        for (j, sg) in [1.0, -1.0].iter().enumerate() {
            s.problem.restore_state(&st);
            let mut p = p0.clone();
            p[l] += sg * dp;
            let r = s.inflate(&p, 1).unwrap();
            eprintln!("p_{l} {sg:+}: {} iterations", r.iterations);
            v[j] = s.volumes();
        }
        for k in 0..n {
            fd[k][l] = (v[0][k] - v[1][k]) / (2.0 * dp);
        }
    }
    let scale = c.iter().flatten().fold(0.0f64, |a, b| a.max(b.abs()));
    let mut err: f64 = 0.0;
    println!("k,l,exact_mL_per_mmHg,fd_mL_per_mmHg");
    for k in 0..n {
        for l in 0..n {
            err = err.max((c[k][l] - fd[k][l]).abs());
            println!(
                "{k},{l},{:.6e},{:.6e}",
                c[k][l] * 1e6 * MMHG,
                fd[k][l] * 1e6 * MMHG
            );
        }
    }
    println!("max |exact - fd| / max |entry| = {:.3e}", err / scale);
}

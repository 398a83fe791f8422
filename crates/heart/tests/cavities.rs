//! N cavities in one body: volumes and the exact N x N dV/dp of `HeartSolid`'s problem against
//! an analytic reference volume, an independent volume routine (`anatomy::quality`) and central
//! finite differences of static solves. The body is a small block with four cubic holes (one
//! hex cell each) so that the test runs in a second; the four-chamber mesh uses the same code
//! (its numbers are in docs/verification-fourchamber.md).

mod common;
use common::{H, problem};
use mechanics::{Activation, Loads, MechanicsProblem};

fn volumes(p: &MechanicsProblem) -> Vec<f64> {
    (0..4).map(|k| p.cavity_volume(k)).collect()
}

fn solve(p: &mut MechanicsProblem, pr: &[f64]) {
    let loads = Loads {
        pressures: pr.to_vec(),
        activation: Activation::None,
    };
    p.solve_static(&loads, 1).unwrap();
}

#[test]
fn volumes_match_the_holes_and_an_independent_routine() {
    let mut p = problem();
    for (k, v) in volumes(&p).iter().enumerate() {
        assert!(
            (v - H * H * H).abs() < 1e-12 * H * H * H,
            "hole {k}: {v:e} vs {:e}",
            H * H * H
        );
    }
    solve(&mut p, &[1e3, 2e3, 3e3, 4e3]);
    let u = p.state().u.clone();
    let x: Vec<[f64; 3]> = p
        .mesh
        .nodes
        .iter()
        .enumerate()
        .map(|(a, q)| [q[0] + u[3 * a], q[1] + u[3 * a + 1], q[2] + u[3 * a + 2]])
        .collect();
    for (k, v) in volumes(&p).iter().enumerate() {
        let tris = p.mesh.boundary_triangles(101 + k as i32).unwrap();
        let other = anatomy::quality::enclosed_volume(&x, &tris);
        assert!(
            (v - other).abs() < 1e-12 * v,
            "hole {k}: {v:e} vs {other:e}"
        );
        assert!(*v > H * H * H * 1.01, "inflated");
    }
}

#[test]
fn compliance_matrix_matches_finite_differences() {
    let mut p = problem();
    let p0 = [1e3, 2e3, 3e3, 4e3];
    solve(&mut p, &p0);
    let c = p.dvolume_dpressure().unwrap();
    let s0 = p.save_state();
    let dp = 5.0;
    let mut fd = vec![vec![0.0; 4]; 4];
    for l in 0..4 {
        let mut vv = [[0.0; 4]; 2];
        for (j, sgn) in [1.0, -1.0].iter().enumerate() {
            p.restore_state(&s0);
            let mut pr = p0;
            pr[l] += sgn * dp;
            solve(&mut p, &pr);
            vv[j].copy_from_slice(&volumes(&p));
        }
        for k in 0..4 {
            fd[k][l] = (vv[0][k] - vv[1][k]) / (2.0 * dp);
        }
    }
    let scale = c.iter().flatten().fold(0.0f64, |a, b| a.max(b.abs()));
    let off = c[0][1].abs().max(c[0][2].abs());
    eprintln!("dV/dp {c:?}\nFD {fd:?}");
    assert!(
        off > 1e-3 * scale,
        "neighbouring holes interact: {off:e} vs {scale:e}"
    );
    for k in 0..4 {
        for l in 0..4 {
            assert!(
                (c[k][l] - fd[k][l]).abs() < 1e-5 * scale,
                "({k},{l}): {:e} vs {:e}",
                c[k][l],
                fd[k][l]
            );
        }
        assert!(c[k][k] > 0.0);
    }
}

//! Right-preconditioned restarted GMRES (Saad & Schultz 1986; Saad, Iterative Methods, alg. 9.5)
//! for the Newton systems K du = b whose tangent K is non-symmetric (follower pressure on a surface
//! with free edges) or has changed since the factorization that preconditions it.
//!
//! Solves A M^{-1} y = b, x = M^{-1} y, minimizing |b - A x| over the Krylov space of A M^{-1}
//! (modified Gram-Schmidt Arnoldi, Givens rotations). With M the LDL^T of the symmetric part of K,
//! or a factorization of a nearby tangent, a few iterations give the exact Newton step, so Newton
//! keeps its quadratic rate without the general LU.

/// Outcome of one GMRES solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GmresOutcome {
    /// matrix-vector products (= preconditioner solves)
    pub iterations: usize,
    /// |b - A x| at exit
    pub residual: f64,
    pub converged: bool,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Solve A x = b from x = 0 until |b - A x| <= tol (absolute), at most `max_iter` products,
/// restarting every `restart`. `apply_a(x, y)` sets y = A x; `apply_m(v)` replaces v by M^{-1} v
/// (an error there aborts the solve). The one-column case of [`gmres_block`] (same arithmetic).
pub fn gmres<E>(
    b: &[f64],
    tol: f64,
    max_iter: usize,
    restart: usize,
    mut apply_a: impl FnMut(&[f64], &mut [f64]),
    mut apply_m: impl FnMut(&mut [f64]) -> Result<(), E>,
) -> Result<(Vec<f64>, GmresOutcome), E> {
    let mut out = gmres_block(
        &[b],
        &[tol],
        max_iter,
        restart,
        |x, y, _| apply_a(x, y),
        |v, _| apply_m(v),
    )?;
    Ok(out.pop().expect("one column"))
}

/// Restarted-GMRES state of one right-hand side.
struct Column<'a> {
    b: &'a [f64],
    tol: f64,
    x: Vec<f64>,
    r: Vec<f64>,
    beta: f64,
    its: usize,
    /// stopped for good: stagnation or a non-finite residual
    stopped: bool,
    // the current cycle: Arnoldi basis V, preconditioned basis Z, Hessenberg columns H (column j
    // has j + 2 entries), Givens rotations, rotated right-hand side g, its residual estimate
    v: Vec<Vec<f64>>,
    z: Vec<Vec<f64>>,
    h: Vec<Vec<f64>>,
    cs: Vec<f64>,
    sn: Vec<f64>,
    g: Vec<f64>,
    res: f64,
    /// still extending the basis in this cycle
    open: bool,
}

/// GMRES on several right-hand sides with the same A and M (e.g. the N columns of a compliance
/// du/dp_l = K^{-1} f_l): each column runs exactly the iteration of [`gmres`] (its own Krylov
/// space, restarts and stopping test), but the columns advance in lockstep so that every
/// preconditioner and matrix application serves all columns still running at once: a sparse
/// triangular solve with k right-hand sides reads the factor once, which costs far less than k
/// single solves. `apply_a(x, y, k)` sets y = A x for k columns stored one after the other
/// (column-major n x k); `apply_m(v, k)` replaces the n x k block v by M^{-1} v. Returns each
/// column's solution and outcome, in the order of `bs`.
pub fn gmres_block<E>(
    bs: &[&[f64]],
    tols: &[f64],
    max_iter: usize,
    restart: usize,
    mut apply_a: impl FnMut(&[f64], &mut [f64], usize),
    mut apply_m: impl FnMut(&mut [f64], usize) -> Result<(), E>,
) -> Result<Vec<(Vec<f64>, GmresOutcome)>, E> {
    assert_eq!(bs.len(), tols.len(), "one tolerance per right-hand side");
    let n = bs.first().map_or(0, |b| b.len());
    let m = restart.max(1);
    let mut cols: Vec<Column> = bs
        .iter()
        .zip(tols)
        .map(|(b, &tol)| {
            assert_eq!(b.len(), n, "right-hand sides of one length");
            Column {
                b,
                tol,
                x: vec![0.0; n],
                r: b.to_vec(),
                beta: dot(b, b).sqrt(),
                its: 0,
                stopped: false,
                v: vec![],
                z: vec![],
                h: vec![],
                cs: vec![],
                sn: vec![],
                g: vec![],
                res: 0.0,
                open: false,
            }
        })
        .collect();
    let mut block = Vec::new();
    let mut wblock = Vec::new();
    loop {
        // the columns that start a (new) cycle
        let cycle: Vec<usize> = (0..cols.len())
            .filter(|&c| {
                let s = &cols[c];
                !s.stopped && s.beta > s.tol && s.its < max_iter
            })
            .collect();
        if cycle.is_empty() {
            break;
        }
        for &c in &cycle {
            let s = &mut cols[c];
            s.v = vec![s.r.iter().map(|x| x / s.beta).collect()];
            s.z = Vec::with_capacity(m);
            s.h = Vec::with_capacity(m);
            s.cs = Vec::with_capacity(m);
            s.sn = Vec::with_capacity(m);
            s.g = vec![s.beta];
            s.res = s.beta;
            s.open = true;
        }
        for j in 0..m {
            let run: Vec<usize> = cycle
                .iter()
                .copied()
                .filter(|&c| {
                    let s = &mut cols[c];
                    if s.open && (s.its >= max_iter || s.res <= s.tol) {
                        s.open = false;
                    }
                    s.open
                })
                .collect();
            if run.is_empty() {
                break;
            }
            let k = run.len();
            block.clear();
            for &c in &run {
                block.extend_from_slice(&cols[c].v[j]);
            }
            apply_m(&mut block, k)?;
            wblock.clear();
            wblock.resize(n * k, 0.0);
            apply_a(&block, &mut wblock, k);
            for (q, &c) in run.iter().enumerate() {
                let s = &mut cols[c];
                let zj = block[q * n..(q + 1) * n].to_vec();
                let mut w = wblock[q * n..(q + 1) * n].to_vec();
                s.its += 1;
                let mut hj = vec![0.0; j + 2];
                for (i, vi) in s.v.iter().enumerate() {
                    hj[i] = dot(&w, vi);
                    w.iter_mut().zip(vi).for_each(|(a, b)| *a -= hj[i] * b);
                }
                hj[j + 1] = dot(&w, &w).sqrt();
                for i in 0..j {
                    let t = s.cs[i] * hj[i] + s.sn[i] * hj[i + 1];
                    hj[i + 1] = -s.sn[i] * hj[i] + s.cs[i] * hj[i + 1];
                    hj[i] = t;
                }
                let d = (hj[j] * hj[j] + hj[j + 1] * hj[j + 1]).sqrt();
                let (cj, sj) = if d == 0.0 {
                    (1.0, 0.0)
                } else {
                    (hj[j] / d, hj[j + 1] / d)
                };
                let wn = hj[j + 1];
                hj[j] = d;
                hj[j + 1] = 0.0;
                s.cs.push(cj);
                s.sn.push(sj);
                let gj = s.g[j];
                s.g.push(-sj * gj);
                s.g[j] *= cj;
                s.res = s.g[j + 1].abs();
                s.h.push(hj);
                s.z.push(zj);
                if wn == 0.0 || !s.res.is_finite() {
                    // happy breakdown (exact solution in the space) or a broken preconditioner
                    s.open = false;
                } else {
                    s.v.push(w.iter().map(|x| x / wn).collect());
                }
            }
        }
        // back substitution H y = g, x += Z y; then the true residuals of the cycle's columns
        for &c in &cycle {
            let s = &mut cols[c];
            let k = s.h.len();
            let mut y = vec![0.0; k];
            for i in (0..k).rev() {
                let mut t = s.g[i];
                for l in i + 1..k {
                    t -= s.h[l][i] * y[l];
                }
                y[i] = t / s.h[i][i];
            }
            for (zi, yi) in s.z.iter().zip(&y) {
                s.x.iter_mut().zip(zi).for_each(|(a, b)| *a += yi * b);
            }
        }
        block.clear();
        for &c in &cycle {
            block.extend_from_slice(&cols[c].x);
        }
        wblock.clear();
        wblock.resize(n * cycle.len(), 0.0);
        apply_a(&block, &mut wblock, cycle.len());
        for (q, &c) in cycle.iter().enumerate() {
            let s = &mut cols[c];
            let ax = &wblock[q * n..(q + 1) * n];
            s.r.iter_mut()
                .zip(s.b.iter().zip(ax))
                .for_each(|(ri, (bi, ai))| *ri = bi - ai);
            let nb = dot(&s.r, &s.r).sqrt();
            if !nb.is_finite() || s.h.is_empty() || nb >= s.beta {
                s.stopped = true; // no progress (stagnation) or non-finite: give up
            }
            s.beta = nb;
            s.v = vec![];
            s.z = vec![];
        }
    }
    Ok(cols
        .into_iter()
        .map(|s| {
            let converged = s.beta <= s.tol && s.beta.is_finite();
            (
                s.x,
                GmresOutcome {
                    iterations: s.its,
                    residual: s.beta,
                    converged,
                },
            )
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A non-symmetric tridiagonal system, preconditioned by the inverse of its symmetric part's
    /// diagonal: GMRES reaches the direct solution (dense Gaussian elimination) to 1e-10, and with
    /// the exact inverse as preconditioner it takes one product.
    #[test]
    fn gmres_solves_nonsymmetric_system() {
        let n = 40;
        let a = nalgebra::DMatrix::<f64>::from_fn(n, n, |i, j| {
            if i == j {
                4.0 + (i as f64) * 0.1
            } else if j == i + 1 {
                -1.3
            } else if i == j + 1 {
                -0.7
            } else {
                0.0
            }
        });
        let b: Vec<f64> = (0..n).map(|i| ((i as f64) * 0.9).sin()).collect();
        let exact = a
            .clone()
            .lu()
            .solve(&nalgebra::DVector::from_vec(b.clone()))
            .unwrap();
        let mul = |x: &[f64], y: &mut [f64]| {
            let r = &a * nalgebra::DVector::from_column_slice(x);
            y.copy_from_slice(r.as_slice());
        };
        let (x, o) = gmres(&b, 1e-10, 200, 10, mul, |v: &mut [f64]| {
            for (i, vi) in v.iter_mut().enumerate() {
                *vi /= 4.0 + (i as f64) * 0.1;
            }
            Ok::<(), ()>(())
        })
        .unwrap();
        assert!(o.converged, "{o:?}");
        let err = x
            .iter()
            .zip(exact.iter())
            .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
        assert!(err < 1e-9, "{err:e}");
        let inv = a.clone().try_inverse().unwrap();
        let (x1, o1) = gmres(&b, 1e-10, 200, 10, mul, |v: &mut [f64]| {
            let r = &inv * nalgebra::DVector::from_column_slice(v);
            v.copy_from_slice(r.as_slice());
            Ok::<(), ()>(())
        })
        .unwrap();
        assert_eq!(o1.iterations, 1, "{o1:?}");
        assert!(
            x1.iter()
                .zip(exact.iter())
                .all(|(p, q)| (p - q).abs() < 1e-9)
        );
    }
    /// gmres_block gives each column exactly gmres's result (solution bits, iterations), though
    /// the columns converge after different numbers of products and share each application.
    #[test]
    fn gmres_block_is_gmres_per_column() {
        let n = 30;
        let a = nalgebra::DMatrix::<f64>::from_fn(n, n, |i, j| {
            if i == j {
                3.0 + (i as f64) * 0.2
            } else if j == i + 1 {
                -1.1
            } else if i == j + 1 {
                -0.6
            } else if j == i + 3 {
                0.3
            } else {
                0.0
            }
        });
        let bs: Vec<Vec<f64>> = (0..3)
            .map(|c| {
                (0..n)
                    .map(|i| ((i * (c + 2)) as f64 * 0.7).cos() + if c == 2 { 1e3 } else { 0.0 })
                    .collect()
            })
            .collect();
        let tols = [1e-10, 1e-6, 1e-9];
        let diag = |v: &mut [f64]| {
            for (i, vi) in v.iter_mut().enumerate() {
                *vi /= 3.0 + ((i % n) as f64) * 0.2;
            }
        };
        let mul1 = |x: &[f64], y: &mut [f64]| {
            let r = &a * nalgebra::DVector::from_column_slice(x);
            y.copy_from_slice(r.as_slice());
        };
        let mut calls = 0;
        let refs: Vec<&[f64]> = bs.iter().map(|b| b.as_slice()).collect();
        let out = gmres_block(
            &refs,
            &tols,
            200,
            7,
            |x, y, k| {
                for c in 0..k {
                    mul1(&x[c * n..(c + 1) * n], &mut y[c * n..(c + 1) * n]);
                }
            },
            |v, _| {
                calls += 1;
                diag(v);
                Ok::<(), ()>(())
            },
        )
        .unwrap();
        let (mut most, mut sum) = (0, 0);
        for ((b, &tol), (x, o)) in bs.iter().zip(&tols).zip(&out) {
            let (x1, o1) = gmres(b, tol, 200, 7, mul1, |v: &mut [f64]| {
                diag(v);
                Ok::<(), ()>(())
            })
            .unwrap();
            assert!(o.converged, "{o:?}");
            assert_eq!(o, &o1);
            assert_eq!(x, &x1);
            most = most.max(o.iterations);
            sum += o.iterations;
        }
        assert!(out[0].1.iterations != out[1].1.iterations);
        // the columns share the applications
        assert!(most <= calls && calls < sum, "{calls} {most} {sum}");
    }
}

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
/// (an error there aborts the solve).
pub fn gmres<E>(
    b: &[f64],
    tol: f64,
    max_iter: usize,
    restart: usize,
    mut apply_a: impl FnMut(&[f64], &mut [f64]),
    mut apply_m: impl FnMut(&mut [f64]) -> Result<(), E>,
) -> Result<(Vec<f64>, GmresOutcome), E> {
    let n = b.len();
    let m = restart.max(1);
    let mut x = vec![0.0; n];
    let mut r = b.to_vec();
    let mut beta = dot(&r, &r).sqrt();
    let mut its = 0;
    let mut ax = vec![0.0; n];
    while beta > tol && its < max_iter {
        // Arnoldi basis V (m+1 vectors), Hessenberg H (column j has j+2 entries), rotations
        let mut v: Vec<Vec<f64>> = vec![r.iter().map(|x| x / beta).collect()];
        let mut z: Vec<Vec<f64>> = Vec::with_capacity(m);
        let mut h: Vec<Vec<f64>> = Vec::with_capacity(m);
        let (mut cs, mut sn): (Vec<f64>, Vec<f64>) = (Vec::with_capacity(m), Vec::with_capacity(m));
        let mut g = vec![beta];
        let mut res = beta;
        for j in 0..m {
            if its >= max_iter || res <= tol {
                break;
            }
            let mut zj = v[j].clone();
            apply_m(&mut zj)?;
            let mut w = vec![0.0; n];
            apply_a(&zj, &mut w);
            its += 1;
            let mut hj = vec![0.0; j + 2];
            for (i, vi) in v.iter().enumerate() {
                hj[i] = dot(&w, vi);
                w.iter_mut().zip(vi).for_each(|(a, b)| *a -= hj[i] * b);
            }
            hj[j + 1] = dot(&w, &w).sqrt();
            for i in 0..j {
                let t = cs[i] * hj[i] + sn[i] * hj[i + 1];
                hj[i + 1] = -sn[i] * hj[i] + cs[i] * hj[i + 1];
                hj[i] = t;
            }
            let d = (hj[j] * hj[j] + hj[j + 1] * hj[j + 1]).sqrt();
            let (c, s) = if d == 0.0 {
                (1.0, 0.0)
            } else {
                (hj[j] / d, hj[j + 1] / d)
            };
            let wn = hj[j + 1];
            hj[j] = d;
            hj[j + 1] = 0.0;
            cs.push(c);
            sn.push(s);
            g.push(-s * g[j]);
            g[j] *= c;
            res = g[j + 1].abs();
            h.push(hj);
            z.push(zj);
            if wn == 0.0 || !res.is_finite() {
                break; // happy breakdown (exact solution in the space) or a broken preconditioner
            }
            v.push(w.iter().map(|x| x / wn).collect());
        }
        // back substitution H y = g, x += Z y
        let k = h.len();
        let mut y = vec![0.0; k];
        for i in (0..k).rev() {
            let mut s = g[i];
            for l in i + 1..k {
                s -= h[l][i] * y[l];
            }
            y[i] = s / h[i][i];
        }
        for (zi, yi) in z.iter().zip(&y) {
            x.iter_mut().zip(zi).for_each(|(a, b)| *a += yi * b);
        }
        // true residual (restart vector and exit check)
        apply_a(&x, &mut ax);
        r.iter_mut()
            .zip(b.iter().zip(&ax))
            .for_each(|(ri, (bi, ai))| *ri = bi - ai);
        let nb = dot(&r, &r).sqrt();
        if !nb.is_finite() || (k == 0) || nb >= beta {
            beta = nb;
            break; // no progress (stagnation) or non-finite: give up
        }
        beta = nb;
    }
    let converged = beta <= tol && beta.is_finite();
    Ok((
        x,
        GmresOutcome {
            iterations: its,
            residual: beta,
            converged,
        },
    ))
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
}

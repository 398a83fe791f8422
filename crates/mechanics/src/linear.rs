//! The linear solves of the Newton methods of [`crate::problem::MechanicsProblem`] (P1, ANP) and
//! [`crate::p2::P2Problem`]: K du = -R with K the consistent tangent on a fixed pattern.
//!
//! * K symmetric to 1e-12 of its largest entry: LDL^T (supernodal, symbolic part done once);
//! * else (follower pressure on open surfaces) LDL^T of (K + K^T)/2 preconditioning GMRES on K, so
//!   Newton stays exact at LDL^T cost; the general LU when that fails;
//! * the factorization is held between calls, so a later tangent can be solved by GMRES
//!   preconditioned by it (lagged; a fresh factorization only when GMRES needs too many products).

use crate::krylov::{self, GmresOutcome};
use crate::problem::{Error, Report};
use fem::pattern::Pattern;
use fem::solver::{Ldlt, SparseLu};

pub(crate) struct TangentSolver {
    ldlt: Ldlt,
    /// general LU, built on first need
    lu: Option<SparseLu>,
    /// for each stored entry, the position of its transpose (symmetry check, symmetric part)
    transpose_slot: Vec<usize>,
    /// which solver holds the current factorization
    lu_active: bool,
    /// a factorization is held at all (possibly of another state)
    pub held: bool,
    /// the held factorization is of the symmetric part of a non-symmetric tangent
    pub symmetrized: bool,
}

impl TangentSolver {
    pub fn new(pattern: &Pattern) -> Result<Self, Error> {
        let transpose_slot = pattern.transpose_slots();
        Ok(Self {
            ldlt: Ldlt::new(pattern)?,
            lu: None,
            transpose_slot,
            lu_active: false,
            held: false,
            symmetrized: false,
        })
    }

    /// Factor K (values `kv` on `pattern`): LDL^T when it is symmetric (to round-off) and
    /// factorizable without pivoting, the general LU otherwise. With `allow_sym`, a non-symmetric
    /// K is replaced by its symmetric part (K + K^T)/2 and factored by LDL^T (LU if that fails).
    pub fn factor(&mut self, pattern: &Pattern, kv: &[f64], allow_sym: bool) -> Result<(), Error> {
        let vmax = kv.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        let asym = kv
            .iter()
            .zip(&self.transpose_slot)
            .fold(0.0f64, |a, (v, &t)| a.max((v - kv[t]).abs()));
        self.held = false;
        self.symmetrized = false;
        if asym <= 1e-12 * vmax && self.ldlt.factor(kv).is_ok() {
            self.lu_active = false;
            self.held = true;
            return Ok(());
        }
        if allow_sym {
            let sym: Vec<f64> = kv
                .iter()
                .zip(&self.transpose_slot)
                .map(|(v, &t)| 0.5 * (v + kv[t]))
                .collect();
            if self.ldlt.factor(&sym).is_ok() {
                self.lu_active = false;
                self.held = true;
                self.symmetrized = true;
                return Ok(());
            }
        }
        self.factor_lu(pattern, kv)
    }

    pub fn factor_lu(&mut self, pattern: &Pattern, kv: &[f64]) -> Result<(), Error> {
        self.held = false;
        self.symmetrized = false;
        if self.lu.is_none() {
            self.lu = Some(SparseLu::new(pattern)?);
        }
        self.lu.as_mut().unwrap().factor(kv)?;
        self.lu_active = true;
        self.held = true;
        Ok(())
    }

    /// Solve with the held factorization, in place.
    pub fn solve(&self, rhs: &mut [f64]) -> Result<(), Error> {
        if self.lu_active {
            self.lu.as_ref().unwrap().solve_in_place(rhs)?;
        } else {
            self.ldlt.solve_in_place(rhs)?;
        }
        Ok(())
    }

    /// GMRES on K x = b preconditioned by the held factorization.
    fn gmres_held(
        &self,
        pattern: &Pattern,
        kv: &[f64],
        b: &[f64],
        tol: f64,
        max_iter: usize,
    ) -> Result<(Vec<f64>, GmresOutcome), Error> {
        krylov::gmres(
            b,
            tol,
            max_iter,
            max_iter.min(50),
            |x, y| pattern.mul_vec(kv, x, y),
            |v| self.solve(v),
        )
    }

    /// Newton step du with |K du + r| <= tol: GMRES preconditioned by the held factorization when
    /// `lag` > 0 and it converges within `lag` products; else a fresh factorization (exact LDL^T,
    /// with `allow_sym` that of the symmetric part, plus GMRES when `krylov`, or the LU).
    #[allow(clippy::too_many_arguments)]
    pub fn direction(
        &mut self,
        pattern: &Pattern,
        kv: &[f64],
        r: &[f64],
        tol: f64,
        lag: usize,
        allow_sym: bool,
        krylov: bool,
        rep: &mut Report,
    ) -> Result<Vec<f64>, Error> {
        let b: Vec<f64> = r.iter().map(|x| -x).collect();
        if lag > 0 && self.held {
            let (x, o) = self.gmres_held(pattern, kv, &b, tol, lag)?;
            rep.krylov_iterations += o.iterations;
            if o.converged {
                rep.lagged_solves += 1;
                return Ok(x);
            }
        }
        self.factor(pattern, kv, allow_sym)?;
        rep.factorizations += 1;
        if self.symmetrized && krylov {
            let (x, o) = self.gmres_held(pattern, kv, &b, tol, 100)?;
            rep.krylov_iterations += o.iterations;
            if o.converged {
                return Ok(x);
            }
            self.factor_lu(pattern, kv)?;
            rep.factorizations += 1;
        }
        let mut x = b;
        self.solve(&mut x)?;
        Ok(x)
    }
}

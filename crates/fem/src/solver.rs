//! Sparse direct solvers on a fixed [`Pattern`]: the symbolic factorization (ordering, elimination
//! tree, supernodes) is computed once per pattern; each `factor` call only redoes the numeric part
//! (faer `SymbolicLlt`/`Llt`, `SymbolicLu`/`Lu`, and the supernodal LDL^T of `SymbolicCholesky`).

use crate::pattern::Pattern;
use faer::linalg::solvers::Solve;
use faer::sparse::SparseColMatRef;
use faer::sparse::SymbolicSparseColMat;
use faer::sparse::linalg::solvers::{Llt, Lu, SymbolicLlt, SymbolicLu};
use faer::{MatMut, Side};

#[derive(Debug, thiserror::Error)]
pub enum SolverError {
    #[error("symbolic factorization failed: {0}")]
    Symbolic(String),
    #[error("numeric factorization failed (matrix not SPD / singular): {0}")]
    Numeric(String),
    #[error("value array has length {got}, pattern has {expected} entries")]
    Length { got: usize, expected: usize },
    #[error("solve before factor")]
    NotFactored,
}

/// Cholesky L L^T of an SPD matrix (reads the lower triangle).
pub struct Cholesky {
    pattern: SymbolicSparseColMat<usize>,
    symbolic: SymbolicLlt<usize>,
    numeric: Option<Llt<usize, f64>>,
}

impl Cholesky {
    pub fn new(pattern: &Pattern) -> Result<Self, SolverError> {
        let symbolic = SymbolicLlt::try_new(pattern.symbolic.as_ref(), Side::Lower)
            .map_err(|e| SolverError::Symbolic(format!("{e:?}")))?;
        Ok(Self {
            pattern: pattern.symbolic.clone(),
            symbolic,
            numeric: None,
        })
    }
    pub fn factor(&mut self, vals: &[f64]) -> Result<(), SolverError> {
        let nnz = self.pattern.row_idx().len();
        if vals.len() != nnz {
            return Err(SolverError::Length {
                got: vals.len(),
                expected: nnz,
            });
        }
        let a = SparseColMatRef::new(self.pattern.as_ref(), vals);
        self.numeric = Some(
            Llt::try_new_with_symbolic(self.symbolic.clone(), a, Side::Lower)
                .map_err(|e| SolverError::Numeric(format!("{e:?}")))?,
        );
        Ok(())
    }
    /// Overwrite `rhs` with A^{-1} rhs.
    pub fn solve_in_place(&self, rhs: &mut [f64]) -> Result<(), SolverError> {
        let f = self.numeric.as_ref().ok_or(SolverError::NotFactored)?;
        let n = rhs.len();
        f.solve_in_place(MatMut::from_column_major_slice_mut(rhs, n, 1));
        Ok(())
    }
}

/// LU with partial pivoting for general (e.g. non-symmetric follower-load) matrices.
pub struct SparseLu {
    pattern: SymbolicSparseColMat<usize>,
    symbolic: SymbolicLu<usize>,
    numeric: Option<Lu<usize, f64>>,
}

impl SparseLu {
    pub fn new(pattern: &Pattern) -> Result<Self, SolverError> {
        let symbolic = SymbolicLu::try_new(pattern.symbolic.as_ref())
            .map_err(|e| SolverError::Symbolic(format!("{e:?}")))?;
        Ok(Self {
            pattern: pattern.symbolic.clone(),
            symbolic,
            numeric: None,
        })
    }
    pub fn factor(&mut self, vals: &[f64]) -> Result<(), SolverError> {
        let nnz = self.pattern.row_idx().len();
        if vals.len() != nnz {
            return Err(SolverError::Length {
                got: vals.len(),
                expected: nnz,
            });
        }
        let a = SparseColMatRef::new(self.pattern.as_ref(), vals);
        self.numeric = Some(
            Lu::try_new_with_symbolic(self.symbolic.clone(), a)
                .map_err(|e| SolverError::Numeric(format!("{e:?}")))?,
        );
        Ok(())
    }
    /// Overwrite `rhs` with A^{-1} rhs.
    pub fn solve_in_place(&self, rhs: &mut [f64]) -> Result<(), SolverError> {
        self.solve_block_in_place(rhs, 1)
    }
    /// Overwrite the k right-hand sides in `rhs` (column-major n x k) with A^{-1} rhs.
    pub fn solve_block_in_place(&self, rhs: &mut [f64], k: usize) -> Result<(), SolverError> {
        let f = self.numeric.as_ref().ok_or(SolverError::NotFactored)?;
        let n = rhs.len() / k.max(1);
        f.solve_in_place(MatMut::from_column_major_slice_mut(rhs, n, k));
        if rhs.iter().any(|v| !v.is_finite()) {
            return Err(SolverError::Numeric(
                "non-finite solution (singular matrix)".into(),
            ));
        }
        Ok(())
    }
}

/// The numeric LDL^T of `a` on the symbolic factor into `out`, in `T`'s precision; a factor
/// with a non-finite entry is a breakdown (no pivoting), `what` qualifies its message.
fn numeric_ldlt<T: faer::traits::ComplexField + Copy + Into<f64>>(
    symbolic: &faer::sparse::linalg::cholesky::SymbolicCholesky<usize>,
    a: SparseColMatRef<'_, usize, T>,
    out: &mut [T],
    par: faer::Par,
    what: &str,
) -> Result<(), SolverError> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    let mut buf =
        MemBuffer::try_new(symbolic.factorize_numeric_ldlt_scratch::<T>(par, Default::default()))
            .map_err(|e| SolverError::Numeric(format!("{e:?}")))?;
    symbolic
        .factorize_numeric_ldlt(
            out,
            a,
            Side::Lower,
            Default::default(),
            par,
            MemStack::new(&mut buf),
            Default::default(),
        )
        .map_err(|e| SolverError::Numeric(format!("{e:?}")))?;
    if out.iter().any(|&v| !v.into().is_finite()) {
        return Err(SolverError::Numeric(format!(
            "LDL^T without pivoting broke down{what}"
        )));
    }
    Ok(())
}

/// Symmetric LDL^T without pivoting (AMD ordering, supernodal), for symmetric matrices that are SPD
/// or quasi-definite (e.g. [K W^T; W -D] saddle systems with K SPD, D > 0). Reads the lower triangle.
/// Much faster than the general LU on 3D FE patterns; fails cleanly (non-finite or zero pivot) when
/// the matrix is not factorizable without pivoting.
///
/// [`Ldlt::new_single`] makes a single-precision factor, for use as a preconditioner only (each
/// solve is accurate to about 1e-4..1e-3 relative, see there).
pub struct Ldlt {
    pattern: SymbolicSparseColMat<usize>,
    symbolic: faer::sparse::linalg::cholesky::SymbolicCholesky<usize>,
    values: Vec<f64>,
    /// the factor in single precision ([`Ldlt::new_single`]), else empty
    values32: Vec<f32>,
    single: bool,
    factored: bool,
}

impl Ldlt {
    pub fn new(pattern: &Pattern) -> Result<Self, SolverError> {
        use faer::sparse::linalg::cholesky::{SymmetricOrdering, factorize_symbolic_cholesky};
        let symbolic = factorize_symbolic_cholesky(
            pattern.symbolic.as_ref(),
            Side::Lower,
            SymmetricOrdering::Amd,
            Default::default(),
        )
        .map_err(|e| SolverError::Symbolic(format!("{e:?}")))?;
        let values = vec![0.0; symbolic.len_val()];
        Ok(Self {
            pattern: pattern.symbolic.clone(),
            symbolic,
            values,
            values32: vec![],
            single: false,
            factored: false,
        })
    }
    /// An LDL^T whose numeric factor is stored and applied in single precision (f32), for a
    /// preconditioner of an iterative solver only (e.g. GMRES on the true f64 matrix): a solve
    /// with it reads half the bytes of the f64 factor (the solves of a 3D FE factor are memory
    /// bound: on the 9216-tet ANP LV, 3.0 M factor entries, 1.0 against 3.2-3.5 ms per solve),
    /// and is accurate to about cond * 6e-8 relative (8.9e-4 measured there), which costs a
    /// GMRES that is already correcting a stale factorization about one product more
    /// (`crates/mechanics/examples/step_parts.rs`). The solves are sequential (`Par::Seq`).
    pub fn new_single(pattern: &Pattern) -> Result<Self, SolverError> {
        let mut s = Self::new(pattern)?;
        s.values = vec![];
        s.values32 = vec![0.0; s.symbolic.len_val()];
        s.single = true;
        Ok(s)
    }
    /// Whether the factor is kept in single precision ([`Ldlt::new_single`]).
    pub fn is_single(&self) -> bool {
        self.single
    }
    /// Stored entries of the factor L (fill included): the factorization's memory and, roughly,
    /// the cost of one solve.
    pub fn factor_len(&self) -> usize {
        self.symbolic.len_val()
    }
    pub fn factor(&mut self, vals: &[f64]) -> Result<(), SolverError> {
        let nnz = self.pattern.row_idx().len();
        if vals.len() != nnz {
            return Err(SolverError::Length {
                got: vals.len(),
                expected: nnz,
            });
        }
        self.factored = false;
        let par = faer::get_global_parallelism();
        if self.single {
            let v32: Vec<f32> = vals.iter().map(|&v| v as f32).collect();
            let a = SparseColMatRef::new(self.pattern.as_ref(), v32.as_slice());
            numeric_ldlt(
                &self.symbolic,
                a,
                &mut self.values32,
                par,
                " (single precision)",
            )?;
        } else {
            let a = SparseColMatRef::new(self.pattern.as_ref(), vals);
            numeric_ldlt(&self.symbolic, a, &mut self.values, par, "")?;
        }
        self.factored = true;
        Ok(())
    }
    pub fn solve_in_place(&self, rhs: &mut [f64]) -> Result<(), SolverError> {
        self.solve_block_in_place(rhs, 1)
    }
    /// Overwrite the k right-hand sides in `rhs` (column-major n x k) with A^{-1} rhs: one pass
    /// over the factor for all k (a solve reads the whole factor, so k at once cost far less
    /// than k single solves).
    pub fn solve_block_in_place(&self, rhs: &mut [f64], k: usize) -> Result<(), SolverError> {
        use faer::dyn_stack::{MemBuffer, MemStack};
        if !self.factored {
            return Err(SolverError::NotFactored);
        }
        let k = k.max(1);
        let n = rhs.len() / k;
        if self.single {
            let mut x: Vec<f32> = rhs.iter().map(|&v| v as f32).collect();
            let mut buf = MemBuffer::try_new(
                self.symbolic
                    .solve_in_place_scratch::<f32>(k, faer::Par::Seq),
            )
            .map_err(|e| SolverError::Numeric(format!("{e:?}")))?;
            faer::sparse::linalg::cholesky::LdltRef::new(&self.symbolic, &self.values32)
                .solve_in_place_with_conj(
                    faer::Conj::No,
                    MatMut::from_column_major_slice_mut(&mut x, n, k),
                    faer::Par::Seq,
                    MemStack::new(&mut buf),
                );
            for (r, v) in rhs.iter_mut().zip(&x) {
                *r = *v as f64;
            }
            if rhs.iter().any(|v| !v.is_finite()) {
                return Err(SolverError::Numeric("non-finite solution".into()));
            }
            return Ok(());
        }
        let par = faer::get_global_parallelism();
        let mut buf = MemBuffer::try_new(self.symbolic.solve_in_place_scratch::<f64>(k, par))
            .map_err(|e| SolverError::Numeric(format!("{e:?}")))?;
        faer::sparse::linalg::cholesky::LdltRef::new(&self.symbolic, &self.values)
            .solve_in_place_with_conj(
                faer::Conj::No,
                MatMut::from_column_major_slice_mut(rhs, n, k),
                par,
                MemStack::new(&mut buf),
            );
        if rhs.iter().any(|v| !v.is_finite()) {
            return Err(SolverError::Numeric("non-finite solution".into()));
        }
        Ok(())
    }
}

/// Dirichlet conditions u_d = g_d on the dofs with `fixed[d] == true`, applied symmetrically:
/// rhs_i -= A_id g_d for free i, then row and column d are zeroed, A_dd = 1 and rhs_d = g_d.
/// Pass `g = None` for homogeneous conditions (Newton corrections).
pub fn apply_dirichlet(
    pattern: &Pattern,
    vals: &mut [f64],
    rhs: Option<&mut [f64]>,
    fixed: &[bool],
    g: Option<&[f64]>,
) {
    let cp = pattern.symbolic.col_ptr();
    let ri = pattern.symbolic.row_idx();
    let mut rhs = rhs;
    if let (Some(r), Some(g)) = (rhs.as_deref_mut(), g) {
        for j in 0..pattern.n_dofs {
            if fixed[j] && g[j] != 0.0 {
                for k in cp[j]..cp[j + 1] {
                    if !fixed[ri[k]] {
                        r[ri[k]] -= vals[k] * g[j];
                    }
                }
            }
        }
    }
    for j in 0..pattern.n_dofs {
        for k in cp[j]..cp[j + 1] {
            let i = ri[k];
            if fixed[j] || fixed[i] {
                vals[k] = if i == j { 1.0 } else { 0.0 };
            }
        }
    }
    if let Some(r) = rhs {
        for d in 0..pattern.n_dofs {
            if fixed[d] {
                r[d] = g.map_or(0.0, |g| g[d]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assemble::stiffness;
    use crate::generate::{HexSplit, box_mesh};
    use crate::p1::P1Geometry;

    /// Laplace problem with u = g on the whole boundary, g linear: P1 reproduces it to round-off
    /// (patch test), with both solvers and with refactorization on the same symbolic object.
    #[test]
    fn laplace_patch_test_both_solvers() {
        let mesh = box_mesh([4, 3, 3], [1.0, 1.0, 1.0], HexSplit::Five);
        let geo = P1Geometry::new(&mesh).unwrap();
        let p = Pattern::new(mesh.n_nodes(), &mesh.tets, 1);
        let exact: Vec<f64> = mesh
            .nodes
            .iter()
            .map(|x| 1.0 + 2.0 * x[0] - x[1] + 0.5 * x[2])
            .collect();
        let mut fixed = vec![false; mesh.n_nodes()];
        for (tri, _) in &mesh.boundary {
            for &v in tri {
                fixed[v as usize] = true;
            }
        }
        let mut chol = Cholesky::new(&p).unwrap();
        let mut lu = SparseLu::new(&p).unwrap();
        let mut ldlt = Ldlt::new(&p).unwrap();
        let mut ldlt32 = Ldlt::new_single(&p).unwrap();
        assert!(ldlt32.is_single() && !ldlt.is_single());
        for scale in [1.0, 3.0] {
            let mut k = stiffness(&p, &mesh.tets, &geo, |_| {
                [[scale, 0.0, 0.0], [0.0, scale, 0.0], [0.0, 0.0, scale]]
            });
            let mut rhs = vec![0.0; p.n_dofs];
            apply_dirichlet(&p, &mut k, Some(&mut rhs), &fixed, Some(&exact));
            chol.factor(&k).unwrap();
            lu.factor(&k).unwrap();
            let mut u1 = rhs.clone();
            chol.solve_in_place(&mut u1).unwrap();
            let mut u2 = rhs.clone();
            lu.solve_in_place(&mut u2).unwrap();
            ldlt.factor(&k).unwrap();
            let mut u3 = rhs.clone();
            ldlt.solve_in_place(&mut u3).unwrap();
            // the single-precision factor: a solve accurate to single precision (a
            // preconditioner), two right-hand sides at once as one
            ldlt32.factor(&k).unwrap();
            let mut u4 = [rhs.clone(), rhs.clone()].concat();
            ldlt32.solve_block_in_place(&mut u4, 2).unwrap();
            let unorm = exact.iter().map(|x| x * x).sum::<f64>().sqrt();
            for c in 0..2 {
                let err = (0..p.n_dofs)
                    .map(|i| (u4[c * p.n_dofs + i] - exact[i]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                assert!(err < 1e-5 * unorm && err > 0.0, "f32 solve error {err}");
            }
            for i in 0..p.n_dofs {
                assert!((u1[i] - exact[i]).abs() < 1e-12);
                assert!((u2[i] - exact[i]).abs() < 1e-12);
                assert!((u3[i] - exact[i]).abs() < 1e-12);
            }
        }
    }
}

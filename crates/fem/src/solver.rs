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

/// Symmetric LDL^T without pivoting (AMD ordering, supernodal), for symmetric matrices that are SPD
/// or quasi-definite (e.g. [K W^T; W -D] saddle systems with K SPD, D > 0). Reads the lower triangle.
/// Much faster than the general LU on 3D FE patterns; fails cleanly (non-finite or zero pivot) when
/// the matrix is not factorizable without pivoting.
pub struct Ldlt {
    pattern: SymbolicSparseColMat<usize>,
    symbolic: faer::sparse::linalg::cholesky::SymbolicCholesky<usize>,
    values: Vec<f64>,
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
            factored: false,
        })
    }
    /// Stored entries of the factor L (fill included): the factorization's memory and, roughly,
    /// the cost of one solve.
    pub fn factor_len(&self) -> usize {
        self.symbolic.len_val()
    }
    pub fn factor(&mut self, vals: &[f64]) -> Result<(), SolverError> {
        use faer::dyn_stack::{MemBuffer, MemStack};
        let nnz = self.pattern.row_idx().len();
        if vals.len() != nnz {
            return Err(SolverError::Length {
                got: vals.len(),
                expected: nnz,
            });
        }
        self.factored = false;
        let par = faer::get_global_parallelism();
        let a = SparseColMatRef::new(self.pattern.as_ref(), vals);
        let mut buf = MemBuffer::try_new(
            self.symbolic
                .factorize_numeric_ldlt_scratch::<f64>(par, Default::default()),
        )
        .map_err(|e| SolverError::Numeric(format!("{e:?}")))?;
        self.symbolic
            .factorize_numeric_ldlt(
                &mut self.values,
                a,
                Side::Lower,
                Default::default(),
                par,
                MemStack::new(&mut buf),
                Default::default(),
            )
            .map_err(|e| SolverError::Numeric(format!("{e:?}")))?;
        if self.values.iter().any(|v| !v.is_finite()) {
            return Err(SolverError::Numeric(
                "LDL^T without pivoting broke down".into(),
            ));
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
        let par = faer::get_global_parallelism();
        let k = k.max(1);
        let n = rhs.len() / k;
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
            for i in 0..p.n_dofs {
                assert!((u1[i] - exact[i]).abs() < 1e-12);
                assert!((u2[i] - exact[i]).abs() < 1e-12);
                assert!((u3[i] - exact[i]).abs() < 1e-12);
            }
        }
    }
}

//! Small tensor helpers. Second-order tensors are `Matrix3`; fourth-order tensors with the minor
//! symmetries are stored as 9x9 matrices `T[(3i + j, 3k + l)] = T_ijkl`, so that dS = T dE becomes a
//! matrix-vector product on the row-major 9-vector of dE.

use nalgebra::{Matrix3, SMatrix, SVector};

pub type M3 = Matrix3<f64>;
pub type T4 = SMatrix<f64, 9, 9>;
pub type V9 = SVector<f64, 9>;

/// Deformation gradient F = I + sum_a u_a (x) grad N_a of a linear tet with nodes `tet`, shape
/// gradients `grads` (reference configuration) and nodal displacements `u` (3 per node).
pub fn tet_deformation_gradient(tet: [u32; 4], grads: &[[f64; 3]; 4], u: &[f64]) -> M3 {
    let mut f = M3::identity();
    for a in 0..4 {
        let ua = &u[3 * tet[a] as usize..3 * tet[a] as usize + 3];
        for i in 0..3 {
            for j in 0..3 {
                f[(i, j)] += ua[i] * grads[a][j];
            }
        }
    }
    f
}

/// Row-major 9-vector of a 3x3 matrix.
pub fn vec9(a: &M3) -> V9 {
    V9::from_fn(|r, _| a[(r / 3, r % 3)])
}

/// Inverse of `vec9`.
pub fn mat9(v: &V9) -> M3 {
    M3::from_fn(|i, j| v[3 * i + j])
}

/// A (x) B: T_ijkl = A_ij B_kl.
pub fn outer(a: &M3, b: &M3) -> T4 {
    vec9(a) * vec9(b).transpose()
}

/// d(C^{-1})_ij / dC_kl = -1/2 (Ci_ik Ci_jl + Ci_il Ci_jk), the derivative of the inverse restricted
/// to symmetric increments.
pub fn dinv(ci: &M3) -> T4 {
    T4::from_fn(|r, c| {
        let (i, j, k, l) = (r / 3, r % 3, c / 3, c % 3);
        -0.5 * (ci[(i, k)] * ci[(j, l)] + ci[(i, l)] * ci[(j, k)])
    })
}

/// Symmetric identity on symmetric tensors, I_ijkl = 1/2 (d_ik d_jl + d_il d_jk).
pub fn sym_identity() -> T4 {
    T4::from_fn(|r, c| {
        let (i, j, k, l) = (r / 3, r % 3, c / 3, c % 3);
        let d = |a: usize, b: usize| if a == b { 1.0 } else { 0.0 };
        0.5 * (d(i, k) * d(j, l) + d(i, l) * d(j, k))
    })
}

/// Rotation of a fourth-order tensor from the local basis R (columns f0, s0, n0) to global:
/// T_ijkl = R_ia R_jb R_kc R_ld T^loc_abcd.
pub fn rotate4(r: &M3, t_loc: &T4) -> T4 {
    let q = SMatrix::<f64, 9, 9>::from_fn(|row, col| r[(row / 3, col / 3)] * r[(row % 3, col % 3)]);
    q * t_loc * q.transpose()
}

/// A fourth-order tensor with the minor and major symmetries in Voigt form:
/// `T6[(a, b)] = T_IJKL` for a = (I, J), b = (K, L) in the order [`VOIGT`].
pub type T6 = SMatrix<f64, 6, 6>;
pub type V6 = SVector<f64, 6>;

/// Voigt order of the symmetric index pairs: 11, 22, 33, 12, 23, 13.
pub const VOIGT: [(usize, usize); 6] = [(0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (0, 2)];

/// Entries of a symmetric matrix in [`VOIGT`] order (no shear factor).
pub fn voigt(a: &M3) -> V6 {
    V6::from_fn(|r, _| a[VOIGT[r]])
}

/// The Voigt form of a 9 x 9 tensor with minor symmetries (reads one representative entry).
pub fn t6_of_t4(t: &T4) -> T6 {
    T6::from_fn(|r, c| {
        let ((i, j), (k, l)) = (VOIGT[r], VOIGT[c]);
        t[(3 * i + j, 3 * k + l)]
    })
}

/// The [`VOIGT`] form of d(C^{-1})/dC on symmetric increments ([`dinv`]) times `s`:
/// -s/2 (Ci_IK Ci_JL + Ci_IL Ci_JK).
pub fn dinv6(ci: &M3, s: f64) -> T6 {
    let mut t = T6::zeros();
    for r in 0..6 {
        let (i, j) = VOIGT[r];
        for c in r..6 {
            let (k, l) = VOIGT[c];
            let v = -0.5 * s * (ci[(i, k)] * ci[(j, l)] + ci[(i, l)] * ci[(j, k)]);
            t[(r, c)] = v;
            t[(c, r)] = v;
        }
    }
    t
}

/// Rotation of a Voigt tensor from the local basis R (columns f0, s0, n0) to global,
/// T6 = M T6_loc M^T with (M X_loc)_IJ = (R X_loc R^T)_IJ on Voigt vectors of symmetric X
/// (the 6 x 6 form of [`rotate4`] for tensors with the minor symmetries).
pub fn rotate6(r: &M3, t_loc: &T6) -> T6 {
    let m = rotation6(r);
    m * t_loc * m.transpose()
}

/// The matrix M of [`rotate6`]: column b = (a, c) holds R_Ia R_Jc + R_Ic R_Ja (a != c) or
/// R_Ia R_Ja (a == c) in row (I, J).
pub fn rotation6(r: &M3) -> T6 {
    T6::from_fn(|row, col| {
        let ((i, j), (a, c)) = (VOIGT[row], VOIGT[col]);
        if a == c {
            r[(i, a)] * r[(j, a)]
        } else {
            r[(i, a)] * r[(j, c)] + r[(i, c)] * r[(j, a)]
        }
    })
}

//! Hyperelastic laws of the paper (eq:usyk, eq:NH, tab:PassiveMech) as small values with strain
//! energy W(C), second Piola-Kirchhoff stress S = 2 dW/dC = dW/dE and tangent dS/dE (fenris pattern,
//! docs/style.md). The per-point parameter is the fibre frame R = [f0 | s0 | n0].
//!
//! **Usyk** (eq:usyk): W = mu/2 (exp(alpha Q) - 1) + kappa/2 (ln J)^2, Q = sum_ij b_ij E_ij^2 with
//! E^loc = R^T E R and b symmetric (b_ff, b_ss, b_nn on the diagonal, b_fs, b_fn, b_ns off it).
//!   S^loc = mu alpha e^{alpha Q} (b o E^loc)  (Hadamard product),
//!   dS^loc/dE^loc = mu alpha e^{alpha Q} (2 alpha (b o E)(x)(b o E) + diag(b)),
//!   volumetric: S = kappa ln J C^{-1},  dS/dE = kappa C^{-1}(x)C^{-1} + 2 kappa ln J dC^{-1}/dC.
//! **Tension-only normal terms** (issue 15, not in the paper): with `tension_only[i]` set, the diagonal
//! term b_ii E_ii^2 of Q becomes b_ii <E_ii>^2 (<x> = max(x, 0)), the Holzapfel-Ogden idea that fibres
//! (and sheets) bear load only when stretched: the law is then as soft in fibre shortening as the
//! remaining terms allow. W and S stay continuous (S_ii ~ <E_ii>), the tangent jumps at E_ii = 0;
//! everywhere else it is the same formula with b_ii = 0 where E_ii < 0. All false is eq:usyk.
//! Guccione (Land et al. 2015) is the special case mu = C, alpha = 1, b_ss = b_nn = b_ns = b_t,
//! b_fs = b_fn. Scar tissue (paper section "Modeling of ablation scars"): b_ff = b_ss = b_nn = 1,
//! b_fs = b_fn = b_ns = 0.5, mu x2, alpha x5.
//!
//! **Neo-Hooke** (eq:NH): W = mu/2 (J^{-2/3} I1 - 3) + kappa/2 (J - 1)^2,
//!   S = mu J^{-2/3} (I - I1/3 C^{-1}) + kappa J (J - 1) C^{-1}.
//!
//! The volumetric part is exposed separately ([`Volumetric`]) so that the averaged-nodal-pressure
//! formulation can take it out of the element and apply it to nodal volume ratios instead.

use crate::tensor::{
    M3, T4, T6, VOIGT, dinv, dinv6, outer, rotate4, rotation6, sym_identity, t6_of_t4, voigt,
};

/// J = sqrt(det C) and C^{-1} (NaN where C is singular, so that the caller sees a non-finite S).
fn j_and_inverse(c: &M3) -> (f64, M3) {
    let ci = c
        .try_inverse()
        .unwrap_or_else(|| M3::from_element(f64::NAN));
    (c.determinant().sqrt(), ci)
}

/// The terms of the isochoric Neo-Hooke stress S = mu J^{-2/3} (I - I1/3 C^{-1}):
/// (C^{-1}, I1, J^{-2/3}, I - I1/3 C^{-1}).
fn neo_hooke_terms(c: &M3) -> (M3, f64, f64, M3) {
    let (j, ci) = j_and_inverse(c);
    let i1 = c.trace();
    (ci, i1, j.powf(-2.0 / 3.0), M3::identity() - ci * (i1 / 3.0))
}

/// Volumetric energy U(J) and its derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Volumetric {
    /// kappa/2 (ln J)^2 (eq:usyk)
    LogSquared { kappa: f64 },
    /// kappa/2 (J - 1)^2 (eq:NH)
    Quadratic { kappa: f64 },
}

impl Volumetric {
    /// (U, U', U'')
    pub fn eval(&self, j: f64) -> (f64, f64, f64) {
        match *self {
            Volumetric::LogSquared { kappa } => {
                let l = j.ln();
                (
                    0.5 * kappa * l * l,
                    kappa * l / j,
                    kappa * (1.0 - l) / (j * j),
                )
            }
            Volumetric::Quadratic { kappa } => {
                (0.5 * kappa * (j - 1.0).powi(2), kappa * (j - 1.0), kappa)
            }
        }
    }
    pub fn kappa(&self) -> f64 {
        match *self {
            Volumetric::LogSquared { kappa } | Volumetric::Quadratic { kappa } => kappa,
        }
    }
    /// Contribution of U(J) to S and dS/dE: S = J U' C^{-1},
    /// dS/dE = (J U' + J^2 U'') C^{-1}(x)C^{-1} + 2 J U' dC^{-1}/dC.
    pub fn stress_tangent(&self, c: &M3) -> (f64, M3, T4) {
        let (j, ci) = j_and_inverse(c);
        let (u, du, ddu) = self.eval(j);
        let s = ci * (j * du);
        let t = outer(&ci, &ci) * (j * du + j * j * ddu) + dinv(&ci) * (2.0 * j * du);
        (u, s, t)
    }
    /// S of [`Self::stress_tangent`] alone (the same operations, so the same bits).
    pub fn stress(&self, c: &M3) -> M3 {
        let (j, ci) = j_and_inverse(c);
        let (_, du, _) = self.eval(j);
        ci * (j * du)
    }
    /// (S, dS/dE) of [`Self::stress_tangent`] with the tangent in Voigt form.
    pub fn stress_tangent6(&self, c: &M3) -> (M3, T6) {
        let (j, ci) = j_and_inverse(c);
        let (_, du, ddu) = self.eval(j);
        let s = ci * (j * du);
        let c6 = voigt(&ci);
        let t = c6 * c6.transpose() * (j * du + j * j * ddu) + dinv6(&ci, 2.0 * j * du);
        (s, t)
    }
}

/// A hyperelastic law: energy density per reference volume, S and dS/dE as functions of C.
pub trait Hyperelastic: Send + Sync {
    /// W(C)
    fn energy(&self, c: &M3, frame: &M3) -> f64;
    /// (S, dS/dE)
    fn stress_tangent(&self, c: &M3, frame: &M3) -> (M3, T4);
    fn stress(&self, c: &M3, frame: &M3) -> M3 {
        self.stress_tangent(c, frame).0
    }
    /// (S, dS/dE) with the tangent in Voigt form ([`crate::tensor::T6`]; the laws' tangents have
    /// the minor symmetries). The element kernel of `MechanicsProblem` uses this form.
    fn stress_tangent6(&self, c: &M3, frame: &M3) -> (M3, T6) {
        let (s, t) = self.stress_tangent(c, frame);
        (s, t6_of_t4(&t))
    }
}

/// Usyk orthotropic exponential law (eq:usyk), optionally without its volumetric term.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Usyk {
    pub mu: f64,
    pub alpha: f64,
    /// b as a symmetric matrix in the (f, s, n) basis.
    pub b: [[f64; 3]; 3],
    pub vol: Option<Volumetric>,
    /// Diagonal terms (f, s, n) of Q that act only in tension (module comment); all false: eq:usyk.
    pub tension_only: [bool; 3],
}

impl Usyk {
    /// General Usyk law; b = (ff, ss, nn, fs, fn, ns).
    pub fn new(mu: f64, alpha: f64, b: [f64; 6], kappa: f64) -> Self {
        let [ff, ss, nn, fs, fnn, ns] = b;
        Self {
            mu,
            alpha,
            b: [[ff, fs, fnn], [fs, ss, ns], [fnn, ns, nn]],
            vol: Some(Volumetric::LogSquared { kappa }),
            tension_only: [false; 3],
        }
    }
    /// The same law with the diagonal terms of `mask` (f, s, n) acting only in tension.
    pub fn with_tension_only(&self, mask: [bool; 3]) -> Self {
        Self {
            tension_only: mask,
            ..*self
        }
    }
    /// Myocardium of tab:PassiveMech (ventricles and atria): mu = 325.56 Pa, alpha = 22,
    /// kappa = 1e6 Pa, b of eq:usyk's text (1, 0.4, 0.3, 0.7, 0.6, 0.2).
    pub fn myocardium() -> Self {
        Self::new(325.56, 22.0, [1.0, 0.4, 0.3, 0.7, 0.6, 0.2], 1e6)
    }
    /// Scar tissue: mu x2, alpha x5, isotropic-ish b (1, 1, 1, 0.5, 0.5, 0.5) (tab:PassiveMech).
    pub fn scar() -> Self {
        Self::new(651.12, 110.0, [1.0, 1.0, 1.0, 0.5, 0.5, 0.5], 1e6)
    }
    /// Guccione law of Land et al. 2015: W = C/2 (e^Q - 1), b_f, b_t, b_fs.
    pub fn guccione(c: f64, bf: f64, bt: f64, bfs: f64, kappa: f64) -> Self {
        Self::new(c, 1.0, [bf, bt, bt, bfs, bfs, bt], kappa)
    }
    /// The same law without the volumetric term (for the averaged-nodal-pressure formulation).
    pub fn deviatoric_part(&self) -> Self {
        Self { vol: None, ..*self }
    }
    /// (Q, b o E^loc, the b in effect at this strain: b_ii = 0 where a tension-only E_ii < 0).
    fn q_and_be(&self, c: &M3, frame: &M3) -> (f64, M3, [[f64; 3]; 3]) {
        let e = (c - M3::identity()) * 0.5;
        let el = frame.transpose() * e * frame;
        let mut b = self.b;
        for i in 0..3 {
            if self.tension_only[i] && el[(i, i)] < 0.0 {
                b[i][i] = 0.0;
            }
        }
        let be = M3::from_fn(|i, j| b[i][j] * el[(i, j)]);
        let q = be.component_mul(&el).sum();
        (q, be, b)
    }
}

impl Hyperelastic for Usyk {
    fn energy(&self, c: &M3, frame: &M3) -> f64 {
        let (q, _, _) = self.q_and_be(c, frame);
        let w = 0.5 * self.mu * ((self.alpha * q).exp() - 1.0);
        w + self.vol.map_or(0.0, |v| v.eval(c.determinant().sqrt()).0)
    }
    fn stress_tangent(&self, c: &M3, frame: &M3) -> (M3, T4) {
        let (q, be, b) = self.q_and_be(c, frame);
        let k = self.mu * self.alpha * (self.alpha * q).exp();
        let sl = be * k;
        let mut tl = outer(&be, &be) * (2.0 * self.alpha * k);
        for i in 0..3 {
            for j in 0..3 {
                // B_ijkl = b_ij (on symmetric increments: b_ij I_ijkl)
                let r = 3 * i + j;
                tl[(r, r)] += 0.5 * k * b[i][j];
                tl[(r, 3 * j + i)] += 0.5 * k * b[i][j];
            }
        }
        let mut s = frame * sl * frame.transpose();
        let mut t = rotate4(frame, &tl);
        if let Some(v) = self.vol {
            let (_, sv, tv) = v.stress_tangent(c);
            s += sv;
            t += tv;
        }
        (s, t)
    }
    fn stress(&self, c: &M3, frame: &M3) -> M3 {
        let (q, be, _) = self.q_and_be(c, frame);
        let k = self.mu * self.alpha * (self.alpha * q).exp();
        let sl = be * k;
        let mut s = frame * sl * frame.transpose();
        if let Some(v) = self.vol {
            s += v.stress(c);
        }
        s
    }
    /// In Voigt form the local tangent is 2 alpha k (b o E)(x)(b o E) plus a diagonal (k b_ii on
    /// the normal, k b_ij / 2 on the shear pairs); rotated, the first term is the outer product of
    /// R (b o E) R^T and the second M diag M^T ([`crate::tensor::rotate6`]).
    fn stress_tangent6(&self, c: &M3, frame: &M3) -> (M3, T6) {
        let (q, be, b) = self.q_and_be(c, frame);
        let k = self.mu * self.alpha * (self.alpha * q).exp();
        let sl = be * k;
        let mut s = frame * sl * frame.transpose();
        let bg = voigt(&(frame * be * frame.transpose()));
        let mut t = bg * bg.transpose() * (2.0 * self.alpha * k);
        let m = rotation6(frame);
        let d: [f64; 6] = std::array::from_fn(|a| {
            let (i, j) = VOIGT[a];
            if i == j {
                k * b[i][i]
            } else {
                0.5 * k * b[i][j]
            }
        });
        for r in 0..6 {
            for cc in r..6 {
                let v: f64 = (0..6).map(|a| m[(r, a)] * d[a] * m[(cc, a)]).sum();
                t[(r, cc)] += v;
                if cc != r {
                    t[(cc, r)] += v;
                }
            }
        }
        if let Some(v) = self.vol {
            let (sv, tv) = v.stress_tangent6(c);
            s += sv;
            t += tv;
        }
        (s, t)
    }
}

/// Isochoric Neo-Hooke law (eq:NH) with optional volumetric term.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeoHooke {
    pub mu: f64,
    pub vol: Option<Volumetric>,
}

impl NeoHooke {
    pub fn new(mu: f64, kappa: f64) -> Self {
        Self {
            mu,
            vol: Some(Volumetric::Quadratic { kappa }),
        }
    }
    /// Valves of tab:PassiveMech.
    pub fn valves() -> Self {
        Self::new(1e6, 1e6)
    }
    /// Vessels of tab:PassiveMech.
    pub fn vessels() -> Self {
        Self::new(14.9e3, 1e6)
    }
    /// Apical pericardium of tab:PassiveMech.
    pub fn pericardium_apical() -> Self {
        Self::new(2e3, 1e6)
    }
    /// Basal pericardium of tab:PassiveMech (softer bulk modulus).
    pub fn pericardium_basal() -> Self {
        Self::new(2e3, 5e4)
    }
    pub fn deviatoric_part(&self) -> Self {
        Self { vol: None, ..*self }
    }
}

impl Hyperelastic for NeoHooke {
    fn energy(&self, c: &M3, _frame: &M3) -> f64 {
        let j = c.determinant().sqrt();
        let w = 0.5 * self.mu * (j.powf(-2.0 / 3.0) * c.trace() - 3.0);
        w + self.vol.map_or(0.0, |v| v.eval(j).0)
    }
    fn stress_tangent(&self, c: &M3, _frame: &M3) -> (M3, T4) {
        let (ci, i1, j23, a) = neo_hooke_terms(c);
        let id = M3::identity();
        let mut s = a * (self.mu * j23);
        // dS/dC = mu [ -1/3 j23 a (x) Ci + j23 ( -1/3 Ci (x) I - I1/3 dCi ) ], times 2 for dS/dE
        let mut t = (outer(&a, &ci) * (-1.0 / 3.0)
            + outer(&ci, &id) * (-1.0 / 3.0)
            + dinv(&ci) * (-i1 / 3.0))
            * (2.0 * self.mu * j23);
        let _ = sym_identity;
        if let Some(v) = self.vol {
            let (_, sv, tv) = v.stress_tangent(c);
            s += sv;
            t += tv;
        }
        (s, t)
    }
    fn stress(&self, c: &M3, _frame: &M3) -> M3 {
        let (_, _, j23, a) = neo_hooke_terms(c);
        let mut s = a * (self.mu * j23);
        if let Some(v) = self.vol {
            s += v.stress(c);
        }
        s
    }
    fn stress_tangent6(&self, c: &M3, _frame: &M3) -> (M3, T6) {
        let (ci, i1, j23, a) = neo_hooke_terms(c);
        let mut s = a * (self.mu * j23);
        let (a6, c6, i6) = (voigt(&a), voigt(&ci), voigt(&M3::identity()));
        let f = 2.0 * self.mu * j23;
        let mut t =
            (a6 * c6.transpose() + c6 * i6.transpose()) * (-f / 3.0) + dinv6(&ci, -f * i1 / 3.0);
        if let Some(v) = self.vol {
            let (sv, tv) = v.stress_tangent6(c);
            s += sv;
            t += tv;
        }
        (s, t)
    }
}

/// The laws a region can carry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Law {
    Usyk(Usyk),
    NeoHooke(NeoHooke),
}

impl Law {
    pub fn volumetric(&self) -> Option<Volumetric> {
        match self {
            Law::Usyk(l) => l.vol,
            Law::NeoHooke(l) => l.vol,
        }
    }
    pub fn deviatoric_part(&self) -> Law {
        match self {
            Law::Usyk(l) => Law::Usyk(l.deviatoric_part()),
            Law::NeoHooke(l) => Law::NeoHooke(l.deviatoric_part()),
        }
    }
}

impl Hyperelastic for Law {
    fn energy(&self, c: &M3, frame: &M3) -> f64 {
        match self {
            Law::Usyk(l) => l.energy(c, frame),
            Law::NeoHooke(l) => l.energy(c, frame),
        }
    }
    fn stress_tangent(&self, c: &M3, frame: &M3) -> (M3, T4) {
        match self {
            Law::Usyk(l) => l.stress_tangent(c, frame),
            Law::NeoHooke(l) => l.stress_tangent(c, frame),
        }
    }
    fn stress(&self, c: &M3, frame: &M3) -> M3 {
        match self {
            Law::Usyk(l) => l.stress(c, frame),
            Law::NeoHooke(l) => l.stress(c, frame),
        }
    }
    fn stress_tangent6(&self, c: &M3, frame: &M3) -> (M3, T6) {
        match self {
            Law::Usyk(l) => l.stress_tangent6(c, frame),
            Law::NeoHooke(l) => l.stress_tangent6(c, frame),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    pub fn random_rotation(rng: &mut impl Rng) -> M3 {
        let a = M3::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let qr = a.qr();
        let mut q = qr.q();
        if q.determinant() < 0.0 {
            q.column_mut(0).neg_mut();
        }
        q
    }

    /// Random F near identity with det F > 0.
    pub fn random_f(rng: &mut impl Rng, amp: f64) -> M3 {
        loop {
            let f = M3::identity() + M3::from_fn(|_, _| rng.random_range(-amp..amp));
            if f.determinant() > 0.2 {
                return f;
            }
        }
    }

    /// The law check of docs/style.md for one law: S = dW/dE and dS/dE by central differences of the
    /// energy and of the stress (symmetric perturbations of E), major/minor symmetry of the tangent,
    /// and zero stress at the identity. Objectivity cannot fail here (a law takes C, invariant
    /// under F -> Q F): it is tested where F enters, through the element
    /// (`tests::element_forces_and_tangent_are_objective`).
    pub fn check_law<L: Hyperelastic>(law: &L, name: &str, amp: f64) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for trial in 0..20 {
            let frame = random_rotation(&mut rng);
            let f = random_f(&mut rng, amp);
            let c = f.transpose() * f;
            let (s, t) = law.stress_tangent(&c, &frame);
            let h = 1e-6;
            let scale_s = s.norm().max(1.0);
            let scale_t = t.norm().max(1.0);
            for k in 0..3 {
                for l in k..3 {
                    // symmetric perturbation dE = h (e_k e_l^T + e_l e_k^T)/2, dC = 2 dE
                    let mut de = M3::zeros();
                    de[(k, l)] += 0.5 * h;
                    de[(l, k)] += 0.5 * h;
                    let wp = law.energy(&(c + de * 2.0), &frame);
                    let wm = law.energy(&(c - de * 2.0), &frame);
                    let fd_s = (wp - wm) / (2.0 * h);
                    // W' = S : dE/h = S_kl (sym)
                    let an = 0.5 * (s[(k, l)] + s[(l, k)]);
                    assert!(
                        (fd_s - an).abs() < 1e-6 * scale_s,
                        "{name} trial {trial}: dW/dE_{k}{l} fd {fd_s} vs S {an}"
                    );
                    let sp = law.stress(&(c + de * 2.0), &frame);
                    let sm = law.stress(&(c - de * 2.0), &frame);
                    let fd_t = (sp - sm) / (2.0 * h);
                    for i in 0..3 {
                        for j in 0..3 {
                            let an_t =
                                0.5 * (t[(3 * i + j, 3 * k + l)] + t[(3 * i + j, 3 * l + k)]);
                            assert!(
                                (fd_t[(i, j)] - an_t).abs() < 1e-5 * scale_t,
                                "{name} trial {trial}: dS_{i}{j}/dE_{k}{l} fd {} vs {an_t}",
                                fd_t[(i, j)]
                            );
                        }
                    }
                }
            }
            // symmetries
            assert!(
                (t - t.transpose()).norm() < 1e-9 * scale_t,
                "{name}: major symmetry"
            );
            for r in 0..9 {
                for cc in 0..9 {
                    let (i, j, k, l) = (r / 3, r % 3, cc / 3, cc % 3);
                    assert!(
                        (t[(r, cc)] - t[(3 * j + i, cc)]).abs() < 1e-9 * scale_t,
                        "{name}: minor"
                    );
                    assert!(
                        (t[(r, cc)] - t[(r, 3 * l + k)]).abs() < 1e-9 * scale_t,
                        "{name}: minor"
                    );
                }
            }
            assert!(
                (s - s.transpose()).norm() < 1e-10 * scale_s,
                "{name}: S symmetric"
            );
            // the stress-only path gives the same bits; the Voigt tangent (the element kernel's,
            // computed without the 9 x 9 rotation) is the 9 x 9 one's Voigt form to round-off
            assert_eq!(
                law.stress(&c, &frame),
                s,
                "{name}: stress() vs stress_tangent()"
            );
            let (s6, t6) = law.stress_tangent6(&c, &frame);
            assert_eq!(s6, s, "{name}: stress_tangent6() S");
            let d6 = (t6 - t6_of_t4(&t)).norm();
            assert!(d6 < 1e-12 * scale_t, "{name}: Voigt tangent off by {d6:e}");
        }
        let (s0, _) = law.stress_tangent(&M3::identity(), &M3::identity());
        assert!(s0.norm() < 1e-12, "{name}: stress at identity {s0}");
        assert!(law.energy(&M3::identity(), &M3::identity()).abs() < 1e-12);
    }

    #[test]
    fn usyk_myocardium_passes_law_checks() {
        check_law(&Usyk::myocardium(), "usyk", 0.15);
        check_law(&Usyk::myocardium().deviatoric_part(), "usyk-dev", 0.15);
    }
    /// The tension-only variants (issue 15) pass the same checks; the random F of `check_law` put the
    /// fibre strain on both sides of 0 (counted), so both branches are differentiated.
    #[test]
    fn usyk_tension_only_passes_law_checks() {
        for mask in [
            [true, false, false],
            [true, true, false],
            [true, true, true],
        ] {
            let law = Usyk::myocardium().with_tension_only(mask);
            check_law(&law, &format!("usyk tension-only {mask:?}"), 0.15);
            check_law(&law.deviatoric_part(), "usyk tension-only dev", 0.15);
        }
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let (mut neg, mut pos) = (0, 0);
        for _ in 0..20 {
            let frame = random_rotation(&mut rng);
            let f = random_f(&mut rng, 0.15);
            let el = frame.transpose() * (f.transpose() * f - M3::identity()) * frame * 0.5;
            if el[(0, 0)] < 0.0 { neg += 1 } else { pos += 1 }
        }
        assert!(
            neg >= 3 && pos >= 3,
            "E_ff < 0 in {neg}, > 0 in {pos} of 20 trials"
        );
    }

    /// Closed forms in the fibre frame (identity frame, no volumetric term): uniaxial F = diag(l, 1, 1)
    /// gives E_ff = (l^2 - 1)/2 and W = mu/2 (exp(alpha b_ff E_ff^2) - 1) for eq:usyk on both sides, but
    /// 0 in fibre shortening (l < 1) for the fibre-tension-only law, and the same as eq:usyk in
    /// stretch; the stress S_ff is continuous through E_ff = 0 (0 on both sides).
    #[test]
    fn tension_only_fibre_term_vanishes_in_fibre_shortening() {
        let usyk = Usyk::myocardium().deviatoric_part();
        let tens = usyk.with_tension_only([true, false, false]);
        let id = M3::identity();
        for l in [0.8, 0.95, 1.05, 1.2] {
            let f = M3::from_diagonal(&nalgebra::Vector3::new(l, 1.0, 1.0));
            let c = f.transpose() * f;
            let e: f64 = 0.5 * (l * l - 1.0);
            let w = 0.5 * usyk.mu * ((usyk.alpha * e * e).exp() - 1.0);
            assert!((usyk.energy(&c, &id) - w).abs() < 1e-12 * w.max(1.0));
            let wt = tens.energy(&c, &id);
            if l < 1.0 {
                assert_eq!(wt, 0.0);
                assert_eq!(tens.stress(&c, &id).norm(), 0.0);
            } else {
                assert!((wt - w).abs() < 1e-12 * w);
            }
            // S alone (the residual's path) equals the S of stress_tangent
            let (s, _) = tens.stress_tangent(&c, &id);
            assert!((tens.stress(&c, &id) - s).norm() < 1e-12 * s.norm().max(1.0));
        }
        for d in [-1e-9, 1e-9] {
            let f = M3::from_diagonal(&nalgebra::Vector3::new(1.0 + d, 1.0, 1.0));
            assert!(tens.stress(&(f.transpose() * f), &id).norm() < 1e-3);
        }
    }

    #[test]
    fn usyk_scar_passes_law_checks() {
        check_law(&Usyk::scar(), "scar", 0.08);
    }
    #[test]
    fn guccione_passes_law_checks() {
        check_law(&Usyk::guccione(2e3, 8.0, 2.0, 4.0, 1e6), "guccione", 0.2);
    }
    #[test]
    fn neo_hooke_passes_law_checks() {
        check_law(&NeoHooke::vessels(), "nh", 0.3);
        check_law(
            &NeoHooke::pericardium_basal().deviatoric_part(),
            "nh-dev",
            0.3,
        );
    }

    /// Guccione as a special case of Usyk: the energy equals C/2 (exp(Q) - 1) with Land's Q written
    /// out component by component (docs/benchmarks.md).
    #[test]
    fn guccione_matches_land_formula() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let (cc, bf, bt, bfs) = (2e3, 8.0, 2.0, 4.0);
        let law = Usyk::guccione(cc, bf, bt, bfs, 0.0);
        let f = random_f(&mut rng, 0.2);
        let c = f.transpose() * f;
        let e = (c - M3::identity()) * 0.5; // identity frame: f=x, s=y, n=z
        let q = bf * e[(0, 0)].powi(2)
            + bt * (e[(1, 1)].powi(2) + e[(2, 2)].powi(2) + 2.0 * e[(1, 2)].powi(2))
            + bfs * (2.0 * e[(0, 1)].powi(2) + 2.0 * e[(0, 2)].powi(2));
        let w = 0.5 * cc * (q.exp() - 1.0);
        assert!((law.energy(&c, &M3::identity()) - w).abs() < 1e-9 * w);
    }
}

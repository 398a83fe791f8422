//! Active stress along the fibres (paper eq:Sa, tab:ActiveTension, after Niederer et al. 2011):
//!
//!   S_act = T_a(t, lambda) f0 (x) f0 / lambda^(2m),   lambda = sqrt(f0 . C f0),
//!   T_a = S_peak phi(lambda) tanh^2(t_s / tau_c) tanh^2((t_dur - t_s) / tau_r)  for 0 < t_s < t_dur,
//!   phi = max(tanh(ld (lambda - lambda_0)), 0),  tau_c = tau_c0 + ld_up (1 - phi),
//!   t_s = t - t_a - t_emd,
//!
//! with m = 1 for the paper's form (n_f = 1, n_s = n_n = 0) and m = 0 for Land et al. 2015 problem 3
//! (S_a = T_a f0 (x) f0). A constant prescribed tension (the benchmark) is [`Tension::Constant`].
//! The tangent is exact, including dT_a/dlambda: dS/dE = (g'(lambda) / lambda) (f0 f0)(x)(f0 f0) with
//! g = T_a lambda^(-2m).

use crate::tensor::{M3, T4, T6, outer, voigt};
use nalgebra::Vector3;

/// Parameters of eq:Sa (SI: Pa, s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActiveParams {
    pub lambda0: f64,
    pub t_emd: f64,
    pub s_peak: f64,
    pub t_dur: f64,
    pub tau_c0: f64,
    pub ld: f64,
    pub ld_up: f64,
    pub tau_r: f64,
}

impl ActiveParams {
    fn ventricle(s_peak: f64) -> Self {
        Self {
            lambda0: 0.7,
            t_emd: 0.03,
            s_peak,
            t_dur: 0.54,
            tau_c0: 0.25,
            ld: 5.0,
            ld_up: 0.5,
            tau_r: 0.08,
        }
    }
    fn atrium(s_peak: f64) -> Self {
        Self {
            lambda0: 0.7,
            t_emd: 0.01,
            s_peak,
            t_dur: 0.22,
            tau_c0: 0.06,
            ld: 5.0,
            ld_up: 0.5,
            tau_r: 0.06,
        }
    }
    /// tab:ActiveTension, left ventricle (S_peak 450 kPa).
    pub fn lv() -> Self {
        Self::ventricle(450e3)
    }
    /// tab:ActiveTension, right ventricle (S_peak 900 kPa).
    pub fn rv() -> Self {
        Self::ventricle(900e3)
    }
    /// tab:ActiveTension, left atrium (S_peak 80 kPa).
    pub fn la() -> Self {
        Self::atrium(80e3)
    }
    /// tab:ActiveTension, right atrium (S_peak 50 kPa).
    pub fn ra() -> Self {
        Self::atrium(50e3)
    }

    /// (T_a, dT_a/dlambda) at time t for activation time t_a.
    pub fn tension(&self, t: f64, t_a: f64, lambda: f64) -> (f64, f64) {
        let ts = t - t_a - self.t_emd;
        if !(ts > 0.0 && ts < self.t_dur) {
            return (0.0, 0.0);
        }
        let th = (self.ld * (lambda - self.lambda0)).tanh();
        let (phi, dphi) = if th > 0.0 {
            (th, self.ld * (1.0 - th * th))
        } else {
            (0.0, 0.0)
        };
        let tau_c = self.tau_c0 + self.ld_up * (1.0 - phi);
        let dtau_c = -self.ld_up * dphi;
        let x = ts / tau_c;
        let tx = x.tanh();
        let a = tx * tx;
        // dA/dtau_c = 2 tanh(x) sech^2(x) * (-ts / tau_c^2)
        let da = 2.0 * tx * (1.0 - tx * tx) * (-ts / (tau_c * tau_c));
        let tb = ((self.t_dur - ts) / self.tau_r).tanh();
        let b = tb * tb;
        let t_val = self.s_peak * phi * a * b;
        let dt = self.s_peak * b * (dphi * a + phi * da * dtau_c);
        (t_val, dt)
    }
}

/// Whether S_act carries the 1/lambda^2 factor of the paper's eq:Sa (m = 1) or not (Land, m = 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActiveForm {
    /// S_a = T f0 (x) f0 (Land et al. 2015 problem 3)
    Plain,
    /// S_a = T f0 (x) f0 / lambda_f^2 (paper, n_f = 1)
    OverLambdaSquared,
}

/// How the tension of one element is obtained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Tension {
    None,
    /// Prescribed tension in Pa, independent of stretch.
    Constant(f64),
    /// eq:Sa at time `t` with the element's activation time `t_a`.
    Transient {
        params: ActiveParams,
        t: f64,
        t_a: f64,
    },
}

/// Active S and dS/dE for fibre direction f0 (unit, reference) and right Cauchy-Green tensor C.
pub fn active_stress(tension: &Tension, form: ActiveForm, f0: &Vector3<f64>, c: &M3) -> (M3, T4) {
    let Some((ff, g, k)) = fibre_stress(tension, form, f0, c) else {
        return (M3::zeros(), T4::zeros());
    };
    (ff * g, outer(&ff, &ff) * k)
}

/// f0 f0^T, g and g'(lambda) / lambda of eq:Sa at C (None without tension): S = g f0 f0^T and
/// dS/dE = (g' / lambda) (f0 f0)(x)(f0 f0), shared by both tangent forms.
fn fibre_stress(
    tension: &Tension,
    form: ActiveForm,
    f0: &Vector3<f64>,
    c: &M3,
) -> Option<(M3, f64, f64)> {
    let lam2 = (f0.transpose() * c * f0)[0];
    let lam = lam2.sqrt();
    let (t, dt) = match *tension {
        Tension::None => return None,
        Tension::Constant(t) => (t, 0.0),
        Tension::Transient { params, t, t_a } => params.tension(t, t_a, lam),
    };
    let (g, dg) = match form {
        ActiveForm::Plain => (t, dt),
        ActiveForm::OverLambdaSquared => (t / lam2, dt / lam2 - 2.0 * t / (lam2 * lam)),
    };
    Some((f0 * f0.transpose(), g, dg / lam))
}

/// [`active_stress`] with the tangent in Voigt form (`want_k = false`: S only, tangent zero).
pub fn active_stress6(
    tension: &Tension,
    form: ActiveForm,
    f0: &Vector3<f64>,
    c: &M3,
    want_k: bool,
) -> (M3, T6) {
    let Some((ff, g, k)) = fibre_stress(tension, form, f0, c) else {
        return (M3::zeros(), T6::zeros());
    };
    if !want_k {
        return (ff * g, T6::zeros());
    }
    let f6 = voigt(&ff);
    (ff * g, f6 * f6.transpose() * k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::laws::tests::{random_f, random_rotation};
    use rand::SeedableRng;

    #[test]
    fn tension_derivative_matches_finite_differences_and_vanishes_outside_window() {
        let p = ActiveParams::lv();
        for &(t, lam) in &[(0.1, 1.05), (0.2, 0.9), (0.45, 1.2), (0.3, 0.75)] {
            let (_, d) = p.tension(t, 0.0, lam);
            let h = 1e-7;
            let fd = (p.tension(t, 0.0, lam + h).0 - p.tension(t, 0.0, lam - h).0) / (2.0 * h);
            assert!(
                (fd - d).abs() < 1e-6 * p.s_peak,
                "t={t} lam={lam}: {fd} vs {d}"
            );
        }
        assert_eq!(p.tension(0.02, 0.0, 1.0).0, 0.0); // before t_emd
        assert_eq!(p.tension(0.6, 0.0, 1.0).0, 0.0); // after t_dur + t_emd
        assert_eq!(p.tension(0.2, 0.0, 0.6).0, 0.0); // below lambda_0
        // peak of tanh^2 tanh^2 is below S_peak
        assert!(p.tension(0.3, 0.0, 1.0).0 < p.s_peak);
    }

    #[test]
    fn active_tangent_matches_finite_differences() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for form in [ActiveForm::Plain, ActiveForm::OverLambdaSquared] {
            for tension in [
                Tension::Constant(60e3),
                Tension::Transient {
                    params: ActiveParams::lv(),
                    t: 0.2,
                    t_a: 0.0,
                },
            ] {
                for _ in 0..10 {
                    let r = random_rotation(&mut rng);
                    let f0: Vector3<f64> = r.column(0).into();
                    let f = random_f(&mut rng, 0.15);
                    let c = f.transpose() * f;
                    let (sa, tt) = active_stress(&tension, form, &f0, &c);
                    let (s6, t6) = active_stress6(&tension, form, &f0, &c, true);
                    assert_eq!(s6, sa);
                    assert_eq!(active_stress6(&tension, form, &f0, &c, false).0, sa);
                    assert!((t6 - crate::tensor::t6_of_t4(&tt)).norm() <= 1e-12 * tt.norm());
                    let h = 1e-7;
                    for k in 0..3 {
                        for l in 0..3 {
                            let mut de = M3::zeros();
                            de[(k, l)] += 0.5 * h;
                            de[(l, k)] += 0.5 * h;
                            let sp = active_stress(&tension, form, &f0, &(c + de * 2.0)).0;
                            let sm = active_stress(&tension, form, &f0, &(c - de * 2.0)).0;
                            let fd = (sp - sm) / (2.0 * h);
                            for i in 0..3 {
                                for j in 0..3 {
                                    let an = 0.5
                                        * (tt[(3 * i + j, 3 * k + l)] + tt[(3 * i + j, 3 * l + k)]);
                                    assert!((fd[(i, j)] - an).abs() < 1e-4 * tt.norm().max(1.0));
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

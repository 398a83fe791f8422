//! Newmark / generalized-alpha step of the 3D LV (paper eq:UpdateDisplacement..eq:UpdateAcceleration,
//! beta 0.3, gamma 0.6, Rayleigh damping D = alpha1 M + alpha2 K_0) solved by a modified Newton
//! method with warm starts, built for the strong coupling's repeated tries of one step.
//!
//! With c0 = 1 / (beta h^2), a(u) = c0 (u - u_n - h v_n) - (1 / (2 beta) - 1) a_n and
//! v(u) = v_n + h ((1 - gamma) a_n + gamma a(u)), the step solves
//!
//! ```text
//!   G(u) = (1 - af) R(u; p, t_{n+1}) + af R_n + M (a_m(u) + alpha1 v_f(u)) + alpha2 K_0 v_f(u) = 0
//!   a_m = (1 - am) a(u) + am a_n,   v_f = (1 - af) v(u) + af v_n,   R_n = R(u_n; p_n, t_n)
//!   K_G(u) = (1 - af) (K(u) + c0 (alpha1 gamma h) M + alpha2 gamma h c0 K_0) + (1 - am) c0 M
//! ```
//!
//! am = af = 0 is the paper's Newmark step. [`Integrator::GeneralizedAlpha`] is Chung & Hulbert's
//! (1993) generalized-alpha method in its force-averaged form (the internal and pressure forces
//! averaged between the step's ends, as in Erlicher et al. 2002): am = (2 rho - 1) / (rho + 1),
//! af = rho / (rho + 1), beta = (1 - am + af)^2 / 4, gamma = 1/2 - am + af, second order, with
//! the spectral radius rho (`rho_inf`) at omega h -> infinity. It damps the highest modes by
//! construction, which the coupled chamber needs (docs/verification-lv3d.md, "Mechanism").
//!
//! (R, K: `MechanicsProblem::residual` / `tangent_raw`, internal minus follower-pressure forces and
//! their exact tangent; M the consistent mass; K_0 the internal-force tangent at u_n): the
//! equations of `MechanicsProblem::newmark_step`, against which the tests check this solver.
//!
//! What differs is the iteration:
//! * warm start: a further try of the step just solved (same start state and h, another end
//!   pressure p) starts from the converged u of the last try plus du/dp (p - p_last) when du/dp is
//!   known; a new step starts from the quadratic (Lagrange) extrapolation of the last three start
//!   displacements u_{n-2}, u_{n-1}, u_n of consecutive steps to t_n + h (linear with two; the
//!   constant-acceleration predictor u_n + h v_n + h^2/2 a_n without history): on a synthetic beat
//!   (coarse mesh, 2 ms) the mean log10 |G(guess)| / tol is 7.7 for u_n, 7.3 for the
//!   constant-acceleration predictor, 6.8 linear and 6.2 quadratic
//!   (`predictor_experiment::compare_predictors`);
//! * modified Newton: the last factorized K_G is kept across iterations, tries and steps of the
//!   same h, and refreshed (assembled and factorized at the current iterate) when an update with
//!   it inverts an element or when refreshing is predicted to be cheaper: with the observed
//!   contraction rho of the last stale iteration, the remaining reduction |G| / tol costs
//!   ln(|G| / tol) / ln(1 / rho) residual evaluations and solves, against one tangent assembly and
//!   factorization plus ln(|G| / tol) / ln(1 / rho_f) of them, rho_f the geometric mean of the
//!   contractions observed right after refreshes, all costs measured as the run goes;
//! * dV/dp = (dV/du) du/dp with du/dp = -K_G^{-1} dR/dp from the exact K_G at the converged u (one
//!   tangent assembly, one factorization, one solve), computed only when asked;
//! * exact Newton ([`NewtonMode`]; issue 17, the Newton of crates/mechanics): each iteration
//!   assembles K_G(u) (at a trial point together with its residual) and solves K_G du = -G by
//!   GMRES preconditioned by the held LDL^T (of an earlier iterate, try or step; of the symmetric
//!   part when K_G is not symmetric), refactorized only when GMRES needs more than 10 products;
//!   dV/dp the same way. On the symmetric LV scenes it needs 1.4x fewer iterations but costs
//!   more step time than the modified Newton (a tangent assembly per iteration against a
//!   residual), while its dV/dp is 3x cheaper than a fresh factorization
//!   (docs/performance-mechanics.md); so `Auto` keeps the modified iterations while K_G is
//!   symmetric, switches to exact ones, instead of the general LU, once it is not, and always
//!   takes dV/dp from the exact tangent and GMRES.
//!
//! Converged when |G| <= rtol |f_p| + atol with |f_p| the norm of the reference-configuration
//! pressure load at max(|p|, 1 mmHg) (the scale of `MechanicsProblem`'s own criterion).

use fem::pattern::Pattern;
use fem::solver::{Ldlt, SparseLu, apply_dirichlet};
use mechanics::krylov::gmres;
use mechanics::surface::{area_vector, pos};
use mechanics::{Dynamics, Error, Loads, MechanicsProblem, NewtonOptions, State};
use std::time::Instant;

/// Initial estimate of the contraction of an iteration right after a refresh.
pub const FRESH_RATE_0: f64 = 1e-3;
use super::MMHG;

/// Work counters and wall times (s).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Counters {
    /// step solves (coupling tries)
    pub solves: usize,
    /// Newton updates
    pub iterations: usize,
    pub residuals: usize,
    pub tangents: usize,
    pub factorizations: usize,
    pub triangular_solves: usize,
    /// step solves that needed no update (the warm start was converged)
    pub warm_converged: usize,
    pub residual_s: f64,
    pub tangent_s: f64,
    pub factor_s: f64,
    pub solve_s: f64,
    /// first tries of a step (new start state) and their updates; the other tries' updates
    pub first_tries: usize,
    pub first_try_updates: usize,
    pub retry_updates: usize,
    /// sums of log10(|G(guess)| / tol) over first tries and over the other tries
    pub first_try_log_r0: f64,
    pub retry_log_r0: f64,
    /// sum of ln(contraction) and count of the iterations right after a refresh
    pub fresh_log_rate: f64,
    pub fresh_updates: usize,
}

impl Counters {
    /// Mean wall time of a residual evaluation plus a triangular solve, and of a refresh.
    fn costs(&self) -> (f64, f64) {
        let per = |t: f64, n: usize, d: f64| if n > 0 { t / n as f64 } else { d };
        let res = per(self.residual_s, self.residuals, 1.0);
        let sol = per(self.solve_s, self.triangular_solves, 0.1 * res);
        let refresh = per(
            self.tangent_s + self.factor_s,
            self.factorizations,
            3.0 * res,
        );
        (res + sol, refresh)
    }

    fn fresh_rate(&self) -> f64 {
        if self.fresh_updates > 0 {
            (self.fresh_log_rate / self.fresh_updates as f64).exp()
        } else {
            FRESH_RATE_0
        }
    }
}

/// Newmark data of the current step's start state.
struct Start {
    u_n: Vec<f64>,
    v_n: Vec<f64>,
    a_n: Vec<f64>,
    t: f64,
    h: f64,
    a_off: Vec<f64>,
    v_off: Vec<f64>,
    /// (1 - am) a_off + am a_n and (1 - af) v_off + af v_n: the constant parts of a_m(u), v_f(u)
    am_off: Vec<f64>,
    vf_off: Vec<f64>,
    /// af R(u_n; p_n, t_n) (None when af = 0)
    r_n: Option<Vec<f64>>,
    /// internal-force tangent at u_n (alpha2 != 0 only)
    k0: Option<Vec<f64>>,
}

/// The last converged try of the current step.
struct Last {
    p: f64,
    u: Vec<f64>,
    /// G(u; p) and dG/dp (per Pa) at u: G is affine in p, so a further try's first residual
    /// at u is r + (p' - p) f_p without an evaluation
    r: Vec<f64>,
    f_p: Vec<f64>,
    /// du/dp (m/Pa) at a converged try of this step (`dudp_here`) or of an earlier one
    dudp: Option<Vec<f64>>,
    dudp_here: bool,
}

/// Result of a step solve.
#[derive(Debug, Clone, PartialEq)]
pub struct StepInfo {
    pub state: State,
    pub iterations: usize,
    /// |G| before each update and after the last
    pub residuals: Vec<f64>,
}

/// Time integration of the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Integrator {
    /// Newmark with these beta, gamma (paper: 0.3, 0.6).
    Newmark { beta: f64, gamma: f64 },
    /// Chung-Hulbert generalized-alpha with this rho_inf in [0, 1].
    GeneralizedAlpha { rho_inf: f64 },
}

impl Integrator {
    /// The paper's Newmark values.
    pub const PAPER: Integrator = Integrator::Newmark {
        beta: 0.3,
        gamma: 0.6,
    };

    /// (alpha_m, alpha_f, beta, gamma).
    pub fn coefficients(&self) -> (f64, f64, f64, f64) {
        match *self {
            Integrator::Newmark { beta, gamma } => (0.0, 0.0, beta, gamma),
            Integrator::GeneralizedAlpha { rho_inf: r } => {
                let am = (2.0 * r - 1.0) / (r + 1.0);
                let af = r / (r + 1.0);
                (am, af, 0.25 * (1.0 - am + af).powi(2), 0.5 - am + af)
            }
        }
    }
}

/// Which Newton iteration solves the step equations G(u) = 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NewtonMode {
    /// modified Newton with the stale factorization while K_G is symmetric (measured faster on
    /// the LV scenes: docs/performance-mechanics.md); exact Newton once a non-symmetric K_G is
    /// met; dV/dp by GMRES on the exact tangent with the held factorization
    Auto,
    /// always the modified Newton (the general LU for a non-symmetric K_G; dV/dp from a fresh
    /// factorization)
    Modified,
    /// always exact Newton steps: K_G(u) assembled each iteration, GMRES preconditioned by the
    /// held LDL^T (of K_G or its symmetric part), refactorized when GMRES needs more than
    /// `lagged_krylov_max` (default 10) products
    Exact,
}

/// The step solver (a workspace: factorization, warm-start data; the mechanical state itself is
/// passed in and returned).
pub struct Newmark {
    dynamics: Dynamics,
    /// generalized-alpha weights (0, 0: Newmark)
    alpha_m: f64,
    alpha_f: f64,
    newton: NewtonOptions,
    mass: Vec<f64>,
    transpose_slot: Vec<usize>,
    ldlt: Ldlt,
    lu: Option<SparseLu>,
    lu_active: bool,
    /// the step size of the factorized K_G (None: nothing factorized)
    factored_h: Option<f64>,
    /// a factorization of some K_G is held (a GMRES preconditioner for the exact Newton)
    held: bool,
    mode: NewtonMode,
    /// exact Newton steps (mode Exact, or Auto after a non-symmetric K_G)
    exact: bool,
    endo: Vec<[u32; 3]>,
    /// |f_p| per Pa in the reference configuration
    unit_load: f64,
    start: Option<Start>,
    last: Option<Last>,
    /// (t, u) of up to two earlier start states of consecutive steps, oldest first
    history: Vec<(f64, Vec<f64>)>,
    pub counters: Counters,
}

impl std::fmt::Debug for Newmark {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Newmark({:?})", self.counters)
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

impl Newmark {
    /// A solver for `prob` whose pressure surface 0 is made of the triangles `endo`; `dynamics`
    /// gives the Rayleigh coefficients, `integrator` the time integration (its beta, gamma
    /// replace those of `dynamics`).
    pub fn new(
        prob: &mut MechanicsProblem,
        endo: Vec<[u32; 3]>,
        mut dynamics: Dynamics,
        integrator: Integrator,
        newton: NewtonOptions,
    ) -> Result<Self, Error> {
        let (alpha_m, alpha_f, beta, gamma) = integrator.coefficients();
        dynamics.beta = beta;
        dynamics.gamma = gamma;
        if prob.block() != 3 {
            return Err(Error::Config(
                "the warm-started Newmark solver supports the P1 formulation only".into(),
            ));
        }
        let mass = prob.mass_matrix().to_vec();
        let pat = prob.pattern();
        let ldlt = Ldlt::new(pat)?;
        let cp = pat.symbolic.col_ptr();
        let ri = pat.symbolic.row_idx();
        let mut transpose_slot = vec![0usize; ri.len()];
        for j in 0..pat.n_dofs {
            for k in cp[j]..cp[j + 1] {
                transpose_slot[k] = pat.find(j, ri[k]).expect("symmetric pattern");
            }
        }
        let mut s = Self {
            dynamics,
            alpha_m,
            alpha_f,
            newton,
            mass,
            transpose_slot,
            ldlt,
            lu: None,
            lu_active: false,
            factored_h: None,
            held: false,
            mode: if newton.lagged_krylov_max > 0 {
                NewtonMode::Exact
            } else {
                NewtonMode::Auto
            },
            exact: newton.lagged_krylov_max > 0,
            endo,
            unit_load: 0.0,
            start: None,
            last: None,
            history: Vec::new(),
            counters: Counters::default(),
        };
        let zero = vec![0.0; prob.n_dofs()];
        s.unit_load = norm(&s.pressure_load(prob, &zero));
        Ok(s)
    }

    /// Choose the Newton iteration (`new` picks Exact when `newton.lagged_krylov_max` > 0, else
    /// Auto).
    pub fn set_mode(&mut self, mode: NewtonMode) {
        self.mode = mode;
        self.exact = mode == NewtonMode::Exact;
    }

    /// dR/dp (per Pa) at displacement u: A/3 at each vertex of the pressure triangles, fixed
    /// dofs zeroed.
    fn pressure_load(&self, prob: &MechanicsProblem, u: &[f64]) -> Vec<f64> {
        let mut f = vec![0.0; prob.n_dofs()];
        for t in &self.endo {
            let x = t.map(|a| pos(&prob.mesh.nodes, u, a));
            let (av, _) = area_vector(x);
            for a in t {
                for i in 0..3 {
                    f[3 * *a as usize + i] += av[i] / 3.0;
                }
            }
        }
        for (d, fx) in prob.fixed().iter().enumerate() {
            if *fx {
                f[d] = 0.0;
            }
        }
        f
    }

    fn c0(&self, h: f64) -> f64 {
        1.0 / (self.dynamics.beta * h * h)
    }

    fn same_start(&self, from: &State, h: f64) -> bool {
        self.start.as_ref().is_some_and(|s| {
            s.t == from.t && s.h == h && s.u_n == from.u && s.v_n == from.v && s.a_n == from.a
        })
    }

    fn set_start(&mut self, prob: &MechanicsProblem, from: &State, h: f64) -> Result<(), Error> {
        let (b, g) = (self.dynamics.beta, self.dynamics.gamma);
        let c0 = self.c0(h);
        let nd = from.u.len();
        let a_off: Vec<f64> = (0..nd)
            .map(|i| -c0 * (from.u[i] + h * from.v[i]) - (0.5 / b - 1.0) * from.a[i])
            .collect();
        let v_off: Vec<f64> = (0..nd)
            .map(|i| from.v[i] + h * (1.0 - g) * from.a[i] + h * g * a_off[i])
            .collect();
        let (am, af) = (self.alpha_m, self.alpha_f);
        let am_off: Vec<f64> = (0..nd)
            .map(|i| (1.0 - am) * a_off[i] + am * from.a[i])
            .collect();
        let vf_off: Vec<f64> = (0..nd)
            .map(|i| (1.0 - af) * v_off[i] + af * from.v[i])
            .collect();
        let r_n = if af != 0.0 {
            let mut r = prob.residual(&from.u, &from.loads)?;
            r.iter_mut().for_each(|x| *x *= af);
            Some(r)
        } else {
            None
        };
        let k0 = if self.dynamics.alpha2 != 0.0 {
            let l0 = Loads {
                pressures: vec![0.0; from.loads.pressures.len().max(1)],
                activation: from.loads.activation.clone(),
            };
            Some(prob.tangent_raw(&from.u, &l0)?.1)
        } else {
            None
        };
        // displacement history of consecutive steps (the previous start is u_{n-1})
        match self.start.take() {
            Some(old) if old.t < from.t && (old.t + old.h - from.t).abs() <= 1e-9 * old.h => {
                self.history.push((old.t, old.u_n));
                if self.history.len() > 2 {
                    self.history.remove(0);
                }
            }
            _ => self.history.clear(),
        }
        // keep du/dp of the previous step as a predictor for the next one
        let dudp = self.last.take().and_then(|l| l.dudp);
        self.last = dudp.map(|d| Last {
            p: f64::NAN,
            u: vec![],
            r: vec![],
            f_p: vec![],
            dudp: Some(d),
            dudp_here: false,
        });
        self.start = Some(Start {
            u_n: from.u.clone(),
            v_n: from.v.clone(),
            a_n: from.a.clone(),
            t: from.t,
            h,
            a_off,
            v_off,
            am_off,
            vf_off,
            r_n,
            k0,
        });
        Ok(())
    }

    /// G(u) with fixed dofs zeroed.
    fn residual(
        &mut self,
        prob: &MechanicsProblem,
        u: &[f64],
        loads: &Loads,
    ) -> Result<Vec<f64>, Error> {
        let t0 = Instant::now();
        let r = prob.residual(u, loads)?;
        self.complete_residual(prob, u, r, t0)
    }

    /// G(u) and K_G(u) from one assembly (the exact Newton's trial points).
    fn residual_and_kg(
        &mut self,
        prob: &MechanicsProblem,
        u: &[f64],
        loads: &Loads,
    ) -> Result<(Vec<f64>, Vec<f64>), Error> {
        let t0 = Instant::now();
        let (r, kv) = prob.tangent_raw(u, loads)?;
        let kv = self.complete_kg(prob, kv, t0);
        let r = self.complete_residual(prob, u, r, Instant::now())?;
        Ok((r, kv))
    }

    /// G(u) from the internal minus pressure forces `r` at u.
    fn complete_residual(
        &mut self,
        prob: &MechanicsProblem,
        u: &[f64],
        mut r: Vec<f64>,
        t0: Instant,
    ) -> Result<Vec<f64>, Error> {
        let st = self.start.as_ref().expect("start set");
        let (am, af) = (self.alpha_m, self.alpha_f);
        if let Some(r_n) = &st.r_n {
            r.iter_mut()
                .zip(r_n)
                .for_each(|(a, b)| *a = (1.0 - af) * *a + b);
        }
        let c0 = self.c0(st.h);
        let gc = self.dynamics.gamma * st.h * c0;
        let (cam, cvf) = ((1.0 - am) * c0, (1.0 - af) * gc);
        let a1 = self.dynamics.alpha1;
        let n = u.len();
        let mix: Vec<f64> = (0..n)
            .map(|i| (cam * u[i] + st.am_off[i]) + a1 * (cvf * u[i] + st.vf_off[i]))
            .collect();
        let mut y = vec![0.0; n];
        prob.pattern().mul_vec(&self.mass, &mix, &mut y);
        r.iter_mut().zip(&y).for_each(|(a, b)| *a += b);
        if let Some(k0) = &st.k0 {
            let v: Vec<f64> = (0..n).map(|i| cvf * u[i] + st.vf_off[i]).collect();
            prob.pattern().mul_vec(k0, &v, &mut y);
            let a2 = self.dynamics.alpha2;
            r.iter_mut().zip(&y).for_each(|(a, b)| *a += a2 * b);
        }
        for (d, f) in prob.fixed().iter().enumerate() {
            if *f {
                r[d] = 0.0;
            }
        }
        self.counters.residuals += 1;
        self.counters.residual_s += t0.elapsed().as_secs_f64();
        if r.iter().any(|x| !x.is_finite()) {
            return Err(Error::NonFinite);
        }
        Ok(r)
    }

    /// Assemble and factorize K_G at u.
    fn refresh(&mut self, prob: &MechanicsProblem, u: &[f64], loads: &Loads) -> Result<(), Error> {
        self.factored_h = None;
        let kv = self.assemble_kg(prob, u, loads)?;
        self.factor_kg(prob.pattern(), &kv, false)
    }

    /// K_G at u (Dirichlet rows and columns replaced by the identity).
    fn assemble_kg(
        &mut self,
        prob: &MechanicsProblem,
        u: &[f64],
        loads: &Loads,
    ) -> Result<Vec<f64>, Error> {
        let t0 = Instant::now();
        let (_, kv) = prob.tangent_raw(u, loads)?;
        Ok(self.complete_kg(prob, kv, t0))
    }

    /// K_G from the internal minus pressure force tangent `kv`.
    fn complete_kg(&mut self, prob: &MechanicsProblem, mut kv: Vec<f64>, t0: Instant) -> Vec<f64> {
        let st = self.start.as_ref().expect("start set");
        let c0 = self.c0(st.h);
        let (am, af) = (self.alpha_m, self.alpha_f);
        let cm = c0 * ((1.0 - am) + (1.0 - af) * self.dynamics.alpha1 * self.dynamics.gamma * st.h);
        if af != 0.0 {
            kv.iter_mut().for_each(|k| *k *= 1.0 - af);
        }
        kv.iter_mut()
            .zip(&self.mass)
            .for_each(|(k, m)| *k += cm * m);
        if let Some(k0) = &st.k0 {
            let ck = (1.0 - af) * self.dynamics.alpha2 * self.dynamics.gamma * st.h * c0;
            kv.iter_mut().zip(k0).for_each(|(k, m)| *k += ck * m);
        }
        apply_dirichlet(prob.pattern(), &mut kv, None, prob.fixed(), None);
        self.counters.tangents += 1;
        self.counters.tangent_s += t0.elapsed().as_secs_f64();
        kv
    }

    /// Factorize K_G = `kv` of the current step: LDL^T when symmetric; otherwise LDL^T of the
    /// symmetric part when `symmetric_part` (a preconditioner for GMRES on `kv`), else the LU.
    fn factor_kg(
        &mut self,
        pattern: &Pattern,
        kv: &[f64],
        symmetric_part: bool,
    ) -> Result<(), Error> {
        let t1 = Instant::now();
        let h = self.start.as_ref().expect("start set").h;
        self.factored_h = None;
        let vmax = kv.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        let asym = kv
            .iter()
            .zip(&self.transpose_slot)
            .fold(0.0f64, |a, (v, &t)| a.max((v - kv[t]).abs()));
        let sym;
        if asym > 1e-12 * vmax && self.mode == NewtonMode::Auto && !self.exact {
            // a non-symmetric K_G: exact Newton from now on instead of the general LU
            self.exact = true;
        }
        let kf = if asym <= 1e-12 * vmax {
            kv
        } else if symmetric_part || self.exact {
            sym = kv
                .iter()
                .zip(&self.transpose_slot)
                .map(|(v, &t)| 0.5 * (v + kv[t]))
                .collect::<Vec<f64>>();
            &sym
        } else {
            &[][..]
        };
        if !kf.is_empty() && self.ldlt.factor(kf).is_ok() {
            self.lu_active = false;
        } else {
            if self.lu.is_none() {
                self.lu = Some(SparseLu::new(pattern)?);
            }
            self.lu.as_mut().unwrap().factor(kv)?;
            self.lu_active = true;
        }
        self.factored_h = Some(h);
        self.held = true;
        self.counters.factorizations += 1;
        self.counters.factor_s += t1.elapsed().as_secs_f64();
        Ok(())
    }

    /// Exact Newton direction: x with |kv x - b| <= tol by GMRES on K_G = `kv`, preconditioned by
    /// the factorization held (of an earlier iterate, try, step or step size) when it converges
    /// in `lagged_krylov_max` products; otherwise `kv` (its symmetric part) is factorized and
    /// preconditions GMRES (exact in one product when symmetric), the LU as the last resort.
    fn exact_direction(
        &mut self,
        pattern: &Pattern,
        kv: &[f64],
        b: &[f64],
        tol: f64,
    ) -> Result<(Vec<f64>, bool), Error> {
        let nmax = match self.newton.lagged_krylov_max {
            0 => 10,
            n => n,
        };
        if self.held && !self.lu_active {
            let t0 = Instant::now();
            let ldlt = &self.ldlt;
            let mut products = 0;
            let (x, o) = gmres(
                b,
                tol,
                nmax,
                nmax,
                |x, y| pattern.mul_vec(kv, x, y),
                |v| {
                    products += 1;
                    ldlt.solve_in_place(v)
                },
            )?;
            self.counters.triangular_solves += products;
            self.counters.solve_s += t0.elapsed().as_secs_f64();
            if o.converged {
                return Ok((x, false));
            }
        }
        self.factor_kg(pattern, kv, true)?;
        let t0 = Instant::now();
        let out = if self.lu_active {
            let mut x = b.to_vec();
            self.lu.as_ref().unwrap().solve_in_place(&mut x)?;
            self.counters.triangular_solves += 1;
            Ok((x, true))
        } else {
            let ldlt = &self.ldlt;
            let mut products = 0;
            let (x, o) = gmres(
                b,
                tol,
                100,
                50,
                |x, y| pattern.mul_vec(kv, x, y),
                |v| {
                    products += 1;
                    ldlt.solve_in_place(v)
                },
            )?;
            self.counters.triangular_solves += products;
            if o.converged {
                Ok((x, true))
            } else {
                // GMRES preconditioned by the symmetric part stalled: not a Newton step
                Err(Error::NotConverged {
                    iters: o.iterations,
                    residual: o.residual,
                    history: vec![],
                })
            }
        };
        self.counters.solve_s += t0.elapsed().as_secs_f64();
        out
    }

    fn solve(&mut self, rhs: &mut [f64]) -> Result<(), Error> {
        let t0 = Instant::now();
        if self.lu_active {
            self.lu.as_ref().unwrap().solve_in_place(rhs)?;
        } else {
            self.ldlt.solve_in_place(rhs)?;
        }
        self.counters.triangular_solves += 1;
        self.counters.solve_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// One Newmark step from `from` over `h` to `loads` (pressure on surface 0, activation at
    /// the step's end). `prob`'s state is not used or changed except through its evaluations.
    pub fn step(
        &mut self,
        prob: &MechanicsProblem,
        from: &State,
        h: f64,
        loads: &Loads,
    ) -> Result<StepInfo, Error> {
        let first = !self.same_start(from, h);
        if first {
            self.set_start(prob, from, h)?;
            self.counters.first_tries += 1;
        }
        if self.factored_h != Some(h) {
            self.factored_h = None;
        }
        self.counters.solves += 1;
        let p = loads.pressures[0];
        let st = self.start.as_ref().unwrap();
        enum Guess {
            Evaluate(Vec<f64>),
            Known(Vec<f64>, Vec<f64>),
        }
        let guess = match &self.last {
            Some(l) if !l.u.is_empty() => match &l.dudp {
                Some(d) if l.dudp_here => {
                    Guess::Evaluate(l.u.iter().zip(d).map(|(u, d)| u + d * (p - l.p)).collect())
                }
                _ => Guess::Known(
                    l.u.clone(),
                    l.r.iter()
                        .zip(&l.f_p)
                        .map(|(r, f)| r + (p - l.p) * f)
                        .collect(),
                ),
            },
            _ if !self.history.is_empty() => {
                // Lagrange extrapolation through (t_k, u_k) of the history and (t_n, u_n)
                let mut pts: Vec<(f64, &[f64])> = self
                    .history
                    .iter()
                    .map(|(t, u)| (*t, u.as_slice()))
                    .collect();
                pts.push((st.t, &st.u_n));
                let tn = st.t + h;
                let w: Vec<f64> = (0..pts.len())
                    .map(|i| {
                        (0..pts.len())
                            .filter(|&j| j != i)
                            .map(|j| (tn - pts[j].0) / (pts[i].0 - pts[j].0))
                            .product()
                    })
                    .collect();
                Guess::Evaluate(
                    (0..from.u.len())
                        .map(|d| pts.iter().zip(&w).map(|(p, w)| w * p.1[d]).sum())
                        .collect(),
                )
            }
            _ => Guess::Evaluate(
                (0..from.u.len())
                    .map(|i| st.u_n[i] + h * st.v_n[i] + 0.5 * h * h * st.a_n[i])
                    .collect(),
            ),
        };
        let (mut u, mut r) = match guess {
            Guess::Known(u, r) => (u, r),
            Guess::Evaluate(g) => match self.residual(prob, &g, loads) {
                Ok(r) => (g, r),
                Err(Error::Inverted { .. } | Error::NonFinite) => {
                    let u = from.u.clone();
                    let r = self.residual(prob, &u, loads)?;
                    (u, r)
                }
                Err(e) => return Err(e),
            },
        };
        let opts = self.newton;
        let tol = opts.rtol * self.unit_load * p.abs().max(MMHG) + opts.atol;
        let mut rn = norm(&r);
        let lr0 = (rn / tol).max(1e-300).log10();
        if first {
            self.counters.first_try_log_r0 += lr0;
        } else {
            self.counters.retry_log_r0 += lr0;
        }
        let mut history = vec![rn];
        // whether the factorization was made at the current iterate
        let mut fresh = false;
        // exact Newton: K_G at the current iterate when it came with its residual
        let mut kv_at_u: Option<Vec<f64>> = None;
        let mut it = 0;
        while rn > tol {
            if it >= opts.max_iter {
                return Err(Error::NotConverged {
                    iters: it,
                    residual: rn,
                    history,
                });
            }
            if self.exact {
                // exact Newton: K_G(u) assembled, its system solved by GMRES preconditioned by
                // the held factorization; linear tolerance as in MechanicsProblem's Newton
                let kv = match kv_at_u.take() {
                    Some(kv) => kv,
                    None => self.assemble_kg(prob, &u, loads)?,
                };
                let hmax = history.iter().fold(0.0f64, |a, &b| a.max(b));
                let tol_lin = ((rn / hmax).min(1e-6) * rn).max(0.1 * tol);
                let b: Vec<f64> = r.iter().map(|x| -x).collect();
                let (du, fresh) = self.exact_direction(prob.pattern(), &kv, &b, tol_lin)?;
                let mut alpha = 1.0;
                let mut halvings = 0;
                // the trial's tangent comes with its residual (one assembly) unless the step is
                // predicted to converge: linear residual |K du + r| <= tol_lin, plus the
                // quadratic term estimated from the last contraction
                let predicted = tol_lin + rn * (rn / history[history.len().max(2) - 2]);
                let with_kg = it > 0 && predicted > tol || it == 0 && rn > 1e3 * tol;
                let (ut, rt, rtn) = loop {
                    let ut: Vec<f64> = u.iter().zip(&du).map(|(a, b)| a + alpha * b).collect();
                    let ev = if with_kg {
                        self.residual_and_kg(prob, &ut, loads).map(|(r, k)| {
                            kv_at_u = Some(k);
                            r
                        })
                    } else {
                        self.residual(prob, &ut, loads)
                    };
                    match ev {
                        Ok(rt) => {
                            let rtn = norm(&rt);
                            if rtn < 1e8 * history[0].max(opts.atol) {
                                break (ut, rt, rtn);
                            }
                            kv_at_u = None;
                        }
                        Err(Error::Inverted { .. } | Error::NonFinite) => {}
                        Err(e) => return Err(e),
                    }
                    if halvings >= opts.max_halvings {
                        return Err(Error::NotConverged {
                            iters: it + 1,
                            residual: rn,
                            history,
                        });
                    }
                    halvings += 1;
                    alpha *= 0.5;
                };
                let rate = rtn / rn;
                if fresh && rate > 0.0 {
                    self.counters.fresh_log_rate += rate.ln().max(-30.0);
                    self.counters.fresh_updates += 1;
                }
                u = ut;
                r = rt;
                rn = rtn;
                history.push(rn);
                it += 1;
                continue;
            }
            if self.factored_h.is_none() {
                self.refresh(prob, &u, loads)?;
                fresh = true;
            }
            let mut du: Vec<f64> = r.iter().map(|x| -x).collect();
            self.solve(&mut du)?;
            let mut alpha = 1.0;
            let mut halvings = 0;
            let accepted = loop {
                let ut: Vec<f64> = u.iter().zip(&du).map(|(a, b)| a + alpha * b).collect();
                match self.residual(prob, &ut, loads) {
                    Ok(rt) => {
                        let rtn = norm(&rt);
                        if rtn < 1e8 * history[0].max(opts.atol) {
                            break Some((ut, rt, rtn));
                        }
                    }
                    Err(Error::Inverted { .. } | Error::NonFinite) => {}
                    Err(e) => return Err(e),
                }
                if !fresh {
                    // a stale matrix: refresh at u before cutting the step
                    self.refresh(prob, &u, loads)?;
                    fresh = true;
                    du = r.iter().map(|x| -x).collect();
                    self.solve(&mut du)?;
                    continue;
                }
                if halvings >= opts.max_halvings {
                    break None;
                }
                halvings += 1;
                alpha *= 0.5;
            };
            let Some((ut, rt, rtn)) = accepted else {
                return Err(Error::NotConverged {
                    iters: it + 1,
                    residual: rn,
                    history,
                });
            };
            let rate = rtn / rn;
            if fresh && rate > 0.0 {
                self.counters.fresh_log_rate += rate.ln().max(-30.0);
                self.counters.fresh_updates += 1;
            }
            u = ut;
            r = rt;
            rn = rtn;
            history.push(rn);
            it += 1;
            if rn > tol && !fresh {
                // stale matrix: refresh when predicted cheaper
                let need = (rn / tol).ln();
                let (c_it, c_ref) = self.counters.costs();
                let n_stale = if rate < 1.0 {
                    (need / -rate.ln()).ceil()
                } else {
                    f64::INFINITY
                };
                let n_fresh = (need / -self.counters.fresh_rate().ln()).ceil().max(1.0);
                // also when the stale rate would use up half the iteration budget (the cost
                // model's wall times vary with the machine's load)
                if c_ref + n_fresh * c_it < n_stale * c_it
                    || it as f64 + n_stale > 0.5 * opts.max_iter as f64
                {
                    self.factored_h = None;
                }
            } else if rn > tol && (rate >= 0.5 || rate.is_nan()) {
                // a fresh matrix that hardly contracts: plain Newton
                self.factored_h = None;
            }
            fresh = false;
        }
        self.counters.iterations += it;
        if first {
            self.counters.first_try_updates += it;
        } else {
            self.counters.retry_updates += it;
        }
        if it == 0 {
            self.counters.warm_converged += 1;
        }
        let st = self.start.as_ref().unwrap();
        let c0 = self.c0(h);
        let g = self.dynamics.gamma;
        let a: Vec<f64> = (0..u.len()).map(|i| c0 * u[i] + st.a_off[i]).collect();
        let v: Vec<f64> = (0..u.len())
            .map(|i| g * h * c0 * u[i] + st.v_off[i])
            .collect();
        let (dudp, dudp_here) = match self.last.take() {
            Some(l) => (l.dudp, l.dudp_here),
            None => (None, false),
        };
        let mut f_p = self.pressure_load(prob, &u);
        f_p.iter_mut().for_each(|x| *x *= 1.0 - self.alpha_f);
        self.last = Some(Last {
            p,
            u: u.clone(),
            r,
            f_p,
            dudp,
            dudp_here,
        });
        Ok(StepInfo {
            state: State {
                u,
                v,
                a,
                t: from.t + h,
                loads: loads.clone(),
            },
            iterations: it,
            residuals: history,
        })
    }

    /// dV_0/dp_0 (m^3/Pa) of the step that ended in `end` (state of the step of size `h`), from
    /// the exact K_G at end.u; `prob`'s state must be `end` (for the volume gradient). With
    /// alpha2 != 0 the step's start must be the current one (K_0).
    pub fn dvolume_dpressure(
        &mut self,
        prob: &MechanicsProblem,
        end: &State,
        h: f64,
    ) -> Result<f64, Error> {
        let matches = self
            .start
            .as_ref()
            .is_some_and(|s| s.h == h && (s.t + h - end.t).abs() <= 1e-12 * (1.0 + end.t.abs()));
        if !matches {
            if self.dynamics.alpha2 != 0.0 {
                return Err(Error::Config(
                    "dV/dp with stiffness-proportional damping needs the step's start state".into(),
                ));
            }
            // only h enters K_G without K_0: a start record with this h
            let from = State {
                t: end.t - h,
                ..end.clone()
            };
            self.set_start(prob, &from, h)?;
            self.last = None;
        }
        let s = 1.0 - self.alpha_f;
        let mut dudp: Vec<f64> = self
            .pressure_load(prob, &end.u)
            .iter()
            .map(|x| -s * x)
            .collect();
        if self.exact || self.mode == NewtonMode::Auto {
            // exact K_G at end.u, solved by GMRES with the held factorization (to 1e-10)
            let kv = self.assemble_kg(prob, &end.u, &end.loads)?;
            let tol = 1e-10 * norm(&dudp);
            dudp = self.exact_direction(prob.pattern(), &kv, &dudp, tol)?.0;
        } else {
            self.refresh(prob, &end.u, &end.loads)?;
            self.solve(&mut dudp)?;
        }
        let g = prob.cavity_volume_gradient(0);
        let dvdp = g.iter().zip(&dudp).map(|(a, b)| a * b).sum::<f64>();
        match &mut self.last {
            Some(l) if matches && l.u == end.u => {
                l.dudp = Some(dudp);
                l.dudp_here = true;
            }
            _ => {}
        }
        Ok(dvdp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solid::{MMHG as PA_PER_MMHG, SolidLv, SolidSpec};
    use mechanics::Activation;

    fn lv(rayleigh: [f64; 2], newmark_newton: NewtonMode) -> SolidLv {
        SolidLv::new(SolidSpec {
            mesh: [2, 6, 8],
            unloading: false,
            rayleigh,
            integrator: Integrator::PAPER,
            newmark_newton,
            ..Default::default()
        })
        .unwrap()
    }

    /// Order of accuracy, a convergence rate against the same solver at h = 0.125 ms: the cavity
    /// volume after a pressure pulse (8 + 6 sin(2 pi t / 16 ms) mmHg, 16 ms) converges with order 2
    /// for generalized-alpha (rho_inf 0.5: measured 2.24, 2.17) and with order 1 asymptotically for
    /// the paper's Newmark (gamma 0.6 > 1/2: measured 1.51, 1.45 at these steps, decreasing).
    #[test]
    fn generalized_alpha_is_second_order() {
        let t_end = 0.016;
        let pulse = |t: f64| 8.0 + 6.0 * (2.0 * std::f64::consts::PI * t / t_end).sin();
        for (integrator, range) in [
            (Integrator::GeneralizedAlpha { rho_inf: 0.5 }, 1.8..2.5),
            (Integrator::PAPER, 0.8..1.6),
        ] {
            let mut lv = SolidLv::new(SolidSpec {
                mesh: [2, 6, 8],
                unloading: false,
                rayleigh: [500.0, 0.0],
                integrator,
                ..Default::default()
            })
            .unwrap();
            let st0 = lv.initial_state(8.0, 0.0).unwrap().state;
            let mut volume = |h: f64| {
                let mut st = st0.clone();
                let mut v = 0.0;
                for k in 0..(t_end / h).round() as usize {
                    let s = lv.step(&st, h, pulse((k + 1) as f64 * h)).unwrap();
                    v = s.volume;
                    st = s.state;
                }
                v
            };
            let v_ref = volume(1.25e-4);
            let e: Vec<f64> = [2e-3, 1e-3, 5e-4]
                .iter()
                .map(|&h| (volume(h) - v_ref).abs())
                .collect();
            let orders = [(e[0] / e[1]).log2(), (e[1] / e[2]).log2()];
            eprintln!("{integrator:?}: errors {e:?} mL, orders {orders:?}");
            assert!(
                orders.iter().all(|o| range.contains(o)),
                "{integrator:?}: orders {orders:?}, want {range:?}"
            );
        }
    }

    /// The warm-started Newton, modified (stale factorization) and exact (lagged factorization
    /// and GMRES), reaches the same step solution as the full Newton of
    /// `MechanicsProblem::newmark_step` (an independent implementation of the same equations),
    /// for a first try and for further tries of the same step at other pressures, with and
    /// without stiffness-proportional damping, in diastole and during contraction.
    #[test]
    fn matches_mechanics_newmark_step() {
        for (rayleigh, krylov) in [
            ([500.0, 0.0], NewtonMode::Modified),
            ([500.0, 0.005], NewtonMode::Modified),
            ([500.0, 0.0], NewtonMode::Exact),
            ([500.0, 0.005], NewtonMode::Exact),
        ] {
            let mut lv = lv(rayleigh, krylov);
            let mut st = lv.initial_state(8.0, 0.0).unwrap().state;
            let h = 2e-3;
            let mut worst: f64 = 0.0;
            for (k, p) in [8.0, 8.3, 8.3001, 7.9, 12.0].into_iter().enumerate() {
                // contraction: march to 0.22 s before the last pressures
                if k == 3 {
                    while st.t < 0.22 {
                        st = lv.step(&st, 5e-3, 8.0).unwrap().state;
                    }
                }
                let loads = Loads {
                    pressures: vec![p * PA_PER_MMHG],
                    activation: Activation::Time(st.t + h),
                };
                let ours = lv
                    .newmark
                    .as_mut()
                    .unwrap()
                    .step(&lv.prob, &st, h, &loads)
                    .unwrap();
                lv.prob.restore_state(&st);
                lv.prob.newmark_step(h, &loads).unwrap();
                let theirs = lv.prob.save_state();
                let du = ours.state.u.iter().zip(&theirs.u);
                // relative to the step's displacement increment (zero for the first, static step)
                let scale = norm(
                    &theirs
                        .u
                        .iter()
                        .zip(&st.u)
                        .map(|(a, b)| a - b)
                        .collect::<Vec<_>>(),
                )
                .max(1e-30);
                let err = norm(&du.map(|(a, b)| a - b).collect::<Vec<_>>()) / scale;
                let ea = norm(
                    &ours
                        .state
                        .a
                        .iter()
                        .zip(&theirs.a)
                        .map(|(a, b)| a - b)
                        .collect::<Vec<_>>(),
                ) / norm(&theirs.a).max(1e-30);
                eprintln!(
                    "rayleigh {rayleigh:?} {krylov:?} t {:.3} p {p}: {} updates, |du| rel {err:.2e}, |da| rel {ea:.2e}",
                    st.t, ours.iterations
                );
                worst = worst.max(err).max(ea);
            }
            assert!(worst < 1e-6, "{worst}");
        }
    }
}

#[cfg(test)]
mod predictor_experiment {
    use super::*;
    use crate::solid::{MMHG as PA, SolidLv, SolidSpec};
    use mechanics::Activation;

    /// Not a check: prints |G(guess)| / tol of candidate first-try predictors along a synthetic
    /// beat (cargo test --release predictor_experiment -- --ignored --nocapture).
    #[test]
    #[ignore]
    fn compare_predictors() {
        let mut lv = SolidLv::new(SolidSpec {
            mesh: [2, 8, 12],
            unloading: false,
            rayleigh: [500.0, 0.0],
            ..Default::default()
        })
        .unwrap();
        let mut st = lv.initial_state(8.0, 0.0).unwrap().state;
        let h = 2e-3;
        let pr = |t: f64| {
            8.0 + 100.0 * (((t - 0.25) / 0.3).clamp(0.0, 1.0) * std::f64::consts::PI).sin()
        };
        let mut hist: Vec<Vec<f64>> = vec![];
        let mut sums = [0.0f64; 5];
        let mut n = 0;
        while st.t < 0.6 {
            let p = pr(st.t + h);
            let loads = Loads {
                pressures: vec![p * PA],
                activation: Activation::Time(st.t + h),
            };
            let nm = lv.newmark.as_mut().unwrap();
            if !nm.same_start(&st, h) {
                nm.set_start(&lv.prob, &st, h).unwrap();
            }
            let tol = 1e-10 * nm.unit_load * p.abs().max(MMHG);
            let cands: Vec<Vec<f64>> = {
                let nd = st.u.len();
                let mut c = vec![st.u.clone()];
                c.push(
                    (0..nd)
                        .map(|i| st.u[i] + h * st.v[i] + 0.5 * h * h * st.a[i])
                        .collect(),
                );
                let nh = hist.len();
                if nh >= 1 {
                    c.push((0..nd).map(|i| 2.0 * st.u[i] - hist[nh - 1][i]).collect());
                }
                if nh >= 2 {
                    c.push(
                        (0..nd)
                            .map(|i| 3.0 * st.u[i] - 3.0 * hist[nh - 1][i] + hist[nh - 2][i])
                            .collect(),
                    );
                    let a: Vec<f64> = (0..nd)
                        .map(|i| st.u[i] + h * st.v[i] + 0.5 * h * h * st.a[i])
                        .collect();
                    c.push(
                        (0..nd)
                            .map(|i| 0.5 * a[i] + 0.5 * (2.0 * st.u[i] - hist[nh - 1][i]))
                            .collect(),
                    );
                }
                c
            };
            if cands.len() == 5 {
                for (k, c) in cands.iter().enumerate() {
                    let r = nm
                        .residual(&lv.prob, c, &loads)
                        .map(|r| norm(&r))
                        .unwrap_or(f64::INFINITY);
                    sums[k] += (r / tol).log10();
                }
                n += 1;
            }
            let next = lv.step(&st, h, p).unwrap().state;
            hist.push(st.u.clone());
            st = next;
        }
        eprintln!(
            "mean log10 |G|/tol over {n} steps: u_n {:.2}, Newmark const-acc {:.2}, linear {:.2}, quadratic {:.2}, mix {:.2}",
            sums[0] / n as f64,
            sums[1] / n as f64,
            sums[2] / n as f64,
            sums[3] / n as f64,
            sums[4] / n as f64
        );
    }
}

#[cfg(test)]
mod parts_benchmark {
    use super::*;
    use crate::solid::{MMHG as PA, SolidLv, SolidSpec};
    use mechanics::Activation;
    use std::time::Instant;

    /// Not a check: wall time of one residual, tangent, factorization and triangular solve of the
    /// default-mesh step, with faer's default and sequential parallelism
    /// (cargo test --release parts_benchmark -- --ignored --nocapture).
    #[test]
    #[ignore]
    fn time_the_parts() {
        let mut lv = SolidLv::new(SolidSpec {
            mesh: [4, 16, 24],
            scale: 3.8,
            unloading: false,
            edpvr_max_pressure: 0.0,
            rayleigh: [500.0, 0.0],
            ..Default::default()
        })
        .unwrap();
        let st = lv.initial_state(8.0, 0.0).unwrap().state;
        let h = 2e-3;
        let loads = Loads {
            pressures: vec![9.0 * PA],
            activation: Activation::Time(h),
        };
        let nm = lv.newmark.as_mut().unwrap();
        nm.set_start(&lv.prob, &st, h).unwrap();
        let n = 20;
        for par in [
            faer::Par::rayon(0),
            faer::Par::Seq,
            faer::Par::rayon(0),
            faer::Par::Seq,
        ] {
            faer::set_global_parallelism(par);
            let t = Instant::now();
            for _ in 0..n {
                nm.residual(&lv.prob, &st.u, &loads).unwrap();
            }
            let tr = t.elapsed().as_secs_f64() / n as f64;
            let t = Instant::now();
            for _ in 0..n {
                nm.refresh(&lv.prob, &st.u, &loads).unwrap();
            }
            let tf = t.elapsed().as_secs_f64() / n as f64;
            let mut x = vec![1.0; st.u.len()];
            let t = Instant::now();
            for _ in 0..n {
                nm.solve(&mut x).unwrap();
            }
            let ts = t.elapsed().as_secs_f64() / n as f64;
            eprintln!(
                "{par:?}: {} dofs, residual {:.1} ms, tangent + factorization {:.1} ms, solve {:.2} ms (LU {})",
                st.u.len(),
                tr * 1e3,
                tf * 1e3,
                ts * 1e3,
                nm.lu_active
            );
        }
    }
}

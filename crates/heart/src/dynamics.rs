//! The time step of the four-chamber solid with N cavities: Newmark (paper
//! eq:UpdateDisplacement..eq:UpdateAcceleration) or Chung-Hulbert generalized-alpha in the
//! force-averaged form that the coupled 3D LV uses (docs/verification-lv3d.md, "Mechanism"), with
//! Rayleigh damping alpha1 M + alpha2 K_0, solved by exact Newton whose linear systems reuse one
//! stale factorization:
//!
//! ```text
//!   a(u) = c0 (u - u_n - h v_n) - (1/(2 beta) - 1) a_n,   v(u) = v_n + h ((1 - gamma) a_n + gamma a(u))
//!   G(u) = (1 - af) R(u; p, t_{n+1}) + af R(u_n; p_n, t_n) + M (a_m(u) + alpha1 v_f(u))
//!          + alpha2 K_0 v_f(u) = 0
//!   a_m = (1 - am) a(u) + am a_n,   v_f = (1 - af) v(u) + af v_n,   c0 = 1 / (beta h^2)
//!   K_G = (1 - af) (K(u) + alpha2 gamma h c0 K_0) + c0 ((1 - am) + (1 - af) alpha1 gamma h) M
//! ```
//!
//! (R, K: `MechanicsProblem::tangent_raw`, internal + follower pressure on every cavity + the
//! pericardial contact, with the exact, non-symmetric tangent; K_0 the tangent at u_n without
//! the pressures: the paper's stiffness-proportional damping, as in
//! `MechanicsProblem::newmark_step`.)
//!
//! Both formulations of `crates/mechanics`: P1 (3 dofs per node) and the locking-free averaged
//! nodal pressure (ANP, `Formulation::AveragedNodalPressure`): there R(u) already contains the
//! nodal volumetric forces, and the tangent comes as the saddle matrix [K W^T; W -D^{-1}] with one
//! scaled pressure unknown per node, whose Schur complement K + W^T D W is the exact tangent of
//! R(u). The linear systems are solved in that 4-dof layout (right-hand sides with zero pressure
//! rows); the factor (1 - af) scales the whole saddle matrix, which scales its Schur complement,
//! and M acts on the displacement rows only. With ANP, K_0 keeps only the element (isochoric)
//! part, as in `MechanicsProblem::newmark_step`. Each Newton direction solves
//! K_G du = -G by GMRES on the true K_G, preconditioned by the LDL^T of the symmetric part of a
//! K_G of an earlier iterate, try or step (`fem::solver::Ldlt`: its symbolic factorization is
//! made once; its numeric factor is kept in single precision, a preconditioner only); a new
//! numeric factorization is made only when GMRES needs more than `lag_max` products. So every step is an exact Newton step (quadratic rate) and the mass-dominated K_G
//! is factored a few times per beat rather than per iteration (docs/performance-mechanics.md,
//! "Warm starts in Newmark steps").
//!
//! dV_k/dp_l = grad V_k . du/dp_l, du/dp_l = -(1 - af) K_G^{-1} dR/dp_l at the converged u, from
//! the tangent assembled there (exact, by the same preconditioned GMRES; no factorization). The N
//! columns run through GMRES together (`mechanics::krylov::gmres_block`): each iteration applies
//! the factor to all columns still running in one triangular solve with several right-hand
//! sides, which reads the factor once.
//! Further tries of the same step (other end pressures) start from u_last + du/dp (p - p_last);
//! a new step from the quadratic extrapolation of the last start displacements.

use crate::{HeartError, Result};
use fem::solver::{Ldlt, SparseLu, apply_dirichlet};
use mechanics::surface::{Cavity, area_vector, pos};
use mechanics::{Error, Loads, MechanicsProblem, State};
use std::time::Instant;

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

/// Options of the step solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOptions {
    pub integrator: Integrator,
    /// Rayleigh mass coefficient alpha1 (1/s)
    pub alpha1: f64,
    /// Rayleigh stiffness coefficient alpha2 (s), on K_0 (module comment); 0: none
    pub alpha2: f64,
    /// converged when |G| <= rtol |f(p)| + atol, |f(p)| the reference pressure load at
    /// max(|p_k|, 1 mmHg) per cavity
    pub rtol: f64,
    pub atol: f64,
    pub max_iter: usize,
    pub max_halvings: usize,
    /// GMRES products allowed with a stale factorization before factoring anew
    pub lag_max: usize,
    /// dV/dp: each column du/dp_l is solved to |K_G x - b_l| <= dvdp_rtol |b_l|. Why 1e-8 is
    /// enough: the master's Newton on p with a Jacobian off by ~1e-8 relative converges as the
    /// exact one; and a further try starting from u + du/dp dp has the predictor's second-order
    /// error ~ |f| dp^2 / p plus the linear error dvdp_rtol |f| dp, the first larger unless dp
    /// < 1e-7 p, and a try converges at its start (|G| <= rtol |f|) only for dp below ~1e-5 p,
    /// where the linear error is ~1e-13 |f|. Measured on the coarse four-chamber body: the
    /// N x N equal to 1e-11's to 9 digits and the same Newton iterations
    /// (docs/performance-fourchamber.md, "Block dV/dp")
    pub dvdp_rtol: f64,
    /// keep the preconditioning LDL^T in single precision (`fem::solver::Ldlt::new_single`):
    /// GMRES still solves the true f64 K_G to its tolerance, so the steps converge to the same
    /// tolerances; each preconditioner application reads half the bytes (about 3 x faster on the
    /// default LV mesh) for about one more GMRES product per solve. A single-precision
    /// factorization that breaks down is retried in double precision, then as the general LU
    pub single_precision_factor: bool,
}

impl Default for StepOptions {
    fn default() -> Self {
        Self {
            integrator: Integrator::GeneralizedAlpha { rho_inf: 0.5 },
            alpha1: 500.0,
            alpha2: 0.0,
            rtol: 1e-10,
            atol: 1e-14,
            max_iter: 25,
            max_halvings: 8,
            lag_max: 10,
            dvdp_rtol: 1e-8,
            single_precision_factor: true,
        }
    }
}

/// Work counters and wall times (s) since the stepper was built.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Counters {
    pub solves: usize,
    pub iterations: usize,
    /// residual + tangent evaluations of G, K_G
    pub assemblies: usize,
    /// evaluations of G alone: start candidates, and the iterates of further tries that are
    /// expected to converge (their tangent is made only if dV/dp is asked for)
    pub residuals: usize,
    pub factorizations: usize,
    /// GMRES products, one per right-hand side and iteration
    pub gmres_products: usize,
    /// preconditioner applications: each serves all right-hand sides still running (the N
    /// dV/dp columns go together), so this is at most `gmres_products`
    pub block_solves: usize,
    /// Newton steps halved (inverted element or wild divergence)
    pub halvings: usize,
    pub assembly_s: f64,
    pub factor_s: f64,
    pub krylov_s: f64,
    pub dvdp_s: f64,
}

/// The factorization a Stepper holds.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Held {
    /// LDL^T of the symmetric part (single precision if `single_precision_factor`)
    Ldlt,
    /// LDL^T of the symmetric part in double precision, after a single-precision one broke down
    Ldlt64,
    /// general LU
    Lu,
}

struct Start {
    state: State,
    h: f64,
    a_off: Vec<f64>,
    v_off: Vec<f64>,
    am_off: Vec<f64>,
    vf_off: Vec<f64>,
    r_n: Option<Vec<f64>>,
    /// K_0 on the pattern (alpha2 != 0 only)
    k0: Option<Vec<f64>>,
    /// K_0 transposed (`Pattern::mul_vec_rows`)
    k0_t: Option<Vec<f64>>,
}

struct Last {
    p: Vec<f64>,
    u: Vec<f64>,
    /// K_G at u (Dirichlet applied); None: not made yet (made when dV/dp is asked for)
    kv: Option<Vec<f64>>,
    /// du/dp_l (m/Pa) at u
    dudp: Option<Vec<Vec<f64>>>,
}

/// Result of one step solve.
#[derive(Debug, Clone, PartialEq)]
pub struct StepInfo {
    pub state: State,
    pub iterations: usize,
    /// |G| before each update and after the last
    pub residuals: Vec<f64>,
}

/// The step solver: a workspace (factorization, warm-start data); the mechanical state is passed
/// in and returned, so a coupling master can roll back by keeping the old state.
pub struct Stepper {
    pub opts: StepOptions,
    alpha_m: f64,
    alpha_f: f64,
    beta: f64,
    gamma: f64,
    /// dofs per node of the linear systems: 3 (P1) or 4 (ANP)
    blk: usize,
    /// fixed-dof mask in the displacement layout (3 per node)
    fixed3: Vec<bool>,
    mass: Vec<f64>,
    /// the mass values transposed (`Pattern::mul_vec_rows`)
    mass_t: Vec<f64>,
    transpose_slot: Vec<usize>,
    ldlt: Ldlt,
    /// double-precision LDL^T, made when a single-precision factorization breaks down
    ldlt64: Option<Ldlt>,
    lu: Option<SparseLu>,
    /// which factorization is held
    held: Option<Held>,
    cavities: Vec<Cavity>,
    /// |f| per Pa of each cavity in the reference configuration
    unit_load: Vec<f64>,
    start: Option<Start>,
    last: Option<Last>,
    /// (t, u) of up to two earlier start states of consecutive steps, oldest first
    history: Vec<(f64, Vec<f64>)>,
    pub counters: Counters,
}

impl std::fmt::Debug for Stepper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Stepper({:?})", self.counters)
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl Stepper {
    /// A solver for `prob` (P1 or ANP) whose pressure surfaces, the boundary tags `surfaces` (those of
    /// its `Bcs::pressure_surfaces`), are the cavities, in the order of the pressures.
    pub fn new(
        prob: &mut MechanicsProblem,
        surfaces: &[Vec<i32>],
        opts: StepOptions,
    ) -> Result<Self> {
        let blk = prob.block();
        if blk != 3 && blk != 4 {
            return Err(HeartError::Mechanics(Error::Config(format!(
                "step solver: {blk} dofs per node (P1: 3, ANP: 4)"
            ))));
        }
        if !(opts.alpha2 >= 0.0 && opts.alpha2.is_finite()) {
            return Err(HeartError::Mechanics(Error::Config(format!(
                "Rayleigh alpha2 = {} s: must be finite and >= 0",
                opts.alpha2
            ))));
        }
        let nn = prob.mesh.n_nodes();
        let fixed3: Vec<bool> = (0..3 * nn)
            .map(|i| prob.fixed()[blk * (i / 3) + i % 3])
            .collect();
        let (alpha_m, alpha_f, beta, gamma) = opts.integrator.coefficients();
        if !(beta > 0.0 && gamma > 0.0 && alpha_f < 1.0 && alpha_m < 1.0) {
            return Err(HeartError::Mechanics(Error::Config(format!(
                "time integration {:?}: coefficients (am {alpha_m}, af {alpha_f}, beta {beta}, gamma {gamma}) out of range",
                opts.integrator
            ))));
        }
        let mass = prob.mass_matrix().to_vec();
        let pat = prob.pattern();
        let ldlt = if opts.single_precision_factor {
            Ldlt::new_single(pat)
        } else {
            Ldlt::new(pat)
        }
        .map_err(Error::from)?;
        let transpose_slot = pat.transpose_slots();
        let mass_t = pat.transpose_values(&mass, &transpose_slot);
        let cavities = surfaces
            .iter()
            .map(|tags| {
                let mut tris = Vec::new();
                for t in tags {
                    tris.extend(prob.mesh.boundary_triangles(*t).map_err(Error::from)?);
                }
                Ok(Cavity::new(tris))
            })
            .collect::<Result<Vec<_>>>()?;
        let mut s = Self {
            opts,
            alpha_m,
            alpha_f,
            beta,
            gamma,
            blk,
            fixed3,
            mass,
            mass_t,
            transpose_slot,
            ldlt,
            ldlt64: None,
            lu: None,
            held: None,
            cavities,
            unit_load: vec![],
            start: None,
            last: None,
            history: vec![],
            counters: Counters::default(),
        };
        let zero = vec![0.0; prob.n_dofs()];
        s.unit_load = (0..s.cavities.len())
            .map(|k| norm(&s.pressure_load(prob, k, &zero)))
            .collect();
        Ok(s)
    }

    pub fn n_cavities(&self) -> usize {
        self.cavities.len()
    }

    /// Cavity volumes (m^3) at displacement u of the reference `prob.mesh.nodes`.
    pub fn volumes(&self, prob: &MechanicsProblem, u: &[f64]) -> Vec<f64> {
        self.cavities
            .iter()
            .map(|c| c.volume(&prob.mesh.nodes, u, None))
            .collect()
    }

    /// dR/dp_k (per Pa) at u: A/3 at each vertex of the cavity's triangles, fixed dofs zeroed.
    fn pressure_load(&self, prob: &MechanicsProblem, k: usize, u: &[f64]) -> Vec<f64> {
        let mut f = vec![0.0; prob.n_dofs()];
        for t in &self.cavities[k].tris {
            let x = t.map(|a| pos(&prob.mesh.nodes, u, a));
            let (av, _) = area_vector(x);
            for a in t {
                for i in 0..3 {
                    f[3 * *a as usize + i] += av[i] / 3.0;
                }
            }
        }
        for (d, fx) in self.fixed3.iter().enumerate() {
            if *fx {
                f[d] = 0.0;
            }
        }
        f
    }

    /// Displacement layout (3 per node) -> system layout (`blk` per node, pressure rows 0).
    fn expand(&self, x: &[f64]) -> Vec<f64> {
        if self.blk == 3 {
            return x.to_vec();
        }
        let mut y = vec![0.0; self.blk * (x.len() / 3)];
        for (i, v) in x.iter().enumerate() {
            y[self.blk * (i / 3) + i % 3] = *v;
        }
        y
    }

    /// System layout -> displacement layout.
    fn compress(&self, y: &[f64]) -> Vec<f64> {
        if self.blk == 3 {
            return y.to_vec();
        }
        let n = y.len() / self.blk;
        (0..3 * n).map(|i| y[self.blk * (i / 3) + i % 3]).collect()
    }

    /// y = A x for a matrix A on the pattern, given by its transposed values `a_t`, and x, y in
    /// the displacement layout (the rows in parallel, bitwise `Pattern::mul_vec` of A).
    fn mul3(&self, prob: &MechanicsProblem, a_t: &[f64], x: &[f64]) -> Vec<f64> {
        if self.blk == 3 {
            let mut y = vec![0.0; x.len()];
            prob.pattern().mul_vec_rows(a_t, x, &mut y);
            return y;
        }
        let xe = self.expand(x);
        let mut y = vec![0.0; xe.len()];
        prob.pattern().mul_vec_rows(a_t, &xe, &mut y);
        self.compress(&y)
    }

    fn c0(&self, h: f64) -> f64 {
        1.0 / (self.beta * h * h)
    }

    fn same_start(&self, from: &State, h: f64) -> bool {
        self.start
            .as_ref()
            .is_some_and(|s| s.h == h && s.state == *from)
    }

    fn set_start(&mut self, prob: &MechanicsProblem, from: &State, h: f64) -> Result<()> {
        let (b, g, am, af) = (self.beta, self.gamma, self.alpha_m, self.alpha_f);
        let c0 = self.c0(h);
        let nd = from.u.len();
        let a_off: Vec<f64> = (0..nd)
            .map(|i| -c0 * (from.u[i] + h * from.v[i]) - (0.5 / b - 1.0) * from.a[i])
            .collect();
        let v_off: Vec<f64> = (0..nd)
            .map(|i| from.v[i] + h * (1.0 - g) * from.a[i] + h * g * a_off[i])
            .collect();
        let am_off = (0..nd)
            .map(|i| (1.0 - am) * a_off[i] + am * from.a[i])
            .collect();
        let vf_off = (0..nd)
            .map(|i| (1.0 - af) * v_off[i] + af * from.v[i])
            .collect();
        // K_0 (alpha2 != 0) comes with the residual without the pressures at u_n; R(u_n) is that
        // plus the pressure loads, so one element pass gives both
        let mut r0 = None;
        let k0 = if self.opts.alpha2 != 0.0 {
            let t0 = Instant::now();
            let l0 = Loads {
                pressures: vec![0.0; from.loads.pressures.len()],
                activation: from.loads.activation.clone(),
            };
            let (r, mut k0) = prob.tangent_raw(&from.u, &l0)?;
            if af != 0.0 {
                let mut r = self.compress(&r);
                for (k, &p) in from.loads.pressures.iter().enumerate() {
                    if p != 0.0 {
                        let f = self.pressure_load(prob, k, &from.u);
                        r.iter_mut().zip(&f).for_each(|(a, b)| *a += p * b);
                    }
                }
                for (d, fx) in self.fixed3.iter().enumerate() {
                    if *fx {
                        r[d] = 0.0;
                    }
                }
                r0 = Some(r);
            }
            if self.blk == 4 {
                // ANP: the element (isochoric) part only, as MechanicsProblem::newmark_step
                let pat = prob.pattern();
                let cp = pat.symbolic.col_ptr();
                let ri = pat.symbolic.row_idx();
                for j in 0..pat.n_dofs {
                    for k in cp[j]..cp[j + 1] {
                        if j % 4 == 3 || ri[k] % 4 == 3 {
                            k0[k] = 0.0;
                        }
                    }
                }
            }
            self.counters.assembly_s += t0.elapsed().as_secs_f64();
            Some(k0)
        } else {
            None
        };
        let r_n = if af != 0.0 {
            let t0 = Instant::now();
            let mut r = match r0 {
                Some(r) => r,
                None => prob.residual(&from.u, &from.loads)?,
            };
            self.counters.assembly_s += t0.elapsed().as_secs_f64();
            r.iter_mut().for_each(|x| *x *= af);
            Some(r)
        } else {
            None
        };
        match self.start.take() {
            Some(old)
                if old.state.t < from.t && (old.state.t + old.h - from.t).abs() <= 1e-9 * old.h =>
            {
                self.history.push((old.state.t, old.state.u));
                if self.history.len() > 2 {
                    self.history.remove(0);
                }
            }
            _ => self.history.clear(),
        }
        self.last = None;
        let k0_t = k0
            .as_ref()
            .map(|k| prob.pattern().transpose_values(k, &self.transpose_slot));
        self.start = Some(Start {
            state: from.clone(),
            h,
            a_off,
            v_off,
            am_off,
            vf_off,
            r_n,
            k0,
            k0_t,
        });
        Ok(())
    }

    /// Turns the static residual r(u) at t_{n+1} into G(u): the alpha_f mix with r_n, the mass
    /// and Rayleigh-mass terms at the alpha-weighted state, fixed dofs zeroed. Shared by
    /// `system` and `residual_norm` so that both see the same G.
    fn add_inertia(&self, prob: &MechanicsProblem, u: &[f64], r: &mut [f64]) {
        let st = self.start.as_ref().expect("start set");
        let (am, af) = (self.alpha_m, self.alpha_f);
        let c0 = self.c0(st.h);
        let gc = self.gamma * st.h * c0;
        let a1 = self.opts.alpha1;
        if let Some(r_n) = &st.r_n {
            r.iter_mut()
                .zip(r_n)
                .for_each(|(a, b)| *a = (1.0 - af) * *a + b);
        }
        let mix: Vec<f64> = (0..u.len())
            .map(|i| {
                ((1.0 - am) * c0 * u[i] + st.am_off[i])
                    + a1 * ((1.0 - af) * gc * u[i] + st.vf_off[i])
            })
            .collect();
        let y = self.mul3(prob, &self.mass_t, &mix);
        r.iter_mut().zip(&y).for_each(|(a, b)| *a += b);
        if let Some(k0) = &st.k0_t {
            let vf: Vec<f64> = (0..u.len())
                .map(|i| (1.0 - af) * gc * u[i] + st.vf_off[i])
                .collect();
            let y = self.mul3(prob, k0, &vf);
            let a2 = self.opts.alpha2;
            r.iter_mut().zip(&y).for_each(|(a, b)| *a += a2 * b);
        }
        for (d, f) in self.fixed3.iter().enumerate() {
            if *f {
                r[d] = 0.0;
            }
        }
    }

    /// G(u) and K_G(u) (fixed dofs eliminated).
    fn system(
        &mut self,
        prob: &MechanicsProblem,
        u: &[f64],
        loads: &Loads,
    ) -> std::result::Result<(Vec<f64>, Vec<f64>), Error> {
        let t0 = Instant::now();
        let st = self.start.as_ref().expect("start set");
        let (r, mut kv) = prob.tangent_raw(u, loads)?;
        let mut r = self.compress(&r);
        self.add_inertia(prob, u, &mut r);
        let (am, af) = (self.alpha_m, self.alpha_f);
        let c0 = self.c0(st.h);
        let a1 = self.opts.alpha1;
        let fixed = prob.fixed();
        let cm = c0 * ((1.0 - am) + (1.0 - af) * a1 * self.gamma * st.h);
        kv.iter_mut()
            .zip(&self.mass)
            .for_each(|(k, m)| *k = (1.0 - af) * *k + cm * m);
        if let Some(k0) = &st.k0 {
            let ck = (1.0 - af) * self.opts.alpha2 * self.gamma * st.h * c0;
            kv.iter_mut().zip(k0).for_each(|(k, m)| *k += ck * m);
        }
        apply_dirichlet(prob.pattern(), &mut kv, None, fixed, None);
        self.counters.assemblies += 1;
        self.counters.assembly_s += t0.elapsed().as_secs_f64();
        if r.iter().any(|x| !x.is_finite()) {
            return Err(Error::NonFinite);
        }
        Ok((r, kv))
    }

    /// G(u) without the tangent (for choosing a start, and for iterates expected to converge).
    fn residual_g(
        &mut self,
        prob: &MechanicsProblem,
        u: &[f64],
        loads: &Loads,
    ) -> std::result::Result<Vec<f64>, Error> {
        let t0 = Instant::now();
        let mut r = prob.residual(u, loads)?;
        self.add_inertia(prob, u, &mut r);
        self.counters.residuals += 1;
        self.counters.assembly_s += t0.elapsed().as_secs_f64();
        if r.iter().any(|x| !x.is_finite()) {
            return Err(Error::NonFinite);
        }
        Ok(r)
    }

    /// G(u), and K_G(u) unless `lazy` and |G(u)| <= tol (then K_G is made only when needed).
    #[allow(clippy::type_complexity)]
    fn evaluate(
        &mut self,
        prob: &MechanicsProblem,
        u: &[f64],
        loads: &Loads,
        lazy: bool,
        tol: f64,
    ) -> std::result::Result<(Vec<f64>, Option<Vec<f64>>), Error> {
        if lazy {
            let r = self.residual_g(prob, u, loads)?;
            if norm(&r) <= tol {
                return Ok((r, None));
            }
        }
        let (r, kv) = self.system(prob, u, loads)?;
        Ok((r, Some(kv)))
    }

    /// Factor K_G: LDL^T of its symmetric part, the general LU if that breaks down.
    fn factor(&mut self, prob: &MechanicsProblem, kv: &[f64]) -> std::result::Result<(), Error> {
        let t0 = Instant::now();
        self.held = None;
        let sym: Vec<f64> = kv
            .iter()
            .zip(&self.transpose_slot)
            .map(|(v, &t)| 0.5 * (v + kv[t]))
            .collect();
        let single_ok = self.ldlt.factor(&sym).is_ok();
        if !single_ok && self.ldlt.is_single() && self.ldlt64.is_none() {
            self.ldlt64 = Some(Ldlt::new(prob.pattern())?);
        }
        if single_ok {
            self.held = Some(Held::Ldlt);
        } else if self.ldlt.is_single() && self.ldlt64.as_mut().unwrap().factor(&sym).is_ok() {
            self.held = Some(Held::Ldlt64);
        } else {
            if self.lu.is_none() {
                self.lu = Some(SparseLu::new(prob.pattern())?);
            }
            self.lu.as_mut().unwrap().factor(kv)?;
            self.held = Some(Held::Lu);
        }
        self.counters.factorizations += 1;
        self.counters.factor_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// Replace the k columns of the block v (column-major) by M^{-1} v.
    fn precondition(&self, v: &mut [f64], k: usize) -> std::result::Result<(), Error> {
        match self.held {
            Some(Held::Ldlt) => self.ldlt.solve_block_in_place(v, k)?,
            Some(Held::Ldlt64) => self.ldlt64.as_ref().unwrap().solve_block_in_place(v, k)?,
            Some(Held::Lu) => self.lu.as_ref().unwrap().solve_block_in_place(v, k)?,
            None => return Err(Error::Config("no factorization held".into())),
        }
        Ok(())
    }

    /// GMRES on the columns `bs` together (`mechanics::krylov::gmres_block`), each to its own
    /// tolerance, at most `max` products each: the solutions of those that converged.
    fn gmres(
        &mut self,
        prob: &MechanicsProblem,
        kv: &[f64],
        bs: &[&[f64]],
        tols: &[f64],
        max: usize,
    ) -> std::result::Result<Vec<Option<Vec<f64>>>, Error> {
        let t0 = Instant::now();
        let pat = prob.pattern();
        let mut blocks = 0;
        // K_G x row by row in parallel from the transposed values (bitwise the column-wise
        // product `Pattern::mul_block`)
        let kv_t = pat.transpose_values(kv, &self.transpose_slot);
        let n = pat.n_dofs;
        let out = mechanics::krylov::gmres_block(
            bs,
            tols,
            max,
            max.min(50),
            |x, y, k| {
                for c in 0..k {
                    pat.mul_vec_rows(&kv_t, &x[c * n..(c + 1) * n], &mut y[c * n..(c + 1) * n]);
                }
            },
            |v, k| {
                blocks += 1;
                self.precondition(v, k)
            },
        )?;
        self.counters.block_solves += blocks;
        self.counters.krylov_s += t0.elapsed().as_secs_f64();
        Ok(out
            .into_iter()
            .map(|(x, o)| {
                self.counters.gmres_products += o.iterations;
                o.converged.then_some(x)
            })
            .collect())
    }

    /// Solve K_G x = b to |K_G x - b| <= tol: GMRES with the held factorization, else a fresh
    /// one (GMRES again on the LDL^T of the symmetric part; a direct solve with the LU).
    fn linear_solve(
        &mut self,
        prob: &MechanicsProblem,
        kv: &[f64],
        b: &[f64],
        tol: f64,
    ) -> std::result::Result<Vec<f64>, Error> {
        Ok(self
            .linear_solve_multi(prob, kv, &[b.to_vec()], &[tol])?
            .pop()
            .unwrap())
    }

    /// [`Self::linear_solve`] for several right-hand sides (displacement layout), all columns
    /// together.
    fn linear_solve_multi(
        &mut self,
        prob: &MechanicsProblem,
        kv: &[f64],
        bs: &[Vec<f64>],
        tols: &[f64],
    ) -> std::result::Result<Vec<Vec<f64>>, Error> {
        if self.blk == 3 {
            return self.linear_solve_sys(prob, kv, bs, tols);
        }
        let be: Vec<Vec<f64>> = bs.iter().map(|b| self.expand(b)).collect();
        let x = self.linear_solve_sys(prob, kv, &be, tols)?;
        Ok(x.iter().map(|x| self.compress(x)).collect())
    }

    /// [`Self::linear_solve_multi`] in the system layout: each column as a single solve would
    /// go (GMRES with the held factorization up to `lag_max` products, else a fresh
    /// factorization and GMRES again, else the LU), the columns of each stage together, the
    /// first column alone in the first stage.
    fn linear_solve_sys(
        &mut self,
        prob: &MechanicsProblem,
        kv: &[f64],
        bs: &[Vec<f64>],
        tols: &[f64],
    ) -> std::result::Result<Vec<Vec<f64>>, Error> {
        let mut xs: Vec<Option<Vec<f64>>> = vec![None; bs.len()];
        let open = |xs: &[Option<Vec<f64>>]| -> Vec<usize> {
            (0..xs.len()).filter(|&i| xs[i].is_none()).collect()
        };
        if self.held.is_some() {
            // the first column alone decides whether the held factorization still serves (as
            // in a single solve); only then do the others try it, together: trying all of them
            // on a factorization that fails would waste lag_max products per column
            let first = self.gmres(prob, kv, &[&bs[0]], &tols[..1], self.opts.lag_max)?;
            xs[0] = first.into_iter().next().unwrap();
            if xs[0].is_some() && bs.len() > 1 {
                let refs: Vec<&[f64]> = bs[1..].iter().map(|b| b.as_slice()).collect();
                let out = self.gmres(prob, kv, &refs, &tols[1..], self.opts.lag_max)?;
                for (x, o) in xs[1..].iter_mut().zip(out) {
                    *x = o;
                }
            }
        }
        let rest = open(&xs);
        if rest.is_empty() {
            return Ok(xs.into_iter().map(Option::unwrap).collect());
        }
        self.factor(prob, kv)?;
        if self.held != Some(Held::Lu) {
            let refs: Vec<&[f64]> = rest.iter().map(|&i| bs[i].as_slice()).collect();
            let t: Vec<f64> = rest.iter().map(|&i| tols[i]).collect();
            let out = self.gmres(prob, kv, &refs, &t, 200)?;
            for (&i, o) in rest.iter().zip(out) {
                xs[i] = o;
            }
        }
        let rest = open(&xs);
        if !rest.is_empty() {
            if self.held != Some(Held::Lu) {
                if self.lu.is_none() {
                    self.lu = Some(SparseLu::new(prob.pattern())?);
                }
                let t0 = Instant::now();
                self.lu.as_mut().unwrap().factor(kv)?;
                self.held = Some(Held::Lu);
                self.counters.factorizations += 1;
                self.counters.factor_s += t0.elapsed().as_secs_f64();
            }
            let mut block: Vec<f64> = rest.iter().flat_map(|&i| bs[i].iter().copied()).collect();
            self.precondition(&mut block, rest.len())?;
            let n = bs[0].len();
            for (q, &i) in rest.iter().enumerate() {
                xs[i] = Some(block[q * n..(q + 1) * n].to_vec());
            }
        }
        Ok(xs.into_iter().map(Option::unwrap).collect())
    }

    fn tolerance(&self, p: &[f64]) -> f64 {
        let f: f64 = p
            .iter()
            .zip(&self.unit_load)
            .map(|(p, f)| (p.abs().max(crate::MMHG) * f).powi(2))
            .sum::<f64>()
            .sqrt();
        self.opts.rtol * f + self.opts.atol
    }

    /// Start candidates of a solve: a further try starts from the last try (plus du/dp (p -
    /// p_last)); a new step from whichever of the constant-acceleration predictor, the
    /// extrapolation of the start displacements and u_n has the smallest |G|, the first of equal
    /// ones (in a sudden change, such as the onset of tension or the first step from a static
    /// state, the predictors overshoot).
    fn guesses(&self, from: &State, h: f64, p: &[f64]) -> Vec<Vec<f64>> {
        if let Some(l) = &self.last {
            let mut u = l.u.clone();
            if let Some(d) = &l.dudp {
                for (k, dk) in d.iter().enumerate() {
                    let dp = p[k] - l.p[k];
                    u.iter_mut().zip(dk).for_each(|(a, b)| *a += b * dp);
                }
            }
            return vec![u];
        }
        let ca: Vec<f64> = (0..from.u.len())
            .map(|i| from.u[i] + h * from.v[i] + 0.5 * h * h * from.a[i])
            .collect();
        if !self.history.is_empty() {
            let mut pts: Vec<(f64, &[f64])> = self
                .history
                .iter()
                .map(|(t, u)| (*t, u.as_slice()))
                .collect();
            pts.push((from.t, &from.u));
            let tn = from.t + h;
            let w: Vec<f64> = (0..pts.len())
                .map(|i| {
                    (0..pts.len())
                        .filter(|&j| j != i)
                        .map(|j| (tn - pts[j].0) / (pts[i].0 - pts[j].0))
                        .product()
                })
                .collect();
            let ex = (0..from.u.len())
                .map(|d| pts.iter().zip(&w).map(|(p, w)| w * p.1[d]).sum())
                .collect();
            // the constant-acceleration predictor first: it has the smallest |G| in most steps
            // (564 of the 600 steps of a coarse ANP LV beat; the extrapolation in 35, u_n in 1)
            return vec![ca, ex, from.u.clone()];
        }
        vec![ca, from.u.clone()]
    }

    /// One step from `from` over `h` to `loads` (one pressure per cavity at t + h, activation at
    /// t + h). `prob` is only evaluated (its own state is not used or changed).
    pub fn step(
        &mut self,
        prob: &MechanicsProblem,
        from: &State,
        h: f64,
        loads: &Loads,
    ) -> std::result::Result<StepInfo, Error> {
        if loads.pressures.len() != self.cavities.len() {
            return Err(Error::Config(format!(
                "{} pressures for {} cavities",
                loads.pressures.len(),
                self.cavities.len()
            )));
        }
        if !self.same_start(from, h) {
            self.set_start(prob, from, h).map_err(|e| match e {
                HeartError::Mechanics(e) => e,
                e => Error::Config(e.to_string()),
            })?;
        }
        self.counters.solves += 1;
        let p = &loads.pressures;
        let tol = self.tolerance(p);
        // A further try of a step (other pressures) usually converges at its start or after one
        // update, and is usually accepted, so that nothing asks for its tangent: its iterates
        // get G first and K_G only when they have not converged (the first try of a step is
        // followed by a dV/dp request, which needs K_G at its solution)
        let lazy = self.last.is_some();
        let mut cands = self.guesses(from, h, p);
        // G and K_G of the chosen start when it is the first candidate (see below)
        let mut first_eval: Option<(Vec<f64>, Vec<f64>)> = None;
        let mut u = if cands.len() == 1 {
            cands.pop().unwrap()
        } else {
            // several candidates only for the first try of a step, which is not lazy: the
            // first candidate (the one chosen in most steps, see `guesses`) gets G and K_G from
            // one element pass, which is then the start's evaluation; the others G alone. The
            // start is the same as choosing among G-only evaluations (the residual of the
            // tangent pass is bitwise the residual pass's), one G-only pass fewer per step
            let mut best: Option<(usize, Vec<f64>, f64)> = None;
            for (i, g) in cands.into_iter().enumerate() {
                let res = if i == 0 && !lazy {
                    self.system(prob, &g, loads).map(|(r, k)| {
                        let n = norm(&r);
                        first_eval = Some((r, k));
                        n
                    })
                } else {
                    self.residual_g(prob, &g, loads).map(|r| norm(&r))
                };
                match res {
                    Ok(n) if n.is_finite() && best.as_ref().is_none_or(|b| n < b.2) => {
                        best = Some((i, g, n))
                    }
                    Ok(_) | Err(Error::Inverted { .. } | Error::NonFinite) => {}
                    Err(e) => return Err(e),
                }
            }
            match best {
                Some((i, g, _)) => {
                    if i != 0 {
                        first_eval = None;
                    }
                    g
                }
                None => {
                    first_eval = None;
                    from.u.clone()
                }
            }
        };
        let (mut r, mut kv) = match first_eval.take() {
            Some((r, k)) => (r, Some(k)),
            None => match self.evaluate(prob, &u, loads, lazy, tol) {
                Ok(x) => x,
                Err(Error::Inverted { .. } | Error::NonFinite) => {
                    u = from.u.clone();
                    self.evaluate(prob, &u, loads, lazy, tol)?
                }
                Err(e) => return Err(e),
            },
        };
        let mut rn = norm(&r);
        let mut history = vec![rn];
        let mut it = 0;
        while rn > tol {
            if it >= self.opts.max_iter {
                return Err(Error::NotConverged {
                    iters: it,
                    residual: rn,
                    history,
                });
            }
            let hmax = history.iter().fold(0.0f64, |a, &b| a.max(b));
            let eta = (rn / hmax).min(1e-4);
            let b: Vec<f64> = r.iter().map(|x| -x).collect();
            let k = match kv.take() {
                Some(k) => k,
                None => self.system(prob, &u, loads)?.1,
            };
            let du = self.linear_solve(prob, &k, &b, (eta * rn).max(0.1 * tol))?;
            let mut alpha = 1.0;
            let mut accepted = None;
            for _ in 0..=self.opts.max_halvings {
                let ut: Vec<f64> = u.iter().zip(&du).map(|(a, b)| a + alpha * b).collect();
                match self.evaluate(prob, &ut, loads, lazy, tol) {
                    Ok((rt, kt)) => {
                        let rtn = norm(&rt);
                        if rtn < 1e8 * history[0].max(self.opts.atol) {
                            accepted = Some((ut, rt, kt, rtn));
                            break;
                        }
                    }
                    Err(Error::Inverted { .. } | Error::NonFinite) => {}
                    Err(e) => return Err(e),
                }
                alpha *= 0.5;
                self.counters.halvings += 1;
            }
            let Some((ut, rt, kt, rtn)) = accepted else {
                return Err(Error::NotConverged {
                    iters: it + 1,
                    residual: rn,
                    history,
                });
            };
            u = ut;
            r = rt;
            kv = kt;
            rn = rtn;
            history.push(rn);
            it += 1;
        }
        self.counters.iterations += it;
        let st = self.start.as_ref().unwrap();
        let c0 = self.c0(h);
        let a: Vec<f64> = (0..u.len()).map(|i| c0 * u[i] + st.a_off[i]).collect();
        let v: Vec<f64> = (0..u.len())
            .map(|i| self.gamma * h * c0 * u[i] + st.v_off[i])
            .collect();
        let dudp = self.last.take().and_then(|l| l.dudp);
        self.last = Some(Last {
            p: p.clone(),
            u: u.clone(),
            kv,
            dudp: None,
        });
        // keep the previous try's du/dp as a predictor until this one's is asked for
        if let (Some(l), Some(d)) = (self.last.as_mut(), dudp) {
            l.dudp = Some(d);
            l.p = p.clone();
        }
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

    /// The N x N dV_k/dp_l (m^3/Pa) of the last converged step solve, whose end state is `end`:
    /// exact (the tangent at the converged u), by GMRES with the held factorization.
    pub fn dvolume_dpressure(
        &mut self,
        prob: &MechanicsProblem,
        end: &State,
    ) -> std::result::Result<Vec<Vec<f64>>, Error> {
        let t0 = Instant::now();
        let Some(last) = self.last.take() else {
            return Err(Error::Config("dV/dp: no converged step".into()));
        };
        if last.u != end.u {
            self.last = Some(last);
            return Err(Error::Config(
                "dV/dp: the state is not the last converged step".into(),
            ));
        }
        let mut last = last;
        if last.kv.is_none() {
            match self.system(prob, &end.u, &end.loads) {
                Ok((_, k)) => last.kv = Some(k),
                Err(e) => {
                    self.last = Some(last);
                    return Err(e);
                }
            }
        }
        let n = self.cavities.len();
        let s = 1.0 - self.alpha_f;
        let grads: Vec<Vec<f64>> = self
            .cavities
            .iter()
            .map(|c| {
                let mut g = vec![0.0; end.u.len()];
                c.volume(&prob.mesh.nodes, &end.u, Some(&mut g));
                g
            })
            .collect();
        let mut dudp = Vec::new();
        let mut out = vec![vec![0.0; n]; n];
        // the N columns go through GMRES together: one triangular solve per iteration for all
        let res = (|| {
            let bs: Vec<Vec<f64>> = (0..n)
                .map(|l| {
                    self.pressure_load(prob, l, &end.u)
                        .iter()
                        .map(|x| -s * x)
                        .collect()
                })
                .collect();
            let tols: Vec<f64> = bs.iter().map(|b| self.opts.dvdp_rtol * norm(b)).collect();
            let xs = self.linear_solve_multi(prob, last.kv.as_ref().unwrap(), &bs, &tols)?;
            for (l, x) in xs.into_iter().enumerate() {
                for k in 0..n {
                    out[k][l] = dot(&grads[k], &x);
                }
                dudp.push(x);
            }
            Ok::<(), Error>(())
        })();
        self.last = Some(Last {
            dudp: res.is_ok().then_some(dudp),
            ..last
        });
        self.counters.dvdp_s += t0.elapsed().as_secs_f64();
        res?;
        Ok(out)
    }
}

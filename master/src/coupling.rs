//! Strong coupling of two co-simulation units through interface pairs (docs/design.md section 2).
//!
//! Per communication step [t, t+h] the master solves, for the n coupled pressures p at t+h,
//!
//! ```text
//!     r(p) = V_a(p) - V_b(p) = 0,      accepted when max_i |r_i| < tol   (the paper's eq. with epsilon, 1e-7 mL)
//! ```
//!
//! where V_a and V_b are the coupled outputs of the two units after a step driven by the linear
//! pressure ramp from the accepted p(t) to the try p(t+h). The algorithm:
//!
//! 1. save both unit states at t (fmi2GetFMUstate into one slot per unit);
//! 2. predict p(t+h) by polynomial extrapolation of the accepted history (constant, linear or
//!    quadratic in t, variable step sizes allowed);
//! 3. iterate: restore both states (except before the first try), set the inputs, step both units,
//!    read the outputs, form r; stop when max |r| < tol; otherwise update p by a Newton step
//!    J dp = -r with J = dV_a/dp - dV_b/dp. Each unit's block dV/dp comes from its directional
//!    derivatives where it provides them (in the exact Newton fresh at every try, unit a's at
//!    most once per step by default, [`JacobianReuse`]), otherwise from finite differences
//!    with rollback (one extra step per column), reused across steps and corrected between
//!    iterations by Broyden's rank-one secant update and refreshed when convergence slows. In the
//!    exact Newton two optional refinements make the next try of unit a (the 3D heart, the
//!    costly one) miss only by what neither can know: [`Curvature::Secant`] adds a's curvature
//!    measured at the last tries to the correction, and [`CouplingOptions::inner_b`] solves
//!    unit b (the 0D circulation) exactly, by its own Newton iteration with rollback, against
//!    a's model (tries count a's steps; docs/performance-cosim.md, "Tries of the exact Newton"
//!    and "dV/dp once per step");
//! 4. if a try fails (no convergence within `max_iter`, a NaN, a singular Jacobian, a unit that
//!    discards the step), roll back, halve the step and retry both halves; after `max_halvings`
//!    halvings stop with a [`Diagnosis`] (pair, residual history, time, step).
//!
//! The algorithm is written against the small [`Unit`] trait so that it can be tested with
//! in-process mock units; `crate::fmu` implements the trait for FMI 2.0 FMUs.

// Dense index arithmetic (Jacobian columns, LU) reads clearer with explicit indices.
#![allow(clippy::needless_range_loop)]

use std::fmt;

/// Outcome of one `do_step` of a unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepStatus {
    /// The step was taken.
    Ok,
    /// The unit completed the step and asks to end the simulation (FMI: terminated after the step).
    Terminated,
}

/// Error of a unit call, with the unit's own words.
#[derive(Debug, Clone, PartialEq)]
pub enum UnitError {
    /// The unit rejected this step (FMI fmi2Discard): the master may retry a smaller step.
    Discard(String),
    /// The unit failed (FMI fmi2Error/fmi2Fatal or a broken contract): the run stops.
    Fatal(String),
}

impl fmt::Display for UnitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            UnitError::Discard(s) => write!(f, "step discarded: {s}"),
            UnitError::Fatal(s) => write!(f, "{s}"),
        }
    }
}

impl std::error::Error for UnitError {}

/// A co-simulation unit with `n` coupled inputs (pressures) and `n` coupled outputs (volumes).
pub trait Unit {
    /// Name used in diagnostics.
    fn name(&self) -> &str;
    /// Save the current state into the unit's checkpoint slot (overwrites the previous one).
    fn save_state(&mut self) -> Result<(), UnitError>;
    /// Restore the state saved by the last `save_state`.
    fn restore_state(&mut self) -> Result<(), UnitError>;
    /// Drive the coupled inputs over the next step of length `h`: `start` at t, `end` at t+h.
    fn set_coupled_inputs(&mut self, start: &[f64], end: &[f64], h: f64) -> Result<(), UnitError>;
    /// Advance from `t` to `t + h`.
    fn do_step(&mut self, t: f64, h: f64) -> Result<StepStatus, UnitError>;
    /// The coupled outputs at the end of the last step.
    fn coupled_outputs(&mut self, out: &mut [f64]) -> Result<(), UnitError>;
    /// Whether [`Unit::coupled_jacobian`] returns d outputs(t+h) / d inputs(t+h) of the last step.
    fn provides_jacobian(&self) -> bool;
    /// Row-major n x n Jacobian d out_i / d in_j of the last step (only if `provides_jacobian`).
    fn coupled_jacobian(&mut self, jac: &mut [f64]) -> Result<(), UnitError>;
}

/// How the pressures at t+h are predicted from the accepted history.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Predictor {
    /// p(t+h) = p(t).
    Constant,
    /// Linear extrapolation through the last two accepted points.
    Linear,
    /// Quadratic extrapolation through the last three accepted points.
    Quadratic,
}

/// How the coupled inputs run over a communication step [t, t+h].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputHold {
    /// Linear ramp from the accepted p(t) to the try p(t+h) (docs/design.md section 2): second order
    /// for compliant chambers, but with a stiff chamber (a 3D wall whose step compliance is small
    /// against the blood inertance, L C / h^2 < 1/12) the interface mode has the eigenvalue
    /// -2 - sqrt(3) (docs/verification-lv3d.md, "Mechanism").
    Ramp,
    /// The end-of-step value p(t+h) held over the step (first order, the interface mode damped).
    Held,
}

/// Where a unit's block dV/dp of the coupling Jacobian comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JacobianSource {
    /// Directional derivatives where the unit provides them, checked once against finite
    /// differences (a third-party FMU whose coupled outputs are states may return zeros);
    /// otherwise finite differences with rollback plus Broyden updates.
    Auto,
    /// Trust the unit's directional derivatives without checking.
    Directional,
    /// Finite differences with rollback, Broyden updates between refreshes.
    FiniteDifference,
}

/// How the coupling Jacobian is kept between tries and steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JacobianUpdate {
    /// A true Newton: the directional derivatives of every unit that provides them are fetched
    /// at every try (blocks from finite differences follow `Broyden`).
    Exact,
    /// Reuse the last Jacobian across steps with Broyden's rank-one updates between tries; fetch
    /// fresh derivatives only when convergence slows (contraction worse than 1/4), after a
    /// failed try, or at the start.
    Broyden,
    /// IQN-ILS (Degroote et al. 2009, the interface quasi-Newton of preCICE) in residual form:
    /// the update solves min |V alpha + r| over the differences of residuals V and of inputs W of
    /// this step's tries and the last steps' (reuse), dp = W alpha - J0^-1 (r + V alpha), with the
    /// Jacobian J0 of the last refresh for the part of r that the differences do not span.
    IqnIls,
}

/// Second-order model of unit a's coupled outputs in the Newton correction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Curvature {
    /// The linearization J_a only (Newton).
    None,
    /// Add unit a's curvature, measured at the last tries: a try at p + d after one at p leaves
    /// the linearization error e = V_a(p + d) - V_a(p) - J_a(p) d = H[d, d] / 2 + O(d^3) (H: the
    /// second derivative of a's step map). The model 0.5 H_i[s, s] ~ sum_j g_ij s_j^2 (one
    /// curvature per output and input, cross terms left out) is fitted to the kept (d, e) by
    /// least squares, each weighted 4^-age, so that the newest dominates where it spans and
    /// older ones fill the other inputs; the next correction s then solves
    /// r + J s + Q(s) = 0. Observations older than [`CURVATURE_AGE`] accepted steps or of
    /// another step size are dropped.
    Secant,
}

/// How many accepted steps a curvature observation is used for.
pub const CURVATURE_AGE: usize = 4;

/// How often the exact Newton asks unit a (the 3D heart) for its Jacobian within a step. The
/// heart's N x N dV/dp costs N linear solves with its tangent (about half of the four-chamber
/// heart's cost when asked after every failed try, docs/performance-fourchamber.md), while unit
/// b's (the 0D circulation's) costs microseconds and is fetched at every try in either case.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JacobianReuse {
    /// After every try that did not converge: a true Newton at every try.
    EveryTry,
    /// At most once per step, after its first failed try (at p_0). A later try at p_k reuses it
    /// with the curvature model of [`Curvature::Secant`] anchored there:
    /// V_a(p_k + s) ~ V_a(p_k) + J_a(p_0) s + Q(x + s) - Q(x), x = p_k - p_0, whose tangent
    /// J_a(p_0) + dQ(x) is a's tangent at p_k to second order (without the model: the chord
    /// J_a(p_0)). It is reused where it is predicted to meet the tolerance at the next try: for
    /// a unit curved as c x^2 / 2, the miss of the try at p_k = p_0 + x after the correction x
    /// from p_0 is r_k ~ c x^2 / 2 (the circulation solved exactly), the reused tangent is off
    /// by c x ~ 2 r_k / r_{k-1} relative, and the next miss is about 2 r_k^2 / r_{k-1} (less
    /// with the model). A fresh Jacobian is asked when [`REUSE_SAFETY`] r_k^2 / |r_{k-1}| of
    /// any pair is above the tolerance. On the 3D heart the second try misses by 1e-6 - 1e-4 mL after a
    /// first of 1e-2 - 1 mL, so one request per step is the rule.
    PerStep,
    /// Kept across steps and corrected after each try by Broyden's rank-one secant update
    /// along the last correction, J_a += (dV_a - J_a d) d^T / (d^T d); a fresh Jacobian only
    /// when a try contracted the residual by less than [`REUSE_CONTRACTION`] (and after a
    /// failed attempt). Unit b stays exact and, with [`CouplingOptions::inner_b`], exactly solved.
    AcrossSteps,
}

/// [`JacobianReuse::AcrossSteps`]: a try whose residual fell by less than this factor against
/// the try before asks for a fresh Jacobian of unit a.
pub const REUSE_CONTRACTION: f64 = 1e-2;

/// [`JacobianReuse::PerStep`]: the step's Jacobian of unit a is reused at a try with residual
/// r_k after one with r_{k-1} while REUSE_SAFETY r_k,i^2 / |r_k-1,i| is below the tolerance for
/// every pair i (twice the predicted next miss).
pub const REUSE_SAFETY: f64 = 4.0;

/// Options of the coupling iteration.
#[derive(Debug, Clone)]
pub struct CouplingOptions {
    /// Acceptance: max |V_a - V_b| below this (mL).
    pub tol: f64,
    /// Tries per step before the step is halved.
    pub max_iter: usize,
    /// How often a step may be halved before the run stops with a diagnosis.
    pub max_halvings: usize,
    pub predictor: Predictor,
    pub jacobian_a: JacobianSource,
    pub jacobian_b: JacobianSource,
    /// Finite-difference increment relative to max(1, |p|).
    pub fd_rel_step: f64,
    /// How the Jacobian blocks follow the tries ([`JacobianUpdate`]).
    pub update: JacobianUpdate,
    /// How both units see the inputs over a step.
    pub inputs: InputHold,
    /// Second-order model of unit a (the 3D heart) in the correction ([`Curvature`]).
    pub curvature: Curvature,
    /// Solve unit b (the cheap 0D circulation) exactly, by its own Newton iteration with
    /// rollback, against unit a's linear (or [`Curvature::Secant`]) model before each try of a,
    /// so that a try of a misses only by a's own nonlinearity. Needs b's directional derivatives
    /// (otherwise the correction stays linearized); b's evaluations are not tries.
    pub inner_b: bool,
    /// How often the exact Newton asks unit a for its Jacobian ([`JacobianReuse`]).
    pub reuse_a: JacobianReuse,
}

impl Default for CouplingOptions {
    fn default() -> Self {
        Self {
            tol: 1e-7,
            max_iter: 25,
            max_halvings: 6,
            predictor: Predictor::Quadratic,
            jacobian_a: JacobianSource::Auto,
            jacobian_b: JacobianSource::Auto,
            fd_rel_step: 1e-6,
            update: JacobianUpdate::Broyden,
            inputs: InputHold::Ramp,
            curvature: Curvature::None,
            inner_b: false,
            reuse_a: JacobianReuse::EveryTry,
        }
    }
}

/// One accepted (sub)step.
#[derive(Debug, Clone)]
pub struct StepReport {
    pub t: f64,
    pub h: f64,
    /// Residual evaluations (tries, each one doStep of both units) of the accepted try.
    pub iterations: usize,
    /// Final max |r| (mL).
    pub residual: f64,
    /// Rollbacks of failed tries of this communication interval that preceded this substep.
    pub rollbacks: usize,
    /// Extra unit steps spent on finite-difference Jacobian columns.
    pub fd_steps: usize,
    /// Steps of unit b alone in the exact solves of b between tries ([`CouplingOptions::inner_b`]).
    pub inner_steps: usize,
    /// Jacobian requests of unit a in the accepted try-loop (directional derivatives, or a
    /// finite-difference block standing in for them).
    pub jacobian_requests: usize,
    /// max |r| of the first try (mL): the predictor's miss.
    pub first_residual: f64,
    /// The unit asked to terminate after this step.
    pub terminated: bool,
}

/// The tries of one accepted (sub)step: the residual vector (mL) of each try.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct StepTrace {
    pub t: f64,
    pub h: f64,
    pub tries: Vec<Vec<f64>>,
}

/// How many accepted steps a diagnosis carries.
pub const TRACE_STEPS: usize = 8;

/// Why the coupling stopped.
#[derive(Debug, Clone, Default)]
pub struct Diagnosis {
    /// Start of the step that could not be completed.
    pub t: f64,
    /// Smallest step tried.
    pub h: f64,
    pub reason: String,
    /// Index of the interface pair with the largest residual at the last try (if any).
    pub worst_pair: Option<usize>,
    /// Per try of the last attempt: the residual vector.
    pub residual_history: Vec<Vec<f64>>,
    /// The last accepted steps before the stop, oldest first (at most [`TRACE_STEPS`]).
    pub recent: Vec<StepTrace>,
    /// The last messages each unit logged before the stop, one line each, oldest first (the
    /// master fills them in from its FMU instances: e.g. why a unit discarded the step).
    pub messages: Box<[String]>,
}

impl Diagnosis {
    /// The text of `diagnosis.txt`: the reason, the worst pair, the residual history of the last
    /// attempt and of the last accepted steps (columns: the pair labels).
    pub fn text(&self, labels: &[String]) -> String {
        use std::fmt::Write;
        let mut f = format!("{self}\n");
        if let Some(w) = self.worst_pair
            && let Some(l) = labels.get(w)
        {
            let _ = writeln!(f, "chamber with the largest residual: {l}");
        }
        let row = |r: &[f64]| {
            r.iter()
                .map(|x| format!("{x:.3e}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let _ = writeln!(
            f,
            "residual history (mL) per try of the last attempt, columns {}:",
            labels.join(" ")
        );
        if self.residual_history.is_empty() {
            let _ = writeln!(f, "  (none: the attempt failed before its first residual)");
        }
        for r in &self.residual_history {
            let _ = writeln!(f, "  {}", row(r));
        }
        let _ = writeln!(
            f,
            "last {} accepted steps: residual (mL) per try, columns {}:",
            self.recent.len(),
            labels.join(" ")
        );
        for s in &self.recent {
            let _ = writeln!(
                f,
                "  step t = {:.6} s, h = {:e} s, {} tries:",
                s.t,
                s.h,
                s.tries.len()
            );
            for r in &s.tries {
                let _ = writeln!(f, "    {}", row(r));
            }
        }
        if !self.messages.is_empty() {
            let _ = writeln!(f, "last messages of the units (oldest first):");
            for m in self.messages.iter() {
                let _ = writeln!(f, "  {m}");
            }
        }
        f
    }
}

impl fmt::Display for Diagnosis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "coupling stopped at t = {} s (step {} s): {}",
            self.t, self.h, self.reason
        )?;
        if let Some(w) = self.worst_pair {
            write!(f, "; worst pair #{w}")?;
        }
        Ok(())
    }
}

/// Unit block of the Jacobian with its bookkeeping.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Block {
    /// Directional derivatives in use (Auto resolves to this or to FD after the first check).
    exact: bool,
    /// Auto mode: the one-time check against finite differences is still due.
    check_pending: bool,
    jac: Vec<f64>,
    valid: bool,
    /// Outputs and inputs at the previous try (for Broyden).
    prev_v: Vec<f64>,
    /// Tries at which the directional derivatives failed and FD stood in.
    fallbacks: usize,
}

/// The coupling state carried between steps. It serializes (serde) for the checkpoints of
/// `crate::checkpoint`, every field but the options, which come from the scene.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Coupler {
    n: usize,
    #[serde(skip)]
    pub opts: CouplingOptions,
    /// Accepted (t, p) history, newest last (at most 3 entries).
    hist: Vec<(f64, Vec<f64>)>,
    blocks: [Block; 2],
    /// Messages about decisions taken (e.g. a Jacobian check that failed).
    pub notes: Vec<String>,
    /// The last accepted steps (for diagnoses).
    trace: std::collections::VecDeque<StepTrace>,
    /// Oscillation detector over the accepted inputs, with the inputs' labels, t0 and the cycle.
    #[serde(default, with = "crate::checkpoint::monitor_serde")]
    monitor: Option<(
        crate::safeguards::OscillationMonitor,
        Vec<String>,
        f64,
        Option<f64>,
    )>,
    fired: Option<String>,
    /// IQN-ILS: difference columns (residual, input) of the last accepted steps, newest first.
    reuse: std::collections::VecDeque<(Vec<f64>, Vec<f64>)>,
    /// [`Curvature::Secant`]: unit a's linearization errors over the last corrections, newest first.
    #[serde(default)]
    curv: std::collections::VecDeque<CurvatureObs>,
    /// Jacobian requests of unit a so far (accepted and failed tries).
    #[serde(default)]
    pub requests_a: usize,
}

/// Unit a's linearization error `e` over one correction `d` at step size `h`, `age` accepted steps ago.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct CurvatureObs {
    d: Vec<f64>,
    e: Vec<f64>,
    h: f64,
    age: usize,
}

/// The fitted curvatures g (row-major n x n) of [`Curvature::Secant`].
struct CurvatureModel {
    g: Vec<f64>,
}

impl CurvatureModel {
    /// Least-squares fit of e_ki = sum_j g_ij d_kj^2 over `obs` (weights 4^-age) with a small
    /// ridge: where the observations do not separate two inputs (corrections along one
    /// direction), the minimum-norm g shares e in proportion to d_j^2 (all inputs are pressures
    /// in one unit), which is exact along that direction; inputs no correction moved get g = 0.
    fn fit(n: usize, obs: &[&CurvatureObs]) -> Option<Self> {
        if obs.is_empty() {
            return None;
        }
        let w: Vec<f64> = obs.iter().map(|o| 0.25f64.powi(o.age as i32)).collect();
        let sq: Vec<Vec<f64>> = obs
            .iter()
            .map(|o| o.d.iter().map(|x| x * x).collect())
            .collect();
        let mut a = vec![0.0; n * n];
        for (k, r) in sq.iter().enumerate() {
            for i in 0..n {
                for j in 0..n {
                    a[i * n + j] += w[k] * r[i] * r[j];
                }
            }
        }
        let tr: f64 = (0..n).map(|i| a[i * n + i]).sum();
        if !(tr > 0.0 && tr.is_finite()) {
            return None;
        }
        for i in 0..n {
            a[i * n + i] += 1e-10 * tr;
        }
        let mut g = vec![0.0; n * n];
        for i in 0..n {
            let mut b: Vec<f64> = (0..n)
                .map(|j| (0..obs.len()).map(|k| w[k] * obs[k].e[i] * sq[k][j]).sum())
                .collect();
            let mut aa = a.clone();
            if !lu_solve(n, &mut aa, &mut b) {
                return None;
            }
            g[i * n..(i + 1) * n].copy_from_slice(&b);
        }
        g.iter().all(|x| x.is_finite()).then_some(Self { g })
    }

    /// Q_i(s) = sum_j g_ij s_j^2 and its Jacobian dQ_i/ds_j = 2 g_ij s_j (row-major).
    fn eval(&self, s: &[f64], q: &mut [f64], dq: &mut [f64]) {
        let n = s.len();
        for i in 0..n {
            q[i] = (0..n).map(|j| self.g[i * n + j] * s[j] * s[j]).sum();
            for j in 0..n {
                dq[i * n + j] = 2.0 * self.g[i * n + j] * s[j];
            }
        }
    }
}

/// Result of one try-loop.
enum TryOutcome {
    Accepted(StepReport, Vec<f64>),
    Failed(Diagnosis),
    Fatal(Diagnosis),
}

impl Coupler {
    /// `p0`: the coupled inputs at the start time `t0` (e.g. the diastatic pressures).
    pub fn new(
        n: usize,
        opts: CouplingOptions,
        t0: f64,
        p0: Vec<f64>,
        a: &dyn Unit,
        b: &dyn Unit,
    ) -> Self {
        assert_eq!(p0.len(), n);
        let mk = |source: JacobianSource, u: &dyn Unit| {
            let exact = match source {
                JacobianSource::Auto | JacobianSource::Directional => u.provides_jacobian(),
                JacobianSource::FiniteDifference => false,
            };
            Block {
                exact,
                check_pending: exact && source == JacobianSource::Auto,
                jac: vec![0.0; n * n],
                valid: false,
                prev_v: vec![0.0; n],
                fallbacks: 0,
            }
        };
        let blocks = [mk(opts.jacobian_a, a), mk(opts.jacobian_b, b)];
        Self {
            n,
            opts,
            hist: vec![(t0, p0)],
            blocks,
            notes: Vec::new(),
            trace: Default::default(),
            monitor: None,
            fired: None,
            reuse: Default::default(),
            curv: Default::default(),
            requests_a: 0,
        }
    }

    /// Watch the accepted inputs for growing step-to-step oscillations
    /// ([`crate::safeguards`]) and stop with a diagnosis when one is found; `labels` name the
    /// inputs (e.g. "LV"), `cycle` the beat length for the beat-to-beat criterion.
    pub fn watch(&mut self, labels: Vec<String>, t0: f64, cycle: Option<f64>) {
        let m = crate::safeguards::OscillationMonitor::new(self.n, t0, cycle);
        self.monitor = Some((m, labels, t0, cycle));
    }

    /// Whether a watched input oscillated in the current or the last beat.
    pub fn oscillation_active(&self) -> bool {
        self.monitor.as_ref().is_some_and(|m| m.0.active())
    }

    /// The accepted coupled inputs at the current time.
    pub fn current(&self) -> &[f64] {
        &self.hist.last().expect("history is never empty").1
    }

    /// Whether unit `i` (0 = a, 1 = b) uses its directional derivatives.
    pub fn uses_directional(&self, i: usize) -> bool {
        self.blocks[i].exact
    }

    fn predict(&self, t_new: f64) -> Vec<f64> {
        let k = match self.opts.predictor {
            Predictor::Constant => 1,
            Predictor::Linear => 2,
            Predictor::Quadratic => 3,
        }
        .min(self.hist.len());
        let pts = &self.hist[self.hist.len() - k..];
        // Lagrange extrapolation through the last k points.
        let mut out = vec![0.0; self.n];
        for (i, (ti, pi)) in pts.iter().enumerate() {
            let mut w = 1.0;
            for (j, (tj, _)) in pts.iter().enumerate() {
                if i != j {
                    w *= (t_new - tj) / (ti - tj);
                }
            }
            for (o, v) in out.iter_mut().zip(pi) {
                *o += w * v;
            }
        }
        out
    }

    /// Advance the coupled pair over [t, t+h], halving on failure. Returns the accepted substeps
    /// (one unless the step had to be halved) or the diagnosis of a stop. On a stop, both units
    /// are restored to the last accepted state, so everything recorded so far stays consistent.
    pub fn advance(
        &mut self,
        a: &mut dyn Unit,
        b: &mut dyn Unit,
        t: f64,
        h: f64,
    ) -> Result<Vec<StepReport>, Diagnosis> {
        let mut reports = Vec::new();
        let mut rollbacks = 0;
        let res = self.advance_rec(a, b, t, h, 0, &mut rollbacks, &mut reports);
        let recent: Vec<StepTrace> = self.trace.iter().cloned().collect();
        match res {
            Err(mut d) => {
                d.recent = recent;
                Err(d)
            }
            Ok(()) => match self.fired.take() {
                Some(reason) => {
                    let worst = self
                        .monitor
                        .as_ref()
                        .and_then(|m| m.1.iter().position(|l| reason.contains(&format!("p_{l} "))));
                    Err(Diagnosis {
                        t: t + h,
                        h,
                        reason,
                        worst_pair: worst,
                        residual_history: recent
                            .last()
                            .map(|s| s.tries.clone())
                            .unwrap_or_default(),
                        recent,
                        messages: Box::default(),
                    })
                }
                None => Ok(reports),
            },
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn advance_rec(
        &mut self,
        a: &mut dyn Unit,
        b: &mut dyn Unit,
        t: f64,
        h: f64,
        depth: usize,
        rollbacks: &mut usize,
        reports: &mut Vec<StepReport>,
    ) -> Result<(), Diagnosis> {
        match self.try_step(a, b, t, h) {
            TryOutcome::Accepted(mut rep, p) => {
                rep.rollbacks = *rollbacks;
                *rollbacks = 0;
                if let Some((m, labels, t0, cycle)) = &mut self.monitor
                    && self.fired.is_none()
                    && let Some(o) = m.push(t + h, &p)
                {
                    let l = labels.get(o.input).map(String::as_str).unwrap_or("?");
                    self.fired = Some(o.describe(l, *cycle, *t0));
                }
                for c in self.curv.iter_mut() {
                    c.age += 1;
                }
                self.curv.retain(|c| c.age <= CURVATURE_AGE);
                self.hist.push((t + h, p));
                if self.hist.len() > 3 {
                    self.hist.remove(0);
                }
                reports.push(rep);
                Ok(())
            }
            TryOutcome::Fatal(d) => Err(d),
            TryOutcome::Failed(d) => {
                *rollbacks += 1;
                // Fresh Jacobians after a failure: a stale FD/Broyden block is the usual culprit.
                for blk in &mut self.blocks {
                    blk.valid = false;
                }
                self.reuse.clear();
                if depth >= self.opts.max_halvings {
                    let mut d = d;
                    d.reason = format!("{} (after {} step halvings)", d.reason, depth);
                    return Err(d);
                }
                let h2 = 0.5 * h;
                self.advance_rec(a, b, t, h2, depth + 1, rollbacks, reports)?;
                if reports.last().is_some_and(|r| r.terminated) {
                    return Ok(());
                }
                // Second half ends exactly at t + h.
                let t_mid = t + h2;
                self.advance_rec(a, b, t_mid, (t + h) - t_mid, depth + 1, rollbacks, reports)
            }
        }
    }

    /// Evaluate one try: restore (if asked), set inputs, step, read outputs of one unit.
    #[allow(clippy::too_many_arguments)]
    fn eval_unit(
        u: &mut dyn Unit,
        held: bool,
        restore: bool,
        p_start: &[f64],
        p_end: &[f64],
        t: f64,
        h: f64,
        v: &mut [f64],
    ) -> Result<StepStatus, UnitError> {
        if restore {
            u.restore_state()?;
        }
        u.set_coupled_inputs(if held { p_end } else { p_start }, p_end, h)?;
        let st = u.do_step(t, h)?;
        u.coupled_outputs(v)?;
        Ok(st)
    }

    /// Finite-difference block of unit `u` at `p_end` (base outputs `v0`), with rollback.
    #[allow(clippy::too_many_arguments)]
    fn fd_block(
        u: &mut dyn Unit,
        held: bool,
        p_start: &[f64],
        p_end: &[f64],
        v0: &[f64],
        t: f64,
        h: f64,
        rel: f64,
        jac: &mut [f64],
    ) -> Result<usize, UnitError> {
        let n = p_end.len();
        let mut pp = p_end.to_vec();
        let mut v = vec![0.0; n];
        for j in 0..n {
            let d = rel * p_end[j].abs().max(1.0);
            pp[j] = p_end[j] + d;
            Self::eval_unit(u, held, true, p_start, &pp, t, h, &mut v)?;
            pp[j] = p_end[j];
            for i in 0..n {
                jac[i * n + j] = (v[i] - v0[i]) / d;
            }
        }
        Ok(n)
    }

    fn try_step(&mut self, a: &mut dyn Unit, b: &mut dyn Unit, t: f64, h: f64) -> TryOutcome {
        let n = self.n;
        // held inputs: both units see p(t+h) over the whole step (the start value is the try itself)
        let held = self.opts.inputs == InputHold::Held;
        let p_start = self.current().to_vec();
        let mut history: Vec<Vec<f64>> = Vec::new();
        let diag = |reason: String, history: &Vec<Vec<f64>>| {
            let worst = history.last().and_then(|r| {
                r.iter()
                    .enumerate()
                    .max_by(|x, y| {
                        x.1.abs()
                            .partial_cmp(&y.1.abs())
                            .unwrap_or(std::cmp::Ordering::Greater)
                    })
                    .map(|(i, _)| i)
            });
            Diagnosis {
                t,
                h,
                reason,
                worst_pair: worst,
                residual_history: history.clone(),
                recent: Vec::new(),
                messages: Box::default(),
            }
        };
        if let Err(e) = a.save_state() {
            return TryOutcome::Fatal(diag(
                format!("unit a ({}): save state: {e}", a.name()),
                &history,
            ));
        }
        if let Err(e) = b.save_state() {
            return TryOutcome::Fatal(diag(
                format!("unit b ({}): save state: {e}", b.name()),
                &history,
            ));
        }
        let mut p = self.predict(t + h);
        let mut va = vec![0.0; n];
        let mut vb = vec![0.0; n];
        let mut r = vec![0.0; n];
        let mut fd_steps = 0;
        let mut prev_p: Option<Vec<f64>> = None;
        let mut tried: Vec<Vec<f64>> = Vec::new();
        let iqn = self.opts.update == JacobianUpdate::IqnIls;
        let mut prev_res = f64::INFINITY;
        let mut refreshed_this_try = [false; 2];
        // Some(status): unit b was already stepped at p (and vb read) by the exact solve of b.
        let mut b_done: Option<StepStatus> = None;
        let mut inner_steps = 0;
        // JacobianReuse::PerStep: the try at which a's Jacobian of this step was fetched
        let mut anchor: Option<Vec<f64>> = None;
        // a's Jacobian was fetched at the previous try (its curvature can be measured)
        let mut a_fresh_prev = false;
        let mut requests = 0;
        for k in 0..self.opts.max_iter {
            let mut terminated = false;
            let mut a_fresh_now = false;
            let ra = Self::eval_unit(&mut *a, held, k > 0, &p_start, &p, t, h, &mut va);
            let rb = if ra.is_ok() {
                match b_done.take() {
                    Some(st) => Ok(st),
                    None => Self::eval_unit(&mut *b, held, k > 0, &p_start, &p, t, h, &mut vb),
                }
            } else {
                Ok(StepStatus::Ok)
            };
            for (who, r) in [(a.name().to_string(), ra), (b.name().to_string(), rb)] {
                match r {
                    Ok(StepStatus::Terminated) => terminated = true,
                    Ok(StepStatus::Ok) => {}
                    Err(UnitError::Discard(s)) => {
                        let _ = a.restore_state();
                        let _ = b.restore_state();
                        return TryOutcome::Failed(diag(
                            format!("unit {who} discarded the step: {s}"),
                            &history,
                        ));
                    }
                    Err(UnitError::Fatal(s)) => {
                        let _ = a.restore_state();
                        let _ = b.restore_state();
                        return TryOutcome::Fatal(diag(
                            format!("unit {who} failed: {s}"),
                            &history,
                        ));
                    }
                }
            }
            for i in 0..n {
                r[i] = va[i] - vb[i];
            }
            history.push(r.clone());
            tried.push(p.clone());
            let res = r.iter().fold(
                0.0f64,
                |m, x| if x.is_nan() { f64::NAN } else { m.max(x.abs()) },
            );
            if !res.is_finite() || p.iter().any(|x| !x.is_finite()) {
                let _ = a.restore_state();
                let _ = b.restore_state();
                return TryOutcome::Failed(diag(
                    "non-finite residual or pressure".into(),
                    &history,
                ));
            }
            // Unit a's curvature along the last correction (before its block is refreshed).
            let exact_newton = self.opts.update == JacobianUpdate::Exact && self.blocks[0].exact;
            if self.opts.curvature == Curvature::Secant
                && exact_newton
                && a_fresh_prev
                && let Some(pp) = &prev_p
            {
                let blk = &self.blocks[0];
                let d: Vec<f64> = p.iter().zip(pp).map(|(x, y)| x - y).collect();
                let e: Vec<f64> = (0..n)
                    .map(|i| {
                        va[i]
                            - blk.prev_v[i]
                            - (0..n).map(|j| blk.jac[i * n + j] * d[j]).sum::<f64>()
                    })
                    .collect();
                let emax = e.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                // below 1e-3 tol the error is the unit's own solver noise, not its curvature
                if emax.is_finite() && emax > 1e-3 * self.opts.tol && d.iter().any(|x| *x != 0.0) {
                    self.curv.push_front(CurvatureObs { d, e, h, age: 0 });
                    self.curv.truncate(2 * n);
                }
            }
            if res < self.opts.tol {
                self.trace.push_back(StepTrace {
                    t,
                    h,
                    tries: history.clone(),
                });
                if self.trace.len() > TRACE_STEPS {
                    self.trace.pop_front();
                }
                if iqn && k > 0 {
                    let cols: Vec<_> = (0..k)
                        .rev()
                        .map(|j| {
                            let dr = (0..n).map(|i| history[k][i] - history[j][i]).collect();
                            let dq = (0..n).map(|i| tried[k][i] - tried[j][i]).collect();
                            (dr, dq)
                        })
                        .collect();
                    for c in cols.into_iter().rev() {
                        self.reuse.push_front(c);
                    }
                    self.reuse.truncate(IQN_REUSE);
                }
                let rep = StepReport {
                    t,
                    h,
                    iterations: k + 1,
                    residual: res,
                    rollbacks: 0,
                    fd_steps,
                    inner_steps,
                    jacobian_requests: requests,
                    first_residual: history[0].iter().fold(0.0f64, |m, x| m.max(x.abs())),
                    terminated,
                };
                return TryOutcome::Accepted(rep, p);
            }
            if terminated {
                let _ = a.restore_state();
                let _ = b.restore_state();
                return TryOutcome::Fatal(diag(
                    "a unit asked to terminate during an unconverged coupling try".into(),
                    &history,
                ));
            }
            // Jacobian blocks.
            let slow = res > 0.25 * prev_res;
            let mut jac_err: Option<UnitError> = None;
            for idx in 0..2 {
                let (u, v): (&mut dyn Unit, &Vec<f64>) = if idx == 0 {
                    (&mut *a, &va)
                } else {
                    (&mut *b, &vb)
                };
                let blk = &mut self.blocks[idx];
                let per_step = idx == 0
                    && blk.exact
                    && self.opts.update == JacobianUpdate::Exact
                    && self.opts.reuse_a == JacobianReuse::PerStep;
                let across = idx == 0
                    && blk.exact
                    && self.opts.update == JacobianUpdate::Exact
                    && self.opts.reuse_a == JacobianReuse::AcrossSteps;
                let need = if per_step {
                    // the reused Jacobian's predicted next miss, per pair (f64::max skips
                    // the NaN of a pair at 0 in both tries, so it is never NaN)
                    let miss = || {
                        let (rk, rp) = (&history[k], &history[k.saturating_sub(1)]);
                        (0..n).fold(0.0f64, |m, i| m.max(rk[i] * rk[i] / rp[i].abs()))
                    };
                    !blk.valid || anchor.is_none() || REUSE_SAFETY * miss() >= self.opts.tol
                } else if across {
                    !blk.valid || res > REUSE_CONTRACTION * prev_res
                } else {
                    !blk.valid
                        || (k > 0 && slow && !refreshed_this_try[idx])
                        || (blk.exact && self.opts.update == JacobianUpdate::Exact)
                };
                if need && idx == 0 {
                    requests += 1;
                    self.requests_a += 1;
                    a_fresh_now = true;
                    if per_step {
                        anchor = Some(p.clone());
                    }
                }
                let result: Result<(), UnitError> = (|| {
                    if need && blk.exact {
                        if let Err(e) = u.coupled_jacobian(&mut blk.jac) {
                            // A unit that cannot give its derivative at this try (e.g. a replay
                            // that fails near a valve event) gets finite differences for it.
                            if blk.fallbacks == 0 {
                                self.notes.push(format!(
                                    "unit {}: directional derivative failed at t = {t} s ({e}); \
                                     finite differences with rollback stand in at such tries",
                                    u.name()
                                ));
                            }
                            blk.fallbacks += 1;
                            fd_steps += Self::fd_block(
                                u,
                                held,
                                &p_start,
                                &p,
                                v,
                                t,
                                h,
                                self.opts.fd_rel_step,
                                &mut blk.jac,
                            )?;
                        }
                        blk.valid = true;
                        refreshed_this_try[idx] = true;
                        if blk.check_pending {
                            blk.check_pending = false;
                            let mut fd = vec![0.0; n * n];
                            fd_steps += Self::fd_block(
                                u,
                                held,
                                &p_start,
                                &p,
                                v,
                                t,
                                h,
                                self.opts.fd_rel_step,
                                &mut fd,
                            )?;
                            let num: f64 = fd
                                .iter()
                                .zip(&blk.jac)
                                .map(|(x, y)| (x - y) * (x - y))
                                .sum::<f64>()
                                .sqrt();
                            let den: f64 = fd.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-300);
                            if num > 0.1 * den {
                                self.notes.push(format!(
                                    "unit {}: directional derivatives differ from finite differences by {:.1}% \
                                     (relative Frobenius norm); using finite differences with rollback instead",
                                    u.name(),
                                    100.0 * num / den
                                ));
                                blk.exact = false;
                                blk.jac = fd;
                            }
                        }
                    } else if per_step {
                        // the step's Jacobian of a, fetched at `anchor`, is reused as it is
                    } else {
                        if need {
                            fd_steps += Self::fd_block(
                                u,
                                held,
                                &p_start,
                                &p,
                                v,
                                t,
                                h,
                                self.opts.fd_rel_step,
                                &mut blk.jac,
                            )?;
                            blk.valid = true;
                            refreshed_this_try[idx] = true;
                        } else if iqn {
                            // IQN-ILS keeps the refreshed Jacobian as its base J0
                        } else if let Some(pp) = &prev_p {
                            // Broyden: J += (dV - J dp) dp^T / (dp^T dp).
                            let dp: Vec<f64> = p.iter().zip(pp).map(|(x, y)| x - y).collect();
                            let dd: f64 = dp.iter().map(|x| x * x).sum();
                            if dd > 0.0 {
                                for i in 0..n {
                                    let jdp: f64 = (0..n).map(|j| blk.jac[i * n + j] * dp[j]).sum();
                                    let c = (v[i] - blk.prev_v[i] - jdp) / dd;
                                    for j in 0..n {
                                        blk.jac[i * n + j] += c * dp[j];
                                    }
                                }
                            }
                        }
                    }
                    blk.prev_v.copy_from_slice(v);
                    Ok(())
                })();
                if let Err(e) = result {
                    jac_err = Some(e);
                    break;
                }
            }
            if let Some(e) = jac_err {
                let _ = a.restore_state();
                let _ = b.restore_state();
                return match e {
                    UnitError::Discard(s) => TryOutcome::Failed(diag(
                        format!("Jacobian evaluation discarded: {s}"),
                        &history,
                    )),
                    UnitError::Fatal(s) => TryOutcome::Fatal(diag(
                        format!("Jacobian evaluation failed: {s}"),
                        &history,
                    )),
                };
            }
            // Second-order model of a (optional).
            let memo = if self.opts.curvature == Curvature::Secant && exact_newton {
                let obs: Vec<&CurvatureObs> = self
                    .curv
                    .iter()
                    .filter(|c| (c.h - h).abs() <= 1e-9 * h)
                    .collect();
                CurvatureModel::fit(n, &obs)
            } else {
                None
            };
            // JacobianReuse::PerStep: a's Jacobian is that of the try at p - x0
            let x0: Option<Vec<f64>> = match &anchor {
                Some(pa) if !a_fresh_now => Some(p.iter().zip(pa).map(|(x, y)| x - y).collect()),
                _ => None,
            };
            let mut jm: Vec<f64> = self.blocks[0]
                .jac
                .iter()
                .zip(&self.blocks[1].jac)
                .map(|(x, y)| x - y)
                .collect();
            if let (Some(c), Some(x)) = (&memo, &x0) {
                // the model's tangent at p: J_a(p - x0) + dQ(x0)
                let (mut q, mut dq) = (vec![0.0; n], vec![0.0; n * n]);
                c.eval(x, &mut q, &mut dq);
                jm.iter_mut().zip(&dq).for_each(|(a, d)| *a += d);
            }
            let mut dp: Vec<f64> = r.iter().map(|x| -x).collect();
            let solved = if iqn {
                let cols = self.iqn_columns(&history, &tried);
                iqn_ils_update(n, &cols, &r, &mut jm, &mut dp)
            } else {
                lu_solve(n, &mut jm, &mut dp)
            };
            if !solved || dp.iter().any(|x| !x.is_finite()) {
                let _ = a.restore_state();
                let _ = b.restore_state();
                return TryOutcome::Failed(diag(
                    "singular coupling Jacobian dV_a/dp - dV_b/dp".into(),
                    &history,
                ));
            }
            // The model of a and the exact solve of b (both optional).
            let inner = self.opts.inner_b && exact_newton && self.blocks[1].exact && !iqn;
            if !iqn && (memo.is_some() || inner) {
                match self.refine_correction(
                    &mut *b,
                    memo.as_ref(),
                    x0.as_deref(),
                    inner,
                    held,
                    &p_start,
                    &p,
                    t,
                    h,
                    &va,
                    &vb,
                    &r,
                    &mut dp,
                    &mut inner_steps,
                ) {
                    Ok(done) => {
                        if let Some((st, v)) = done {
                            b_done = Some(st);
                            vb.copy_from_slice(&v);
                        }
                    }
                    Err(UnitError::Fatal(s)) => {
                        let _ = a.restore_state();
                        let _ = b.restore_state();
                        return TryOutcome::Fatal(diag(
                            format!("unit {} failed in its exact solve: {s}", b.name()),
                            &history,
                        ));
                    }
                    // a discard in b's own solve: the linearized correction stands
                    Err(UnitError::Discard(_)) => {}
                }
            }
            prev_p = Some(p.clone());
            prev_res = res;
            a_fresh_prev = a_fresh_now;
            for (x, d) in p.iter_mut().zip(&dp) {
                *x += d;
            }
        }
        let _ = a.restore_state();
        let _ = b.restore_state();
        TryOutcome::Failed(diag(
            format!(
                "no convergence to {:e} mL in {} tries",
                self.opts.tol, self.opts.max_iter
            ),
            &history,
        ))
    }
}

/// Exact solves of unit b between tries of a: at most this many steps of b.
const INNER_MAX: usize = 12;

impl Coupler {
    /// Improve the Newton correction `dp` (in: -(J_a - J_b)^-1 r, from the try at `p` with
    /// outputs `va`, `vb` and residual `r`) by solving the model
    /// M_a(p + s) = va + J_a s + Q(x0 + s) - Q(x0) (Q: the curvature memo, if any; x0: the
    /// distance from the try where J_a was fetched, [`JacobianReuse::PerStep`]) against b: linearized
    /// (vb + J_b s) without `inner`, or b itself, stepped with rollback, with `inner`. Returns
    /// b's status and outputs when b was left stepped at p + dp (the next try of a need not
    /// step it). On a failure of the model's iteration `dp` stays the Newton correction.
    #[allow(clippy::too_many_arguments)]
    fn refine_correction(
        &self,
        b: &mut dyn Unit,
        memo: Option<&CurvatureModel>,
        x0: Option<&[f64]>,
        inner: bool,
        held: bool,
        p_start: &[f64],
        p: &[f64],
        t: f64,
        h: f64,
        va: &[f64],
        vb: &[f64],
        r: &[f64],
        dp: &mut [f64],
        inner_steps: &mut usize,
    ) -> Result<Option<(StepStatus, Vec<f64>)>, UnitError> {
        let n = self.n;
        let newton: Vec<f64> = dp.to_vec();
        let norm = |x: &[f64]| x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let ja = self.blocks[0].jac.clone();
        let mut jb = self.blocks[1].jac.clone();
        let mut s = newton.clone();
        let mut q = vec![0.0; n];
        let mut dq = vec![0.0; n * n];
        let mut vbs = vb.to_vec();
        let mut status = None;
        let x0 = x0.map(<[f64]>::to_vec).unwrap_or_else(|| vec![0.0; n]);
        let mut q0 = vec![0.0; n];
        if let Some(c) = memo {
            c.eval(&x0, &mut q0, &mut dq);
        }
        let inner_tol = 1e-2 * self.opts.tol;
        let iters = if inner { INNER_MAX } else { 8 };
        for m in 0..iters {
            // b at p + s: stepped (inner) or linearized
            let ps: Vec<f64> = p.iter().zip(&s).map(|(x, y)| x + y).collect();
            if inner {
                let st = Self::eval_unit(b, held, true, p_start, &ps, t, h, &mut vbs)?;
                *inner_steps += 1;
                status = Some(st);
            } else {
                for i in 0..n {
                    vbs[i] = vb[i] + (0..n).map(|j| jb[i * n + j] * s[j]).sum::<f64>();
                }
            }
            match memo {
                Some(c) => {
                    let xs: Vec<f64> = x0.iter().zip(&s).map(|(a, b)| a + b).collect();
                    c.eval(&xs, &mut q, &mut dq);
                    q.iter_mut().zip(&q0).for_each(|(a, b)| *a -= b);
                }
                None => {
                    q.fill(0.0);
                    dq.fill(0.0);
                }
            }
            // rho = M_a(p + s) - V_b(p + s)
            let rho: Vec<f64> = (0..n)
                .map(|i| va[i] + (0..n).map(|j| ja[i * n + j] * s[j]).sum::<f64>() + q[i] - vbs[i])
                .collect();
            if !rho.iter().all(|x| x.is_finite()) {
                break;
            }
            if norm(&rho) < inner_tol || m + 1 == iters {
                // A model far from its linearization (the correction changed by more than the
                // Newton step itself) is not trusted: plain Newton.
                let ds: Vec<f64> = s.iter().zip(&newton).map(|(x, y)| x - y).collect();
                if norm(&ds) <= norm(&newton) && norm(&rho) < 0.5 * norm(r) {
                    dp.copy_from_slice(&s);
                    return Ok(status.map(|st| (st, vbs)));
                }
                break;
            }
            // b's derivative failing here (e.g. a replay across a valve event) ends the exact
            // solve, not the run: the Newton correction stands, as for a discard of b above
            if inner && b.coupled_jacobian(&mut jb).is_err() {
                break;
            }
            let mut jm: Vec<f64> = (0..n * n).map(|ij| ja[ij] + dq[ij] - jb[ij]).collect();
            let mut ds: Vec<f64> = rho.iter().map(|x| -x).collect();
            if !lu_solve(n, &mut jm, &mut ds) || ds.iter().any(|x| !x.is_finite()) {
                break;
            }
            for (x, d) in s.iter_mut().zip(&ds) {
                *x += d;
            }
        }
        // Newton's correction; b (if stepped) is not at p + dp
        Ok(None)
    }
}

/// IQN-ILS: how many difference columns of earlier steps are kept for reuse.
const IQN_REUSE: usize = 8;

impl Coupler {
    /// IQN-ILS columns (residual difference, input difference), newest first: this step's tries
    /// against the latest one, then the reused columns of earlier steps.
    #[allow(clippy::type_complexity)]
    fn iqn_columns(&self, res: &[Vec<f64>], tried: &[Vec<f64>]) -> Vec<(Vec<f64>, Vec<f64>)> {
        let k = res.len() - 1;
        let n = self.n;
        let mut cols: Vec<(Vec<f64>, Vec<f64>)> = (0..k)
            .rev()
            .map(|j| {
                (
                    (0..n).map(|i| res[k][i] - res[j][i]).collect(),
                    (0..n).map(|i| tried[k][i] - tried[j][i]).collect(),
                )
            })
            .collect();
        cols.extend(self.reuse.iter().cloned());
        cols
    }
}

/// IQN-ILS step: with the residual differences V and input differences W (`cols`, newest first),
/// alpha = argmin |V alpha + r| by modified Gram-Schmidt, dropping columns nearly dependent on
/// newer ones (|R_ii| < 1e-8 |V_i|), at most n; then dp = W alpha - J0^-1 (r + V alpha).
/// `j0` (row-major, overwritten) is the base Jacobian; `dp` (in: -r) becomes the update.
pub fn iqn_ils_update(
    n: usize,
    cols: &[(Vec<f64>, Vec<f64>)],
    r: &[f64],
    j0: &mut [f64],
    dp: &mut [f64],
) -> bool {
    let mut q: Vec<Vec<f64>> = Vec::new();
    let mut rr: Vec<Vec<f64>> = Vec::new(); // R's columns
    let mut kept: Vec<usize> = Vec::new();
    for (c, (v, _)) in cols.iter().enumerate() {
        if kept.len() == n {
            break;
        }
        let norm0 = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm0 == 0.0 || !norm0.is_finite() {
            continue;
        }
        let mut w = v.clone();
        let mut rc = vec![0.0; kept.len() + 1];
        for (a, qa) in q.iter().enumerate() {
            let d: f64 = qa.iter().zip(&w).map(|(x, y)| x * y).sum();
            rc[a] = d;
            for i in 0..n {
                w[i] -= d * qa[i];
            }
        }
        let nw = w.iter().map(|x| x * x).sum::<f64>().sqrt();
        if nw < 1e-8 * norm0 {
            continue;
        }
        rc[kept.len()] = nw;
        q.push(w.iter().map(|x| x / nw).collect());
        rr.push(rc);
        kept.push(c);
    }
    // alpha = -R^-1 Q^T r
    let m = kept.len();
    let mut alpha = vec![0.0; m];
    let qtr: Vec<f64> = q
        .iter()
        .map(|qa| qa.iter().zip(r).map(|(x, y)| x * y).sum())
        .collect();
    for a in (0..m).rev() {
        let mut s = -qtr[a];
        for b in a + 1..m {
            s -= rr[b][a] * alpha[b];
        }
        alpha[a] = s / rr[a][a];
    }
    // the part of r the differences do not explain, through J0
    let mut rest: Vec<f64> = r.to_vec();
    for (a, &c) in kept.iter().enumerate() {
        for i in 0..n {
            rest[i] += alpha[a] * cols[c].0[i];
        }
    }
    for x in rest.iter_mut() {
        *x = -*x;
    }
    if !lu_solve(n, j0, &mut rest) {
        return false;
    }
    for i in 0..n {
        dp[i] = rest[i];
        for (a, &c) in kept.iter().enumerate() {
            dp[i] += alpha[a] * cols[c].1[i];
        }
    }
    true
}

/// Solve A x = b in place (A row-major n x n, overwritten by its LU factors; b becomes x) by
/// Gaussian elimination with partial pivoting. Returns false if A is singular to working precision.
pub fn lu_solve(n: usize, a: &mut [f64], b: &mut [f64]) -> bool {
    let scale = a.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if scale.is_nan() || scale <= 0.0 || !scale.is_finite() {
        return false;
    }
    for c in 0..n {
        let piv = (c..n)
            .max_by(|&i, &j| {
                a[i * n + c]
                    .abs()
                    .partial_cmp(&a[j * n + c].abs())
                    .unwrap_or(std::cmp::Ordering::Equal)
            })
            .unwrap_or(c);
        if a[piv * n + c].abs() <= 1e-14 * scale {
            return false;
        }
        if piv != c {
            for j in 0..n {
                a.swap(c * n + j, piv * n + j);
            }
            b.swap(c, piv);
        }
        for i in c + 1..n {
            let f = a[i * n + c] / a[c * n + c];
            if f != 0.0 {
                for j in c..n {
                    a[i * n + j] -= f * a[c * n + j];
                }
                b[i] -= f * b[c];
            }
        }
    }
    for c in (0..n).rev() {
        let mut s = b[c];
        for j in c + 1..n {
            s -= a[c * n + j] * b[j];
        }
        b[c] = s / a[c * n + c];
    }
    true
}

#[cfg(test)]
mod tests {
    //! Mock units: a "heart" with the lumped law V = V0 + p / E (E constant per chamber, exact
    //! Jacobian) and a "circulation" where each chamber drains into a reservoir at pressure P_r
    //! through a resistance R, integrated exactly for the linear pressure ramp:
    //! V(t+h) = V(t) + h (P_r - (p(t) + p(t+h)) / 2) / R (trapezoidal in p, exact for the ramp).
    //! The coupled system is then dV/dt = (P_r - E (V - V0)) / R, with the analytic solution
    //! V(t) = V_inf + (V(0) - V_inf) exp(-E t / R), V_inf = V0 + P_r / E.
    use super::*;

    struct Heart {
        e: Vec<f64>,
        /// Curvature c of V = V0 + p / E + c p^2 (0: the lumped law).
        curv: f64,
        v0: Vec<f64>,
        p_end: Vec<f64>,
        exact: bool,
        /// Output offset that makes the coupling unsolvable when not zero and e is huge.
        nan_after: Option<f64>,
        t: f64,
        saved_t: f64,
    }
    impl Unit for Heart {
        fn name(&self) -> &str {
            "heart"
        }
        fn save_state(&mut self) -> Result<(), UnitError> {
            self.saved_t = self.t;
            Ok(())
        }
        fn restore_state(&mut self) -> Result<(), UnitError> {
            self.t = self.saved_t;
            Ok(())
        }
        fn set_coupled_inputs(&mut self, _s: &[f64], e: &[f64], _h: f64) -> Result<(), UnitError> {
            self.p_end = e.to_vec();
            Ok(())
        }
        fn do_step(&mut self, t: f64, h: f64) -> Result<StepStatus, UnitError> {
            assert!(
                (t - self.t).abs() < 1e-12,
                "step must start at the unit's time"
            );
            self.t = t + h;
            Ok(StepStatus::Ok)
        }
        fn coupled_outputs(&mut self, out: &mut [f64]) -> Result<(), UnitError> {
            for i in 0..out.len() {
                out[i] = self.v0[i] + self.p_end[i] / self.e[i] + self.curv * self.p_end[i].powi(2);
                if let Some(tn) = self.nan_after
                    && self.t > tn
                {
                    out[i] = f64::NAN;
                }
            }
            Ok(())
        }
        fn provides_jacobian(&self) -> bool {
            self.exact
        }
        fn coupled_jacobian(&mut self, jac: &mut [f64]) -> Result<(), UnitError> {
            let n = self.e.len();
            jac.fill(0.0);
            for i in 0..n {
                jac[i * n + i] = 1.0 / self.e[i] + 2.0 * self.curv * self.p_end[i];
            }
            Ok(())
        }
    }

    struct Circ {
        v: Vec<f64>,
        saved: Vec<f64>,
        pr: f64,
        r: f64,
        /// Nonlinear drain: flow (P_r - p) / R + nl (P_r - p)^2 (0: linear).
        nl: f64,
        /// The last step's size (for the exact Jacobian).
        h: f64,
        start: Vec<f64>,
        end: Vec<f64>,
        exact: bool,
        /// Report a zero Jacobian although it provides one (like a third-party FMU whose outputs are states).
        lie: bool,
        t: f64,
        saved_t: f64,
        steps: usize,
    }
    impl Unit for Circ {
        fn name(&self) -> &str {
            "circ"
        }
        fn save_state(&mut self) -> Result<(), UnitError> {
            self.saved = self.v.clone();
            self.saved_t = self.t;
            Ok(())
        }
        fn restore_state(&mut self) -> Result<(), UnitError> {
            self.v = self.saved.clone();
            self.t = self.saved_t;
            Ok(())
        }
        fn set_coupled_inputs(&mut self, s: &[f64], e: &[f64], _h: f64) -> Result<(), UnitError> {
            self.start = s.to_vec();
            self.end = e.to_vec();
            Ok(())
        }
        fn do_step(&mut self, t: f64, h: f64) -> Result<StepStatus, UnitError> {
            assert!(
                (t - self.t).abs() < 1e-12,
                "step must start at the unit's time"
            );
            self.steps += 1;
            self.h = h;
            for i in 0..self.v.len() {
                let dp = self.pr - 0.5 * (self.start[i] + self.end[i]);
                self.v[i] += h * (dp / self.r + self.nl * dp * dp);
            }
            self.t = t + h;
            Ok(StepStatus::Ok)
        }
        fn coupled_outputs(&mut self, out: &mut [f64]) -> Result<(), UnitError> {
            out.copy_from_slice(&self.v);
            Ok(())
        }
        fn provides_jacobian(&self) -> bool {
            self.exact
        }
        fn coupled_jacobian(&mut self, jac: &mut [f64]) -> Result<(), UnitError> {
            let n = self.v.len();
            jac.fill(0.0);
            if !self.lie {
                for i in 0..n {
                    let dp = self.pr - 0.5 * (self.start[i] + self.end[i]);
                    jac[i * n + i] = -0.5 * self.h * (1.0 / self.r + 2.0 * self.nl * dp);
                }
            }
            Ok(())
        }
    }

    fn setup(exact_heart: bool, exact_circ: bool) -> (Heart, Circ, Vec<f64>) {
        let e = vec![0.1, 0.05, 0.13, 0.5];
        let v0 = vec![5.0, 10.0, 4.0, 4.0];
        let p0 = vec![8.0, 4.0, 8.0, 4.0];
        let vinit: Vec<f64> = (0..4).map(|i| v0[i] + p0[i] / e[i]).collect();
        let heart = Heart {
            e,
            curv: 0.0,
            v0,
            p_end: p0.clone(),
            exact: exact_heart,
            nan_after: None,
            t: 0.0,
            saved_t: 0.0,
        };
        let circ = Circ {
            v: vinit.clone(),
            saved: vinit,
            pr: 12.0,
            r: 2.0,
            nl: 0.0,
            h: 0.001,
            start: p0.clone(),
            end: p0.clone(),
            exact: exact_circ,
            lie: false,
            t: 0.0,
            saved_t: 0.0,
            steps: 0,
        };
        (heart, circ, p0)
    }

    fn run(
        heart: &mut Heart,
        circ: &mut Circ,
        p0: Vec<f64>,
        opts: CouplingOptions,
        h: f64,
        tend: f64,
    ) -> (Coupler, Vec<StepReport>) {
        let mut c = Coupler::new(4, opts, 0.0, p0, heart, circ);
        let nsteps = (tend / h).round() as usize;
        let mut reps = Vec::new();
        for s in 0..nsteps {
            let t = s as f64 * h;
            reps.extend(c.advance(heart, circ, t, h).expect("coupling converges"));
        }
        (c, reps)
    }

    fn analytic(heart: &Heart, circ_pr: f64, circ_r: f64, p0: &[f64], t: f64) -> Vec<f64> {
        (0..4)
            .map(|i| {
                let e = heart.e[i];
                let vinf = heart.v0[i] + circ_pr / e;
                let v0 = heart.v0[i] + p0[i] / e;
                vinf + (v0 - vinf) * (-e * t / circ_r).exp()
            })
            .collect()
    }

    /// Exact Jacobians: every step converges below tol, in few tries, and the result approaches
    /// the analytic solution with second order in h (trapezoidal rule of the ramp).
    #[test]
    fn newton_exact_jacobians_match_analytic_second_order() {
        let mut errs = Vec::new();
        // Tolerance far below the discretization error so that the latter shows its order.
        let opts = CouplingOptions {
            tol: 1e-11,
            ..Default::default()
        };
        for h in [0.04, 0.02, 0.01] {
            let (mut heart, mut circ, p0) = setup(true, false);
            let (_c, reps) = run(&mut heart, &mut circ, p0.clone(), opts.clone(), h, 2.0);
            assert!(reps.iter().all(|r| r.residual < 1e-11));
            let ex = analytic(&heart, 12.0, 2.0, &p0, 2.0);
            let err = circ
                .v
                .iter()
                .zip(&ex)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            errs.push(err);
        }
        let order1 = (errs[0] / errs[1]).log2();
        let order2 = (errs[1] / errs[2]).log2();
        assert!(order1 > 1.9 && order2 > 1.9, "errors {errs:?}");
    }

    /// Finite differences with rollback (circulation without derivatives) converge to the same
    /// answer as exact Jacobians; Broyden updates keep the FD refreshes rare.
    #[test]
    fn finite_difference_fallback_agrees_with_exact() {
        let (mut h1, mut c1, p0) = setup(true, true);
        let (_, r1) = run(
            &mut h1,
            &mut c1,
            p0.clone(),
            CouplingOptions::default(),
            0.001,
            0.5,
        );
        let (mut h2, mut c2, p0) = setup(true, false);
        let (_, r2) = run(&mut h2, &mut c2, p0, CouplingOptions::default(), 0.001, 0.5);
        for (a, b) in c1.v.iter().zip(&c2.v) {
            assert!((a - b).abs() < 1e-7, "{a} vs {b}");
        }
        let fd: usize = r2.iter().map(|r| r.fd_steps).sum();
        // The heart's one-time check of its directional derivatives (4 columns) plus one FD
        // Jacobian of the circulation (4 columns) at the first step; the linear problem needs no more.
        assert_eq!(fd, 8);
        let mean_it = r1.iter().map(|r| r.iterations).sum::<usize>() as f64 / r1.len() as f64;
        assert!(
            mean_it <= 2.1,
            "mean tries per step with exact Jacobians: {mean_it}"
        );
    }

    /// A unit that claims directional derivatives but returns zeros is caught by the Auto check.
    #[test]
    fn auto_mode_detects_wrong_directional_derivatives() {
        let (mut heart, mut circ, p0) = setup(true, true);
        circ.lie = true;
        let (c, reps) = run(
            &mut heart,
            &mut circ,
            p0,
            CouplingOptions::default(),
            0.001,
            0.1,
        );
        assert!(!c.uses_directional(1));
        assert!(c.notes.iter().any(|n| n.contains("circ")));
        assert!(reps.iter().all(|r| r.residual < 1e-7));
    }

    /// A NaN from a unit leads to halvings and then a diagnosed stop, units restored.
    #[test]
    fn nan_gives_diagnosed_stop() {
        let (mut heart, mut circ, p0) = setup(true, false);
        heart.nan_after = Some(0.0105);
        let mut c = Coupler::new(4, CouplingOptions::default(), 0.0, p0, &heart, &circ);
        let h = 0.001;
        let mut stopped = None;
        for s in 0..20 {
            match c.advance(&mut heart, &mut circ, s as f64 * h, h) {
                Ok(_) => {}
                Err(d) => {
                    stopped = Some((s, d));
                    break;
                }
            }
        }
        let (s, d) = stopped.expect("must stop");
        assert_eq!(s, 10);
        assert!(d.reason.contains("non-finite"), "{}", d.reason);
        assert!(d.reason.contains("halvings"));
        // Units are back at the last accepted time.
        assert!((circ.t - 0.010).abs() < 1e-12 || (circ.t - 0.0105).abs() < 1e-3);
    }

    /// Outputs independent of the inputs on both sides: singular Jacobian, diagnosed stop.
    #[test]
    fn unsolvable_coupling_is_diagnosed() {
        let (mut heart, mut circ, p0) = setup(true, false);
        heart.e = vec![1e30; 4]; // V_heart = V0 regardless of p
        let mut c = Coupler::new(4, CouplingOptions::default(), 0.0, p0, &heart, &circ);
        circ.r = 1e30; // V_circ = const, different from V0
        let d = c
            .advance(&mut heart, &mut circ, 0.0, 0.001)
            .expect_err("must fail");
        assert!(
            d.reason.contains("singular") || d.reason.contains("no convergence"),
            "{}",
            d.reason
        );
        assert!(d.worst_pair.is_some());
        assert!(!d.residual_history.is_empty());
    }

    /// IQN-ILS on a linear residual r(p) = A p - b: without columns the update is the base
    /// Jacobian's Newton step; once the differences span the space it is A's Newton step whatever
    /// J0 (the secant equations fix the inverse), and a dependent column is dropped.
    #[test]
    fn iqn_ils_update_is_exact_once_the_differences_span() {
        let n = 3;
        let a = [4.0, 1.0, 0.5, -1.0, 3.0, 0.2, 0.3, -0.7, 2.0];
        let mul = |x: &[f64]| -> Vec<f64> {
            (0..n)
                .map(|i| (0..n).map(|j| a[i * n + j] * x[j]).sum())
                .collect()
        };
        let r = vec![0.3, -1.2, 0.8];
        let mut exact = r.iter().map(|x| -x).collect::<Vec<_>>();
        assert!(lu_solve(n, &mut a.clone(), &mut exact));
        let ident = |s: f64| {
            let mut j = vec![0.0; n * n];
            for i in 0..n {
                j[i * n + i] = s;
            }
            j
        };
        let mut dp = vec![0.0; n];
        assert!(iqn_ils_update(n, &[], &r, &mut ident(2.0), &mut dp));
        for i in 0..n {
            assert!((dp[i] + r[i] / 2.0).abs() < 1e-14);
        }
        let ws = [
            vec![1.0, 0.2, 0.0],
            vec![2.0, 0.4, 0.0], // dependent on the first: dropped
            vec![0.0, 1.0, -0.5],
            vec![0.3, 0.1, 1.0],
        ];
        let cols: Vec<_> = ws.iter().map(|w| (mul(w), w.clone())).collect();
        assert!(iqn_ils_update(n, &cols, &r, &mut ident(7.0), &mut dp));
        for i in 0..n {
            assert!((dp[i] - exact[i]).abs() < 1e-12, "{dp:?} vs {exact:?}");
        }
    }

    #[test]
    fn lu_solve_matches_known_solution() {
        let mut a = vec![0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 1.0];
        // x = (1, 2, 3): b = A x
        let mut b = vec![7.0, 3.0, 6.0];
        assert!(lu_solve(3, &mut a, &mut b));
        for (x, e) in b.iter().zip([1.0, 2.0, 3.0]) {
            assert!((x - e).abs() < 1e-14);
        }
        let mut s = vec![1.0, 2.0, 2.0, 4.0];
        let mut bb = vec![1.0, 1.0];
        assert!(!lu_solve(2, &mut s, &mut bb));
    }

    #[test]
    fn quadratic_predictor_is_exact_for_quadratics() {
        let (heart, circ, _) = setup(true, true);
        let mut c = Coupler::new(1, CouplingOptions::default(), 0.0, vec![0.0], &heart, &circ);
        let f = |t: f64| 3.0 * t * t - 2.0 * t + 1.0;
        c.hist = vec![
            (0.0, vec![f(0.0)]),
            (0.1, vec![f(0.1)]),
            (0.25, vec![f(0.25)]),
        ];
        assert!((c.predict(0.4)[0] - f(0.4)).abs() < 1e-12);
    }

    /// Exact Newton on the mock pair with a curved heart and/or a nonlinear circulation: the
    /// final volumes and the number of steps that needed a third try, for plain Newton and for
    /// the given refinements.
    fn curved_run(
        curv: f64,
        nl: f64,
        curvature: Curvature,
        inner_b: bool,
    ) -> (Vec<f64>, usize, usize) {
        let (mut heart, mut circ, p0) = setup(true, true);
        heart.curv = curv;
        circ.nl = nl;
        let opts = CouplingOptions {
            tol: 1e-7,
            // p(t+h) = p(t): corrections of the size of the step's change, as at a valve event
            predictor: Predictor::Constant,
            update: JacobianUpdate::Exact,
            curvature,
            inner_b,
            ..Default::default()
        };
        let (_c, reps) = run(&mut heart, &mut circ, p0, opts, 0.02, 1.0);
        assert_eq!(reps.len(), 50, "no halvings");
        assert!(reps.iter().all(|r| r.residual < 1e-7));
        let third = reps.iter().filter(|r| r.iterations >= 3).count();
        let inner: usize = reps.iter().map(|r| r.inner_steps).sum();
        (circ.v.clone(), third, inner)
    }

    fn max_diff(a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn secant_curvature_removes_the_third_tries_of_a_curved_heart() {
        // V = V0 + p / E + 0.05 p^2: a Newton correction of dp misses by 0.05 dp^2
        let (v_plain, third_plain, _) = curved_run(0.05, 0.0, Curvature::None, false);
        let (v_sec, third_sec, inner) = curved_run(0.05, 0.0, Curvature::Secant, false);
        assert!(third_plain >= 10, "plain Newton: {third_plain} third tries");
        // the quadratic model is exact for this heart once the corrections spanned the inputs
        // (the first steps)
        assert!(third_sec <= 3, "secant curvature: {third_sec} third tries");
        assert_eq!(inner, 0);
        // the same solution, to the tolerance
        assert!(max_diff(&v_plain, &v_sec) < 1e-6, "{v_plain:?} {v_sec:?}");
    }

    #[test]
    fn exact_circulation_solve_leaves_only_the_heart_nonlinearity() {
        // a linear heart and a nonlinear circulation: once b is solved exactly against a's
        // (exact) linearization, the second try of a meets the tolerance
        let (v_plain, third_plain, _) = curved_run(0.0, 0.5, Curvature::None, false);
        let (v_in, third_in, inner) = curved_run(0.0, 0.5, Curvature::None, true);
        assert!(third_plain >= 10, "plain Newton: {third_plain} third tries");
        assert_eq!(
            third_in, 0,
            "exact circulation solve: {third_in} third tries"
        );
        assert!(inner >= 50, "b's own steps: {inner}");
        assert!(max_diff(&v_plain, &v_in) < 1e-6, "{v_plain:?} {v_in:?}");
        // both together on a curved heart and a nonlinear circulation
        let (v_p2, third_p2, _) = curved_run(0.05, 0.5, Curvature::None, false);
        let (v_b2, third_b2, _) = curved_run(0.05, 0.5, Curvature::Secant, true);
        assert!(third_b2 <= 3 && third_p2 >= 10, "{third_p2} -> {third_b2}");
        assert!(max_diff(&v_p2, &v_b2) < 1e-6, "{v_p2:?} {v_b2:?}");
    }

    /// The curved heart and nonlinear circulation of the runs above, with the given reuse of
    /// a's Jacobian: (final volumes, tries, a's Jacobian requests, max accepted residual).
    fn reuse_run(reuse_a: JacobianReuse, curvature: Curvature) -> (Vec<f64>, usize, usize, f64) {
        let (mut heart, mut circ, p0) = setup(true, true);
        heart.curv = 0.05;
        circ.nl = 0.5;
        let opts = CouplingOptions {
            tol: 1e-7,
            predictor: Predictor::Constant,
            update: JacobianUpdate::Exact,
            curvature,
            inner_b: true,
            reuse_a,
            ..Default::default()
        };
        let (c, reps) = run(&mut heart, &mut circ, p0, opts, 0.02, 1.0);
        assert_eq!(reps.len(), 50, "no halvings");
        let tries = reps.iter().map(|r| r.iterations).sum();
        let req: usize = reps.iter().map(|r| r.jacobian_requests).sum();
        assert_eq!(req, c.requests_a, "no failed attempts");
        let res = reps.iter().map(|r| r.residual).fold(0.0, f64::max);
        (circ.v.clone(), tries, req, res)
    }

    #[test]
    fn per_step_jacobian_asks_once_per_step_and_converges_to_the_same_solution() {
        for curvature in [Curvature::Secant, Curvature::None] {
            let (v_old, tries_old, req_old, res_old) =
                reuse_run(JacobianReuse::EveryTry, curvature);
            let (v_new, tries_new, req_new, res_new) = reuse_run(JacobianReuse::PerStep, curvature);
            eprintln!(
                "{curvature:?}: tries {tries_old} -> {tries_new}, requests {req_old} -> {req_new}"
            );
            assert!(res_old < 1e-7 && res_new < 1e-7);
            // a true Newton asks after every failed try
            assert_eq!(req_old, tries_old - 50);
            // every step needs one (the constant predictor's first try misses by the step's
            // change); a second only where the reuse is predicted to miss
            assert!(
                req_new >= 50 && req_new < req_old,
                "{curvature:?}: {req_old} -> {req_new}"
            );
            // the reused Jacobian costs at most one try in ten steps here
            assert!(tries_new <= tries_old + 5, "{tries_old} -> {tries_new}");
            assert!(max_diff(&v_old, &v_new) < 1e-6, "{v_old:?} {v_new:?}");
        }
    }
}

#[cfg(test)]
mod interface_mode {
    //! Linearised coupled step of a chamber with an open inflow valve (docs/verification-lv3d.md,
    //! "Mechanism"): the wall is an oscillator in volume coordinates, m x'' + c x' + k x = p,
    //! integrated by Newmark / generalized-alpha with the load at the step's end (force-averaged,
    //! as `heart::dynamics::Stepper`); the blood is the valve's inertance, L Q' = -p, with
    //! V' = Q integrated exactly for the pressure the circulation sees over the step (the ramp from
    //! p_n to p_{n+1}, or p_{n+1} held); the coupling enforces x_{n+1} = V_{n+1}. The step map of
    //! (x, v, a, Q, p) is linear; its eigenvalues with a negative real part are the spurious
    //! interface (period-2) modes.

    /// (alpha_m, alpha_f, beta, gamma) of a wall integrator.
    type Scheme = (f64, f64, f64, f64);
    const PAPER: Scheme = (0.0, 0.0, 0.3, 0.6);
    fn gen_alpha(r: f64) -> Scheme {
        let am = (2.0 * r - 1.0) / (r + 1.0);
        let af = r / (r + 1.0);
        (am, af, 0.25 * (1.0 - am + af).powi(2), 0.5 - am + af)
    }

    /// One coupled step of the state s = [x, v, a, Q, p].
    fn step(
        w: Scheme,
        (m, c, k): (f64, f64, f64),
        l: f64,
        h: f64,
        held: bool,
        s: &[f64],
    ) -> Vec<f64> {
        let (am, af, b, g) = w;
        let (x, v, a, q, p0) = (s[0], s[1], s[2], s[3], s[4]);
        let wall = |p1: f64| {
            let xp = x + h * v + h * h * (0.5 - b) * a;
            let vp = v + h * (1.0 - g) * a;
            let lhs = (1.0 - am) * m + (1.0 - af) * (c * h * g + k * h * h * b);
            let rhs = (1.0 - af) * (p1 - c * vp - k * xp) + af * (p0 - c * v - k * x) - am * m * a;
            let a1 = rhs / lhs;
            [xp + h * h * b * a1, vp + h * g * a1, a1]
        };
        // exact integral of L Q' = -p(s): weights of p_n, p_{n+1} in V and in Q
        let (w0, w1, u0, u1) = if held {
            (0.0, 0.5, 0.0, 1.0)
        } else {
            (1.0 / 3.0, 1.0 / 6.0, 0.5, 0.5)
        };
        let blood = |p1: f64| x + h * q - h * h / l * (w0 * p0 + w1 * p1);
        let (xw0, xw1) = (wall(0.0)[0], wall(1.0)[0]);
        let (xb0, xb1) = (blood(0.0), blood(1.0));
        let p1 = (xb0 - xw0) / ((xw1 - xw0) - (xb1 - xb0));
        let [x1, v1, a1] = wall(p1);
        vec![x1, v1, a1, q - h / l * (u0 * p0 + u1 * p1), p1]
    }

    /// Eigenvalues (re, im) of a small dense matrix: characteristic polynomial by
    /// Faddeev-LeVerrier, roots by Durand-Kerner.
    fn eigenvalues(a: &[Vec<f64>]) -> Vec<(f64, f64)> {
        let n = a.len();
        let mut c = vec![0.0; n + 1];
        c[n] = 1.0;
        let mut mk = vec![vec![0.0; n]; n];
        for k in 1..=n {
            let mut m2 = vec![vec![0.0; n]; n];
            for i in 0..n {
                for j in 0..n {
                    m2[i][j] = (0..n).map(|l| a[i][l] * mk[l][j]).sum();
                }
                m2[i][i] += c[n - k + 1];
            }
            mk = m2;
            let tr: f64 = (0..n)
                .map(|i| (0..n).map(|l| a[i][l] * mk[l][i]).sum::<f64>())
                .sum();
            c[n - k] = -tr / k as f64;
        }
        let mul = |a: (f64, f64), b: (f64, f64)| (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
        let div = |a: (f64, f64), b: (f64, f64)| {
            let d = b.0 * b.0 + b.1 * b.1;
            ((a.0 * b.0 + a.1 * b.1) / d, (a.1 * b.0 - a.0 * b.1) / d)
        };
        let mut z: Vec<(f64, f64)> = (0..n)
            .map(|k| {
                let t = 0.4 + 0.9 * k as f64;
                (1.3 * t.cos(), 1.3 * t.sin())
            })
            .collect();
        for _ in 0..2000 {
            for i in 0..n {
                let mut p = (1.0, 0.0);
                for k in (0..n).rev() {
                    p = mul(p, z[i]);
                    p.0 += c[k];
                }
                let mut d = (1.0, 0.0);
                for j in 0..n {
                    if j != i {
                        d = mul(d, (z[i].0 - z[j].0, z[i].1 - z[j].1));
                    }
                }
                let q = div(p, d);
                z[i] = (z[i].0 - q.0, z[i].1 - q.1);
            }
        }
        z
    }

    /// Largest |lambda| among the eigenvalues with Re lambda < 0 (the interface modes).
    fn spurious_radius(w: Scheme, mck: (f64, f64, f64), l: f64, h: f64, held: bool) -> f64 {
        let n = 5;
        let mut a = vec![vec![0.0; n]; n];
        for j in 0..n {
            let mut e = vec![0.0; n];
            e[j] = 1.0;
            let r = step(w, mck, l, h, held, &e);
            for i in 0..n {
                a[i][j] = r[i];
            }
        }
        eigenvalues(&a)
            .iter()
            .filter(|z| z.0 < 0.0)
            .map(|z| z.0.hypot(z.1))
            .fold(0.0, f64::max)
    }

    /// The mitral inertance of the circulation fully open (tab:CircWholeHeartParameter: A_ref
    /// 15 cm^2, M_max 0.7, rho 1060 kg/m^3: L = 2 pi rho / sqrt(A_eff)), mmHg s^2/mL, and h.
    const L: f64 = 8.5e-4;
    const H: f64 = 2e-3;

    /// A quasi-static wall (no mass) of compliance C under the ramp: the characteristic
    /// polynomial of the step is 6 eps (lambda - 1)^2 + lambda^2 + 4 lambda + 1 = 0 with
    /// eps = L C / h^2 (derived by hand), so lambda -> -2 - sqrt(3) for a stiff chamber and the
    /// mode is unstable below eps = 1/12. The numerical step map agrees; held inputs are stable.
    #[test]
    fn ramp_with_a_stiff_chamber_has_the_eigenvalue_minus_2_minus_sqrt3() {
        let rho = |eps: f64, held: bool| {
            let c = eps * H * H / L;
            spurious_radius(PAPER, (1e-15, 0.0, 1.0 / c), L, H, held)
        };
        assert!((rho(1e-9, false) - (2.0 + 3f64.sqrt())).abs() < 1e-5);
        let analytic = |eps: f64| {
            // roots of (6 eps + 1) l^2 + (4 - 12 eps) l + (6 eps + 1)
            let (a, b) = (6.0 * eps + 1.0, 4.0 - 12.0 * eps);
            let d = b * b - 4.0 * a * a;
            if d > 0.0 {
                (b + d.sqrt()) / (2.0 * a)
            } else {
                1.0
            }
        };
        for eps in [1e-3, 0.02, 0.05, 0.08] {
            assert!((rho(eps, false) - analytic(eps)).abs() < 1e-6, "{eps}");
            assert!(rho(eps, false) > 1.0);
        }
        assert!(rho(0.09, false) <= 1.0 + 1e-9);
        for eps in [1e-9, 1e-3, 0.05, 1.0] {
            assert!(rho(eps, true) <= 1.0 + 1e-9, "held, eps {eps}");
        }
    }

    /// Over wall-to-blood inertance ratios m/L 1e-3..10 and wall frequencies omega h 0.01..1000
    /// (Rayleigh alpha1 = 500 1/s): the ramp is unstable for every wall integrator somewhere in
    /// that range (at a stiff wall); held inputs with the paper's Newmark leave the mode neutral
    /// (|lambda| = 1: beta 0.3 < (gamma + 1/2)^2 / 4 gives no high-frequency dissipation
    /// here), with generalized-alpha (rho_inf <= 0.9) it is damped everywhere. At a wall like the
    /// LV's (m/L 1e-2, omega h 0.5) the paper's scheme with the ramp grows by 3.5 % per step.
    #[test]
    fn held_inputs_with_generalized_alpha_damp_the_interface_mode() {
        let worst = |w: Scheme, held: bool| {
            let mut r: f64 = 0.0;
            for im in 0..=8 {
                let m = 10f64.powf(-3.0 + 0.5 * im as f64) * L;
                for iw in 0..=10 {
                    let wh = 10f64.powf(-2.0 + 0.5 * iw as f64);
                    r = r.max(spurious_radius(
                        w,
                        (m, 500.0 * m, m * (wh / H).powi(2)),
                        L,
                        H,
                        held,
                    ));
                }
            }
            r
        };
        for w in [PAPER, gen_alpha(0.5)] {
            assert!(worst(w, false) > 3.7, "ramp");
        }
        assert!((worst(PAPER, true) - 1.0).abs() < 1e-6);
        for r in [0.0, 0.5, 0.9] {
            assert!(worst(gen_alpha(r), true) < 1.0, "rho_inf {r}");
        }
        // With the paper's stiffness-proportional damping alpha2 as well (c = alpha1 m + alpha2 k):
        // still |lambda| < 1, but only just (0.9999997 at m/L 1, omega h 1000): a stiff, viscous
        // wall has a tiny step compliance, the limit lambda = -1 + 8 eps of the quasi-static case,
        // so the mode is weakly damped (docs/verification-lv3d.md, "Filling").
        for a2 in [0.005, 0.015, 0.03] {
            let mut r: f64 = 0.0;
            for im in 0..=8 {
                let m = 10f64.powf(-3.0 + 0.5 * im as f64) * L;
                for iw in 0..=10 {
                    let wh = 10f64.powf(-2.0 + 0.5 * iw as f64);
                    let k = m * (wh / H).powi(2);
                    let x = spurious_radius(gen_alpha(0.5), (m, 500.0 * m + a2 * k, k), L, H, true);
                    r = r.max(x);
                }
            }
            eprintln!("held, generalized-alpha 0.5, alpha2 {a2} s: worst |lambda| {r:.7}");
            assert!(r < 1.0, "alpha2 {a2}: {r}");
        }
        let m = 1e-2 * L;
        let lv = (m, 500.0 * m, m * (0.5 / H).powi(2));
        let paper_ramp = spurious_radius(PAPER, lv, L, H, false);
        assert!((paper_ramp - 1.0346).abs() < 1e-3, "{paper_ramp}");
        assert!(spurious_radius(gen_alpha(0.5), lv, L, H, true) < 0.65);
    }
}

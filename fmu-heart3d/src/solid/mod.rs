//! 3D left ventricle chamber of heart3d (issue 5; docs/design.md sections 2, 4; paper sec. "Active and
//! passive mechanics", "Coupling", "Initialization").
//!
//! * [`geometry`]: human-sized truncated ellipsoid, rule-based fibres, prescribed activation.
//! * [`activation`]: activation from endocardial sites by the eikonal equation (`ep`).
//! * [`unload`]: backward-displacement unloading (Marx et al. 2021).
//! * [`output`]: VTU time series (u, E_ff, S_ff, t_a) and the EDPVR CSV.
//!
//! Per communication step [t, t+h] with end pressure p (mmHg): one implicit generalized-alpha step
//! (default, rho_inf 0.5) or Newmark step (eq:UpdateDisplacement..eq:UpdateAcceleration, the
//! paper's beta 0.3, gamma 0.6: scene key `time_integration = "newmark"`), Rayleigh damping, of
//! `mechanics::MechanicsProblem`'s equations (P1 or the locking-free averaged nodal pressure,
//! `formulation = "ANP"`) with the cavity pressure p and eq:Sa active stress at t + h (mod the
//! cycle length), solved by the heart's one step solver, `heart::dynamics::Stepper` (one cavity;
//! exact Newton, GMRES on the true step tangent preconditioned by a lagged LDL^T, warm starts
//! across the coupling's tries); the output is the cavity volume (closed by a lid over the base,
//! mL). dV/dp (mL/mmHg) = (dV/du) (-K^{-1} dR/dp) with K the exact step tangent at the converged
//! state, with every step (it is also the next try's predictor). The chamber's whole mutable state is the
//! `mechanics::State` (u, v, a, t, loads), which is what the FMU state and its serialization carry;
//! the solver's warm-start data and factorization are a cache that changes iteration counts, not
//! the converged result (to the Newton tolerance).

pub mod activation;
pub mod geometry;
pub mod output;
pub mod unload;

use geometry::{LvGeometry, REGION_MYO, REGION_SCAR, TAG_BASE, TAG_ENDO};
use heart::dynamics::{Counters, Integrator, StepOptions, Stepper};
use mechanics::active::{ActiveForm, ActiveParams};
use mechanics::laws::{Law, Usyk};
use mechanics::{
    Activation, Bcs, Dynamics, Formulation, Loads, Material, MechanicsProblem, NewtonOptions,
    ProblemConfig, State,
};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::heart::StepFailure;

/// Pa per mmHg and mL per m^3 (the workspace's one definition, `fmi2::units`).
pub use fmi2::units::{ML_PER_M3 as ML, PA_PER_MMHG as MMHG};

/// The `[heart.LV.solid]` table (all keys optional).
#[allow(non_snake_case)]
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SolidTable {
    /// elements [through the wall, apex to base, around]
    pub mesh: Option<[usize; 3]>,
    /// scale of the Land ellipsoid (1 = 7/17 mm endocardial radii)
    pub scale: Option<f64>,
    /// helix angle [endo, epi] in degrees
    pub helix: Option<[f64; 2]>,
    /// "P1" (paper) or "ANP" (averaged nodal pressure)
    pub formulation: Option<String>,
    /// bulk modulus kappa (Pa) of eq:usyk
    pub kappa: Option<f64>,
    /// stiffness mu (Pa) of eq:usyk for the myocardium (tab:PassiveMech 325.56 Pa)
    pub mu: Option<f64>,
    /// exponent alpha of eq:usyk for the myocardium (tab:PassiveMech 22)
    pub alpha: Option<f64>,
    /// which diagonal terms of eq:usyk's Q act only in tension (mechanics::laws, issue 15): "none"
    /// (eq:usyk, the paper), "f" (fibre), "fs" (fibre and in-plane cross-fibre), "fsn" (all three)
    pub tension_only: Option<String>,
    /// eq:Sa peak tension (Pa), tab:ActiveTension LV 450 kPa
    pub S_peak: Option<f64>,
    /// eq:Sa base time constant of contraction tau_c0 (s), tab:ActiveTension LV 0.25 s
    pub tau_c0: Option<f64>,
    /// eq:Sa length dependence of the upstroke time ld_up (s), tab:ActiveTension 0.5 s
    pub ld_up: Option<f64>,
    /// eq:Sa time constant of relaxation tau_r (s), tab:ActiveTension LV 0.08 s
    pub tau_r: Option<f64>,
    /// eq:Sa duration of active contraction t_dur (s), tab:ActiveTension LV 0.54 s
    pub t_dur: Option<f64>,
    /// eq:Sa minimum fibre stretch lambda_0 (phi = 0 below it), tab:ActiveTension 0.7
    pub lambda0: Option<f64>,
    pub activation_onset: Option<f64>,
    pub activation_apex_to_base: Option<f64>,
    pub activation_endo_to_epi: Option<f64>,
    /// "prescribed" (onset + apex_to_base l + endo_to_epi t) or "eikonal" (from endocardial sites)
    pub activation: Option<String>,
    /// eikonal: (v_f, v_s, v_n) in m/s (paper: 0.6, 0.4, 0.2)
    pub conduction_velocity: Option<[f64; 3]>,
    /// eikonal: endocardial nodes with l <= stimulus_extent are stimulus sites (at onset +
    /// apex_to_base l)
    pub stimulus_extent: Option<f64>,
    /// diastatic pressure (mmHg) of the input geometry (unloading target)
    pub diastatic_pressure: Option<f64>,
    pub unloading: Option<bool>,
    /// unloading tolerance as a fraction of the mean edge length
    pub unloading_tol: Option<f64>,
    pub edpvr_max_pressure: Option<f64>,
    /// scar-like sector [half angle deg, l_min, l_max] (mu x2, alpha x5, passive)
    pub scar: Option<[f64; 3]>,
    /// folder for the VTU series, EDPVR and timing CSVs (relative to the scene file)
    pub output: Option<String>,
    /// VTU output interval (s); 0: none
    pub vtu_interval: Option<f64>,
    pub newton_rtol: Option<f64>,
    /// Rayleigh damping [alpha1 (1/s), alpha2 (s)] (paper: 500, 0.005)
    pub rayleigh: Option<[f64; 2]>,
    /// "generalized-alpha" (default, `rho_inf`) or "newmark" (`newmark` = [beta, gamma])
    pub time_integration: Option<String>,
    /// generalized-alpha spectral radius at omega h -> infinity, in [0, 1] (default 0.5)
    pub rho_inf: Option<f64>,
    /// Newmark [beta, gamma] (paper: 0.3, 0.6)
    pub newmark: Option<[f64; 2]>,
}

/// A checked 3D LV specification.
#[derive(Debug, Clone, PartialEq)]
pub struct SolidSpec {
    pub mesh: [usize; 3],
    pub scale: f64,
    pub helix: [f64; 2],
    pub formulation: Formulation,
    pub kappa: f64,
    /// eq:usyk mu of the myocardium (Pa); the scar keeps tab:PassiveMech's 2 x 325.56 Pa
    pub mu: f64,
    /// eq:usyk alpha of the myocardium (the scar keeps 5 x 22)
    pub alpha: f64,
    /// the myocardium's tension-only diagonal terms (f, s, n) of Q; all false: eq:usyk
    pub tension_only: [bool; 3],
    pub active: ActiveParams,
    pub activation: [f64; 3],
    /// Some: eikonal activation from endocardial sites (then `activation[2]` is unused)
    pub eikonal: Option<activation::EikonalActivation>,
    pub diastatic_pressure: f64,
    pub unloading: bool,
    pub unloading_tol: f64,
    pub edpvr_max_pressure: f64,
    pub scar: Option<[f64; 3]>,
    pub output: Option<PathBuf>,
    pub vtu_interval: f64,
    pub newton_rtol: f64,
    pub cycle_length: f64,
    pub rayleigh: [f64; 2],
    pub integrator: Integrator,
}

impl Default for SolidSpec {
    fn default() -> Self {
        Self {
            mesh: [2, 8, 12],
            scale: 3.6,
            helix: [60.0, -60.0],
            formulation: Formulation::P1,
            kappa: 1e6,
            mu: 325.56,
            alpha: 22.0,
            tension_only: [false; 3],
            active: ActiveParams::lv(),
            activation: [0.14, 0.03, 0.015],
            eikonal: None,
            diastatic_pressure: 8.0,
            unloading: true,
            unloading_tol: 1e-3,
            edpvr_max_pressure: 30.0,
            scar: None,
            output: None,
            vtu_interval: 0.0,
            newton_rtol: 1e-10,
            cycle_length: 1.2,
            rayleigh: [500.0, 0.005],
            integrator: Integrator::GeneralizedAlpha { rho_inf: 0.5 },
        }
    }
}

impl SolidSpec {
    /// Check a table; errors are (key below `heart.LV.solid.`, message). `base` resolves `output`.
    pub fn from_table(
        t: &SolidTable,
        base: Option<&Path>,
        cycle_length: f64,
    ) -> Result<Self, (String, String)> {
        let mut s = SolidSpec {
            cycle_length,
            ..Default::default()
        };
        let bad = |k: &str, m: String| Err((k.to_string(), m));
        if let Some(m) = t.mesh {
            if m[0] < 1 || m[1] < 2 || m[2] < 4 || m.iter().product::<usize>() > 200_000 {
                return bad(
                    "mesh",
                    format!("[n_t >= 1, n_u >= 2, n_v >= 4] with n_t n_u n_v <= 200000, got {m:?}"),
                );
            }
            s.mesh = m;
        }
        if let Some(x) = t.scale {
            if !(x > 0.1 && x < 20.0) {
                return bad("scale", format!("must be in (0.1, 20), got {x}"));
            }
            s.scale = x;
        }
        if let Some(h) = t.helix {
            if h.iter().any(|a| a.is_nan() || a.abs() > 90.0) {
                return bad(
                    "helix",
                    format!("angles must be in [-90, 90] deg, got {h:?}"),
                );
            }
            s.helix = h;
        }
        match t.formulation.as_deref() {
            None | Some("P1") => {}
            Some("ANP") => s.formulation = Formulation::AveragedNodalPressure,
            Some(f) => return bad("formulation", format!("{f:?}; allowed: \"P1\", \"ANP\"")),
        }
        if let Some(k) = t.kappa {
            if !(1e3..=1e9).contains(&k) {
                return bad("kappa", format!("must be in [1e3, 1e9] Pa, got {k}"));
            }
            s.kappa = k;
        }
        if let Some(m) = t.mu {
            if !(1.0..=1e5).contains(&m) {
                return bad("mu", format!("must be in [1, 1e5] Pa, got {m}"));
            }
            s.mu = m;
        }
        if let Some(a) = t.alpha {
            if !(0.1..=200.0).contains(&a) {
                return bad("alpha", format!("must be in [0.1, 200], got {a}"));
            }
            s.alpha = a;
        }
        match t.tension_only.as_deref() {
            None | Some("none") => {}
            Some("f") => s.tension_only = [true, false, false],
            Some("fs") => s.tension_only = [true, true, false],
            Some("fsn") => s.tension_only = [true, true, true],
            Some(x) => {
                return bad(
                    "tension_only",
                    format!("{x:?}; allowed: \"none\" (eq:usyk), \"f\", \"fs\", \"fsn\""),
                );
            }
        }
        if let Some(x) = t.S_peak {
            if !(0.0..=1e7).contains(&x) {
                return bad("S_peak", format!("must be in [0, 1e7] Pa, got {x}"));
            }
            s.active.s_peak = x;
        }
        // eq:Sa's kinetics (tab:ActiveTension's LV values by default)
        for (k, v, lo, hi, unit) in [
            ("tau_c0", t.tau_c0, 1e-3, 1.0, " s"),
            ("ld_up", t.ld_up, 0.0, 2.0, " s"),
            ("tau_r", t.tau_r, 1e-3, 1.0, " s"),
            ("t_dur", t.t_dur, 0.05, cycle_length, " s"),
            ("lambda0", t.lambda0, 0.5, 1.2, ""),
        ] {
            let Some(x) = v else { continue };
            if !(lo..=hi).contains(&x) {
                return bad(k, format!("must be in [{lo}, {hi}]{unit}, got {x}"));
            }
            let a = &mut s.active;
            *match k {
                "tau_c0" => &mut a.tau_c0,
                "ld_up" => &mut a.ld_up,
                "tau_r" => &mut a.tau_r,
                "t_dur" => &mut a.t_dur,
                _ => &mut a.lambda0,
            } = x;
        }
        for (i, (k, v)) in [
            ("activation_onset", t.activation_onset),
            ("activation_apex_to_base", t.activation_apex_to_base),
            ("activation_endo_to_epi", t.activation_endo_to_epi),
        ]
        .into_iter()
        .enumerate()
        {
            if let Some(v) = v {
                if !(v >= 0.0 && v < cycle_length) {
                    return bad(
                        k,
                        format!("must be in [0, cycle_length = {cycle_length}) s, got {v}"),
                    );
                }
                s.activation[i] = v;
            }
        }
        match t.activation.as_deref() {
            None | Some("prescribed") => {}
            Some("eikonal") => {
                let mut e = activation::EikonalActivation::default();
                if let Some(v) = t.conduction_velocity {
                    if v.iter().any(|x| !(*x > 0.0 && *x <= 10.0)) {
                        return bad(
                            "conduction_velocity",
                            format!("[v_f, v_s, v_n] each in (0, 10] m/s, got {v:?}"),
                        );
                    }
                    e.velocity = v;
                }
                if let Some(x) = t.stimulus_extent {
                    if !(x > 0.0 && x <= 1.0) {
                        return bad(
                            "stimulus_extent",
                            format!(
                                "must be in (0, 1] (long-axis fraction from the apex), got {x}"
                            ),
                        );
                    }
                    e.extent = x;
                }
                s.eikonal = Some(e);
            }
            Some(a) => {
                return bad(
                    "activation",
                    format!("{a:?}; allowed: \"prescribed\", \"eikonal\""),
                );
            }
        }
        if s.eikonal.is_none() && (t.conduction_velocity.is_some() || t.stimulus_extent.is_some()) {
            return bad(
                "activation",
                "conduction_velocity and stimulus_extent need activation = \"eikonal\"".into(),
            );
        }
        let a = s.activation;
        if a[0] + a[1] + a[2] + s.active.t_emd + s.active.t_dur > cycle_length {
            return bad(
                "activation_onset",
                format!(
                    "the last tension (onset + apex_to_base + endo_to_epi + t_emd + t_dur = {:.3} s) must end within the cycle ({cycle_length} s)",
                    a[0] + a[1] + a[2] + s.active.t_emd + s.active.t_dur
                ),
            );
        }
        if let Some(p) = t.diastatic_pressure {
            if !(0.0..=40.0).contains(&p) {
                return bad(
                    "diastatic_pressure",
                    format!("must be in [0, 40] mmHg, got {p}"),
                );
            }
            s.diastatic_pressure = p;
        }
        if let Some(u) = t.unloading {
            s.unloading = u;
        }
        if let Some(x) = t.unloading_tol {
            if !(x > 0.0 && x <= 0.1) {
                return bad(
                    "unloading_tol",
                    format!("must be in (0, 0.1] (fraction of the mean edge), got {x}"),
                );
            }
            s.unloading_tol = x;
        }
        if let Some(x) = t.edpvr_max_pressure {
            if !(0.0..=60.0).contains(&x) {
                return bad(
                    "edpvr_max_pressure",
                    format!("must be in [0, 60] mmHg, got {x}"),
                );
            }
            s.edpvr_max_pressure = x;
        }
        if let Some(sc) = t.scar {
            if !(sc[0] > 0.0 && sc[0] <= 180.0 && sc[1] >= 0.0 && sc[1] < sc[2] && sc[2] <= 1.0) {
                return bad(
                    "scar",
                    format!("[half angle in (0, 180] deg, 0 <= l_min < l_max <= 1], got {sc:?}"),
                );
            }
            s.scar = Some(sc);
        }
        if let Some(o) = &t.output {
            let p = Path::new(o);
            s.output = Some(match base {
                Some(b) if p.is_relative() => b.join(p),
                _ => p.to_path_buf(),
            });
        }
        if let Some(x) = t.vtu_interval {
            if !(x >= 0.0 && x.is_finite()) {
                return bad("vtu_interval", format!("must be >= 0 s, got {x}"));
            }
            s.vtu_interval = x;
        }
        if let Some(x) = t.newton_rtol {
            if !(1e-14..=1e-6).contains(&x) {
                return bad("newton_rtol", format!("must be in [1e-14, 1e-6], got {x}"));
            }
            s.newton_rtol = x;
        }
        if let Some(r) = t.rayleigh {
            if !(r[0] >= 0.0 && r[0] <= 1e4 && r[1] >= 0.0 && r[1] <= 0.1) {
                return bad(
                    "rayleigh",
                    format!("[alpha1 in [0, 1e4] 1/s, alpha2 in [0, 0.1] s], got {r:?}"),
                );
            }
            s.rayleigh = r;
        }
        match t.time_integration.as_deref() {
            None | Some("generalized-alpha") => {
                if t.newmark.is_some() {
                    return bad(
                        "newmark",
                        "[beta, gamma] needs time_integration = \"newmark\"".into(),
                    );
                }
                let r = t.rho_inf.unwrap_or(0.5);
                if !(0.0..=1.0).contains(&r) {
                    return bad("rho_inf", format!("must be in [0, 1], got {r}"));
                }
                s.integrator = Integrator::GeneralizedAlpha { rho_inf: r };
            }
            Some("newmark") => {
                if t.rho_inf.is_some() {
                    return bad(
                        "rho_inf",
                        "needs time_integration = \"generalized-alpha\"".into(),
                    );
                }
                let [beta, gamma] = t.newmark.unwrap_or([0.3, 0.6]);
                if !((0.5..=1.0).contains(&gamma) && (0.25 * gamma..=0.5).contains(&beta)) {
                    return bad(
                        "newmark",
                        format!(
                            "[beta, gamma] with 0.5 <= gamma <= 1 and gamma / 4 <= beta <= 0.5, got {:?}",
                            [beta, gamma]
                        ),
                    );
                }
                s.integrator = Integrator::Newmark { beta, gamma };
            }
            Some(x) => {
                return bad(
                    "time_integration",
                    format!("{x:?}; allowed: \"generalized-alpha\", \"newmark\""),
                );
            }
        }
        Ok(s)
    }

    /// The mechanics configuration: eq:usyk myocardium (tab:PassiveMech) with this kappa, scar
    /// (mu x2, alpha x5, passive) in region 2, base clamped, endocardial pressure on cavity 0.
    pub fn problem_config(&self) -> ProblemConfig {
        let mut myo = Usyk::myocardium().with_tension_only(self.tension_only);
        myo.mu = self.mu;
        myo.alpha = self.alpha;
        myo.vol = Some(mechanics::laws::Volumetric::LogSquared { kappa: self.kappa });
        let mut scar = Usyk::scar();
        scar.vol = Some(mechanics::laws::Volumetric::LogSquared { kappa: self.kappa });
        let mut materials = BTreeMap::new();
        materials.insert(
            REGION_MYO,
            Material {
                law: Law::Usyk(myo),
                density: 1082.0,
                active: Some(self.active),
            },
        );
        materials.insert(
            REGION_SCAR,
            Material {
                law: Law::Usyk(scar),
                density: 1082.0,
                active: None,
            },
        );
        ProblemConfig {
            formulation: self.formulation,
            materials,
            bcs: Bcs {
                dirichlet: vec![(TAG_BASE, [true; 3])],
                pressure_surfaces: vec![vec![TAG_ENDO]],
                springs: None,
            },
            active_form: ActiveForm::OverLambdaSquared,
            dynamics: Dynamics {
                alpha1: self.rayleigh[0],
                alpha2: self.rayleigh[1],
                ..Dynamics::default()
            },
            newton: NewtonOptions {
                rtol: self.newton_rtol,
                atol: 1e-13,
                max_iter: 25,
                ..Default::default()
            },
        }
    }
}

/// Accumulated wall time (s) and counters of the chamber.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Timings {
    /// Newmark step solves (one per coupling try)
    pub steps: usize,
    pub newton_iterations: usize,
    /// the step solves' work (assemblies, factorizations, GMRES products)
    pub step: Counters,
    /// wall time of the step solves (all parts)
    pub step_s: f64,
    /// dV/dp requests and their work (tangent, factorization, solve)
    pub dvdp_requests: usize,
    pub dvdp: Counters,
    pub dvdp_s: f64,
    /// state copies in and out of the solver
    pub state_copy_s: f64,
    pub output_s: f64,
    pub init_s: f64,
}

/// The runtime 3D LV.
pub struct SolidLv {
    pub spec: SolidSpec,
    /// input (diastatic) geometry
    pub geo: LvGeometry,
    pub prob: MechanicsProblem,
    pub unloading: Option<unload::Unloaded>,
    pub timings: Timings,
    /// (p mmHg, V mL) of the EDPVR from the unloaded geometry
    pub edpvr: Vec<(f64, f64)>,
    pub activation_times: Vec<f64>,
    pub writer: Option<output::Writer>,
    /// the step solver (workspace: factorization, warm-start data)
    pub stepper: Stepper,
}

impl std::fmt::Debug for SolidLv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "SolidLv({} tets, {:?})",
            self.prob.mesh.n_tets(),
            self.spec.mesh
        )
    }
}

/// Result of a step or of initialization.
#[derive(Debug, Clone, PartialEq)]
pub struct SolidStep {
    pub state: State,
    /// cavity volume (mL)
    pub volume: f64,
    /// dV/dp (mL/mmHg); None: not computed yet ([`SolidLv::step_dvdp`])
    pub dvdp: Option<f64>,
    pub newton_iterations: usize,
    pub residuals: Vec<f64>,
}

fn err_s(what: &str, e: impl std::fmt::Display) -> String {
    format!("3D LV: {what}: {e}")
}

impl SolidLv {
    /// Build the geometry, unload it to the diastatic pressure, trace the EDPVR from the unloaded
    /// geometry; the solver is left at the unloaded, unpressurized state.
    pub fn new(spec: SolidSpec) -> Result<Self, String> {
        let t0 = Instant::now();
        let mut geo = LvGeometry::new(spec.mesh, spec.scale, spec.helix);
        if let Some(sc) = spec.scar {
            geo.mark_scar(sc[0], [sc[1], sc[2]]);
        }
        let cfg = spec.problem_config();
        let p_d = spec.diastatic_pressure * MMHG;
        let mut ref_mesh = geo.mesh.clone();
        let unloading = if spec.unloading && p_d > 0.0 {
            let h = LvGeometry::mean_edge(&geo.mesh);
            let un = unload::unload(&geo.mesh, &cfg, p_d, spec.unloading_tol * h, 30, 4)?;
            ref_mesh.nodes = un.nodes.clone();
            Some(un)
        } else {
            None
        };
        let mut prob =
            MechanicsProblem::new(ref_mesh, cfg.clone()).map_err(|e| err_s("problem", e))?;
        let a = spec.activation;
        let activation_times = match &spec.eikonal {
            Some(e) => activation::eikonal_times(&geo, e, a[0], a[1])?,
            None => geo.activation_times(a[0], a[1], a[2]),
        };
        let last = activation_times
            .iter()
            .copied()
            .filter(|x| x.is_finite())
            .fold(0.0, f64::max);
        if last + spec.active.t_emd + spec.active.t_dur > spec.cycle_length {
            return Err(format!(
                "3D LV: heart.LV.solid.activation: the last activation at {last:.3} s plus t_emd + t_dur \
                 ends after the cycle ({} s)",
                spec.cycle_length
            ));
        }
        prob.set_activation_times(activation_times.clone())
            .map_err(|e| err_s("activation", e))?;
        // EDPVR: static inflation of the unloaded geometry
        let zero = prob.save_state();
        let mut edpvr = vec![(0.0, prob.cavity_volume(0) * ML)];
        let n = 12;
        for k in 1..=n {
            let p = spec.edpvr_max_pressure * k as f64 / n as f64;
            let loads = Loads {
                pressures: vec![p * MMHG],
                activation: Activation::None,
            };
            match prob.solve_static(&loads, 1) {
                Ok(_) => edpvr.push((p, prob.cavity_volume(0) * ML)),
                Err(e) => {
                    edpvr.push((p, f64::NAN));
                    eprintln!("3D LV: EDPVR stops at {p} mmHg: {e}");
                    break;
                }
            }
        }
        prob.restore_state(&zero);
        let endo = prob
            .mesh
            .boundary_triangles(TAG_ENDO)
            .map_err(|e| err_s("endocardium", e))?;
        if endo.is_empty() {
            return Err("3D LV: the mesh has no endocardial triangles".into());
        }
        let stepper = Stepper::new(
            &mut prob,
            &[vec![TAG_ENDO]],
            StepOptions {
                integrator: spec.integrator,
                alpha1: spec.rayleigh[0],
                alpha2: spec.rayleigh[1],
                rtol: spec.newton_rtol,
                atol: cfg.newton.atol,
                max_iter: cfg.newton.max_iter,
                ..Default::default()
            },
        )
        .map_err(|e| err_s("step solver", e))?;
        let writer = match &spec.output {
            Some(dir) => Some(
                output::Writer::new(dir, spec.vtu_interval)
                    .map_err(|e| err_s("output folder", e))?,
            ),
            None => None,
        };
        let mut s = Self {
            spec,
            geo,
            prob,
            unloading,
            timings: Timings::default(),
            edpvr,
            activation_times,
            writer,
            stepper,
        };
        if let Some(w) = &s.writer {
            w.write_edpvr(&s.edpvr).map_err(|e| err_s("EDPVR CSV", e))?;
            if let Some(u) = &s.unloading {
                w.write_unloading(u)
                    .map_err(|e| err_s("unloading CSV", e))?;
            }
        }
        s.timings.init_s = t0.elapsed().as_secs_f64();
        Ok(s)
    }

    /// Static inflation from the unloaded state to `p` mmHg at time t0 (the initial state).
    pub fn initial_state(&mut self, p: f64, t0: f64) -> Result<SolidStep, String> {
        let t = Instant::now();
        let mut st = self.prob.save_state();
        st.u.iter_mut().for_each(|x| *x = 0.0);
        st.v.iter_mut().for_each(|x| *x = 0.0);
        st.a.iter_mut().for_each(|x| *x = 0.0);
        st.t = t0;
        st.loads = Loads {
            pressures: vec![0.0],
            activation: Activation::None,
        };
        // start from the unloading's own inflation to the diastatic pressure
        if let Some(un) = &self.unloading {
            st.u.copy_from_slice(&un.u);
            st.loads.pressures[0] = self.spec.diastatic_pressure * MMHG;
        }
        self.prob.restore_state(&st);
        let loads = Loads {
            pressures: vec![p * MMHG],
            activation: Activation::None,
        };
        let rep = self
            .prob
            .solve_static(&loads, 4)
            .map_err(|e| err_s(&format!("initial inflation to {p} mmHg"), e))?;
        let dvdp = self
            .prob
            .dvolume_dpressure()
            .map_err(|e| err_s("dV/dp", e))?[0][0]
            * ML
            * MMHG;
        let mut state = self.prob.save_state();
        state.t = t0;
        // the next steps evaluate eq:Sa: carry a time-activation in the state
        state.loads.activation = Activation::Time(t0.rem_euclid(self.spec.cycle_length));
        self.prob.restore_state(&state);
        self.timings.init_s += t.elapsed().as_secs_f64();
        Ok(SolidStep {
            volume: self.prob.cavity_volume(0) * ML,
            dvdp: Some(dvdp),
            newton_iterations: rep.iterations,
            residuals: rep.residuals,
            state,
        })
    }

    /// One step from `from` over h to the end pressure `p` (mmHg); its dV/dp by [`Self::step_dvdp`].
    /// A failure of the step's Newton solve is numerical ([`StepFailure::numerical`]: the master
    /// may retry a smaller step); a non-finite pressure or volume is not.
    pub fn step(&mut self, from: &State, h: f64, p: f64) -> Result<SolidStep, StepFailure> {
        if !p.is_finite() {
            return Err(StepFailure::fatal(format!(
                "3D LV: pressure {p} mmHg is not finite"
            )));
        }
        let t0 = Instant::now();
        let t_end = from.t + h;
        let loads = Loads {
            pressures: vec![p * MMHG],
            activation: Activation::Time(t_end.rem_euclid(self.spec.cycle_length)),
        };
        let what = format!(
            "Newmark step t = {:.6} s, h = {h:e} s, p = {p:.4} mmHg",
            from.t
        );
        let c0 = self.stepper.counters;
        let info = self
            .stepper
            .step(&self.prob, from, h, &loads)
            .map_err(|e| StepFailure::numerical(err_s(&what, e)))?;
        let c1 = self.stepper.counters;
        let t1 = Instant::now();
        self.prob.restore_state(&info.state);
        let t2 = Instant::now();
        let volume = self.prob.cavity_volume(0) * ML;
        if !volume.is_finite() {
            return Err(StepFailure::fatal(format!(
                "3D LV: non-finite volume at t = {t_end} s"
            )));
        }
        let tm = &mut self.timings;
        tm.steps += 1;
        tm.newton_iterations += info.iterations;
        tm.step = add_counters(&tm.step, &c1, &c0);
        tm.step_s += (t1 - t0).as_secs_f64();
        tm.state_copy_s += (t2 - t1).as_secs_f64();
        // dV/dp only when asked for ([`Self::step_dvdp`], `Heart::resolve_dvdp`): the master's
        // exact Newton asks after every try that does not converge (its du/dp is then the next
        // try's predictor), not after the accepted one, which halves the requests (about 2 tries
        // per step; docs/performance-lv3d.md, "Lazy dV/dp")
        Ok(SolidStep {
            state: info.state,
            volume,
            dvdp: None,
            newton_iterations: info.iterations,
            residuals: info.residuals,
        })
    }

    /// dV/dp (mL/mmHg) of the step that ended in `end` (the last step solved).
    pub fn step_dvdp(&mut self, end: &State, _h: f64) -> Result<f64, String> {
        let t0 = Instant::now();
        let c0 = self.stepper.counters;
        let g = self
            .stepper
            .dvolume_dpressure(&self.prob, end)
            .map_err(|e| err_s("dV/dp", e))?[0][0]
            * ML
            * MMHG;
        if !g.is_finite() {
            return Err(format!("3D LV: non-finite dV/dp at t = {} s", end.t));
        }
        let tm = &mut self.timings;
        tm.dvdp_requests += 1;
        tm.dvdp = add_counters(&tm.dvdp, &self.stepper.counters, &c0);
        tm.dvdp_s += t0.elapsed().as_secs_f64();
        Ok(g)
    }

    /// Long-axis shortening (mm): the decrease of the base-to-endocardial-apex distance relative
    /// to the input geometry (the AVPD analogue with a clamped base: u_z of the endocardial apex
    /// relative to its input position).
    pub fn long_axis_shortening(&self, st: &State) -> f64 {
        let a = self.geo.endo_apex;
        let z = self.prob.mesh.nodes[a][2] + st.u[3 * a + 2];
        (z - self.geo.mesh.nodes[a][2]) * 1e3
    }

    /// Write the VTU frame of state `st` if the output interval is due.
    pub fn maybe_write(&mut self, st: &State) -> Result<(), String> {
        let t0 = Instant::now();
        if let Some(mut w) = self.writer.take() {
            let r = w.maybe_write(self, st);
            self.writer = Some(w);
            r.map_err(|e| err_s("VTU output", e))?;
        }
        self.timings.output_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// Write the timing summary (if an output folder is set).
    pub fn write_timings(&self) -> Result<(), String> {
        if let Some(w) = &self.writer {
            w.write_timings(&self.timings)
                .map_err(|e| err_s("timings", e))?;
        }
        Ok(())
    }
}

/// acc + (now - before), field by field.
fn add_counters(acc: &Counters, now: &Counters, before: &Counters) -> Counters {
    Counters {
        solves: acc.solves + now.solves - before.solves,
        iterations: acc.iterations + now.iterations - before.iterations,
        assemblies: acc.assemblies + now.assemblies - before.assemblies,
        residuals: acc.residuals + now.residuals - before.residuals,
        factorizations: acc.factorizations + now.factorizations - before.factorizations,
        gmres_products: acc.gmres_products + now.gmres_products - before.gmres_products,
        block_solves: acc.block_solves + now.block_solves - before.block_solves,
        halvings: acc.halvings + now.halvings - before.halvings,
        assembly_s: acc.assembly_s + now.assembly_s - before.assembly_s,
        factor_s: acc.factor_s + now.factor_s - before.factor_s,
        krylov_s: acc.krylov_s + now.krylov_s - before.krylov_s,
        dvdp_s: acc.dvdp_s + now.dvdp_s - before.dvdp_s,
    }
}

/// Serialize a solver state with the workspace's serializer (`fmi2::bytes`): u, v, a as arrays,
/// t, the pressures as an array, the activation kind (u64) and its value.
pub fn state_to_bytes(s: &State, out: &mut Vec<u8>) {
    use fmi2::bytes::{put_f64, put_f64s, put_u64};
    put_f64s(out, &s.u);
    put_f64s(out, &s.v);
    put_f64s(out, &s.a);
    put_f64(out, s.t);
    put_f64s(out, &s.loads.pressures);
    let (k, v) = match s.loads.activation {
        Activation::None => (0, 0.0),
        Activation::Constant(x) => (1, x),
        Activation::Time(x) => (2, x),
    };
    put_u64(out, k);
    put_f64(out, v);
}

/// Inverse of [`state_to_bytes`]; returns the state and the bytes consumed.
pub fn state_from_bytes(b: &[u8]) -> Result<(State, usize), String> {
    let e = |m: String| format!("3D LV state: {m}");
    let mut r = fmi2::bytes::Reader::new(b);
    let u = r.f64s().map_err(e)?;
    let v = r.f64s().map_err(e)?;
    let a = r.f64s().map_err(e)?;
    if v.len() != u.len() || a.len() != u.len() {
        return Err(format!(
            "3D LV state: u, v, a have {}, {}, {} entries",
            u.len(),
            v.len(),
            a.len()
        ));
    }
    let t = r.f64().map_err(e)?;
    let pressures = r.f64s().map_err(e)?;
    if pressures.len() > 16 {
        return Err(format!(
            "3D LV state: bad pressure count {}",
            pressures.len()
        ));
    }
    let k = r.u64().map_err(e)?;
    let x = r.f64().map_err(e)?;
    let activation = match k {
        0 => Activation::None,
        1 => Activation::Constant(x),
        2 => Activation::Time(x),
        _ => return Err(format!("3D LV state: bad activation kind {k}")),
    };
    Ok((
        State {
            u,
            v,
            a,
            t,
            loads: Loads {
                pressures,
                activation,
            },
        },
        r.position(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(kappa: f64, scar: Option<[f64; 3]>) -> SolidSpec {
        SolidSpec {
            mesh: [2, 6, 8],
            kappa,
            scar,
            ..Default::default()
        }
    }

    /// Independent check of the unloading: a fresh problem built on the unloaded nodes and
    /// inflated to the diastatic pressure reproduces the input nodes to 1% of the mean edge.
    #[test]
    fn unloading_recovers_the_input_geometry() {
        let lv = SolidLv::new(small(1e6, None)).unwrap();
        let un = lv.unloading.as_ref().unwrap();
        assert!(un.history.len() >= 2, "{:?}", un.history);
        let mut m = lv.geo.mesh.clone();
        m.nodes = un.nodes.clone();
        let mut p = MechanicsProblem::new(m, lv.spec.problem_config()).unwrap();
        let loads = Loads {
            pressures: vec![8.0 * MMHG],
            activation: Activation::None,
        };
        p.solve_static(&loads, 8).unwrap();
        let err = unload::geometry_error(&un.nodes, &p.state().u, &lv.geo.mesh.nodes);
        let h = LvGeometry::mean_edge(&lv.geo.mesh);
        eprintln!(
            "unloading: {} iterates, errors {:?}, final {err:e} m, h {h:e} m",
            un.history.len(),
            un.history.iter().map(|x| x.error).collect::<Vec<_>>()
        );
        assert!(err < 0.01 * h, "{err} vs h {h}");
        // the unloaded cavity is smaller than the input one (it was inflated to 8 mmHg)
        let v_in = un.history[0].reference_volume;
        let v_un = un.history.last().unwrap().reference_volume;
        assert!(v_un < v_in, "{v_un} {v_in}");
        // EDPVR monotone increasing from the unloaded volume
        assert!(
            lv.edpvr.windows(2).all(|w| w[1].1 > w[0].1),
            "{:?}",
            lv.edpvr
        );
    }

    /// dV/dp of a Newmark step from the factored tangent matches central finite differences of
    /// the step with rollback (restore the start state) to 1e-5 relative, in diastole and
    /// during contraction; state bytes round trip.
    #[test]
    fn step_sensitivity_matches_fd_with_rollback() {
        let mut lv = SolidLv::new(SolidSpec {
            unloading: false,
            ..small(1e6, None)
        })
        .unwrap();
        let init = lv.initial_state(8.0, 0.0).unwrap();
        let mut b = Vec::new();
        state_to_bytes(&init.state, &mut b);
        let (back, used) = state_from_bytes(&b).unwrap();
        assert_eq!(used, b.len());
        assert_eq!(back, init.state);
        let h = 1e-3;
        let mut st = init.state.clone();
        // march into contraction: the LV apex activates at 0.14 s, tension after t_emd
        for (t_check, p) in [(0.0, 8.0), (0.2, 10.0)] {
            while st.t < t_check - 1e-12 {
                st = lv.step(&st, 5e-3, p).unwrap().state;
            }
            let s0 = lv.step(&st, h, p).unwrap();
            let dvdp = lv.step_dvdp(&s0.state, h).unwrap();
            let d = 1e-3;
            let vp = lv.step(&st, h, p + d).unwrap().volume;
            let vm = lv.step(&st, h, p - d).unwrap().volume;
            let fd = (vp - vm) / (2.0 * d);
            let rel = (fd - dvdp).abs() / fd.abs();
            eprintln!(
                "t = {:.3}: dV/dp {:.6e} FD {:.6e} rel {rel:e}",
                st.t, dvdp, fd
            );
            assert!(rel < 1e-5, "{dvdp} vs {fd}");
        }
    }

    /// The shipped scenes parse into a 3D LV; bad [heart.LV.solid] keys name the key and range.
    #[test]
    fn scenes_parse_and_bad_keys_are_named() {
        use crate::scene::{ChamberModel, HeartScene};
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/scenes");
        for (f, mesh) in [
            ("lv-ellipsoid-coarse.toml", [2, 8, 12]),
            ("lv-ellipsoid-medium.toml", [3, 12, 18]),
            ("lv-ellipsoid.toml", [4, 16, 24]),
            ("lv-ellipsoid-coarse-eikonal.toml", [2, 8, 12]),
            ("lv-ellipsoid-coarse-anp.toml", [2, 8, 12]),
            ("lv-ellipsoid-anp.toml", [4, 16, 24]),
        ] {
            let s = HeartScene::load(&root.join(f)).unwrap();
            let ChamberModel::Solid(sp) = &s.chambers[0] else {
                panic!("{f}: LV not 3D")
            };
            assert_eq!(sp.mesh, mesh);
            assert_eq!(sp.eikonal.is_some(), f.contains("eikonal"), "{f}");
            assert_eq!(
                sp.formulation == Formulation::AveragedNodalPressure,
                f.contains("anp"),
                "{f}"
            );
            assert!(matches!(s.chambers[1], ChamberModel::Lumped(_)));
        }
        for (text, needles) in [
            (
                "[heart.LV]\nmodel = \"3d\"\n[heart.LV.solid]\nkappa = 1.0\n",
                vec!["heart.LV.solid.kappa", "[1e3, 1e9]"],
            ),
            (
                "[heart.LV]\nmodel = \"3d\"\n[heart.LV.solid]\nmu = 0.1\n",
                vec!["heart.LV.solid.mu", "[1, 1e5]"],
            ),
            (
                "[heart.LV]\nmodel = \"3d\"\n[heart.LV.solid]\nalpha = 0.0\n",
                vec!["heart.LV.solid.alpha", "[0.1, 200]"],
            ),
            (
                "[heart.LV]\nmodel = \"3d\"\n[heart.LV.solid]\ntau_c0 = 0.0\n",
                vec!["heart.LV.solid.tau_c0", "[0.001, 1] s"],
            ),
            (
                "[heart.LV]\nmodel = \"3d\"\n[heart.LV.solid]\nlambda0 = 2.0\n",
                vec!["heart.LV.solid.lambda0", "[0.5, 1.2]"],
            ),
            (
                "[heart.LV]\nmodel = \"3d\"\n[heart.LV.solid]\nt_dur = 1.3\n",
                vec!["heart.LV.solid.t_dur", "[0.05, 1.2] s"],
            ),
            (
                "[heart.LV]\nmodel = \"3d\"\n[heart.LV.solid]\ntension_only = \"x\"\n",
                vec!["heart.LV.solid.tension_only", "\"fsn\""],
            ),
            (
                "[heart.LV]\nmodel = \"3d\"\n[heart.LV.solid]\nmeshh = [1, 2, 3]\n",
                vec!["unknown field `meshh`"],
            ),
            (
                "[heart.RV]\nmodel = \"3d\"\n",
                vec!["heart.RV.model", "LV only"],
            ),
            (
                "[heart.LV]\n[heart.LV.solid]\n",
                vec!["heart.LV.solid", "model = \"3d\""],
            ),
            (
                "[heart.LV]\nmodel = \"3d\"\n[heart.LV.solid]\nactivation = \"eik\"\n",
                vec!["heart.LV.solid.activation", "\"eikonal\""],
            ),
            (
                "[heart.LV]\nmodel = \"3d\"\n[heart.LV.solid]\nactivation = \"eikonal\"\nconduction_velocity = [0.6, 0.0, 0.2]\n",
                vec!["conduction_velocity", "(0, 10] m/s"],
            ),
            (
                "[heart.LV]\nmodel = \"3d\"\n[heart.LV.solid]\nactivation_onset = 0.9\n",
                vec!["activation_onset", "within the cycle"],
            ),
            (
                "[heart.LV]\nmodel = \"3d\"\n[heart.LV.solid]\nformulation = \"Q2\"\n",
                vec!["heart.LV.solid.formulation", "\"ANP\""],
            ),
        ] {
            let e =
                HeartScene::parse(&format!("[heart]\n{text}"), Path::new("x.toml")).unwrap_err();
            for n in needles {
                assert!(e.contains(n), "{e:?} should contain {n:?}");
            }
        }
        // eq:Sa's kinetics keys reach the chamber's ActiveParams (the rest stay tab:ActiveTension's)
        let s = HeartScene::parse(
            "[heart]\n[heart.LV]\nmodel = \"3d\"\n[heart.LV.solid]\ntau_c0 = 0.06\nld_up = 0.1\n\
             tau_r = 0.05\nt_dur = 0.45\nlambda0 = 0.85\n",
            Path::new("x.toml"),
        )
        .unwrap();
        let ChamberModel::Solid(sp) = &s.chambers[0] else {
            panic!("LV not 3D")
        };
        let want = ActiveParams {
            tau_c0: 0.06,
            ld_up: 0.1,
            tau_r: 0.05,
            t_dur: 0.45,
            lambda0: 0.85,
            ..ActiveParams::lv()
        };
        assert_eq!(sp.active, want);
    }

    /// The ANP formulation steps with the same solver (generalized-alpha, alpha2 0.005 s) and
    /// its dV/dp matches central finite differences of the step with rollback.
    #[test]
    fn anp_formulation_steps_and_its_dvdp_matches_fd() {
        let mut lv = SolidLv::new(SolidSpec {
            formulation: Formulation::AveragedNodalPressure,
            unloading: false,
            ..small(1e6, None)
        })
        .unwrap();
        let mut st = lv.initial_state(8.0, 0.0).unwrap().state;
        for _ in 0..3 {
            st = lv.step(&st, 5e-3, 9.0).unwrap().state;
        }
        let s0 = lv.step(&st, 1e-3, 9.0).unwrap();
        let g = lv.step_dvdp(&s0.state, 1e-3).unwrap();
        let vp = lv.step(&st, 1e-3, 9.0 + 1e-3).unwrap().volume;
        let vm = lv.step(&st, 1e-3, 9.0 - 1e-3).unwrap().volume;
        let fd = (vp - vm) / 2e-3;
        eprintln!("ANP: V {:.3} mL, dV/dp {g:.6e} FD {fd:.6e}", s0.volume);
        assert!(
            s0.volume.is_finite() && ((g - fd) / fd).abs() < 1e-5,
            "{g} {fd}"
        );
    }

    /// Order of accuracy, a convergence rate against the same solver at h = 0.125 ms: the cavity
    /// volume after a pressure pulse (8 + 6 sin(2 pi t / 16 ms) mmHg, 16 ms) converges with order 2
    /// for generalized-alpha (rho_inf 0.5) and with order 1 asymptotically for the paper's Newmark
    /// (gamma 0.6 > 1/2; about 1.5 at these steps, decreasing).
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

    /// The LV's steps (P1 and ANP, with and without stiffness-proportional damping, a first try
    /// and further tries of the same step at other pressures, diastole and contraction) equal the
    /// full Newton of `MechanicsProblem::newmark_step` (an independent implementation of the
    /// paper's Newmark step).
    #[test]
    fn matches_mechanics_newmark_step() {
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        for (formulation, rayleigh) in [
            (Formulation::P1, [500.0, 0.0]),
            (Formulation::P1, [500.0, 0.005]),
            (Formulation::AveragedNodalPressure, [500.0, 0.005]),
        ] {
            let mut lv = SolidLv::new(SolidSpec {
                mesh: [2, 6, 8],
                unloading: false,
                formulation,
                rayleigh,
                integrator: Integrator::PAPER,
                ..Default::default()
            })
            .unwrap();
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
                    pressures: vec![p * MMHG],
                    activation: Activation::Time(st.t + h),
                };
                let ours = lv.stepper.step(&lv.prob, &st, h, &loads).unwrap();
                lv.prob.restore_state(&st);
                lv.prob.newmark_step(h, &loads).unwrap();
                let theirs = lv.prob.save_state();
                // relative to the step's displacement increment (zero for the first, static step)
                let inc: Vec<f64> = theirs.u.iter().zip(&st.u).map(|(a, b)| a - b).collect();
                let du: Vec<f64> = ours
                    .state
                    .u
                    .iter()
                    .zip(&theirs.u)
                    .map(|(a, b)| a - b)
                    .collect();
                let da: Vec<f64> = ours
                    .state
                    .a
                    .iter()
                    .zip(&theirs.a)
                    .map(|(a, b)| a - b)
                    .collect();
                let err = norm(&du) / norm(&inc).max(1e-30);
                let ea = norm(&da) / norm(&theirs.a).max(1e-30);
                eprintln!(
                    "{formulation:?} rayleigh {rayleigh:?} t {:.3} p {p}: {} updates, |du| rel {err:.2e}, |da| rel {ea:.2e}",
                    st.t, ours.iterations
                );
                worst = worst.max(err).max(ea);
            }
            assert!(worst < 1e-6, "{formulation:?} {rayleigh:?}: {worst}");
        }
    }

    /// Stiff and extreme cases: bulk modulus 1e5 and 1e7 Pa and a scar-like sector (mu x2,
    /// alpha x5) converge or stop with a message; volumes stay finite (never NaN).
    #[test]
    fn stiff_cases_converge_or_diagnose() {
        // Stiff but physical cases must converge (the outcome recorded in
        // docs/verification-lv3d.md) and eject: the cavity shrinks under active tension while the
        // pressure ramps up; a more nearly incompressible wall (kappa 1e7, linear tets lock)
        // shrinks less than kappa 1e5.
        let mut drops = vec![];
        for (kappa, scar) in [(1e5, None), (1e7, None), (1e6, Some([45.0, 0.2, 0.8]))] {
            let r = SolidLv::new(small(kappa, scar)).and_then(|mut lv| {
                let mut st = lv.initial_state(8.0, 0.0)?.state;
                let mut v = vec![];
                while st.t < 0.3 {
                    let s = lv
                        .step(&st, 0.01, 8.0 + 400.0 * (st.t - 0.15).max(0.0))
                        .map_err(|e| e.message)?;
                    v.push(s.volume);
                    st = s.state;
                }
                Ok(v)
            });
            let v = r.unwrap_or_else(|e| panic!("kappa {kappa:e} scar {scar:?}: stopped: {e}"));
            assert!(v.iter().all(|x| x.is_finite()), "{v:?}");
            let drop = v[0] - v.last().unwrap();
            eprintln!(
                "kappa {kappa:e} scar {scar:?}: V {:.2} .. {:.2} mL",
                v[0],
                v.last().unwrap()
            );
            assert!(
                drop > 1.0,
                "kappa {kappa:e} scar {scar:?}: no ejection, {v:?}"
            );
            drops.push(drop);
        }
        assert!(
            drops[0] > drops[1],
            "kappa 1e5 drop {} <= kappa 1e7 drop {}",
            drops[0],
            drops[1]
        );
        // An impossible load (1e6 mmHg in one step) must stop with a diagnosis naming the 3D LV,
        // and the solver must stay usable: the same step at 8 mmHg from the same state then
        // gives the volume of a fresh solver (what a rollback and retry by the master relies on).
        let mut lv = SolidLv::new(small(1e6, None)).unwrap();
        let st = lv.initial_state(8.0, 0.0).unwrap().state;
        let fresh = {
            let mut lv2 = SolidLv::new(small(1e6, None)).unwrap();
            let st2 = lv2.initial_state(8.0, 0.0).unwrap().state;
            lv2.step(&st2, 0.01, 8.0).unwrap().volume
        };
        match lv.step(&st, 0.01, 1e6) {
            Ok(s) => panic!("1e6 mmHg accepted: V {} mL", s.volume),
            Err(e) => {
                eprintln!("1e6 mmHg: {e}");
                assert!(e.message.starts_with("3D LV"), "{e}");
                // a Newton failure is typed numerical, so heart3d.fmu answers fmi2Discard and
                // the master may retry a smaller step
                assert!(e.recoverable, "{e}");
            }
        }
        let again = lv.step(&st, 0.01, 8.0).unwrap().volume;
        assert!(
            (again - fresh).abs() < 1e-9,
            "after the failure {again} mL, fresh {fresh} mL"
        );
    }
}

//! The four-chamber 3D heart of heart3d.fmu (issue 12): a thin layer over `crates/heart` (the
//! body of tab:PassiveMech on the synthetic four-chamber mesh, pericardial contact, N cavities,
//! unloading, the generalized-alpha step of `heart::dynamics` and its exact N x N dV/dp).
//!
//! Scene keys (all in the `[heart]` table; a chamber is a cavity of the body when
//! `[heart.<C>] model = "3d"` and `heart.mesh` is set):
//!
//! ```toml
//! [heart]
//! mesh = "../meshes/heart_coarse.msh"   # relative to the scene file
//! lesions = "Control"                   # or e.g. "PVI+AL+BL" (anatomy::lesions)
//! [heart.scar]                          # the lesion tets' material (paper: mu x2, alpha x5)
//! mu_factor = 2.0
//! alpha_factor = 5.0
//! anisotropic = false                   # true: keep the myocardium's b (else the paper's isotropic b)
//! [heart.atria]
//! conductivity_factor = 1.0             # atrial conductivity x k (paper: 1, 0.75, 0.5)
//! [heart.case_activation]
//! ep_levels = 0                         # EP mesh refinement levels of anatomy::case_activation
//! [heart.myocardium]                    # passive law of LV, RV, LA, RA (default tab:PassiveMech)
//! mu = 325.56                           # Pa, eq:usyk
//! alpha = 22.0
//! tension_only = "none"                 # or "f", "fs", "fsn": those diagonal terms of Q only in tension
//! [heart.active]                        # eq:Sa S_peak per chamber (Pa; default tab:ActiveTension)
//! S_peak_LV = 450e3
//! S_peak_RV = 900e3
//! S_peak_LA = 80e3
//! S_peak_RA = 50e3
//! [heart.solid]
//! formulation = "P1"                    # or "ANP" (averaged nodal pressure: no volumetric locking)
//! anp_stabilization = 0.0               # ANP only: share in [0, 1) of each tet's volumetric energy on its own J
//! unloading = true                      # unload all 3D cavities to the diastatic pressures
//! unloading_tol = 1e-5                  # m
//! reference = "run/fourchamber/unloaded_reference.bin"  # optional: the unloaded reference a run
//!                                       # wrote (raw little-endian f64 x, y, z per node, m), instead
//!                                       # of unloading again (same mesh and body; relative to the scene)
//! rho_inf = 0.5                         # generalized-alpha
//! rayleigh_alpha1 = 500.0               # 1/s (mass-proportional damping)
//! rayleigh_alpha2 = 0.005               # s (stiffness-proportional damping on K_0; paper 0.005)
//! newton_rtol = 1e-10
//! contact = true                        # epicardium-pericardium springs
//! vtu_interval = 0.0                    # s; > 0: VTU frames of the body (crate::fourchamber_output)
//! vtu_start = 0.0                       # s; no frame before it (e.g. only the last beat, for fig:strain)
//! ```
//!
//! Unloading (sec:init) is of the Control's body whatever `lesions` is: every case of a study
//! shares the Control's unloaded reference, as in the paper, and a lesion case can start from the
//! Control's saved state (`cosim run --from`). The case's scar then acts from that reference on.
//!
//! Per communication step the end pressures (mmHg) of the 3D chambers are held over the step
//! (the LV scenes' `[coupling] inputs = "held"`), the activation is eq:Sa at (t + h) mod the
//! cycle with the case's per-tet activation times. Units at this interface: mmHg, mL, s, mm.

use anatomy::case_activation::{ActivationCase, ActivationOptions};
pub use heart::Chamber as Chamber3d;
use heart::dynamics::{Integrator, StepOptions, Stepper};
use heart::{BodyConfig, HeartBody, HeartSolid};
use mechanics::{Activation, Loads, State};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub use fmi2::units::{ML_PER_M3 as ML, PA_PER_MMHG as MMHG};

#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScarTable {
    pub mu_factor: Option<f64>,
    pub alpha_factor: Option<f64>,
    pub anisotropic: Option<bool>,
}

#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AtriaTable {
    pub conductivity_factor: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CaseActivationTable {
    pub ep_levels: Option<u32>,
}

#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MyocardiumTable {
    pub mu: Option<f64>,
    pub alpha: Option<f64>,
    pub tension_only: Option<String>,
}

#[allow(non_snake_case)]
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ActiveTable {
    pub S_peak_LV: Option<f64>,
    pub S_peak_RV: Option<f64>,
    pub S_peak_LA: Option<f64>,
    pub S_peak_RA: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BodyTable {
    pub formulation: Option<String>,
    pub anp_stabilization: Option<f64>,
    pub unloading: Option<bool>,
    pub unloading_tol: Option<f64>,
    pub reference: Option<String>,
    pub rho_inf: Option<f64>,
    pub rayleigh_alpha1: Option<f64>,
    pub rayleigh_alpha2: Option<f64>,
    pub newton_rtol: Option<f64>,
    pub contact: Option<bool>,
    pub vtu_interval: Option<f64>,
    pub vtu_start: Option<f64>,
}

/// A checked four-chamber specification.
#[derive(Debug, Clone, PartialEq)]
pub struct FourChamberSpec {
    pub mesh: PathBuf,
    /// the 3D cavities, in LV, RV, LA, RA order
    pub chambers: Vec<Chamber3d>,
    pub lesions: String,
    pub scar_mu_factor: f64,
    pub scar_alpha_factor: f64,
    pub scar_anisotropic: bool,
    pub conductivity_factor: f64,
    pub ep_levels: u32,
    /// P1 (the paper's) or the averaged nodal pressure
    pub formulation: mechanics::Formulation,
    /// ANP: share of each tet's volumetric energy on its own J (0: plain ANP)
    pub anp_stabilization: f64,
    /// eq:usyk mu (Pa) and alpha of the myocardium, and its tension-only diagonal terms (f, s, n)
    pub myo_mu: f64,
    pub myo_alpha: f64,
    pub tension_only: [bool; 3],
    /// eq:Sa S_peak (Pa) of LV, RV, LA, RA
    pub s_peak: [f64; 4],
    pub unloading: bool,
    pub unloading_tol: f64,
    /// unloaded reference written by an earlier run (`unloaded_reference.bin`), read instead of
    /// unloading
    pub reference: Option<PathBuf>,
    pub rho_inf: f64,
    pub alpha1: f64,
    pub alpha2: f64,
    pub newton_rtol: f64,
    pub contact: bool,
    /// s between VTU frames of the body (0: none; `crate::fourchamber_output`)
    pub vtu_interval: f64,
    /// no VTU frame before this time (s)
    pub vtu_start: f64,
    pub cycle_length: f64,
    /// folder for the EDPVR / unloading CSVs (None: none)
    pub output: Option<PathBuf>,
}

/// The scene's four-chamber tables, before checking.
pub struct Tables<'a> {
    pub mesh: &'a str,
    pub lesions: Option<&'a str>,
    pub scar: Option<&'a ScarTable>,
    pub atria: Option<&'a AtriaTable>,
    pub case_activation: Option<&'a CaseActivationTable>,
    pub myocardium: Option<&'a MyocardiumTable>,
    pub active: Option<&'a ActiveTable>,
    pub solid: Option<&'a BodyTable>,
}

impl FourChamberSpec {
    /// Check the tables; errors are (key below `heart.`, message). `base` resolves `mesh`.
    pub fn from_tables(
        t: &Tables,
        chambers: Vec<Chamber3d>,
        base: Option<&Path>,
        cycle_length: f64,
    ) -> Result<Self, (String, String)> {
        let bad = |k: &str, m: String| Err((k.to_string(), m));
        let p = Path::new(t.mesh);
        let mesh = match base {
            Some(b) if p.is_relative() => b.join(p),
            _ => p.to_path_buf(),
        };
        if !mesh.exists() {
            return bad("mesh", format!("{} does not exist", mesh.display()));
        }
        let lesions = t.lesions.unwrap_or("Control").to_string();
        if let Err(e) = ActivationCase::parse(&lesions) {
            return bad("lesions", e.to_string());
        }
        let scar = t.scar.cloned().unwrap_or_default();
        let factor = |k: &str, v: Option<f64>, d: f64| -> Result<f64, (String, String)> {
            let x = v.unwrap_or(d);
            if !(x > 0.0 && x <= 100.0) {
                return Err((k.into(), format!("must be in (0, 100], got {x}")));
            }
            Ok(x)
        };
        let scar_mu_factor = factor("scar.mu_factor", scar.mu_factor, 2.0)?;
        let scar_alpha_factor = factor("scar.alpha_factor", scar.alpha_factor, 5.0)?;
        let k = t.atria.and_then(|a| a.conductivity_factor).unwrap_or(1.0);
        if !(k > 0.0 && k <= anatomy::case_activation::MAX_CONDUCTIVITY_FACTOR) {
            return bad(
                "atria.conductivity_factor",
                format!(
                    "must be in (0, {}], got {k}",
                    anatomy::case_activation::MAX_CONDUCTIVITY_FACTOR
                ),
            );
        }
        let ep_levels = t.case_activation.and_then(|c| c.ep_levels).unwrap_or(0);
        if ep_levels > 2 {
            return bad(
                "case_activation.ep_levels",
                format!("must be 0, 1 or 2, got {ep_levels}"),
            );
        }
        let s = t.solid.cloned().unwrap_or_default();
        let formulation = match s.formulation.as_deref() {
            None | Some("P1") => mechanics::Formulation::P1,
            Some("ANP") => mechanics::Formulation::AveragedNodalPressure,
            Some(f) => {
                return bad(
                    "solid.formulation",
                    format!("{f:?}; allowed: \"P1\", \"ANP\""),
                );
            }
        };
        let anp_stabilization = s.anp_stabilization.unwrap_or(0.0);
        if !(0.0..1.0).contains(&anp_stabilization) {
            return bad(
                "solid.anp_stabilization",
                format!("must be in [0, 1), got {anp_stabilization}"),
            );
        }
        if anp_stabilization != 0.0 && formulation != mechanics::Formulation::AveragedNodalPressure
        {
            return bad(
                "solid.anp_stabilization",
                "needs formulation = \"ANP\"".to_string(),
            );
        }
        let paper = mechanics::laws::Usyk::myocardium();
        let m = t.myocardium.cloned().unwrap_or_default();
        let myo_mu = m.mu.unwrap_or(paper.mu);
        if !(1.0..=1e5).contains(&myo_mu) {
            return bad(
                "myocardium.mu",
                format!("must be in [1, 1e5] Pa, got {myo_mu}"),
            );
        }
        let myo_alpha = m.alpha.unwrap_or(paper.alpha);
        if !(0.1..=200.0).contains(&myo_alpha) {
            return bad(
                "myocardium.alpha",
                format!("must be in [0.1, 200], got {myo_alpha}"),
            );
        }
        let tension_only = match m.tension_only.as_deref() {
            None | Some("none") => [false; 3],
            Some("f") => [true, false, false],
            Some("fs") => [true, true, false],
            Some("fsn") => [true, true, true],
            Some(x) => {
                return bad(
                    "myocardium.tension_only",
                    format!("{x:?}; allowed: \"none\" (eq:usyk), \"f\", \"fs\", \"fsn\""),
                );
            }
        };
        let a = t.active.cloned().unwrap_or_default();
        let mut s_peak = Chamber3d::ALL.map(|c| c.active().s_peak);
        for (i, (k, v)) in [
            ("active.S_peak_LV", a.S_peak_LV),
            ("active.S_peak_RV", a.S_peak_RV),
            ("active.S_peak_LA", a.S_peak_LA),
            ("active.S_peak_RA", a.S_peak_RA),
        ]
        .into_iter()
        .enumerate()
        {
            if let Some(x) = v {
                if !(0.0..=1e7).contains(&x) {
                    return bad(k, format!("must be in [0, 1e7] Pa, got {x}"));
                }
                s_peak[i] = x;
            }
        }
        let reference = match s.reference.as_deref() {
            None => None,
            Some(r) => {
                let p = Path::new(r);
                let p = match base {
                    Some(b) if p.is_relative() => b.join(p),
                    _ => p.to_path_buf(),
                };
                if !p.exists() {
                    return bad("solid.reference", format!("{} does not exist", p.display()));
                }
                if s.unloading == Some(false) {
                    return bad(
                        "solid.reference",
                        "an unloaded reference needs unloading = true".to_string(),
                    );
                }
                Some(p)
            }
        };
        let unloading_tol = s.unloading_tol.unwrap_or(1e-5);
        if !(unloading_tol > 0.0 && unloading_tol <= 1e-3) {
            return bad(
                "solid.unloading_tol",
                format!("must be in (0, 1e-3] m, got {unloading_tol}"),
            );
        }
        let rho_inf = s.rho_inf.unwrap_or(0.5);
        if !(0.0..=1.0).contains(&rho_inf) {
            return bad("solid.rho_inf", format!("must be in [0, 1], got {rho_inf}"));
        }
        let alpha1 = s.rayleigh_alpha1.unwrap_or(500.0);
        if !(0.0..=1e4).contains(&alpha1) {
            return bad(
                "solid.rayleigh_alpha1",
                format!("must be in [0, 1e4] 1/s, got {alpha1}"),
            );
        }
        // the paper's D = alpha1 M + alpha2 K (alpha1 500 1/s, alpha2 0.005 s)
        let alpha2 = s.rayleigh_alpha2.unwrap_or(0.005);
        if !(0.0..=0.1).contains(&alpha2) {
            return bad(
                "solid.rayleigh_alpha2",
                format!("must be in [0, 0.1] s, got {alpha2}"),
            );
        }
        let newton_rtol = s.newton_rtol.unwrap_or(1e-10);
        if !(1e-14..=1e-6).contains(&newton_rtol) {
            return bad(
                "solid.newton_rtol",
                format!("must be in [1e-14, 1e-6], got {newton_rtol}"),
            );
        }
        let vtu_interval = s.vtu_interval.unwrap_or(0.0);
        if !(vtu_interval >= 0.0 && vtu_interval.is_finite()) {
            return bad(
                "solid.vtu_interval",
                format!("must be >= 0 s (0: no VTU frames), got {vtu_interval}"),
            );
        }
        let vtu_start = s.vtu_start.unwrap_or(0.0);
        if !(vtu_start >= 0.0 && vtu_start.is_finite()) {
            return bad(
                "solid.vtu_start",
                format!("must be >= 0 s (no VTU frame before it), got {vtu_start}"),
            );
        }
        Ok(Self {
            mesh,
            chambers,
            lesions,
            scar_mu_factor,
            scar_alpha_factor,
            scar_anisotropic: scar.anisotropic.unwrap_or(false),
            conductivity_factor: k,
            ep_levels,
            formulation,
            anp_stabilization,
            myo_mu,
            myo_alpha,
            tension_only,
            s_peak,
            unloading: s.unloading.unwrap_or(true),
            unloading_tol,
            reference,
            rho_inf,
            alpha1,
            alpha2,
            newton_rtol,
            contact: s.contact.unwrap_or(true),
            vtu_interval,
            vtu_start,
            cycle_length,
            output: None,
        })
    }
}

impl FourChamberSpec {
    /// The myocardium's eq:usyk law with the scene's mu, alpha and tension-only terms.
    pub fn myocardium(&self) -> mechanics::laws::Usyk {
        let mut m = mechanics::laws::Usyk::myocardium().with_tension_only(self.tension_only);
        m.mu = self.myo_mu;
        m.alpha = self.myo_alpha;
        m
    }
    /// tab:ActiveTension per chamber with the scene's S_peak.
    pub fn active(&self) -> [mechanics::active::ActiveParams; 4] {
        let mut a = Chamber3d::ALL.map(|c| c.active());
        for (p, s) in a.iter_mut().zip(self.s_peak) {
            p.s_peak = s;
        }
        a
    }
}

/// Index in `crate::scene::Chamber::ALL` (the FMI order) of each 3D chamber.
pub fn fmi_indices(chambers: &[Chamber3d]) -> Vec<usize> {
    chambers
        .iter()
        .map(|c| {
            Chamber3d::ALL
                .iter()
                .position(|f| f == c)
                .expect("LV, RV, LA, RA")
        })
        .collect()
}

/// Why a step failed: numerical (the master may retry with another step) or not.
#[derive(Debug, Clone, PartialEq)]
pub enum BodyError {
    Recoverable(String),
    Fatal(String),
}

impl std::fmt::Display for BodyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BodyError::Recoverable(m) | BodyError::Fatal(m) => write!(f, "{m}"),
        }
    }
}

fn mech_err(what: &str, e: mechanics::Error) -> BodyError {
    let recoverable = matches!(
        e,
        mechanics::Error::NotConverged { .. }
            | mechanics::Error::Inverted { .. }
            | mechanics::Error::NonFinite
            | mechanics::Error::Stalled(_)
    );
    let m = format!("four-chamber heart: {what}: {e}");
    if recoverable {
        BodyError::Recoverable(m)
    } else {
        BodyError::Fatal(m)
    }
}

/// The unloaded reference of an earlier run: raw little-endian f64 (x, y, z) per node, in m.
fn read_reference(f: &Path, n: usize) -> Result<Vec<[f64; 3]>, String> {
    let e = |m: String| {
        format!(
            "four-chamber heart: heart.solid.reference {}: {m}",
            f.display()
        )
    };
    let b = std::fs::read(f).map_err(|err| e(err.to_string()))?;
    if b.len() != 24 * n {
        return Err(e(format!(
            "{} bytes, the mesh's {n} nodes need {}",
            b.len(),
            24 * n
        )));
    }
    let x: Vec<f64> = b
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    if x.iter().any(|v| !v.is_finite() || v.abs() > 10.0) {
        return Err(e("a coordinate is not finite or beyond 10 m".into()));
    }
    Ok(x.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

fn heart_err(what: &str, e: heart::HeartError) -> String {
    format!("four-chamber heart: {what}: {e}")
}

/// Timings of the run (s) and counters.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Timings {
    pub init_s: f64,
    pub activation_s: f64,
    pub unloading_s: f64,
    pub step_s: f64,
    pub dvdp_s: f64,
    pub steps: usize,
    pub dvdp_requests: usize,
}

/// The initial state, its volumes (mL) and dV/dp (mL/mmHg).
pub type Initial = (State, Vec<f64>, Vec<Vec<f64>>);

/// The runtime four-chamber body.
pub struct FourChamber {
    pub spec: FourChamberSpec,
    pub solid: HeartSolid,
    pub stepper: Stepper,
    /// ablated / inactive tissue (%) of the case (anatomy::case_activation)
    pub at_pct: f64,
    pub it_pct: f64,
    pub edpvr: Vec<heart::unload::PvPoint>,
    pub unloading: Option<heart::unload::Unloaded>,
    /// annulus displacement (m) at the initial state: AVPD is measured from there
    pub annulus0: (f64, f64),
    /// fibre strain / stress means and VTU files (`crate::fourchamber_output`)
    pub fields: crate::fourchamber_output::FieldOutput,
    pub timings: Timings,
    /// progress lines for the FMI logger
    pub log: Vec<String>,
}

impl std::fmt::Debug for FourChamber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "FourChamber({} tets, {:?})",
            self.solid.problem.mesh.n_tets(),
            self.spec.chambers
        )
    }
}

impl FourChamber {
    /// Activation of the case, the body, unloading (if on) and the EDPVR of each cavity from
    /// the unloaded reference; the solid is left at the unloaded reference at rest.
    pub fn new(spec: FourChamberSpec) -> Result<Self, String> {
        let t0 = Instant::now();
        let mut log = Vec::new();
        let case = ActivationCase::parse(&spec.lesions)
            .and_then(|c| c.with_conductivity(spec.conductivity_factor))
            .map_err(|e| format!("four-chamber heart: heart.lesions: {e}"))?;
        let heart_mesh = anatomy::Heart::load(&spec.mesh).map_err(|e| {
            format!(
                "four-chamber heart: heart.mesh {}: {e}",
                spec.mesh.display()
            )
        })?;
        let opts = ActivationOptions {
            ep_levels: spec.ep_levels,
            ..Default::default()
        };
        let act = heart_mesh
            .case_activation(&case, opts)
            .map_err(|e| format!("four-chamber heart: activation of {}: {e}", case.name()))?;
        let activation_s = t0.elapsed().as_secs_f64();
        log.push(format!(
            "four-chamber heart: activation of {} ({:.1} s): AT {:.2} %, IT {:.2} %",
            case.name(),
            activation_s,
            100.0 * act.summary.at,
            100.0 * act.summary.it
        ));
        let cfg = BodyConfig {
            chambers: spec.chambers.clone(),
            scar_mu_factor: spec.scar_mu_factor,
            scar_alpha_factor: spec.scar_alpha_factor,
            scar_anisotropic: spec.scar_anisotropic,
            lesions: act.ablated.iter().any(|&b| b).then(|| act.ablated.clone()),
            contact: spec.contact.then(Default::default),
            formulation: spec.formulation,
            anp_stabilization: spec.anp_stabilization,
            myocardium: spec.myocardium(),
            active: spec.active(),
            ..Default::default()
        };
        // The Control's body (no lesions) is the one unloaded: "we used the same unloaded
        // configuration for all ten simulation setups" (paper, sec:init). A lesion case thus
        // shares the Control's reference, so that the Control's saved state (`cosim run --from`,
        // the study's start_from) is a state of the same reference configuration.
        let control_cfg = BodyConfig {
            lesions: None,
            ..cfg.clone()
        };
        let control =
            HeartBody::load(&spec.mesh, &control_cfg).map_err(|e| heart_err("heart.mesh", e))?;
        let body = if cfg.lesions.is_some() {
            HeartBody::from_mesh(
                &spec.mesh,
                control.mesh.clone(),
                control.landmarks.clone(),
                &cfg,
            )
            .map_err(|e| heart_err("heart.mesh", e))?
        } else {
            control.clone()
        };
        let p_d = heart::unload::diastatic_pressures(&body);
        let t1 = Instant::now();
        let from_file = match &spec.reference {
            Some(f) => {
                let nodes = read_reference(f, body.mesh.n_nodes())?;
                log.push(format!(
                    "four-chamber heart: unloaded reference read from {}",
                    f.display()
                ));
                Some(nodes)
            }
            None => None,
        };
        let unloading = if spec.unloading && from_file.is_none() {
            let mut lines = Vec::new();
            let un = heart::unload::unload_with(
                &control.mesh.nodes,
                &control.mesh.tets,
                &p_d,
                spec.unloading_tol,
                30,
                4,
                |x| Ok(HeartSolid::with_reference(control.clone(), x)?.problem),
                |h| {
                    lines.push(format!(
                        "four-chamber heart: unloading iterate: error {:.3e} m, w {:.3}, {} Newton iterations",
                        h.error, h.relaxation, h.newton_iterations
                    ))
                },
            )
            .map_err(|e| heart_err("unloading", e))?;
            log.extend(lines);
            Some(un)
        } else {
            None
        };
        let unloading_s = t1.elapsed().as_secs_f64();
        drop(control);
        let nodes = from_file
            .or_else(|| unloading.as_ref().map(|u| u.nodes.clone()))
            .unwrap_or_else(|| body.mesh.nodes.clone());
        let mut solid =
            HeartSolid::with_reference(body, nodes).map_err(|e| heart_err("solid", e))?;
        solid
            .set_activation_times(act.tet_times.clone())
            .map_err(|e| heart_err("activation times", e))?;
        let fields = crate::fourchamber_output::FieldOutput::new(
            &solid,
            act.tet_times.clone(),
            spec.output.as_deref(),
            spec.vtu_interval,
            spec.vtu_start,
        )?;
        let rest = solid.problem.save_state();
        let edpvr = if spec.unloading {
            let pts =
                heart::unload::edpvr(&mut solid, &p_d, 4).map_err(|e| heart_err("EDPVR", e))?;
            solid.problem.restore_state(&rest);
            pts
        } else {
            vec![]
        };
        let stepper = solid
            .stepper(StepOptions {
                integrator: Integrator::GeneralizedAlpha {
                    rho_inf: spec.rho_inf,
                },
                alpha1: spec.alpha1,
                alpha2: spec.alpha2,
                rtol: spec.newton_rtol,
                ..Default::default()
            })
            .map_err(|e| heart_err("step solver", e))?;
        let mut s = Self {
            spec,
            solid,
            stepper,
            at_pct: 100.0 * act.summary.at,
            it_pct: 100.0 * act.summary.it,
            edpvr,
            unloading,
            annulus0: (0.0, 0.0),
            fields,
            timings: Timings {
                activation_s,
                unloading_s,
                ..Default::default()
            },
            log,
        };
        s.write_files()?;
        s.timings.init_s = t0.elapsed().as_secs_f64();
        Ok(s)
    }

    fn write_files(&self) -> Result<(), String> {
        let Some(dir) = &self.spec.output else {
            return Ok(());
        };
        let e = |f: &str, err: std::io::Error| {
            format!(
                "four-chamber heart: writing {}: {err}",
                dir.join(f).display()
            )
        };
        std::fs::create_dir_all(dir).map_err(|err| e("", err))?;
        if !self.edpvr.is_empty() {
            std::fs::write(
                dir.join("edpvr.csv"),
                heart::unload::edpvr_csv(&self.solid.body.chambers, &self.edpvr),
            )
            .map_err(|err| e("edpvr.csv", err))?;
        }
        if let Some(u) = &self.unloading {
            let mut s =
                String::from("iterate,error_m,relaxation,min_volume_ratio,newton_iterations");
            for c in &self.solid.body.chambers {
                s += &format!(",V_ref_{}_mL", c.name());
            }
            s.push('\n');
            for (k, h) in u.history.iter().enumerate() {
                s += &format!(
                    "{k},{:e},{},{},{}",
                    h.error, h.relaxation, h.min_volume_ratio, h.newton_iterations
                );
                for v in &h.reference_volumes {
                    s += &format!(",{:.6}", v * ML);
                }
                s.push('\n');
            }
            std::fs::write(dir.join("unloading.csv"), s).map_err(|err| e("unloading.csv", err))?;
            let b: Vec<u8> = u
                .nodes
                .iter()
                .flat_map(|x| x.iter().flat_map(|c| c.to_le_bytes()))
                .collect();
            std::fs::write(dir.join("unloaded_reference.bin"), b)
                .map_err(|err| e("unloaded_reference.bin", err))?;
        }
        Ok(())
    }

    pub fn n(&self) -> usize {
        self.spec.chambers.len()
    }

    /// Static inflation from the reference at rest to `p` (mmHg per 3D chamber) at time t0:
    /// the initial state, its volumes (mL) and the exact static dV/dp (mL/mmHg).
    pub fn initial_state(&mut self, p: &[f64], t0: f64) -> Result<Initial, String> {
        let t = Instant::now();
        let pa: Vec<f64> = p.iter().map(|x| x * MMHG).collect();
        if let Some(un) = &self.unloading {
            let mut st = self.solid.problem.save_state();
            st.u.copy_from_slice(&un.u);
            st.loads.pressures = heart::unload::diastatic_pressures(&self.solid.body);
            self.solid.problem.restore_state(&st);
        }
        self.solid
            .inflate(&pa, 4)
            .map_err(|e| heart_err(&format!("initial inflation to {p:?} mmHg"), e))?;
        let c = self
            .solid
            .compliance()
            .map_err(|e| heart_err("initial dV/dp", e))?;
        let mut state = self.solid.problem.save_state();
        state.t = t0;
        state.loads.activation = Activation::Time(t0.rem_euclid(self.spec.cycle_length));
        self.solid.problem.restore_state(&state);
        self.annulus0 = self.solid.annulus_displacement();
        let v = self.solid.volumes().iter().map(|v| v * ML).collect();
        let c = c
            .iter()
            .map(|r| r.iter().map(|x| x * ML * MMHG).collect())
            .collect();
        self.timings.init_s += t.elapsed().as_secs_f64();
        Ok((state, v, c))
    }

    /// One step from `from` over `h` to the end pressures `p` (mmHg per 3D chamber, held over
    /// the step): the end state and its volumes (mL).
    pub fn step(
        &mut self,
        from: &State,
        h: f64,
        p: &[f64],
    ) -> Result<(State, Vec<f64>), BodyError> {
        if p.len() != self.n() || p.iter().any(|x| !x.is_finite()) {
            return Err(BodyError::Fatal(format!(
                "four-chamber heart: pressures {p:?} mmHg for the 3D chambers {:?}",
                self.spec.chambers
            )));
        }
        self.fields.maybe_write(from).map_err(BodyError::Fatal)?;
        let t0 = Instant::now();
        let t_end = from.t + h;
        let loads = Loads {
            pressures: p.iter().map(|x| x * MMHG).collect(),
            activation: Activation::Time(t_end.rem_euclid(self.spec.cycle_length)),
        };
        let info = self
            .stepper
            .step(&self.solid.problem, from, h, &loads)
            .map_err(|e| {
                mech_err(
                    &format!("step t = {:.6} s, h = {h:e} s, p = {p:.4?} mmHg", from.t),
                    e,
                )
            })?;
        let v: Vec<f64> = self
            .stepper
            .volumes(&self.solid.problem, &info.state.u)
            .iter()
            .map(|v| v * ML)
            .collect();
        if v.iter().any(|x| !x.is_finite()) {
            return Err(BodyError::Recoverable(format!(
                "four-chamber heart: non-finite volume at t = {t_end} s"
            )));
        }
        self.timings.steps += 1;
        self.timings.step_s += t0.elapsed().as_secs_f64();
        Ok((info.state, v))
    }

    /// dV/dp (mL/mmHg, N x N) of the last step, whose end state is `end`.
    pub fn dvdp(&mut self, end: &State) -> Result<Vec<Vec<f64>>, String> {
        let t0 = Instant::now();
        let c = self
            .stepper
            .dvolume_dpressure(&self.solid.problem, end)
            .map_err(|e| format!("four-chamber heart: dV/dp: {e}"))?;
        self.timings.dvdp_requests += 1;
        self.timings.dvdp_s += t0.elapsed().as_secs_f64();
        Ok(c.iter()
            .map(|r| r.iter().map(|x| x * ML * MMHG).collect())
            .collect())
    }

    /// (mitral, tricuspid) AVPD (mm, towards the base positive) of state `st` relative to the
    /// initial state.
    pub fn avpd(&self, st: &State) -> (f64, f64) {
        let ax = self.solid.body.long_axis;
        let mean = |nodes: &[u32]| {
            nodes
                .iter()
                .map(|&a| {
                    let a = a as usize;
                    (0..3).map(|k| st.u[3 * a + k] * ax[k]).sum::<f64>()
                })
                .sum::<f64>()
                / nodes.len() as f64
        };
        (
            (mean(&self.solid.body.mitral_annulus) - self.annulus0.0) * 1e3,
            (mean(&self.solid.body.tricuspid_annulus) - self.annulus0.1) * 1e3,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::read_reference;
    use crate::scene::{ChamberModel, HeartScene};
    use std::path::Path;

    fn scenes() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/scenes")
    }

    /// The committed scenes: all four chambers in one body, on their meshes, paper defaults.
    #[test]
    fn four_chamber_scenes_parse() {
        for (f, mesh) in [
            ("four-chamber-coarse.toml", "heart_coarse.msh"),
            ("four-chamber-coarse-anp.toml", "heart_coarse.msh"),
            ("four-chamber.toml", "heart_default.msh"),
        ] {
            let s = HeartScene::load(&scenes().join(f)).unwrap();
            assert!(s.chambers.iter().all(|c| matches!(c, ChamberModel::Body)));
            let b = s.body.as_ref().unwrap();
            assert_eq!(b.chambers.len(), 4);
            assert!(b.mesh.ends_with(mesh) && b.mesh.exists(), "{:?}", b.mesh);
            assert_eq!((b.scar_mu_factor, b.scar_alpha_factor), (2.0, 5.0));
            assert!(!b.scar_anisotropic && b.unloading && b.contact);
            assert_eq!(b.cycle_length, 1.2);
            let anp = f.ends_with("-anp.toml");
            assert_eq!(
                (b.formulation, b.anp_stabilization),
                if anp {
                    (mechanics::Formulation::AveragedNodalPressure, 0.05)
                } else {
                    (mechanics::Formulation::P1, 0.0)
                }
            );
            assert_eq!(
                (b.alpha1, b.alpha2),
                (500.0, 0.005),
                "paper: Rayleigh alpha1, alpha2"
            );
        }
    }

    /// Every case is unloaded on the Control's body (paper, sec:init: "the same unloaded
    /// configuration for all ten simulation setups"): the unloaded reference of PVI+AL+BL equals
    /// the Control's, while its body carries the scar. A benchmark on the coarse mesh (two
    /// unloadings to 1 mm, minutes): `cargo test --release -p fmu-heart3d
    /// lesion_case_shares_the_controls_unloaded_reference -- --ignored`.
    #[test]
    #[ignore]
    fn lesion_case_shares_the_controls_unloaded_reference() {
        let s = HeartScene::load(&scenes().join("four-chamber-coarse.toml")).unwrap();
        let mut spec = *s.body.clone().unwrap();
        spec.unloading_tol = 1e-3;
        spec.output = None;
        let control = super::FourChamber::new(spec.clone()).unwrap();
        spec.lesions = "PVI+AL+BL".into();
        let case = super::FourChamber::new(spec).unwrap();
        assert!(control.solid.body.scar_region.is_none());
        assert!(case.solid.body.scar_region.is_some(), "PVI+AL+BL has scar");
        let (a, b) = (
            &control.unloading.as_ref().unwrap().nodes,
            &case.unloading.as_ref().unwrap().nodes,
        );
        let d = a
            .iter()
            .zip(b)
            .flat_map(|(x, y)| (0..3).map(move |k| (x[k] - y[k]).abs()))
            .fold(0.0, f64::max);
        let moved = a
            .iter()
            .zip(&control.solid.body.mesh.nodes)
            .flat_map(|(x, y)| (0..3).map(move |k| (x[k] - y[k]).abs()))
            .fold(0.0, f64::max);
        eprintln!(
            "unloaded references: max difference {d:e} m; unloading moved nodes by up to {moved:e} m"
        );
        assert!(moved > 1e-4, "the unloading moved the nodes by {moved:e} m");
        assert!(d < 1e-12, "references differ by {d:e} m");
    }

    /// The unloaded reference file: written bytes read back bit for bit; a wrong length or a
    /// non-finite coordinate is refused naming the key.
    #[test]
    fn unloaded_reference_round_trip() {
        let dir = std::env::temp_dir().join(format!("fc-ref-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("unloaded_reference.bin");
        let nodes: [[f64; 3]; 2] = [[0.1, -0.2, 3e-3], [1.0 / 3.0, 0.0, -7e-5]];
        let b: Vec<u8> = nodes
            .iter()
            .flat_map(|x| x.iter().flat_map(|c| c.to_le_bytes()))
            .collect();
        std::fs::write(&f, &b).unwrap();
        assert_eq!(read_reference(&f, 2).unwrap(), nodes.to_vec());
        let e = read_reference(&f, 3).unwrap_err();
        assert!(
            e.contains("heart.solid.reference") && e.contains("48 bytes"),
            "{e}"
        );
        let mut bad = b.clone();
        bad[..8].copy_from_slice(&f64::NAN.to_le_bytes());
        std::fs::write(&f, &bad).unwrap();
        assert!(read_reference(&f, 2).unwrap_err().contains("not finite"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Bad four-chamber input names the file, the key and the allowed range.
    #[test]
    fn bad_four_chamber_scenes_name_the_key() {
        let mesh = scenes().join("../meshes/heart_coarse.msh");
        let m = format!("mesh = {:?}\n", mesh.display().to_string());
        for (text, needles) in [
            (
                format!("[heart]\n{m}lesions = \"PVI+XX\"\n[heart.LV]\nmodel = \"3d\"\n"),
                vec!["x.toml", "heart.lesions", "XX"],
            ),
            (
                format!("[heart]\n{m}[heart.scar]\nmu_factor = 0\n[heart.LV]\nmodel = \"3d\"\n"),
                vec!["heart.scar.mu_factor", "(0, 100]"],
            ),
            (
                format!(
                    "[heart]\n{m}[heart.atria]\nconductivity_factor = 3\n[heart.LA]\nmodel = \"3d\"\n"
                ),
                vec!["heart.atria.conductivity_factor", "(0, 2]"],
            ),
            (
                format!("[heart]\n{m}[heart.LV]\nmodel = \"3d\"\n[heart.LV.solid]\nkappa = 1e6\n"),
                vec!["heart.LV.solid", "[heart.solid]"],
            ),
            (format!("[heart]\n{m}"), vec!["heart.mesh", "at least one"]),
            (
                "[heart]\nmesh = \"nowhere.msh\"\n[heart.LV]\nmodel = \"3d\"\n".into(),
                vec!["heart.mesh", "does not exist"],
            ),
            (
                "[heart]\n[heart.RV]\nmodel = \"3d\"\n".into(),
                vec!["heart.RV.model", "heart.mesh"],
            ),
            (
                "[heart]\nlesions = \"PVI\"\n".into(),
                vec!["heart.lesions", "needs heart.mesh"],
            ),
            (
                format!("[heart]\n{m}[heart.solid]\nrho_inf = 2\n[heart.LV]\nmodel = \"3d\"\n"),
                vec!["heart.solid.rho_inf", "[0, 1]"],
            ),
            (
                format!(
                    "[heart]\n{m}[heart.solid]\nformulation = \"ANP\"\nanp_stabilization = 1\n[heart.LV]\nmodel = \"3d\"\n"
                ),
                vec!["heart.solid.anp_stabilization", "[0, 1)"],
            ),
            (
                format!(
                    "[heart]\n{m}[heart.solid]\nanp_stabilization = 0.1\n[heart.LV]\nmodel = \"3d\"\n"
                ),
                vec!["heart.solid.anp_stabilization", "ANP"],
            ),
            (
                format!(
                    "[heart]\n{m}[heart.solid]\nreference = \"nowhere.bin\"\n[heart.LV]\nmodel = \"3d\"\n"
                ),
                vec!["heart.solid.reference", "does not exist"],
            ),
            (
                format!(
                    "[heart]\n{m}[heart.solid]\nrayleigh_alpha2 = -1\n[heart.LV]\nmodel = \"3d\"\n"
                ),
                vec!["heart.solid.rayleigh_alpha2", "[0, 0.1] s"],
            ),
            (
                format!(
                    "[heart]\n{m}[heart.solid]\nformulation = \"Q2\"\n[heart.LV]\nmodel = \"3d\"\n"
                ),
                vec!["heart.solid.formulation", "\"ANP\""],
            ),
            (
                format!("[heart]\n{m}[heart.myocardium]\nmu = 0\n[heart.LV]\nmodel = \"3d\"\n"),
                vec!["heart.myocardium.mu", "[1, 1e5] Pa"],
            ),
            (
                format!(
                    "[heart]\n{m}[heart.myocardium]\ntension_only = \"x\"\n[heart.LV]\nmodel = \"3d\"\n"
                ),
                vec!["heart.myocardium.tension_only", "\"fsn\""],
            ),
            (
                format!("[heart]\n{m}[heart.active]\nS_peak_RA = -1\n[heart.LV]\nmodel = \"3d\"\n"),
                vec!["heart.active.S_peak_RA", "[0, 1e7] Pa"],
            ),
            (
                "[heart]\n[heart.myocardium]\nmu = 100\n".into(),
                vec!["heart.myocardium", "needs heart.mesh"],
            ),
        ] {
            let e = HeartScene::parse(&text, Path::new("x.toml")).unwrap_err();
            for n in needles {
                assert!(e.contains(n), "{e:?} should contain {n:?}");
            }
        }
    }
}

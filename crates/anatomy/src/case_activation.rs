//! Whole-heart activation times of a study case (paper section "Electrical propagation model",
//! tab:fascicles, tab:EPParameter, section "Reduction of conduction velocity"), by the eikonal
//! counterpart of eq:PDEep, `sqrt(grad T . V grad T) = 1`, `V = sum_i v_i^2 a_i a_i` over the fibre
//! frame (solved by `ep::eikonal::Eikonal`), on the EP mesh (`Heart::ep_heart`, the myocardium
//! refined `ep_levels` times 1:8; 0 = the mechanics mesh's myocardium):
//!
//! * atria: from the sinus node (junction of the right atrial appendage and the superior vena
//!   cava) at t = 0, with the bundle velocities of [`AtrialVelocities`] times sqrt(k), k the
//!   case's atrial conductivity factor (the paper reduces the conductivity by 25 % and 50 %; the
//!   velocity of a plane wave scales with the square root of the conductivity);
//! * ventricles: from the seven sites of tab:fascicles at the AV delay (160 ms), bulk velocities
//!   0.6 / 0.4 / 0.2 m/s along fibre / sheet / normal (the targets of the paper's ventricular
//!   conductivity tuning, `ep::cv_tuning`, Mendonca Costa et al. 2013), and a thin endocardial
//!   layer at twice the bulk velocity (the paper's stand-in for the His-Purkinje system);
//! * ablated tets (the case's lesions, placed on the EP mesh by [`crate::lesions`]) and scar tets
//!   do not conduct (zero velocity: the front goes around them).
//!
//! The atria and the ventricles are two separate eikonal problems (they are connected only through
//! the AV node, which the AV delay stands for). Per mechanics tet, the activation time is the mean
//! over its EP children of their centroid times (each child is 1/8 of its parent's volume per
//! level); a mechanics tet is ablated / inactive when at least half of its children are.
//!
//! Units: times in s in the outputs (ms inside the eikonal), velocities in m/s, lengths in m.

use crate::conduction::AtrialVelocities;
use crate::heart::{AtrialFields, Heart, VentricularFields};
use crate::ldrb::LdrbAngles;
use crate::lesions::{Lesion, LesionMap, LesionParams};
use crate::refine::Refined;
use crate::sites::{AV_DELAY_S, FASCICLES, Fascicle};
use crate::vec3::{V3, add, dist, dot, normalize, scale, sub};
use crate::{AnatomyError, Result};
use ep::eikonal::Eikonal;

/// Ventricular bulk conduction velocities (m/s) along fibre, sheet, sheet normal: the targets the
/// paper tunes its ventricular conductivities to (0.6 / 0.4 / 0.2 m/s, tab:EPParameter's bulk
/// sigma).
pub const VENTRICLE_BULK_CV: [f64; 3] = [0.6, 0.4, 0.2];
/// Velocity ratio of the fast endocardial layer to the bulk (paper: twice as high).
pub const FAST_LAYER_FACTOR: f64 = 2.0;
/// Transmural depth of the fast layer in the Cobiveco coordinate m (1 on the endocardium): a tet
/// belongs to the layer when the mean m of its vertices is >= 1 - depth, or when one of its faces
/// lies on the endocardium (so the layer is at least one tet thick and covers the whole
/// endocardial surface on any mesh).
pub const FAST_LAYER_DEPTH: f64 = 0.1;
/// Largest allowed atrial conductivity factor (the issue's range is (0, 2]).
pub const MAX_CONDUCTIVITY_FACTOR: f64 = 2.0;
/// Radius of the LA roof patch (m) around the middle of the roof between the superior veins.
pub const ROOF_RADIUS: f64 = 8e-3;
/// Radius of the LAA stand-in patch (m) where the mesh has no appendage landmark.
pub const LAA_PATCH_RADIUS: f64 = 10e-3;

/// A study case: lesion set, atrial conductivity factor, optional extra scar.
#[derive(Debug, Clone, PartialEq)]
pub struct ActivationCase {
    /// the lesions (empty: control)
    pub lesions: Vec<Lesion>,
    /// factor on the atrial conductivity (1 = default, the paper's 0.75 and 0.5); velocities
    /// scale with its square root. Allowed: 0 < k <= 2.
    pub conductivity_factor: f64,
    /// per mechanics tet: non-conducting scar (any chamber), in addition to the lesions
    pub scar: Option<Vec<bool>>,
}

impl ActivationCase {
    pub fn control() -> Self {
        Self {
            lesions: Vec::new(),
            conductivity_factor: 1.0,
            scar: None,
        }
    }

    /// A case by its name: `Control` (or `none`) or lesion names joined by `+`, e.g. `PVI+AL+BL`
    /// (case-insensitive; the lesions PVI, MIL, AL, RL, BL).
    pub fn parse(name: &str) -> Result<Self> {
        let n = name.trim();
        if n.eq_ignore_ascii_case("control") || n.eq_ignore_ascii_case("none") {
            return Ok(Self::control());
        }
        let mut lesions = Vec::new();
        for part in n.split('+') {
            let p = part.trim();
            let l = Lesion::ALL
                .into_iter()
                .find(|l| l.name().eq_ignore_ascii_case(p))
                .ok_or_else(|| {
                    AnatomyError::Invalid(format!(
                        "case '{name}': unknown lesion '{p}'; allowed: Control or lesions PVI, MIL, AL, RL, BL joined by '+' (e.g. PVI+AL+BL)"
                    ))
                })?;
            if !lesions.contains(&l) {
                lesions.push(l);
            }
        }
        lesions.sort();
        Ok(Self {
            lesions,
            conductivity_factor: 1.0,
            scar: None,
        })
    }

    /// The same case with the atrial conductivity times `k` (0 < k <= 2).
    pub fn with_conductivity(mut self, k: f64) -> Result<Self> {
        check_conductivity_factor(k)?;
        self.conductivity_factor = k;
        Ok(self)
    }

    /// The ten cases of the study: control and the nine lesion sets of tab:LASystole.
    pub fn study_cases() -> Vec<Self> {
        let mut v = vec![Self::control()];
        for (_, ls, _, _) in crate::lesions::CASES {
            let mut l = ls.to_vec();
            l.sort();
            v.push(Self {
                lesions: l,
                conductivity_factor: 1.0,
                scar: None,
            });
        }
        v
    }

    /// `Control` or the paper's spelling (`PVI+AL+BL`: PVI first, then the lines in the paper's
    /// order), with ` (sigma x k)` when the conductivity is changed.
    pub fn name(&self) -> String {
        let base = if self.lesions.is_empty() {
            "Control".to_string()
        } else {
            let order = [Lesion::Pvi, Lesion::Mil, Lesion::Al, Lesion::Bl, Lesion::Rl];
            let names: Vec<&str> = order
                .iter()
                .filter(|l| self.lesions.contains(l))
                .map(|l| l.name())
                .collect();
            names.join("+")
        };
        if (self.conductivity_factor - 1.0).abs() > 1e-12 {
            format!("{base} (sigma x {})", self.conductivity_factor)
        } else {
            base
        }
    }

    /// The paper's (AT, IT) in % for this lesion set (tab:LASystole), if it is one of the nine.
    pub fn paper_at_it(&self) -> Option<(f64, f64)> {
        if self.lesions.is_empty() {
            return Some((0.0, 0.0));
        }
        crate::lesions::CASES.iter().find_map(|(_, ls, at, it)| {
            let mut l = ls.to_vec();
            l.sort();
            (l == self.lesions).then_some((*at, *it))
        })
    }
}

fn check_conductivity_factor(k: f64) -> Result<()> {
    if !(k.is_finite() && k > 0.0 && k <= MAX_CONDUCTIVITY_FACTOR) {
        return Err(AnatomyError::Invalid(format!(
            "conductivity_factor = {k}: the factor on the atrial conductivity must lie in (0, {MAX_CONDUCTIVITY_FACTOR}]"
        )));
    }
    Ok(())
}

/// Model settings (the defaults are the paper's).
#[derive(Debug, Clone)]
pub struct ActivationOptions {
    /// EP mesh refinement levels (0: the mechanics mesh's myocardium)
    pub ep_levels: u32,
    pub atrial: AtrialVelocities,
    /// m/s along fibre, sheet, normal
    pub ventricle_bulk: [f64; 3],
    /// fast endocardial layer velocity / bulk velocity (1 = no layer)
    pub fast_layer_factor: f64,
    /// see [`FAST_LAYER_DEPTH`]
    pub fast_layer_depth: f64,
    /// s, ventricular sites fire at this time
    pub av_delay: f64,
    pub fascicles: Vec<Fascicle>,
    /// sinus node position (m); `None`: the mesh's landmark
    pub sinus_node: Option<V3>,
    pub lesion_params: LesionParams,
    /// eikonal convergence tolerance (ms, relative to 1 + T): 1e-4 changes no node time of the
    /// ten study cases by more than 0.9 us against 1e-6 and saves a fifth of the solve
    /// (docs/performance-anatomy.md)
    pub tol_ms: f64,
}

impl Default for ActivationOptions {
    fn default() -> Self {
        Self {
            ep_levels: 1,
            atrial: AtrialVelocities::DEFAULT,
            ventricle_bulk: VENTRICLE_BULK_CV,
            fast_layer_factor: FAST_LAYER_FACTOR,
            fast_layer_depth: FAST_LAYER_DEPTH,
            av_delay: AV_DELAY_S,
            fascicles: FASCICLES.to_vec(),
            sinus_node: None,
            lesion_params: LesionParams::default(),
            tol_ms: 1e-4,
        }
    }
}

/// Numbers of one case for the comparison with the paper (s; fractions 0..1 of the LA volume, on
/// the EP mesh).
#[derive(Debug, Clone)]
pub struct ActivationSummary {
    /// first / last activation of the conducting LA
    pub la_first: f64,
    pub la_last: f64,
    /// last activation of both atria
    pub atria_last: f64,
    /// mean activation of the conducting nodes of the LA roof patch (paper: about 70 ms in the
    /// control, about 100 ms with RL)
    pub roof_mean: f64,
    /// last activation in the roof patch
    pub roof_last: f64,
    /// last activation of the left atrial appendage (or its stand-in patch)
    pub laa_last: f64,
    /// whether the mesh has an LAA (landmark `appendages.LAA`) or a stand-in patch was used
    pub laa_is_appendage: bool,
    /// first / last ventricular activation
    pub ventricles_first: f64,
    pub ventricles_last: f64,
    /// ablated tissue (lesions and scar) and inactive tissue (ablated or never reached)
    pub at: f64,
    pub it: f64,
}

/// Activation of one case.
#[derive(Debug, Clone)]
pub struct CaseActivation {
    pub case: ActivationCase,
    /// per mechanics tet: activation time (s); `INFINITY` for tets that never activate (ablated,
    /// scar, isolated, and everything outside the myocardium: valves, vessels, pericardium)
    pub tet_times: Vec<f64>,
    /// per mechanics tet: ablated (lesion or scar on at least half of its EP children)
    pub ablated: Vec<bool>,
    /// per mechanics node: activation time (s), `INFINITY` outside the myocardium / not reached
    /// (a node shared by atria and ventricles gets the earlier time)
    pub node_times: Vec<f64>,
    /// per EP-mesh node (s), same convention
    pub ep_node_times: Vec<f64>,
    pub summary: ActivationSummary,
}

/// Everything that does not depend on the case, computed once: the EP mesh, its fields, lesions,
/// sites, and the ventricular activation (the same in every case without ventricular scar).
pub struct WholeHeartActivation {
    pub ep: Heart,
    pub refined: Refined,
    pub atrial: AtrialFields,
    pub ventricular: VentricularFields,
    pub lesions: LesionMap,
    pub opts: ActivationOptions,
    /// per tet of `ventricular.sub`: in the fast endocardial layer
    pub fast_layer: Vec<bool>,
    /// ventricular stimulus: (local node of `ventricular.sub`, time in ms)
    pub ventricular_sources: Vec<(usize, f64)>,
    /// atrial stimulus: (local node of `atrial.sub`, time in ms)
    pub atrial_sources: Vec<(usize, f64)>,
    /// per node of `ventricular.sub`: times (ms) without scar
    ventricular_ms: Vec<f64>,
    /// EP-mesh LA nodes of the roof patch and of the LAA (or stand-in)
    pub roof_nodes: Vec<u32>,
    pub laa_nodes: Vec<u32>,
    pub laa_is_appendage: bool,
    n_mech_tets: usize,
    n_mech_nodes: usize,
    la_tag: i32,
    ra_tag: i32,
}

fn eik_err(e: ep::EpError) -> AnatomyError {
    AnatomyError::Invalid(format!("eikonal: {e}"))
}

impl WholeHeartActivation {
    /// Set up on the mechanics heart `mech` (EP mesh, fields, lesions, sites, ventricular solve).
    pub fn new(mech: &Heart, opts: ActivationOptions) -> Result<Self> {
        check_options(&opts)?;
        let (mut ep, refined) = mech.ep_heart(opts.ep_levels)?;
        if let Some(x) = opts.sinus_node {
            ep.landmarks.sinus_node = x;
        }
        let (la_tag, ra_tag) = (ep.region("LA")?, ep.region("RA")?);
        check_sinus_node(&ep, ra_tag)?;
        // the atrial fields, the ventricular fields and the lesions are independent
        let (atrial, (ventricular, lesions)) = rayon::join(
            || ep.atrial_fields(),
            || {
                rayon::join(
                    || ep.ventricular_fields(&LdrbAngles::PAPER),
                    || ep.lesions(&opts.lesion_params),
                )
            },
        );
        let (atrial, ventricular, lesions) = (atrial?, ventricular?, lesions?);
        // fast layer
        let vs = &ventricular.sub;
        let m = &ventricular.coords.m;
        let fast_layer: Vec<bool> = vs
            .mesh
            .tets
            .iter()
            .map(|t| {
                let on = t.iter().filter(|&&i| m[i as usize] >= 1.0 - 1e-9).count();
                let mean = t.iter().map(|&i| m[i as usize]).sum::<f64>() / 4.0;
                on >= 3 || mean >= 1.0 - opts.fast_layer_depth
            })
            .collect();
        // fascicle sites
        let sites = place_sites(&ventricular, &opts.fascicles)?;
        let mut ventricular_sources: Vec<(usize, f64)> = Vec::new();
        for s in &sites {
            for &g in &s.nodes {
                let l = vs.node_local[g as usize];
                ventricular_sources.push((l as usize, opts.av_delay * 1e3));
            }
        }
        let sn = ep.sinus_node()?;
        let atrial_sources: Vec<(usize, f64)> = atrial
            .sub
            .local_nodes(&sn.nodes)
            .into_iter()
            .map(|l| (l as usize, 0.0))
            .collect();
        let roof_nodes = roof_patch(&ep, la_tag);
        let (laa_nodes, laa_is_appendage) = laa_nodes(&ep, la_tag);
        let mut s = Self {
            n_mech_tets: mech.mesh.n_tets(),
            n_mech_nodes: mech.mesh.n_nodes(),
            ep,
            refined,
            atrial,
            ventricular,
            lesions,
            opts,
            fast_layer,
            ventricular_sources,
            atrial_sources,
            ventricular_ms: Vec::new(),
            roof_nodes,
            laa_nodes,
            laa_is_appendage,
            la_tag,
            ra_tag,
        };
        s.ventricular_ms = s.solve_ventricles(None)?;
        Ok(s)
    }

    /// Ventricular activation (ms per node of `ventricular.sub`), EP tets with `blocked[ep tet]`
    /// not conducting.
    fn solve_ventricles(&self, blocked: Option<&[bool]>) -> Result<Vec<f64>> {
        let v = &self.ventricular;
        let sub = &v.sub;
        let (b, fk) = (self.opts.ventricle_bulk, self.opts.fast_layer_factor);
        let eik = Eikonal::from_fn(&sub.mesh.nodes, &sub.mesh.tets, |e| {
            let vel = if blocked.is_some_and(|bl| bl[sub.tet_global[e]]) {
                [0.0; 3]
            } else if self.fast_layer[e] {
                [b[0] * fk, b[1] * fk, b[2] * fk]
            } else {
                b
            };
            (v.frames[e], vel)
        })
        .map_err(eik_err)?;
        Ok(eik
            .solve(&self.ventricular_sources, self.opts.tol_ms)
            .map_err(eik_err)?
            .0)
    }

    /// The activation of `case`.
    pub fn run(&self, case: &ActivationCase) -> Result<CaseActivation> {
        check_conductivity_factor(case.conductivity_factor)?;
        let ep = &self.ep;
        let n_ep = ep.mesh.n_tets();
        let mut blocked = self.lesions_mask(&case.lesions);
        let mut vent_scar = false;
        if let Some(sc) = &case.scar {
            if sc.len() != self.n_mech_tets {
                return Err(AnatomyError::Invalid(format!(
                    "scar: {} entries, the mechanics mesh has {} tets",
                    sc.len(),
                    self.n_mech_tets
                )));
            }
            for (e, &p) in self.refined.parent.iter().enumerate() {
                if sc[p as usize] {
                    blocked[e] = true;
                    let r = ep.mesh.regions[e];
                    vent_scar |= r != self.la_tag && r != self.ra_tag;
                }
            }
        }
        // atria
        let v = self.opts.atrial.scaled(case.conductivity_factor.sqrt());
        let a = &self.atrial;
        let eik = Eikonal::from_fn(&a.sub.mesh.nodes, &a.sub.mesh.tets, |e| {
            let vel = if blocked[a.sub.tet_global[e]] {
                [0.0; 3]
            } else {
                let [f, t] = v.of(a.bundle[e]);
                [f, t, t]
            };
            (a.frames[e], vel)
        })
        .map_err(eik_err)?;
        let atrial_ms = eik
            .solve(&self.atrial_sources, self.opts.tol_ms)
            .map_err(eik_err)?
            .0;
        let vent_ms = if vent_scar {
            self.solve_ventricles(Some(&blocked))?
        } else {
            self.ventricular_ms.clone()
        };
        // per EP node (s) and per EP tet centroid (s)
        let mut ep_node = vec![f64::INFINITY; ep.mesh.n_nodes()];
        let mut ep_tet = vec![f64::INFINITY; n_ep];
        for (sub, t) in [(&a.sub, &atrial_ms), (&self.ventricular.sub, &vent_ms)] {
            for (l, &g) in sub.node_global.iter().enumerate() {
                let x = t[l] * 1e-3;
                if x < ep_node[g as usize] {
                    ep_node[g as usize] = x;
                }
            }
            for (le, &g) in sub.tet_global.iter().enumerate() {
                if blocked[g] {
                    continue;
                }
                let s: f64 = sub.mesh.tets[le].iter().map(|&i| t[i as usize]).sum();
                ep_tet[g] = 0.25e-3 * s; // INFINITY if any vertex is not reached
            }
        }
        // to the mechanics mesh
        let nm = self.n_mech_tets;
        let mut count = vec![0u32; nm];
        let mut n_blocked = vec![0u32; nm];
        let mut n_inactive = vec![0u32; nm];
        let mut sum = vec![0.0; nm];
        for (e, &p) in self.refined.parent.iter().enumerate() {
            let p = p as usize;
            count[p] += 1;
            if blocked[e] {
                n_blocked[p] += 1;
            }
            if ep_tet[e].is_finite() {
                sum[p] += ep_tet[e];
            } else {
                n_inactive[p] += 1;
            }
        }
        let mut tet_times = vec![f64::INFINITY; nm];
        let mut ablated = vec![false; nm];
        for p in 0..nm {
            if count[p] == 0 {
                continue;
            }
            ablated[p] = 2 * n_blocked[p] >= count[p];
            let active = count[p] - n_inactive[p];
            if !ablated[p] && 2 * n_inactive[p] < count[p] {
                tet_times[p] = sum[p] / active as f64;
            }
        }
        let mut node_times = vec![f64::INFINITY; self.n_mech_nodes];
        for (i, w) in self.refined.node_weights.iter().enumerate() {
            if let [(g, c)] = w.as_slice()
                && (*c - 1.0).abs() < 1e-12
            {
                node_times[*g as usize] = ep_node[i];
            }
        }
        let summary = self.summary(&blocked, &ep_node, &vent_ms);
        Ok(CaseActivation {
            case: case.clone(),
            tet_times,
            ablated,
            node_times,
            ep_node_times: ep_node,
            summary,
        })
    }

    /// The activation of several cases, in parallel (one rayon task per case: each case's atrial
    /// eikonal on a 27k-node mesh parallelises poorly on its own), in the order of `cases`.
    pub fn run_all(&self, cases: &[ActivationCase]) -> Result<Vec<CaseActivation>> {
        use rayon::prelude::*;
        cases.par_iter().map(|c| self.run(c)).collect()
    }

    /// Union of the lesions' masks (per EP tet).
    pub fn lesions_mask(&self, ls: &[Lesion]) -> Vec<bool> {
        if ls.is_empty() {
            vec![false; self.ep.mesh.n_tets()]
        } else {
            self.lesions.union(ls)
        }
    }

    fn summary(&self, blocked: &[bool], ep_node: &[f64], vent_ms: &[f64]) -> ActivationSummary {
        let m = &self.ep.mesh;
        let mut la_first = f64::INFINITY;
        let mut la_last: f64 = 0.0;
        let mut atria_last: f64 = 0.0;
        let mut inactive = vec![false; m.n_tets()];
        for (e, t) in m.tets.iter().enumerate() {
            let r = m.regions[e];
            if r != self.la_tag && r != self.ra_tag {
                continue;
            }
            inactive[e] = blocked[e] || t.iter().any(|&v| ep_node[v as usize].is_infinite());
            if blocked[e] {
                continue;
            }
            for &v in t {
                let x = ep_node[v as usize];
                if x.is_finite() {
                    atria_last = atria_last.max(x);
                    if r == self.la_tag {
                        la_first = la_first.min(x);
                        la_last = la_last.max(x);
                    }
                }
            }
        }
        let last_of = |nodes: &[u32]| {
            nodes
                .iter()
                .map(|&v| ep_node[v as usize])
                .filter(|x| x.is_finite())
                .fold(f64::NAN, f64::max)
        };
        let vfin = || vent_ms.iter().copied().filter(|x| x.is_finite());
        ActivationSummary {
            la_first,
            la_last,
            atria_last,
            roof_mean: {
                let f: Vec<f64> = self
                    .roof_nodes
                    .iter()
                    .map(|&v| ep_node[v as usize])
                    .filter(|x| x.is_finite())
                    .collect();
                f.iter().sum::<f64>() / f.len() as f64
            },
            roof_last: last_of(&self.roof_nodes),
            laa_last: last_of(&self.laa_nodes),
            laa_is_appendage: self.laa_is_appendage,
            ventricles_first: vfin().fold(f64::INFINITY, f64::min) * 1e-3,
            ventricles_last: vfin().fold(0.0, f64::max) * 1e-3,
            at: crate::lesions::fraction(m, self.la_tag, blocked),
            it: crate::lesions::fraction(m, self.la_tag, &inactive),
        }
    }
}

impl Heart {
    /// Per-tet activation times on this (mechanics) mesh for one case: [`WholeHeartActivation`]
    /// set up with `opts` and run once. For several cases, set up once and call
    /// [`WholeHeartActivation::run`] per case.
    pub fn case_activation(
        &self,
        case: &ActivationCase,
        opts: ActivationOptions,
    ) -> Result<CaseActivation> {
        WholeHeartActivation::new(self, opts)?.run(case)
    }
}

fn check_options(o: &ActivationOptions) -> Result<()> {
    let bad = |k: &str, v: f64, range: &str| {
        Err(AnatomyError::Invalid(format!(
            "activation option {k} = {v}; allowed: {range}"
        )))
    };
    for (i, &v) in o.ventricle_bulk.iter().enumerate() {
        if !(v.is_finite() && v > 0.0 && v < 20.0) {
            return bad(&format!("ventricle_bulk[{i}] (m/s)"), v, "0 < v < 20 m/s");
        }
    }
    if !(o.fast_layer_factor.is_finite()
        && o.fast_layer_factor >= 1.0
        && o.fast_layer_factor <= 10.0)
    {
        return bad(
            "fast_layer_factor",
            o.fast_layer_factor,
            "1 <= factor <= 10",
        );
    }
    if !(o.fast_layer_depth >= 0.0 && o.fast_layer_depth < 1.0) {
        return bad("fast_layer_depth", o.fast_layer_depth, "0 <= depth < 1");
    }
    if !(o.av_delay.is_finite() && (0.0..=1.0).contains(&o.av_delay)) {
        return bad("av_delay (s)", o.av_delay, "0 <= delay <= 1 s");
    }
    if !(o.tol_ms > 0.0 && o.tol_ms < 1.0) {
        return bad("tol_ms", o.tol_ms, "0 < tol < 1 ms");
    }
    if o.ep_levels > 3 {
        return bad("ep_levels", o.ep_levels as f64, "0..=3");
    }
    if o.fascicles.is_empty() {
        return Err(AnatomyError::Invalid(
            "activation option fascicles: at least one ventricular site is needed".into(),
        ));
    }
    for f in &o.fascicles {
        for (k, v, lo, hi) in [
            ("a", f.a, 0.0, 1.0),
            ("m", f.m, 0.0, 1.0),
            ("r", f.r, 0.0, 1.0),
            ("v", f.v, 0.0, 1.0),
            ("delta_m", f.delta_m, 0.0, 1.0),
            ("delta_rad (m)", f.delta_rad, 0.0, 0.05),
        ] {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return Err(AnatomyError::Invalid(format!(
                    "fascicle site '{}': {k} = {v} lies outside the myocardium's coordinate range [{lo}, {hi}]",
                    f.name
                )));
            }
        }
        if f.v != 0.0 && f.v != 1.0 {
            return Err(AnatomyError::Invalid(format!(
                "fascicle site '{}': v = {}; allowed: 0 (LV) or 1 (RV)",
                f.name, f.v
            )));
        }
    }
    Ok(())
}

/// The sites of `fascicles` on the ventricles; an error naming the site when no node of its
/// ventricle lies within 0.05 of its (a, r) at m >= m_site - delta_m.
fn place_sites(v: &VentricularFields, fascicles: &[Fascicle]) -> Result<Vec<crate::sites::Site>> {
    let c = &v.coords;
    let mut out = Vec::new();
    for f in fascicles {
        let s = crate::sites::place_fascicles_from(&v.sub, c, std::slice::from_ref(f));
        let Some(s) = s.into_iter().next() else {
            return Err(AnatomyError::Invalid(format!(
                "fascicle site '{}': no node of the {} endocardium at m >= {}",
                f.name,
                if f.v < 0.5 { "LV" } else { "RV" },
                f.m - f.delta_m
            )));
        };
        let d = ((s.root_coords[0] - f.a).powi(2) + circ(s.root_coords[2], f.r).powi(2)).sqrt();
        if d > 0.05 {
            return Err(AnatomyError::Invalid(format!(
                "fascicle site '{}': (a, r) = ({}, {}) is not in the myocardium of this mesh (nearest node at ({:.3}, {:.3}))",
                f.name, f.a, f.r, s.root_coords[0], s.root_coords[2]
            )));
        }
        out.push(s);
    }
    Ok(out)
}

fn circ(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(1.0);
    d.min(1.0 - d)
}

/// The sinus node must lie in the RA myocardium: inside an RA tet or within 3 mm of an RA node.
fn check_sinus_node(h: &Heart, ra: i32) -> Result<()> {
    let x = h.landmarks.sinus_node;
    let m = &h.mesh;
    let mut dmin = f64::INFINITY;
    for (e, t) in m.tets.iter().enumerate() {
        if m.regions[e] != ra {
            continue;
        }
        for &v in t {
            dmin = dmin.min(dist(m.nodes[v as usize], x));
        }
        if inside_tet(m, e, x) {
            return Ok(());
        }
    }
    if dmin <= 3e-3 {
        return Ok(());
    }
    Err(AnatomyError::Invalid(format!(
        "sinus_node = ({:.1}, {:.1}, {:.1}) mm lies outside the right atrial myocardium ({:.1} mm from its nearest node; allowed: inside or within 3 mm)",
        x[0] * 1e3,
        x[1] * 1e3,
        x[2] * 1e3,
        dmin * 1e3
    )))
}

fn inside_tet(m: &fem::TetMesh, e: usize, x: V3) -> bool {
    let p = m.tets[e].map(|v| m.nodes[v as usize]);
    let vol = |a: V3, b: V3, c: V3, d: V3| {
        crate::vec3::dot(sub(b, a), crate::vec3::cross(sub(c, a), sub(d, a)))
    };
    let v = vol(p[0], p[1], p[2], p[3]);
    if v.abs() < 1e-30 {
        return false;
    }
    let l = [
        vol(x, p[1], p[2], p[3]) / v,
        vol(p[0], x, p[2], p[3]) / v,
        vol(p[0], p[1], x, p[3]) / v,
        vol(p[0], p[1], p[2], x) / v,
    ];
    l.iter().all(|&w| w >= -1e-9)
}

/// Nodes of the LA tets of `h`.
fn la_node_list(h: &Heart, la: i32) -> Vec<u32> {
    let mut v: Vec<u32> = (0..h.mesh.n_tets())
        .filter(|&e| h.mesh.regions[e] == la)
        .flat_map(|e| h.mesh.tets[e])
        .collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// LA nodes within [`ROOF_RADIUS`] of the roof point: the LA node nearest the ray from the LA
/// centre halfway between the directions to the two superior vein ostia (the middle of the roof
/// line's arc).
pub fn roof_patch(h: &Heart, la: i32) -> Vec<u32> {
    let lm = &h.landmarks;
    let c = lm.la_center;
    let (Some(u), Some(w)) = (
        normalize(sub(lm.vein("LSPV").ostium, c)),
        normalize(sub(lm.vein("RSPV").ostium, c)),
    ) else {
        return Vec::new();
    };
    let Some(d) = normalize(add(u, w)) else {
        return Vec::new();
    };
    let nodes = la_node_list(h, la);
    let off_ray = |x: V3| {
        let r = sub(x, c);
        let s = dot(r, d);
        if s <= 0.0 {
            f64::INFINITY
        } else {
            crate::vec3::norm(sub(r, scale(d, s)))
        }
    };
    let Some(&p) = nodes.iter().min_by(|&&a, &&b| {
        off_ray(h.mesh.nodes[a as usize]).total_cmp(&off_ray(h.mesh.nodes[b as usize]))
    }) else {
        return Vec::new();
    };
    let x0 = h.mesh.nodes[p as usize];
    nodes
        .into_iter()
        .filter(|&v| dist(h.mesh.nodes[v as usize], x0) <= ROOF_RADIUS)
        .collect()
}

/// LA nodes of the left atrial appendage: with a landmark `appendages.LAA` (ostium, axis), the LA
/// nodes beyond its ostium plane within its radius of the axis; otherwise a stand-in, the LA nodes
/// within [`LAA_PATCH_RADIUS`] of the anterolateral-superior LA wall point where an appendage
/// would sit (the end of Bachmann's bundle). Returns (nodes, is_appendage).
pub fn laa_nodes(h: &Heart, la: i32) -> (Vec<u32>, bool) {
    let nodes = la_node_list(h, la);
    let lm = &h.landmarks;
    if let Some(a) = lm.appendages.get("LAA") {
        let sel: Vec<u32> = nodes
            .iter()
            .copied()
            .filter(|&v| {
                let r = sub(h.mesh.nodes[v as usize], a.ostium);
                let s = dot(r, a.axis);
                s >= 0.0 && crate::vec3::norm(sub(r, scale(a.axis, s))) <= a.radius
            })
            .collect();
        if !sel.is_empty() {
            return (sel, true);
        }
    }
    let up = normalize(sub(lm.lv_axis.base_center, lm.lv_axis.apex_epi)).unwrap_or([0.0, 0.0, 1.0]);
    let horiz = |d: V3| sub(d, scale(up, dot(d, up)));
    let lat = normalize(horiz(sub(lm.ra_center, lm.la_center))).unwrap_or([1.0, 0.0, 0.0]);
    let dir = normalize(add(
        add(scale(lat, -0.8), scale(lm.anterior, 0.8)),
        scale(up, 0.15),
    ))
    .unwrap_or(lm.anterior);
    let c = lm.la_center;
    let Some(&p) = nodes.iter().max_by(|&&a, &&b| {
        dot(sub(h.mesh.nodes[a as usize], c), dir)
            .total_cmp(&dot(sub(h.mesh.nodes[b as usize], c), dir))
    }) else {
        return (Vec::new(), false);
    };
    let x0 = h.mesh.nodes[p as usize];
    (
        nodes
            .into_iter()
            .filter(|&v| dist(h.mesh.nodes[v as usize], x0) <= LAA_PATCH_RADIUS)
            .collect(),
        false,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn case_names_parse_and_print() {
        let c = ActivationCase::parse("pvi+al+bl").unwrap();
        assert_eq!(c.lesions, vec![Lesion::Pvi, Lesion::Al, Lesion::Bl]);
        assert_eq!(c.name(), "PVI+AL+BL");
        assert_eq!(c.paper_at_it(), Some((14.72, 32.35)));
        assert_eq!(ActivationCase::parse("Control").unwrap().lesions, vec![]);
        let e = ActivationCase::parse("PVI+XL").unwrap_err().to_string();
        assert!(
            e.contains("'XL'") && e.contains("PVI, MIL, AL, RL, BL"),
            "{e}"
        );
        for k in [0.0, -1.0, 2.5, f64::NAN] {
            let e = ActivationCase::control()
                .with_conductivity(k)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("conductivity_factor") && e.contains("(0, 2]"),
                "{e}"
            );
        }
        assert!(ActivationCase::control().with_conductivity(2.0).is_ok());
        let names: Vec<String> = ActivationCase::study_cases()
            .iter()
            .map(|c| c.name())
            .collect();
        let mut want = vec!["Control".to_string()];
        want.extend(crate::lesions::CASES.iter().map(|c| c.0.to_string()));
        assert_eq!(names, want);
    }
}

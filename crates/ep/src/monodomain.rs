//! Monodomain equation on linear tetrahedra with first-order (Godunov) operator splitting.
//!
//! The paper's eq:PDEep, `beta Cm dV/dt + beta I_ion(V, w, c) = div(sigma grad V) + beta I_ext`, with
//! `sigma = sigma_f f0 (x) f0 + sigma_s s0 (x) s0 + sigma_n n0 (x) n0` per region (tab:EPParameter;
//! scar 1e-12 S/m) and homogeneous Neumann conditions on the whole surface. With the cell models'
//! currents per unit capacitance (A/F) the equation reads
//!
//! ```text
//!     dV/dt = -(I_ion + i_stim) + div(sigma grad V) / (beta Cm)
//! ```
//!
//! and one step of length dt is split as the paper does ("explicit integration for the reaction
//! term and implicit integration for the diffusion term"):
//!
//! 1. reaction: every node's cell state (V included) advances by dt with `IonicModel::step`
//!    (Rush-Larsen gates), in parallel over nodes with rayon; the stimulus is on at step n when
//!    `start <= t_n < start + duration`;
//! 2. diffusion: backward Euler with P1 elements, `(M + dt/(beta Cm) K) V^{n+1} = M V*`, where
//!    M is the consistent (default) or lumped mass matrix and K the stiffness with the per-element
//!    conductivity tensor. The matrix is constant: it is factored once (faer sparse Cholesky, via
//!    `fem::solver::Cholesky`) and each step is one forward/backward solve.
//!
//! I_ion is evaluated at the nodes (the state vector lives on the nodes, "nodal" ionic currents).
//! The local activation time of a node is the first upward crossing of the threshold by V_m
//! (docs/design.md: -20 mV; the Niederer benchmark uses 0 mV), linearly interpolated between steps.
//!
//! Units: positions in m, sigma in S/m, beta in 1/m, Cm in F/m^2, V in mV, t and dt in ms, stimulus
//! currents in A/F (negative depolarising, as in the cell models).

use std::time::Instant;

use fem::TetMesh;
use fem::assemble::{mass_consistent, mass_lumped, stiffness};
use fem::p1::P1Geometry;
use fem::pattern::Pattern;
use fem::solver::Cholesky;
use ionic::IonicModel;
use rayon::prelude::*;

use crate::error::EpError;

pub use fem;

/// Conductivities (S/m) along fibre, sheet and sheet normal.
pub type Sigma = [f64; 3];

/// Conductivities of tab:EPParameter (S/m, along f0, s0, n0).
pub mod paper {
    use super::Sigma;
    /// Ventricular bulk tissue.
    pub const VENTRICLE_BULK: Sigma = [0.1979, 0.1046, 0.0363];
    /// Ventricular fast-conducting endocardial layer.
    pub const VENTRICLE_FAST: Sigma = [0.5756, 0.3042, 0.1046];
    /// Atrial bulk tissue.
    pub const ATRIA_BULK: Sigma = [1.0812, 0.1821, 0.1821];
    /// Scar.
    pub const SCAR: Sigma = [1e-12, 1e-12, 1e-12];
    /// Membrane surface-to-volume ratio (1/m).
    pub const BETA: f64 = 140_000.0;
    /// Membrane capacitance (F/m^2).
    pub const CM: f64 = 0.01;
    /// The paper's EP time step (ms).
    pub const DT_MS: f64 = 0.01;
}

/// Material of one mesh region.
#[derive(Clone, Debug)]
pub struct RegionEp {
    /// Region tag of the mesh (`TetMesh::regions`).
    pub tag: i32,
    /// Conductivities along f0, s0, n0 (S/m).
    pub sigma: Sigma,
    /// Cell model name for `ionic::model_by_name` (e.g. "tp06-epi", "ohara-endo", "courtemanche").
    pub cell_model: String,
}

/// Where a stimulus is applied.
#[derive(Clone, Debug)]
pub enum StimShape {
    /// Axis-aligned box [min, max] (m), boundaries included (to 1e-9 of the box size).
    Box { min: [f64; 3], max: [f64; 3] },
    /// Ball (m).
    Sphere { center: [f64; 3], radius: f64 },
    /// Explicit node indices.
    Nodes(Vec<usize>),
}

/// A stimulus: current `current` (A/F, negative depolarising) on the nodes of `shape` for
/// `start_ms <= t < start_ms + duration_ms`.
#[derive(Clone, Debug)]
pub struct Stimulus {
    pub shape: StimShape,
    pub start_ms: f64,
    pub duration_ms: f64,
    pub current: f64,
}

impl Stimulus {
    /// The per-capacitance current (A/F, negative) of a volume current density `i_vol` (A/m^3) for
    /// membrane `beta` (1/m) and `cm` (F/m^2): `i = -i_vol / (beta Cm)`.
    pub fn current_from_volume_density(i_vol: f64, beta: f64, cm: f64) -> f64 {
        -i_vol / (beta * cm)
    }
}

/// Mass matrix of the diffusion step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MassKind {
    Consistent,
    Lumped,
}

/// Configuration of a monodomain run.
#[derive(Clone, Debug)]
pub struct MonodomainConfig {
    /// Surface-to-volume ratio (1/m).
    pub beta: f64,
    /// Membrane capacitance (F/m^2).
    pub cm: f64,
    /// Time step (ms); must not exceed any cell model's `max_dt`.
    pub dt_ms: f64,
    /// One entry per region tag of the mesh. A node shared by several regions takes the cell
    /// model of the region listed first.
    pub regions: Vec<RegionEp>,
    pub stimuli: Vec<Stimulus>,
    /// Activation threshold for the local activation time (mV).
    pub lat_threshold_mv: f64,
    pub mass: MassKind,
    pub solver: DiffusionSolver,
}

/// Linear solver of the diffusion step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DiffusionSolver {
    /// Sparse Cholesky of M + dt/(beta Cm) K, factored once (the default).
    Cholesky,
    /// Jacobi-preconditioned conjugate gradients warm-started from V*, to a relative residual
    /// `rel_tol`: for large meshes, where the mass-dominated matrix (condition number close to
    /// that of M) converges in a few tens of iterations and a factor would not fit in memory.
    Cg { rel_tol: f64 },
}

impl MonodomainConfig {
    /// The paper's beta, Cm and dt with a -20 mV activation threshold and consistent mass.
    pub fn paper(regions: Vec<RegionEp>, stimuli: Vec<Stimulus>) -> Self {
        Self {
            beta: paper::BETA,
            cm: paper::CM,
            dt_ms: paper::DT_MS,
            regions,
            stimuli,
            lat_threshold_mv: -20.0,
            mass: MassKind::Consistent,
            solver: DiffusionSolver::Cholesky,
        }
    }
}

/// Cells of one model: the nodes they sit on and their states, cell after cell.
struct CellGroup {
    model: Box<dyn IonicModel>,
    nodes: Vec<usize>,
    states: Vec<f64>,
}

/// Wall-clock time spent in each half of the splitting (s), summed over steps.
#[derive(Clone, Copy, Debug, Default)]
pub struct Timings {
    pub reaction_s: f64,
    pub diffusion_s: f64,
    /// Process CPU time (all threads, from /proc/self/stat; 0 where unavailable).
    pub reaction_cpu_s: f64,
    pub diffusion_cpu_s: f64,
    pub steps: usize,
}

/// CPU time of this process (user + system, all threads) in seconds (`fem::clock`).
pub use fem::clock::process_cpu_s;

/// A saved solver state (`Monodomain::save_state` / `restore_state`).
#[derive(Clone, Debug)]
pub struct MonodomainState {
    pub t_ms: f64,
    pub cell_states: Vec<Vec<f64>>,
    pub v: Vec<f64>,
    pub lat: Vec<f64>,
}

/// The monodomain stepper.
pub struct Monodomain {
    cfg: MonodomainConfig,
    n_nodes: usize,
    groups: Vec<CellGroup>,
    /// Stimulus node lists, one per `cfg.stimuli`.
    stim_nodes: Vec<Vec<usize>>,
    /// Per-node stimulus current of the current step (A/F), rebuilt when the set of active stimuli changes.
    stim_now: Vec<f64>,
    stim_active: Vec<bool>,
    pattern: Pattern,
    /// Consistent mass values on `pattern`, or the lumped diagonal.
    mass_vals: Vec<f64>,
    mass_lumped: Vec<f64>,
    /// The factor (Cholesky) or the matrix values and inverse diagonal (CG).
    chol: Option<Cholesky>,
    a_vals: Vec<f64>,
    inv_diag: Vec<f64>,
    cg_iterations: usize,
    v: Vec<f64>,
    /// V after the previous step (for the threshold crossing).
    v_prev: Vec<f64>,
    rhs: Vec<f64>,
    lat: Vec<f64>,
    t_ms: f64,
    timings: Timings,
}

/// Per-tet conductivity tensor from the region table and the fibre frames.
pub fn conductivity_tensors(
    mesh: &TetMesh,
    regions: &[RegionEp],
) -> Result<Vec<[[f64; 3]; 3]>, EpError> {
    let mut out = Vec::with_capacity(mesh.n_tets());
    for (e, &tag) in mesh.regions.iter().enumerate() {
        let r = region_of(regions, tag)?;
        let s = r.sigma;
        if s.iter().any(|x| !x.is_finite() || *x <= 0.0) {
            return Err(EpError::Input(format!(
                "region {tag}: conductivities {s:?} S/m; allowed: finite and > 0 (scar: 1e-12)"
            )));
        }
        let iso = s[0] == s[1] && s[1] == s[2];
        let frame = match &mesh.fibres {
            Some(f) => [f.f0[e], f.s0[e], f.n0[e]],
            None if iso => [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            None => {
                return Err(EpError::Input(format!(
                    "region {tag} is anisotropic (sigma {s:?} S/m) but the mesh has no fibre frames"
                )));
            }
        };
        let mut d = [[0.0; 3]; 3];
        for (a, si) in frame.iter().zip(s) {
            for i in 0..3 {
                for j in 0..3 {
                    d[i][j] += si * a[i] * a[j];
                }
            }
        }
        out.push(d);
    }
    Ok(out)
}

fn region_of(regions: &[RegionEp], tag: i32) -> Result<&RegionEp, EpError> {
    regions.iter().find(|r| r.tag == tag).ok_or_else(|| {
        let known: Vec<String> = regions.iter().map(|r| r.tag.to_string()).collect();
        EpError::Input(format!(
            "mesh region tag {tag} has no EP material; configured region tags: [{}]",
            known.join(", ")
        ))
    })
}

/// Nodes of the mesh inside a stimulus shape.
pub fn stimulus_nodes(mesh: &TetMesh, shape: &StimShape) -> Vec<usize> {
    match shape {
        StimShape::Box { min, max } => {
            let size = (0..3).map(|k| (max[k] - min[k]).abs()).fold(0.0, f64::max);
            let tol = 1e-9 * size.max(1e-12);
            mesh.nodes
                .iter()
                .enumerate()
                .filter(|(_, x)| (0..3).all(|k| x[k] >= min[k] - tol && x[k] <= max[k] + tol))
                .map(|(i, _)| i)
                .collect()
        }
        StimShape::Sphere { center, radius } => mesh
            .nodes
            .iter()
            .enumerate()
            .filter(|(_, x)| {
                let d2: f64 = (0..3).map(|k| (x[k] - center[k]).powi(2)).sum();
                d2 <= radius * radius * (1.0 + 1e-12)
            })
            .map(|(i, _)| i)
            .collect(),
        StimShape::Nodes(v) => v.iter().copied().filter(|&i| i < mesh.n_nodes()).collect(),
    }
}

fn bounding_box(mesh: &TetMesh) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for x in &mesh.nodes {
        for k in 0..3 {
            lo[k] = lo[k].min(x[k]);
            hi[k] = hi[k].max(x[k]);
        }
    }
    (lo, hi)
}

impl Monodomain {
    /// Assemble and factor the diffusion operator, set every cell to its model's initial state.
    /// Cell models are looked up by name with `ionic::model_by_name`.
    pub fn new(mesh: &TetMesh, cfg: MonodomainConfig) -> Result<Self, EpError> {
        let mut models: Vec<Box<dyn IonicModel>> = Vec::new();
        for r in &cfg.regions {
            let m = ionic::model_by_name(&r.cell_model)
                .map_err(|e| EpError::Input(format!("region {}: {e}", r.tag)))?;
            models.push(m);
        }
        Self::with_models(mesh, cfg, models)
    }

    /// As `new`, with the cell model of each region given (one per `cfg.regions`, same order; the
    /// `cell_model` names are then only labels).
    pub fn with_models(
        mesh: &TetMesh,
        cfg: MonodomainConfig,
        models: Vec<Box<dyn IonicModel>>,
    ) -> Result<Self, EpError> {
        let positive = |x: f64| x > 0.0 && x.is_finite();
        if !positive(cfg.beta) || !positive(cfg.cm) {
            return Err(EpError::Input(format!(
                "beta = {} 1/m and Cm = {} F/m^2 must be positive and finite",
                cfg.beta, cfg.cm
            )));
        }
        if !positive(cfg.dt_ms) {
            return Err(EpError::Input(format!(
                "dt = {} ms must be positive and finite",
                cfg.dt_ms
            )));
        }
        if models.len() != cfg.regions.len() {
            return Err(EpError::Input(format!(
                "{} cell models for {} regions",
                models.len(),
                cfg.regions.len()
            )));
        }
        if mesh.n_tets() == 0 {
            return Err(EpError::Input("the mesh has no tetrahedra".into()));
        }
        mesh.validate()
            .map_err(|e| EpError::Input(format!("mesh: {e}")))?;
        let n = mesh.n_nodes();
        for (r, m) in cfg.regions.iter().zip(&models) {
            ionic::check_dt(m.as_ref(), cfg.dt_ms)
                .map_err(|e| EpError::Input(format!("region {}: {e}", r.tag)))?;
        }
        // Node -> region index (the first listed region among the node's tets).
        let mut node_region = vec![usize::MAX; n];
        for (e, t) in mesh.tets.iter().enumerate() {
            let tag = mesh.regions[e];
            let ri = cfg.regions.iter().position(|r| r.tag == tag);
            let ri = match ri {
                Some(i) => i,
                None => {
                    region_of(&cfg.regions, tag)?;
                    unreachable!()
                }
            };
            for &a in t {
                let a = a as usize;
                node_region[a] = node_region[a].min(ri);
            }
        }
        // Group nodes by cell-model name (regions sharing a model share one group).
        let mut groups: Vec<CellGroup> = Vec::new();
        let mut v = vec![0.0; n];
        for (ri, m) in models.into_iter().enumerate() {
            let nodes: Vec<usize> = (0..n).filter(|&i| node_region[i] == ri).collect();
            if nodes.is_empty() {
                continue;
            }
            let y0 = m.initial_state();
            let mut states = Vec::with_capacity(nodes.len() * y0.len());
            for &i in &nodes {
                states.extend_from_slice(&y0);
                v[i] = y0[m.v_index()];
            }
            groups.push(CellGroup {
                model: m,
                nodes,
                states,
            });
        }
        if let Some(i) = node_region.iter().position(|&r| r == usize::MAX) {
            return Err(EpError::Input(format!(
                "node {i} belongs to no tetrahedron"
            )));
        }
        // Stimuli.
        let (lo, hi) = bounding_box(mesh);
        let mut stim_nodes = Vec::new();
        for (k, s) in cfg.stimuli.iter().enumerate() {
            if !(s.duration_ms > 0.0
                && s.start_ms.is_finite()
                && s.duration_ms.is_finite()
                && s.current.is_finite())
            {
                return Err(EpError::Input(format!(
                    "stimulus {k}: start {} ms, duration {} ms, current {} A/F; need finite values and duration > 0",
                    s.start_ms, s.duration_ms, s.current
                )));
            }
            if let StimShape::Nodes(v) = &s.shape
                && let Some(bad) = v.iter().find(|&&i| i >= n)
            {
                return Err(EpError::Input(format!(
                    "stimulus {k}: node {bad} outside the mesh ({n} nodes)"
                )));
            }
            let nodes = stimulus_nodes(mesh, &s.shape);
            if nodes.is_empty() {
                return Err(EpError::Input(format!(
                    "stimulus {k} ({:?}) contains no mesh node; the mesh spans {lo:?} to {hi:?} m",
                    s.shape
                )));
            }
            stim_nodes.push(nodes);
        }
        // Diffusion operator A = M + dt / (beta Cm) K, factored once.
        let geo = P1Geometry::new(mesh)
            .map_err(|e| EpError::Input(format!("mesh: tetrahedron {e} is degenerate")))?;
        let d = conductivity_tensors(mesh, &cfg.regions)?;
        let pattern = Pattern::new(n, &mesh.tets, 1);
        let k = stiffness(&pattern, &mesh.tets, &geo, |e| d[e]);
        let theta = cfg.dt_ms * 1e-3 / (cfg.beta * cfg.cm);
        let (mass_vals, lumped) = match cfg.mass {
            MassKind::Consistent => (
                mass_consistent(&pattern, &mesh.tets, &geo, |_| 1.0),
                Vec::new(),
            ),
            MassKind::Lumped => (Vec::new(), mass_lumped(n, &mesh.tets, &geo, |_| 1.0)),
        };
        let mut a: Vec<f64> = k.iter().map(|kv| theta * kv).collect();
        match cfg.mass {
            MassKind::Consistent => a.iter_mut().zip(&mass_vals).for_each(|(x, m)| *x += m),
            MassKind::Lumped => {
                for (i, m) in lumped.iter().enumerate() {
                    let s = pattern.find(i, i).expect("diagonal in pattern");
                    a[s] += m;
                }
            }
        }
        let (chol, a_vals, inv_diag) = match cfg.solver {
            DiffusionSolver::Cholesky => {
                let mut chol = Cholesky::new(&pattern)
                    .map_err(|e| EpError::Numerical(format!("diffusion matrix: {e}")))?;
                chol.factor(&a)
                    .map_err(|e| EpError::Numerical(format!("diffusion matrix: {e}")))?;
                (Some(chol), Vec::new(), Vec::new())
            }
            DiffusionSolver::Cg { rel_tol } => {
                if !(rel_tol > 0.0 && rel_tol < 1.0) {
                    return Err(EpError::Input(format!(
                        "CG tolerance {rel_tol}: allowed 0 < tol < 1"
                    )));
                }
                let d: Vec<f64> = (0..n)
                    .map(|i| 1.0 / a[pattern.find(i, i).expect("diagonal")])
                    .collect();
                (None, a, d)
            }
        };
        let n_stim = cfg.stimuli.len();
        Ok(Self {
            cfg,
            n_nodes: n,
            groups,
            stim_nodes,
            stim_now: vec![0.0; n],
            stim_active: vec![false; n_stim],
            pattern,
            mass_vals,
            mass_lumped: lumped,
            chol,
            a_vals,
            inv_diag,
            cg_iterations: 0,
            rhs: vec![0.0; n],
            lat: vec![f64::INFINITY; n],
            v_prev: v.clone(),
            v,
            t_ms: 0.0,
            timings: Timings::default(),
        })
    }

    /// Current time (ms).
    pub fn time_ms(&self) -> f64 {
        self.t_ms
    }

    /// The fixed time step (ms) the diffusion matrix was factored for.
    pub fn dt_ms(&self) -> f64 {
        self.cfg.dt_ms
    }

    /// Transmembrane voltage per node (mV).
    pub fn v(&self) -> &[f64] {
        &self.v
    }

    /// Local activation times (ms); `f64::INFINITY` where the node has not activated yet.
    pub fn activation_times(&self) -> &[f64] {
        &self.lat
    }

    /// Accumulated wall-clock and CPU time of the two halves of the splitting.
    pub fn timings(&self) -> Timings {
        self.timings
    }

    /// Total CG iterations so far (0 with the Cholesky solver).
    pub fn cg_iterations(&self) -> usize {
        self.cg_iterations
    }

    /// Nodes of stimulus `k`.
    pub fn stimulus_nodes(&self, k: usize) -> &[usize] {
        &self.stim_nodes[k]
    }

    /// Names of the cell models in use, with their node counts.
    pub fn cell_groups(&self) -> Vec<(String, usize)> {
        self.groups
            .iter()
            .map(|g| (g.model.name().to_string(), g.nodes.len()))
            .collect()
    }

    fn update_stimulus(&mut self) {
        let t = self.t_ms;
        let eps = 1e-9 * self.cfg.dt_ms;
        let active: Vec<bool> = self
            .cfg
            .stimuli
            .iter()
            .map(|s| t >= s.start_ms - eps && t < s.start_ms + s.duration_ms - eps)
            .collect();
        if active != self.stim_active {
            self.stim_now.iter_mut().for_each(|x| *x = 0.0);
            for (k, s) in self.cfg.stimuli.iter().enumerate() {
                if active[k] {
                    for &i in &self.stim_nodes[k] {
                        self.stim_now[i] += s.current;
                    }
                }
            }
            self.stim_active = active;
        }
    }

    /// One splitting step of length `dt_ms()`.
    pub fn step(&mut self) -> Result<(), EpError> {
        let dt = self.cfg.dt_ms;
        self.update_stimulus();
        let c0 = process_cpu_s();
        let t0 = Instant::now();
        // Reaction, in parallel over cells.
        let stim = &self.stim_now;
        let v = &mut self.v;
        for g in &mut self.groups {
            let ns = g.model.n_states();
            let vi = g.model.v_index();
            let model = g.model.as_ref();
            let per_task = 128;
            g.states
                .par_chunks_mut(ns * per_task)
                .zip(g.nodes.par_chunks(per_task))
                .for_each(|(chunk, nodes)| {
                    for (y, &i) in chunk.chunks_exact_mut(ns).zip(nodes) {
                        model.step(y, dt, stim[i]);
                    }
                });
            for (y, &i) in g.states.chunks_exact(ns).zip(&g.nodes) {
                v[i] = y[vi];
            }
        }
        let t1 = Instant::now();
        let c1 = process_cpu_s();
        // Diffusion: (M + theta K) V^{n+1} = M V*.
        match self.cfg.mass {
            MassKind::Consistent => self
                .pattern
                .mul_vec(&self.mass_vals, &self.v, &mut self.rhs),
            MassKind::Lumped => {
                for ((r, m), x) in self.rhs.iter_mut().zip(&self.mass_lumped).zip(&self.v) {
                    *r = m * x;
                }
            }
        }
        match (&self.chol, self.cfg.solver) {
            (Some(chol), _) => {
                chol.solve_in_place(&mut self.rhs)
                    .map_err(|e| EpError::Numerical(format!("diffusion solve: {e}")))?;
                std::mem::swap(&mut self.v, &mut self.rhs);
            }
            (None, DiffusionSolver::Cg { rel_tol }) => {
                let it = pcg(
                    &self.pattern,
                    &self.a_vals,
                    &self.inv_diag,
                    &self.rhs,
                    &mut self.v,
                    rel_tol,
                )?;
                self.cg_iterations += it;
            }
            (None, DiffusionSolver::Cholesky) => unreachable!("Cholesky solver without a factor"),
        }
        for g in &mut self.groups {
            let ns = g.model.n_states();
            let vi = g.model.v_index();
            for (y, &i) in g.states.chunks_exact_mut(ns).zip(&g.nodes) {
                y[vi] = self.v[i];
            }
        }
        let t2 = Instant::now();
        let c2 = process_cpu_s();
        self.timings.reaction_cpu_s += c1 - c0;
        self.timings.diffusion_cpu_s += c2 - c1;
        // Activation times: the first upward crossing of V after the step, linearly interpolated
        // in time against V after the previous step.
        let thr = self.cfg.lat_threshold_mv;
        let t = self.t_ms;
        for i in 0..self.n_nodes {
            let a = self.v_prev[i];
            let b = self.v[i];
            if !b.is_finite() {
                return Err(EpError::Numerical(format!(
                    "V_m at node {i} became {b} at t = {} ms (dt = {dt} ms too large for this mesh/model?)",
                    t + dt
                )));
            }
            if self.lat[i].is_infinite() && b >= thr && a < thr {
                self.lat[i] = t + dt * (thr - a) / (b - a);
            }
        }
        self.v_prev.copy_from_slice(&self.v);
        self.t_ms += dt;
        self.timings.reaction_s += (t1 - t0).as_secs_f64();
        self.timings.diffusion_s += (t2 - t1).as_secs_f64();
        self.timings.steps += 1;
        Ok(())
    }
}

/// Jacobi-preconditioned CG for A x = b (A on `pattern`, full symmetric storage), x holding the
/// initial guess; returns the iteration count.
fn pcg(
    pattern: &Pattern,
    a: &[f64],
    inv_diag: &[f64],
    b: &[f64],
    x: &mut [f64],
    rel_tol: f64,
) -> Result<usize, EpError> {
    let n = b.len();
    let cp = pattern.symbolic.col_ptr();
    let ri = pattern.symbolic.row_idx();
    // Symmetric: column i holds row i, so y_i = sum_k a_k x_{ri[k]} over column i (parallel rows).
    let spmv = |x: &[f64], y: &mut [f64]| {
        y.par_iter_mut().enumerate().for_each(|(i, yi)| {
            let mut s = 0.0;
            for k in cp[i]..cp[i + 1] {
                s += a[k] * x[ri[k]];
            }
            *yi = s;
        });
    };
    let dotp = |u: &[f64], v: &[f64]| -> f64 { u.par_iter().zip(v).map(|(p, q)| p * q).sum() };
    let mut r = vec![0.0; n];
    spmv(x, &mut r);
    r.par_iter_mut().zip(b).for_each(|(ri, bi)| *ri = bi - *ri);
    let bnorm = dotp(b, b).sqrt().max(1e-300);
    let mut z: Vec<f64> = r.iter().zip(inv_diag).map(|(p, d)| p * d).collect();
    let mut p = z.clone();
    let mut rz = dotp(&r, &z);
    let mut q = vec![0.0; n];
    for it in 0..1000 {
        if dotp(&r, &r).sqrt() <= rel_tol * bnorm {
            return Ok(it);
        }
        spmv(&p, &mut q);
        let alpha = rz / dotp(&p, &q);
        x.par_iter_mut()
            .zip(&p)
            .for_each(|(xi, pi)| *xi += alpha * pi);
        r.par_iter_mut()
            .zip(&q)
            .for_each(|(ri, qi)| *ri -= alpha * qi);
        z.par_iter_mut()
            .zip(&r)
            .zip(inv_diag)
            .for_each(|((zi, ri), d)| *zi = ri * d);
        let rz_new = dotp(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        p.par_iter_mut()
            .zip(&z)
            .for_each(|(pi, zi)| *pi = zi + beta * *pi);
    }
    Err(EpError::Numerical(
        "diffusion CG did not converge in 1000 iterations".into(),
    ))
}

impl Monodomain {
    /// Step until `t_ms() >= t_end_ms` (to half a step).
    pub fn advance_to(&mut self, t_end_ms: f64) -> Result<(), EpError> {
        while self.t_ms + 0.5 * self.cfg.dt_ms <= t_end_ms {
            self.step()?;
        }
        Ok(())
    }

    /// A copy of everything that evolves (time, cell states, V, activation times).
    pub fn save_state(&self) -> MonodomainState {
        MonodomainState {
            t_ms: self.t_ms,
            cell_states: self.groups.iter().map(|g| g.states.clone()).collect(),
            v: self.v_prev.clone(),
            lat: self.lat.clone(),
        }
    }

    /// Go back to a state saved from this solver.
    pub fn restore_state(&mut self, s: &MonodomainState) -> Result<(), EpError> {
        let ok = s.cell_states.len() == self.groups.len()
            && s.cell_states
                .iter()
                .zip(&self.groups)
                .all(|(a, g)| a.len() == g.states.len())
            && s.v.len() == self.n_nodes
            && s.lat.len() == self.n_nodes;
        if !ok {
            return Err(EpError::Input(
                "restore_state: the state was saved from a different mesh or configuration".into(),
            ));
        }
        self.t_ms = s.t_ms;
        for (g, a) in self.groups.iter_mut().zip(&s.cell_states) {
            g.states.copy_from_slice(a);
        }
        self.v.copy_from_slice(&s.v);
        self.v_prev.copy_from_slice(&s.v);
        self.lat.copy_from_slice(&s.lat);
        self.stim_active.iter_mut().for_each(|a| *a = false);
        self.stim_now.iter_mut().for_each(|x| *x = 0.0);
        Ok(())
    }
}

impl Monodomain {
    /// Overwrite V_m on every node (mV), e.g. an initial condition; cell states keep their other
    /// variables.
    pub fn set_v(&mut self, v: &[f64]) -> Result<(), EpError> {
        if v.len() != self.n_nodes || v.iter().any(|x| !x.is_finite()) {
            return Err(EpError::Input(format!(
                "set_v: need {} finite values, got {}",
                self.n_nodes,
                v.len()
            )));
        }
        self.v.copy_from_slice(v);
        self.v_prev.copy_from_slice(v);
        for g in &mut self.groups {
            let ns = g.model.n_states();
            let vi = g.model.v_index();
            for (y, &i) in g.states.chunks_exact_mut(ns).zip(&g.nodes) {
                y[vi] = v[i];
            }
        }
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use fem::generate::{HexSplit, box_mesh};

    /// A membrane without ionic current (dV/dt = -i_stim): isolates the diffusion step.
    pub(crate) struct Passive;
    impl IonicModel for Passive {
        fn name(&self) -> &str {
            "passive"
        }
        fn n_states(&self) -> usize {
            1
        }
        fn v_index(&self) -> usize {
            0
        }
        fn state_names(&self) -> &[&'static str] {
            &["V"]
        }
        fn initial_state(&self) -> Vec<f64> {
            vec![0.0]
        }
        fn default_stimulus(&self) -> (f64, f64) {
            (0.0, 0.0)
        }
        fn max_dt(&self) -> f64 {
            1.0
        }
        fn step(&self, state: &mut [f64], dt: f64, i_stim: f64) {
            state[0] -= dt * i_stim;
        }
        fn i_ion(&self, _state: &[f64]) -> f64 {
            0.0
        }
        fn derivatives(&self, _state: &[f64], i_stim: f64, dy: &mut [f64]) {
            dy[0] = -i_stim;
        }
        fn rush_larsen_states(&self) -> &[bool] {
            &[false]
        }
        fn rates(&self, _state: &[f64], i_stim: f64, dy: &mut [f64], b: &mut [f64]) {
            dy[0] = -i_stim;
            b[0] = 0.0;
        }
    }

    fn region(tag: i32, sigma: Sigma, model: &str) -> RegionEp {
        RegionEp {
            tag,
            sigma,
            cell_model: model.into(),
        }
    }

    fn cfg(
        regions: Vec<RegionEp>,
        stimuli: Vec<Stimulus>,
        dt: f64,
        mass: MassKind,
    ) -> MonodomainConfig {
        MonodomainConfig {
            beta: 140_000.0,
            cm: 0.01,
            dt_ms: dt,
            regions,
            stimuli,
            lat_threshold_mv: -20.0,
            mass,
            solver: DiffusionSolver::Cholesky,
        }
    }

    /// Goal: the diffusion half alone. V = cos(pi x / L) on a bar decays as exp(-D (pi/L)^2 t),
    /// D = sigma / (beta Cm) (analytic solution of the heat equation with Neumann ends).
    #[test]
    fn cosine_mode_decays_at_the_analytic_rate() {
        let l = 0.005;
        let mesh = box_mesh([40, 1, 1], [l, 0.000125, 0.000125], HexSplit::Six);
        for mass in [MassKind::Consistent, MassKind::Lumped] {
            let c = cfg(
                vec![region(1, [0.1334177; 3], "passive")],
                vec![],
                0.05,
                mass,
            );
            let mut m = Monodomain::with_models(&mesh, c, vec![Box::new(Passive)]).unwrap();
            let v0: Vec<f64> = mesh
                .nodes
                .iter()
                .map(|x| (std::f64::consts::PI * x[0] / l).cos())
                .collect();
            m.set_v(&v0).unwrap();
            m.advance_to(20.0).unwrap();
            let d = 0.1334177 / 1400.0;
            let k = std::f64::consts::PI / l;
            let decay = (-d * k * k * 0.020).exp();
            let mut max_err: f64 = 0.0;
            for (i, x) in v0.iter().enumerate() {
                max_err = max_err.max((m.v()[i] - decay * x).abs());
            }
            // Backward Euler (D k^2 dt / 2 = 0.1%) and P1 ((kh)^2/12 = 0.05%) errors.
            assert!(
                max_err < 5e-3 * decay,
                "{mass:?}: max error {max_err}, amplitude {decay}"
            );
        }
    }

    fn stim_x0(current: f64) -> Stimulus {
        Stimulus {
            shape: StimShape::Box {
                min: [0.0, 0.0, 0.0],
                max: [0.0005, 0.01, 0.01],
            },
            start_ms: 0.0,
            duration_ms: 2.0,
            current,
        }
    }

    /// Goal: a wall of scar (1e-12 S/m, tab:EPParameter) across a TP06 slab stops the wave;
    /// without the wall the same wave reaches the far end.
    #[test]
    fn scar_wall_blocks_conduction_tp06() {
        let mut mesh = box_mesh([20, 4, 1], [0.010, 0.002, 0.0005], HexSplit::Six);
        fem::generate::uniform_fibres(&mut mesh, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
        let c = |regions| cfg(regions, vec![stim_x0(-35.714)], 0.05, MassKind::Consistent);
        let healthy = [0.1334177, 0.0176062, 0.0176062];
        let mut control = Monodomain::new(&mesh, c(vec![region(1, healthy, "tp06-epi")])).unwrap();
        control.advance_to(40.0).unwrap();
        assert!(control.activation_times().iter().all(|t| t.is_finite()));
        for (e, t) in mesh.tets.iter().enumerate() {
            let cx: f64 = t.iter().map(|&i| mesh.nodes[i as usize][0]).sum::<f64>() / 4.0;
            if (0.005..0.0055).contains(&cx) {
                mesh.regions[e] = 2;
            }
        }
        let regions = vec![
            region(1, healthy, "tp06-epi"),
            region(2, paper::SCAR, "tp06-epi"),
        ];
        let mut m = Monodomain::new(&mesh, c(regions)).unwrap();
        m.advance_to(40.0).unwrap();
        for (i, x) in mesh.nodes.iter().enumerate() {
            let t = m.activation_times()[i];
            if x[0] < 0.0049 {
                assert!(t.is_finite(), "node {i} at {x:?} not activated");
            }
            if x[0] > 0.0051 {
                assert!(
                    t.is_infinite(),
                    "node {i} at {x:?} activated at {t} ms behind the scar"
                );
            }
        }
    }

    /// Goal: save_state / restore_state reproduce a run bitwise (the FMU's rollback).
    #[test]
    fn restore_reproduces_the_run() {
        let mut mesh = box_mesh([6, 2, 1], [0.003, 0.001, 0.0005], HexSplit::Six);
        fem::generate::uniform_fibres(&mut mesh, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
        let c = cfg(
            vec![region(1, [0.13, 0.02, 0.02], "tp06-epi")],
            vec![stim_x0(-35.714)],
            0.05,
            MassKind::Consistent,
        );
        let mut m = Monodomain::new(&mesh, c).unwrap();
        m.advance_to(1.0).unwrap();
        let s = m.save_state();
        m.advance_to(5.0).unwrap();
        let v1 = m.v().to_vec();
        let lat1 = m.activation_times().to_vec();
        m.restore_state(&s).unwrap();
        assert_eq!(m.time_ms(), s.t_ms);
        m.advance_to(5.0).unwrap();
        assert_eq!(m.v(), &v1[..]);
        assert_eq!(m.activation_times(), &lat1[..]);
    }

    /// Goal: region-wise cell models; a node on the interface takes the model of the region
    /// listed first (here: x <= 1 mm courtemanche, the rest tp06-epi; interface nodes at x = 1 mm).
    #[test]
    fn regions_select_cell_models() {
        let mut mesh = box_mesh([4, 1, 1], [0.002, 0.0005, 0.0005], HexSplit::Six);
        for (e, t) in mesh.tets.iter().enumerate() {
            let cx: f64 = t.iter().map(|&i| mesh.nodes[i as usize][0]).sum::<f64>() / 4.0;
            mesh.regions[e] = if cx < 0.001 { 2 } else { 1 };
        }
        let regions = vec![
            region(2, [0.1; 3], "courtemanche"),
            region(1, [0.1; 3], "tp06-epi"),
        ];
        let m = Monodomain::new(&mesh, cfg(regions, vec![], 0.02, MassKind::Consistent)).unwrap();
        // 5 node planes of 4 nodes: x = 0, 0.5, 1.0 mm -> courtemanche (12), x = 1.5, 2 mm -> tp06 (8).
        let g = m.cell_groups();
        assert_eq!(
            g,
            vec![
                ("courtemanche".to_string(), 12),
                ("tp06-epi".to_string(), 8)
            ]
        );
        // Each node starts at its own model's resting potential.
        let v_crn = ionic::model_by_name("courtemanche")
            .unwrap()
            .initial_state();
        let v_tp = ionic::model_by_name("tp06-epi").unwrap().initial_state();
        let crn = ionic::model_by_name("courtemanche").unwrap();
        let tp = ionic::model_by_name("tp06-epi").unwrap();
        for (i, x) in mesh.nodes.iter().enumerate() {
            let want = if x[0] <= 0.001 + 1e-12 {
                v_crn[crn.v_index()]
            } else {
                v_tp[tp.v_index()]
            };
            assert_eq!(m.v()[i], want, "node {i} at {x:?}");
        }
    }

    /// Goal: bad input gives errors that name the problem and the allowed range.
    #[test]
    fn bad_input_is_reported() {
        let mesh = box_mesh([4, 2, 1], [0.002, 0.001, 0.0005], HexSplit::Six);
        let ok = || vec![region(1, [0.13, 0.02, 0.02], "tp06-epi")];
        let err = |c: MonodomainConfig| {
            Monodomain::new(&mesh, c)
                .err()
                .expect("an error")
                .to_string()
        };
        let e = err(cfg(ok(), vec![stim_x0(-35.0)], 0.5, MassKind::Consistent));
        assert!(e.contains("max_dt") && e.contains("0.5"), "{e}");
        let e = err(cfg(
            vec![region(1, [0.13; 3], "tp07")],
            vec![],
            0.05,
            MassKind::Consistent,
        ));
        assert!(e.contains("tp07") && e.contains("tp06-epi"), "{e}");
        let far = Stimulus {
            shape: StimShape::Sphere {
                center: [1.0, 1.0, 1.0],
                radius: 1e-4,
            },
            ..stim_x0(-35.0)
        };
        let e = err(cfg(ok(), vec![far], 0.05, MassKind::Consistent));
        assert!(e.contains("contains no mesh node"), "{e}");
        let e = err(cfg(
            vec![region(7, [0.13; 3], "tp06-epi")],
            vec![],
            0.05,
            MassKind::Consistent,
        ));
        assert!(e.contains("region tag 1") && e.contains("[7]"), "{e}");
        let e = err(cfg(
            vec![region(1, [0.13, 0.0, 0.02], "tp06-epi")],
            vec![],
            0.05,
            MassKind::Consistent,
        ));
        assert!(e.contains("> 0"), "{e}");
        let nodes = Stimulus {
            shape: StimShape::Nodes(vec![100_000]),
            ..stim_x0(-35.0)
        };
        let e = err(cfg(ok(), vec![nodes], 0.05, MassKind::Consistent));
        assert!(e.contains("outside the mesh"), "{e}");
    }
}

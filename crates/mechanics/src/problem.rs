//! Total Lagrangian finite-strain mechanics on linear tetrahedra (paper eq:linearMomentum,
//! eq:discreteMechanics): residual R(u) = f_int(u) + f_dyn - f_ext(u) and its exact tangent,
//! assembled in parallel into a faer matrix whose LU symbolic factorization is computed once.
//!
//! Element (P1): F = I + sum_a u_a (x) grad N_a, C = F^T F, S from the law plus active stress,
//! f_a = |T| F S grad N_a, K_ab = |T| [ (grad N_a . S grad N_b) I + B_a^T dS/dE B_b ] with
//! dE = sym(F^T dF).
//!
//! Formulations ([`Formulation`]):
//! * `P1`: the paper's default (its limitation 3: locks for nearly incompressible laws).
//! * `AveragedNodalPressure`: the volumetric energy is moved from the elements to the nodes
//!   (Bonet & Burton 1998): W_vol = sum_a V_a U(v_a / V_a) with V_a, v_a the reference and current
//!   volumes of the node's patch (a quarter of each adjacent tet of the same material). One
//!   volumetric constraint per node instead of per tet removes the locking; the tangent is exact
//!   (and wider: nodes that share a patch couple). A node has one pressure unknown, so one patch:
//!   at a node where materials (laws) meet, the patch is that of the material with the largest
//!   volume there, and each other tet keeps its quarter of the volumetric energy on its own J,
//!   (V_e / 4) U_e(J_e) per such corner (P1 at that corner), so that no patch mixes two laws.
//!
//! Time integration: Newmark (eq:UpdateDisplacement..eq:UpdateAcceleration, beta 0.3, gamma 0.6)
//! with Rayleigh damping D = alpha1 M + alpha2 K (alpha1 = 500 1/s, alpha2 = 0.005 s), K the
//! internal-force tangent at the start of the step (so the step's residual has an exact tangent).

use crate::active::{ActiveForm, ActiveParams, Tension, active_stress6};
use crate::laws::{Hyperelastic, Law, Volumetric};
use crate::linear::TangentSolver;
use crate::surface::{Cavity, V3, area_vector, pos};
use crate::tensor::{M3, T6, VOIGT, tet_deformation_gradient};
use fem::TetMesh;
use fem::pattern::Pattern;
use nalgebra::{SMatrix, SVector, Vector3};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// A region's material: law and mass density rho0 (tab:PassiveMech: 1082 kg/m^3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    pub law: Law,
    pub density: f64,
    /// eq:Sa parameters for this region (None: passive).
    pub active: Option<ActiveParams>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Formulation {
    P1,
    AveragedNodalPressure,
}

/// Newmark and Rayleigh parameters (paper: beta 0.3, gamma 0.6, alpha1 500 1/s, alpha2 0.005 s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dynamics {
    pub beta: f64,
    pub gamma: f64,
    pub alpha1: f64,
    pub alpha2: f64,
}

impl Default for Dynamics {
    fn default() -> Self {
        Self {
            beta: 0.3,
            gamma: 0.6,
            alpha1: 500.0,
            alpha2: 0.005,
        }
    }
}

/// Pericardial springs (eq:boundcond): nodes of boundary `tag` are pulled towards their projection
/// on the fixed triangulated surface `target` along the current node normal, with traction
/// k_epi g(d) in the direction of the projected point; g(d) = d^2 / (2 d_t) for d < d_t,
/// d - d_t / 2 up to d_max, 0 beyond (paper values: k_epi 10 MPa/m, d_t 0.1 mm, d_max 8 mm).
#[derive(Debug, Clone)]
pub struct Springs {
    pub tag: i32,
    pub target: Vec<[[f64; 3]; 3]>,
    pub k: f64,
    pub d_t: f64,
    pub d_max: f64,
}

impl Springs {
    /// g(d) and g'(d) of the paper's gap function.
    pub fn gap(&self, d: f64) -> (f64, f64) {
        if d > self.d_max {
            (0.0, 0.0)
        } else if d < self.d_t {
            (d * d / (2.0 * self.d_t), d / self.d_t)
        } else {
            (d - 0.5 * self.d_t, 1.0)
        }
    }
}

/// Boundary conditions.
#[derive(Debug, Clone, Default)]
pub struct Bcs {
    /// Zero-displacement sets: (boundary tag, constrained components x, y, z).
    pub dirichlet: Vec<(i32, [bool; 3])>,
    /// Pressure surfaces (each a set of boundary tags); `Loads::pressures[k]` acts on surface k, which
    /// is also the k-th cavity for volumes.
    pub pressure_surfaces: Vec<Vec<i32>>,
    pub springs: Option<Springs>,
}

/// An extra energy term assembled with the elements (e.g. the four-chamber heart's
/// epicardium-pericardium contact in `crates/heart`): it adds its gradient to the residual and its
/// Hessian to the tangent at x = x0 + u, and names the node groups it couples so that the
/// sparsity pattern holds them ([`MechanicsProblem::set_extra_term`]). Like the springs, it is left
/// out of the Rayleigh stiffness.
pub trait ExtraTerm: Send + Sync + std::fmt::Debug {
    /// Node groups whose dofs the term couples (each group fully).
    fn groups(&self) -> Vec<Vec<u32>>;
    /// Add dE/du to `r` (`blk` dofs per node, displacement first) and, if given, d2E/du2 to the
    /// tangent values `kv` on `pattern` (use [`Pattern::node_block`]).
    fn add(
        &self,
        x0: &[[f64; 3]],
        u: &[f64],
        r: &mut [f64],
        kv: Option<&mut [f64]>,
        pattern: &Pattern,
        blk: usize,
    );
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NewtonOptions {
    pub max_iter: usize,
    /// converged when |R| <= rtol * max(|R_0|, |f_ext|) + atol
    pub rtol: f64,
    pub atol: f64,
    /// halvings of the Newton step before giving up on an iteration
    pub max_halvings: usize,
    /// smallest load increment fraction in load stepping
    pub min_increment: f64,
    /// Modified-Newton first iteration: solve the first correction with the factorization still
    /// held from the previous Newton solve (no assembly-to-factor cost) and keep it only if it
    /// lowers the residual; otherwise (or if none is held) factor as usual. Later iterations are
    /// always full Newton, so the converged answer is the same; only the cost and the iteration
    /// count change. Useful for coupling iterations that re-solve nearby states.
    pub reuse_first_factorization: bool,
    /// Inexact Newton for non-symmetric tangents (follower pressure on a surface with free
    /// edges): factor the symmetric part (K + K^T)/2 by LDL^T instead of K by the (3-5x slower)
    /// general LU. Convergence is checked on the true residual, so the answer is the same; the
    /// rate drops from quadratic to linear (factor |K_skew| / |K_sym|-ish per iteration).
    pub symmetrize_tangent: bool,
    /// Exact Newton steps for non-symmetric tangents without the general LU: factor the
    /// symmetric part (K + K^T)/2 by LDL^T and use it to precondition GMRES on the true K
    /// (a few products reach the Newton step; quadratic rate kept). Falls back to the LU when
    /// GMRES stalls. Takes precedence over `symmetrize_tangent`.
    pub krylov: bool,
    /// Lagged factorization: solve the Newton system by GMRES on the current tangent
    /// preconditioned by the factorization still held (of an earlier iterate, load step or
    /// time step), and factor anew only when GMRES needs more than this many products. 0: factor
    /// every iteration. The steps are exact Newton steps either way (to the linear tolerance).
    pub lagged_krylov_max: usize,
    /// Backtracking line search on |R| (Armijo, quadratic interpolation; at most `max_halvings`
    /// trials). When no trial lowers |R| the full step is taken anyway (non-monotone: with a stiff
    /// volumetric penalty a good step may raise |R| first), unless it inverts an element.
    pub line_search: bool,
    /// Load stepping: an increment converged in at most this many iterations doubles the next
    /// one (no upper bound but the remaining load).
    pub grow_below: usize,
    /// Quasi-static solves: an iterate with |R| above this multiple of the first residual ends
    /// the Newton solve as diverged (PETSc SNES's dtol, default 1e4 there too), so that the load
    /// stepping cuts the increment at once instead of after `max_iter` iterations.
    pub divergence_tol: f64,
}

impl Default for NewtonOptions {
    fn default() -> Self {
        Self {
            max_iter: 30,
            rtol: 1e-9,
            atol: 1e-14,
            max_halvings: 8,
            min_increment: 1.0 / 1024.0,
            reuse_first_factorization: false,
            symmetrize_tangent: false,
            krylov: true,
            lagged_krylov_max: 0,
            line_search: false,
            grow_below: 8,
            divergence_tol: 1e4,
        }
    }
}

/// Everything needed to build a problem.
#[derive(Debug, Clone)]
pub struct ProblemConfig {
    pub formulation: Formulation,
    /// region tag -> material
    pub materials: BTreeMap<i32, Material>,
    pub bcs: Bcs,
    pub active_form: ActiveForm,
    pub dynamics: Dynamics,
    pub newton: NewtonOptions,
}

/// External loads at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Loads {
    /// Pa, one per pressure surface
    pub pressures: Vec<f64>,
    pub activation: Activation,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Activation {
    None,
    /// the same prescribed tension (Pa) in every active region
    Constant(f64),
    /// eq:Sa at time t with the per-tet activation times set by `set_activation_times`
    Time(f64),
}

/// The solver state (what `save_state` / `restore_state` carry).
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    pub u: Vec<f64>,
    pub v: Vec<f64>,
    pub a: Vec<f64>,
    pub t: f64,
    pub loads: Loads,
}

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("configuration: {0}")]
    Config(String),
    #[error("mesh: {0}")]
    Mesh(#[from] fem::MeshError),
    #[error("element {element} inverted (J = {j:e})")]
    Inverted { element: usize, j: f64 },
    #[error(
        "Newton did not converge in {iters} iterations (|R| = {residual:e}, history {history:?})"
    )]
    NotConverged {
        iters: usize,
        residual: f64,
        history: Vec<f64>,
    },
    #[error("load stepping stalled: increment below {0}")]
    Stalled(f64),
    #[error("linear solver: {0}")]
    Solver(#[from] fem::solver::SolverError),
    #[error("non-finite residual")]
    NonFinite,
}

/// Convergence record of one Newton solve.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Report {
    /// |R| before each iteration's solve and after the last update
    pub residuals: Vec<f64>,
    /// the residual history of each Newton solve (load step or time step)
    pub histories: Vec<Vec<f64>>,
    pub iterations: usize,
    pub halvings: usize,
    pub load_steps: usize,
    /// why load increments were cut back
    pub cutbacks: Vec<String>,
    pub assembly_s: f64,
    pub factor_s: f64,
    /// first iterations solved with a held factorization (`reuse_first_factorization`)
    pub reused_factorizations: usize,
    /// numeric factorizations (LDL^T or LU)
    pub factorizations: usize,
    /// GMRES products (`krylov`, `lagged_krylov_max`)
    pub krylov_iterations: usize,
    /// Newton steps solved by GMRES with a factorization of an earlier tangent
    pub lagged_solves: usize,
    /// Newton iterations of solves that failed (not in `iterations`)
    pub failed_iterations: usize,
}

/// Nodal data of the averaged nodal pressure formulation: reference nodal volume V_a (a quarter of
/// each adjacent tet of the node's material) and the nodal volumetric law (that material's), the
/// weight of each tet corner in its node's patch (1 in, 0 out) and per tet the fraction of its
/// volumetric energy kept on its own J (the corners left out / 4; 0 inside one material).
struct Anp {
    node_vref: Vec<f64>,
    node_law: Vec<Volumetric>,
    corner: Vec<[f64; 4]>,
    elem_frac: Vec<f64>,
}

/// Newmark terms of a dynamic step.
struct DynTerms<'a> {
    c_m: f64,
    c_k: f64,
    /// M (a + alpha1 v) + alpha2 K0 v as a function of u: precomputed affine pieces
    a_of_u: (&'a [f64], f64), // a = c0 (u - pred_a)
    v_of_u: (&'a [f64], f64),
}

pub struct MechanicsProblem {
    pub mesh: TetMesh,
    grads: Vec<[[f64; 3]; 4]>,
    vols: Vec<f64>,
    frames: Vec<M3>,
    /// material index per tet
    mat: Vec<usize>,
    materials: Vec<Material>,
    cfg: ProblemConfig,
    pattern: Pattern,
    /// dofs per node in the linear system: 3 (P1) or 4 (ANP: u plus a scaled nodal pressure)
    blk: usize,
    /// the linear solves of Newton (LDL^T, symmetric part + GMRES, LU), holding a factorization
    lin: TangentSolver,
    fixed: Vec<bool>,
    surfaces: Vec<Cavity>,
    spring_nodes: Vec<(u32, f64)>,
    anp: Option<Anp>,
    activation_times: Vec<f64>,
    mass: Option<Vec<f64>>,
    state: State,
    last_tangent: Option<Vec<f64>>,
    /// a factorization is held and belongs to the current state's last Newton solve (the tangent
    /// at the iterate before the converged one)
    factor_current: bool,
    /// starting displacement for the next Newton solve (consumed by it)
    guess: Option<Vec<f64>>,
    extra: Option<std::sync::Arc<dyn ExtraTerm>>,
}

type K12 = SMatrix<f64, 12, 12>;

impl MechanicsProblem {
    pub fn new(mesh: TetMesh, cfg: ProblemConfig) -> Result<Self, Error> {
        mesh.validate()?;
        let geo = fem::p1::P1Geometry::new(&mesh)
            .map_err(|e| Error::Config(format!("degenerate tet {e}")))?;
        let mut materials = Vec::new();
        let mut index = BTreeMap::new();
        for (tag, m) in &cfg.materials {
            index.insert(*tag, materials.len());
            materials.push(*m);
        }
        let mat: Vec<usize> = mesh
            .regions
            .iter()
            .map(|r| {
                index.get(r).copied().ok_or_else(|| {
                    Error::Config(format!(
                        "region tag {r} has no material (configured: {:?})",
                        cfg.materials.keys()
                    ))
                })
            })
            .collect::<Result<_, _>>()?;
        let frames = match &mesh.fibres {
            Some(fr) => (0..mesh.n_tets())
                .map(|e| M3::from_columns(&[fr.f0[e].into(), fr.s0[e].into(), fr.n0[e].into()]))
                .collect(),
            None => vec![M3::identity(); mesh.n_tets()],
        };
        let n = mesh.n_nodes();
        let blk = if cfg.formulation == Formulation::AveragedNodalPressure {
            4
        } else {
            3
        };
        let mut fixed = vec![false; blk * n];
        for (tag, comps) in &cfg.bcs.dirichlet {
            for a in mesh.boundary_nodes(*tag)? {
                for k in 0..3 {
                    if comps[k] {
                        fixed[blk * a as usize + k] = true;
                    }
                }
            }
        }
        let mut surfaces = Vec::new();
        for tags in &cfg.bcs.pressure_surfaces {
            let mut tris = Vec::new();
            for t in tags {
                tris.extend(mesh.boundary_triangles(*t)?);
            }
            surfaces.push(Cavity::new(tris));
        }
        let mut spring_nodes = Vec::new();
        if let Some(s) = &cfg.bcs.springs {
            let mut area = BTreeMap::new();
            for t in mesh.boundary_triangles(s.tag)? {
                let x = t.map(|a| V3::from(mesh.nodes[a as usize]));
                let ar = (x[1] - x[0]).cross(&(x[2] - x[0])).norm() / 6.0;
                for a in t {
                    *area.entry(a).or_insert(0.0) += ar;
                }
            }
            spring_nodes = area.into_iter().collect();
        }
        let anp = if cfg.formulation == Formulation::AveragedNodalPressure {
            Some(Self::build_anp(&mesh, &mat, &materials, &geo.volumes, 0.0)?)
        } else {
            None
        };
        let surface_groups = Self::surface_groups(&mesh, &surfaces);
        let pattern = Pattern::with_groups(n, &mesh.tets, blk, &surface_groups);
        let lin = TangentSolver::new(&pattern)?;
        let state = State {
            u: vec![0.0; 3 * n],
            v: vec![0.0; 3 * n],
            a: vec![0.0; 3 * n],
            t: 0.0,
            loads: Loads {
                pressures: vec![0.0; surfaces.len()],
                activation: Activation::None,
            },
        };
        Ok(Self {
            activation_times: vec![f64::INFINITY; mesh.n_tets()],
            grads: geo.grads,
            vols: geo.volumes,
            frames,
            mat,
            materials,
            cfg,
            pattern,
            blk,
            lin,
            fixed,
            surfaces,
            spring_nodes,
            anp,
            mass: None,
            state,
            last_tangent: None,
            factor_current: false,
            guess: None,
            extra: None,
            mesh,
        })
    }

    fn build_anp(
        mesh: &TetMesh,
        mat: &[usize],
        materials: &[Material],
        vols: &[f64],
        theta: f64,
    ) -> Result<Anp, Error> {
        let n = mesh.n_nodes();
        let w_in = 1.0 - theta;
        // one patch per node and law: materials with equal laws (e.g. the chambers' myocardium)
        // share a patch, different laws (myocardium and valve, apical and basal pericardium) not
        let mut laws: Vec<Law> = Vec::new();
        let group: Vec<usize> = materials
            .iter()
            .map(|m| match laws.iter().position(|l| *l == m.law) {
                Some(g) => g,
                None => {
                    laws.push(m.law);
                    laws.len() - 1
                }
            })
            .collect();
        // the node's material: the law with the largest adjacent volume (first one on a tie)
        let mut vol_by_group: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
        for (e, t) in mesh.tets.iter().enumerate() {
            let g = group[mat[e]];
            for &a in t {
                let list = &mut vol_by_group[a as usize];
                match list.iter_mut().find(|(h, _)| *h == g) {
                    Some(x) => x.1 += vols[e],
                    None => list.push((g, vols[e])),
                }
            }
        }
        let node_group: Vec<usize> = vol_by_group
            .iter()
            .map(|list| {
                let mut best: Option<(usize, f64)> = None;
                for &(g, v) in list {
                    if best.is_none_or(|b| v > b.1) {
                        best = Some((g, v));
                    }
                }
                best.map_or(usize::MAX, |b| b.0)
            })
            .collect();
        let mut node_vref = vec![0.0; n];
        let mut kap = vec![0.0; n];
        let mut law: Vec<Option<Volumetric>> = vec![None; n];
        let mut corner = vec![[1.0; 4]; mesh.n_tets()];
        let mut elem_frac = vec![0.0; mesh.n_tets()];
        for (e, t) in mesh.tets.iter().enumerate() {
            let vl = materials[mat[e]].law.volumetric().ok_or_else(|| {
                Error::Config("averaged nodal pressure needs a volumetric term in every law".into())
            })?;
            for (k, &a) in t.iter().enumerate() {
                let a = a as usize;
                if node_group[a] != group[mat[e]] {
                    corner[e][k] = 0.0;
                    elem_frac[e] += 0.25;
                    continue;
                }
                node_vref[a] += vols[e] / 4.0 * w_in;
                kap[a] += vols[e] / 4.0 * w_in * vl.kappa();
                law[a].get_or_insert(vl);
                corner[e][k] = w_in;
                elem_frac[e] += theta / 4.0;
            }
        }
        let node_law = (0..n)
            .map(|a| match law[a] {
                Some(Volumetric::LogSquared { .. }) => Volumetric::LogSquared {
                    kappa: kap[a] / node_vref[a],
                },
                Some(Volumetric::Quadratic { .. }) => Volumetric::Quadratic {
                    kappa: kap[a] / node_vref[a],
                },
                None => Volumetric::Quadratic { kappa: 0.0 },
            })
            .collect();
        Ok(Anp {
            node_vref,
            node_law,
            corner,
            elem_frac,
        })
    }

    /// Stabilized ANP: a fraction `theta` in [0, 1) of every tet's volumetric energy stays on the
    /// tet's own J (P1), the rest goes to the nodal patches, W_vol = sum_a (1 - theta) V_a
    /// U(J_a) + sum_e theta V_e U(J_e) (+ the corners outside their node's patch). theta = 0 (the
    /// default) is plain ANP; theta > 0 gives each tet a volumetric stiffness theta kappa against
    /// the volume modes that the nodal constraints leave free (one constraint per node, about
    /// five tets per node), at the price of P1 locking with a bulk modulus theta kappa.
    pub fn set_anp_stabilization(&mut self, theta: f64) -> Result<(), Error> {
        if self.anp.is_none() {
            return Err(Error::Config(
                "ANP stabilization needs the averaged nodal pressure formulation".into(),
            ));
        }
        if !(0.0..1.0).contains(&theta) {
            return Err(Error::Config(format!(
                "ANP stabilization {theta}: must be in [0, 1)"
            )));
        }
        self.anp = Some(Self::build_anp(
            &self.mesh,
            &self.mat,
            &self.materials,
            &self.vols,
            theta,
        )?);
        Ok(())
    }

    /// Per-material patches of the ANP formulation: (tets with corners outside their node's
    /// patch, such corners, nodes where two or more laws meet); (0, 0, 0) without ANP.
    pub fn anp_split_corners(&self) -> (usize, usize, usize) {
        let Some(anp) = &self.anp else {
            return (0, 0, 0);
        };
        let tets = anp.corner.iter().filter(|c| c.contains(&0.0)).count();
        let corners = anp
            .corner
            .iter()
            .map(|c| c.iter().filter(|&&w| w == 0.0).count())
            .sum();
        let mut mixed = vec![false; self.mesh.n_nodes()];
        for (e, t) in self.mesh.tets.iter().enumerate() {
            for (k, &a) in t.iter().enumerate() {
                if anp.corner[e][k] == 0.0 {
                    mixed[a as usize] = true;
                }
            }
        }
        (tets, corners, mixed.iter().filter(|&&m| m).count())
    }

    fn expand(&self, x: &[f64]) -> Vec<f64> {
        if self.blk == 3 {
            return x.to_vec();
        }
        let mut y = vec![0.0; self.blk * self.mesh.n_nodes()];
        for a in 0..self.mesh.n_nodes() {
            for i in 0..3 {
                y[self.blk * a + i] = x[3 * a + i];
            }
        }
        y
    }

    fn compress(&self, y: &[f64]) -> Vec<f64> {
        if self.blk == 3 {
            return y.to_vec();
        }
        let n = self.mesh.n_nodes();
        let mut x = vec![0.0; 3 * n];
        for a in 0..n {
            for i in 0..3 {
                x[3 * a + i] = y[self.blk * a + i];
            }
        }
        x
    }

    /// Pattern groups beyond the tets: pressure triangles (a lid across an opening is no tet
    /// face) and every node in no tet (its diagonal, so that a Dirichlet condition can hold it).
    fn surface_groups(mesh: &TetMesh, surfaces: &[Cavity]) -> Vec<Vec<u32>> {
        let mut in_tet = vec![false; mesh.n_nodes()];
        for t in &mesh.tets {
            for &a in t {
                in_tet[a as usize] = true;
            }
        }
        surfaces
            .iter()
            .flat_map(|c| c.tris.iter().map(|t| t.to_vec()))
            .chain(
                (0..mesh.n_nodes() as u32)
                    .filter(|&a| !in_tet[a as usize])
                    .map(|a| vec![a]),
            )
            .collect()
    }

    /// Add an [`ExtraTerm`] to the residual and tangent (replacing any previous one): the pattern
    /// is rebuilt with the term's node groups and every held factorization is dropped.
    pub fn set_extra_term(&mut self, term: std::sync::Arc<dyn ExtraTerm>) -> Result<(), Error> {
        let n = self.mesh.n_nodes();
        let groups = term.groups();
        if let Some(a) = groups.iter().flatten().find(|&&a| a as usize >= n) {
            return Err(Error::Config(format!(
                "extra term: node {a} out of range ({n} nodes)"
            )));
        }
        let mut groups = groups;
        groups.extend(Self::surface_groups(&self.mesh, &self.surfaces));
        self.pattern = Pattern::with_groups(n, &self.mesh.tets, self.blk, &groups);
        self.lin = TangentSolver::new(&self.pattern)?;
        self.mass = None;
        self.last_tangent = None;
        self.factor_current = false;
        self.extra = Some(term);
        Ok(())
    }

    /// Dofs per node of the linear system (3, or 4 with the ANP pressure unknown).
    pub fn block(&self) -> usize {
        self.blk
    }

    fn any_inverted(&self, u: &[f64]) -> bool {
        (0..self.mesh.n_tets()).into_par_iter().any(|e| {
            let j = self.element_f(u, e).determinant();
            !(j > 0.0) || !j.is_finite()
        })
    }

    pub fn n_dofs(&self) -> usize {
        3 * self.mesh.n_nodes()
    }
    pub fn pattern(&self) -> &Pattern {
        &self.pattern
    }
    pub fn state(&self) -> &State {
        &self.state
    }
    pub fn save_state(&self) -> State {
        self.state.clone()
    }
    pub fn restore_state(&mut self, s: &State) {
        self.state = s.clone();
        self.last_tangent = None;
        self.factor_current = false;
    }

    /// Start the next Newton solve (the next `newmark_step`, or the first load step of the next
    /// `solve_static`) from displacement `u` (3 entries per node, e.g. the previous coupling
    /// iterate or an extrapolation) instead of the current displacement. The state itself (u_n of
    /// the Newmark formulas) is not changed; call after `restore_state`. Fixed dofs of `u` are
    /// ignored (kept at the current state's values).
    pub fn set_newton_guess(&mut self, u: Vec<f64>) -> Result<(), Error> {
        if u.len() != self.n_dofs() || u.iter().any(|x| !x.is_finite()) {
            return Err(Error::Config(format!(
                "Newton guess: {} values (expected {} finite displacements)",
                u.len(),
                self.n_dofs()
            )));
        }
        self.guess = Some(u);
        Ok(())
    }
    /// Displacement of node a.
    pub fn displacement(&self, a: usize) -> [f64; 3] {
        [
            self.state.u[3 * a],
            self.state.u[3 * a + 1],
            self.state.u[3 * a + 2],
        ]
    }
    /// Per-tet activation times (s) for `Activation::Time`.
    pub fn set_activation_times(&mut self, t_a: Vec<f64>) -> Result<(), Error> {
        if t_a.len() != self.mesh.n_tets() {
            return Err(Error::Config(format!(
                "{} activation times for {} tets",
                t_a.len(),
                self.mesh.n_tets()
            )));
        }
        self.activation_times = t_a;
        Ok(())
    }
    /// Fixed-dof mask.
    pub fn fixed(&self) -> &[bool] {
        &self.fixed
    }

    fn tension(&self, e: usize, act: &Activation) -> Tension {
        let m = &self.materials[self.mat[e]];
        match (act, m.active) {
            (Activation::None, _) | (_, None) => Tension::None,
            (Activation::Constant(t), Some(_)) => Tension::Constant(*t),
            (Activation::Time(t), Some(p)) => Tension::Transient {
                params: p,
                t: *t,
                t_a: self.activation_times[e],
            },
        }
    }

    fn element_f(&self, u: &[f64], e: usize) -> M3 {
        tet_deformation_gradient(self.mesh.tets[e], &self.grads[e], u)
    }

    /// Element kernel: internal force and tangent. `pbar` is the averaged nodal pressure (ANP).
    #[allow(clippy::type_complexity)]
    fn element(
        &self,
        u: &[f64],
        e: usize,
        act: &Activation,
        pbar: f64,
        want_k: bool,
    ) -> Result<(SVector<f64, 12>, K12, Option<(f64, [Vector3<f64>; 4])>), Error> {
        let f = self.element_f(u, e);
        let j = f.determinant();
        if !(j > 0.0) || !j.is_finite() {
            return Err(Error::Inverted { element: e, j });
        }
        let c = f.transpose() * f;
        let m = &self.materials[self.mat[e]];
        let law = if self.anp.is_some() {
            m.law.deviatoric_part()
        } else {
            m.law
        };
        let frame = &self.frames[e];
        // S alone when the tangent is not wanted (the residual); the tangent in Voigt form
        let (mut s, mut tt) = if want_k {
            law.stress_tangent6(&c, frame)
        } else {
            (law.stress(&c, frame), T6::zeros())
        };
        let tension = self.tension(e, act);
        if tension != Tension::None {
            let f0: Vector3<f64> = frame.column(0).into();
            let (sa, ta) = active_stress6(&tension, self.cfg.active_form, &f0, &c, want_k);
            s += sa;
            tt += ta;
        }
        let g = &self.grads[e];
        let v = self.vols[e];
        let gv: [Vector3<f64>; 4] = g.map(Vector3::from);
        let p = f * s;
        let mut fe = SVector::<f64, 12>::zeros();
        for a in 0..4 {
            let fa = p * gv[a] * v;
            for i in 0..3 {
                fe[3 * a + i] = fa[i];
            }
        }
        let mut ke = K12::zeros();
        // ANP element part: pbar * dv_e/dx with dv_e/dx_b = v_e h_b, h_b = F^{-T} g_b
        let finv_t = if self.anp.is_some() {
            f.try_inverse().map(|m| m.transpose())
        } else {
            None
        };
        let h: Option<[Vector3<f64>; 4]> = finv_t.map(|fi| gv.map(|x| fi * x));
        let ve = j * v;
        // ANP corners outside their node's patch (where laws meet): energy frac V_e U_e(J_e) on
        // the element's own J, i.e. a pressure frac U_e'(J) with the stiffness frac U_e'' J
        let (pbar, kvol) = match &self.anp {
            Some(anp) if anp.elem_frac[e] > 0.0 => {
                let fr = anp.elem_frac[e];
                let vl = m.law.volumetric().ok_or_else(|| {
                    Error::Config("averaged nodal pressure needs a volumetric term".into())
                })?;
                let (_, d1, d2) = vl.eval(j);
                (pbar + fr * d1, fr * d2 * j)
            }
            _ => (pbar, 0.0),
        };
        if let Some(h) = &h {
            for b in 0..4 {
                for i in 0..3 {
                    fe[3 * b + i] += pbar * ve * h[b][i];
                }
            }
        }
        if want_k {
            // Voigt B: row (a, i) holds dE = sym(F^T (e_i (x) g_a)), dE_IJ = 1/2 (F_iI g_aJ +
            // F_iJ g_aI), with the shear pairs doubled, so that dE : T : dE' = B T6 B'^T
            let mut bm = SMatrix::<f64, 12, 6>::zeros();
            for a in 0..4 {
                for i in 0..3 {
                    for (col, &(ii, jj)) in VOIGT.iter().enumerate() {
                        bm[(3 * a + i, col)] = if ii == jj {
                            f[(i, ii)] * gv[a][ii]
                        } else {
                            f[(i, ii)] * gv[a][jj] + f[(i, jj)] * gv[a][ii]
                        };
                    }
                }
            }
            // B T6 B^T is symmetric (the laws' tangents have the major symmetry)
            let tb = tt * bm.transpose();
            for r in 0..12 {
                for cc in r..12 {
                    let x = (0..6).map(|q| bm[(r, q)] * tb[(q, cc)]).sum::<f64>() * v;
                    ke[(r, cc)] = x;
                    ke[(cc, r)] = x;
                }
            }
            for a in 0..4 {
                let sga = s * gv[a];
                for b in 0..4 {
                    let geo = gv[b].dot(&sga) * v;
                    for i in 0..3 {
                        ke[(3 * a + i, 3 * b + i)] += geo;
                    }
                }
            }
            if let Some(h) = &h {
                let c0 = pbar * ve;
                for b in 0..4 {
                    for cc in 0..4 {
                        for i in 0..3 {
                            for k in 0..3 {
                                ke[(3 * b + i, 3 * cc + k)] +=
                                    c0 * (h[b][i] * h[cc][k] - h[b][k] * h[cc][i]);
                            }
                        }
                    }
                }
                if kvol != 0.0 {
                    let c1 = kvol * ve;
                    for b in 0..4 {
                        for cc in 0..4 {
                            for i in 0..3 {
                                for k in 0..3 {
                                    ke[(3 * b + i, 3 * cc + k)] += c1 * h[b][i] * h[cc][k];
                                }
                            }
                        }
                    }
                }
            }
        }
        Ok((fe, ke, h.map(|h| (ve, h))))
    }

    /// Nodal ANP quantities: per node (U'(J_a), U''(J_a) / V_a) with J_a = v_a / V_a, and per tet the
    /// averaged pressure pbar_e = sum of U' over its vertices in their patch, / 4.
    fn anp_nodal(&self, u: &[f64]) -> Result<(Vec<f64>, Vec<(f64, f64)>), Error> {
        let anp = self.anp.as_ref().unwrap();
        let mut vcur = vec![0.0; self.mesh.n_nodes()];
        for e in 0..self.mesh.n_tets() {
            let j = self.element_f(u, e).determinant();
            if !(j > 0.0) || !j.is_finite() {
                return Err(Error::Inverted { element: e, j });
            }
            for (k, &a) in self.mesh.tets[e].iter().enumerate() {
                vcur[a as usize] += j * self.vols[e] / 4.0 * anp.corner[e][k];
            }
        }
        let dd: Vec<(f64, f64)> = (0..vcur.len())
            .map(|a| {
                if anp.node_vref[a] == 0.0 {
                    return (0.0, 0.0);
                }
                let jb = vcur[a] / anp.node_vref[a];
                let (_, d1, d2) = anp.node_law[a].eval(jb);
                (d1, d2 / anp.node_vref[a])
            })
            .collect();
        let pbar: Vec<f64> = self
            .mesh
            .tets
            .iter()
            .zip(&anp.corner)
            .map(|(t, w)| {
                t.iter()
                    .zip(w)
                    .map(|(&a, &w)| dd[a as usize].0 * w)
                    .sum::<f64>()
                    / 4.0
            })
            .collect();
        Ok((pbar, dd))
    }

    /// Residual (and tangent values on the pattern) at displacement u, static part only
    /// (internal + pressure + springs). Fixed dofs are not yet eliminated.
    fn assemble_static(
        &self,
        u: &[f64],
        loads: &Loads,
        want_k: bool,
    ) -> Result<(Vec<f64>, Option<Vec<f64>>), Error> {
        let blk = self.blk;
        let nd = blk * self.mesh.n_nodes();
        let mut r = vec![0.0; nd];
        let mut kv = if want_k {
            Some(self.pattern.zeros())
        } else {
            None
        };
        let (pbar, dd) = if self.anp.is_some() {
            self.anp_nodal(u)?
        } else {
            (vec![], vec![])
        };
        // ANP scaling of the nodal pressure unknown: q_a = p_a / s_a, s_a = D_a V_a^(2/3)
        let sig: Vec<f64> = match &self.anp {
            Some(anp) => (0..dd.len())
                .map(|a| dd[a].1 * anp.node_vref[a].powf(2.0 / 3.0))
                .collect(),
            None => vec![],
        };
        let act = &loads.activation;
        let nl = 4 * blk;
        fem::assemble::assemble(
            &self.pattern,
            &self.mesh.tets,
            kv.as_deref_mut(),
            Some(&mut r),
            |e, k, f| {
                let pb = if pbar.is_empty() { 0.0 } else { pbar[e] };
                let (fe, ke, hv) = self.element(u, e, act, pb, want_k)?;
                for a in 0..4 {
                    for i in 0..3 {
                        f[blk * a + i] = fe[3 * a + i];
                    }
                }
                if want_k {
                    for a in 0..4 {
                        for i in 0..3 {
                            for b in 0..4 {
                                for kk in 0..3 {
                                    k[(blk * a + i) * nl + blk * b + kk] =
                                        ke[(3 * a + i, 3 * b + kk)];
                                }
                            }
                        }
                    }
                    // ANP: W rows (d v_a / d x = sum_e v_e h_b / 4), scaled by s_a, and their transpose
                    if let Some((ve, h)) = hv {
                        let t = &self.mesh.tets[e];
                        let w = &self.anp.as_ref().unwrap().corner[e];
                        for a in 0..4 {
                            let sa = sig[t[a] as usize] * ve / 4.0 * w[a];
                            for b in 0..4 {
                                for kk in 0..3 {
                                    let w = sa * h[b][kk];
                                    k[(blk * a + 3) * nl + blk * b + kk] += w;
                                    k[(blk * b + kk) * nl + blk * a + 3] += w;
                                }
                            }
                        }
                    }
                }
                Ok::<(), Error>(())
            },
        )?;
        // ANP diagonal: -s_a^2 / D_a = -D_a V_a^(4/3), so that eliminating q gives K + W^T D W
        if let (Some(anp), Some(kv)) = (&self.anp, kv.as_mut()) {
            for a in 0..self.mesh.n_nodes() {
                let (base, stride) = self.pattern.node_block(a as u32, a as u32).unwrap();
                let d = -dd[a].1 * anp.node_vref[a].powf(4.0 / 3.0);
                kv[base + 3 * stride + 3] = if d < 0.0 { d } else { -1.0 };
            }
        }
        // follower pressure: R_a += p A / 3, dR_a/dx_b = p/3 dA/dx_b
        for (s, cav) in self.surfaces.iter().enumerate() {
            let p = loads.pressures.get(s).copied().unwrap_or(0.0);
            if p == 0.0 {
                continue;
            }
            for t in &cav.tris {
                let x = t.map(|a| pos(&self.mesh.nodes, u, a));
                let (av, da) = area_vector(x);
                for a in 0..3 {
                    for i in 0..3 {
                        r[blk * t[a] as usize + i] += p * av[i] / 3.0;
                    }
                }
                if let Some(kv) = kv.as_mut() {
                    for b in 0..3 {
                        let m = da[b] * (p / 3.0);
                        for a in 0..3 {
                            let (base, stride) = self.pattern.node_block(t[a], t[b]).unwrap();
                            for c in 0..3 {
                                for rr in 0..3 {
                                    kv[base + c * stride + rr] += m[(rr, c)];
                                }
                            }
                        }
                    }
                }
            }
        }
        if let Some(sp) = &self.cfg.bcs.springs {
            self.add_springs(sp, u, &mut r, kv.as_deref_mut());
        }
        if let Some(x) = &self.extra {
            x.add(
                &self.mesh.nodes,
                u,
                &mut r,
                kv.as_deref_mut(),
                &self.pattern,
                blk,
            );
        }
        if r.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite);
        }
        Ok((r, kv))
    }

    fn add_springs(&self, sp: &Springs, u: &[f64], r: &mut [f64], mut kv: Option<&mut [f64]>) {
        // current node normals of the spring surface
        let mut normal: BTreeMap<u32, V3> = BTreeMap::new();
        for (t, tag) in &self.mesh.boundary {
            if *tag != sp.tag {
                continue;
            }
            let x = t.map(|a| pos(&self.mesh.nodes, u, a));
            let a = (x[1] - x[0]).cross(&(x[2] - x[0]));
            for v in t {
                *normal.entry(*v).or_insert(V3::zeros()) += a;
            }
        }
        for &(a, area) in &self.spring_nodes {
            let x = pos(&self.mesh.nodes, u, a);
            let n = normal[&a].normalize();
            // ray x + s n against the target triangles (Moller-Trumbore), nearest |s|
            let mut best: Option<f64> = None;
            for tri in &sp.target {
                let (p0, p1, p2) = (V3::from(tri[0]), V3::from(tri[1]), V3::from(tri[2]));
                let (e1, e2) = (p1 - p0, p2 - p0);
                let pv = n.cross(&e2);
                let det = e1.dot(&pv);
                if det.abs() < 1e-30 {
                    continue;
                }
                let tv = x - p0;
                let bu = tv.dot(&pv) / det;
                let qv = tv.cross(&e1);
                let bv = n.dot(&qv) / det;
                if bu < -1e-12 || bv < -1e-12 || bu + bv > 1.0 + 1e-12 {
                    continue;
                }
                let s = e2.dot(&qv) / det;
                if s.abs() <= sp.d_max && best.is_none_or(|b| s.abs() < b.abs()) {
                    best = Some(s);
                }
            }
            let Some(s) = best else { continue };
            let d = s.abs();
            if d < 1e-300 {
                continue;
            }
            let e = n * s.signum();
            let (g, dg) = sp.gap(d);
            // R -= k A g e ; dR/dx = k A [g' e e^T + g/d (I - e e^T)]
            for i in 0..3 {
                r[self.blk * a as usize + i] -= sp.k * area * g * e[i];
            }
            if let Some(kv) = kv.as_deref_mut() {
                let (base, stride) = self.pattern.node_block(a, a).unwrap();
                let ee = e * e.transpose();
                let m = (ee * dg + (M3::identity() - ee) * (g / d)) * (sp.k * area);
                for c in 0..3 {
                    for rr in 0..3 {
                        kv[base + c * stride + rr] += m[(rr, c)];
                    }
                }
            }
        }
    }

    /// External force norm used as convergence scale: |dR/dp . p| (pressure loads) or |f_int|.
    fn eliminate(&self, r: &mut [f64], kv: Option<&mut [f64]>) {
        for (d, f) in self.fixed.iter().enumerate() {
            if *f {
                r[d] = 0.0;
            }
        }
        if let Some(kv) = kv {
            fem::solver::apply_dirichlet(&self.pattern, kv, None, &self.fixed, None);
        }
    }

    fn norm(v: &[f64]) -> f64 {
        v.iter().map(|x| x * x).sum::<f64>().sqrt()
    }

    /// Full residual + tangent with optional dynamic terms, fixed dofs eliminated.
    fn system(
        &self,
        u: &[f64],
        loads: &Loads,
        dynterms: Option<&DynTerms>,
        k0: Option<&[f64]>,
        want_k: bool,
    ) -> Result<(Vec<f64>, Option<Vec<f64>>), Error> {
        let (mut r, mut kv) = self.assemble_static(u, loads, want_k)?;
        if let Some(d) = dynterms {
            let n3 = self.n_dofs();
            let mass = self.mass.as_ref().unwrap();
            let dy = self.cfg.dynamics;
            // a(u) = c_a u + a_off, v(u) = c_v u + v_off (Newmark, affine in u)
            let a: Vec<f64> = (0..n3).map(|i| d.a_of_u.1 * u[i] + d.a_of_u.0[i]).collect();
            let v: Vec<f64> = (0..n3).map(|i| d.v_of_u.1 * u[i] + d.v_of_u.0[i]).collect();
            let mix = self.expand(
                &(0..n3)
                    .map(|i| a[i] + dy.alpha1 * v[i])
                    .collect::<Vec<f64>>(),
            );
            let v = self.expand(&v);
            let nd = mix.len();
            let mut y = vec![0.0; nd];
            self.pattern.mul_vec(mass, &mix, &mut y);
            for i in 0..nd {
                r[i] += y[i];
            }
            if let Some(k0) = k0 {
                self.pattern.mul_vec(k0, &v, &mut y);
                for i in 0..nd {
                    r[i] += dy.alpha2 * y[i];
                }
            }
            if let Some(kv) = kv.as_mut() {
                for (k, m) in kv.iter_mut().zip(mass) {
                    *k += d.c_m * m;
                }
                if let Some(k0) = k0 {
                    for (k, m) in kv.iter_mut().zip(k0) {
                        *k += d.c_k * m;
                    }
                }
            }
        }
        self.eliminate(&mut r, kv.as_deref_mut());
        Ok((r, kv))
    }

    /// Newton at fixed loads from the current u.
    fn newton(
        &mut self,
        loads: &Loads,
        dynterms: Option<&DynTerms>,
        k0: Option<&[f64]>,
        rep: &mut Report,
    ) -> Result<(), Error> {
        let opts = self.cfg.newton;
        let mut u = match self.guess.take() {
            Some(mut g) => {
                for i in 0..g.len() {
                    if self.fixed[self.blk * (i / 3) + i % 3] {
                        g[i] = self.state.u[i];
                    }
                }
                g
            }
            None => self.state.u.clone(),
        };
        self.factor_current = false;
        let t0 = std::time::Instant::now();
        let (mut r, mut kv) = self.system(&u, loads, dynterms, k0, true)?;
        rep.assembly_s += t0.elapsed().as_secs_f64();
        let mut rn = Self::norm(&r);
        let scale = rn.max(self.load_scale(&u, loads));
        let mut history = vec![rn];
        for it in 0..opts.max_iter {
            if rn <= opts.rtol * scale + opts.atol {
                rep.iterations += it;
                rep.residuals.extend(history.iter().copied());
                rep.histories.push(history);
                self.state.u = u;
                self.last_tangent = kv;
                return Ok(());
            }
            let t1 = std::time::Instant::now();
            // modified-Newton first correction with the held factorization (kept if it lowers |R|)
            if it == 0 && opts.reuse_first_factorization && self.lin.held {
                let mut du: Vec<f64> = r.iter().map(|x| -x).collect();
                if self.lin.solve(&mut du).is_ok() {
                    let du = self.compress(&du);
                    let ut: Vec<f64> = u.iter().zip(&du).map(|(a, b)| a + b).collect();
                    rep.factor_s += t1.elapsed().as_secs_f64();
                    if !self.any_inverted(&ut) {
                        let t2 = std::time::Instant::now();
                        let res = self.system(&ut, loads, dynterms, k0, true);
                        rep.assembly_s += t2.elapsed().as_secs_f64();
                        if let Ok((rt, kt)) = res {
                            let rtn = Self::norm(&rt);
                            if rtn.is_finite() && rtn < rn {
                                u = ut;
                                r = rt;
                                kv = kt;
                                rn = rtn;
                                history.push(rn);
                                rep.reused_factorizations += 1;
                                continue;
                            }
                        }
                    }
                }
            }
            let t1 = std::time::Instant::now();
            // linear tolerance eta |R| with eta = O(|R|) keeps the quadratic rate (Dembo,
            // Eisenstat & Steihaug 1982); a tenth of the Newton tolerance is always enough
            let hmax = history.iter().fold(0.0f64, |a, &b| a.max(b));
            let eta = (rn / hmax).min(1e-6);
            let tol_lin = (eta * rn).max(0.1 * (opts.rtol * scale + opts.atol));
            let du = self.lin.direction(
                &self.pattern,
                kv.as_ref().unwrap(),
                &r,
                tol_lin,
                opts.lagged_krylov_max,
                opts.krylov || opts.symmetrize_tangent,
                opts.krylov,
                rep,
            )?;
            self.factor_current = true;
            let du = self.compress(&du);
            rep.factor_s += t1.elapsed().as_secs_f64();
            let mut alpha = 1.0;
            let mut accepted = None;
            // the largest admissible trial, taken when no trial satisfies Armijo's condition
            let mut fallback = None;
            for _ in 0..=opts.max_halvings {
                let ut: Vec<f64> = u.iter().zip(&du).map(|(a, b)| a + alpha * b).collect();
                if self.any_inverted(&ut) {
                    rep.halvings += 1;
                    alpha *= 0.5;
                    continue;
                }
                let t2 = std::time::Instant::now();
                let res = self.system(&ut, loads, dynterms, k0, true);
                rep.assembly_s += t2.elapsed().as_secs_f64();
                match res {
                    Ok((rt, kt)) => {
                        let rtn = Self::norm(&rt);
                        // Without line search: plain Newton steps (the residual norm is a poor
                        // merit function with a stiff volumetric term: a good step may raise it
                        // by orders of magnitude); halved only when it inverts an element or
                        // diverges wildly.
                        if rtn.is_finite() && rtn < 1e8 * history[0].max(opts.atol) {
                            if !opts.line_search || rtn <= (1.0 - 1e-4 * alpha) * rn {
                                accepted = Some((ut, rt, kt, rtn));
                                break;
                            }
                            // minimizer of the quadratic through phi(0) = |R|^2 / 2,
                            // phi'(0) = -|R|^2 (Newton direction) and phi(alpha), in [0.1, 0.5] alpha
                            let (p0, d0, pa) = (0.5 * rn * rn, -rn * rn, 0.5 * rtn * rtn);
                            let am = -d0 * alpha * alpha / (2.0 * (pa - p0 - d0 * alpha));
                            if fallback.is_none() {
                                fallback = Some((ut, rt, kt, rtn));
                            }
                            rep.halvings += 1;
                            alpha = am.clamp(0.1 * alpha, 0.5 * alpha);
                            continue;
                        }
                    }
                    Err(Error::Inverted { .. }) | Err(Error::NonFinite) => {}
                    Err(e) => return Err(e),
                }
                rep.halvings += 1;
                alpha *= 0.5;
            }
            let accepted = accepted.or(fallback);
            let diverged = dynterms.is_none()
                && accepted
                    .as_ref()
                    .is_some_and(|a| a.3 > opts.divergence_tol * history[0]);
            let Some((ut, rt, kt, rtn)) = accepted.filter(|_| !diverged) else {
                rep.residuals.extend(history.clone());
                rep.failed_iterations += it + 1;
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
        }
        rep.residuals.extend(history.clone());
        rep.failed_iterations += opts.max_iter;
        Err(Error::NotConverged {
            iters: opts.max_iter,
            residual: rn,
            history,
        })
    }

    fn load_scale(&self, _u: &[f64], loads: &Loads) -> f64 {
        // norm of the pressure load vector in the reference configuration, else 1 N
        let mut f = vec![0.0; self.n_dofs()];
        for (s, cav) in self.surfaces.iter().enumerate() {
            let p = loads.pressures.get(s).copied().unwrap_or(0.0);
            for t in &cav.tris {
                let x = t.map(|a| V3::from(self.mesh.nodes[a as usize]));
                let a = (x[1] - x[0]).cross(&(x[2] - x[0])) * (p / 6.0);
                for v in t {
                    for i in 0..3 {
                        f[3 * *v as usize + i] += a[i];
                    }
                }
            }
        }
        Self::norm(&f)
    }

    /// Quasi-static solve to `loads`, ramping linearly from the current loads, first in increments
    /// of 1 / `n_steps`; a failed increment (inverted element, no convergence) is halved and
    /// retried, one converged in at most `NewtonOptions::grow_below` iterations doubles the next.
    pub fn solve_static(&mut self, loads: &Loads, n_steps: usize) -> Result<Report, Error> {
        let mut rep = Report::default();
        let start = self.state.loads.clone();
        let lerp = |s: f64| -> Loads {
            let pressures = (0..loads.pressures.len())
                .map(|k| {
                    let p0 = start.pressures.get(k).copied().unwrap_or(0.0);
                    p0 + s * (loads.pressures[k] - p0)
                })
                .collect();
            let activation = match (&start.activation, &loads.activation) {
                (Activation::Constant(a), Activation::Constant(b)) => {
                    Activation::Constant(a + s * (b - a))
                }
                (Activation::None, Activation::Constant(b)) => Activation::Constant(s * b),
                (_, other) => other.clone(),
            };
            Loads {
                pressures,
                activation,
            }
        };
        let mut s = 0.0;
        let mut ds = 1.0 / n_steps.max(1) as f64;
        while s < 1.0 - 1e-12 {
            let st = (s + ds).min(1.0);
            let saved = self.state.u.clone();
            let l = lerp(st);
            let its0 = rep.iterations;
            match self.newton(&l, None, None, &mut rep) {
                Ok(()) => {
                    s = st;
                    rep.load_steps += 1;
                    self.state.loads = l;
                    if rep.iterations - its0 <= self.cfg.newton.grow_below {
                        ds *= 2.0;
                    }
                }
                Err(
                    e @ (Error::Inverted { .. } | Error::NotConverged { .. } | Error::NonFinite),
                ) => {
                    let msg = e.to_string();
                    rep.cutbacks.push(format!(
                        "at load fraction {st:.4}: {}",
                        &msg[..msg.len().min(200)]
                    ));
                    self.state.u = saved;
                    ds *= 0.5;
                    if ds < self.cfg.newton.min_increment {
                        return Err(Error::Stalled(self.cfg.newton.min_increment));
                    }
                }
                Err(e) => return Err(e),
            }
        }
        self.state.loads = loads.clone();
        Ok(rep)
    }

    /// Consistent mass matrix values on the pattern (built on first use).
    pub fn mass_matrix(&mut self) -> &[f64] {
        self.ensure_mass();
        self.mass.as_ref().unwrap()
    }

    /// Consistent mass matrix (vector pattern), built on first use.
    fn ensure_mass(&mut self) {
        if self.mass.is_none() {
            // consistent mass rho |T| (1 + delta_ab) / 20 on the displacement components only
            let blk = self.blk;
            let nl = 4 * blk;
            let mut m = self.pattern.zeros();
            let r: Result<(), ()> = fem::assemble::assemble(
                &self.pattern,
                &self.mesh.tets,
                Some(&mut m),
                None,
                |e, k, _| {
                    let c = self.vols[e] * self.materials[self.mat[e]].density / 20.0;
                    for a in 0..4 {
                        for b in 0..4 {
                            let v = if a == b { 2.0 * c } else { c };
                            for i in 0..3 {
                                k[(blk * a + i) * nl + blk * b + i] = v;
                            }
                        }
                    }
                    Ok(())
                },
            );
            r.unwrap();
            self.mass = Some(m);
        }
    }

    /// One Newmark step of size dt to the loads at t + dt (eq:UpdateDisplacement..Acceleration).
    /// On failure the state is left unchanged (cut the step and retry with a smaller dt).
    pub fn newmark_step(&mut self, dt: f64, loads: &Loads) -> Result<Report, Error> {
        self.ensure_mass();
        let dy = self.cfg.dynamics;
        let (b, g) = (dy.beta, dy.gamma);
        let nd = self.n_dofs();
        let s0 = self.state.clone();
        // Rayleigh stiffness: internal-force tangent at u^n (no pressure, springs or extra term)
        let k0 = if dy.alpha2 != 0.0 {
            let l0 = Loads {
                pressures: vec![0.0; self.surfaces.len()],
                activation: s0.loads.activation.clone(),
            };
            let springs = self.cfg.bcs.springs.take();
            let extra = self.extra.take();
            let res = self.assemble_static(&s0.u, &l0, true);
            self.cfg.bcs.springs = springs;
            self.extra = extra;
            let mut k0 = res?.1.unwrap();
            if self.blk == 4 {
                // ANP: Rayleigh stiffness = element (isochoric) stiffness only, so that the step
                // keeps an exact tangent (the nodal volumetric part lives in the pressure unknowns)
                let cp = self.pattern.symbolic.col_ptr();
                let ri = self.pattern.symbolic.row_idx();
                for j in 0..self.pattern.n_dofs {
                    for k in cp[j]..cp[j + 1] {
                        if j % 4 == 3 || ri[k] % 4 == 3 {
                            k0[k] = 0.0;
                        }
                    }
                }
            }
            Some(k0)
        } else {
            None
        };
        // a(u) = c0 (u - u_n - dt v_n) - (1/(2b) - 1) a_n ; v(u) = v_n + dt((1-g) a_n + g a(u))
        let c0 = 1.0 / (b * dt * dt);
        let a_off: Vec<f64> = (0..nd)
            .map(|i| -c0 * (s0.u[i] + dt * s0.v[i]) - (0.5 / b - 1.0) * s0.a[i])
            .collect();
        let v_off: Vec<f64> = (0..nd)
            .map(|i| s0.v[i] + dt * (1.0 - g) * s0.a[i] + dt * g * a_off[i])
            .collect();
        let terms = DynTerms {
            c_m: c0 + dy.alpha1 * g * dt * c0,
            c_k: dy.alpha2 * g * dt * c0,
            a_of_u: (&a_off, c0),
            v_of_u: (&v_off, g * dt * c0),
        };
        let mut rep = Report::default();
        // predictor: u_n + dt v_n + (1/2 - b) dt^2 a_n is where a(u) = ... ; start Newton from u_n + dt v_n
        let res = self.newton(loads, Some(&terms), k0.as_deref(), &mut rep);
        if let Err(e) = res {
            self.state = s0;
            return Err(e);
        }
        let u = self.state.u.clone();
        self.state.a = (0..nd).map(|i| c0 * u[i] + a_off[i]).collect();
        self.state.v = (0..nd).map(|i| g * dt * c0 * u[i] + v_off[i]).collect();
        self.state.t = s0.t + dt;
        self.state.loads = loads.clone();
        rep.load_steps = 1;
        Ok(rep)
    }

    /// Volume of cavity k (m^3) in the current configuration.
    pub fn cavity_volume(&self, k: usize) -> f64 {
        self.surfaces[k].volume(&self.mesh.nodes, &self.state.u, None)
    }

    /// dV_k/du (exact), 3 entries per node.
    pub fn cavity_volume_gradient(&self, k: usize) -> Vec<f64> {
        let mut g = vec![0.0; self.n_dofs()];
        self.surfaces[k].volume(&self.mesh.nodes, &self.state.u, Some(&mut g));
        g
    }

    /// dV_k/dp_l at the converged state: du/dp_l = -K^{-1} dR/dp_l (dR/dp_l = A/3 on surface l), one
    /// solve per pressure with the tangent of the converged Newton iterate (re-factored here).
    pub fn dvolume_dpressure(&mut self) -> Result<Vec<Vec<f64>>, Error> {
        let kv = match self.last_tangent.take() {
            Some(k) => k,
            None => return Err(Error::Config("no converged tangent: solve first".into())),
        };
        let r = self.lin.factor(&self.pattern, &kv, false);
        self.last_tangent = Some(kv);
        r?;
        self.factor_current = true;
        self.compliance_solves()
    }

    /// dV_k/dp_l like [`Self::dvolume_dpressure`], but without a new factorization: the solves use
    /// the factorization of the last Newton iteration of the last solve (the tangent at the iterate
    /// before the converged one). That tangent differs from the converged one by O(|last Newton
    /// update|), so the result has a relative error of the same order (below the Newton tolerance's
    /// square root in the quadratic regime; compare the two on your problem). Falls back to the
    /// exact method when the last solve converged without factoring (zero iterations) or the state
    /// was replaced since (`restore_state`, `set_displacement`).
    pub fn dvolume_dpressure_reuse(&mut self) -> Result<Vec<Vec<f64>>, Error> {
        if self.last_tangent.is_none() {
            return Err(Error::Config("no converged tangent: solve first".into()));
        }
        if !(self.factor_current && self.lin.held) || self.lin.symmetrized {
            return self.dvolume_dpressure();
        }
        self.compliance_solves()
    }

    /// -grad V_k . K^{-1} dR/dp_l with the factorization currently held.
    fn compliance_solves(&mut self) -> Result<Vec<Vec<f64>>, Error> {
        let u = self.state.u.clone();
        let ns = self.surfaces.len();
        let grads: Vec<Vec<f64>> = (0..ns).map(|k| self.cavity_volume_gradient(k)).collect();
        let mut out = vec![vec![0.0; ns]; ns];
        for l in 0..ns {
            let mut rhs = vec![0.0; self.n_dofs()];
            for t in &self.surfaces[l].tris {
                let x = t.map(|a| pos(&self.mesh.nodes, &u, a));
                let (av, _) = area_vector(x);
                for a in t {
                    for i in 0..3 {
                        rhs[3 * *a as usize + i] -= av[i] / 3.0;
                    }
                }
            }
            let mut rhs = self.expand(&rhs);
            for (d, f) in self.fixed.iter().enumerate() {
                if *f {
                    rhs[d] = 0.0;
                }
            }
            self.lin.solve(&mut rhs)?;
            let rhs = self.compress(&rhs);
            for k in 0..ns {
                out[k][l] = grads[k].iter().zip(&rhs).map(|(a, b)| a * b).sum();
            }
        }
        Ok(out)
    }

    /// Residual (fixed dofs zeroed) at the current state for `loads` (static part), for tests.
    pub fn residual(&self, u: &[f64], loads: &Loads) -> Result<Vec<f64>, Error> {
        Ok(self.compress(&self.system(u, loads, None, None, false)?.0))
    }

    /// Residual (system layout, `block()` dofs per node) and tangent values (fixed dofs not
    /// eliminated) at u, for tests.
    pub fn tangent_raw(&self, u: &[f64], loads: &Loads) -> Result<(Vec<f64>, Vec<f64>), Error> {
        let (r, k) = self.assemble_static(u, loads, true)?;
        Ok((r, k.unwrap()))
    }

    /// Replace the current displacement (e.g. for tests or an unloading algorithm).
    pub fn set_displacement(&mut self, u: Vec<f64>) {
        assert_eq!(u.len(), self.n_dofs());
        self.state.u = u;
        self.last_tangent = None;
        self.factor_current = false;
    }
}

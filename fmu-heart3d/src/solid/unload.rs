//! Backward-displacement unloading (Marx et al. 2021, paper sec. "Initialization"): find the
//! stress-free reference X such that inflating X quasi-statically to the diastatic pressure p_d
//! gives the input (image) geometry x*:
//!
//! ```text
//!   X_0 = x*;   u_k = u(X_k; p_d) (static solve);   X_{k+1} = x* - u_k
//! ```
//!
//! a fixed-point iteration stopped when max_a |X_k + u_k - x*| < tol (a fraction of the mean edge
//! length). Each iterate builds a fresh problem on X_k (the reference configuration changes).
//!
//! Acceleration: the plain update X_{k+1} = X_k + r_k, r_k = x* - u_k - X_k, converges linearly
//! (ratio about 0.83 per iterate on the default LV mesh). It is relaxed with Aitken's dynamic
//! factor (Irons & Tuck; Kuettler & Wall 2008), X_{k+1} = X_k + w_k r_k with
//! w_k = -w_{k-1} r_{k-1}.(r_k - r_{k-1}) / |r_k - r_{k-1}|^2 (w_0 = 1, clamped to [0.2, 4]),
//! and each static inflation starts from the displacement the iterate aims at, x* - X_{k+1}
//! (one Newton solve at the full pressure), falling back to load stepping from zero if that fails.
//! The iteration itself is `heart::unload::unload_with`, shared with the four-chamber body.

use mechanics::{MechanicsProblem, ProblemConfig};

/// One unloading iterate.
#[derive(Debug, Clone, PartialEq)]
pub struct UnloadIterate {
    /// max_a |X_k + u_k - x*| (m)
    pub error: f64,
    /// cavity volume of X_k (m^3)
    pub reference_volume: f64,
    pub newton_iterations: usize,
}

/// The result: unloaded nodes and the iteration history.
#[derive(Debug, Clone)]
pub struct Unloaded {
    pub nodes: Vec<[f64; 3]>,
    /// the static displacement of `nodes` at the diastatic pressure (x* - nodes to tolerance)
    pub u: Vec<f64>,
    pub history: Vec<UnloadIterate>,
}

/// Max nodal distance between X + u and the target.
pub use heart::unload::geometry_error;

/// Unload `mesh` (the input geometry at pressure `p_pa` on cavity 0) with `cfg`: the iteration
/// of `heart::unload::unload_with` (one implementation for the LV and the four-chamber body).
pub fn unload(
    mesh: &fem::TetMesh,
    cfg: &ProblemConfig,
    p_pa: f64,
    tol_m: f64,
    max_iter: usize,
    n_load_steps: usize,
) -> Result<Unloaded, String> {
    let un = heart::unload::unload_with(
        &mesh.nodes,
        &mesh.tets,
        &[p_pa],
        tol_m,
        max_iter,
        n_load_steps,
        |x| {
            let mut m = mesh.clone();
            m.nodes = x;
            MechanicsProblem::new(m, cfg.clone()).map_err(heart::HeartError::from)
        },
        |_| {},
    )
    .map_err(|e| match e {
        heart::HeartError::Invalid { msg, .. } => msg,
        e => format!("unloading: {e}"),
    })?;
    Ok(Unloaded {
        nodes: un.nodes,
        u: un.u,
        history: un
            .history
            .into_iter()
            .map(|h| UnloadIterate {
                error: h.error,
                reference_volume: h.reference_volumes[0],
                newton_iterations: h.newton_iterations,
            })
            .collect(),
    })
}

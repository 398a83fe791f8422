//! Courtemanche, Ramirez & Nattel 1998, human atrial cell, from
//! `tests/reference/cellml/courtemanche_ramirez_nattel_1998.cellml`:
//!
//! ```text
//!   C_m dV/dt = -(I_Na + I_K1 + I_to + I_Kur + I_Kr + I_Ks + I_bNa + I_bCa + I_NaK + I_pCa + I_NaCa + I_CaL + I_st)
//! ```
//!
//! The file's currents are in pA with C_m = 100 pF; the trait speaks A/F, so the stimulus input
//! i_stim (A/F) enters as I_st = i_stim C_m and `i_ion` returns the sum divided by C_m. As in the
//! file the stimulus is not in dK_i/dt, so K_i drifts over long pacing (see tests/reference/README.md).
//! Equations: `generated/courtemanche.rs`; 14 states use Rush-Larsen (u and v of I_rel are not
//! affine in themselves and take forward Euler with V and the concentrations).
use crate::generated::courtemanche as g;
pub use crate::generated::courtemanche::CourtemancheParams;

/// The CRN model with its parameters (defaults: the CellML file's values).
#[derive(Clone, Debug, Default)]
pub struct Courtemanche {
    pub params: CourtemancheParams,
}

impl Courtemanche {
    pub fn new() -> Self {
        Self::default()
    }
}

impl_ionic_model!(Courtemanche, name = "courtemanche");

/// Bound of `step` (Rush-Larsen + forward Euler): the largest dt of 0.01, 0.02, 0.025, 0.05, 0.1
/// with APD90 within 2 ms of the converged value over 3 beats (`examples/stability.rs`; no step up
/// to 0.5 ms diverges). RL2 (`step_rl2`) is good to 0.1 ms.
pub const MAX_DT: f64 = 0.02;

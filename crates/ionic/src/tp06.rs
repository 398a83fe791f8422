//! ten Tusscher & Panfilov 2006, epicardial cell (the cell model of the Niederer et al. 2011
//! N-version benchmark), from `tests/reference/cellml/ten_tusscher_model_2006_epi.cellml`:
//!
//! ```text
//!   dV/dt = -(I_K1 + I_to + I_Kr + I_Ks + I_CaL + I_NaK + I_Na + I_bNa + I_NaCa + I_bCa + I_pK + I_pCa + i_stim)
//! ```
//!
//! 19 states; currents in A/F; i_stim enters dK_i/dt as in the file (and the original TT code).
//! The file's IK1 carries the sqrt(K_o/5.4) factor and Chaste's removal of the I_CaL 0/0 at 15 mV.
//! Equations: `generated/tp06.rs`; 13 gates and R' use Rush-Larsen, V and the concentrations
//! forward Euler.
use crate::generated::tp06 as g;
pub use crate::generated::tp06::Tp06Params;

/// The TP06 model with its parameters (defaults: the CellML file's epicardial values).
#[derive(Clone, Debug, Default)]
pub struct Tp06 {
    pub params: Tp06Params,
}

impl Tp06 {
    /// Epicardial cell, the CellML file's parameters.
    pub fn epi() -> Self {
        Self::default()
    }
}

impl_ionic_model!(Tp06, name = "tp06-epi");

/// Bound of `step` (Rush-Larsen + forward Euler): the largest dt of 0.01, 0.02, 0.025, 0.05, 0.1
/// with APD90 within 2 ms of the converged value over 3 beats (`examples/stability.rs`; no step up
/// to 0.5 ms diverges). RL2 (`step_rl2`) is good to 0.1 ms.
pub const MAX_DT: f64 = 0.1;

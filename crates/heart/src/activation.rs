//! Per-tet activation times t_a of eq:Sa (the time V crosses -20 mV), from the whole-heart
//! activation of `crates/anatomy` (`Heart::case_activation`: atrial eikonal from the sinus node
//! with lesions blocked, ventricles from the tab:fascicles sites at the 160 ms AV delay, both on
//! the nested EP mesh, mapped to the mechanics tets). INFINITY: never active (lesions, passive
//! tissue).

use crate::Result;
use anatomy::case_activation::{ActivationCase, ActivationOptions};
use std::path::Path;

/// Activation times (s) per tet of the mechanics mesh `path` for `case`, and the ablated mask
/// (the lesion tets of the case, for the scar material of [`crate::body::BodyConfig::lesions`]).
pub fn case_times(
    path: impl AsRef<Path>,
    case: &ActivationCase,
    opts: ActivationOptions,
) -> Result<(Vec<f64>, Vec<bool>)> {
    let heart = anatomy::Heart::load(path)?;
    let a = heart.case_activation(case, opts)?;
    Ok((a.tet_times, a.ablated))
}

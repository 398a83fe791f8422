//! Stage `initialize` of `cosim run` (issue 3, item 3): setupExperiment and the initialization
//! mode of every FMU. The heart gets the initial (diastatic) pressures and is initialized first;
//! its volumes then set the circulation's initial-volume parameters before the circulation is
//! initialized, so both sides start consistent. Uncoupled FMUs follow in scene order.

use crate::scene::LoadedScene;

use super::Plan;
use super::load::{Member, unit_err};
use super::pair::Pairing;

/// Initialize every member; returns the heart's initial volumes (empty without a pair).
pub(super) fn initialize(
    scene: &LoadedScene,
    plan: &Plan,
    members: &mut [Member],
    pairing: Option<&Pairing>,
) -> Result<Vec<f64>, String> {
    let tol_fmu = scene.scene.run.fmu_tolerance;
    let init = |m: &mut Member| -> Result<(), String> {
        m.inst
            .setup_experiment(tol_fmu, plan.t0, Some(plan.t_end))
            .map_err(unit_err)?;
        m.inst.enter_initialization_mode().map_err(unit_err)?;
        m.inst.exit_initialization_mode().map_err(unit_err)
    };
    let mut v_heart0 = Vec::new();
    if let Some(pr) = pairing {
        let a = &mut members[pr.ia];
        a.inst.set_real(&pr.in_a, &pr.p0).map_err(unit_err)?;
        init(a)?;
        v_heart0 = vec![0.0; pr.p0.len()];
        a.inst
            .get_real(&pr.out_a, &mut v_heart0)
            .map_err(unit_err)?;
        let b = &mut members[pr.ib];
        b.inst.set_real(&pr.in_b, &pr.p0).map_err(unit_err)?;
        for (k, vr) in pr.init_vol_b.iter().enumerate() {
            if let Some(vr) = vr {
                b.inst.set_real(&[*vr], &[v_heart0[k]]).map_err(unit_err)?;
            }
        }
        init(b)?;
    }
    for (i, m) in members.iter_mut().enumerate() {
        if pairing.is_none_or(|p| !p.is_member(i)) {
            init(m)?;
        }
    }
    Ok(v_heart0)
}

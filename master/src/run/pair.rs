//! Stage `pair` of `cosim run`: the strongly coupled heart/circulation pair of the scene's
//! `[coupling]` table, checked against both model descriptions (each pair's input and output
//! exist on both FMUs as Real input/output, the output units agree, both FMUs can get and set
//! their state, which the rollback of every coupling iteration needs).

use crate::coupling::{
    CouplingOptions, Curvature, InputHold, JacobianReuse, JacobianSource, JacobianUpdate, Predictor,
};
use crate::fmu::CoupledView;
use crate::model_description::VarType;
use crate::scene::LoadedScene;

use super::RunOptions;
use super::load::Member;

/// The coupled pair: member indices, value references, initial pressures, chamber labels.
pub(super) struct Pairing {
    /// The heart (a) and the circulation (b), indices into the members.
    pub ia: usize,
    pub ib: usize,
    pub in_a: Vec<u32>,
    pub out_a: Vec<u32>,
    pub in_b: Vec<u32>,
    pub out_b: Vec<u32>,
    pub init_vol_b: Vec<Option<u32>>,
    pub p0: Vec<f64>,
    /// Chamber label of each pair: its input name without `p_` (`p_LV` -> `LV`).
    pub labels: Vec<String>,
    /// Unit of each pair's input on the circulation side (the report's axis label).
    pub input_units: Vec<Option<String>>,
    pub opts: CouplingOptions,
}

impl Pairing {
    pub fn is_member(&self, i: usize) -> bool {
        i == self.ia || i == self.ib
    }

    /// The coupling views of the two members (heart, circulation).
    pub fn views<'a>(&'a self, members: &'a mut [Member]) -> (CoupledView<'a>, CoupledView<'a>) {
        let (a, b) = two(members, self.ia, self.ib);
        (
            CoupledView {
                inst: &mut a.inst,
                inputs: &self.in_a,
                outputs: &self.out_a,
            },
            CoupledView {
                inst: &mut b.inst,
                inputs: &self.in_b,
                outputs: &self.out_b,
            },
        )
    }
}

fn jac_source(s: Option<&str>) -> JacobianSource {
    match s {
        Some("directional") => JacobianSource::Directional,
        Some("finite-difference") => JacobianSource::FiniteDifference,
        _ => JacobianSource::Auto,
    }
}

/// The scene's coupled pair, or `None` for a scene without `[coupling]`.
pub(super) fn pair(
    scene: &LoadedScene,
    opts: &RunOptions,
    members: &[Member],
) -> Result<Option<Pairing>, String> {
    let sc = &scene.scene;
    let Some(c) = &sc.coupling else {
        return Ok(None);
    };
    let idx = |n: &str| members.iter().position(|m| m.name == n).expect("validated");
    let (ia, ib) = (idx(&c.heart), idx(&c.circulation));
    let mut pr = Pairing {
        ia,
        ib,
        in_a: vec![],
        out_a: vec![],
        in_b: vec![],
        out_b: vec![],
        init_vol_b: vec![],
        p0: vec![],
        labels: vec![],
        input_units: vec![],
        opts: CouplingOptions {
            tol: opts.tolerance.unwrap_or(c.tolerance),
            max_iter: c.max_iterations,
            max_halvings: c.max_halvings,
            predictor: match c.predictor.as_deref() {
                Some("constant") => Predictor::Constant,
                Some("linear") => Predictor::Linear,
                _ => Predictor::Quadratic,
            },
            inputs: match c.inputs.as_deref() {
                Some("held") => InputHold::Held,
                _ => InputHold::Ramp,
            },
            update: match c.jacobian_update.as_deref() {
                Some("exact") => JacobianUpdate::Exact,
                Some("iqn-ils") => JacobianUpdate::IqnIls,
                _ => JacobianUpdate::Broyden,
            },
            // both refinements act in the exact Newton only (the defaults there)
            curvature: match c.curvature.as_deref() {
                Some("none") => Curvature::None,
                _ => Curvature::Secant,
            },
            inner_b: !matches!(c.circulation_solve.as_deref(), Some("linearized")),
            reuse_a: match c.heart_jacobian.as_deref() {
                Some("every-try") => JacobianReuse::EveryTry,
                Some("across-steps") => JacobianReuse::AcrossSteps,
                _ => JacobianReuse::PerStep,
            },
            jacobian_a: jac_source(sc.fmu[ia].jacobian.as_deref()),
            jacobian_b: jac_source(sc.fmu[ib].jacobian.as_deref()),
            ..Default::default()
        },
    };
    for &m in &[ia, ib] {
        let inst = &members[m].inst;
        if !inst.can_get_and_set_state() {
            return Err(format!(
                "{}: FMU {} ({}) cannot get and set its state (canGetAndSetFMUstate); the strong coupling rolls back every iteration",
                scene.path.display(),
                members[m].name,
                inst.fmu.source.display()
            ));
        }
    }
    for (k, p) in c.pairs.iter().enumerate() {
        let key = |f: &str| format!("coupling.pairs[{k}].{f}");
        let mut units: [Option<String>; 2] = [None, None];
        for (side, &m) in [ia, ib].iter().enumerate() {
            let inst = &members[m].inst;
            let md = inst.md();
            for (nm, want, field) in [
                (&p.input, "input", "input"),
                (&p.output, "output", "output"),
            ] {
                let Some(v) = md.var(nm) else {
                    let have = md.names_with_causality(want).join(", ");
                    return Err(format!(
                        "{}: key `{}`: FMU {} has no variable {nm:?}; its {want}s are: {have}",
                        scene.path.display(),
                        key(field),
                        members[m].name
                    ));
                };
                if v.causality != want || v.ty != VarType::Real {
                    return Err(format!(
                        "{}: key `{}`: {nm:?} of FMU {} is a {} {}; a coupled {field} must be a Real {want}",
                        scene.path.display(),
                        key(field),
                        members[m].name,
                        v.ty.as_str(),
                        v.causality
                    ));
                }
                if field == "output" {
                    units[side] = v.unit.clone();
                }
            }
        }
        if let (Some(ua), Some(ub)) = (&units[0], &units[1])
            && ua != ub
        {
            return Err(format!(
                "{}: key `{}`: unit mismatch: {} declares {ua:?}, {} declares {ub:?}",
                scene.path.display(),
                key("output"),
                members[ia].name,
                members[ib].name
            ));
        }
        let a = &members[ia].inst;
        let b = &members[ib].inst;
        pr.in_a.push(a.vr(&p.input, VarType::Real)?);
        pr.out_a.push(a.vr(&p.output, VarType::Real)?);
        pr.in_b.push(b.vr(&p.input, VarType::Real)?);
        pr.out_b.push(b.vr(&p.output, VarType::Real)?);
        pr.init_vol_b.push(match &p.initial_volume_parameter {
            Some(n) => Some(b.vr(n, VarType::Real).map_err(|e| {
                format!(
                    "{}: key `{}`: {e}",
                    scene.path.display(),
                    key("initial_volume_parameter")
                )
            })?),
            None => None,
        });
        pr.input_units
            .push(b.md().var(&p.input).and_then(|v| v.unit.clone()));
        pr.p0.push(p.initial_pressure);
        pr.labels
            .push(p.input.strip_prefix("p_").unwrap_or(&p.input).to_string());
    }
    Ok(Some(pr))
}

/// Two distinct mutable elements of a slice.
fn two<T>(v: &mut [T], i: usize, j: usize) -> (&mut T, &mut T) {
    assert_ne!(i, j);
    if i < j {
        let (l, r) = v.split_at_mut(j);
        (&mut l[i], &mut r[0])
    } else {
        let (l, r) = v.split_at_mut(i);
        (&mut r[0], &mut l[j])
    }
}

//! The circulation as an FMI 2.0 Co-Simulation FMU: variable table and the thin mapping of
//! [`fmi2::FmuModel`] onto [`Circulation`]. Interface names of docs/design.md section 3.

use crate::model::{self as m, Circulation};
use crate::params::{self as P, PARAMS, Range};
use fmi2::bytes::{Reader, put_f64s};
use fmi2::{Context, FmuModel, ModelInfo, StepError, StepOutcome, VarType, Variable};

pub const VR_INPUT0: u32 = 100;
pub const VR_OUTPUT0: u32 = 200;
pub const INPUTS: [&str; 4] = ["p_LV", "p_RV", "p_LA", "p_RA"];

/// Real outputs in value-reference order (VR_OUTPUT0 + index).
pub const OUTPUTS: [(&str, &str, &str); 29] = [
    (
        "V_LV",
        "mL",
        "left ventricular volume from integrating valve flows",
    ),
    ("V_RV", "mL", "right ventricular volume"),
    ("V_LA", "mL", "left atrial volume"),
    ("V_RA", "mL", "right atrial volume"),
    ("V_SysArt", "mL", "systemic arterial volume"),
    ("V_SysVen", "mL", "systemic venous volume"),
    ("V_PulArt", "mL", "pulmonary arterial volume"),
    ("V_PulVen", "mL", "pulmonary venous volume"),
    (
        "p_SysArt",
        "mmHg",
        "proximal systemic arterial pressure pC_SysArt + R_SysArt Q_Aortic",
    ),
    ("p_SysVen", "mmHg", "systemic venous pressure"),
    (
        "p_PulArt",
        "mmHg",
        "proximal pulmonary arterial pressure pC_PulArt + R_PulArt Q_Pulmonary",
    ),
    ("p_PulVen", "mmHg", "pulmonary venous pressure"),
    (
        "Q_Aortic",
        "mL/s",
        "aortic valve flow (the paper's Q_SysArt)",
    ),
    (
        "Q_Pulmonary",
        "mL/s",
        "pulmonary valve flow (the paper's Q_PulArt)",
    ),
    ("Q_Mitral", "mL/s", "mitral valve flow"),
    ("Q_Tricuspid", "mL/s", "tricuspid valve flow"),
    ("zeta_Aortic", "1", "aortic valve state (0 closed, 1 open)"),
    ("zeta_Pulmonary", "1", "pulmonary valve state"),
    ("zeta_Mitral", "1", "mitral valve state"),
    ("zeta_Tricuspid", "1", "tricuspid valve state"),
    (
        "SV_diff",
        "mL",
        "integral of Q_Aortic - Q_Pulmonary since the last cycle end",
    ),
    (
        "V_total",
        "mL",
        "sum of all eight volumes (equals V_Tot to round-off)",
    ),
    (
        "SV_diff_last_cycle",
        "mL",
        "SV_diff at the last cycle end (limit-cycle criterion)",
    ),
    ("Q_SysPer", "mL/s", "systemic peripheral flow"),
    (
        "Q_SysVen",
        "mL/s",
        "systemic venous return into the right atrium",
    ),
    ("Q_PulPer", "mL/s", "pulmonary peripheral flow"),
    (
        "Q_PulVen",
        "mL/s",
        "pulmonary venous return into the left atrium",
    ),
    ("pC_SysArt", "mmHg", "systemic arterial compliance pressure"),
    (
        "pC_PulArt",
        "mmHg",
        "pulmonary arterial compliance pressure",
    ),
];

fn info() -> &'static ModelInfo {
    static INFO: fmi2::statics::UnloadCell<ModelInfo> = fmi2::statics::UnloadCell::new();
    INFO.get_or_init(|| {
        let mut vars = Vec::new();
        for (i, p) in PARAMS.iter().enumerate() {
            let mut v = if p.fixed {
                Variable::fixed_parameter(p.name, i as u32, p.default, p.unit, p.description)
            } else {
                Variable::parameter(p.name, i as u32, p.default, p.unit, p.description)
            };
            v = match p.range {
                Range::Positive => v.positive(),
                Range::NonNegative => v.with_min(0.0),
                Range::Between(a, b) => v.with_range(a, b),
            };
            vars.push(v);
        }
        let starts = [8.0, 4.0, 8.0, 4.0];
        for (i, n) in INPUTS.iter().enumerate() {
            vars.push(Variable::input(n, VR_INPUT0 + i as u32, starts[i], "mmHg", &format!("{} chamber pressure (coupling input; linear over a step with fmi2SetRealInputDerivatives, or held when input_hold = 1)", &n[2..])));
        }
        for (i, (n, u, d)) in OUTPUTS.iter().enumerate() {
            vars.push(Variable::output(n, VR_OUTPUT0 + i as u32, u, d));
        }
        vars.push(Variable::discrete_output("limit_cycle_reached", 0, VarType::Boolean, "true when |SV_diff| < SV_diff_threshold at the last cycle end (the paper's limit-cycle criterion)"));
        vars.push(Variable::discrete_output("cycles_completed", 0, VarType::Integer, "number of cycle ends (multiples of t_cycle) passed"));
        let mut mi = ModelInfo::new(
            "Circulation",
            "circulation",
            "Closed-loop 0D circulation with Mynard/Garcia valve dynamics (Gerach et al. 2021), parameters of Baumgartner et al. tab:CircWholeHeartParameter; chamber pressures in, chamber volumes out",
            vars,
        );
        mi.default_stop_time = 12.0;
        mi.default_step_size = 1e-3;
        mi
    })
}

/// Instance data: the model plus a cache of the last step's sensitivities (not part of the state).
pub struct CirculationFmu {
    pub model: Circulation,
    started: bool,
    tolerance: Option<f64>,
    cache: Option<Vec<Vec<f64>>>,
}

fn output_value(c: &Circulation, i: usize) -> f64 {
    use P::{AORTIC, MITRAL, PULMONARY, TRICUSPID};
    match i {
        0..=7 => c.y[i],
        8 => c.p_sys_art(),
        9 => c.p_sys_ven(),
        10 => c.p_pul_art(),
        11 => c.p_pul_ven(),
        12 => c.y[m::Q + AORTIC],
        13 => c.y[m::Q + PULMONARY],
        14 => c.y[m::Q + MITRAL],
        15 => c.y[m::Q + TRICUSPID],
        16 => c.y[m::ZETA + AORTIC],
        17 => c.y[m::ZETA + PULMONARY],
        18 => c.y[m::ZETA + MITRAL],
        19 => c.y[m::ZETA + TRICUSPID],
        20 => c.y[m::SV_DIFF],
        21 => c.total_volume(),
        22 => c.sv_diff_last,
        23 => c.q_sys_per(),
        24 => c.q_sys_ven(),
        25 => c.q_pul_per(),
        26 => c.q_pul_ven(),
        27 => c.pc_sys_art(),
        _ => c.pc_pul_art(),
    }
}

impl FmuModel for CirculationFmu {
    type State = Circulation;

    fn info() -> &'static ModelInfo {
        info()
    }

    fn instantiate(_ctx: &Context) -> Result<Self, String> {
        Ok(CirculationFmu {
            model: Circulation::new(),
            started: false,
            tolerance: None,
            cache: None,
        })
    }

    fn setup_experiment(
        &mut self,
        _start: f64,
        _stop: Option<f64>,
        tolerance: Option<f64>,
    ) -> Result<(), String> {
        self.tolerance = tolerance;
        Ok(())
    }

    fn exit_initialization_mode(&mut self, ctx: &Context) -> Result<(), String> {
        self.model.initialize()?;
        self.model.rtol = self.tolerance.unwrap_or(self.model.params[P::SOLVER_RTOL]);
        self.started = true;
        ctx.logger.info(&format!(
            "circulation initialized: V_SysVen(0) = {:.3} mL, rtol = {:e}",
            self.model.y[m::V_SYS_VEN],
            self.model.rtol
        ));
        Ok(())
    }

    fn get_real(&self, vr: u32) -> Result<f64, String> {
        let c = &self.model;
        match vr {
            v if (v as usize) < P::N_PARAMS => Ok(c.params[v as usize]),
            v if (VR_INPUT0..VR_INPUT0 + 4).contains(&v) => Ok(c.u[(v - VR_INPUT0) as usize]),
            v if (VR_OUTPUT0..VR_OUTPUT0 + OUTPUTS.len() as u32).contains(&v) => {
                Ok(output_value(c, (v - VR_OUTPUT0) as usize))
            }
            v => Err(format!("unknown Real value reference {v}")),
        }
    }

    fn set_real(&mut self, vr: u32, value: f64) -> Result<(), String> {
        let c = &mut self.model;
        match vr {
            v if (v as usize) < P::N_PARAMS => {
                let i = v as usize;
                if i == P::INPUT_HOLD && value != 0.0 && value != 1.0 {
                    return Err(format!(
                        "parameter input_hold = {value}: allowed are 0 (inputs ramp over a step) and 1 (held)"
                    ));
                }
                let old = c.params[i];
                c.params[i] = value;
                if (P::VALVE0..P::VALVE0 + 20).contains(&i) {
                    let k = (i - P::VALVE0) / 5;
                    // During initialization M_min and M_max may pass through an inconsistent pair;
                    // the pair is checked at fmi2ExitInitializationMode. While stepping it must hold.
                    if self.started
                        && let Err(e) = c.valve(k).validate(P::VALVES[k])
                    {
                        c.params[i] = old;
                        return Err(e);
                    }
                }
                if !self.started {
                    // Keep outputs read during initialization consistent with the initial values.
                    let _ = c.initialize();
                }
                self.cache = None;
                Ok(())
            }
            v if (VR_INPUT0..VR_INPUT0 + 4).contains(&v) => {
                c.u[(v - VR_INPUT0) as usize] = value;
                Ok(())
            }
            v => Err(format!(
                "Real value reference {v} is not a parameter or input"
            )),
        }
    }

    fn get_boolean(&self, vr: u32) -> Result<bool, String> {
        match vr {
            0 => Ok(self.model.limit_cycle_reached),
            v => Err(format!("unknown Boolean value reference {v}")),
        }
    }

    fn get_integer(&self, vr: u32) -> Result<i32, String> {
        match vr {
            0 => Ok(self.model.cycles as i32),
            v => Err(format!("unknown Integer value reference {v}")),
        }
    }

    fn do_step(&mut self, t: f64, h: f64, _ctx: &Context) -> Result<StepOutcome, StepError> {
        self.cache = None;
        self.model.step(t, h).map_err(StepError::Discard)?;
        Ok(StepOutcome::Continue)
    }

    fn set_real_input_derivative(&mut self, vr: u32, order: i32, value: f64) -> Result<(), String> {
        if order != 1 {
            return Err(format!(
                "only first-order input derivatives are supported (maxInputDerivativeOrder 1), got order {order}"
            ));
        }
        let i = vr
            .checked_sub(VR_INPUT0)
            .filter(|i| *i < 4)
            .ok_or_else(|| format!("value reference {vr} is not an input"))?;
        self.model.du[i as usize] = value;
        Ok(())
    }

    /// d y(t+h) / d u(t+h) of the step just taken (docs/design.md section 2 convention), for any real
    /// outputs with respect to the pressure inputs.
    fn directional_derivative(
        &mut self,
        unknowns: &[u32],
        knowns: &[u32],
        seed: &[f64],
        out: &mut [f64],
    ) -> Result<(), String> {
        let mut kin = Vec::new();
        for &k in knowns {
            let i = k.checked_sub(VR_INPUT0).filter(|i| *i < 4).ok_or_else(|| format!("known value reference {k} is not one of the inputs p_LV, p_RV, p_LA, p_RA (vr 100-103)"))?;
            kin.push(i as usize);
        }
        let mut uix = Vec::new();
        for &u in unknowns {
            let i = u
                .checked_sub(VR_OUTPUT0)
                .filter(|i| (*i as usize) < OUTPUTS.len())
                .ok_or_else(|| {
                    format!(
                        "unknown value reference {u} is not a Real output (vr 200-{})",
                        VR_OUTPUT0 as usize + OUTPUTS.len() - 1
                    )
                })?;
            uix.push(i as usize);
        }
        if self.cache.is_none() {
            let all = |c: &Circulation| {
                (0..OUTPUTS.len())
                    .map(|i| output_value(c, i))
                    .collect::<Vec<f64>>()
            };
            self.cache = Some(self.model.input_sensitivities(&[0, 1, 2, 3], &all)?);
        }
        let cols = self.cache.as_ref().unwrap();
        for (o, &ui) in out.iter_mut().zip(&uix) {
            *o = kin.iter().zip(seed).map(|(&ki, s)| s * cols[ki][ui]).sum();
        }
        Ok(())
    }

    fn save_state(&self) -> Circulation {
        self.model.clone()
    }

    /// The parameters (fixed after initialization) and the tolerance stay the instance's own: a
    /// state from another run (`cosim run --from`, e.g. the control's limit cycle for an
    /// ablation case) brings the dynamic state, never the other run's parameters. Within a run
    /// this is the same as restoring them.
    fn restore_state(&mut self, s: &Circulation) {
        let params = std::mem::take(&mut self.model.params);
        let rtol = self.model.rtol;
        self.model = s.clone();
        if params.len() == self.model.params.len() {
            self.model.params = params;
            self.model.rtol = rtol;
        }
        self.cache = None;
        self.started = true;
    }

    fn check_state(&self, s: &Circulation) -> Result<(), String> {
        if s.params.len() != self.model.params.len() {
            return Err(format!(
                "the state has {} parameters, this circulation {}",
                s.params.len(),
                self.model.params.len()
            ));
        }
        Ok(())
    }

    fn serialize_state(c: &Circulation) -> Vec<u8> {
        let mut o = Vec::new();
        put_f64s(&mut o, &c.params);
        put_f64s(&mut o, &c.y);
        put_f64s(&mut o, &c.u);
        put_f64s(&mut o, &c.du);
        put_f64s(&mut o, &c.h_next);
        put_f64s(
            &mut o,
            &[
                c.limit_cycle_reached as u8 as f64,
                c.sv_diff_last,
                c.cycles as f64,
                c.rtol,
            ],
        );
        let s = &c.stats;
        put_f64s(
            &mut o,
            &[
                s.steps as f64,
                s.rejected as f64,
                s.newton_iterations as f64,
                s.newton_failures as f64,
                s.rhs_evaluations as f64,
                s.factorizations as f64,
            ],
        );
        for k in 0..2 {
            put_f64s(&mut o, &c.cache_av[k].to_vec());
            put_f64s(&mut o, &c.cache_out[k].to_vec());
        }
        match &c.last {
            None => put_f64s(&mut o, &[]),
            Some(r) => {
                let mut head = vec![r.t, r.h, r.limit_cycle0 as u8 as f64, r.sv_last0];
                head.extend_from_slice(&r.u0);
                head.extend_from_slice(&r.du);
                head.extend_from_slice(&r.h_next0);
                put_f64s(&mut o, &head);
                put_f64s(&mut o, &r.y0);
                for s in &r.steps {
                    put_f64s(&mut o, s);
                }
            }
        }
        o
    }

    fn deserialize_state(b: &[u8]) -> Result<Circulation, String> {
        let mut r = Reader::new(b);
        let fixed = |v: Vec<f64>, n: usize, what: &str| -> Result<Vec<f64>, String> {
            if v.len() == n {
                Ok(v)
            } else {
                Err(format!(
                    "serialized circulation state: {what} has {} values, expected {n}",
                    v.len()
                ))
            }
        };
        let mut c = Circulation::new();
        c.params = fixed(r.f64s()?, P::N_PARAMS, "params")?;
        c.y.copy_from_slice(&fixed(r.f64s()?, m::N_STATES, "states")?);
        c.u.copy_from_slice(&fixed(r.f64s()?, 4, "inputs")?);
        c.du.copy_from_slice(&fixed(r.f64s()?, 4, "input derivatives")?);
        c.h_next
            .copy_from_slice(&fixed(r.f64s()?, 4, "step sizes")?);
        let f = fixed(r.f64s()?, 4, "flags")?;
        c.limit_cycle_reached = f[0] != 0.0;
        c.sv_diff_last = f[1];
        c.cycles = f[2] as u32;
        c.rtol = f[3];
        let s = fixed(r.f64s()?, 6, "stats")?;
        c.stats = crate::radau::Stats {
            steps: s[0] as u64,
            rejected: s[1] as u64,
            newton_iterations: s[2] as u64,
            newton_failures: s[3] as u64,
            rhs_evaluations: s[4] as u64,
            factorizations: s[5] as u64,
        };
        for k in 0..2 {
            c.cache_av[k] = crate::radau::Cache::from_slice(&r.f64s()?)?;
            c.cache_out[k] = crate::radau::Cache::from_slice(&r.f64s()?)?;
        }
        let head = r.f64s()?;
        c.last = if head.is_empty() {
            None
        } else {
            let head = fixed(head, 16, "step record")?;
            let y0: [f64; m::N_STATES] = fixed(r.f64s()?, m::N_STATES, "step record states")?
                .try_into()
                .unwrap();
            let steps = [r.f64s()?, r.f64s()?, r.f64s()?, r.f64s()?];
            Some(m::StepRecord {
                t: head[0],
                h: head[1],
                limit_cycle0: head[2] != 0.0,
                sv_last0: head[3],
                u0: head[4..8].try_into().unwrap(),
                du: head[8..12].try_into().unwrap(),
                h_next0: head[12..16].try_into().unwrap(),
                y0,
                steps,
            })
        };
        r.done()?;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variable_table_is_valid_and_complete() {
        let i = info();
        i.validate().unwrap();
        for n in [
            "R_SysArt",
            "C_SysArt",
            "V_SysArtUnstr",
            "R_SysPer",
            "R_SysVen",
            "C_SysVen",
            "V_SysVenUnstr",
            "R_PulArt",
            "C_PulArt",
            "V_PulArtUnstr",
            "R_PulPer",
            "R_PulVen",
            "C_PulVen",
            "V_PulVenUnstr",
            "rho_Blood",
            "t_cycle",
            "SV_diff_threshold",
            "V_Tot",
            "V_SysArt_0",
            "V_PulArt_0",
            "V_PulVen_0",
            "V_LV_0",
            "V_RV_0",
            "V_LA_0",
            "V_RA_0",
            "p_LV",
            "p_RV",
            "p_LA",
            "p_RA",
            "V_LV",
            "V_RV",
            "V_LA",
            "V_RA",
            "V_SysArt",
            "V_SysVen",
            "V_PulArt",
            "V_PulVen",
            "p_SysArt",
            "p_SysVen",
            "p_PulArt",
            "p_PulVen",
            "Q_Aortic",
            "Q_Pulmonary",
            "Q_Mitral",
            "Q_Tricuspid",
            "zeta_Aortic",
            "zeta_Pulmonary",
            "zeta_Mitral",
            "zeta_Tricuspid",
            "SV_diff",
            "limit_cycle_reached",
            "V_total",
        ] {
            assert!(i.by_name(n).is_some(), "missing {n}");
        }
        for v in P::VALVES {
            for f in ["A_Ref", "M_max", "M_min", "K_o", "K_c"] {
                assert!(i.by_name(&format!("{v}_{f}")).is_some());
            }
            assert!(
                i.by_name(&format!("Q_{v}_0")).is_some()
                    && i.by_name(&format!("zeta_{v}_0")).is_some()
            );
        }
        let xml = fmi2::xml::model_description(i);
        assert!(xml.contains(r#"name="Aortic_M_max""#) && xml.contains(r#"start="0.95""#));
    }

    #[test]
    fn serialization_round_trip_after_steps() {
        let mut c = Circulation::new();
        c.u = [10.0, 5.0, 8.0, 4.0];
        c.du = [100.0, 10.0, 0.0, 0.0];
        c.step(0.0, 1e-3).unwrap();
        let b = CirculationFmu::serialize_state(&c);
        let d = CirculationFmu::deserialize_state(&b).unwrap();
        assert_eq!(c, d);
        assert!(CirculationFmu::deserialize_state(&b[..b.len() - 3]).is_err());
    }
}

//! Parameters of the closed-loop circulation: the paper's tab:CircWholeHeartParameter (model) and
//! tab:circInitial (initial values), plus the limit-cycle check and the solver tolerance.
//! This table is the single source of the FMI parameters (names, units, start values, ranges).

/// How a parameter may be valued.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Range {
    Positive,
    NonNegative,
    /// Closed interval.
    Between(f64, f64),
}

#[derive(Clone, Copy, Debug)]
pub struct ParamDef {
    pub name: &'static str,
    pub default: f64,
    pub unit: &'static str,
    pub description: &'static str,
    pub range: Range,
    /// Only settable before initialization (initial values).
    pub fixed: bool,
}

const fn p(
    name: &'static str,
    default: f64,
    unit: &'static str,
    description: &'static str,
    range: Range,
) -> ParamDef {
    ParamDef {
        name,
        default,
        unit,
        description,
        range,
        fixed: false,
    }
}
const fn init(
    name: &'static str,
    default: f64,
    unit: &'static str,
    description: &'static str,
    range: Range,
) -> ParamDef {
    ParamDef {
        name,
        default,
        unit,
        description,
        range,
        fixed: true,
    }
}

use Range::*;

/// Valve order used everywhere in this crate.
pub const VALVES: [&str; 4] = ["Mitral", "Tricuspid", "Aortic", "Pulmonary"];
pub const MITRAL: usize = 0;
pub const TRICUSPID: usize = 1;
pub const AORTIC: usize = 2;
pub const PULMONARY: usize = 3;

// Indices into the parameter vector (same order as PARAMS).
pub const R_SYS_ART: usize = 0;
pub const C_SYS_ART: usize = 1;
pub const V_SYS_ART_UNSTR: usize = 2;
pub const R_SYS_PER: usize = 3;
pub const R_SYS_VEN: usize = 4;
pub const C_SYS_VEN: usize = 5;
pub const V_SYS_VEN_UNSTR: usize = 6;
pub const R_PUL_ART: usize = 7;
pub const C_PUL_ART: usize = 8;
pub const V_PUL_ART_UNSTR: usize = 9;
pub const R_PUL_PER: usize = 10;
pub const R_PUL_VEN: usize = 11;
pub const C_PUL_VEN: usize = 12;
pub const V_PUL_VEN_UNSTR: usize = 13;
pub const RHO_BLOOD: usize = 14;
/// First valve parameter; valve k, field j (A_Ref, M_max, M_min, K_o, K_c) at VALVE0 + 5 k + j.
pub const VALVE0: usize = 15;
pub const T_CYCLE: usize = 35;
pub const SV_DIFF_THRESHOLD: usize = 36;
pub const SOLVER_RTOL: usize = 37;
pub const V_TOT: usize = 38;
pub const V_SYS_ART_0: usize = 39;
pub const V_PUL_ART_0: usize = 40;
pub const V_PUL_VEN_0: usize = 41;
pub const V_LV_0: usize = 42;
pub const V_RV_0: usize = 43;
pub const V_LA_0: usize = 44;
pub const V_RA_0: usize = 45;
/// Q_<Valve>_0 at Q0 + k, zeta_<Valve>_0 at ZETA0 + k.
pub const Q0: usize = 46;
pub const ZETA0: usize = 50;
/// 0: inputs ramp over a step; 1: held at their set value (see the table entry).
pub const INPUT_HOLD: usize = 54;
/// c in L dQ/dt = dp - R Q - B Q |Q| - c (dL/dt) Q (valve.rs): 0 the paper's, 1 momentum form.
pub const VALVE_INERTANCE_FORM: usize = 55;
pub const N_PARAMS: usize = 56;

const RES: &str = "mmHg.s/mL";
const COMP: &str = "mL/mmHg";

pub const PARAMS: [ParamDef; N_PARAMS] = [
    p(
        "R_SysArt",
        0.03,
        RES,
        "systemic arterial resistance (tab:CircWholeHeartParameter)",
        Positive,
    ),
    p(
        "C_SysArt",
        3.0,
        COMP,
        "systemic arterial compliance",
        Positive,
    ),
    p(
        "V_SysArtUnstr",
        800.0,
        "mL",
        "unstressed systemic arterial volume",
        NonNegative,
    ),
    p(
        "R_SysPer",
        0.6,
        RES,
        "systemic peripheral resistance",
        Positive,
    ),
    p(
        "R_SysVen",
        0.03,
        RES,
        "systemic venous resistance",
        Positive,
    ),
    p(
        "C_SysVen",
        150.0,
        COMP,
        "systemic venous compliance",
        Positive,
    ),
    p(
        "V_SysVenUnstr",
        2850.0,
        "mL",
        "unstressed systemic venous volume",
        NonNegative,
    ),
    p(
        "R_PulArt",
        0.02,
        RES,
        "pulmonary arterial resistance",
        Positive,
    ),
    p(
        "C_PulArt",
        10.0,
        COMP,
        "pulmonary arterial compliance",
        Positive,
    ),
    p(
        "V_PulArtUnstr",
        150.0,
        "mL",
        "unstressed pulmonary arterial volume",
        NonNegative,
    ),
    p(
        "R_PulPer",
        0.07,
        RES,
        "pulmonary peripheral resistance",
        Positive,
    ),
    p(
        "R_PulVen",
        0.03,
        RES,
        "pulmonary venous resistance",
        Positive,
    ),
    p(
        "C_PulVen",
        15.0,
        COMP,
        "pulmonary venous compliance",
        Positive,
    ),
    p(
        "V_PulVenUnstr",
        200.0,
        "mL",
        "unstressed pulmonary venous volume",
        NonNegative,
    ),
    p("rho_Blood", 1060.0, "kg/m3", "blood density", Positive),
    // Mitral
    p(
        "Mitral_A_Ref",
        15.0,
        "cm2",
        "mitral valve reference area",
        Positive,
    ),
    p(
        "Mitral_M_max",
        0.7,
        "1",
        "mitral valve maximum area ratio",
        Between(0.0, 1.0),
    ),
    p(
        "Mitral_M_min",
        0.001,
        "1",
        "mitral valve minimum area ratio",
        Between(0.0, 1.0),
    ),
    p(
        "Mitral_K_o",
        15.0,
        "1/(mmHg.s)",
        "mitral valve opening rate coefficient",
        Positive,
    ),
    p(
        "Mitral_K_c",
        3.0,
        "1/(mmHg.s)",
        "mitral valve closing rate coefficient",
        Positive,
    ),
    // Tricuspid
    p(
        "Tricuspid_A_Ref",
        15.0,
        "cm2",
        "tricuspid valve reference area",
        Positive,
    ),
    p(
        "Tricuspid_M_max",
        0.7,
        "1",
        "tricuspid valve maximum area ratio",
        Between(0.0, 1.0),
    ),
    p(
        "Tricuspid_M_min",
        0.001,
        "1",
        "tricuspid valve minimum area ratio",
        Between(0.0, 1.0),
    ),
    p(
        "Tricuspid_K_o",
        20.0,
        "1/(mmHg.s)",
        "tricuspid valve opening rate coefficient",
        Positive,
    ),
    p(
        "Tricuspid_K_c",
        6.0,
        "1/(mmHg.s)",
        "tricuspid valve closing rate coefficient",
        Positive,
    ),
    // Aortic
    p(
        "Aortic_A_Ref",
        7.0,
        "cm2",
        "aortic valve reference area",
        Positive,
    ),
    p(
        "Aortic_M_max",
        0.95,
        "1",
        "aortic valve maximum area ratio",
        Between(0.0, 1.0),
    ),
    p(
        "Aortic_M_min",
        0.001,
        "1",
        "aortic valve minimum area ratio",
        Between(0.0, 1.0),
    ),
    p(
        "Aortic_K_o",
        10.0,
        "1/(mmHg.s)",
        "aortic valve opening rate coefficient",
        Positive,
    ),
    p(
        "Aortic_K_c",
        6.0,
        "1/(mmHg.s)",
        "aortic valve closing rate coefficient",
        Positive,
    ),
    // Pulmonary
    p(
        "Pulmonary_A_Ref",
        7.0,
        "cm2",
        "pulmonary valve reference area",
        Positive,
    ),
    p(
        "Pulmonary_M_max",
        0.7,
        "1",
        "pulmonary valve maximum area ratio",
        Between(0.0, 1.0),
    ),
    p(
        "Pulmonary_M_min",
        0.001,
        "1",
        "pulmonary valve minimum area ratio",
        Between(0.0, 1.0),
    ),
    p(
        "Pulmonary_K_o",
        20.0,
        "1/(mmHg.s)",
        "pulmonary valve opening rate coefficient",
        Positive,
    ),
    p(
        "Pulmonary_K_c",
        10.0,
        "1/(mmHg.s)",
        "pulmonary valve closing rate coefficient",
        Positive,
    ),
    p(
        "t_cycle",
        1.2,
        "s",
        "cycle length for the limit-cycle check (paper: 50 bpm)",
        Positive,
    ),
    p(
        "SV_diff_threshold",
        1.0,
        "mL",
        "limit cycle reached when |SV_diff| at a cycle end is below this",
        Positive,
    ),
    init(
        "solver_rtol",
        1e-8,
        "1",
        "relative tolerance of the internal Radau IIA integrator (fmi2SetupExperiment's tolerance overrides it)",
        Between(1e-14, 1e-2),
    ),
    init(
        "V_Tot",
        5680.0,
        "mL",
        "total blood volume (tab:circInitial); V_SysVen(0) = V_Tot - all other initial volumes",
        Positive,
    ),
    init(
        "V_SysArt_0",
        1064.2,
        "mL",
        "initial systemic arterial volume",
        NonNegative,
    ),
    init(
        "V_PulArt_0",
        294.16,
        "mL",
        "initial pulmonary arterial volume",
        NonNegative,
    ),
    init(
        "V_PulVen_0",
        344.39,
        "mL",
        "initial pulmonary venous volume",
        NonNegative,
    ),
    init(
        "V_LV_0",
        85.0,
        "mL",
        "initial LV volume (the master sets it from the heart at the diastatic pressure; default: lumped LV at 8 mmHg)",
        NonNegative,
    ),
    init(
        "V_RV_0",
        90.0,
        "mL",
        "initial RV volume (default: lumped RV at 4 mmHg)",
        NonNegative,
    ),
    init(
        "V_LA_0",
        65.538_461_538_461_54,
        "mL",
        "initial LA volume (default: lumped LA at 8 mmHg)",
        NonNegative,
    ),
    init(
        "V_RA_0",
        44.0,
        "mL",
        "initial RA volume (default: lumped RA at 4 mmHg)",
        NonNegative,
    ),
    init(
        "Q_Mitral_0",
        0.0,
        "mL/s",
        "initial mitral valve flow",
        Between(-1e6, 1e6),
    ),
    init(
        "Q_Tricuspid_0",
        0.0,
        "mL/s",
        "initial tricuspid valve flow",
        Between(-1e6, 1e6),
    ),
    init(
        "Q_Aortic_0",
        0.0,
        "mL/s",
        "initial aortic valve flow (the paper's Q_SysArt)",
        Between(-1e6, 1e6),
    ),
    init(
        "Q_Pulmonary_0",
        0.0,
        "mL/s",
        "initial pulmonary valve flow (the paper's Q_PulArt)",
        Between(-1e6, 1e6),
    ),
    init(
        "zeta_Mitral_0",
        0.0,
        "1",
        "initial mitral valve state",
        Between(0.0, 1.0),
    ),
    init(
        "zeta_Tricuspid_0",
        0.0,
        "1",
        "initial tricuspid valve state",
        Between(0.0, 1.0),
    ),
    init(
        "zeta_Aortic_0",
        0.0,
        "1",
        "initial aortic valve state",
        Between(0.0, 1.0),
    ),
    init(
        "zeta_Pulmonary_0",
        0.0,
        "1",
        "initial pulmonary valve state",
        Between(0.0, 1.0),
    ),
    p(
        "input_hold",
        0.0,
        "1",
        "how the pressure inputs run over a communication step, 0 or 1. 0: linear ramp from the value set at t with the slope of fmi2SetRealInputDerivatives; directional derivatives are d y(t+h) / d u(t+h) with u(t) fixed. 1: the value set is held over the step (input derivatives ignored); directional derivatives are d y(t+h) / d u for the held u (the master's [coupling] inputs = \"held\")",
        Between(0.0, 1.0),
    ),
    p(
        "valve_inertance_form",
        0.0,
        "1",
        "c in the valve flow equation L dQ/dt = dp - R Q - B Q|Q| - c (dL/dt) Q, L = 2 pi rho / sqrt(A_eff) (issue 15). 0: the paper's L(zeta) dQ/dt (a closing valve adds (1/2) L' Q^2 of kinetic energy to the blood column); 0.5: the kinetic energy (1/2) L Q^2 changes only by the flow work and the Bernoulli loss; 1: momentum form d(L Q)/dt = dp - R Q - B Q|Q| (a closing valve dissipates (1/2) L' Q^2)",
        Between(0.0, 1.0),
    ),
];

pub fn defaults() -> Vec<f64> {
    PARAMS.iter().map(|p| p.default).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_constants_match_names() {
        assert_eq!(PARAMS[R_SYS_ART].name, "R_SysArt");
        assert_eq!(PARAMS[RHO_BLOOD].name, "rho_Blood");
        assert_eq!(PARAMS[VALVE0 + 5 * PULMONARY + 4].name, "Pulmonary_K_c");
        assert_eq!(PARAMS[VALVE0 + 5 * AORTIC + 1].name, "Aortic_M_max");
        assert_eq!(PARAMS[T_CYCLE].name, "t_cycle");
        assert_eq!(PARAMS[SOLVER_RTOL].name, "solver_rtol");
        assert_eq!(PARAMS[V_TOT].name, "V_Tot");
        assert_eq!(PARAMS[V_RA_0].name, "V_RA_0");
        assert_eq!(PARAMS[Q0 + AORTIC].name, "Q_Aortic_0");
        assert_eq!(PARAMS[ZETA0 + PULMONARY].name, "zeta_Pulmonary_0");
        assert_eq!(PARAMS[INPUT_HOLD].name, "input_hold");
        assert_eq!(PARAMS[VALVE_INERTANCE_FORM].name, "valve_inertance_form");
        for (k, v) in VALVES.iter().enumerate() {
            assert!(PARAMS[VALVE0 + 5 * k].name.starts_with(v));
        }
    }
}

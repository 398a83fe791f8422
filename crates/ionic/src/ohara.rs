//! O'Hara, Virag, Varro & Rudy 2011 human ventricular cell (endo, mid, epi), from
//! `tests/reference/cellml/ohara_rudy_2011_endo.cellml` (the epi file differs only in `celltype`):
//!
//! ```text
//!   dV/dt = -(I_Na + I_NaL + I_to + I_CaL + I_CaNa + I_CaK + I_Kr + I_Ks + I_K1 + I_NaCa,i + I_NaCa,ss
//!             + I_NaK + I_Nab + I_Kb + I_pCa + I_Cab + i_stim)
//! ```
//!
//! 41 states, currents in A/F, i_stim also in dK_i/dt as in the file. `celltype` is a parameter
//! (0 endo, 1 epi, 2 mid), as in the file's equations.
//!
//! The paper's ventricular model ("ORd with the Passini et al. 2016 INa and the Dutta et al.
//! scalings", carried by `tests/reference/ode/ORdmm.ode`) is the same equations with these parameter
//! values (`OHara::paper`), applied to the CellML ORd 2011 and nothing else changed:
//!
//! | change | CellML ORd 2011 | paper variant (ORdmm.ode) |
//! | --- | --- | --- |
//! | INa m_ss = 1/(1+exp(-(V+mssV1)/mssV2)) | mssV1 = 39.57, mssV2 = 9.871 | 39.57 + 9.4 = 48.97, 7.5 |
//! | INa h_ss = j_ss = 1/(1+exp((V+hssV1)/hssV2)) | hssV1 = 82.9, hssV2 = 6.086 | 78.5, 6.22 |
//! | INa h_ss,p = 1/(1+exp((V+hssV1+hssp_shift)/hssV2)) | 82.9 + 6.2 = 89.1, 6.086 | 78.5 + 6.2 = 84.7, 6.22 |
//! | GNa | 75 | 31 |
//! | GKr_b (Dutta) | 0.046 | x 1.119 |
//! | GKs_b (Dutta) | 0.0034 | x 1.648 |
//! | GK1_b (Dutta) | 0.1908 | x 1.414 |
//! | PCa_b (ICaL, and thereby PCaNa, PCaK) (Dutta) | 1e-4 | x 1.018 |
//! | GNaL_b (Dutta) | 0.0075 | x 2.274 |
//!
//! The generator rewrote the file's hssp (hard-coded 89.1 and 6.086) in terms of hssV1, hssV2 and
//! hssp_shift = 6.2, which reproduces the file exactly and makes the Passini hssp a parameter change.
//! Not taken from ORdmm.ode: its Land mechanics, its sex/heart-failure/drug factors (all 1 there),
//! its tiF/tiS operator precedence (a difference from ORd for epi only) and its INaK constants (the
//! CellML's original ones are kept).
use crate::generated::ohara2011 as g;
pub use crate::generated::ohara2011::Ohara2011Params;

/// ORd cell type (the file's `celltype` parameter).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CellType {
    Endo,
    Epi,
    Mid,
}

impl CellType {
    /// The file's `celltype` code: 0 endo, 1 epi, 2 mid.
    pub fn code(self) -> f64 {
        match self {
            CellType::Endo => 0.0,
            CellType::Epi => 1.0,
            CellType::Mid => 2.0,
        }
    }
    fn suffix(self) -> &'static str {
        match self {
            CellType::Endo => "endo",
            CellType::Epi => "epi",
            CellType::Mid => "mid",
        }
    }
}

/// Passini et al. 2016 INa and Dutta et al. 2016 conductance factors, as in ORdmm.ode.
pub mod paper_changes {
    pub const GNA: f64 = 31.0;
    pub const MSS_V1: f64 = 39.57 + 9.4;
    pub const MSS_V2: f64 = 7.5;
    pub const HSS_V1: f64 = 78.5;
    pub const HSS_V2: f64 = 6.22;
    pub const HSSP_SHIFT: f64 = 6.2;
    pub const SCALE_IKR: f64 = 1.119;
    pub const SCALE_IKS: f64 = 1.648;
    pub const SCALE_IK1: f64 = 1.414;
    pub const SCALE_ICAL: f64 = 1.018;
    pub const SCALE_INAL: f64 = 2.274;
}

/// The ORd model: name, parameters.
#[derive(Clone, Debug)]
pub struct OHara {
    name: String,
    pub params: Ohara2011Params,
}

impl OHara {
    /// Unmodified ORd 2011 as in the CellML files (`ohara2011-<type>`).
    pub fn ord2011(cell: CellType) -> Self {
        let params = Ohara2011Params {
            celltype: cell.code(),
            ..Default::default()
        };
        Self {
            name: format!("ohara2011-{}", cell.suffix()),
            params,
        }
    }

    /// The paper's variant (`ohara-<type>`): ORd 2011 with the Passini INa and Dutta scalings.
    pub fn paper(cell: CellType) -> Self {
        use paper_changes as c;
        let mut p = Self::ord2011(cell).params;
        p.GNa = c::GNA;
        p.mssV1 = c::MSS_V1;
        p.mssV2 = c::MSS_V2;
        p.hssV1 = c::HSS_V1;
        p.hssV2 = c::HSS_V2;
        p.hssp_shift = c::HSSP_SHIFT;
        p.GKr_b *= c::SCALE_IKR;
        p.GKs_b *= c::SCALE_IKS;
        p.GK1_b *= c::SCALE_IK1;
        p.PCa_b *= c::SCALE_ICAL;
        p.GNaL_b *= c::SCALE_INAL;
        Self {
            name: format!("ohara-{}", cell.suffix()),
            params: p,
        }
    }

    /// A model with the given name and parameters (e.g. a drug block as a value).
    pub fn with_params(name: &str, params: Ohara2011Params) -> Self {
        Self {
            name: name.to_string(),
            params,
        }
    }
}

impl_ionic_model!(OHara, name_field = name);

/// Bound of `step` (Rush-Larsen + forward Euler): the largest dt of 0.01, 0.02, 0.025, 0.05, 0.1
/// with APD90 within 2 ms of the converged value over 3 beats (`examples/stability.rs`; no step up
/// to 0.5 ms diverges). RL2 (`step_rl2`) is good to 0.1 ms.
pub const MAX_DT: f64 = 0.025;

#[cfg(test)]
mod tests {
    //! Each Passini/Dutta change is present: the INa steady-state curves of the variant follow the
    //! formulas of ORdmm.ode and those of ORd 2011 the CellML ones (read back from the model's
    //! rates: x_inf = x - f / b for a gate f = (x_inf - x) / tau, b = -1 / tau), and the conductance
    //! factors are the ones in tests/reference/ode/ORdmm.ode (parsed from the file; missing: fails).
    use super::*;
    use crate::IonicModel;

    fn index(name: &str) -> usize {
        g::STATE_NAMES.iter().position(|s| *s == name).unwrap()
    }

    /// Steady state of gate `name` at membrane potential v.
    fn x_inf(m: &OHara, name: &str, v: f64) -> f64 {
        let mut y = g::INITIAL_STATE;
        y[g::V_INDEX] = v;
        let (mut dy, mut b) = ([0.0; g::N_STATES], [0.0; g::N_STATES]);
        m.rates(&y, 0.0, &mut dy, &mut b);
        let k = index(name);
        assert!(b[k] < 0.0, "{name} is not a Rush-Larsen gate");
        y[k] - dy[k] / b[k]
    }

    fn boltz(v: f64, v_half: f64, slope: f64) -> f64 {
        1.0 / (1.0 + ((v + v_half) / slope).exp())
    }

    #[test]
    fn passini_ina_steady_states() {
        for cell in [CellType::Endo, CellType::Epi, CellType::Mid] {
            let ord = OHara::ord2011(cell);
            let pas = OHara::paper(cell);
            for i in 0..=24 {
                let v = -120.0 + 6.0 * i as f64;
                // ORdmm.ode: mss = 1/(1+exp(-(v+39.57+9.4)/7.5)), hss = 1/(1+exp((v+78.5)/6.22)),
                // jss = hss, hssp = 1/(1+exp((v+78.5+6.2)/6.22))
                let close = |a: f64, b: f64| (a - b).abs() < 1e-12 * (1.0 + b.abs());
                assert!(close(
                    x_inf(&pas, "INa.m", v),
                    1.0 / (1.0 + (-(v + 39.57 + 9.4) / 7.5).exp())
                ));
                for h in ["INa.hf", "INa.hs", "INa.j", "INa.jp"] {
                    assert!(close(x_inf(&pas, h, v), boltz(v, 78.5, 6.22)), "{h} at {v}");
                }
                assert!(close(x_inf(&pas, "INa.hsp", v), boltz(v, 78.5 + 6.2, 6.22)));
                // CellML ORd 2011: mss = 1/(1+exp(-(v+39.57)/9.871)), hss (82.9, 6.086), hssp (89.1, 6.086)
                assert!(close(
                    x_inf(&ord, "INa.m", v),
                    1.0 / (1.0 + (-(v + 39.57) / 9.871).exp())
                ));
                for h in ["INa.hf", "INa.hs", "INa.j", "INa.jp"] {
                    assert!(
                        close(x_inf(&ord, h, v), boltz(v, 82.9, 6.086)),
                        "{h} at {v}"
                    );
                }
                assert!(close(x_inf(&ord, "INa.hsp", v), boltz(v, 89.1, 6.086)));
            }
        }
    }

    /// The factor `name = value` (or `name=value`) of the repository's copy of ORdmm.ode
    /// (tests/reference/ode/); a missing file fails the test.
    fn ordmm(name: &str) -> f64 {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../tests/reference/ode/ORdmm.ode"
        );
        let text = std::fs::read_to_string(path)
            .unwrap_or_else(|e| panic!("{path}: {e} (the reference copy of ORdmm.ode)"));
        for line in text.lines() {
            let l: String = line.chars().filter(|c| !c.is_whitespace()).collect();
            if let Some(rest) = l.strip_prefix(&format!("{name}=")) {
                let num: String = rest
                    .chars()
                    .take_while(|c| c.is_ascii_digit() || *c == '.')
                    .collect();
                return num
                    .parse()
                    .unwrap_or_else(|e| panic!("ORdmm.ode: {name} = {rest}: {e}"));
            }
        }
        panic!("{name} not in ORdmm.ode")
    }

    #[test]
    fn dutta_scalings_and_gna() {
        let file = [
            ("scale_IKr", paper_changes::SCALE_IKR),
            ("scale_IKs", paper_changes::SCALE_IKS),
            ("scale_IK1", paper_changes::SCALE_IK1),
            ("scale_ICaL", paper_changes::SCALE_ICAL),
            ("scale_INaL", paper_changes::SCALE_INAL),
            ("GNa", paper_changes::GNA),
        ];
        for (name, ours) in file {
            assert_eq!(ordmm(name), ours, "{name}");
        }
        for cell in [CellType::Endo, CellType::Epi, CellType::Mid] {
            let o = OHara::ord2011(cell).params;
            let p = OHara::paper(cell).params;
            let r = |a: f64, b: f64| a / b;
            assert!((r(p.GKr_b, o.GKr_b) - 1.119).abs() < 1e-12);
            assert!((r(p.GKs_b, o.GKs_b) - 1.648).abs() < 1e-12);
            assert!((r(p.GK1_b, o.GK1_b) - 1.414).abs() < 1e-12);
            assert!((r(p.PCa_b, o.PCa_b) - 1.018).abs() < 1e-12);
            assert!((r(p.GNaL_b, o.GNaL_b) - 2.274).abs() < 1e-12);
            assert_eq!((o.GNa, p.GNa), (75.0, 31.0));
            // Nothing else changed: every other field is equal.
            let mut q = p.clone();
            q.GKr_b = o.GKr_b;
            q.GKs_b = o.GKs_b;
            q.GK1_b = o.GK1_b;
            q.PCa_b = o.PCa_b;
            q.GNaL_b = o.GNaL_b;
            q.GNa = o.GNa;
            q.mssV1 = o.mssV1;
            q.mssV2 = o.mssV2;
            q.hssV1 = o.hssV1;
            q.hssV2 = o.hssV2;
            assert_eq!(q, o);
        }
    }

    /// The ICaL scaling reaches ICaNa and ICaK too (PCaNa = 0.00125 PCa, PCaK = 3.574e-4 PCa):
    /// at a state with CaMK inactive the whole L-type current, read from dV/dt with and without
    /// PCa, scales by exactly 1.018.
    #[test]
    fn ical_scaling_reaches_the_whole_l_type_current() {
        let ord = OHara::ord2011(CellType::Endo);
        let mut y = g::INITIAL_STATE;
        y[g::V_INDEX] = 10.0;
        y[index("ICaL.d")] = 0.8;
        let dvdt = |p: &Ohara2011Params| {
            let mut dy = [0.0; g::N_STATES];
            p.derivatives(&y, 0.0, &mut dy);
            dy[g::V_INDEX]
        };
        let without = Ohara2011Params {
            PCa_b: 0.0,
            ..ord.params.clone()
        };
        let scaled = Ohara2011Params {
            PCa_b: ord.params.PCa_b * 1.018,
            ..ord.params.clone()
        };
        let l_ord = dvdt(&ord.params) - dvdt(&without);
        let l_scaled = dvdt(&scaled) - dvdt(&without);
        assert!(
            l_ord.abs() > 1.0,
            "L-type current too small to test: {l_ord}"
        );
        assert!(
            (l_scaled / l_ord - 1.018).abs() < 1e-9,
            "{}",
            l_scaled / l_ord
        );
    }
}

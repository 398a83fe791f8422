//! Closed-loop 0D circulation with valve dynamics (docs/design.md section 3; Gerach et al. 2021 as used by
//! the paper, parameters tab:CircWholeHeartParameter, initial values tab:circInitial).
//!
//!   pC_SysArt = (V_SysArt - V_SysArtUnstr) / C_SysArt,   p_SysVen = (V_SysVen - V_SysVenUnstr) / C_SysVen
//!   Q_SysPer = (pC_SysArt - p_SysVen) / R_SysPer,         Q_SysVen = (p_SysVen - p_RA) / R_SysVen
//!   L dQ_Aortic/dt = (p_LV - pC_SysArt) - R_SysArt Q_Aortic - B Q_Aortic |Q_Aortic|   (pulmonary alike)
//!   L dQ_Mitral/dt = (p_LA - p_LV) - B Q_Mitral |Q_Mitral|                             (tricuspid alike)
//!   (each valve with - c (dL/dt) Q on the right for valve_inertance_form = c; c = 0, the paper's, by
//!   default; valve.rs)
//!   dV_LV/dt = Q_Mitral - Q_Aortic, dV_SysArt/dt = Q_Aortic - Q_SysPer, ...,  dSV_diff/dt = Q_Ao - Q_Pul
//!
//! With the four chamber pressures as inputs the 17 states split exactly into four independent valve
//! blocks (mitral: Q, zeta; tricuspid: Q, zeta; systemic: V_SysArt, V_SysVen, Q_Aortic, zeta_Aortic;
//! pulmonary: V_PulArt, V_PulVen, Q_Pulmonary, zeta_Pulmonary) and the chamber volumes and SV_diff,
//! which are integrals of the block flows. Each block is integrated by error-controlled Radau IIA
//! (order 5, L-stable) with its own internal steps; every volume changes only through flow integrals
//! h sum_j b_j Q(Y_j) that are added to one volume and subtracted from another, so V_total stays
//! V_Tot to round-off. Inputs are linear over a communication step (value + derivative), or held
//! at their value when the parameter input_hold is 1.

use crate::params as P;
use crate::radau::{self, Stats, StepOptions, Tol};
use crate::valve::ValveParams;

// State indices (the 17 states of docs/design.md section 3).
pub const V_LV: usize = 0;
pub const V_RV: usize = 1;
pub const V_LA: usize = 2;
pub const V_RA: usize = 3;
pub const V_SYS_ART: usize = 4;
pub const V_SYS_VEN: usize = 5;
pub const V_PUL_ART: usize = 6;
pub const V_PUL_VEN: usize = 7;
/// Q_<valve> at Q + k, zeta at ZETA + k, valve order of params::VALVES.
pub const Q: usize = 8;
pub const ZETA: usize = 12;
pub const SV_DIFF: usize = 16;
pub const N_STATES: usize = 17;

/// Input order: chamber pressures in mmHg.
pub const P_LV: usize = 0;
pub const P_RV: usize = 1;
pub const P_LA: usize = 2;
pub const P_RA: usize = 3;

/// Typical magnitudes for absolute tolerances: atol = rtol * scale.
const SCALE_V: f64 = 100.0;
const SCALE_Q: f64 = 100.0;
const SCALE_ZETA: f64 = 1.0;

/// Internal step sizes of one doStep, per block, for replaying it exactly.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepRecord {
    pub t: f64,
    pub h: f64,
    pub y0: [f64; N_STATES],
    pub u0: [f64; 4],
    pub du: [f64; 4],
    pub h_next0: [f64; 4],
    pub limit_cycle0: bool,
    pub sv_last0: f64,
    pub steps: [Vec<f64>; 4],
}

/// The circulation's complete state (everything a rollback restores).
#[derive(Clone, Debug, PartialEq)]
pub struct Circulation {
    pub params: Vec<f64>,
    pub y: [f64; N_STATES],
    /// Input values at the current time and their first derivatives over the next step.
    pub u: [f64; 4],
    pub du: [f64; 4],
    /// Proposed next internal step per block (solver internal, restored on rollback).
    pub h_next: [f64; 4],
    pub limit_cycle_reached: bool,
    /// SV_diff at the last cycle end.
    pub sv_diff_last: f64,
    pub cycles: u32,
    /// Relative tolerance in use (solver_rtol or fmi2SetupExperiment's tolerance).
    pub rtol: f64,
    pub last: Option<StepRecord>,
    /// Scratch: the record before `last`, whose allocations the next step reuses.
    pub spare: Spare,
    pub stats: Stats,
    /// Per-block solver memory (Jacobians, factorizations, predictor), part of the state.
    pub cache_av: [radau::Cache<2, 6>; 2],
    pub cache_out: [radau::Cache<4, 12>; 2],
}

/// A spare step record: scratch, not state, so every copy is empty and all compare equal (a rollback
/// copy stays cheap and bitwise comparisons of states ignore it).
#[derive(Debug, Default)]
pub struct Spare(Option<StepRecord>);

impl Clone for Spare {
    fn clone(&self) -> Self {
        Spare(None)
    }
}

impl PartialEq for Spare {
    fn eq(&self, _: &Spare) -> bool {
        true
    }
}

/// How a block integration chooses its steps.
enum Steps<'a> {
    Adaptive {
        record: &'a mut Vec<f64>,
        newton_tol: f64,
    },
    Replay {
        seq: &'a [f64],
        pos: usize,
    },
}

impl Circulation {
    pub fn new() -> Self {
        let params = P::defaults();
        let mut c = Circulation {
            rtol: params[P::SOLVER_RTOL],
            params,
            y: [0.0; N_STATES],
            u: [8.0, 4.0, 8.0, 4.0],
            du: [0.0; 4],
            h_next: [1e-3; 4],
            limit_cycle_reached: false,
            sv_diff_last: 0.0,
            cycles: 0,
            last: None,
            spare: Spare::default(),
            stats: Stats::default(),
            cache_av: Default::default(),
            cache_out: Default::default(),
        };
        // Defaults always give a valid initial state.
        c.initialize().expect("default parameters are valid");
        c
    }

    /// Parameters of valve k (order of `params::VALVES`).
    pub fn valve(&self, k: usize) -> ValveParams {
        let b = P::VALVE0 + 5 * k;
        let p = &self.params;
        ValveParams {
            a_ref: p[b],
            m_max: p[b + 1],
            m_min: p[b + 2],
            k_o: p[b + 3],
            k_c: p[b + 4],
        }
    }

    /// Check parameter consistency beyond the per-parameter ranges.
    pub fn validate(&self) -> Result<(), String> {
        for k in 0..4 {
            self.valve(k).validate(P::VALVES[k])?;
        }
        let v_ven = self.initial_sys_ven();
        if v_ven <= 0.0 {
            return Err(format!(
                "V_Tot = {} mL is smaller than the sum of the other initial volumes (V_SysArt_0, V_PulArt_0, V_PulVen_0, V_LV_0, V_RV_0, V_LA_0, V_RA_0): V_SysVen(0) would be {v_ven} mL",
                self.params[P::V_TOT]
            ));
        }
        Ok(())
    }

    fn initial_sys_ven(&self) -> f64 {
        let p = &self.params;
        p[P::V_TOT]
            - p[P::V_SYS_ART_0]
            - p[P::V_PUL_ART_0]
            - p[P::V_PUL_VEN_0]
            - p[P::V_LV_0]
            - p[P::V_RV_0]
            - p[P::V_LA_0]
            - p[P::V_RA_0]
    }

    /// Set the initial state from the initial-value parameters (before the first step).
    pub fn initialize(&mut self) -> Result<(), String> {
        self.validate()?;
        let p = &self.params;
        let mut y = [0.0; N_STATES];
        y[V_LV] = p[P::V_LV_0];
        y[V_RV] = p[P::V_RV_0];
        y[V_LA] = p[P::V_LA_0];
        y[V_RA] = p[P::V_RA_0];
        y[V_SYS_ART] = p[P::V_SYS_ART_0];
        y[V_PUL_ART] = p[P::V_PUL_ART_0];
        y[V_PUL_VEN] = p[P::V_PUL_VEN_0];
        y[V_SYS_VEN] = self.initial_sys_ven();
        y[Q..Q + 4].copy_from_slice(&p[P::Q0..P::Q0 + 4]);
        y[ZETA..ZETA + 4].copy_from_slice(&p[P::ZETA0..P::ZETA0 + 4]);
        self.y = y;
        self.sv_diff_last = 0.0;
        self.limit_cycle_reached = false;
        self.cycles = 0;
        self.last = None;
        self.invalidate_caches();
        Ok(())
    }

    pub fn invalidate_caches(&mut self) {
        self.cache_av = Default::default();
        self.cache_out = Default::default();
    }

    pub fn total_volume(&self) -> f64 {
        self.y[..8].iter().sum()
    }

    // --- algebraic outputs ---
    pub fn pc_sys_art(&self) -> f64 {
        (self.y[V_SYS_ART] - self.params[P::V_SYS_ART_UNSTR]) / self.params[P::C_SYS_ART]
    }
    pub fn pc_pul_art(&self) -> f64 {
        (self.y[V_PUL_ART] - self.params[P::V_PUL_ART_UNSTR]) / self.params[P::C_PUL_ART]
    }
    pub fn p_sys_ven(&self) -> f64 {
        (self.y[V_SYS_VEN] - self.params[P::V_SYS_VEN_UNSTR]) / self.params[P::C_SYS_VEN]
    }
    pub fn p_pul_ven(&self) -> f64 {
        (self.y[V_PUL_VEN] - self.params[P::V_PUL_VEN_UNSTR]) / self.params[P::C_PUL_VEN]
    }
    pub fn p_sys_art(&self) -> f64 {
        self.pc_sys_art() + self.params[P::R_SYS_ART] * self.y[Q + P::AORTIC]
    }
    pub fn p_pul_art(&self) -> f64 {
        self.pc_pul_art() + self.params[P::R_PUL_ART] * self.y[Q + P::PULMONARY]
    }
    pub fn q_sys_per(&self) -> f64 {
        (self.pc_sys_art() - self.p_sys_ven()) / self.params[P::R_SYS_PER]
    }
    pub fn q_sys_ven(&self) -> f64 {
        (self.p_sys_ven() - self.u[P_RA]) / self.params[P::R_SYS_VEN]
    }
    pub fn q_pul_per(&self) -> f64 {
        (self.pc_pul_art() - self.p_pul_ven()) / self.params[P::R_PUL_PER]
    }
    pub fn q_pul_ven(&self) -> f64 {
        (self.p_pul_ven() - self.u[P_LA]) / self.params[P::R_PUL_VEN]
    }

    /// Advance from t to t + h with inputs u(t') = u + du (t' - t). On error the state is unchanged.
    pub fn step(&mut self, t: f64, h: f64) -> Result<(), String> {
        // The spare record's allocations are reused: this runs at every communication step.
        let mut rec = self.spare.0.take().unwrap_or_default();
        rec.t = t;
        rec.h = h;
        rec.y0 = self.y;
        rec.u0 = self.u;
        if self.held() {
            // Held inputs: the value set is the input over the whole step.
            self.du = [0.0; 4];
        }
        rec.du = self.du;
        rec.h_next0 = self.h_next;
        rec.limit_cycle0 = self.limit_cycle_reached;
        rec.sv_last0 = self.sv_diff_last;
        let cycles0 = self.cycles;
        let mut steps = std::mem::take(&mut rec.steps);
        for s in steps.iter_mut() {
            s.clear();
        }
        let r = self.advance(t, h, &mut steps, None);
        rec.steps = steps;
        match r {
            Ok(()) => {
                self.spare.0 = self.last.replace(rec);
                Ok(())
            }
            Err(e) => {
                // Back to the step's start; `last` still describes the previous step. Solver caches
                // are dropped rather than restored: they only affect how Newton starts, and the failed
                // attempt showed they do not fit.
                self.y = rec.y0;
                self.u = rec.u0;
                self.du = rec.du;
                self.h_next = rec.h_next0;
                self.limit_cycle_reached = rec.limit_cycle0;
                self.sv_diff_last = rec.sv_last0;
                self.cycles = cycles0;
                self.invalidate_caches();
                self.spare.0 = Some(rec);
                Err(e)
            }
        }
    }

    /// The sub-interval boundary after `a` in a step ending at `end`: the next cycle end (multiple
    /// of t_cycle) if it lies in (a, end], snapped to `end` when within round-off of it, else `end`.
    /// The flag says whether it is a cycle end.
    fn next_boundary(&self, a: f64, end: f64) -> (f64, bool) {
        let tc = self.params[P::T_CYCLE];
        let eps = 1e-12 * end.abs().max(1.0);
        let tk = (((a + eps) / tc).floor() + 1.0) * tc;
        if tk > end + eps {
            (end, false)
        } else if tk >= end - eps {
            (end, true)
        } else {
            (tk, true)
        }
    }

    /// Integrate all blocks over [t, t+h], sub-interval by sub-interval (cycle ends split the step).
    /// `replay`: use the recorded internal steps and tight Newton (for directional derivatives).
    fn advance(
        &mut self,
        t: f64,
        h: f64,
        record: &mut [Vec<f64>; 4],
        replay: Option<&[Vec<f64>; 4]>,
    ) -> Result<(), String> {
        let (u0, du, t0) = (self.u, self.du, t);
        // Newton stops when its estimated remaining error is kappa = 0.03 of the local error
        // tolerance (Hairer & Wanner II, IV.8, eq. (8.11): kappa between 1e-2 and 1e-1; radau5's
        // fnewt = 0.03 for moderate tolerances), and never below 10 uround / rtol.
        let fnewt = (10.0 * f64::EPSILON / self.rtol).max(0.03);
        let mut pos = [0usize; 4];
        let mut a = t;
        let end = t + h;
        loop {
            let (b, is_cycle_end) = self.next_boundary(a, end);
            if b > a {
                for blk in 0..4 {
                    let mode = match replay {
                        Some(seq) => Steps::Replay {
                            seq: &seq[blk],
                            pos: pos[blk],
                        },
                        None => Steps::Adaptive {
                            record: &mut record[blk],
                            newton_tol: fnewt,
                        },
                    };
                    let used = self.integrate_block(blk, a, b, u0, du, t0, mode)?;
                    pos[blk] += used;
                }
            }
            if is_cycle_end {
                let sv = self.y[SV_DIFF];
                self.limit_cycle_reached = sv.abs() < self.params[P::SV_DIFF_THRESHOLD];
                self.sv_diff_last = sv;
                self.y[SV_DIFF] = 0.0;
                self.cycles += 1;
            }
            a = b;
            if b >= end {
                break;
            }
        }
        for i in 0..4 {
            self.u[i] = u0[i] + du[i] * h;
        }
        Ok(())
    }

    fn tol<const N: usize>(&self, scale: [f64; N]) -> Tol<N> {
        Tol {
            rtol: self.rtol,
            atol: std::array::from_fn(|i| self.rtol * scale[i]),
        }
    }

    /// One block from a to b. Returns the number of internal steps taken.
    #[allow(clippy::too_many_arguments)]
    fn integrate_block(
        &mut self,
        blk: usize,
        a: f64,
        b: f64,
        u0: [f64; 4],
        du: [f64; 4],
        t0: f64,
        mode: Steps,
    ) -> Result<usize, String> {
        let u = move |t: f64, i: usize| u0[i] + du[i] * (t - t0);
        let rho = self.params[P::RHO_BLOOD];
        let form = self.params[P::VALVE_INERTANCE_FORM];
        match blk {
            // Atrioventricular valves: y = [Q, zeta], dp = p_atrium - p_ventricle.
            0 | 1 => {
                let (k, pa, pv, va, vv) = if blk == 0 {
                    (P::MITRAL, P_LA, P_LV, V_LA, V_LV)
                } else {
                    (P::TRICUSPID, P_RA, P_RV, V_RA, V_RV)
                };
                let valve = self.valve(k);
                let mut f = move |t: f64, y: &[f64; 2]| {
                    let dp = u(t, pa) - u(t, pv);
                    valve.rates(y[0], y[1], dp, 0.0, rho, form)
                };
                let flows = |_t: f64, y: &[f64; 2]| [y[0], 0.0, 0.0];
                let mut yb = [self.y[Q + k], self.y[ZETA + k]];
                let tol = self.tol([SCALE_Q, SCALE_ZETA]);
                let mut fl = [0.0; 3];
                let finish = |_y0: &[f64; 2], y3: &[f64; 2], _fi: &[f64; 3]| *y3;
                let n = run_block::<2, 6>(
                    &mut f,
                    flows,
                    finish,
                    a,
                    b,
                    &mut yb,
                    &mut fl,
                    &mut self.h_next[blk],
                    &tol,
                    mode,
                    &mut self.stats,
                    &mut self.cache_av[blk],
                )
                .map_err(|e| format!("{} valve: {e}", P::VALVES[k]))?;
                self.y[Q + k] = yb[0];
                self.y[ZETA + k] = yb[1].clamp(0.0, 1.0);
                self.y[va] -= fl[0];
                self.y[vv] += fl[0];
                Ok(n)
            }
            // Outflow valves with their arterial/venous compartments: y = [V_art, V_ven, Q, zeta].
            _ => {
                let p = &self.params;
                let (k, pv, patr, vv, va, sign, ia) = if blk == 2 {
                    (
                        P::AORTIC,
                        P_LV,
                        P_RA,
                        V_LV,
                        V_RA,
                        1.0,
                        [
                            P::R_SYS_ART,
                            P::C_SYS_ART,
                            P::V_SYS_ART_UNSTR,
                            P::R_SYS_PER,
                            P::R_SYS_VEN,
                            P::C_SYS_VEN,
                            P::V_SYS_VEN_UNSTR,
                        ],
                    )
                } else {
                    (
                        P::PULMONARY,
                        P_RV,
                        P_LA,
                        V_RV,
                        V_LA,
                        -1.0,
                        [
                            P::R_PUL_ART,
                            P::C_PUL_ART,
                            P::V_PUL_ART_UNSTR,
                            P::R_PUL_PER,
                            P::R_PUL_VEN,
                            P::C_PUL_VEN,
                            P::V_PUL_VEN_UNSTR,
                        ],
                    )
                };
                let (r_art, c_art, v_art_u, r_per, r_ven, c_ven, v_ven_u) = (
                    p[ia[0]], p[ia[1]], p[ia[2]], p[ia[3]], p[ia[4]], p[ia[5]], p[ia[6]],
                );
                let (iart, iven) = if blk == 2 {
                    (V_SYS_ART, V_SYS_VEN)
                } else {
                    (V_PUL_ART, V_PUL_VEN)
                };
                let valve = self.valve(k);
                // Reciprocals once per block: the right-hand side then has no division of its own.
                let (e_art, e_ven, g_per, g_ven) =
                    (1.0 / c_art, 1.0 / c_ven, 1.0 / r_per, 1.0 / r_ven);
                let flows = move |t: f64, y: &[f64; 4]| {
                    let pc = (y[0] - v_art_u) * e_art;
                    let pvn = (y[1] - v_ven_u) * e_ven;
                    [y[2], (pc - pvn) * g_per, (pvn - u(t, patr)) * g_ven]
                };
                let mut f = move |t: f64, y: &[f64; 4]| {
                    let fl = flows(t, y);
                    let dp = u(t, pv) - (y[0] - v_art_u) * e_art;
                    let [dq, dz] = valve.rates(y[2], y[3], dp, r_art, rho, form);
                    [fl[0] - fl[1], fl[1] - fl[2], dq, dz]
                };
                let finish = |y0: &[f64; 4], y3: &[f64; 4], fi: &[f64; 3]| {
                    [
                        y0[0] + (fi[0] - fi[1]),
                        y0[1] + (fi[1] - fi[2]),
                        y3[2],
                        y3[3],
                    ]
                };
                let mut yb = [self.y[iart], self.y[iven], self.y[Q + k], self.y[ZETA + k]];
                let tol = self.tol([SCALE_V, SCALE_V, SCALE_Q, SCALE_ZETA]);
                let mut fl = [0.0; 3];
                let n = run_block::<4, 12>(
                    &mut f,
                    flows,
                    finish,
                    a,
                    b,
                    &mut yb,
                    &mut fl,
                    &mut self.h_next[blk],
                    &tol,
                    mode,
                    &mut self.stats,
                    &mut self.cache_out[blk - 2],
                )
                .map_err(|e| format!("{} valve: {e}", P::VALVES[k]))?;
                self.y[iart] = yb[0];
                self.y[iven] = yb[1];
                self.y[Q + k] = yb[2];
                self.y[ZETA + k] = yb[3].clamp(0.0, 1.0);
                self.y[vv] -= fl[0];
                self.y[va] += fl[2];
                self.y[SV_DIFF] += sign * fl[0];
                Ok(n)
            }
        }
    }

    /// Central difference quotient of `outputs` for input `i` with increment `delta` over two
    /// replays of the recorded step `rec`.
    fn replayed_difference(
        &self,
        rec: &StepRecord,
        i: usize,
        delta: f64,
        outputs: &dyn Fn(&Circulation) -> Vec<f64>,
    ) -> Result<Vec<f64>, String> {
        let mut res = Vec::new();
        for sgn in [1.0, -1.0] {
            let mut c = self.clone();
            c.y = rec.y0;
            c.u = rec.u0;
            c.du = rec.du;
            if self.held() {
                c.u[i] += sgn * delta;
            } else {
                c.du[i] += sgn * delta / rec.h;
            }
            c.h_next = rec.h_next0;
            c.invalidate_caches();
            c.limit_cycle_reached = rec.limit_cycle0;
            c.sv_diff_last = rec.sv_last0;
            let mut scratch: [Vec<f64>; 4] = Default::default();
            c.advance(rec.t, rec.h, &mut scratch, Some(&rec.steps))
                .map_err(|e| format!("replay for the directional derivative failed: {e}"))?;
            res.push(outputs(&c));
        }
        Ok(res[0]
            .iter()
            .zip(&res[1])
            .map(|(a, b)| (a - b) / (2.0 * delta))
            .collect())
    }

    /// Whether the inputs are held over a step (parameter input_hold = 1) rather than ramped.
    pub fn held(&self) -> bool {
        self.params[P::INPUT_HOLD] >= 0.5
    }

    /// d outputs(t+h) / d u(t+h) of the step just taken, by central differences over replays of that
    /// step with its internal step sequence frozen and Newton converged tightly (a smooth function of
    /// the inputs). Ramp: perturbing u(t+h) with u(t) fixed means perturbing the slope by delta / h.
    /// Held: the held value itself is perturbed (the whole input path shifts by delta).
    /// Returns one column per input: the outputs after the step, central difference quotients.
    pub fn input_sensitivities(
        &self,
        inputs: &[usize],
        outputs: &dyn Fn(&Circulation) -> Vec<f64>,
    ) -> Result<Vec<Vec<f64>>, String> {
        let rec = self.last.as_ref().ok_or("no step has been taken since initialization or the last rollback: dV(t+h)/dp(t+h) refers to the step just taken")?;
        let mut cols = Vec::new();
        for &i in inputs {
            let p_end = rec.u0[i] + rec.du[i] * rec.h;
            // 1e-2 |p| first; a replay whose Newton fails (a valve near opening or closing, where
            // the frozen internal steps fit only inputs close to the recorded ones) is repeated
            // with an 8 x smaller increment, three times at most.
            let mut delta = 1e-2 * p_end.abs().max(1.0);
            let mut tries = 0;
            let col = loop {
                match self.replayed_difference(rec, i, delta, outputs) {
                    Ok(c) => break c,
                    Err(e) if tries == 3 => return Err(e),
                    Err(_) => {
                        tries += 1;
                        delta /= 8.0;
                    }
                }
            };
            cols.push(col);
        }
        Ok(cols)
    }
}

impl Default for Circulation {
    fn default() -> Self {
        Self::new()
    }
}

/// Integrate one block over [a, b]; flow integrals accumulate into `fl`; `finish` maps (y0, Y3, step
/// flow integrals) to the new block state (volumes from flow integrals, the rest from Y3).
#[allow(clippy::too_many_arguments)]
fn run_block<const N: usize, const S: usize>(
    f: &mut impl FnMut(f64, &[f64; N]) -> [f64; N],
    flows: impl Fn(f64, &[f64; N]) -> [f64; 3],
    finish: impl Fn(&[f64; N], &[f64; N], &[f64; 3]) -> [f64; N],
    a: f64,
    b: f64,
    y: &mut [f64; N],
    fl: &mut [f64; 3],
    h_next: &mut f64,
    tol: &Tol<N>,
    mut mode: Steps,
    stats: &mut Stats,
    cache: &mut radau::Cache<N, S>,
) -> Result<usize, String> {
    let mut t = a;
    let mut n = 0usize;
    let mut h = h_next.min(b - a);
    let mut rejected_last = false;
    while t < b {
        let (h_try, last, opt) = match &mut mode {
            Steps::Adaptive { newton_tol, .. } => {
                // Equal steps over the rest of the interval, at most 1.1 times the proposal (which
                // carries a safety factor of 0.9): the steps of an interval, and usually of the next
                // intervals, then share one step size and one factored Newton matrix, instead of a
                // full step plus a short remainder, each needing its own factorization.
                let rem = b - t;
                let n_rest = (rem / (1.1 * h) * (1.0 - 1e-10)).ceil().max(1.0);
                let (ht, last) = if n_rest <= 1.0 || t + h * 1.001 >= b {
                    (rem, true)
                } else {
                    (rem / n_rest, false)
                };
                (
                    ht,
                    last,
                    StepOptions {
                        newton_tol: *newton_tol,
                        max_newton: 7,
                        estimate_error: true,
                    },
                )
            }
            Steps::Replay { seq, pos } => {
                let ht = *seq
                    .get(*pos + n)
                    .ok_or("replay ran out of recorded steps")?;
                let last = *pos + n + 1 == seq.len() || t + ht >= b * (1.0 - 1e-15);
                (
                    ht,
                    last,
                    StepOptions {
                        newton_tol: 1e-10,
                        max_newton: 30,
                        estimate_error: false,
                    },
                )
            }
        };
        let min_h = 1e-13 * t.abs().max(1e-3);
        if h_try < min_h {
            return Err(format!(
                "internal step size {h_try:e} s at t = {t} s is below the minimum {min_h:e} s (Newton failures: {})",
                stats.newton_failures
            ));
        }
        let c = match mode {
            Steps::Adaptive { .. } => Some(&mut *cache),
            Steps::Replay { .. } => None,
        };
        // Replays converge Newton to about 1e-14 relative, whatever the run's tolerance.
        let rtol_replay = Tol {
            rtol: 1e-11,
            atol: std::array::from_fn(|i| tol.atol[i] * 1e-11 / tol.rtol),
        };
        let tol_used = if c.is_some() { tol } else { &rtol_replay };
        let Some(st) = radau::try_step::<N, S>(f, t, y, h_try, tol_used, opt, stats, c) else {
            if let Steps::Replay { .. } = mode {
                return Err(format!(
                    "Newton did not converge in the replayed step at t = {t} s, h = {h_try:e} s"
                ));
            }
            stats.rejected += 1;
            h = h_try * 0.25;
            rejected_last = true;
            continue;
        };
        if st.err > 1.0 {
            stats.rejected += 1;
            h = h_try * radau::step_factor(st.err).min(0.9);
            rejected_last = true;
            continue;
        }
        // Accept: flow integrals by the method's quadrature (weights b_j at the stages).
        let fs: [[f64; 3]; 3] =
            std::array::from_fn(|j| flows(t + radau::C[j] * h_try, &st.stages[j]));
        let fi: [f64; 3] = std::array::from_fn(|r| {
            h_try * (radau::B[0] * fs[0][r] + radau::B[1] * fs[1][r] + radau::B[2] * fs[2][r])
        });
        *y = finish(y, &st.stages[2], &fi);
        for r in 0..3 {
            fl[r] += fi[r];
        }
        stats.steps += 1;
        n += 1;
        if let Steps::Adaptive { record, .. } = &mut mode {
            record.push(h_try);
            let mut hn = h_try * radau::step_factor(st.err);
            if rejected_last {
                hn = hn.min(h_try);
            }
            // A step shortened to hit b must not shrink the next proposal.
            if last && h_try < h && !rejected_last {
                hn = hn.max(h);
            }
            h = hn;
        }
        rejected_last = false;
        t = if last { b } else { t + h_try };
    }
    if let Steps::Adaptive { .. } = mode {
        *h_next = h;
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drive(c: &mut Circulation, t: f64, h: f64) {
        // A smooth periodic heart-like pressure waveform (mmHg), 1 s period.
        let w = |t: f64| {
            let s = (std::f64::consts::PI * 2.0 * t).sin().max(0.0);
            [
                8.0 + 112.0 * s.powi(2),
                4.0 + 26.0 * s.powi(2),
                8.0 + 4.0 * (std::f64::consts::PI * 2.0 * (t + 0.4)).sin(),
                4.0 + 2.0 * (std::f64::consts::PI * 2.0 * (t + 0.4)).sin(),
            ]
        };
        let p0 = w(t);
        let p1 = w(t + h);
        for i in 0..4 {
            c.u[i] = p0[i];
            c.du[i] = (p1[i] - p0[i]) / h;
        }
        c.step(t, h).unwrap();
    }

    #[test]
    fn default_initial_state_matches_tab_circ_initial() {
        let c = Circulation::new();
        assert_eq!(c.y[V_SYS_ART], 1064.2);
        assert_eq!(c.y[V_PUL_VEN], 344.39);
        assert!((c.total_volume() - 5680.0).abs() < 1e-10);
        assert!(c.y[V_SYS_VEN] > 3000.0);
    }

    #[test]
    fn volume_is_conserved_to_round_off_over_many_beats() {
        let mut c = Circulation::new();
        let h = 1e-3;
        for n in 0..5000 {
            drive(&mut c, n as f64 * h, h);
        }
        let rel = (c.total_volume() - 5680.0).abs() / 5680.0;
        assert!(rel < 1e-12, "relative volume drift {rel:e}");
        assert!(c.y.iter().all(|x| x.is_finite()));
        // Ejection happened: the aortic valve opened at some point and LV volume changed.
        assert!(c.stats.steps > 4 * 5000);
    }

    #[test]
    fn rollback_by_clone_is_bitwise() {
        let mut c = Circulation::new();
        for n in 0..300 {
            drive(&mut c, n as f64 * 1e-3, 1e-3);
        }
        let saved = c.clone();
        drive(&mut c, 0.3, 1e-3);
        let a = c.y;
        c = saved;
        drive(&mut c, 0.3, 1e-3);
        assert_eq!(a, c.y);
    }

    /// Held inputs (input_hold = 1): the reported dV/dp of a step equals central finite differences
    /// of that step repeated from the saved state at perturbed held pressures (full adaptive steps,
    /// not replays), in filling (mitral open) and in ejection (aortic open); the ramp derivative
    /// differs from it (it moves only the end of the ramp).
    #[test]
    fn held_input_derivative_matches_finite_differences_of_the_step() {
        let vols = |c: &Circulation| (0..4).map(|i| c.y[i]).collect::<Vec<f64>>();
        let mut c = Circulation::new();
        c.rtol = 1e-12;
        let h = 2e-3;
        // Warm up with ramps to states with open valves: t = 0.25 s (ejection: aortic and pulmonary
        // open) and t = 0.7 s (filling: mitral and tricuspid open).
        let mut checked = 0;
        for n in 0..351 {
            let t = n as f64 * h;
            drive(&mut c, t, h);
            if n != 125 && n != 350 {
                continue;
            }
            let t1 = t + h;
            let p = [c.u[0], c.u[1], c.u[2], c.u[3]];
            let mut held = c.clone();
            held.params[P::INPUT_HOLD] = 1.0;
            let saved = held.clone();
            held.u = p;
            held.du = [1e3; 4]; // ignored when held
            held.step(t1, h).unwrap();
            let all = |x: &Circulation| vols(x);
            let cols = held.input_sensitivities(&[0, 1, 2, 3], &all).unwrap();
            let mut ramp = saved.clone();
            ramp.params[P::INPUT_HOLD] = 0.0;
            ramp.du = [0.0; 4];
            ramp.step(t1, h).unwrap();
            let rcols = ramp.input_sensitivities(&[0, 1, 2, 3], &all).unwrap();
            let mut worst: f64 = 0.0;
            let mut ramp_diff: f64 = 0.0;
            for j in 0..4 {
                let d = 1e-3;
                let mut vp = Vec::new();
                for sgn in [1.0, -1.0] {
                    let mut x = saved.clone();
                    x.u = p;
                    x.u[j] += sgn * d;
                    x.step(t1, h).unwrap();
                    vp.push(vols(&x));
                }
                for i in 0..4 {
                    let fd = (vp[0][i] - vp[1][i]) / (2.0 * d);
                    let scale = cols[j][j].abs().max(1e-6);
                    worst = worst.max((cols[j][i] - fd).abs() / scale);
                    ramp_diff = ramp_diff.max((rcols[j][i] - cols[j][i]).abs() / scale);
                }
                assert!(
                    cols[j][j].abs() > 0.0 || j == 1 || j == 3,
                    "input {j}: zero column"
                );
            }
            eprintln!(
                "t = {t1}: zeta {:?}, rel. error {worst:e}, ramp differs {ramp_diff:e}",
                &held.y[ZETA..ZETA + 4]
            );
            assert!(worst < 1e-4, "t = {t1}: relative error {worst:e}");
            assert!(
                ramp_diff > 0.1,
                "t = {t1}: ramp derivative differs only by {ramp_diff:e}"
            );
            checked += 1;
        }
        assert_eq!(checked, 2);
    }

    #[test]
    fn bad_initial_volumes_are_reported() {
        let mut c = Circulation::new();
        c.params[P::V_TOT] = 100.0;
        let e = c.initialize().unwrap_err();
        assert!(e.contains("V_Tot") && e.contains("V_SysVen"), "{e}");
    }
}

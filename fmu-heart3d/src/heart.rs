//! The heart stepper: advances all four chambers over one communication step given their
//! pressure ramps, and returns volumes and the step's sensitivities dV(t+h)/dp(t+h)
//! (docs/design.md section 2 convention).
//!
//! Each chamber is driven by the linear pressure ramp p(s) = p(t) + (s - t) p'(t) over [t, t+h]
//! (FMI input interpolation; p' = 0 when the master sets no derivative). A lumped chamber is
//! algebraic: V(t+h) = V0 + p(t+h) / E(t+h) (`crate::lumped`), so dV/dp is diagonal with
//! entries 1/E(t+h). The sensitivity matrix is kept full (4 x 4): 3D chambers (issue 5) couple
//! neighbours through shared walls. The state is plain data (no pointers), so it serializes.

use crate::fourchamber::{BodyError, FourChamber, fmi_indices};
use crate::lumped::LumpedChamber;
use crate::scene::{Chamber, ChamberModel, HeartScene};
use crate::solid::SolidLv;
use std::sync::{Arc, Mutex};

/// Everything that changes during a run (what fmi2GetFMUstate saves).
#[derive(Debug, Clone, PartialEq)]
pub struct HeartState {
    pub t: f64,
    /// Pressure at t (mmHg), per chamber in [`Chamber::ALL`] order.
    pub p: [f64; 4],
    /// Pressure slope over the next step (mmHg/s).
    pub dp: [f64; 4],
    /// Volume at t (mL).
    pub v: [f64; 4],
    /// dV_i(t) / dp_j(t) of the last step, row-major.
    pub dvdp: [f64; 16],
    /// Step size of the last 3D LV step whose dV/dp (`dvdp[0]`) is not computed yet (0: none
    /// pending). dV/dp of a 3D step costs a tangent assembly and factorization: it is computed
    /// when the master asks for directional derivatives ([`Heart::resolve_dvdp`]).
    pub lv_dvdp_pending: f64,
    /// Mechanical state (u, v, a, t, loads) of the 3D LV (`crate::solid`) or of the four-chamber
    /// body (`crate::fourchamber`; then `lv_dvdp_pending` is that of its N x N dV/dp), if any.
    pub solid: Option<mechanics::State>,
}

impl HeartState {
    /// Serialize with the workspace's serializer (`fmi2::bytes`): t, p, dp, v, dvdp,
    /// lv_dvdp_pending, then the 3D LV state if any.
    pub fn to_bytes(&self) -> Vec<u8> {
        use fmi2::bytes::{put_f64, put_f64s};
        let mut out = Vec::new();
        put_f64(&mut out, self.t);
        put_f64s(&mut out, &self.p);
        put_f64s(&mut out, &self.dp);
        put_f64s(&mut out, &self.v);
        put_f64s(&mut out, &self.dvdp);
        put_f64(&mut out, self.lv_dvdp_pending);
        if let Some(st) = &self.solid {
            crate::solid::state_to_bytes(st, &mut out);
        }
        out
    }
    pub fn from_bytes(b: &[u8]) -> Result<Self, String> {
        let e = |m: String| format!("heart state: {m}");
        let mut r = fmi2::bytes::Reader::new(b);
        let t = r.f64().map_err(e)?;
        let p = r.f64_array::<4>("p").map_err(e)?;
        let dp = r.f64_array::<4>("dp").map_err(e)?;
        let v = r.f64_array::<4>("v").map_err(e)?;
        let dvdp = r.f64_array::<16>("dvdp").map_err(e)?;
        let lv_dvdp_pending = r.f64().map_err(e)?;
        let rest = r.rest();
        let solid = if rest.is_empty() {
            None
        } else {
            let (st, used) = crate::solid::state_from_bytes(rest)?;
            if used != rest.len() {
                return Err(format!(
                    "heart state: {} trailing bytes after the 3D state",
                    rest.len() - used
                ));
            }
            Some(st)
        };
        Ok(Self {
            t,
            p,
            dp,
            v,
            dvdp,
            lv_dvdp_pending,
            solid,
        })
    }
}

/// The heart of one scene.
#[derive(Debug, Clone)]
pub struct Heart {
    pub scene: HeartScene,
    pub state: HeartState,
    /// The 3D LV's solver (a workspace: its mutable state lives in `state.solid`, so clones
    /// share it safely).
    pub solid: Option<Arc<Mutex<SolidLv>>>,
    /// The four-chamber body's solver (same arrangement: its state lives in `state.solid`).
    pub body: Option<Arc<Mutex<FourChamber>>>,
}

/// A failed step: `recoverable` when it is numerical (a Newton failure: the master may retry
/// with a smaller step; fmi2Discard), else a hard error.
#[derive(Debug, Clone, PartialEq)]
pub struct StepFailure {
    pub recoverable: bool,
    pub message: String,
}

impl std::fmt::Display for StepFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.message)
    }
}

impl StepFailure {
    /// A numerical failure (Newton did not converge): the master may retry a smaller step.
    pub fn numerical(message: String) -> Self {
        Self {
            recoverable: true,
            message,
        }
    }

    /// A failure a smaller step cannot mend (bad input, non-finite values, a poisoned solver).
    pub fn fatal(message: String) -> Self {
        Self {
            recoverable: false,
            message,
        }
    }
}

/// An error given as text is fatal: the numerical ones are typed where they arise
/// ([`StepFailure::numerical`], [`BodyError::Recoverable`]), never read back from the message.
impl From<String> for StepFailure {
    fn from(message: String) -> Self {
        Self::fatal(message)
    }
}

impl From<BodyError> for StepFailure {
    fn from(e: BodyError) -> Self {
        match e {
            BodyError::Recoverable(message) => Self {
                recoverable: true,
                message,
            },
            BodyError::Fatal(message) => Self {
                recoverable: false,
                message,
            },
        }
    }
}

impl Heart {
    /// Start at `t0` with the pressures `p0` (volumes follow from them).
    /// Panics if a 3D chamber fails to initialize: use [`Heart::try_new`] for such scenes.
    pub fn new(scene: HeartScene, t0: f64, p0: [f64; 4]) -> Self {
        Self::try_new(scene, t0, p0).expect("heart initialization")
    }

    /// As [`Heart::new`]; a 3D LV is unloaded, its EDPVR traced and inflated to p0.
    pub fn try_new(scene: HeartScene, t0: f64, p0: [f64; 4]) -> Result<Self, String> {
        let mut h = Heart {
            scene,
            state: HeartState {
                t: t0,
                p: p0,
                dp: [0.0; 4],
                v: [0.0; 4],
                dvdp: [0.0; 16],
                lv_dvdp_pending: 0.0,
                solid: None,
            },
            solid: None,
            body: None,
        };
        h.evaluate(t0, p0);
        if let ChamberModel::Solid(spec) = &h.scene.chambers[0] {
            let mut lv = SolidLv::new((**spec).clone())?;
            let st = lv.initial_state(p0[0], t0)?;
            h.state.v[0] = st.volume;
            h.state.dvdp[0] = st.dvdp.unwrap_or(f64::NAN);
            h.state.solid = Some(st.state);
            h.solid = Some(Arc::new(Mutex::new(lv)));
        }
        if let Some(spec) = &h.scene.body {
            let mut b = FourChamber::new((**spec).clone())?;
            let idx = fmi_indices(&spec.chambers);
            let p: Vec<f64> = idx.iter().map(|&i| p0[i]).collect();
            let (st, v, c) = b.initial_state(&p, t0)?;
            for (a, &i) in idx.iter().enumerate() {
                h.state.v[i] = v[a];
                for (k, &j) in idx.iter().enumerate() {
                    h.state.dvdp[i * 4 + j] = c[a][k];
                }
            }
            h.state.solid = Some(st);
            h.body = Some(Arc::new(Mutex::new(b)));
        }
        Ok(h)
    }

    /// Progress lines of the initialization (for the FMI logger), taken once.
    pub fn take_log(&self) -> Vec<String> {
        match &self.body {
            Some(b) => b
                .lock()
                .map(|mut b| std::mem::take(&mut b.log))
                .unwrap_or_default(),
            None => vec![],
        }
    }

    fn evaluate(&mut self, t: f64, p: [f64; 4]) {
        let period = self.scene.cycle_length;
        self.state.dvdp = [0.0; 16];
        for (i, m) in self.scene.chambers.iter().enumerate() {
            match m {
                ChamberModel::Lumped(l) => {
                    self.state.v[i] = l.volume(p[i], t, period);
                    self.state.dvdp[i * 4 + i] = l.compliance(t, period);
                }
                ChamberModel::Solid(_) | ChamberModel::Body => {}
            }
        }
    }

    /// Advance over [t, t + h]; `t` must be the current time.
    pub fn step(&mut self, t: f64, h: f64) -> Result<(), StepFailure> {
        let s = &self.state;
        if (t - s.t).abs() > 1e-9 * (1.0 + t.abs()) {
            return Err(format!("doStep at t = {t} s but the heart is at t = {} s", s.t).into());
        }
        if !(h > 0.0 && h.is_finite()) {
            return Err(format!("step size must be > 0, got {h}").into());
        }
        let p_end: [f64; 4] = std::array::from_fn(|i| s.p[i] + h * s.dp[i]);
        if let Some(i) = p_end.iter().position(|x| !x.is_finite()) {
            return Err(
                format!("p_{} is not finite ({})", Chamber::ALL[i].name(), p_end[i]).into(),
            );
        }
        let saved = self.state.clone();
        let (v_lv, dvdp_lv, pending) = (
            self.state.v[0],
            self.state.dvdp[0],
            self.state.lv_dvdp_pending,
        );
        self.evaluate(t + h, p_end);
        if let (Some(lv), Some(from)) = (&self.solid, &self.state.solid) {
            let mut lv = lv.lock().map_err(|_| "3D LV solver poisoned".to_string())?;
            let r = lv
                .maybe_write(from)
                .map_err(StepFailure::fatal)
                .and_then(|_| lv.step(from, h, p_end[0]));
            match r {
                Ok(st) => {
                    self.state.v[0] = st.volume;
                    match st.dvdp {
                        Some(d) => {
                            self.state.dvdp[0] = d;
                            self.state.lv_dvdp_pending = 0.0;
                        }
                        None => {
                            // the previous step's value until asked for
                            self.state.dvdp[0] = dvdp_lv;
                            self.state.lv_dvdp_pending = h;
                        }
                    }
                    self.state.solid = Some(st.state);
                }
                Err(e) => {
                    self.state.v[0] = v_lv;
                    self.state.dvdp[0] = dvdp_lv;
                    self.state.lv_dvdp_pending = pending;
                    return Err(e);
                }
            }
        }
        if let (Some(b), Some(from)) = (&self.body, &self.state.solid) {
            let mut b = b
                .lock()
                .map_err(|_| "four-chamber solver poisoned".to_string())?;
            let idx = fmi_indices(&b.spec.chambers);
            let p: Vec<f64> = idx.iter().map(|&i| p_end[i]).collect();
            match b.step(from, h, &p) {
                Ok((st, v)) => {
                    for (a, &i) in idx.iter().enumerate() {
                        self.state.v[i] = v[a];
                        // the previous step's dV/dp until asked for
                        for &j in &idx {
                            self.state.dvdp[i * 4 + j] = saved.dvdp[i * 4 + j];
                        }
                    }
                    self.state.lv_dvdp_pending = h;
                    self.state.solid = Some(st);
                }
                Err(e) => {
                    self.state = saved;
                    return Err(e.into());
                }
            }
        }
        self.state.t = t + h;
        self.state.p = p_end;
        self.state.dp = [0.0; 4];
        Ok(())
    }

    /// Compute a pending dV/dp of the last 3D LV step (no-op otherwise).
    pub fn resolve_dvdp(&mut self) -> Result<(), String> {
        let h = self.state.lv_dvdp_pending;
        if h > 0.0
            && let (Some(b), Some(st)) = (&self.body, &self.state.solid)
        {
            let mut b = b
                .lock()
                .map_err(|_| "four-chamber solver poisoned".to_string())?;
            let c = b.dvdp(st)?;
            let idx = fmi_indices(&b.spec.chambers);
            for (a, &i) in idx.iter().enumerate() {
                for (k, &j) in idx.iter().enumerate() {
                    self.state.dvdp[i * 4 + j] = c[a][k];
                }
            }
            self.state.lv_dvdp_pending = 0.0;
            return Ok(());
        }
        if h > 0.0
            && let (Some(lv), Some(st)) = (&self.solid, &self.state.solid)
        {
            let mut lv = lv.lock().map_err(|_| "3D LV solver poisoned".to_string())?;
            self.state.dvdp[0] = lv.step_dvdp(st, h)?;
            self.state.lv_dvdp_pending = 0.0;
        }
        Ok(())
    }

    /// Write the 3D heart's cost split to `timings.csv` in its output folder at fmi2Terminate
    /// (issue 12: no file writes in `Drop`). The 3D LV has its own, `SolidLv::write_timings`;
    /// the four-chamber body's: initialization, step solves and dV/dp requests (wall, s) with
    /// the step solver's assembly / factorization / GMRES (triangular solves included) split
    /// and counters, field output, and the process's peak resident memory so far. No-op
    /// without a 3D solid or an output folder.
    pub fn write_timings(&self) -> Result<(), String> {
        if let Some(lv) = &self.solid {
            lv.lock()
                .map_err(|_| "3D LV solver poisoned".to_string())?
                .write_timings()?;
        }
        let Some(b) = &self.body else { return Ok(()) };
        let b = b
            .lock()
            .map_err(|_| "four-chamber solver poisoned".to_string())?;
        let Some(dir) = &b.spec.output else {
            return Ok(());
        };
        let (t, c) = (&b.timings, &b.stepper.counters);
        let peak_mb = crate::solid::output::peak_rss_mb();
        let mut out = String::from("quantity,value\n");
        for (k, v) in [
            ("init_s", t.init_s),
            ("activation_s", t.activation_s),
            ("unloading_s", t.unloading_s),
            ("steps", t.steps as f64),
            ("step_s", t.step_s),
            ("dvdp_requests", t.dvdp_requests as f64),
            ("dvdp_s", t.dvdp_s),
            ("solver_solves", c.solves as f64),
            ("solver_newton_iterations", c.iterations as f64),
            ("solver_assemblies", c.assemblies as f64),
            ("solver_residuals", c.residuals as f64),
            ("solver_factorizations", c.factorizations as f64),
            ("solver_gmres_products", c.gmres_products as f64),
            ("solver_block_solves", c.block_solves as f64),
            ("solver_halvings", c.halvings as f64),
            ("solver_assembly_s", c.assembly_s),
            ("solver_factorization_s", c.factor_s),
            ("solver_krylov_s", c.krylov_s),
            (
                "solver_other_s",
                t.step_s + t.dvdp_s - c.assembly_s - c.factor_s - c.krylov_s,
            ),
            ("output_s", b.fields.output_s),
            ("peak_rss_MB", peak_mb),
        ] {
            out.push_str(&format!("{k},{v}\n"));
        }
        std::fs::create_dir_all(dir)
            .and_then(|_| std::fs::write(dir.join("timings.csv"), out))
            .map_err(|e| format!("writing {}: {e}", dir.join("timings.csv").display()))
    }

    /// Long-axis shortening of the 3D LV (mm, `SolidLv::long_axis_shortening`); 0 without one.
    pub fn long_axis_shortening(&self) -> f64 {
        match (&self.solid, &self.state.solid) {
            (Some(lv), Some(st)) => lv
                .lock()
                .map(|lv| lv.long_axis_shortening(st))
                .unwrap_or(f64::NAN),
            _ => 0.0,
        }
    }

    /// (mitral, tricuspid) AVPD of the four-chamber body (mm, towards the base positive,
    /// relative to the initial state); 0 without one.
    pub fn avpd(&self) -> (f64, f64) {
        match (&self.body, &self.state.solid) {
            (Some(b), Some(st)) => b.lock().map(|b| b.avpd(st)).unwrap_or((f64::NAN, f64::NAN)),
            _ => (0.0, 0.0),
        }
    }

    /// Ablated and inactive tissue (%) of the four-chamber case; 0 without a body.
    pub fn at_it_pct(&self) -> (f64, f64) {
        match &self.body {
            Some(b) => b
                .lock()
                .map(|b| (b.at_pct, b.it_pct))
                .unwrap_or((f64::NAN, f64::NAN)),
            None => (0.0, 0.0),
        }
    }

    /// Elastance E(t) of chamber `i` at the current time. Lumped: its law's E(t). 3D: the
    /// equivalent lumped elastance p / (V - V0) with V0 the lumped law's unstressed volume of the
    /// same chamber (`LumpedChamber::default_for`, 5 mL for the LV): the elastance a lumped chamber
    /// would need for the same (p, V) now, comparable with the lumped E(t) curve. (The unloaded
    /// cavity volume is no usable V0: a 3D LV ejects below it, 56 vs 108 mL, and the ratio would
    /// change sign in systole.) The denominator is floored at 1 mL, so the output is never NaN.
    pub fn elastance(&self, i: usize) -> f64 {
        match &self.scene.chambers[i] {
            ChamberModel::Lumped(l) => l.elastance(self.state.t, self.scene.cycle_length),
            ChamberModel::Solid(_) | ChamberModel::Body => {
                let v0 = LumpedChamber::default_for(Chamber::ALL[i]).v0;
                self.state.p[i] / (self.state.v[i] - v0).max(1.0)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ramp from p(t) to p(t+h) gives the lumped law at t+h; the sensitivities are 1/E(t+h)
    /// and match finite differences of the step.
    #[test]
    fn step_follows_ramp_and_sensitivity_matches_fd() {
        let mut h = Heart::new(HeartScene::default(), 0.0, [8.0, 4.0, 8.0, 4.0]);
        assert!((h.state.v[0] - 85.0).abs() < 1e-12); // 5 + 8 / 0.1
        let s0 = h.clone();
        h.state.dp = [100.0, 0.0, -10.0, 0.0];
        h.step(0.0, 0.3).unwrap();
        let lv = LumpedChamber::default_for(Chamber::LV);
        assert!((h.state.v[0] - lv.volume(38.0, 0.3, 1.2)).abs() < 1e-12);
        let d = 1e-6;
        let mut hp = s0.clone();
        hp.state.dp = [100.0 + d / 0.3, 0.0, -10.0, 0.0];
        hp.step(0.0, 0.3).unwrap();
        let fd = (hp.state.v[0] - h.state.v[0]) / d;
        assert!(
            (fd - h.state.dvdp[0]).abs() < 1e-6,
            "{fd} vs {}",
            h.state.dvdp[0]
        );
        assert!(h.step(0.5, 0.1).is_err());
    }

    #[test]
    fn state_round_trips_through_bytes() {
        let mut h = Heart::new(HeartScene::default(), 0.0, [8.0, 4.0, 8.0, 4.0]);
        h.state.dp = [1.0, 2.0, 3.0, 4.0];
        h.step(0.0, 0.001).unwrap();
        let b = h.state.to_bytes();
        assert_eq!(HeartState::from_bytes(&b).unwrap(), h.state);
        assert!(HeartState::from_bytes(&b[1..]).is_err());
        assert!(HeartState::from_bytes(&b[..b.len() - 1]).is_err());
    }
}

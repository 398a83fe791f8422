//! heart3d.fmu: the heart stepper behind the FMI 2.0 contract of docs/design.md section 2.
//!
//! Inputs `p_LV p_RV p_LA p_RA` (mmHg), outputs `V_LV V_RV V_LA V_RA` (mL) and the lumped
//! elastances `E_*`; after fmi2DoStep, fmi2GetDirectionalDerivative returns dV(t+h)/dp(t+h) of
//! that step (for lumped chambers exactly 1/E(t+h) on the diagonal). The String parameter
//! `scene` names the scene file (its `[heart]` table, `crate::scene`); empty means the built-in
//! four lumped chambers. A relative `scene` path is resolved against the working directory, then
//! the FMU's resources folder.
//!
//! Parameters: `t_cycle` and, per chamber C, `E_pass_C E_act_C V0_C t_C_C T_C_C T_R_C` (docs/design.md
//! section 4 table as start values). Precedence at fmi2ExitInitializationMode: built-in defaults,
//! then the scene file, then parameters set explicitly through fmi2SetReal.

use crate::heart::{Heart, HeartState};
use crate::lumped::LumpedChamber;
use crate::scene::{Chamber, ChamberModel, HeartScene};
use fmi2::{Context, FmuModel, ModelInfo, StepError, StepOutcome, Variable};
use std::path::{Path, PathBuf};

const VR_P: u32 = 0;
const VR_V: u32 = 10;
const VR_E: u32 = 20;
/// Long-axis shortening of a 3D LV (the AVPD analogue, `crate::solid`).
const VR_AVPD: u32 = 40;
/// Four-chamber body (`crate::fourchamber`): mitral / tricuspid AVPD, ablated / inactive tissue.
const VR_AVPD_MITRAL: u32 = 41;
const VR_AVPD_TRICUSPID: u32 = 42;
const VR_AT_PCT: u32 = 43;
const VR_IT_PCT: u32 = 44;
const VR_SCENE: u32 = 30;
const VR_T_CYCLE: u32 = 31;
/// The co-simulation's results folder (issue 16): the 3D chambers write into its `lv3d/`.
const VR_RESULTS_DIR: u32 = 32;
/// Chamber parameter vr = VR_CH + 10 i + k, k = E_pass, E_act, V0, t_C, T_C, T_R.
const VR_CH: u32 = 100;
const CH_PARAMS: [(&str, &str, &str); 6] = [
    ("E_pass", "mmHg/mL", "passive elastance"),
    ("E_act", "mmHg/mL", "active elastance amplitude"),
    ("V0", "mL", "unstressed volume"),
    ("t_C", "s", "onset of contraction in the cycle"),
    ("T_C", "s", "duration of contraction"),
    ("T_R", "s", "duration of relaxation"),
];

fn lumped_param(l: &crate::lumped::LumpedChamber, k: usize) -> f64 {
    [l.e_pass, l.e_act, l.v0, l.t_c, l.dur_c, l.dur_r][k]
}

fn set_lumped_param(l: &mut crate::lumped::LumpedChamber, k: usize, x: f64) {
    *[
        &mut l.e_pass,
        &mut l.e_act,
        &mut l.v0,
        &mut l.t_c,
        &mut l.dur_c,
        &mut l.dur_r,
    ][k] = x;
}

fn info() -> &'static ModelInfo {
    static INFO: fmi2::statics::UnloadCell<ModelInfo> = fmi2::statics::UnloadCell::new();
    INFO.get_or_init(|| {
        let mut v = Vec::new();
        for (i, c) in Chamber::ALL.iter().enumerate() {
            v.push(Variable::input(
                &format!("p_{}", c.name()),
                VR_P + i as u32,
                c.diastatic_pressure_mmhg(),
                "mmHg",
                &format!("{} cavity pressure (coupling unknown)", c.name()),
            ));
        }
        for (i, c) in Chamber::ALL.iter().enumerate() {
            v.push(Variable::output(&format!("V_{}", c.name()), VR_V + i as u32, "mL", &format!("{} cavity volume", c.name())));
        }
        for (i, c) in Chamber::ALL.iter().enumerate() {
            v.push(Variable::output(
                &format!("E_{}", c.name()),
                VR_E + i as u32,
                "mmHg/mL",
                &format!(
                    "{} elastance E(t): a lumped chamber's law; a 3D chamber's equivalent p / max(V - V0, 1 mL), V0 = {} mL (the lumped unstressed volume)",
                    c.name(),
                    LumpedChamber::default_for(*c).v0
                ),
            ));
        }
        v.push(Variable::output(
            "AVPD_LV",
            VR_AVPD,
            "mm",
            "long-axis shortening of a 3D LV (base clamped: endocardial apex displacement towards the base); 0 for a lumped LV",
        ));
        v.push(Variable::output(
            "AVPD_Mitral",
            VR_AVPD_MITRAL,
            "mm",
            "four-chamber body: mean displacement of the mitral annulus along the LV long axis (apex to base positive) since the initial state (fig:AVPD); 0 without the body",
        ));
        v.push(Variable::output(
            "AVPD_Tricuspid",
            VR_AVPD_TRICUSPID,
            "mm",
            "four-chamber body: mean displacement of the tricuspid annulus along the LV long axis since the initial state; 0 without the body",
        ));
        v.push(Variable::output(
            "AT_pct",
            VR_AT_PCT,
            "1",
            "four-chamber body: ablated tissue, in percent (dimensionless), (lesions and scar) of the case, of the LA volume (anatomy::case_activation); 0 without the body",
        ));
        v.push(Variable::output(
            "IT_pct",
            VR_IT_PCT,
            "1",
            "four-chamber body: inactive tissue, in percent (dimensionless), (ablated or never reached), of the LA volume; 0 without the body",
        ));
        // per-region mean fibre strain and stress of the four-chamber body (vr 200..)
        v.extend(crate::fourchamber_output::variables());
        v.push(Variable::string_parameter("scene", VR_SCENE, "", "heart scene file (TOML, [heart] table); empty: four lumped chambers"));
        v.push(Variable::fixed_parameter("t_cycle", VR_T_CYCLE, 1.2, "s", "heart cycle length").positive());
        v.push(Variable::string_parameter("results_dir", VR_RESULTS_DIR, "", "results folder of the run (cosim sets it): a 3D chamber writes its VTU series, EDPVR and timing files into its lv3d/ subfolder; empty: the scene's [heart.LV.solid] output"));
        for (i, c) in Chamber::ALL.iter().enumerate() {
            let d = LumpedChamber::default_for(*c);
            for (k, (n, u, desc)) in CH_PARAMS.iter().enumerate() {
                let var = Variable::fixed_parameter(
                    &format!("{n}_{}", c.name()),
                    VR_CH + 10 * i as u32 + k as u32,
                    lumped_param(&d, k),
                    u,
                    &format!("{} {desc} (lumped chamber)", c.name()),
                );
                v.push(match k {
                    0 | 4 | 5 => var.positive(),
                    1 | 3 => var.with_min(0.0),
                    _ => var,
                });
            }
        }
        let mut mi = ModelInfo::new(
            "heart3d",
            "heart3d",
            "Whole heart for FMI co-simulation: scenes of lumped (time-varying elastance) and, later, 3D chambers",
            v,
        );
        mi.default_stop_time = 12.0;
        mi
    })
}

/// The heart FMU model.
pub struct HeartFmu {
    scene_param: String,
    results_dir: String,
    resource_dir: Option<PathBuf>,
    /// Parameters set through fmi2SetReal: (vr, value), applied over the scene.
    explicit: Vec<(u32, f64)>,
    start_time: f64,
    /// Inputs at the current communication point and their slopes.
    p: [f64; 4],
    dp: [f64; 4],
    heart: Option<Heart>,
}

#[derive(Clone)]
pub struct State {
    heart: Option<HeartState>,
    p: [f64; 4],
    dp: [f64; 4],
}

impl HeartFmu {
    /// The scene as it would be built now (defaults, file, explicit parameters).
    fn build_scene(&self) -> Result<HeartScene, String> {
        let mut s = if self.scene_param.trim().is_empty() {
            HeartScene::default()
        } else {
            let p = Path::new(self.scene_param.trim());
            let path = if p.is_absolute() || p.exists() {
                p.to_path_buf()
            } else if let Some(r) = self
                .resource_dir
                .as_ref()
                .map(|r| r.join(p))
                .filter(|r| r.exists())
            {
                r
            } else {
                return Err(format!(
                    "scene file {:?} not found (relative to the working directory or the FMU resources)",
                    self.scene_param
                ));
            };
            HeartScene::load(&path)?
        };
        for &(vr, x) in &self.explicit {
            if vr == VR_T_CYCLE {
                s.cycle_length = x;
            } else if vr >= VR_CH {
                let (i, k) = (((vr - VR_CH) / 10) as usize, ((vr - VR_CH) % 10) as usize);
                let ChamberModel::Lumped(l) = &mut s.chambers[i] else {
                    return Err(format!(
                        "parameter {}_{} applies to a lumped chamber; {} is 3D in this scene",
                        CH_PARAMS[k].0,
                        Chamber::ALL[i].name(),
                        Chamber::ALL[i].name()
                    ));
                };
                set_lumped_param(l, k, x);
            }
        }
        if !self.results_dir.trim().is_empty() {
            for c in &mut s.chambers {
                if let ChamberModel::Solid(spec) = c {
                    spec.output = Some(Path::new(self.results_dir.trim()).join("lv3d"));
                }
            }
            if let Some(b) = &mut s.body {
                b.output = Some(Path::new(self.results_dir.trim()).join("fourchamber"));
            }
        }
        s.check().map_err(|(k, m)| {
            format!("heart scene (with the FMU parameters set): heart.{k}: {m}")
        })?;
        Ok(s)
    }

    fn v_index(vr: u32) -> Option<usize> {
        (VR_V..VR_V + 4).contains(&vr).then(|| (vr - VR_V) as usize)
    }
    fn p_index(vr: u32) -> Option<usize> {
        (VR_P..VR_P + 4).contains(&vr).then(|| (vr - VR_P) as usize)
    }
}

impl FmuModel for HeartFmu {
    type State = State;

    fn info() -> &'static ModelInfo {
        info()
    }

    fn instantiate(ctx: &Context) -> Result<Self, String> {
        Ok(HeartFmu {
            scene_param: String::new(),
            results_dir: String::new(),
            resource_dir: ctx.resource_dir.map(Path::to_path_buf),
            explicit: Vec::new(),
            start_time: 0.0,
            p: Chamber::ALL.map(|c| c.diastatic_pressure_mmhg()),
            dp: [0.0; 4],
            heart: None,
        })
    }

    fn setup_experiment(
        &mut self,
        start: f64,
        _stop: Option<f64>,
        _tol: Option<f64>,
    ) -> Result<(), String> {
        self.start_time = start;
        Ok(())
    }

    fn exit_initialization_mode(&mut self, ctx: &Context) -> Result<(), String> {
        let scene = self.build_scene()?;
        ctx.logger.info(&format!(
            "heart scene: {} (cycle {} s, {})",
            scene
                .source
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or("built-in default".into()),
            scene.cycle_length,
            if scene.body.is_some() {
                "four-chamber 3D body: activation, unloading, EDPVR and inflation"
            } else if scene.has_solid() {
                "3D LV: unloading and inflation"
            } else {
                "all chambers lumped"
            }
        ));
        let heart = Heart::try_new(scene, self.start_time, self.p)?;
        for line in heart.take_log() {
            ctx.logger.info(&line);
        }
        self.heart = Some(heart);
        Ok(())
    }

    fn terminate(&mut self, _ctx: &Context) -> Result<(), String> {
        match &self.heart {
            Some(h) => h.write_timings(),
            None => Ok(()),
        }
    }

    fn get_real(&self, vr: u32) -> Result<f64, String> {
        if let Some(i) = Self::p_index(vr) {
            return Ok(self.p[i]);
        }
        let tmp;
        let heart = match &self.heart {
            Some(h) => h,
            None => {
                let scene = self.build_scene()?;
                if scene.has_solid() {
                    return Err(format!(
                        "value reference {vr}: a scene with a 3D chamber is evaluated after \
                         fmi2ExitInitializationMode (unloading)"
                    ));
                }
                tmp = Heart::new(scene, self.start_time, self.p);
                &tmp
            }
        };
        if let Some(i) = Self::v_index(vr) {
            return Ok(heart.state.v[i]);
        }
        if vr == VR_AVPD {
            return Ok(heart.long_axis_shortening());
        }
        if let Some(x) = crate::fourchamber_output::get_real(heart, vr) {
            return x;
        }
        match vr {
            VR_AVPD_MITRAL => return Ok(heart.avpd().0),
            VR_AVPD_TRICUSPID => return Ok(heart.avpd().1),
            VR_AT_PCT => return Ok(heart.at_it_pct().0),
            VR_IT_PCT => return Ok(heart.at_it_pct().1),
            _ => {}
        }
        if (VR_E..VR_E + 4).contains(&vr) {
            return Ok(heart.elastance((vr - VR_E) as usize));
        }
        if vr == VR_T_CYCLE {
            return Ok(heart.scene.cycle_length);
        }
        if (VR_CH..VR_CH + 40).contains(&vr) && (vr - VR_CH) % 10 < 6 {
            let (i, k) = (((vr - VR_CH) / 10) as usize, ((vr - VR_CH) % 10) as usize);
            let ChamberModel::Lumped(l) = &heart.scene.chambers[i] else {
                return Err(format!(
                    "{}_{} is a lumped-chamber parameter; {} is 3D in this scene",
                    CH_PARAMS[k].0,
                    Chamber::ALL[i].name(),
                    Chamber::ALL[i].name()
                ));
            };
            return Ok(lumped_param(l, k));
        }
        Err(format!("no Real variable with value reference {vr}"))
    }

    fn set_real(&mut self, vr: u32, value: f64) -> Result<(), String> {
        if let Some(i) = Self::p_index(vr) {
            self.p[i] = value;
            return Ok(());
        }
        if vr == VR_T_CYCLE || ((VR_CH..VR_CH + 40).contains(&vr) && (vr - VR_CH) % 10 < 6) {
            self.explicit.retain(|(r, _)| *r != vr);
            self.explicit.push((vr, value));
            return Ok(());
        }
        Err(format!("value reference {vr} cannot be set"))
    }

    fn get_string(&self, vr: u32) -> Result<String, String> {
        if vr == VR_SCENE {
            Ok(self.scene_param.clone())
        } else if vr == VR_RESULTS_DIR {
            Ok(self.results_dir.clone())
        } else {
            Err(format!("no String variable with value reference {vr}"))
        }
    }

    fn set_string(&mut self, vr: u32, value: &str) -> Result<(), String> {
        if vr == VR_RESULTS_DIR {
            self.results_dir = value.to_string();
            return Ok(());
        }
        if vr != VR_SCENE {
            return Err(format!("no String variable with value reference {vr}"));
        }
        self.scene_param = value.to_string();
        // Check early so a bad scene fails at fmi2SetString with the file's own error.
        self.build_scene().map(|_| ())
    }

    fn do_step(&mut self, t: f64, h: f64, _ctx: &Context) -> Result<StepOutcome, StepError> {
        let heart = self
            .heart
            .as_mut()
            .ok_or_else(|| StepError::Error("not initialized".into()))?;
        let saved = heart.state.clone();
        heart.state.p = self.p;
        heart.state.dp = self.dp;
        if let Err(e) = heart.step(t, h) {
            heart.state = saved;
            // a 3D chamber's Newton failure is numerical: the master may halve the step
            if e.recoverable {
                return Err(StepError::Discard(e.message));
            }
            return Err(StepError::Error(e.message));
        }
        self.p = heart.state.p;
        self.dp = [0.0; 4];
        Ok(StepOutcome::Continue)
    }

    fn set_real_input_derivative(&mut self, vr: u32, order: i32, value: f64) -> Result<(), String> {
        let i = Self::p_index(vr).ok_or_else(|| format!("value reference {vr} is not an input"))?;
        match order {
            1 => {
                self.dp[i] = value;
                Ok(())
            }
            // The pressure ramp is linear: a second derivative is accepted and ignored only if zero.
            2 if value == 0.0 => Ok(()),
            _ => Err(format!(
                "input derivatives of order {order} are not supported (only 1)"
            )),
        }
    }

    fn directional_derivative(
        &mut self,
        unknowns: &[u32],
        knowns: &[u32],
        seed: &[f64],
        out: &mut [f64],
    ) -> Result<(), String> {
        let heart = self.heart.as_mut().ok_or("not initialized")?;
        heart.resolve_dvdp()?;
        for (o, &u) in out.iter_mut().zip(unknowns) {
            let i = Self::v_index(u)
                .ok_or_else(|| format!("unknown {u} is not a volume output (V_LV..V_RA)"))?;
            let mut s = 0.0;
            for (&k, &x) in knowns.iter().zip(seed) {
                let j = Self::p_index(k)
                    .ok_or_else(|| format!("known {k} is not a pressure input (p_LV..p_RA)"))?;
                s += heart.state.dvdp[i * 4 + j] * x;
            }
            *o = s;
        }
        Ok(())
    }

    fn save_state(&self) -> State {
        State {
            heart: self.heart.as_ref().map(|h| h.state.clone()),
            p: self.p,
            dp: self.dp,
        }
    }

    fn restore_state(&mut self, s: &State) {
        if let (Some(h), Some(hs)) = (self.heart.as_mut(), &s.heart) {
            h.state = hs.clone();
        }
        self.p = s.p;
        self.dp = s.dp;
    }

    /// A state of another run (a checkpoint `cosim run --from` starts from) must have this
    /// heart's chambers: 3D mechanics (the LV or the four-chamber body) with the same number of
    /// unknowns (same mesh), or none.
    fn check_state(&self, s: &State) -> Result<(), String> {
        let here = self.heart.as_ref().map(|h| &h.state);
        let (Some(a), Some(b)) = (here, &s.heart) else {
            return match (here.is_some(), s.heart.is_some()) {
                (false, true) => Err("heart state given before the heart is initialized".into()),
                _ => Ok(()),
            };
        };
        let dofs = |st: &HeartState| st.solid.as_ref().map(|x| x.u.len());
        match (dofs(a), dofs(b)) {
            (x, y) if x == y => Ok(()),
            (Some(x), Some(y)) => Err(format!(
                "the state's 3D mechanics has {y} displacement unknowns, this heart's has {x}: another mesh or another 3D heart"
            )),
            (Some(_), None) => Err(
                "the state is of a lumped heart (no 3D chamber), this heart has a 3D one".into(),
            ),
            (None, _) => Err("the state has a 3D chamber, this heart is lumped".into()),
        }
    }

    fn serialize_state(s: &State) -> Vec<u8> {
        let mut out = Vec::new();
        fmi2::bytes::put_f64s(&mut out, &s.p);
        fmi2::bytes::put_f64s(&mut out, &s.dp);
        if let Some(h) = &s.heart {
            out.extend_from_slice(&h.to_bytes());
        }
        out
    }

    fn deserialize_state(b: &[u8]) -> Result<State, String> {
        let mut r = fmi2::bytes::Reader::new(b);
        let p: [f64; 4] = r
            .f64s()?
            .try_into()
            .map_err(|_| "heart state: p must have 4 entries")?;
        let dp: [f64; 4] = r
            .f64s()?
            .try_into()
            .map_err(|_| "heart state: dp must have 4 entries")?;
        let rest = r.rest();
        let heart = if rest.is_empty() {
            None
        } else {
            Some(HeartState::from_bytes(rest)?)
        };
        Ok(State { heart, p, dp })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variable_table_generates_valid_xml() {
        let xml = fmi2::xml::model_description(info());
        assert!(xml.contains("name=\"p_LV\"") && xml.contains("name=\"E_act_LV\""));
        assert!(xml.contains("providesDirectionalDerivative=\"true\""));
    }

    /// results_dir moves the 3D chamber's files into <results_dir>/lv3d (issue 16); empty keeps
    /// the scene's own [heart.LV.solid] output.
    #[test]
    fn results_dir_moves_the_solid_output() {
        let scene = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../models/scenes/lv-ellipsoid-coarse.toml"
        );
        let logger = fmi2::Logger::silent();
        let ctx = Context {
            instance_name: "t",
            resource_dir: None,
            logger: &logger,
        };
        let mut f = HeartFmu::instantiate(&ctx).unwrap();
        f.set_string(VR_SCENE, scene).unwrap();
        let out = |f: &HeartFmu| match &f.build_scene().unwrap().chambers[0] {
            ChamberModel::Solid(s) => s.output.clone(),
            _ => panic!("the coarse scene's LV is 3D"),
        };
        let own = out(&f).expect("the scene names an output folder");
        assert!(own.ends_with("results/lv-ellipsoid-coarse/lv3d"), "{own:?}");
        f.set_string(VR_RESULTS_DIR, "/tmp/run-x").unwrap();
        assert_eq!(out(&f), Some(PathBuf::from("/tmp/run-x/lv3d")));
        assert_eq!(f.get_string(VR_RESULTS_DIR).unwrap(), "/tmp/run-x");
    }
}

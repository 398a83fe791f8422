//! Van der Pol oscillator, the FMI Reference FMU `VanDerPol` re-implemented from its equations:
//! x0' = x1, x1' = mu (1 - x0^2) x1 - x0 (x0 = 2, x1 = 0, mu = 1), explicit Euler with solver
//! step 0.01 (both states updated from the old values).
use fmi2::{Context, FmuModel, ModelInfo, StepError, StepOutcome, Variable};

include!("../../common.rs");

const DT: f64 = 0.01;

pub struct VanDerPol {
    x: [f64; 2],
    mu: f64,
}

impl FmuModel for VanDerPol {
    type State = ([f64; 2], f64);
    fn info() -> &'static ModelInfo {
        static I: fmi2::statics::UnloadCell<ModelInfo> = fmi2::statics::UnloadCell::new();
        I.get_or_init(|| {
            let mut x0 = Variable::output("x0", 1, "1", "the first state");
            let mut x1 = Variable::output("x1", 3, "1", "the second state");
            let mut mu = Variable::parameter("mu", 5, 1.0, "1", "damping");
            x0.unit = None;
            x1.unit = None;
            mu.unit = None;
            let mut m = ModelInfo::new(
                "Van der Pol oscillator",
                "VanDerPol",
                "Van der Pol oscillator",
                vec![x0, x1, mu],
            );
            m.provides_directional_derivative = false;
            m.can_interpolate_inputs = false;
            m.default_stop_time = 20.0;
            m.default_step_size = 0.01;
            m
        })
    }
    fn instantiate(_: &Context) -> Result<Self, String> {
        Ok(VanDerPol {
            x: [2.0, 0.0],
            mu: 1.0,
        })
    }
    fn exit_initialization_mode(&mut self, _: &Context) -> Result<(), String> {
        Ok(())
    }
    fn get_real(&self, vr: u32) -> Result<f64, String> {
        match vr {
            1 => Ok(self.x[0]),
            3 => Ok(self.x[1]),
            5 => Ok(self.mu),
            _ => Err(format!("no Real variable {vr}")),
        }
    }
    fn set_real(&mut self, vr: u32, v: f64) -> Result<(), String> {
        match vr {
            5 => self.mu = v,
            _ => return Err(format!("cannot set {vr}")),
        }
        Ok(())
    }
    fn do_step(&mut self, _t: f64, h: f64, _: &Context) -> Result<StepOutcome, StepError> {
        let n = n_substeps(h, DT);
        let dt = h / n as f64;
        for _ in 0..n {
            let [x0, x1] = self.x;
            self.x = [
                x0 + dt * x1,
                x1 + dt * (self.mu * (1.0 - x0 * x0) * x1 - x0),
            ];
        }
        Ok(StepOutcome::Continue)
    }
    fn save_state(&self) -> ([f64; 2], f64) {
        (self.x, self.mu)
    }
    fn restore_state(&mut self, s: &([f64; 2], f64)) {
        (self.x, self.mu) = *s;
    }
    fn serialize_state(s: &([f64; 2], f64)) -> Vec<u8> {
        let mut o = Vec::new();
        fmi2::bytes::put_f64s(&mut o, &[s.0[0], s.0[1], s.1]);
        o
    }
    fn deserialize_state(b: &[u8]) -> Result<([f64; 2], f64), String> {
        let v = fmi2::bytes::Reader::new(b).f64s()?;
        if v.len() != 3 {
            return Err("VanDerPol state has 3 numbers".into());
        }
        Ok(([v[0], v[1]], v[2]))
    }
}

fmi2::export_fmu!(VanDerPol);

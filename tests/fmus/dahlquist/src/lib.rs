//! Dahlquist test equation, the FMI Reference FMU `Dahlquist` re-implemented from its equation:
//! x' = -k x, x(0) = 1, k = 1, explicit Euler with solver step 0.1 (= the communication step of
//! the reference run), so x_{n+1} = (1 - k dt) x_n.
use fmi2::{Context, FmuModel, ModelInfo, StepError, StepOutcome, Variable};

include!("../../common.rs");

const DT: f64 = 0.1;

pub struct Dahlquist {
    x: f64,
    k: f64,
}

impl FmuModel for Dahlquist {
    type State = (f64, f64);
    fn info() -> &'static ModelInfo {
        static I: fmi2::statics::UnloadCell<ModelInfo> = fmi2::statics::UnloadCell::new();
        I.get_or_init(|| {
            let mut x = Variable::output("x", 1, "1", "the only state");
            x.unit = None;
            let mut k = Variable::parameter("k", 3, 1.0, "1/s", "decay rate");
            k.unit = None;
            let mut m = ModelInfo::new(
                "Dahlquist",
                "Dahlquist",
                "Dahlquist test equation x' = -k x",
                vec![x, k],
            );
            m.provides_directional_derivative = false;
            m.can_interpolate_inputs = false;
            m.default_stop_time = 10.0;
            m.default_step_size = 0.1;
            m
        })
    }
    fn instantiate(_: &Context) -> Result<Self, String> {
        Ok(Dahlquist { x: 1.0, k: 1.0 })
    }
    fn exit_initialization_mode(&mut self, _: &Context) -> Result<(), String> {
        Ok(())
    }
    fn get_real(&self, vr: u32) -> Result<f64, String> {
        match vr {
            1 => Ok(self.x),
            3 => Ok(self.k),
            _ => Err(format!("no Real variable {vr}")),
        }
    }
    fn set_real(&mut self, vr: u32, v: f64) -> Result<(), String> {
        match vr {
            3 => self.k = v,
            _ => return Err(format!("cannot set {vr}")),
        }
        Ok(())
    }
    fn do_step(&mut self, _t: f64, h: f64, _: &Context) -> Result<StepOutcome, StepError> {
        let n = n_substeps(h, DT);
        let dt = h / n as f64;
        for _ in 0..n {
            self.x += dt * (-self.k * self.x);
        }
        Ok(StepOutcome::Continue)
    }
    fn save_state(&self) -> (f64, f64) {
        (self.x, self.k)
    }
    fn restore_state(&mut self, s: &(f64, f64)) {
        (self.x, self.k) = *s;
    }
    fn serialize_state(s: &(f64, f64)) -> Vec<u8> {
        let mut o = Vec::new();
        fmi2::bytes::put_f64s(&mut o, &[s.0, s.1]);
        o
    }
    fn deserialize_state(b: &[u8]) -> Result<(f64, f64), String> {
        let v = fmi2::bytes::Reader::new(b).f64s()?;
        if v.len() != 2 {
            return Err("Dahlquist state has 2 numbers".into());
        }
        Ok((v[0], v[1]))
    }
}

fmi2::export_fmu!(Dahlquist);

//! Bouncing ball, the FMI Reference FMU `BouncingBall` re-implemented from its equations:
//! h' = v, v' = g (h = 1 m, v = 0, g = -9.81 m/s^2, e = 0.7), explicit Euler with solver step
//! 0.001 s; after each solver step, when h <= 0 and v < 0: h = DBL_MIN, v = -e v, and if then
//! v < v_min = 0.1 m/s the ball rests (v = 0, g = 0).
use fmi2::{Context, FmuModel, ModelInfo, StepError, StepOutcome, Variable};

include!("../../common.rs");

const DT: f64 = 0.001;
const V_MIN: f64 = 0.1;

#[derive(Clone, Copy)]
pub struct BouncingBall {
    h: f64,
    v: f64,
    g: f64,
    e: f64,
}

impl FmuModel for BouncingBall {
    type State = BouncingBall;
    fn info() -> &'static ModelInfo {
        static I: fmi2::statics::UnloadCell<ModelInfo> = fmi2::statics::UnloadCell::new();
        I.get_or_init(|| {
            let h = Variable::output("h", 1, "m", "height");
            let mut v = Variable::output("v", 3, "1", "velocity (m/s)");
            let mut g = Variable::parameter("g", 5, -9.81, "1", "gravity acceleration (m/s2)");
            let mut e = Variable::parameter("e", 6, 0.7, "1", "coefficient of restitution").with_range(0.5, 1.0);
            v.unit = None;
            g.unit = None;
            e.unit = None;
            let mut m = ModelInfo::new("BouncingBall", "BouncingBall", "This model calculates the trajectory, over time, of a ball dropped from a height of 1 m", vec![h, v, g, e]);
            m.provides_directional_derivative = false;
            m.can_interpolate_inputs = false;
            m.default_stop_time = 3.0;
            m.default_step_size = 0.01;
            m
        })
    }
    fn instantiate(_: &Context) -> Result<Self, String> {
        Ok(BouncingBall {
            h: 1.0,
            v: 0.0,
            g: -9.81,
            e: 0.7,
        })
    }
    fn exit_initialization_mode(&mut self, _: &Context) -> Result<(), String> {
        Ok(())
    }
    fn get_real(&self, vr: u32) -> Result<f64, String> {
        match vr {
            1 => Ok(self.h),
            3 => Ok(self.v),
            5 => Ok(self.g),
            6 => Ok(self.e),
            _ => Err(format!("no Real variable {vr}")),
        }
    }
    fn set_real(&mut self, vr: u32, x: f64) -> Result<(), String> {
        match vr {
            5 => self.g = x,
            6 => self.e = x,
            _ => return Err(format!("cannot set {vr}")),
        }
        Ok(())
    }
    fn do_step(&mut self, _t: f64, h: f64, _: &Context) -> Result<StepOutcome, StepError> {
        let n = n_substeps(h, DT);
        let dt = h / n as f64;
        for _ in 0..n {
            let (hh, vv) = (self.h, self.v);
            self.h = hh + dt * vv;
            self.v = vv + dt * self.g;
            if self.h <= 0.0 && self.v < 0.0 {
                self.h = f64::MIN_POSITIVE;
                self.v *= -self.e;
                if self.v < V_MIN {
                    self.v = 0.0;
                    self.g = 0.0;
                }
            }
        }
        Ok(StepOutcome::Continue)
    }
    fn save_state(&self) -> BouncingBall {
        *self
    }
    fn restore_state(&mut self, s: &BouncingBall) {
        *self = *s;
    }
    fn serialize_state(s: &BouncingBall) -> Vec<u8> {
        let mut o = Vec::new();
        fmi2::bytes::put_f64s(&mut o, &[s.h, s.v, s.g, s.e]);
        o
    }
    fn deserialize_state(b: &[u8]) -> Result<BouncingBall, String> {
        let v = fmi2::bytes::Reader::new(b).f64s()?;
        if v.len() != 4 {
            return Err("BouncingBall state has 4 numbers".into());
        }
        Ok(BouncingBall {
            h: v[0],
            v: v[1],
            g: v[2],
            e: v[3],
        })
    }
}

fmi2::export_fmu!(BouncingBall);

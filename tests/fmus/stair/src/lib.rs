//! Stair, the FMI Reference FMU `Stair` re-implemented from its description: an Integer counter
//! that starts at 1 and increases by 1 at each whole second (a time event, detected after each
//! solver step of 0.2 s with the tolerance (1 + |t|) eps); when it reaches 10 the model ends the
//! simulation (fmi2Discard with fmi2Terminated), so a run to 10 s stops at t = 9 s.
use fmi2::{Context, FmuModel, ModelInfo, StepError, StepOutcome, VarType, Variable};

include!("../../common.rs");

const DT: f64 = 0.2;

#[derive(Clone, Copy)]
pub struct Stair {
    counter: i32,
    t: f64,
    next_event: f64,
}

impl FmuModel for Stair {
    type State = Stair;
    fn info() -> &'static ModelInfo {
        static I: fmi2::statics::UnloadCell<ModelInfo> = fmi2::statics::UnloadCell::new();
        I.get_or_init(|| {
            let c = Variable::discrete_output("counter", 1, VarType::Integer, "counts the seconds");
            let mut m = ModelInfo::new(
                "Stair",
                "Stair",
                "This model generates a stair signal using time events",
                vec![c],
            );
            m.provides_directional_derivative = false;
            m.can_interpolate_inputs = false;
            m.default_stop_time = 10.0;
            m.default_step_size = 0.2;
            m
        })
    }
    fn instantiate(_: &Context) -> Result<Self, String> {
        Ok(Stair {
            counter: 1,
            t: 0.0,
            next_event: 1.0,
        })
    }
    fn setup_experiment(
        &mut self,
        start: f64,
        _: Option<f64>,
        _: Option<f64>,
    ) -> Result<(), String> {
        self.t = start;
        self.next_event = start.floor() + 1.0;
        Ok(())
    }
    fn exit_initialization_mode(&mut self, _: &Context) -> Result<(), String> {
        Ok(())
    }
    fn get_real(&self, vr: u32) -> Result<f64, String> {
        Err(format!("no Real variable {vr}"))
    }
    fn set_real(&mut self, vr: u32, _: f64) -> Result<(), String> {
        Err(format!("no Real variable {vr}"))
    }
    fn get_integer(&self, vr: u32) -> Result<i32, String> {
        if vr == 1 {
            Ok(self.counter)
        } else {
            Err(format!("no Integer variable {vr}"))
        }
    }
    fn do_step(&mut self, t: f64, h: f64, _: &Context) -> Result<StepOutcome, StepError> {
        let n = n_substeps(h, DT);
        let dt = h / n as f64;
        self.t = t;
        for i in 0..n {
            self.t = if i + 1 == n { t + h } else { self.t + dt };
            if self.t + (1.0 + self.t.abs()) * f64::EPSILON >= self.next_event {
                self.counter += 1;
                self.next_event += 1.0;
            }
            if self.counter >= 10 {
                return Ok(StepOutcome::Terminate {
                    time: self.t,
                    reason: "counter reached 10".into(),
                });
            }
        }
        Ok(StepOutcome::Continue)
    }
    fn save_state(&self) -> Stair {
        *self
    }
    fn restore_state(&mut self, s: &Stair) {
        *self = *s;
    }
    fn serialize_state(s: &Stair) -> Vec<u8> {
        let mut o = Vec::new();
        fmi2::bytes::put_f64s(&mut o, &[s.counter as f64, s.t, s.next_event]);
        o
    }
    fn deserialize_state(b: &[u8]) -> Result<Stair, String> {
        let v = fmi2::bytes::Reader::new(b).f64s()?;
        if v.len() != 3 {
            return Err("Stair state has 3 numbers".into());
        }
        Ok(Stair {
            counter: v[0] as i32,
            t: v[1],
            next_event: v[2],
        })
    }
}

fmi2::export_fmu!(Stair);

//! Resource, the FMI Reference FMU `Resource` re-implemented: the Integer output y is the first
//! byte of `resources/y.txt` (the character 'a', so y = 97), read at fmi2ExitInitializationMode
//! from the resource location the importer passed to fmi2Instantiate.
use fmi2::{Context, FmuModel, ModelInfo, StepError, StepOutcome, VarType, Variable};

pub struct Resource {
    y: i32,
    dir: Option<std::path::PathBuf>,
}

impl FmuModel for Resource {
    type State = i32;
    fn info() -> &'static ModelInfo {
        static I: fmi2::statics::UnloadCell<ModelInfo> = fmi2::statics::UnloadCell::new();
        I.get_or_init(|| {
            let y = Variable::discrete_output(
                "y",
                1,
                VarType::Integer,
                "first byte of resources/y.txt",
            );
            let mut m = ModelInfo::new(
                "Resource",
                "Resource",
                "This model loads data from a resource file",
                vec![y],
            );
            m.provides_directional_derivative = false;
            m.can_interpolate_inputs = false;
            m.default_stop_time = 1.0;
            m.default_step_size = 1.0;
            m
        })
    }
    fn instantiate(ctx: &Context) -> Result<Self, String> {
        Ok(Resource {
            y: 0,
            dir: ctx.resource_dir.map(|p| p.to_path_buf()),
        })
    }
    fn exit_initialization_mode(&mut self, _: &Context) -> Result<(), String> {
        let dir = self
            .dir
            .as_ref()
            .ok_or("no resource location was given to fmi2Instantiate")?;
        let p = dir.join("y.txt");
        let b = std::fs::read(&p).map_err(|e| format!("{}: {e}", p.display()))?;
        self.y = *b
            .first()
            .ok_or_else(|| format!("{} is empty", p.display()))? as i32;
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
            Ok(self.y)
        } else {
            Err(format!("no Integer variable {vr}"))
        }
    }
    fn do_step(&mut self, _t: f64, _h: f64, _: &Context) -> Result<StepOutcome, StepError> {
        Ok(StepOutcome::Continue)
    }
    fn save_state(&self) -> i32 {
        self.y
    }
    fn restore_state(&mut self, s: &i32) {
        self.y = *s;
    }
    fn serialize_state(s: &i32) -> Vec<u8> {
        s.to_le_bytes().to_vec()
    }
    fn deserialize_state(b: &[u8]) -> Result<i32, String> {
        Ok(i32::from_le_bytes(
            b.try_into().map_err(|_| "Resource state is 4 bytes")?,
        ))
    }
}

fmi2::export_fmu!(Resource);

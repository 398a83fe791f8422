//! FMI 2.0 Co-Simulation export layer shared by every FMU of the workspace.
//!
//! A model is a plain Rust value implementing [`FmuModel`] plus its variable table ([`ModelInfo`]);
//! [`export_fmu!`] emits the 34 common and co-simulation `fmi2*` C functions of the FMI 2.0 standard
//! (exact names and signatures of `fmi2Functions.h`), a state machine with an allowed-state check per
//! function, panic catching at the boundary, logging through the importer's callback, FMU state
//! get/set/free/serialize, directional derivatives and input derivatives. `modelDescription.xml` is
//! generated from the same table ([`xml::model_description`]) and exported from the shared object
//! itself (`fmi2rs_model_description`), so the packager ([`package`]) never sees a second copy.
//!
//! The layer knows nothing of physics; the models know nothing of C.

pub mod abi;
pub mod package;
pub mod statics;
pub mod units;
pub mod variables;
pub mod xml;

pub use variables::{Causality, Initial, ModelInfo, Phase, Value, VarType, Variability, Variable};

use std::ffi::{CString, c_char, c_int, c_void};

/// Log categories declared in modelDescription.xml and accepted by fmi2SetDebugLogging.
pub const LOG_CATEGORIES: &[(&str, &str)] = &[
    (
        "logStatusError",
        "errors: calls rejected, steps that failed",
    ),
    ("logStatusWarning", "warnings"),
    (
        "logStatusDiscard",
        "steps discarded (the master may roll back and retry)",
    ),
    (
        "logInfo",
        "informative messages: initialization, solver statistics",
    ),
    ("logAll", "all of the above"),
];

/// fmi2CallbackLogger: `(env, instanceName, status, category, message, ...)`; the message is a printf
/// format, so the layer passes the text with '%' escaped and no variadic arguments.
pub type LoggerFn =
    unsafe extern "C" fn(*mut c_void, *const c_char, c_int, *const c_char, *const c_char, ...);

/// The importer's logger for one instance.
#[derive(Clone)]
pub struct Logger {
    callback: Option<LoggerFn>,
    env: *mut c_void,
    instance: CString,
    /// fmi2SetDebugLogging / loggingOn: informative messages are only sent when on.
    pub logging_on: bool,
    /// Enabled categories (empty = all, when logging is on).
    pub categories: Vec<String>,
}

impl Logger {
    pub fn new(
        callback: Option<LoggerFn>,
        env: *mut c_void,
        instance: &str,
        logging_on: bool,
    ) -> Self {
        Logger {
            callback,
            env,
            instance: CString::new(instance.replace('\0', "")).unwrap_or_default(),
            logging_on,
            categories: Vec::new(),
        }
    }

    /// A logger that discards everything (tests, in-process use).
    pub fn silent() -> Self {
        Logger::new(None, std::ptr::null_mut(), "", false)
    }

    fn enabled(&self, category: &str) -> bool {
        self.logging_on
            && (self.categories.is_empty()
                || self
                    .categories
                    .iter()
                    .any(|c| c == category || c == "logAll"))
    }

    fn send(&self, status: c_int, category: &str, msg: &str) {
        if let Some(cb) = self.callback {
            let cat = CString::new(category).unwrap_or_default();
            // The message is a printf format (FMI 2.0 section 2.1.5). Importers that format it (C tools)
            // and those that print it as is (fmpy's Python logger) both show the text when it is passed
            // as the format itself with every '%' escaped and no arguments.
            let text = CString::new(msg.replace('\0', " ").replace('%', "%%")).unwrap_or_default();
            // SAFETY: the callback was given by the importer for this instance; all strings are valid
            // NUL-terminated C strings that outlive the call; the format has no conversions.
            unsafe {
                cb(
                    self.env,
                    self.instance.as_ptr(),
                    status,
                    cat.as_ptr(),
                    text.as_ptr(),
                )
            };
        }
    }

    /// Errors are always reported, whatever the logging flag (the importer needs the reason).
    pub fn error(&self, msg: &str) {
        self.send(abi::FMI2_ERROR, "logStatusError", msg);
    }
    pub fn discard(&self, msg: &str) {
        self.send(abi::FMI2_DISCARD, "logStatusDiscard", msg);
    }
    pub fn warning(&self, msg: &str) {
        self.send(abi::FMI2_WARNING, "logStatusWarning", msg);
    }
    pub fn info(&self, msg: &str) {
        if self.enabled("logInfo") {
            self.send(abi::FMI2_OK, "logInfo", msg);
        }
    }
}

/// What a model sees of its instance.
pub struct Context<'a> {
    pub instance_name: &'a str,
    /// The FMU's `resources/` folder, from the `file://` URI the importer passed.
    pub resource_dir: Option<&'a std::path::Path>,
    pub logger: &'a Logger,
}

/// Result of a successful step.
#[derive(Debug, Clone, PartialEq)]
pub enum StepOutcome {
    Continue,
    /// The model ends the simulation at `time` (e.g. Stair past its last stair): reported as
    /// fmi2Discard with `fmi2Terminated = true` and `fmi2LastSuccessfulTime = time`.
    Terminate {
        time: f64,
        reason: String,
    },
}

/// A step that could not be taken. The model must leave its state as it was at the step's start.
#[derive(Debug, Clone, PartialEq)]
pub enum StepError {
    /// A numerical failure: the importer may roll back and retry with a smaller step (fmi2Discard).
    Discard(String),
    /// Bad input or a broken model (fmi2Error).
    Error(String),
}

/// An FMU model: its equations and its variable table.
pub trait FmuModel: Sized + 'static {
    /// Everything needed to roll back: plain data, no pointers, so it serializes.
    type State: Clone;

    fn info() -> &'static ModelInfo;
    fn instantiate(ctx: &Context) -> Result<Self, String>;

    fn setup_experiment(
        &mut self,
        _start: f64,
        _stop: Option<f64>,
        _tolerance: Option<f64>,
    ) -> Result<(), String> {
        Ok(())
    }
    fn enter_initialization_mode(&mut self, _ctx: &Context) -> Result<(), String> {
        Ok(())
    }
    fn exit_initialization_mode(&mut self, ctx: &Context) -> Result<(), String>;
    fn terminate(&mut self, _ctx: &Context) -> Result<(), String> {
        Ok(())
    }

    fn get_real(&self, vr: u32) -> Result<f64, String>;
    /// Called after the layer checked causality, variability, finiteness and the declared range.
    fn set_real(&mut self, vr: u32, value: f64) -> Result<(), String>;
    fn get_integer(&self, vr: u32) -> Result<i32, String> {
        Err(format!("no Integer variable with value reference {vr}"))
    }
    fn set_integer(&mut self, vr: u32, _value: i32) -> Result<(), String> {
        Err(format!("no Integer variable with value reference {vr}"))
    }
    fn get_boolean(&self, vr: u32) -> Result<bool, String> {
        Err(format!("no Boolean variable with value reference {vr}"))
    }
    fn set_boolean(&mut self, vr: u32, _value: bool) -> Result<(), String> {
        Err(format!("no Boolean variable with value reference {vr}"))
    }
    fn get_string(&self, vr: u32) -> Result<String, String> {
        Err(format!("no String variable with value reference {vr}"))
    }
    fn set_string(&mut self, vr: u32, _value: &str) -> Result<(), String> {
        Err(format!("no String variable with value reference {vr}"))
    }

    /// Advance from `t` to `t + h`. On `Err` the model state must be unchanged.
    fn do_step(&mut self, t: f64, h: f64, ctx: &Context) -> Result<StepOutcome, StepError>;

    /// d^order u / dt^order of a real input over the next step (canInterpolateInputs).
    fn set_real_input_derivative(
        &mut self,
        vr: u32,
        order: i32,
        _value: f64,
    ) -> Result<(), String> {
        Err(format!(
            "input derivatives of order {order} are not supported (value reference {vr})"
        ))
    }

    /// Directional derivative: out = (d unknowns / d knowns) * seed.
    fn directional_derivative(
        &mut self,
        _unknowns: &[u32],
        _knowns: &[u32],
        _seed: &[f64],
        _out: &mut [f64],
    ) -> Result<(), String> {
        Err("directional derivatives are not provided by this model".into())
    }

    fn save_state(&self) -> Self::State;
    fn restore_state(&mut self, state: &Self::State);
    fn serialize_state(state: &Self::State) -> Vec<u8>;
    fn deserialize_state(bytes: &[u8]) -> Result<Self::State, String>;
    /// Whether a deserialized `state` (possibly of another run, e.g. a checkpoint another scene
    /// starts from) fits this instance, e.g. has the dimensions of its mesh.
    /// fmi2DeSerializeFMUstate fails with this message otherwise, so no unfit state is ever set.
    fn check_state(&self, _state: &Self::State) -> Result<(), String> {
        Ok(())
    }
}

/// Little-endian byte writer/reader for hand-rolled, pointer-free state serialization: the one
/// serializer of every FMU state in the workspace (scalars as 8 bytes, arrays as a u64 length
/// followed by the values).
pub mod bytes {
    pub fn put_u64(out: &mut Vec<u8>, x: u64) {
        out.extend_from_slice(&x.to_le_bytes());
    }
    pub fn put_f64(out: &mut Vec<u8>, x: f64) {
        out.extend_from_slice(&x.to_le_bytes());
    }
    pub fn put_f64s(out: &mut Vec<u8>, xs: &[f64]) {
        put_u64(out, xs.len() as u64);
        for x in xs {
            put_f64(out, *x);
        }
    }
    pub struct Reader<'a> {
        b: &'a [u8],
        pos: usize,
    }
    impl<'a> Reader<'a> {
        pub fn new(b: &'a [u8]) -> Self {
            Reader { b, pos: 0 }
        }
        pub fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
            if self.pos + n > self.b.len() {
                return Err(format!(
                    "serialized state truncated at byte {} (need {n} more)",
                    self.pos
                ));
            }
            let s = &self.b[self.pos..self.pos + n];
            self.pos += n;
            Ok(s)
        }
        pub fn u64(&mut self) -> Result<u64, String> {
            Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
        }
        pub fn f64(&mut self) -> Result<f64, String> {
            Ok(f64::from_le_bytes(self.take(8)?.try_into().unwrap()))
        }
        pub fn f64s(&mut self) -> Result<Vec<f64>, String> {
            let n = self.u64()? as usize;
            if n > (self.b.len() - self.pos) / 8 {
                return Err(format!(
                    "serialized state: array length {n} exceeds the data"
                ));
            }
            (0..n).map(|_| self.f64()).collect()
        }
        /// An array of exactly `N` values (written by [`put_f64s`]).
        pub fn f64_array<const N: usize>(&mut self, what: &str) -> Result<[f64; N], String> {
            let v = self.f64s()?;
            let n = v.len();
            v.try_into()
                .map_err(|_| format!("serialized state: {what} has {n} entries, expected {N}"))
        }
        /// Bytes consumed so far.
        pub fn position(&self) -> usize {
            self.pos
        }
        pub fn rest(&self) -> &'a [u8] {
            &self.b[self.pos..]
        }
        pub fn done(&self) -> Result<(), String> {
            if self.pos == self.b.len() {
                Ok(())
            } else {
                Err(format!(
                    "serialized state has {} trailing bytes",
                    self.b.len() - self.pos
                ))
            }
        }
    }
}

/// Emit the 34 `fmi2*` functions (and `fmi2rs_model_description`) for a model type.
/// Use once per cdylib: `fmi2::export_fmu!(MyModel);`
#[macro_export]
macro_rules! export_fmu {
    ($model:ty) => {
        const _: () = {
            use std::ffi::{c_char, c_int, c_void};
            use $crate::abi as a;

            // Free the library's cached statics when the loader unmaps it (fmpy loads and unloads
            // the binary per instance; see fmi2::statics).
            #[cfg(target_os = "linux")]
            #[used]
            #[unsafe(link_section = ".fini_array")]
            static FMI2RS_FREE_STATICS: extern "C" fn() = {
                extern "C" fn free_statics() {
                    let _ = std::panic::catch_unwind($crate::statics::free_all);
                }
                free_statics
            };
            #[unsafe(no_mangle)]
            pub extern "C" fn fmi2rs_model_description() -> *const c_char {
                a::model_description_ptr::<$model>()
            }
            #[unsafe(no_mangle)]
            pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
                c"default".as_ptr()
            }
            #[unsafe(no_mangle)]
            pub extern "C" fn fmi2GetVersion() -> *const c_char {
                c"2.0".as_ptr()
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetDebugLogging(
                c: *mut c_void,
                on: c_int,
                n: usize,
                cats: *const *const c_char,
            ) -> c_int {
                unsafe { a::set_debug_logging::<$model>(c, on, n, cats) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2Instantiate(
                name: *const c_char,
                ty: c_int,
                guid: *const c_char,
                res: *const c_char,
                f: *const a::CallbackFunctions,
                visible: c_int,
                logging: c_int,
            ) -> *mut c_void {
                unsafe { a::instantiate::<$model>(name, ty, guid, res, f, visible, logging) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2FreeInstance(c: *mut c_void) {
                unsafe { a::free_instance::<$model>(c) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetupExperiment(
                c: *mut c_void,
                tol_def: c_int,
                tol: f64,
                start: f64,
                stop_def: c_int,
                stop: f64,
            ) -> c_int {
                unsafe { a::setup_experiment::<$model>(c, tol_def, tol, start, stop_def, stop) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2EnterInitializationMode(c: *mut c_void) -> c_int {
                unsafe { a::enter_initialization_mode::<$model>(c) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2ExitInitializationMode(c: *mut c_void) -> c_int {
                unsafe { a::exit_initialization_mode::<$model>(c) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2Terminate(c: *mut c_void) -> c_int {
                unsafe { a::terminate::<$model>(c) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2Reset(c: *mut c_void) -> c_int {
                unsafe { a::reset::<$model>(c) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetReal(
                c: *mut c_void,
                vr: *const u32,
                n: usize,
                v: *mut f64,
            ) -> c_int {
                unsafe { a::get_real::<$model>(c, vr, n, v) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetInteger(
                c: *mut c_void,
                vr: *const u32,
                n: usize,
                v: *mut c_int,
            ) -> c_int {
                unsafe { a::get_integer::<$model>(c, vr, n, v) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetBoolean(
                c: *mut c_void,
                vr: *const u32,
                n: usize,
                v: *mut c_int,
            ) -> c_int {
                unsafe { a::get_boolean::<$model>(c, vr, n, v) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetString(
                c: *mut c_void,
                vr: *const u32,
                n: usize,
                v: *mut *const c_char,
            ) -> c_int {
                unsafe { a::get_string::<$model>(c, vr, n, v) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetReal(
                c: *mut c_void,
                vr: *const u32,
                n: usize,
                v: *const f64,
            ) -> c_int {
                unsafe { a::set_real::<$model>(c, vr, n, v) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetInteger(
                c: *mut c_void,
                vr: *const u32,
                n: usize,
                v: *const c_int,
            ) -> c_int {
                unsafe { a::set_integer::<$model>(c, vr, n, v) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetBoolean(
                c: *mut c_void,
                vr: *const u32,
                n: usize,
                v: *const c_int,
            ) -> c_int {
                unsafe { a::set_boolean::<$model>(c, vr, n, v) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetString(
                c: *mut c_void,
                vr: *const u32,
                n: usize,
                v: *const *const c_char,
            ) -> c_int {
                unsafe { a::set_string::<$model>(c, vr, n, v) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetFMUstate(c: *mut c_void, s: *mut *mut c_void) -> c_int {
                unsafe { a::get_fmu_state::<$model>(c, s) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetFMUstate(c: *mut c_void, s: *mut c_void) -> c_int {
                unsafe { a::set_fmu_state::<$model>(c, s) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2FreeFMUstate(
                c: *mut c_void,
                s: *mut *mut c_void,
            ) -> c_int {
                unsafe { a::free_fmu_state::<$model>(c, s) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
                c: *mut c_void,
                s: *mut c_void,
                size: *mut usize,
            ) -> c_int {
                unsafe { a::serialized_fmu_state_size::<$model>(c, s, size) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SerializeFMUstate(
                c: *mut c_void,
                s: *mut c_void,
                buf: *mut c_char,
                size: usize,
            ) -> c_int {
                unsafe { a::serialize_fmu_state::<$model>(c, s, buf, size) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
                c: *mut c_void,
                buf: *const c_char,
                size: usize,
                s: *mut *mut c_void,
            ) -> c_int {
                unsafe { a::deserialize_fmu_state::<$model>(c, buf, size, s) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
                c: *mut c_void,
                unk: *const u32,
                n_unk: usize,
                kn: *const u32,
                n_kn: usize,
                dv_kn: *const f64,
                dv_unk: *mut f64,
            ) -> c_int {
                unsafe {
                    a::get_directional_derivative::<$model>(c, unk, n_unk, kn, n_kn, dv_kn, dv_unk)
                }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
                c: *mut c_void,
                vr: *const u32,
                n: usize,
                order: *const c_int,
                v: *const f64,
            ) -> c_int {
                unsafe { a::set_real_input_derivatives::<$model>(c, vr, n, order, v) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
                c: *mut c_void,
                vr: *const u32,
                n: usize,
                order: *const c_int,
                v: *mut f64,
            ) -> c_int {
                unsafe { a::get_real_output_derivatives::<$model>(c, vr, n, order, v) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2DoStep(
                c: *mut c_void,
                t: f64,
                h: f64,
                no_prior: c_int,
            ) -> c_int {
                unsafe { a::do_step::<$model>(c, t, h, no_prior) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2CancelStep(c: *mut c_void) -> c_int {
                unsafe { a::cancel_step::<$model>(c) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetStatus(
                c: *mut c_void,
                k: c_int,
                v: *mut c_int,
            ) -> c_int {
                unsafe { a::get_status::<$model>(c, k, v) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetRealStatus(
                c: *mut c_void,
                k: c_int,
                v: *mut f64,
            ) -> c_int {
                unsafe { a::get_real_status::<$model>(c, k, v) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetIntegerStatus(
                c: *mut c_void,
                k: c_int,
                v: *mut c_int,
            ) -> c_int {
                unsafe { a::get_integer_status::<$model>(c, k, v) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetBooleanStatus(
                c: *mut c_void,
                k: c_int,
                v: *mut c_int,
            ) -> c_int {
                unsafe { a::get_boolean_status::<$model>(c, k, v) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetStringStatus(
                c: *mut c_void,
                k: c_int,
                v: *mut *const c_char,
            ) -> c_int {
                unsafe { a::get_string_status::<$model>(c, k, v) }
            }
        };
    };
}

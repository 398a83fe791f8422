//! The C side: FMI 2.0 types of `fmi2TypesPlatform.h` / `fmi2FunctionTypes.h`, the instance state
//! machine (FMI 2.0 section 4.2.4, co-simulation state diagram) and one generic function per `fmi2*`
//! entry point. Every entry point checks its instance pointer and allowed states, catches panics and
//! logs through the importer's callback; nothing unwinds across `extern "C"`.

use crate::variables::{Phase, VarType};
use crate::{Context, FmuModel, Logger, LoggerFn, StepError, StepOutcome};
use std::ffi::{CStr, CString, c_char, c_int, c_void};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;

pub const FMI2_OK: c_int = 0;
pub const FMI2_WARNING: c_int = 1;
pub const FMI2_DISCARD: c_int = 2;
pub const FMI2_ERROR: c_int = 3;
pub const FMI2_FATAL: c_int = 4;
pub const FMI2_PENDING: c_int = 5;

pub const FMI2_CO_SIMULATION: c_int = 1;

/// fmi2StatusKind
pub const FMI2_DO_STEP_STATUS: c_int = 0;
pub const FMI2_PENDING_STATUS: c_int = 1;
pub const FMI2_LAST_SUCCESSFUL_TIME: c_int = 2;
pub const FMI2_TERMINATED: c_int = 3;

/// fmi2CallbackFunctions
#[repr(C)]
pub struct CallbackFunctions {
    pub logger: Option<LoggerFn>,
    pub allocate_memory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    pub free_memory: Option<unsafe extern "C" fn(*mut c_void)>,
    pub step_finished: Option<unsafe extern "C" fn(*mut c_void, c_int)>,
    pub component_environment: *mut c_void,
}

/// Co-simulation states of FMI 2.0 (section 4.2.4). StepInProgress/StepCanceled do not occur: steps
/// are synchronous.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    Instantiated = 1,
    InitializationMode = 2,
    StepComplete = 4,
    StepFailed = 8,
    Terminated = 16,
    Error = 32,
}

const ALL: u32 = 1 | 2 | 4 | 8 | 16 | 32;
const M_SETUP: u32 = Mode::Instantiated as u32;
const M_ENTER_INIT: u32 = Mode::Instantiated as u32;
const M_EXIT_INIT: u32 = Mode::InitializationMode as u32;
const M_TERMINATE: u32 = Mode::StepComplete as u32 | Mode::StepFailed as u32;
const M_GET: u32 = Mode::InitializationMode as u32
    | Mode::StepComplete as u32
    | Mode::StepFailed as u32
    | Mode::Terminated as u32
    | Mode::Error as u32;
const M_SET: u32 =
    Mode::Instantiated as u32 | Mode::InitializationMode as u32 | Mode::StepComplete as u32;
const M_DO_STEP: u32 = Mode::StepComplete as u32;
const M_DIRDER: u32 =
    Mode::InitializationMode as u32 | Mode::StepComplete as u32 | Mode::StepFailed as u32;
const M_STATUS: u32 = Mode::StepComplete as u32 | Mode::StepFailed as u32 | Mode::Terminated as u32;
const M_OUTPUT_DER: u32 = Mode::StepComplete as u32
    | Mode::StepFailed as u32
    | Mode::Terminated as u32
    | Mode::Error as u32;

/// One FMU instance.
pub struct Instance<M: FmuModel> {
    model: M,
    name: String,
    resource_dir: Option<PathBuf>,
    logger: Logger,
    mode: Mode,
    time: f64,
    start_time: f64,
    stop_time: Option<f64>,
    terminated: bool,
    /// fmi2GetString results must stay valid until the next call.
    strings: Vec<CString>,
}

/// A saved FMU state: the model's state plus the layer's (time, mode, terminated).
pub struct Snapshot<S> {
    model: S,
    time: f64,
    mode: Mode,
    terminated: bool,
}

/// Split borrows: a context referring to the instance data and the model mutably.
macro_rules! ctx {
    ($inst:expr) => {
        Context {
            instance_name: &$inst.name,
            resource_dir: $inst.resource_dir.as_deref(),
            logger: &$inst.logger,
        }
    };
}

fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Instantiated => "instantiated",
        Mode::InitializationMode => "initialization mode",
        Mode::StepComplete => "step complete (slave initialized)",
        Mode::StepFailed => "step failed",
        Mode::Terminated => "terminated",
        Mode::Error => "error",
    }
}

fn panic_text(p: Box<dyn std::any::Any + Send>) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic payload".to_string()
    }
}

/// Run `f` on a live instance after checking its state mask; catch panics.
///
/// # Safety
/// `c` must be null or a pointer returned by [`instantiate`] for the same model type and not freed.
unsafe fn with_instance<M: FmuModel>(
    c: *mut c_void,
    func: &str,
    mask: u32,
    f: impl FnOnce(&mut Instance<M>) -> c_int,
) -> c_int {
    if c.is_null() {
        return FMI2_ERROR;
    }
    // SAFETY: guaranteed by the caller (FMI: the component pointer came from fmi2Instantiate).
    let inst = unsafe { &mut *(c as *mut Instance<M>) };
    if inst.mode as u32 & mask == 0 {
        inst.logger.error(&format!(
            "{func}: not allowed in state '{}'",
            mode_name(inst.mode)
        ));
        return FMI2_ERROR;
    }
    let inst_ptr = inst as *mut Instance<M>;
    match catch_unwind(AssertUnwindSafe(|| f(inst))) {
        Ok(s) => s,
        Err(p) => {
            // SAFETY: the panic left the instance memory valid (only the model may be inconsistent).
            let inst = unsafe { &mut *inst_ptr };
            inst.logger.error(&format!(
                "{func}: internal error (panic): {}; instance set to error state",
                panic_text(p)
            ));
            inst.mode = Mode::Error;
            FMI2_ERROR
        }
    }
}

/// fmi2OK, or fmi2Error with "func: reason" sent to the importer's logger.
fn status(logger: &Logger, func: &str, r: Result<(), String>) -> c_int {
    match r {
        Ok(()) => FMI2_OK,
        Err(e) => {
            logger.error(&format!("{func}: {e}"));
            FMI2_ERROR
        }
    }
}

/// # Safety
/// `p` is null or a valid NUL-terminated string.
unsafe fn cstr<'a>(p: *const c_char) -> Option<&'a str> {
    if p.is_null() {
        None
    } else {
        unsafe { CStr::from_ptr(p) }.to_str().ok()
    }
}

/// `file:///a/b%20c` -> `/a/b c`.
pub fn uri_to_path(uri: &str) -> Option<PathBuf> {
    let rest = uri
        .strip_prefix("file://")
        .or_else(|| uri.strip_prefix("file:"))?;
    // file://localhost/path or file:///path
    let rest = rest.strip_prefix("localhost").unwrap_or(rest);
    let bytes = rest.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%'
            && i + 2 < bytes.len()
            && let Ok(v) = u8::from_str_radix(std::str::from_utf8(&bytes[i + 1..i + 3]).ok()?, 16)
        {
            {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(bytes[i]);
        i += 1;
    }
    Some(PathBuf::from(String::from_utf8(out).ok()?))
}

pub fn model_description_ptr<M: FmuModel>() -> *const c_char {
    // One XML per model type and process; generic statics do not exist, so key by identifier.
    // Freed at unload (crate::statics), like the model's own ModelInfo.
    use std::collections::HashMap;
    use std::sync::Mutex;
    static CACHE: crate::statics::UnloadCell<Mutex<HashMap<String, CString>>> =
        crate::statics::UnloadCell::new();
    let info = M::info();
    let mut m = CACHE
        .get_or_init(|| Mutex::new(HashMap::new()))
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let s = m.entry(info.model_identifier.clone()).or_insert_with(|| {
        let xml = catch_unwind(|| crate::xml::model_description(info)).unwrap_or_default();
        CString::new(xml).unwrap_or_default()
    });
    // The CString's heap buffer does not move when the map grows.
    s.as_ptr()
}

/// # Safety
/// FMI 2.0 fmi2Instantiate contract: strings valid or null, `functions` valid or null.
pub unsafe fn instantiate<M: FmuModel>(
    name: *const c_char,
    fmu_type: c_int,
    guid: *const c_char,
    resource_location: *const c_char,
    functions: *const CallbackFunctions,
    _visible: c_int,
    logging_on: c_int,
) -> *mut c_void {
    let r = catch_unwind(AssertUnwindSafe(|| {
        let (cb, env) = if functions.is_null() {
            (None, std::ptr::null_mut())
        } else {
            // SAFETY: non-null pointer to the importer's callback struct.
            let f = unsafe { &*functions };
            (f.logger, f.component_environment)
        };
        let name = unsafe { cstr(name) }.unwrap_or("").to_string();
        let logger = Logger::new(cb, env, &name, logging_on != 0);
        if name.is_empty() {
            logger.error("fmi2Instantiate: instanceName is missing or empty");
            return std::ptr::null_mut();
        }
        if fmu_type != FMI2_CO_SIMULATION {
            logger.error(&format!("fmi2Instantiate: this FMU supports only co-simulation (fmi2CoSimulation = 1), got fmuType {fmu_type}"));
            return std::ptr::null_mut();
        }
        let expected = crate::xml::guid(M::info());
        let given = unsafe { cstr(guid) }.unwrap_or("");
        if given != expected {
            logger.error(&format!("fmi2Instantiate: GUID mismatch: modelDescription.xml of this binary has {expected}, the importer passed '{given}'"));
            return std::ptr::null_mut();
        }
        let resource_dir = unsafe { cstr(resource_location) }.and_then(uri_to_path);
        let ctx = Context {
            instance_name: &name,
            resource_dir: resource_dir.as_deref(),
            logger: &logger,
        };
        let model = match M::instantiate(&ctx) {
            Ok(m) => m,
            Err(e) => {
                logger.error(&format!("fmi2Instantiate: {e}"));
                return std::ptr::null_mut();
            }
        };
        logger.info(&format!(
            "instantiated {} (resources: {:?})",
            M::info().model_identifier,
            resource_dir
        ));
        let inst = Box::new(Instance::<M> {
            model,
            name,
            resource_dir,
            logger,
            mode: Mode::Instantiated,
            time: 0.0,
            start_time: 0.0,
            stop_time: None,
            terminated: false,
            strings: Vec::new(),
        });
        Box::into_raw(inst) as *mut c_void
    }));
    r.unwrap_or(std::ptr::null_mut())
}

/// # Safety
/// `c` null or from [`instantiate`], not yet freed.
pub unsafe fn free_instance<M: FmuModel>(c: *mut c_void) {
    if c.is_null() {
        return;
    }
    let _ = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: the pointer came from Box::into_raw in instantiate.
        drop(unsafe { Box::from_raw(c as *mut Instance<M>) });
    }));
}

/// # Safety
/// FMI contract.
pub unsafe fn set_debug_logging<M: FmuModel>(
    c: *mut c_void,
    on: c_int,
    n: usize,
    cats: *const *const c_char,
) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2SetDebugLogging", ALL, |inst| {
            let mut list = Vec::new();
            for i in 0..n {
                let Some(cat) = cstr(*cats.add(i)) else {
                    inst.logger
                        .error("fmi2SetDebugLogging: category is not a valid string");
                    return FMI2_ERROR;
                };
                if !crate::LOG_CATEGORIES.iter().any(|(k, _)| *k == cat) {
                    let allowed: Vec<&str> =
                        crate::LOG_CATEGORIES.iter().map(|(k, _)| *k).collect();
                    inst.logger.error(&format!(
                        "fmi2SetDebugLogging: unknown log category '{cat}' (allowed: {})",
                        allowed.join(", ")
                    ));
                    return FMI2_ERROR;
                }
                list.push(cat.to_string());
            }
            inst.logger.logging_on = on != 0;
            inst.logger.categories = list;
            FMI2_OK
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn setup_experiment<M: FmuModel>(
    c: *mut c_void,
    tol_def: c_int,
    tol: f64,
    start: f64,
    stop_def: c_int,
    stop: f64,
) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2SetupExperiment", M_SETUP, |inst| {
            if !start.is_finite() {
                inst.logger.error(&format!(
                    "fmi2SetupExperiment: startTime = {start} must be finite"
                ));
                return FMI2_ERROR;
            }
            if stop_def != 0 && (stop.is_nan() || stop < start) {
                inst.logger.error(&format!(
                    "fmi2SetupExperiment: stopTime = {stop} must be >= startTime = {start}"
                ));
                return FMI2_ERROR;
            }
            if tol_def != 0 && !(tol > 0.0 && tol < 1.0) {
                inst.logger.error(&format!(
                    "fmi2SetupExperiment: tolerance = {tol} must be in (0, 1)"
                ));
                return FMI2_ERROR;
            }
            let stop = (stop_def != 0).then_some(stop);
            match inst
                .model
                .setup_experiment(start, stop, (tol_def != 0).then_some(tol))
            {
                Ok(()) => {
                    inst.start_time = start;
                    inst.time = start;
                    inst.stop_time = stop;
                    FMI2_OK
                }
                Err(e) => {
                    inst.logger.error(&format!("fmi2SetupExperiment: {e}"));
                    FMI2_ERROR
                }
            }
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn enter_initialization_mode<M: FmuModel>(c: *mut c_void) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2EnterInitializationMode", M_ENTER_INIT, |inst| {
            let ctx = ctx!(inst);
            let r = inst.model.enter_initialization_mode(&ctx);
            if r.is_ok() {
                inst.mode = Mode::InitializationMode;
            }
            status(&inst.logger, "fmi2EnterInitializationMode", r)
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn exit_initialization_mode<M: FmuModel>(c: *mut c_void) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2ExitInitializationMode", M_EXIT_INIT, |inst| {
            let ctx = ctx!(inst);
            let r = inst.model.exit_initialization_mode(&ctx);
            if r.is_ok() {
                inst.mode = Mode::StepComplete;
            }
            status(&inst.logger, "fmi2ExitInitializationMode", r)
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn terminate<M: FmuModel>(c: *mut c_void) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2Terminate", M_TERMINATE, |inst| {
            let ctx = ctx!(inst);
            let r = inst.model.terminate(&ctx);
            inst.mode = Mode::Terminated;
            status(&inst.logger, "fmi2Terminate", r)
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn reset<M: FmuModel>(c: *mut c_void) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2Reset", ALL, |inst| {
            let ctx = ctx!(inst);
            match M::instantiate(&ctx) {
                Ok(m) => {
                    inst.model = m;
                    inst.mode = Mode::Instantiated;
                    inst.time = 0.0;
                    inst.start_time = 0.0;
                    inst.stop_time = None;
                    inst.terminated = false;
                    FMI2_OK
                }
                Err(e) => {
                    inst.logger.error(&format!("fmi2Reset: {e}"));
                    inst.mode = Mode::Error;
                    FMI2_ERROR
                }
            }
        })
    }
}

fn phase(m: Mode) -> Phase {
    match m {
        Mode::Instantiated => Phase::Instantiated,
        Mode::InitializationMode => Phase::Initialization,
        _ => Phase::Stepping,
    }
}

/// Generic getter loop.
unsafe fn get_values<M: FmuModel, T: Copy>(
    c: *mut c_void,
    func: &str,
    vr: *const u32,
    n: usize,
    out: *mut T,
    get: impl Fn(&mut Instance<M>, u32) -> Result<T, String>,
) -> c_int {
    unsafe {
        with_instance::<M>(c, func, M_GET, |inst| {
            if n > 0 && (vr.is_null() || out.is_null()) {
                inst.logger
                    .error(&format!("{func}: null array for {n} values"));
                return FMI2_ERROR;
            }
            for i in 0..n {
                let r = *vr.add(i);
                match get(inst, r) {
                    Ok(v) => *out.add(i) = v,
                    Err(e) => {
                        inst.logger.error(&format!("{func}: {e}"));
                        return FMI2_ERROR;
                    }
                }
            }
            FMI2_OK
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn get_real<M: FmuModel>(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *mut f64,
) -> c_int {
    unsafe {
        get_values::<M, f64>(c, "fmi2GetReal", vr, n, v, |inst, r| {
            if M::info().variable(r, VarType::Real).is_none() {
                return Err(format!("unknown Real value reference {r}"));
            }
            inst.model.get_real(r)
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn get_integer<M: FmuModel>(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *mut c_int,
) -> c_int {
    unsafe {
        get_values::<M, c_int>(c, "fmi2GetInteger", vr, n, v, |inst, r| {
            if M::info().variable(r, VarType::Integer).is_none() {
                return Err(format!("unknown Integer value reference {r}"));
            }
            inst.model.get_integer(r)
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn get_boolean<M: FmuModel>(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *mut c_int,
) -> c_int {
    unsafe {
        get_values::<M, c_int>(c, "fmi2GetBoolean", vr, n, v, |inst, r| {
            if M::info().variable(r, VarType::Boolean).is_none() {
                return Err(format!("unknown Boolean value reference {r}"));
            }
            inst.model.get_boolean(r).map(c_int::from)
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn get_string<M: FmuModel>(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *mut *const c_char,
) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2GetString", M_GET, |inst| {
            if n > 0 && (vr.is_null() || v.is_null()) {
                inst.logger.error("fmi2GetString: null array");
                return FMI2_ERROR;
            }
            inst.strings.clear();
            for i in 0..n {
                let r = *vr.add(i);
                if M::info().variable(r, VarType::String).is_none() {
                    inst.logger.error(&format!(
                        "fmi2GetString: unknown String value reference {r}"
                    ));
                    return FMI2_ERROR;
                }
                match inst.model.get_string(r) {
                    Ok(s) => inst
                        .strings
                        .push(CString::new(s.replace('\0', "")).unwrap_or_default()),
                    Err(e) => {
                        inst.logger.error(&format!("fmi2GetString: {e}"));
                        return FMI2_ERROR;
                    }
                }
            }
            for i in 0..n {
                *v.add(i) = inst.strings[i].as_ptr();
            }
            FMI2_OK
        })
    }
}

/// Generic setter loop: checks settability per variable; a rejected value leaves the instance usable.
unsafe fn set_values<M: FmuModel, T: Copy>(
    c: *mut c_void,
    func: &str,
    ty: VarType,
    vr: *const u32,
    n: usize,
    vals: *const T,
    set: impl Fn(&mut Instance<M>, &crate::Variable, T) -> Result<(), String>,
) -> c_int {
    unsafe {
        with_instance::<M>(c, func, M_SET, |inst| {
            if n > 0 && (vr.is_null() || vals.is_null()) {
                inst.logger
                    .error(&format!("{func}: null array for {n} values"));
                return FMI2_ERROR;
            }
            let ph = phase(inst.mode);
            for i in 0..n {
                let r = *vr.add(i);
                let Some(var) = M::info().variable(r, ty) else {
                    inst.logger
                        .error(&format!("{func}: unknown {ty:?} value reference {r}"));
                    return FMI2_ERROR;
                };
                if let Err(e) = var.settable(ph) {
                    inst.logger.error(&format!("{func}: {e}"));
                    return FMI2_ERROR;
                }
                if let Err(e) = set(inst, var, *vals.add(i)) {
                    inst.logger.error(&format!("{func}: {e}"));
                    return FMI2_ERROR;
                }
            }
            FMI2_OK
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn set_real<M: FmuModel>(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *const f64,
) -> c_int {
    unsafe {
        set_values::<M, f64>(c, "fmi2SetReal", VarType::Real, vr, n, v, |inst, var, x| {
            var.check_real(x)?;
            inst.model.set_real(var.vr, x)
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn set_integer<M: FmuModel>(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *const c_int,
) -> c_int {
    unsafe {
        set_values::<M, c_int>(
            c,
            "fmi2SetInteger",
            VarType::Integer,
            vr,
            n,
            v,
            |inst, var, x| {
                let below = var.min.is_some_and(|m| (x as f64) < m);
                let above = var.max.is_some_and(|m| (x as f64) > m);
                if below || above {
                    return Err(format!(
                        "{} = {x} is out of range {}",
                        var.name,
                        var.range_text()
                    ));
                }
                inst.model.set_integer(var.vr, x)
            },
        )
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn set_boolean<M: FmuModel>(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *const c_int,
) -> c_int {
    unsafe {
        set_values::<M, c_int>(
            c,
            "fmi2SetBoolean",
            VarType::Boolean,
            vr,
            n,
            v,
            |inst, var, x| inst.model.set_boolean(var.vr, x != 0),
        )
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn set_string<M: FmuModel>(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *const *const c_char,
) -> c_int {
    unsafe {
        set_values::<M, *const c_char>(
            c,
            "fmi2SetString",
            VarType::String,
            vr,
            n,
            v,
            |inst, var, p| {
                let s =
                    cstr(p).ok_or_else(|| format!("{}: value is null or not UTF-8", var.name))?;
                inst.model.set_string(var.vr, s)
            },
        )
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn get_fmu_state<M: FmuModel>(c: *mut c_void, s: *mut *mut c_void) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2GetFMUstate", ALL, |inst| {
            if s.is_null() {
                inst.logger
                    .error("fmi2GetFMUstate: FMUstate pointer is null");
                return FMI2_ERROR;
            }
            if (*s).is_null() {
                let snap = Box::new(Snapshot {
                    model: inst.model.save_state(),
                    time: inst.time,
                    mode: inst.mode,
                    terminated: inst.terminated,
                });
                *s = Box::into_raw(snap) as *mut c_void;
            } else {
                // Reuse the importer's previous state object (FMI 2.0: *FMUstate != NULL is updated).
                let snap = &mut *(*s as *mut Snapshot<M::State>);
                snap.model = inst.model.save_state();
                snap.time = inst.time;
                snap.mode = inst.mode;
                snap.terminated = inst.terminated;
            }
            FMI2_OK
        })
    }
}

/// # Safety
/// FMI contract: `s` from fmi2GetFMUstate/fmi2DeSerializeFMUstate of this model.
pub unsafe fn set_fmu_state<M: FmuModel>(c: *mut c_void, s: *mut c_void) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2SetFMUstate", ALL, |inst| {
            if s.is_null() {
                inst.logger.error("fmi2SetFMUstate: FMUstate is null");
                return FMI2_ERROR;
            }
            let snap = &*(s as *const Snapshot<M::State>);
            inst.model.restore_state(&snap.model);
            inst.time = snap.time;
            inst.mode = snap.mode;
            inst.terminated = snap.terminated;
            FMI2_OK
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn free_fmu_state<M: FmuModel>(c: *mut c_void, s: *mut *mut c_void) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2FreeFMUstate", ALL, |_inst| {
            if !s.is_null() && !(*s).is_null() {
                drop(Box::from_raw(*s as *mut Snapshot<M::State>));
                *s = std::ptr::null_mut();
            }
            FMI2_OK
        })
    }
}

const MAGIC: &[u8; 8] = b"FMI2RSst";

fn serialize<M: FmuModel>(snap: &Snapshot<M::State>) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(MAGIC);
    let guid = crate::xml::guid(M::info());
    out.extend_from_slice(&(guid.len() as u64).to_le_bytes());
    out.extend_from_slice(guid.as_bytes());
    out.extend_from_slice(&snap.time.to_le_bytes());
    out.push(snap.mode as u8);
    out.push(snap.terminated as u8);
    out.extend_from_slice(&M::serialize_state(&snap.model));
    out
}

fn deserialize<M: FmuModel>(b: &[u8]) -> Result<Snapshot<M::State>, String> {
    let mut r = crate::bytes::Reader::new(b);
    if r.take(8)? != MAGIC {
        return Err("not a serialized state of this export layer (bad magic)".into());
    }
    let n = r.u64()? as usize;
    let g = r.take(n)?;
    let guid = crate::xml::guid(M::info());
    if g != guid.as_bytes() {
        return Err(format!(
            "serialized state belongs to GUID {}, this FMU is {guid}",
            String::from_utf8_lossy(g)
        ));
    }
    let time = r.f64()?;
    let mode = match r.take(1)?[0] {
        1 => Mode::Instantiated,
        2 => Mode::InitializationMode,
        4 => Mode::StepComplete,
        8 => Mode::StepFailed,
        16 => Mode::Terminated,
        32 => Mode::Error,
        m => return Err(format!("serialized state has unknown mode {m}")),
    };
    let terminated = r.take(1)?[0] != 0;
    let model = M::deserialize_state(r.rest())?;
    Ok(Snapshot {
        model,
        time,
        mode,
        terminated,
    })
}

/// # Safety
/// FMI contract.
pub unsafe fn serialized_fmu_state_size<M: FmuModel>(
    c: *mut c_void,
    s: *mut c_void,
    size: *mut usize,
) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2SerializedFMUstateSize", ALL, |inst| {
            if s.is_null() || size.is_null() {
                inst.logger
                    .error("fmi2SerializedFMUstateSize: null argument");
                return FMI2_ERROR;
            }
            *size = serialize::<M>(&*(s as *const Snapshot<M::State>)).len();
            FMI2_OK
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn serialize_fmu_state<M: FmuModel>(
    c: *mut c_void,
    s: *mut c_void,
    buf: *mut c_char,
    size: usize,
) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2SerializeFMUstate", ALL, |inst| {
            if s.is_null() || buf.is_null() {
                inst.logger.error("fmi2SerializeFMUstate: null argument");
                return FMI2_ERROR;
            }
            let bytes = serialize::<M>(&*(s as *const Snapshot<M::State>));
            if bytes.len() != size {
                inst.logger.error(&format!(
                    "fmi2SerializeFMUstate: buffer has {size} bytes, the state needs {}",
                    bytes.len()
                ));
                return FMI2_ERROR;
            }
            std::ptr::copy_nonoverlapping(bytes.as_ptr(), buf as *mut u8, size);
            FMI2_OK
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn deserialize_fmu_state<M: FmuModel>(
    c: *mut c_void,
    buf: *const c_char,
    size: usize,
    s: *mut *mut c_void,
) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2DeSerializeFMUstate", ALL, |inst| {
            if buf.is_null() || s.is_null() {
                inst.logger.error("fmi2DeSerializeFMUstate: null argument");
                return FMI2_ERROR;
            }
            let b = std::slice::from_raw_parts(buf as *const u8, size);
            let checked = deserialize::<M>(b)
                .and_then(|snap| inst.model.check_state(&snap.model).map(|_| snap));
            match checked {
                Ok(snap) => {
                    if !(*s).is_null() {
                        drop(Box::from_raw(*s as *mut Snapshot<M::State>));
                    }
                    *s = Box::into_raw(Box::new(snap)) as *mut c_void;
                    FMI2_OK
                }
                Err(e) => {
                    inst.logger.error(&format!("fmi2DeSerializeFMUstate: {e}"));
                    FMI2_ERROR
                }
            }
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn get_directional_derivative<M: FmuModel>(
    c: *mut c_void,
    unk: *const u32,
    n_unk: usize,
    kn: *const u32,
    n_kn: usize,
    dv_kn: *const f64,
    dv_unk: *mut f64,
) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2GetDirectionalDerivative", M_DIRDER, |inst| {
            if !M::info().provides_directional_derivative {
                inst.logger.error("fmi2GetDirectionalDerivative: providesDirectionalDerivative is false for this FMU");
                return FMI2_ERROR;
            }
            if (n_unk > 0 && (unk.is_null() || dv_unk.is_null()))
                || (n_kn > 0 && (kn.is_null() || dv_kn.is_null()))
            {
                inst.logger
                    .error("fmi2GetDirectionalDerivative: null array");
                return FMI2_ERROR;
            }
            let u = std::slice::from_raw_parts(unk, n_unk);
            let k = std::slice::from_raw_parts(kn, n_kn);
            let seed = std::slice::from_raw_parts(dv_kn, n_kn);
            if let Some(x) = seed.iter().find(|x| !x.is_finite()) {
                inst.logger.error(&format!(
                    "fmi2GetDirectionalDerivative: seed value {x} is not finite"
                ));
                return FMI2_ERROR;
            }
            let out = std::slice::from_raw_parts_mut(dv_unk, n_unk);
            let r = inst.model.directional_derivative(u, k, seed, out);
            status(&inst.logger, "fmi2GetDirectionalDerivative", r)
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn set_real_input_derivatives<M: FmuModel>(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    order: *const c_int,
    v: *const f64,
) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2SetRealInputDerivatives", M_SET, |inst| {
            if n > 0 && (vr.is_null() || order.is_null() || v.is_null()) {
                inst.logger.error("fmi2SetRealInputDerivatives: null array");
                return FMI2_ERROR;
            }
            for i in 0..n {
                let (r, o, x) = (*vr.add(i), *order.add(i), *v.add(i));
                let Some(var) = M::info()
                    .variable(r, VarType::Real)
                    .filter(|v| v.causality == crate::Causality::Input)
                else {
                    inst.logger.error(&format!(
                        "fmi2SetRealInputDerivatives: value reference {r} is not a Real input"
                    ));
                    return FMI2_ERROR;
                };
                if !x.is_finite() {
                    inst.logger.error(&format!(
                        "fmi2SetRealInputDerivatives: derivative of {} = {x} must be finite",
                        var.name
                    ));
                    return FMI2_ERROR;
                }
                if let Err(e) = inst.model.set_real_input_derivative(r, o, x) {
                    inst.logger
                        .error(&format!("fmi2SetRealInputDerivatives: {}: {e}", var.name));
                    return FMI2_ERROR;
                }
            }
            FMI2_OK
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn get_real_output_derivatives<M: FmuModel>(
    c: *mut c_void,
    _vr: *const u32,
    n: usize,
    _order: *const c_int,
    _v: *mut f64,
) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2GetRealOutputDerivatives", M_OUTPUT_DER, |inst| {
            if n == 0 {
                return FMI2_OK;
            }
            inst.logger
                .error("fmi2GetRealOutputDerivatives: maxOutputDerivativeOrder is 0 for this FMU");
            FMI2_ERROR
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn do_step<M: FmuModel>(c: *mut c_void, t: f64, h: f64, _no_prior: c_int) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2DoStep", M_DO_STEP, |inst| {
            if h.is_nan() || h <= 0.0 || !h.is_finite() {
                inst.logger.error(&format!(
                    "fmi2DoStep: communicationStepSize = {h} must be a positive finite number"
                ));
                return FMI2_ERROR;
            }
            // The communication point must be where the FMU is (after a rollback: the restored time).
            // Importers that compute t = n h instead of summing steps differ by round-off only.
            let tol = 1e-10 * inst.time.abs().max(1.0);
            if !t.is_finite() || (t - inst.time).abs() > tol {
                inst.logger.error(&format!(
                    "fmi2DoStep: currentCommunicationPoint = {t} but the FMU is at t = {}",
                    inst.time
                ));
                return FMI2_ERROR;
            }
            if let Some(stop) = inst.stop_time
                && t + h > stop + 1e-9 * stop.abs().max(1.0)
            {
                {
                    inst.logger.error(&format!(
                        "fmi2DoStep: step to {} goes past stopTime = {stop}",
                        t + h
                    ));
                    return FMI2_ERROR;
                }
            }
            let ctx = ctx!(inst);
            match inst.model.do_step(t, h, &ctx) {
                Ok(StepOutcome::Continue) => {
                    inst.time = t + h;
                    FMI2_OK
                }
                Ok(StepOutcome::Terminate { time, reason }) => {
                    inst.time = time;
                    inst.terminated = true;
                    inst.mode = Mode::StepFailed;
                    inst.logger.discard(&format!(
                        "fmi2DoStep: simulation terminated by the model at t = {time}: {reason}"
                    ));
                    FMI2_DISCARD
                }
                Err(StepError::Discard(e)) => {
                    inst.mode = Mode::StepFailed;
                    inst.logger.discard(&format!("fmi2DoStep: step [{t}, {}] failed, state unchanged (roll back or retry smaller): {e}", t + h));
                    FMI2_DISCARD
                }
                Err(StepError::Error(e)) => {
                    inst.mode = Mode::Error;
                    inst.logger.error(&format!("fmi2DoStep: {e}"));
                    FMI2_ERROR
                }
            }
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn cancel_step<M: FmuModel>(c: *mut c_void) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2CancelStep", ALL, |inst| {
            inst.logger.error("fmi2CancelStep: steps are synchronous (canRunAsynchronuously = false): there is no pending step to cancel");
            FMI2_ERROR
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn get_status<M: FmuModel>(c: *mut c_void, k: c_int, v: *mut c_int) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2GetStatus", M_STATUS, |inst| {
            if v.is_null() {
                return FMI2_ERROR;
            }
            match k {
                FMI2_DO_STEP_STATUS => {
                    *v = if inst.mode == Mode::StepFailed {
                        FMI2_DISCARD
                    } else {
                        FMI2_OK
                    };
                    FMI2_OK
                }
                FMI2_PENDING_STATUS => {
                    inst.logger.error("fmi2GetStatus: fmi2PendingStatus is only defined while a step is pending; steps are synchronous");
                    FMI2_DISCARD
                }
                _ => {
                    inst.logger.error(&format!("fmi2GetStatus: status kind {k} is not a fmi2Status kind (use fmi2GetRealStatus/fmi2GetBooleanStatus)"));
                    FMI2_DISCARD
                }
            }
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn get_real_status<M: FmuModel>(c: *mut c_void, k: c_int, v: *mut f64) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2GetRealStatus", M_STATUS, |inst| {
            if v.is_null() {
                return FMI2_ERROR;
            }
            if k == FMI2_LAST_SUCCESSFUL_TIME {
                *v = inst.time;
                FMI2_OK
            } else {
                inst.logger.error(&format!("fmi2GetRealStatus: status kind {k} has no Real value (only fmi2LastSuccessfulTime = 2)"));
                FMI2_DISCARD
            }
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn get_integer_status<M: FmuModel>(c: *mut c_void, k: c_int, _v: *mut c_int) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2GetIntegerStatus", M_STATUS, |inst| {
            inst.logger.error(&format!(
                "fmi2GetIntegerStatus: status kind {k} has no Integer value"
            ));
            FMI2_DISCARD
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn get_boolean_status<M: FmuModel>(c: *mut c_void, k: c_int, v: *mut c_int) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2GetBooleanStatus", M_STATUS, |inst| {
            if v.is_null() {
                return FMI2_ERROR;
            }
            if k == FMI2_TERMINATED {
                *v = inst.terminated as c_int;
                FMI2_OK
            } else {
                inst.logger.error(&format!("fmi2GetBooleanStatus: status kind {k} has no Boolean value (only fmi2Terminated = 3)"));
                FMI2_DISCARD
            }
        })
    }
}

/// # Safety
/// FMI contract.
pub unsafe fn get_string_status<M: FmuModel>(
    c: *mut c_void,
    k: c_int,
    v: *mut *const c_char,
) -> c_int {
    unsafe {
        with_instance::<M>(c, "fmi2GetStringStatus", M_STATUS, |inst| {
            if k == FMI2_PENDING_STATUS && !v.is_null() {
                *v = c"no step is pending".as_ptr();
                return FMI2_OK;
            }
            inst.logger.error(&format!(
                "fmi2GetStringStatus: status kind {k} has no String value"
            ));
            FMI2_DISCARD
        })
    }
}

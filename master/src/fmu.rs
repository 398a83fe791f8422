//! FMI 2.0 Co-Simulation import: FMU archives, instances and every call the master makes.
//!
//! The C declarations and the function table are ours (`crate::fmi2_sys`, written from the
//! standard's headers; loaded with libloading), with a small C trampoline for the variadic logger
//! (`csrc/fmi2_logger.c`). We used the `fmi` crate (0.8) before; it needed libclang at build time
//! (bindgen) and had the gaps below, which is why this layer does these things itself:
//! - **An instance layer with every call the coupling needs**, `fmi2SetRealInputDerivatives` (the
//!   coupling drives inputs as ramps) and `fmi2FreeFMUstate` included.
//! - **One state slot per instance.** A new FMU state per save would live until the instance
//!   drops (a leak per coupling step); we allocate once and then pass the existing state to
//!   `fmi2GetFMUstate`, which the standard defines as an update in place.
//! - **Status of `fmi2SetFMUstate`** is checked.
//! - **Directional derivatives** with any number of knowns/unknowns.
//! - **modelDescription.xml** is read by our own reader (`crate::model_description`), which keeps
//!   unit/min/max and accepts every valid FMI 2.0 attribute.
//! - **Unpacked FMUs**: a directory with `modelDescription.xml` loads as well as a `.fmu` archive.
//! - **Logging**: FMU messages go to `log`; [`install_logger`] collects them (and prints warnings
//!   and errors to stderr), otherwise they vanish.
//! - **Discard** from `fmi2DoStep` is resolved with `fmi2GetBooleanStatus(fmi2Terminated)` and
//!   `fmi2GetRealStatus(fmi2LastSuccessfulTime)` into "terminated after the step" or a rejected step.
//! - Instances are not `Send` (raw pointers); the master runs them on one thread.

use crate::coupling::{StepStatus, UnitError};
use crate::fmi2_sys as b;
use crate::model_description::{ModelDescription, VarType};
use std::collections::BTreeMap;
use std::ffi::{CStr, CString};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Mutex;

/// A collected FMU log message.
#[derive(Debug, Clone)]
pub struct LogMessage {
    pub level: log::Level,
    /// The FMI status the FMU logged it with ("OK", "Warning", "Discard", "Error", "Fatal",
    /// "Pending"; "master" for the master's own warnings).
    pub status: &'static str,
    pub instance: String,
    pub message: String,
}

impl std::fmt::Display for LogMessage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "[{}] {}: {}", self.status, self.instance, self.message)
    }
}

/// How many of its last messages the master keeps per instance (for a failed step's diagnosis).
pub const RECENT_MESSAGES: usize = 8;

static MESSAGES: Mutex<Vec<LogMessage>> = Mutex::new(Vec::new());
static ECHO: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);
/// Ids of live instances (their fmi2ComponentEnvironment), so that the messages of two runs in
/// one process (studies, tests) stay apart even when their instances have the same name.
static NEXT_ID: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(1);

/// One instance's message memory: the last [`RECENT_MESSAGES`] messages, and the non-OK ones
/// logged since the master last checked a call's status (the reason of a failing call).
#[derive(Default)]
struct Recent {
    last: std::collections::VecDeque<LogMessage>,
    pending: Vec<LogMessage>,
}
static RECENT: Mutex<BTreeMap<usize, Recent>> = Mutex::new(BTreeMap::new());

fn push_message(m: LogMessage) {
    let mut g = MESSAGES.lock().unwrap_or_else(|e| e.into_inner());
    if g.len() < 100_000 {
        g.push(m);
    }
}

/// An FMU's message (from the logger callback, `crate::fmi2_sys::cosim_fmi2_log`): into the
/// run's log, the instance's last messages, and on stderr when it is not OK (a warning, an
/// error, or the reason of a discarded step).
pub(crate) fn collect_fmu_message(env: usize, instance: String, status: i32, message: String) {
    let (level, name) = match status {
        b::fmi2Status_fmi2OK => (log::Level::Info, "OK"),
        b::fmi2Status_fmi2Warning => (log::Level::Warn, "Warning"),
        b::fmi2Status_fmi2Discard => (log::Level::Warn, "Discard"),
        b::fmi2Status_fmi2Pending => (log::Level::Info, "Pending"),
        b::fmi2Status_fmi2Error => (log::Level::Error, "Error"),
        _ => (log::Level::Error, "Fatal"),
    };
    let m = LogMessage {
        level,
        status: name,
        instance,
        message,
    };
    if status != b::fmi2Status_fmi2OK && ECHO.load(std::sync::atomic::Ordering::Relaxed) {
        eprintln!("{m}");
    }
    {
        let mut g = RECENT.lock().unwrap_or_else(|e| e.into_inner());
        let r = g.entry(env).or_default();
        if r.last.len() == RECENT_MESSAGES {
            r.last.pop_front();
        }
        r.last.push_back(m.clone());
        if status != b::fmi2Status_fmi2OK && r.pending.len() < 4 * RECENT_MESSAGES {
            r.pending.push(m.clone());
        }
    }
    push_message(m);
}

/// The non-OK messages of instance `id` since the last call (cleared).
fn take_pending(id: usize) -> Vec<LogMessage> {
    let mut g = RECENT.lock().unwrap_or_else(|e| e.into_inner());
    g.get_mut(&id)
        .map(|r| std::mem::take(&mut r.pending))
        .unwrap_or_default()
}

struct Collector;
impl log::Log for Collector {
    fn enabled(&self, _m: &log::Metadata) -> bool {
        true
    }
    fn log(&self, r: &log::Record) {
        // the master's own warnings and errors (FMU messages come through collect_fmu_message)
        if r.level() > log::Level::Warn {
            return;
        }
        let m = LogMessage {
            level: r.level(),
            status: "master",
            instance: r.target().to_string(),
            message: r.args().to_string(),
        };
        if ECHO.load(std::sync::atomic::Ordering::Relaxed) {
            eprintln!("[{}] {}: {}", m.level, m.instance, m.message);
        }
        push_message(m);
    }
    fn flush(&self) {}
}
static COLLECTOR: Collector = Collector;

/// Install the collecting logger (idempotent). `echo`: print warnings and errors to stderr.
pub fn install_logger(echo: bool) {
    ECHO.store(echo, std::sync::atomic::Ordering::Relaxed);
    if log::set_logger(&COLLECTOR).is_ok() {
        log::set_max_level(log::LevelFilter::Info);
    }
}

/// Take (and clear) the collected FMU log messages.
pub fn take_messages() -> Vec<LogMessage> {
    std::mem::take(&mut *MESSAGES.lock().unwrap_or_else(|e| e.into_inner()))
}

/// An FMU on disk, unpacked.
#[derive(Debug)]
pub struct Fmu {
    /// The path the FMU was loaded from (.fmu archive or directory).
    pub source: PathBuf,
    dir: PathBuf,
    owned: bool,
    pub md: ModelDescription,
}

impl Drop for Fmu {
    fn drop(&mut self) {
        if self.owned {
            crate::unpack::remove(&self.dir);
        }
    }
}

impl Fmu {
    /// Load an FMU from a `.fmu` archive or an unpacked directory.
    pub fn load(path: &Path) -> Result<Rc<Self>, String> {
        if !path.exists() {
            return Err(format!(
                "FMU {} does not exist (build the FMUs with `cosim package`)",
                path.display()
            ));
        }
        let (dir, owned) = if path.is_dir() {
            (path.to_path_buf(), false)
        } else {
            (crate::unpack::unpack(path)?, true)
        };
        let mut fmu = Fmu {
            source: path.to_path_buf(),
            dir,
            owned,
            md: dummy_md(),
        };
        let mut xml = String::new();
        std::fs::File::open(fmu.dir.join("modelDescription.xml"))
            .and_then(|mut f| f.read_to_string(&mut xml))
            .map_err(|e| format!("{}: modelDescription.xml: {e}", path.display()))?;
        fmu.md = ModelDescription::parse(&xml)
            .map_err(|e| format!("{}: modelDescription.xml: {e}", path.display()))?;
        if fmu.md.cs.is_none() {
            return Err(format!(
                "{}: not a Co-Simulation FMU (no <CoSimulation> element)",
                path.display()
            ));
        }
        Ok(Rc::new(fmu))
    }

    pub fn caps(&self) -> &crate::model_description::CoSimCaps {
        self.md.cs.as_ref().expect("checked at load")
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn library_path(&self) -> PathBuf {
        self.dir
            .join("binaries")
            .join("linux64")
            .join(format!("{}.so", self.caps().model_identifier))
    }

    /// `file://` URI of the resources folder.
    pub fn resource_uri(&self) -> String {
        let p = std::path::absolute(self.dir.join("resources"))
            .unwrap_or_else(|_| self.dir.join("resources"));
        let mut s = String::from("file://");
        for c in p.to_string_lossy().chars() {
            match c {
                ' ' => s.push_str("%20"),
                '%' => s.push_str("%25"),
                '#' => s.push_str("%23"),
                '?' => s.push_str("%3F"),
                _ => s.push(c),
            }
        }
        s.push('/');
        s
    }

    /// Load the shared library and instantiate it for co-simulation.
    pub fn instantiate(
        self: &Rc<Self>,
        instance_name: &str,
        logging_on: bool,
    ) -> Result<Instance, String> {
        let lib = self.library_path();
        if !lib.exists() {
            return Err(format!(
                "{}: binary {} missing from the FMU",
                self.source.display(),
                lib.display()
            ));
        }
        let binding = unsafe { b::Fmi2Binding::new(&lib) }
            .map_err(|e| format!("{}: loading: {e}", lib.display()))?;
        for (name, ok) in [
            ("fmi2Instantiate", binding.fmi2Instantiate.is_some()),
            ("fmi2DoStep", binding.fmi2DoStep.is_some()),
            ("fmi2GetReal", binding.fmi2GetReal.is_some()),
            ("fmi2SetReal", binding.fmi2SetReal.is_some()),
            ("fmi2FreeInstance", binding.fmi2FreeInstance.is_some()),
        ] {
            if !ok {
                return Err(format!("{}: does not export {name}", lib.display()));
            }
        }
        // the environment is the instance's id: its messages come back with it
        let id = NEXT_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let callbacks = Box::new(b::fmi2CallbackFunctions {
            logger: Some(b::cosim_fmi2_logger as b::fmi2CallbackLogger),
            allocateMemory: Some(libc::calloc),
            freeMemory: Some(libc::free),
            stepFinished: None,
            componentEnvironment: id as *mut std::ffi::c_void,
        });
        let c_name =
            CString::new(instance_name).map_err(|_| "instance name contains NUL".to_string())?;
        let guid =
            CString::new(self.md.guid.as_bytes()).map_err(|_| "GUID contains NUL".to_string())?;
        let res = CString::new(self.resource_uri())
            .map_err(|_| "resource path contains NUL".to_string())?;
        let comp = unsafe {
            binding.fmi2Instantiate(
                c_name.as_ptr(),
                b::fmi2Type_fmi2CoSimulation,
                guid.as_ptr(),
                res.as_ptr(),
                &*callbacks as *const b::fmi2CallbackFunctions,
                0,
                logging_on as b::fmi2Boolean,
            )
        };
        if comp.is_null() {
            RECENT.lock().unwrap_or_else(|e| e.into_inner()).remove(&id);
            let msgs: Vec<String> = take_pending(id).into_iter().map(|m| m.message).collect();
            return Err(format!(
                "{}: fmi2Instantiate failed {}",
                self.source.display(),
                msgs.join("; ")
            ));
        }
        Ok(Instance {
            id,
            name: instance_name.to_string(),
            fmu: self.clone(),
            binding,
            comp,
            _callbacks: callbacks,
            state: std::ptr::null_mut(),
            _strings: Vec::new(),
        })
    }
}

fn dummy_md() -> ModelDescription {
    ModelDescription::parse(r#"<fmiModelDescription fmiVersion="2.0" guid=""/>"#)
        .expect("static XML")
}

/// A live FMU instance (Co-Simulation).
pub struct Instance {
    /// The master's id of the instance (its fmi2ComponentEnvironment).
    id: usize,
    pub name: String,
    pub fmu: Rc<Fmu>,
    binding: b::Fmi2Binding,
    comp: b::fmi2Component,
    _callbacks: Box<b::fmi2CallbackFunctions>,
    /// The one FMU state slot (null until the first save).
    state: b::fmi2FMUstate,
    _strings: Vec<CString>,
}

impl Drop for Instance {
    fn drop(&mut self) {
        unsafe {
            if !self.state.is_null()
                && let Some(f) = &self.binding.fmi2FreeFMUstate
            {
                f(self.comp, &mut self.state);
            }
            self.binding.fmi2FreeInstance(self.comp);
        }
        RECENT
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .remove(&self.id);
    }
}

/// FMI status to Result; a failing status carries the non-OK messages the instance logged
/// during the call (e.g. why heart3d.fmu discarded a step: the element that inverted, Newton's
/// residuals).
fn check(id: usize, name: &str, what: &str, st: b::fmi2Status) -> Result<(), UnitError> {
    let msgs = take_pending(id);
    match st {
        b::fmi2Status_fmi2OK | b::fmi2Status_fmi2Warning => Ok(()),
        _ => {
            let msgs: Vec<String> = msgs.into_iter().map(|m| m.message).collect();
            let tail = if msgs.is_empty() {
                String::new()
            } else {
                format!(": {}", msgs.join("; "))
            };
            let s = match st {
                b::fmi2Status_fmi2Discard => "fmi2Discard",
                b::fmi2Status_fmi2Error => "fmi2Error",
                b::fmi2Status_fmi2Fatal => "fmi2Fatal",
                b::fmi2Status_fmi2Pending => "fmi2Pending",
                _ => "unknown status",
            };
            let text = format!("{name}: {what} returned {s}{tail}");
            if st == b::fmi2Status_fmi2Discard {
                Err(UnitError::Discard(text))
            } else {
                Err(UnitError::Fatal(text))
            }
        }
    }
}

impl Instance {
    /// The last messages (at most [`RECENT_MESSAGES`]) this instance logged, oldest first.
    pub fn recent_messages(&self) -> Vec<LogMessage> {
        RECENT
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&self.id)
            .map(|r| r.last.iter().cloned().collect())
            .unwrap_or_default()
    }

    pub fn md(&self) -> &ModelDescription {
        &self.fmu.md
    }

    /// Value reference of a variable, checking that it exists and has the type.
    pub fn vr(&self, name: &str, ty: VarType) -> Result<u32, String> {
        let v = self
            .md()
            .var(name)
            .ok_or_else(|| format!("{}: no variable named {name}", self.fmu.source.display()))?;
        if v.ty != ty {
            return Err(format!(
                "{}: variable {name} is {}, not {}",
                self.fmu.source.display(),
                v.ty.as_str(),
                ty.as_str()
            ));
        }
        Ok(v.vr)
    }

    pub fn setup_experiment(
        &mut self,
        tol: Option<f64>,
        start: f64,
        stop: Option<f64>,
    ) -> Result<(), UnitError> {
        let st = unsafe {
            self.binding.fmi2SetupExperiment(
                self.comp,
                tol.is_some() as i32,
                tol.unwrap_or(0.0),
                start,
                stop.is_some() as i32,
                stop.unwrap_or(0.0),
            )
        };
        check(self.id, &self.name, "fmi2SetupExperiment", st)
    }

    pub fn enter_initialization_mode(&mut self) -> Result<(), UnitError> {
        let st = unsafe { self.binding.fmi2EnterInitializationMode(self.comp) };
        check(self.id, &self.name, "fmi2EnterInitializationMode", st)
    }

    pub fn exit_initialization_mode(&mut self) -> Result<(), UnitError> {
        let st = unsafe { self.binding.fmi2ExitInitializationMode(self.comp) };
        check(self.id, &self.name, "fmi2ExitInitializationMode", st)
    }

    pub fn terminate(&mut self) -> Result<(), UnitError> {
        let st = unsafe { self.binding.fmi2Terminate(self.comp) };
        check(self.id, &self.name, "fmi2Terminate", st)
    }

    pub fn get_real(&mut self, vrs: &[u32], out: &mut [f64]) -> Result<(), UnitError> {
        assert_eq!(vrs.len(), out.len());
        let st = unsafe {
            self.binding
                .fmi2GetReal(self.comp, vrs.as_ptr(), vrs.len(), out.as_mut_ptr())
        };
        check(self.id, &self.name, "fmi2GetReal", st)
    }

    pub fn set_real(&mut self, vrs: &[u32], v: &[f64]) -> Result<(), UnitError> {
        assert_eq!(vrs.len(), v.len());
        let st = unsafe {
            self.binding
                .fmi2SetReal(self.comp, vrs.as_ptr(), vrs.len(), v.as_ptr())
        };
        check(self.id, &self.name, "fmi2SetReal", st)
    }

    pub fn get_integer(&mut self, vrs: &[u32], out: &mut [i32]) -> Result<(), UnitError> {
        let st = unsafe {
            self.binding
                .fmi2GetInteger(self.comp, vrs.as_ptr(), vrs.len(), out.as_mut_ptr())
        };
        check(self.id, &self.name, "fmi2GetInteger", st)
    }

    pub fn set_integer(&mut self, vrs: &[u32], v: &[i32]) -> Result<(), UnitError> {
        let st = unsafe {
            self.binding
                .fmi2SetInteger(self.comp, vrs.as_ptr(), vrs.len(), v.as_ptr())
        };
        check(self.id, &self.name, "fmi2SetInteger", st)
    }

    pub fn get_boolean(&mut self, vrs: &[u32], out: &mut [bool]) -> Result<(), UnitError> {
        let mut raw = vec![0i32; vrs.len()];
        let st = unsafe {
            self.binding
                .fmi2GetBoolean(self.comp, vrs.as_ptr(), vrs.len(), raw.as_mut_ptr())
        };
        check(self.id, &self.name, "fmi2GetBoolean", st)?;
        for (o, r) in out.iter_mut().zip(raw) {
            *o = r != 0;
        }
        Ok(())
    }

    pub fn set_boolean(&mut self, vrs: &[u32], v: &[bool]) -> Result<(), UnitError> {
        let raw: Vec<i32> = v.iter().map(|&x| x as i32).collect();
        let st = unsafe {
            self.binding
                .fmi2SetBoolean(self.comp, vrs.as_ptr(), vrs.len(), raw.as_ptr())
        };
        check(self.id, &self.name, "fmi2SetBoolean", st)
    }

    pub fn set_string(&mut self, vr: u32, v: &str) -> Result<(), UnitError> {
        let c = CString::new(v).map_err(|_| UnitError::Fatal("string contains NUL".into()))?;
        let p = [c.as_ptr()];
        let st = unsafe { self.binding.fmi2SetString(self.comp, &vr, 1, p.as_ptr()) };
        check(self.id, &self.name, "fmi2SetString", st)
    }

    pub fn get_string(&mut self, vr: u32) -> Result<String, UnitError> {
        let mut p: b::fmi2String = std::ptr::null();
        let st = unsafe { self.binding.fmi2GetString(self.comp, &vr, 1, &mut p) };
        check(self.id, &self.name, "fmi2GetString", st)?;
        if p.is_null() {
            return Err(UnitError::Fatal(format!(
                "{}: fmi2GetString returned a null pointer",
                self.name
            )));
        }
        Ok(unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
    }

    pub fn can_interpolate_inputs(&self) -> bool {
        self.fmu.caps().can_interpolate_inputs && self.binding.fmi2SetRealInputDerivatives.is_some()
    }

    pub fn provides_directional_derivative(&self) -> bool {
        self.fmu.caps().provides_directional_derivative
            && self.binding.fmi2GetDirectionalDerivative.is_some()
    }

    pub fn can_get_and_set_state(&self) -> bool {
        self.fmu.caps().can_get_and_set_state
            && self.binding.fmi2GetFMUstate.is_some()
            && self.binding.fmi2SetFMUstate.is_some()
    }

    /// Whether the state can be saved to bytes and back (the checkpoints of `crate::checkpoint`).
    pub fn can_serialize_state(&self) -> bool {
        self.can_get_and_set_state()
            && self.fmu.caps().can_serialize_state
            && self.binding.fmi2SerializedFMUstateSize.is_some()
            && self.binding.fmi2SerializeFMUstate.is_some()
            && self.binding.fmi2DeSerializeFMUstate.is_some()
    }

    /// fmi2SetRealInputDerivatives for order-1 derivatives.
    pub fn set_input_slopes(&mut self, vrs: &[u32], slopes: &[f64]) -> Result<(), UnitError> {
        let orders = vec![1i32; vrs.len()];
        let st = unsafe {
            self.binding.fmi2SetRealInputDerivatives(
                self.comp,
                vrs.as_ptr(),
                vrs.len(),
                orders.as_ptr(),
                slopes.as_ptr(),
            )
        };
        check(self.id, &self.name, "fmi2SetRealInputDerivatives", st)
    }

    /// One communication step. fmi2Discard with the terminated flag set means the FMU completed
    /// what it could and asks to stop: `Ok(Terminated)`; otherwise a rejected step.
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<StepStatus, UnitError> {
        let st = unsafe { self.binding.fmi2DoStep(self.comp, t, h, 1) };
        if st == b::fmi2Status_fmi2Discard {
            let mut term = 0;
            let ok = self
                .binding
                .fmi2GetBooleanStatus
                .as_ref()
                .map(|f| unsafe { f(self.comp, b::fmi2StatusKind_fmi2Terminated, &mut term) })
                .unwrap_or(b::fmi2Status_fmi2Error);
            if ok == b::fmi2Status_fmi2OK && term != 0 {
                return Ok(StepStatus::Terminated);
            }
        }
        check(self.id, &self.name, "fmi2DoStep", st)?;
        Ok(StepStatus::Ok)
    }

    /// fmi2LastSuccessfulTime (after a terminating step).
    pub fn last_successful_time(&mut self) -> Option<f64> {
        let mut t = 0.0;
        let f = self.binding.fmi2GetRealStatus.as_ref()?;
        let st = unsafe { f(self.comp, b::fmi2StatusKind_fmi2LastSuccessfulTime, &mut t) };
        (st == b::fmi2Status_fmi2OK).then_some(t)
    }

    /// Save the state into the instance's single slot (allocated on first use, updated after).
    pub fn save_state(&mut self) -> Result<(), UnitError> {
        let f = self
            .binding
            .fmi2GetFMUstate
            .as_ref()
            .ok_or_else(|| UnitError::Fatal(format!("{}: no fmi2GetFMUstate", self.name)))?;
        let st = unsafe { f(self.comp, &mut self.state) };
        check(self.id, &self.name, "fmi2GetFMUstate", st)?;
        if self.state.is_null() {
            return Err(UnitError::Fatal(format!(
                "{}: fmi2GetFMUstate returned a null state",
                self.name
            )));
        }
        Ok(())
    }

    pub fn restore_state(&mut self) -> Result<(), UnitError> {
        if self.state.is_null() {
            return Err(UnitError::Fatal(format!(
                "{}: restore before any save",
                self.name
            )));
        }
        let f = self
            .binding
            .fmi2SetFMUstate
            .as_ref()
            .ok_or_else(|| UnitError::Fatal(format!("{}: no fmi2SetFMUstate", self.name)))?;
        let st = unsafe { f(self.comp, self.state) };
        check(self.id, &self.name, "fmi2SetFMUstate", st)
    }

    /// Serialize the saved state (after `save_state`).
    pub fn serialize_state(&mut self) -> Result<Vec<u8>, UnitError> {
        let (Some(fs), Some(fz)) = (
            &self.binding.fmi2SerializedFMUstateSize,
            &self.binding.fmi2SerializeFMUstate,
        ) else {
            return Err(UnitError::Fatal(format!(
                "{}: cannot serialize states",
                self.name
            )));
        };
        let mut size = 0usize;
        check(self.id, &self.name, "fmi2SerializedFMUstateSize", unsafe {
            fs(self.comp, self.state, &mut size)
        })?;
        let mut buf = vec![0u8; size];
        check(self.id, &self.name, "fmi2SerializeFMUstate", unsafe {
            fz(self.comp, self.state, buf.as_mut_ptr() as *mut _, size)
        })?;
        Ok(buf)
    }

    /// Deserialize into the state slot and set it.
    pub fn deserialize_state(&mut self, buf: &[u8]) -> Result<(), UnitError> {
        let Some(fd) = &self.binding.fmi2DeSerializeFMUstate else {
            return Err(UnitError::Fatal(format!(
                "{}: cannot deserialize states",
                self.name
            )));
        };
        if !self.state.is_null()
            && let Some(ff) = &self.binding.fmi2FreeFMUstate
        {
            unsafe { ff(self.comp, &mut self.state) };
            self.state = std::ptr::null_mut();
        }
        check(self.id, &self.name, "fmi2DeSerializeFMUstate", unsafe {
            fd(
                self.comp,
                buf.as_ptr() as *const _,
                buf.len(),
                &mut self.state,
            )
        })?;
        self.restore_state()
    }

    /// d unknowns / d knowns times seed (fmi2GetDirectionalDerivative).
    pub fn directional_derivative(
        &mut self,
        unknowns: &[u32],
        knowns: &[u32],
        seed: &[f64],
        out: &mut [f64],
    ) -> Result<(), UnitError> {
        assert_eq!(knowns.len(), seed.len());
        assert_eq!(unknowns.len(), out.len());
        let f = self
            .binding
            .fmi2GetDirectionalDerivative
            .as_ref()
            .ok_or_else(|| {
                UnitError::Fatal(format!("{}: no fmi2GetDirectionalDerivative", self.name))
            })?;
        let st = unsafe {
            f(
                self.comp,
                unknowns.as_ptr(),
                unknowns.len(),
                knowns.as_ptr(),
                knowns.len(),
                seed.as_ptr(),
                out.as_mut_ptr(),
            )
        };
        check(self.id, &self.name, "fmi2GetDirectionalDerivative", st)
    }
}

/// An instance seen through its coupled inputs and outputs, for the coupling algorithm.
pub struct CoupledView<'a> {
    pub inst: &'a mut Instance,
    pub inputs: &'a [u32],
    pub outputs: &'a [u32],
}

impl crate::coupling::Unit for CoupledView<'_> {
    fn name(&self) -> &str {
        &self.inst.name
    }
    fn save_state(&mut self) -> Result<(), UnitError> {
        self.inst.save_state()
    }
    fn restore_state(&mut self) -> Result<(), UnitError> {
        self.inst.restore_state()
    }
    fn set_coupled_inputs(&mut self, start: &[f64], end: &[f64], h: f64) -> Result<(), UnitError> {
        if self.inst.can_interpolate_inputs() {
            // The value at t and the slope of the ramp to the try at t+h (docs/design.md section 2).
            self.inst.set_real(self.inputs, start)?;
            let slopes: Vec<f64> = start.iter().zip(end).map(|(a, b)| (b - a) / h).collect();
            self.inst.set_input_slopes(self.inputs, &slopes)
        } else {
            // No input interpolation: the FMU holds the input constant over the step, so hand it
            // the end-of-step value (an implicit, backward-Euler-like hold).
            self.inst.set_real(self.inputs, end)
        }
    }
    fn do_step(&mut self, t: f64, h: f64) -> Result<StepStatus, UnitError> {
        self.inst.do_step(t, h)
    }
    fn coupled_outputs(&mut self, out: &mut [f64]) -> Result<(), UnitError> {
        self.inst.get_real(self.outputs, out)
    }
    fn provides_jacobian(&self) -> bool {
        self.inst.provides_directional_derivative()
    }
    fn coupled_jacobian(&mut self, jac: &mut [f64]) -> Result<(), UnitError> {
        let n = self.inputs.len();
        let mut seed = vec![0.0; n];
        let mut col = vec![0.0; n];
        for j in 0..n {
            seed.fill(0.0);
            seed[j] = 1.0;
            self.inst
                .directional_derivative(self.outputs, self.inputs, &seed, &mut col)?;
            for i in 0..n {
                jac[i * n + j] = col[i];
            }
        }
        Ok(())
    }
}

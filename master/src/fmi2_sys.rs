//! FMI 2.0 C declarations for the importer, written by hand from the standard's headers
//! (`fmi2TypesPlatform.h`, `fmi2FunctionTypes.h`, FMI 2.0.4, 2-Clause BSD, Modelica Association
//! Project "FMI"), and the function table of one FMU binary loaded with libloading.
//!
//! Why by hand: the `fmi` crate generates these with bindgen, which needs libclang at build time;
//! the master needs only the co-simulation subset below, so a fresh machine builds it with a C
//! compiler alone (the logger trampoline, `csrc/fmi2_logger.c`). Types follow the default
//! platform of `fmi2TypesPlatform.h`: fmi2Boolean is C `int`, enums are C `int`, fmi2Byte is
//! `char`, fmi2ValueReference is `unsigned int`.
#![allow(non_camel_case_types, non_snake_case, non_upper_case_globals)]
#![allow(clippy::unused_unit, clippy::too_many_arguments)]

use std::ffi::{c_char, c_int, c_uint, c_void};

pub type fmi2Component = *mut c_void;
pub type fmi2ComponentEnvironment = *mut c_void;
pub type fmi2FMUstate = *mut c_void;
pub type fmi2ValueReference = c_uint;
pub type fmi2Real = f64;
pub type fmi2Integer = c_int;
pub type fmi2Boolean = c_int;
pub type fmi2String = *const c_char;
pub type fmi2Byte = c_char;
pub type fmi2Status = c_int;
pub type fmi2Type = c_int;
pub type fmi2StatusKind = c_int;

pub const fmi2Status_fmi2OK: fmi2Status = 0;
pub const fmi2Status_fmi2Warning: fmi2Status = 1;
pub const fmi2Status_fmi2Discard: fmi2Status = 2;
pub const fmi2Status_fmi2Error: fmi2Status = 3;
pub const fmi2Status_fmi2Fatal: fmi2Status = 4;
pub const fmi2Status_fmi2Pending: fmi2Status = 5;
pub const fmi2Type_fmi2CoSimulation: fmi2Type = 1;
pub const fmi2StatusKind_fmi2LastSuccessfulTime: fmi2StatusKind = 2;
pub const fmi2StatusKind_fmi2Terminated: fmi2StatusKind = 3;

/// fmi2CallbackLogger: `(env, instanceName, status, category, message, ...)`, message a printf
/// format.
pub type fmi2CallbackLogger = unsafe extern "C" fn(
    fmi2ComponentEnvironment,
    fmi2String,
    fmi2Status,
    fmi2String,
    fmi2String,
    ...
);

/// fmi2CallbackFunctions (field order and types of the header).
#[repr(C)]
pub struct fmi2CallbackFunctions {
    pub logger: Option<fmi2CallbackLogger>,
    pub allocateMemory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    pub freeMemory: Option<unsafe extern "C" fn(*mut c_void)>,
    pub stepFinished: Option<unsafe extern "C" fn(fmi2ComponentEnvironment, fmi2Status)>,
    pub componentEnvironment: fmi2ComponentEnvironment,
}

unsafe extern "C" {
    /// The logger handed to FMUs (csrc/fmi2_logger.c): formats the message, then calls
    /// [`cosim_fmi2_log`].
    pub fn cosim_fmi2_logger(
        env: fmi2ComponentEnvironment,
        instance: fmi2String,
        status: fmi2Status,
        category: fmi2String,
        message: fmi2String,
        ...
    );
}

/// Called by the C trampoline with the formatted text: hands it to `crate::fmu`'s collector
/// with the instance's environment (the master's id of the instance, see `crate::fmu::Instance`),
/// which keeps the run's log and each instance's last messages. Never unwinds into C.
#[unsafe(no_mangle)]
extern "C" fn cosim_fmi2_log(
    env: fmi2ComponentEnvironment,
    instance: fmi2String,
    status: fmi2Status,
    _category: fmi2String,
    message: fmi2String,
) {
    let _ = std::panic::catch_unwind(|| {
        let text = |p: fmi2String| {
            if p.is_null() {
                String::from("(null)")
            } else {
                // SAFETY: the FMU passes NUL-terminated strings (FMI 2.0 section 2.1.5)
                unsafe { std::ffi::CStr::from_ptr(p) }
                    .to_string_lossy()
                    .into_owned()
            }
        };
        crate::fmu::collect_fmu_message(env as usize, text(instance), status, text(message));
    });
}

/// The table of `fmi2*` functions of one loaded FMU binary: each entry is `None` when the binary
/// does not export it; the method of the same name calls it, or returns `fmi2Error` (a null
/// component for fmi2Instantiate, nothing for fmi2FreeInstance) when it is missing.
macro_rules! binding {
    ($( $name:ident ( $($arg:ident : $ty:ty),* ) -> $ret:ty = $missing:expr; )*) => {
        pub struct Fmi2Binding {
            $( pub $name: Option<unsafe extern "C" fn($($ty),*) -> $ret>, )*
            /// Last field: the library outlives nothing that points into it.
            _lib: libloading::Library,
        }

        impl Fmi2Binding {
            /// Load the shared library and look up every function.
            ///
            /// # Safety
            /// Loading runs the library's initializers; the binary must be an FMI 2.0 FMU for
            /// this platform.
            pub unsafe fn new(path: &std::path::Path) -> Result<Self, libloading::Error> {
                let lib = unsafe { libloading::Library::new(path)? };
                $(
                    // SAFETY: the symbol has the FMI 2.0 signature declared here
                    let $name = unsafe {
                        lib.get::<unsafe extern "C" fn($($ty),*) -> $ret>(
                            concat!(stringify!($name), "\0").as_bytes(),
                        )
                    }
                    .ok()
                    .map(|s| *s);
                )*
                Ok(Self { $($name,)* _lib: lib })
            }

            $(
                /// # Safety
                /// The arguments must satisfy the FMI 2.0 contract of this function.
                pub unsafe fn $name(&self, $($arg: $ty),*) -> $ret {
                    match self.$name {
                        Some(f) => unsafe { f($($arg),*) },
                        None => $missing,
                    }
                }
            )*
        }
    };
}

const MISSING: fmi2Status = fmi2Status_fmi2Error;

binding! {
    fmi2Instantiate(
        name: fmi2String,
        kind: fmi2Type,
        guid: fmi2String,
        resources: fmi2String,
        functions: *const fmi2CallbackFunctions,
        visible: fmi2Boolean,
        logging_on: fmi2Boolean
    ) -> fmi2Component = std::ptr::null_mut();
    fmi2FreeInstance(c: fmi2Component) -> () = ();
    fmi2SetupExperiment(
        c: fmi2Component,
        tol_defined: fmi2Boolean,
        tol: fmi2Real,
        start: fmi2Real,
        stop_defined: fmi2Boolean,
        stop: fmi2Real
    ) -> fmi2Status = MISSING;
    fmi2EnterInitializationMode(c: fmi2Component) -> fmi2Status = MISSING;
    fmi2ExitInitializationMode(c: fmi2Component) -> fmi2Status = MISSING;
    fmi2Terminate(c: fmi2Component) -> fmi2Status = MISSING;
    fmi2GetReal(c: fmi2Component, vr: *const fmi2ValueReference, n: usize, v: *mut fmi2Real)
        -> fmi2Status = MISSING;
    fmi2SetReal(c: fmi2Component, vr: *const fmi2ValueReference, n: usize, v: *const fmi2Real)
        -> fmi2Status = MISSING;
    fmi2GetInteger(c: fmi2Component, vr: *const fmi2ValueReference, n: usize, v: *mut fmi2Integer)
        -> fmi2Status = MISSING;
    fmi2SetInteger(c: fmi2Component, vr: *const fmi2ValueReference, n: usize, v: *const fmi2Integer)
        -> fmi2Status = MISSING;
    fmi2GetBoolean(c: fmi2Component, vr: *const fmi2ValueReference, n: usize, v: *mut fmi2Boolean)
        -> fmi2Status = MISSING;
    fmi2SetBoolean(c: fmi2Component, vr: *const fmi2ValueReference, n: usize, v: *const fmi2Boolean)
        -> fmi2Status = MISSING;
    fmi2GetString(c: fmi2Component, vr: *const fmi2ValueReference, n: usize, v: *mut fmi2String)
        -> fmi2Status = MISSING;
    fmi2SetString(c: fmi2Component, vr: *const fmi2ValueReference, n: usize, v: *const fmi2String)
        -> fmi2Status = MISSING;
    fmi2GetFMUstate(c: fmi2Component, s: *mut fmi2FMUstate) -> fmi2Status = MISSING;
    fmi2SetFMUstate(c: fmi2Component, s: fmi2FMUstate) -> fmi2Status = MISSING;
    fmi2FreeFMUstate(c: fmi2Component, s: *mut fmi2FMUstate) -> fmi2Status = MISSING;
    fmi2SerializedFMUstateSize(c: fmi2Component, s: fmi2FMUstate, size: *mut usize)
        -> fmi2Status = MISSING;
    fmi2SerializeFMUstate(c: fmi2Component, s: fmi2FMUstate, bytes: *mut fmi2Byte, size: usize)
        -> fmi2Status = MISSING;
    fmi2DeSerializeFMUstate(
        c: fmi2Component,
        bytes: *const fmi2Byte,
        size: usize,
        s: *mut fmi2FMUstate
    ) -> fmi2Status = MISSING;
    fmi2GetDirectionalDerivative(
        c: fmi2Component,
        unknowns: *const fmi2ValueReference,
        n_unknowns: usize,
        knowns: *const fmi2ValueReference,
        n_knowns: usize,
        seed: *const fmi2Real,
        out: *mut fmi2Real
    ) -> fmi2Status = MISSING;
    fmi2SetRealInputDerivatives(
        c: fmi2Component,
        vr: *const fmi2ValueReference,
        n: usize,
        order: *const fmi2Integer,
        v: *const fmi2Real
    ) -> fmi2Status = MISSING;
    fmi2DoStep(c: fmi2Component, t: fmi2Real, h: fmi2Real, no_set_prior: fmi2Boolean)
        -> fmi2Status = MISSING;
    fmi2GetBooleanStatus(c: fmi2Component, kind: fmi2StatusKind, v: *mut fmi2Boolean)
        -> fmi2Status = MISSING;
    fmi2GetRealStatus(c: fmi2Component, kind: fmi2StatusKind, v: *mut fmi2Real)
        -> fmi2Status = MISSING;
}

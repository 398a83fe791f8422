//! Memory per FMU instance (issue 14): the instantiate, setupExperiment, enter/exit
//! initialization, terminate, freeInstance cycle of both packaged FMUs, driven through the
//! FMI 2.0 C ABI the way fmpy drives it (the binary is loaded for every instance and unloaded
//! after fmi2FreeInstance), and the same with one load and many instances. The process's
//! resident memory (/proc/self/statm) must not grow with the cycles: before the fix, every load
//! leaked the model's variable table, 24 KiB per cycle with circulation.fmu and 13 KiB with
//! heart3d.fmu (400 cycles: +9.5 MiB and +5.2 MiB).

#[path = "cosim_common/mod.rs"]
mod common;

use std::ffi::{CString, c_char, c_int, c_void};
use std::io::Read;
use std::path::{Path, PathBuf};

type Comp = *mut c_void;

#[repr(C)]
struct Callbacks {
    logger: unsafe extern "C" fn(*mut c_void, *const c_char, c_int, *const c_char, *const c_char),
    alloc: unsafe extern "C" fn(usize, usize) -> *mut c_void,
    free: unsafe extern "C" fn(*mut c_void),
    step_finished: *const c_void,
    env: *mut c_void,
}

unsafe extern "C" fn quiet(
    _: *mut c_void,
    _: *const c_char,
    _: c_int,
    _: *const c_char,
    _: *const c_char,
) {
}
unsafe extern "C" fn alloc(n: usize, s: usize) -> *mut c_void {
    unsafe { libc_calloc(n, s) }
}
unsafe extern "C" fn free(p: *mut c_void) {
    unsafe { libc_free(p) }
}
unsafe extern "C" {
    #[link_name = "calloc"]
    fn libc_calloc(n: usize, s: usize) -> *mut c_void;
    #[link_name = "free"]
    fn libc_free(p: *mut c_void);
}

/// Resident set size of this process (KiB).
fn rss_kib() -> u64 {
    let s = std::fs::read_to_string("/proc/self/statm").expect("/proc/self/statm");
    let pages: u64 = s
        .split_whitespace()
        .nth(1)
        .expect("rss field")
        .parse()
        .expect("number");
    pages * 4
}

/// The FMU's binary (unzipped next to the test's temp files), its GUID and modelDescription.
fn unpack(fmu: &str) -> (PathBuf, String, String) {
    let path = common::fmus().join(format!("{fmu}.fmu"));
    let mut z = zip::ZipArchive::new(std::fs::File::open(&path).expect("fmu")).expect("zip");
    let mut xml = String::new();
    z.by_name("modelDescription.xml")
        .expect("modelDescription.xml")
        .read_to_string(&mut xml)
        .expect("xml");
    let guid = xml
        .split("guid=\"")
        .nth(1)
        .and_then(|r| r.split('"').next())
        .expect("guid")
        .to_string();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("fmu-instances")
        .join(fmu);
    std::fs::create_dir_all(&dir).expect("dir");
    let so = dir.join(format!("{fmu}.so"));
    let mut bin = Vec::new();
    z.by_name(&format!("binaries/linux64/{fmu}.so"))
        .expect("linux64 binary")
        .read_to_end(&mut bin)
        .expect("binary");
    std::fs::write(&so, bin).expect("write binary");
    (so, guid, xml)
}

/// Value reference of a variable in a modelDescription.xml.
fn vr_of(xml: &str, name: &str) -> u32 {
    let at = xml.find(&format!("name=\"{name}\"")).expect("variable");
    xml[at..]
        .split("valueReference=\"")
        .nth(1)
        .and_then(|r| r.split('"').next())
        .and_then(|v| v.parse().ok())
        .expect("valueReference")
}

/// One full instance life on a loaded library.
fn cycle(lib: &libloading::Library, guid: &CString, string_param: Option<(u32, &CString)>) {
    type Inst = unsafe extern "C" fn(
        *const c_char,
        c_int,
        *const c_char,
        *const c_char,
        *const Callbacks,
        c_int,
        c_int,
    ) -> Comp;
    type Setup = unsafe extern "C" fn(Comp, c_int, f64, f64, c_int, f64) -> c_int;
    type Call = unsafe extern "C" fn(Comp) -> c_int;
    type Free = unsafe extern "C" fn(Comp);
    type SetStr = unsafe extern "C" fn(Comp, *const u32, usize, *const *const c_char) -> c_int;
    let cb = Callbacks {
        logger: quiet,
        alloc,
        free,
        step_finished: std::ptr::null(),
        env: std::ptr::null_mut(),
    };
    // SAFETY: the FMI 2.0 signatures of fmi2Functions.h; every pointer outlives the calls.
    unsafe {
        let inst: libloading::Symbol<Inst> = lib.get(b"fmi2Instantiate").expect("symbol");
        let setup: libloading::Symbol<Setup> = lib.get(b"fmi2SetupExperiment").expect("symbol");
        let enter: libloading::Symbol<Call> =
            lib.get(b"fmi2EnterInitializationMode").expect("symbol");
        let exit: libloading::Symbol<Call> =
            lib.get(b"fmi2ExitInitializationMode").expect("symbol");
        let term: libloading::Symbol<Call> = lib.get(b"fmi2Terminate").expect("symbol");
        let free_inst: libloading::Symbol<Free> = lib.get(b"fmi2FreeInstance").expect("symbol");
        let set_str: libloading::Symbol<SetStr> = lib.get(b"fmi2SetString").expect("symbol");
        let c = inst(
            c"cycle".as_ptr(),
            1,
            guid.as_ptr(),
            c"file:///tmp".as_ptr(),
            &cb,
            0,
            0,
        );
        assert!(!c.is_null(), "fmi2Instantiate failed");
        if let Some((vr, s)) = string_param {
            assert_eq!(set_str(c, &vr, 1, &s.as_ptr()), 0, "fmi2SetString");
        }
        assert_eq!(setup(c, 0, 0.0, 0.0, 1, 1.2), 0, "fmi2SetupExperiment");
        assert_eq!(enter(c), 0, "fmi2EnterInitializationMode");
        assert_eq!(exit(c), 0, "fmi2ExitInitializationMode");
        assert_eq!(term(c), 0, "fmi2Terminate");
        free_inst(c);
    }
}

/// Growth (KiB per cycle) over `n` cycles after a warm-up, loading the library per cycle
/// (`reload`) or once.
fn growth(
    so: &Path,
    guid: &str,
    param: Option<(u32, &CString)>,
    reload: bool,
    n: usize,
) -> (u64, u64) {
    let guid = CString::new(guid).expect("guid");
    let open = || unsafe { libloading::Library::new(so) }.expect("dlopen");
    let lib = open();
    let run = |k: usize| {
        for _ in 0..k {
            if reload {
                let l = open();
                cycle(&l, &guid, param);
                drop(l);
            } else {
                cycle(&lib, &guid, param);
            }
        }
    };
    run(30);
    let before = rss_kib();
    run(n);
    (before, rss_kib())
}

fn check(fmu: &str, param: Option<(&str, String)>) {
    let (so, guid, xml) = unpack(fmu);
    let p = param.map(|(n, v)| (vr_of(&xml, n), CString::new(v).expect("value")));
    let p = p.as_ref().map(|(vr, s)| (*vr, s));
    let n = 300;
    for reload in [true, false] {
        let (a, b) = growth(&so, &guid, p, reload, n);
        let per = (b as f64 - a as f64) / n as f64;
        eprintln!(
            "{fmu}: {n} cycles ({}): RSS {a} KiB -> {b} KiB ({per:.2} KiB per cycle)",
            if reload {
                "library loaded per instance, as fmpy"
            } else {
                "one load"
            }
        );
        // Before the fix: 24 and 13 KiB per cycle. Allow allocator noise of 1 KiB per cycle.
        assert!(
            per < 1.0,
            "{fmu}: memory grows by {per:.2} KiB per instance cycle"
        );
    }
}

/// One test for both FMUs: the resident memory is the whole process's, so nothing else may run
/// beside the measurement.
#[test]
fn packaged_fmus_do_not_grow_memory_per_instance() {
    check("circulation", None);
    let scene = common::root().join("models/scenes/lumped.toml");
    check(
        "heart3d",
        Some(("scene", scene.to_string_lossy().into_owned())),
    );
}

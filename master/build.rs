//! Compiles the C logger trampoline (csrc/fmi2_logger.c) with the system C compiler. The FMI 2.0
//! declarations themselves are written by hand in src/fmi2_sys.rs, so the build needs no libclang.
fn main() {
    println!("cargo:rerun-if-changed=csrc/fmi2_logger.c");
    cc::Build::new()
        .file("csrc/fmi2_logger.c")
        .warnings(true)
        .compile("cosim_fmi2_logger");
}

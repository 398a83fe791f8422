// Shared by the Reference-FMU re-implementations (included with `include!`): explicit Euler with a
// fixed solver step inside each communication step, as the FMI Reference FMUs integrate
// (tests/reference/README.md). `n_substeps(h, dt)` counts the solver steps of a
// communication step (h a multiple of dt up to round-off).
#[allow(dead_code)]
fn n_substeps(h: f64, dt: f64) -> usize {
    ((h / dt) + 1e-9).floor().max(1.0) as usize
}

//! Coupling tries per step of the exact Newton (issues 15 and 12, `master::coupling`): on the
//! 384-tet variant of the coarse 3D LV scene (one beat of 600 steps of 2 ms, a few s), the
//! default refinements of the correction (`curvature = "secant"`: the heart's measured curvature;
//! `circulation_solve = "exact"`: the circulation solved by its own Newton iteration against the
//! heart's model before each heart try) against the plain exact Newton (`"none"`,
//! `"linearized"`):
//! - both meet the 1e-7 mL at every step, without a rollback;
//! - the refined scheme needs fewer heart tries: fewer steps with a third try and at most 2.01
//!   per step (the plain Newton takes a third try at the valve events and in isovolumic
//!   relaxation);
//! - both converge to the same solution: pressures and volumes agree over the whole beat to the
//!   size that the tolerance allows (1e-7 mL of volume is about 1e-5 mmHg in the stiff LV).
//!
//! And the heart's dV/dp requests (`heart_jacobian`, coupling.csv `jacobian_requests`): asked at
//! most once per step (`"per-step"`, the default) against after every failed try
//! (`"every-try"`): on the plain Newton, whose third tries are many, one request per step
//! instead of one per failed try, at most a few more tries (bounds measured on this scene,
//! docs/performance-cosim.md "dV/dp once per step"), and the same solution to the tolerance.

mod study_common;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use study_common::{cosim, root, text};

/// A scene variant written next to its source (so its relative paths hold), removed on drop.
struct Variant(PathBuf);

impl Variant {
    fn new(name: &str, edits: &[(&str, &str)]) -> Variant {
        let src = root().join("models/scenes/lv-ellipsoid-coarse.toml");
        let mut text = std::fs::read_to_string(&src).expect("scene");
        for (a, b) in edits {
            assert!(text.contains(a), "scene has no {a:?}");
            text = text.replacen(a, b, 1);
        }
        let dst = src.with_file_name(format!(".test-coupling-{name}.toml"));
        std::fs::write(&dst, text).expect("write variant");
        Variant(dst)
    }
}

impl Drop for Variant {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Columns of a CSV file by name.
fn columns(path: &Path) -> HashMap<String, Vec<f64>> {
    let t = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = t.lines();
    let names: Vec<String> = lines
        .next()
        .expect("header")
        .split(',')
        .map(String::from)
        .collect();
    let mut cols: HashMap<String, Vec<f64>> = names.iter().map(|n| (n.clone(), vec![])).collect();
    for l in lines {
        for (n, v) in names.iter().zip(l.split(',')) {
            cols.get_mut(n).unwrap().push(v.parse().unwrap_or(f64::NAN));
        }
    }
    cols
}

/// One beat of the small 3D LV with the given `[coupling]` refinement keys: (coupling.csv,
/// timeseries.csv) columns.
fn beat(name: &str, keys: &str) -> (HashMap<String, Vec<f64>>, HashMap<String, Vec<f64>>) {
    let v = Variant::new(
        name,
        &[
            ("path = \"lv-ellipsoid-coarse.toml\"", "path = \"@self\""),
            ("mesh = [2, 8, 12]", "mesh = [1, 6, 8]"),
            ("vtu_interval = 0.05", "vtu_interval = 0.0"),
            (
                "jacobian_update = \"exact\"",
                &format!("jacobian_update = \"exact\"\n{keys}"),
            ),
        ],
    );
    let out = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("coupling_tries")
        .join(name);
    let _ = std::fs::remove_dir_all(&out);
    let o = cosim(&[
        "run",
        &v.0.display().to_string(),
        "--beats",
        "1",
        "--quiet",
        "--out",
        &out.display().to_string(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    (
        columns(&out.join("coupling.csv")),
        columns(&out.join("timeseries.csv")),
    )
}

type Columns = HashMap<String, Vec<f64>>;

fn check_steps(c: &Columns) {
    assert_eq!(c["t"].len(), 600, "600 steps of 2 ms, no halving");
    assert!(c["residual_mL"].iter().all(|r| *r < 1e-7));
    assert!(c["rollbacks"].iter().all(|r| *r == 0.0));
}

fn third(c: &Columns) -> usize {
    c["iterations"].iter().filter(|k| **k >= 3.0).count()
}

fn mean(c: &Columns, col: &str) -> f64 {
    c[col].iter().sum::<f64>() / c[col].len() as f64
}

/// max |a - b| over the beat of each chamber's pressure and heart volume, against the limits.
fn same_solution(ts_old: &Columns, ts_new: &Columns, p_lim: f64, v_lim: f64) {
    for ch in ["LV", "RV", "LA", "RA"] {
        for (col, lim) in [(format!("p_{ch}"), p_lim), (format!("heart.V_{ch}"), v_lim)] {
            let (a, b) = (&ts_old[&col], &ts_new[&col]);
            assert_eq!(a.len(), b.len());
            let d = a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            eprintln!("{col}: max difference {d:.2e}");
            assert!(
                d < lim,
                "{col}: the schemes differ by {d:e} (limit {lim:e})"
            );
        }
    }
}

#[test]
fn per_step_dvdp_asks_once_per_step_and_converges_to_the_same_solution() {
    let plain = "curvature = \"none\"\ncirculation_solve = \"linearized\"";
    let (c_old, ts_old) = beat(
        "every-try",
        &format!("{plain}\nheart_jacobian = \"every-try\""),
    );
    let (c_new, ts_new) = beat("per-step", plain);
    check_steps(&c_old);
    check_steps(&c_new);
    let (t_old, t_new) = (mean(&c_old, "iterations"), mean(&c_new, "iterations"));
    let (r_old, r_new) = (
        mean(&c_old, "jacobian_requests"),
        mean(&c_new, "jacobian_requests"),
    );
    eprintln!(
        "plain Newton: tries per step {t_old:.4} -> {t_new:.4}, dV/dp requests per step \
         {r_old:.4} -> {r_new:.4}, third tries {} -> {}",
        third(&c_old),
        third(&c_new)
    );
    // every failed try asks, against once per step
    assert!((r_old - (t_old - 1.0)).abs() < 1e-12, "{r_old} {t_old}");
    assert!(third(&c_old) >= 4, "the plain Newton's third tries");
    assert!(r_new <= 1.0, "requests per step {r_new}");
    assert!(r_new < r_old, "{r_old} -> {r_new}");
    assert!(t_new <= t_old + 0.01, "tries per step {t_old} -> {t_new}");
    same_solution(&ts_old, &ts_new, 1e-4, 1e-6);
}

#[test]
fn refined_newton_needs_fewer_tries_and_converges_to_the_same_solution() {
    let (c_old, ts_old) = beat(
        "plain",
        "curvature = \"none\"\ncirculation_solve = \"linearized\"\nheart_jacobian = \"every-try\"",
    );
    // the defaults: curvature = "secant", circulation_solve = "exact", heart_jacobian = "per-step"
    let (c_new, ts_new) = beat("refined", "");
    for c in [&c_old, &c_new] {
        check_steps(c);
    }
    assert!(mean(&c_new, "jacobian_requests") <= 1.0);
    let third = |c: &Columns| third(c);
    let mean = |c: &Columns| mean(c, "iterations");
    let (t_old, t_new) = (third(&c_old), third(&c_new));
    eprintln!(
        "tries per step {:.4} -> {:.4}, steps with a third try {t_old} -> {t_new}",
        mean(&c_old),
        mean(&c_new)
    );
    assert!(t_old >= 4, "the plain Newton's third tries: {t_old}");
    assert!(2 * t_new <= t_old, "third tries {t_old} -> {t_new}");
    assert!(mean(&c_new) <= 2.01, "tries per step {}", mean(&c_new));
    // the same solution to the coupling tolerance
    same_solution(&ts_old, &ts_new, 1e-4, 1e-6);
}

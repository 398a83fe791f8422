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

#[test]
fn refined_newton_needs_fewer_tries_and_converges_to_the_same_solution() {
    let (c_old, ts_old) = beat(
        "plain",
        "curvature = \"none\"\ncirculation_solve = \"linearized\"",
    );
    // the defaults: curvature = "secant", circulation_solve = "exact"
    let (c_new, ts_new) = beat("refined", "");
    for c in [&c_old, &c_new] {
        assert_eq!(c["t"].len(), 600, "600 steps of 2 ms, no halving");
        assert!(c["residual_mL"].iter().all(|r| *r < 1e-7));
        assert!(c["rollbacks"].iter().all(|r| *r == 0.0));
    }
    let third =
        |c: &HashMap<String, Vec<f64>>| c["iterations"].iter().filter(|k| **k >= 3.0).count();
    let mean = |c: &HashMap<String, Vec<f64>>| c["iterations"].iter().sum::<f64>() / 600.0;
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
    for ch in ["LV", "RV", "LA", "RA"] {
        for (col, lim) in [(format!("p_{ch}"), 1e-4), (format!("heart.V_{ch}"), 1e-6)] {
            let (a, b) = (&ts_old[&col], &ts_new[&col]);
            assert_eq!(a.len(), b.len());
            let d = a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            assert!(
                d < lim,
                "{col}: the schemes differ by {d:e} (limit {lim:e})"
            );
        }
    }
}

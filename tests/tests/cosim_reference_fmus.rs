//! FMI Reference FMUs re-implemented from their published equations (tests/fmus/) and run by
//! `cosim` as an uncoupled scene reproduce the published outputs
//! (tests/reference/reference-fmus/<Model>_out.csv, Reference-FMUs commit 1258711, BSD-2-Clause),
//! including Stair's early end at t = 9 s.
mod cosim_common;
use cosim_common::*;
use master::run::{RunOptions, run_scene};

fn check(model: &str, rel_tol: f64) {
    let s = scene(&format!("models/scenes/reference/{model}.toml"));
    let out = out_dir(&format!("ref-{model}"));
    let r = run_scene(
        &s,
        &RunOptions {
            out: Some(out.clone()),
            ..Default::default()
        },
    )
    .expect("run");
    assert!(r.ok(), "{model}: {:?}", r.stopped);
    let got = table(&out.join("timeseries.csv"));
    let want = table(
        &root()
            .join("tests/reference/reference-fmus")
            .join(format!("{model}_out.csv")),
    );
    assert_eq!(got.rows(), want.rows(), "{model}: number of rows");
    let tg = got.col("time").unwrap();
    let tw = want.col("time").unwrap();
    for (a, b) in tg.iter().zip(tw) {
        assert!((a - b).abs() < 1e-9, "{model}: time {a} vs {b}");
    }
    for (k, name) in want.header.iter().enumerate().skip(1) {
        let g = got
            .col(&format!("{model}.{name}"))
            .unwrap_or_else(|| panic!("{model}: no column {name}"));
        for (i, (a, b)) in g.iter().zip(&want.cols[k]).enumerate() {
            let tol = rel_tol * b.abs().max(1e-300);
            assert!(
                (a - b).abs() <= tol,
                "{model}.{name} at t = {}: {a} vs reference {b}",
                tw[i]
            );
        }
    }
}

#[test]
fn dahlquist_matches_reference_csv() {
    check("Dahlquist", 1e-12);
}

#[test]
fn vanderpol_matches_reference_csv() {
    check("VanDerPol", 1e-9);
}

#[test]
fn bouncingball_matches_reference_csv() {
    check("BouncingBall", 1e-9);
}

#[test]
fn stair_matches_reference_csv_and_ends_early() {
    check("Stair", 0.0);
    let s = scene("models/scenes/reference/Stair.toml");
    let out = out_dir("ref-Stair-end");
    let r = run_scene(
        &s,
        &RunOptions {
            out: Some(out),
            ..Default::default()
        },
    )
    .unwrap();
    let (who, t) = r.terminated.expect("Stair ends the run");
    assert_eq!(who, "Stair");
    assert!((t - 9.0).abs() < 1e-9, "ended at {t}");
}

#[test]
fn resource_matches_reference_csv() {
    check("Resource", 0.0);
}

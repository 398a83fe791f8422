//! The four-chamber scene on the coarse mesh (models/scenes/four-chamber-coarse.toml, issue 12),
//! cheap variant: all four chambers 3D in one body, a few communication steps coupled to the
//! circulation through `cosim run` (unloading off to keep the suite short: the body is inflated
//! from the input geometry). Every accepted step below 1e-7 mL, four finite volumes equal on both
//! sides, V_total conserved, the AVPD and AT/IT outputs finite.
mod cosim_common;
use cosim_common::*;
use master::run::{RunOptions, run_scene};

#[test]
fn four_chamber_coarse_first_steps() {
    let v = variant(
        "models/scenes/four-chamber-coarse.toml",
        "four-chamber-ci",
        &[
            ("path = \"four-chamber-coarse.toml\"", "path = \"@self\""),
            ("beats = 1", "end_time = 0.006"),
            ("unloading = true ", "unloading = false "),
        ],
    );
    let out = out_dir("four-chamber-ci");
    let t0 = std::time::Instant::now();
    let r = run_scene(
        &v,
        &RunOptions {
            out: Some(out.clone()),
            ..Default::default()
        },
    )
    .expect("run");
    let wall = t0.elapsed().as_secs_f64();
    assert!(r.ok(), "stopped: {:?}", r.stopped);
    let cp = table(&out.join("coupling.csv"));
    let res = cp.col("residual_mL").unwrap();
    let worst = res.iter().copied().fold(0.0, f64::max);
    let tries = cp.col("iterations").unwrap().iter().sum::<f64>() / res.len() as f64;
    eprintln!(
        "four-chamber-coarse (CI variant): wall {wall:.1} s, {} steps, mean tries/step {tries:.2}, max residual {worst:.2e} mL",
        res.len()
    );
    assert!(res.len() >= 3, "{} steps", res.len());
    assert!(worst < 1e-7, "max residual {worst:e} mL");
    let ts = table(&out.join("timeseries.csv"));
    for c in ["LV", "RV", "LA", "RA"] {
        let vh = ts.col(&format!("heart.V_{c}")).unwrap();
        let vc = ts.col(&format!("circulation.V_{c}")).unwrap();
        assert!(
            vh.iter().all(|x| x.is_finite() && *x > 10.0),
            "V_{c} {vh:?}"
        );
        let d = vh
            .iter()
            .zip(vc)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(d < 1e-7, "heart and circulation V_{c} differ by {d:e} mL");
        eprintln!("V_{c}: {:.4} -> {:.4} mL", vh[0], vh[vh.len() - 1]);
    }
    let vt = ts.col("circulation.V_total").unwrap();
    let dev = vt.iter().map(|x| (x - vt[0]).abs()).fold(0.0, f64::max);
    assert!(dev < 1e-6, "V_total deviates by {dev:e} mL");
    for k in [
        "heart.AVPD_Mitral",
        "heart.AVPD_Tricuspid",
        "heart.AT_pct",
        "heart.IT_pct",
    ] {
        let x = ts.col(k).unwrap_or_else(|| panic!("no column {k}"));
        assert!(x.iter().all(|v| v.is_finite()), "{k} {x:?}");
    }
}

//! The 3D LV scene on the coarse mesh (models/scenes/lv-ellipsoid-coarse.toml, issue 5): one beat
//! of the 3D-0D heartbeat through `cosim run` with every accepted step below the paper's 1e-7 mL,
//! total blood volume conserved, and a closed PV loop with isovolumic phases (LV volume change
//! below 0.5 mL while both the mitral and the aortic valve are closed).
mod cosim_common;
use cosim_common::*;
use master::run::{RunOptions, run_scene};

#[test]
fn lv_ellipsoid_coarse_one_beat() {
    let s = scene("models/scenes/lv-ellipsoid-coarse.toml");
    let out = out_dir("lv-ellipsoid-coarse");
    let t0 = std::time::Instant::now();
    let r = run_scene(
        &s,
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
    let mean_it = cp.col("iterations").unwrap().iter().sum::<f64>() / res.len() as f64;
    eprintln!(
        "lv-ellipsoid-coarse: wall {wall:.1} s, {} steps, mean tries/step {mean_it:.2}, max residual {worst:.2e} mL",
        res.len()
    );
    assert!(worst < 1e-7, "max residual {worst:e} mL");
    // Held inputs with the circulation's held-input derivative (input_hold = 1) pass the master's
    // check against finite differences, and the true Newton on both FMUs' exact dV/dp needs about
    // 2 tries per step (measured 2.06; FD + Broyden 3.17, IQN-ILS 3.76)
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains("Jacobian of circulation: directional derivatives"),
        "{report}"
    );
    assert!(mean_it < 2.2, "mean tries per step {mean_it}");

    let ts = table(&out.join("timeseries.csv"));
    let vt = ts.col("circulation.V_total").unwrap();
    let dev = vt.iter().map(|x| (x - vt[0]).abs()).fold(0.0, f64::max);
    assert!(dev < 1e-6, "V_total deviates by {dev:e} mL");
    let vh = ts.col("heart.V_LV").unwrap();
    let vc = ts.col("circulation.V_LV").unwrap();
    let d = vh
        .iter()
        .zip(vc)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(
        d < 1e-7,
        "heart and circulation LV volumes differ by {d:e} mL"
    );
    let p = ts.col("p_LV").unwrap();
    assert!(p.iter().chain(vh).all(|x| x.is_finite()));
    // E_LV of the 3D chamber: the equivalent lumped elastance p / (V - 5 mL), recomputed here from
    // the recorded p_LV and V_LV; it must rise from its diastolic value to a systolic peak (a
    // time-varying elastance), and AVPD_LV is exported; never NaN
    let e_lv = ts.col("heart.E_LV").unwrap();
    for i in 0..e_lv.len() {
        let e = p[i] / (vh[i] - 5.0);
        assert!(
            (e_lv[i] - e).abs() <= 1e-12 * e.abs().max(1.0),
            "E_LV {} vs p/(V - V0) {e} at row {i}",
            e_lv[i]
        );
    }
    let e_max = e_lv.iter().copied().fold(f64::MIN, f64::max);
    assert!(
        e_max > 5.0 * e_lv[0] && e_lv[0] > 0.0,
        "E_LV does not rise in systole: {} at t0, max {e_max}",
        e_lv[0]
    );
    let avpd = ts.col("heart.AVPD_LV").unwrap();
    assert!(avpd.iter().all(|x| x.is_finite()));
    let avpd_max = avpd.iter().copied().fold(f64::MIN, f64::max);
    eprintln!("AVPD_LV (long-axis shortening) max {avpd_max:.2} mm");
    assert!(avpd_max > 0.5, "no long-axis shortening: {avpd_max} mm");
    let (vmin, vmax) = vh
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    let pmax = p.iter().copied().fold(0.0, f64::max);
    let ef = (vmax - vmin) / vmax;
    eprintln!(
        "LV: EDV {vmax:.1} mL, ESV {vmin:.1} mL, SV {:.1} mL, EF {:.1}%, peak p {pmax:.1} mmHg",
        vmax - vmin,
        100.0 * ef
    );
    // closed loop after one beat: the LV volume returns near its start (first beat from rest)
    assert!(
        ef > 0.2 && pmax > 60.0,
        "no real ejection: EF {ef}, peak {pmax}"
    );
    // isovolumic phases: both LV valves closed (state below 1e-3)
    let za = ts.col("circulation.zeta_Aortic").unwrap();
    let zm = ts.col("circulation.zeta_Mitral").unwrap();
    let mut runs: Vec<(usize, usize)> = vec![];
    let mut start = None;
    for i in 0..vh.len() {
        let closed = za[i] < 1e-3 && zm[i] < 1e-3;
        match (closed, start) {
            (true, None) => start = Some(i),
            (false, Some(s0)) => {
                runs.push((s0, i - 1));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s0) = start {
        runs.push((s0, vh.len() - 1));
    }
    // isovolumic contraction: a closed run that ends with the aortic valve opening; isovolumic
    // relaxation: one that starts right after it closes (diastasis with both closed is neither)
    let n = vh.len();
    let iso: Vec<(usize, usize)> = runs
        .into_iter()
        .filter(|&(a, b)| (b + 1 < n && za[b + 1] >= 1e-3) || (a > 0 && za[a - 1] >= 1e-3))
        .collect();
    // The isovolumic contraction is always resolved (about 14 ms); the relaxation is not: the
    // aortic valve state falls below 1e-3 within 2 ms of the mitral opening (0.680-0.682 s with
    // the paper's alpha2 = 0.005 s, one 2 ms sample before), so it may have no sample at all.
    assert!(
        iso.iter().any(|&(_, b)| b + 1 < n && za[b + 1] >= 1e-3),
        "expected an isovolumic contraction, got {iso:?}"
    );
    for (a, b) in iso {
        let seg = &vh[a..=b];
        let (lo, hi) = seg
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
                (l.min(x), h.max(x))
            });
        eprintln!("isovolumic {a}..{b}: dV {:.3} mL", hi - lo);
        assert!(
            hi - lo < 0.5,
            "volume change {} mL while both LV valves closed ({a}..{b})",
            hi - lo
        );
    }
    // the chamber's own outputs go under the run's results folder (cosim passes it to the
    // heart as results_dir), not the scene's [heart.LV.solid] output folder (issue 16)
    let lv3d = out.join("lv3d");
    assert!(lv3d.join("edpvr.csv").exists() && lv3d.join("lv.pvd").exists());
}

/// Edits that turn the coarse LV scene into a cheap variant (1 x 6 x 8 elements, 384 tets,
/// step 4 ms) read back through `@self`, with its own output folders.
fn cheap(name: &str) -> Vec<(&'static str, String)> {
    vec![
        (
            "path = \"lv-ellipsoid-coarse.toml\"",
            "path = \"@self\"".into(),
        ),
        ("mesh = [2, 8, 12]", "mesh = [1, 6, 8]".into()),
        ("step = 0.002", "step = 0.004".into()),
        ("vtu_interval = 0.05", "vtu_interval = 0.0".into()),
        (
            "output = \"../../results/lv-ellipsoid-coarse/lv3d\"",
            format!("output = \"../../results/{name}/lv3d\""),
        ),
    ]
}

/// An injected unstable setting, the paper's Newmark (beta 0.3, gamma 0.6) with the master's
/// linear pressure ramp (docs/verification-lv3d.md, "Mechanism": the interface mode grows), is
/// stopped by the oscillation detector with a diagnosis, not by a crash: at the end of beat 2
/// (measured: t = 2.404 s, largest alternating amplitude of p_LV 0.67 -> 27.2 mmHg in beats
/// 1 -> 2), with the results so far and the last steps' residual history written.
#[test]
fn old_settings_are_stopped_by_the_oscillation_detector() {
    let mut edits = cheap("lv-old-settings");
    edits.push(("inputs = \"held\"", "inputs = \"ramp\"".into()));
    edits.push(("input_hold = 1 }", "input_hold = 0 }".into()));
    // and the old calibration's alpha2 = 0 (with the paper's 0.005 s the old scheme fails in the
    // first beat, at 0.62 s, rather than oscillating)
    edits.push((
        "rayleigh = [500.0, 0.005]",
        "rayleigh = [500.0, 0.0]".into(),
    ));
    // the old coupling too (Broyden): the exact Newton leaves residuals of about 1e-10 mL instead
    // of 1e-8, a 100 x smaller seed of the same unstable mode, which then needs more beats to grow
    edits.push((
        "jacobian_update = \"exact\"",
        "jacobian_update = \"broyden\"".into(),
    ));
    edits.push((
        "time_integration = \"generalized-alpha\"",
        "time_integration = \"newmark\"".into(),
    ));
    edits.push(("rho_inf = 0.5 ", "newmark = [0.3, 0.6] ".into()));
    let e: Vec<(&str, &str)> = edits.iter().map(|(a, b)| (*a, b.as_str())).collect();
    let v = variant(
        "models/scenes/lv-ellipsoid-coarse.toml",
        "lv-old-settings",
        &e,
    );
    let out = out_dir("lv-old-settings");
    let r = run_scene(
        &v,
        &RunOptions {
            out: Some(out.clone()),
            beats: Some(4),
            ..Default::default()
        },
    )
    .expect("run");
    let d = r.stopped.as_ref().expect("the detector stops the run");
    eprintln!("{d}");
    assert!(
        d.reason.contains("period-2") && d.reason.contains("p_LV"),
        "{}",
        d.reason
    );
    assert!(d.t < 3.6, "stopped only at {} s", d.t);
    let text = std::fs::read_to_string(out.join("diagnosis.txt")).unwrap();
    assert!(text.contains("last 8 accepted steps"), "{text}");
    let ts = table(&out.join("timeseries.csv"));
    let t = ts.col("time").unwrap();
    assert!(
        *t.last().unwrap() > 2.3,
        "results up to the stop are written"
    );
    assert!(ts.col("p_LV").unwrap().iter().all(|x| x.is_finite()));
}

/// The fixed scheme (p(t+h) held, generalized-alpha rho_inf 0.5) over many beats, on the cheap
/// variant with the paper's S_peak (450 kPa; the 1-element wall is stiffer than the coarse
/// scene's): max |second difference| of p_LV below 5 mmHg in every beat (measured 1.80-2.60 with alpha2 = 0, 2.22-3.39 with the paper's 0.005 s),
/// and `stop_at_limit_cycle` stops the run once the master declares the limit cycle (the
/// circulation's |SV_diff| < 1 mL at 2 consecutive beat ends, no oscillation active; measured:
/// end of beat 20, t = 24 s, 81 s wall on the loaded 2-core machine). The 20-beat coarse-scene
/// run is a benchmark in docs/verification-lv3d.md (about 20 min, too slow for CI).
#[test]
fn cheap_variant_reaches_the_limit_cycle_without_oscillation() {
    let mut edits = cheap("lv-cheap-limit-cycle");
    edits.push(("S_peak = 250e3", "S_peak = 450e3".into()));
    edits.push((
        "stop_at_limit_cycle = false",
        "stop_at_limit_cycle = true".into(),
    ));
    let e: Vec<(&str, &str)> = edits.iter().map(|(a, b)| (*a, b.as_str())).collect();
    let v = variant(
        "models/scenes/lv-ellipsoid-coarse.toml",
        "lv-cheap-limit-cycle",
        &e,
    );
    let out = out_dir("lv-cheap-limit-cycle");
    let t0 = std::time::Instant::now();
    let r = run_scene(
        &v,
        &RunOptions {
            out: Some(out.clone()),
            beats: Some(26),
            ..Default::default()
        },
    )
    .expect("run");
    eprintln!(
        "cheap variant: {:.1} s wall, limit cycle at {:?}, notes {:?}",
        t0.elapsed().as_secs_f64(),
        r.limit_cycle_at,
        r.notes
    );
    assert!(r.ok(), "stopped: {:?}", r.stopped);
    let t_lc = r
        .limit_cycle_at
        .expect("limit cycle declared within 26 beats");
    assert!(
        (r.t_end - t_lc).abs() < 1e-9,
        "stop_at_limit_cycle: run ended at {} s, limit cycle at {t_lc} s",
        r.t_end
    );
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("declared at the end of beat"))
    );
    let ts = table(&out.join("timeseries.csv"));
    let t = ts.col("time").unwrap();
    let p = ts.col("p_LV").unwrap();
    let beats = (t_lc / 1.2).round() as usize;
    assert!(beats >= 5, "declared after {beats} beats");
    for b in 0..beats {
        let idx: Vec<usize> = (1..t.len() - 1)
            .filter(|&i| t[i] >= b as f64 * 1.2 && t[i] < (b + 1) as f64 * 1.2)
            .collect();
        let d2 = idx
            .iter()
            .map(|&i| (p[i + 1] - 2.0 * p[i] + p[i - 1]).abs())
            .fold(0.0, f64::max);
        eprintln!("beat {}: max |2nd difference| of p_LV {d2:.2} mmHg", b + 1);
        assert!(d2 < 5.0, "beat {}: {d2} mmHg", b + 1);
    }
}

/// An injected discarded step: the cheap variant at a 0.3 s communication step with at most 2
/// halvings (the scenes' 2 ms and 6): the heart's Newton cannot follow the contraction over
/// 75-300 ms, heart3d.fmu discards the step (fmi2Discard, its reason through the FMI logger), and
/// the run stops with a diagnosis. The heart's reason (its Newton failure, the step, the
/// pressure) must reach the stop's reason (which `cosim run` prints), `fmu.log` and diagnosis.txt,
/// with the last messages of each FMU (one discard per halving); before, the master kept only
/// "fmi2DoStep returned fmi2Discard" (measured: stop at t = 0.675 s, h = 0.075 s, 2 s wall).
#[test]
fn a_discarded_heart_step_is_diagnosed_with_the_hearts_reason() {
    let mut edits = cheap("lv-discard");
    edits.push((
        "jacobian_update = \"exact\"",
        "jacobian_update = \"exact\"\nmax_halvings = 2".into(),
    ));
    let e: Vec<(&str, &str)> = edits.iter().map(|(a, b)| (*a, b.as_str())).collect();
    let v = variant("models/scenes/lv-ellipsoid-coarse.toml", "lv-discard", &e);
    let out = out_dir("lv-discard");
    let r = run_scene(
        &v,
        &RunOptions {
            out: Some(out.clone()),
            step: Some(0.3),
            beats: Some(1),
            ..Default::default()
        },
    )
    .expect("run");
    let d = r
        .stopped
        .as_ref()
        .expect("the discarded step stops the run");
    eprintln!("{d}");
    // the stop's reason carries the heart's own: which step, which pressure, what failed
    assert!(
        d.reason.contains("unit heart discarded the step")
            && d.reason.contains("after 2 step halvings"),
        "{}",
        d.reason
    );
    let why = |s: &str| {
        s.contains("3D LV: Newmark step t = ")
            && (s.contains("Newton did not converge") || s.contains("inverted"))
    };
    assert!(
        why(&d.reason),
        "the heart's reason is missing: {}",
        d.reason
    );
    // the last messages of each FMU: the heart's discards, one per try of the halvings
    let discards: Vec<&String> = d
        .messages
        .iter()
        .filter(|m| m.starts_with("[Discard] heart: fmi2DoStep: step ["))
        .collect();
    assert!(discards.len() >= 2, "{:?}", d.messages);
    assert!(discards.iter().all(|m| why(m)), "{discards:?}");
    let text = std::fs::read_to_string(out.join("diagnosis.txt")).unwrap();
    assert!(why(text.lines().next().unwrap()), "{text}");
    assert!(
        text.contains("last messages of the units") && text.contains("[Discard] heart: "),
        "{text}"
    );
    let log = std::fs::read_to_string(out.join("fmu.log")).unwrap();
    assert!(
        log.lines()
            .any(|l| l.starts_with("[Discard] heart: ") && why(l)),
        "fmu.log: {log}"
    );
    // everything before the failed step is recorded, and finite
    let ts = table(&out.join("timeseries.csv"));
    assert!(*ts.col("time").unwrap().last().unwrap() >= 0.6 - 1e-9);
    assert!(ts.col("p_LV").unwrap().iter().all(|x| x.is_finite()));
}

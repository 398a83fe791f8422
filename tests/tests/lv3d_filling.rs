//! Physiological filling of the 3D LV over 20 beats and its limit cycle (issue 15) on the coarse
//! locking-free scene (models/scenes/lv-ellipsoid-coarse-anp.toml: ANP, the momentum form of the
//! valve inertance, tension-only fibres, eq:Sa's length dependence and kinetics and the calibration
//! of docs/verification-lv3d.md, "Physiological filling" and "Limit cycle"): the scene from the
//! circulation's initial state through `cosim run`, all 20 beats (issue 15's check: "the coarse LV
//! scene runs 20 beats with max |second difference| of p_LV below 5 mmHg in every beat and reaches
//! the limit cycle"). In every beat: the max |second difference| of p_LV below 5 mmHg and issue 15's
//! filling targets, with the definitions of docs/lv3d_filling_metrics.py computed here from
//! timeseries.csv; the limit cycle declared, and holding after it: |SV_diff| below 1 mL at every
//! later beat end, no oscillation (the detector silent, the second difference not growing), the
//! beats repeating (EDV, ESV within 0.5 mL of the declared beat's).
mod cosim_common;
use cosim_common::*;
use master::report::Table;
use master::run::{RunOptions, run_scene};

/// One beat's numbers (docs/lv3d_filling_metrics.py's definitions).
#[derive(Debug)]
struct Beat {
    edv: f64,
    esv: f64,
    ef: f64,
    p_peak: f64,
    p_min: f64,
    /// p_LV at the onset of the isovolumic contraction (mmHg): the last sample before dp/dt rises
    /// above 10 % of its maximum (after the A wave, before the upstroke, where a catheter reads
    /// the LVEDP); p_LV at EDV (`edp_at_edv`) already carries the first milliseconds of the
    /// contraction, because the closing mitral valve lets a few tenths of a mL in after it starts
    edp: f64,
    edp_at_edv: f64,
    /// EDV minus V_LV at the beat start (the lumped atria contract after it)
    kick: f64,
    /// peak mitral flow in the first 0.25 s (A) and in the second half (E) of the beat, mL/s
    a: f64,
    e: f64,
    /// EDV minus V_LV at aortic opening: what flows back through the closing mitral valve
    mr: f64,
    la_min: f64,
    /// p_LV at its peak minus p_LV 50 ms later (an early-ejection spike falls fast)
    spike: f64,
    /// isovolumic contraction: last mitral closure (zeta < 0.01) to aortic opening, s
    ivc: f64,
    /// max |p_{k+1} - 2 p_k + p_{k-1}| over the beat's accepted steps, mmHg
    d2: f64,
}

fn beat(ts: &Table, b: usize, tc: f64) -> Beat {
    let col = |k: &str| ts.col(k).unwrap().to_vec();
    let (t, v, p) = (col("time"), col("heart.V_LV"), col("p_LV"));
    let (qm, za, zm) = (
        col("circulation.Q_Mitral"),
        col("circulation.zeta_Aortic"),
        col("circulation.zeta_Mitral"),
    );
    let vla = col("heart.V_LA");
    let t0 = b as f64 * tc;
    let idx: Vec<usize> = (0..t.len())
        .filter(|&i| t[i] >= t0 - 1e-9 && t[i] <= t0 + tc + 1e-9)
        .collect();
    let rel = |i: usize| t[i] - t0;
    let max = |it: &mut dyn Iterator<Item = f64>| it.fold(f64::MIN, f64::max);
    let min = |it: &mut dyn Iterator<Item = f64>| it.fold(f64::MAX, f64::min);
    let iopen = *idx
        .iter()
        .find(|&&i| za[i] > 0.01 && rel(i) > 0.05)
        .expect("the aortic valve opens");
    let filling: Vec<usize> = idx.iter().copied().filter(|&i| i < iopen).collect();
    let ied = *filling
        .iter()
        .max_by(|&&i, &&j| v[i].total_cmp(&v[j]))
        .unwrap();
    let edv = v[ied];
    let esv = min(&mut idx.iter().map(|&i| v[i]));
    let ipk = *idx.iter().max_by(|&&i, &&j| p[i].total_cmp(&p[j])).unwrap();
    let i50 = *idx
        .iter()
        .rfind(|&&i| i >= ipk && t[i] - t[ipk] <= 0.05 + 1e-9)
        .unwrap();
    let iclose = filling
        .iter()
        .copied()
        .rfind(|&i| zm[i] >= 0.01)
        .map_or(idx[0], |i| i + 1);
    let dpdt = |i: usize| (p[i] - p[i - 1]) / (t[i] - t[i - 1]);
    let dpdt_max = idx
        .iter()
        .filter(|&&i| i > idx[0])
        .map(|&i| dpdt(i))
        .fold(f64::MIN, f64::max);
    let mut ion = iopen - 1;
    while ion > idx[0] + 1 && dpdt(ion) >= 0.1 * dpdt_max {
        ion -= 1;
    }
    let d2 = idx
        .iter()
        .filter(|&&i| i > 0 && i + 1 < t.len())
        .map(|&i| (p[i + 1] - 2.0 * p[i] + p[i - 1]).abs())
        .fold(0.0, f64::max);
    Beat {
        edv,
        esv,
        ef: 100.0 * (edv - esv) / edv,
        p_peak: p[ipk],
        p_min: min(&mut idx.iter().map(|&i| p[i])),
        edp: p[ion],
        edp_at_edv: p[ied],
        kick: edv - v[idx[0]],
        a: max(&mut idx.iter().filter(|&&i| rel(i) < 0.25).map(|&i| qm[i])),
        e: max(&mut idx.iter().filter(|&&i| rel(i) >= tc / 2.0).map(|&i| qm[i])),
        mr: edv - v[iopen],
        la_min: min(&mut idx.iter().map(|&i| vla[i])),
        spike: p[ipk] - p[i50],
        ivc: t[iopen] - t[iclose],
        d2,
    }
}

/// Issue 15's physiological targets in one beat (`b` 1-based, for the messages).
fn check_physiology(b: usize, m: &Beat, v0: f64) {
    // no step-to-step oscillation in any beat
    assert!(m.d2 < 5.0, "beat {b}: max |2nd difference| {} mmHg", m.d2);
    assert!(
        v0 < m.esv,
        "beat {b}: stress-free volume {v0} mL not below ESV {}",
        m.esv
    );
    assert!(
        m.p_min >= -5.0,
        "beat {b}: suction {} mmHg deeper than -5",
        m.p_min
    );
    assert!((50.0..=70.0).contains(&m.ef), "beat {b}: EF {} %", m.ef);
    assert!(
        (100.0..=130.0).contains(&m.p_peak),
        "beat {b}: peak p_LV {}",
        m.p_peak
    );
    assert!(
        (5.0..=15.0).contains(&m.edp),
        "beat {b}: EDP {} mmHg",
        m.edp
    );
    assert!(
        m.a > 100.0 && m.e > m.a,
        "beat {b}: E {} / A {} mL/s",
        m.e,
        m.a
    );
    assert!(
        m.kick >= 0.10 * m.edv && m.kick <= 0.20 * m.edv,
        "beat {b}: atrial kick {} mL of EDV {}",
        m.kick,
        m.edv
    );
    // a human LA's minimum volume is 15-30 mL (before the filling calibration the LA was sucked to 5 mL)
    assert!(
        m.la_min >= 20.0,
        "beat {b}: the LA is sucked to {} mL",
        m.la_min
    );
    assert!(
        m.mr < 2.0,
        "beat {b}: {} mL flow back through the closing mitral valve",
        m.mr
    );
    // a normal isovolumic contraction lasts 30-60 ms (238 ms before eq:Sa's kinetics were calibrated)
    assert!(
        (0.02..=0.08).contains(&m.ivc),
        "beat {b}: isovolumic contraction {} ms",
        1e3 * m.ivc
    );
    // the paper's lumped scene falls by 6-7 mmHg by the same measure
    assert!(
        m.spike < 8.0,
        "beat {b}: p_LV falls by {} mmHg within 50 ms of its peak",
        m.spike
    );
}

#[test]
fn coarse_anp_scene_runs_20_physiological_beats_to_its_limit_cycle() {
    const BEATS: usize = 20;
    const TC: f64 = 1.2;
    let v = variant(
        "models/scenes/lv-ellipsoid-coarse-anp.toml",
        "lv-anp-limit-cycle",
        &[
            (
                "path = \"lv-ellipsoid-coarse-anp.toml\"",
                "path = \"@self\"",
            ),
            ("vtu_interval = 0.05", "vtu_interval = 0.0"),
        ],
    );
    assert!(
        !v.scene.scene.run.stop_at_limit_cycle,
        "the scene runs on past its limit cycle"
    );
    let out = out_dir("lv-ellipsoid-coarse-anp-limit-cycle");
    let t0 = std::time::Instant::now();
    let r = run_scene(
        &v,
        &RunOptions {
            out: Some(out.clone()),
            beats: Some(BEATS as u32),
            ..Default::default()
        },
    )
    .expect("run");
    // the oscillation detector (master/src/safeguards.rs) did not stop it
    assert!(r.ok(), "stopped: {:?}", r.stopped);
    eprintln!(
        "coarse ANP: {:.1} s wall, {} steps, {:.4} tries/step, limit cycle declared at the end of beat {:?}",
        t0.elapsed().as_secs_f64(),
        r.steps,
        r.mean_iterations,
        r.limit_cycle_beat
    );
    assert!(
        (r.t_end - BEATS as f64 * TC).abs() < 1e-9,
        "the run ended at {} s, not after {BEATS} beats",
        r.t_end
    );
    let n = r
        .limit_cycle_beat
        .expect("limit cycle declared within 20 beats");
    // declared early enough that its holding is checked over several beats (measured: beat 9)
    assert!(
        n <= BEATS - 5,
        "limit cycle declared only at the end of beat {n}"
    );
    let cp = table(&out.join("coupling.csv"));
    assert!(cp.col("residual_mL").unwrap().iter().all(|&x| x < 1e-7));
    // the heart's tries: 2 per step (measured 2.000-2.002 per beat)
    assert!(
        r.mean_iterations < 2.1,
        "{} tries per step",
        r.mean_iterations
    );
    let ts = table(&out.join("timeseries.csv"));
    // the unloaded (stress-free) cavity volume V0 = the EDPVR at 0 mmHg
    let edpvr = table(&out.join("lv3d").join("edpvr.csv"));
    assert_eq!(edpvr.col("p_mmHg").unwrap()[0], 0.0);
    let v0 = edpvr.col("V_mL").unwrap()[0];
    // SV_diff (LV minus RV stroke volume) of beat b, read at its end t = b TC
    let (time, sv_last) = (
        ts.col("time").unwrap(),
        ts.col("circulation.SV_diff_last_cycle").unwrap(),
    );
    let sv_diff = |b: usize| {
        let i = time
            .iter()
            .position(|&t| (t - b as f64 * TC).abs() < 1e-9)
            .expect("a row at the beat end");
        sv_last[i]
    };
    let beats: Vec<Beat> = (0..BEATS).map(|b| beat(&ts, b, TC)).collect();
    for (i, m) in beats.iter().enumerate() {
        let b = i + 1;
        eprintln!(
            "beat {b}: EDV {:.1} ESV {:.1} (V0 {v0:.1}) EF {:.1} %, p_LV {:.1}..{:.1}, EDP {:.1} (at EDV {:.1}) mmHg, E {:.0} A {:.0} mL/s, \
             kick {:.1} mL ({:.1} % EDV), IVC {:.0} ms, MR {:.2} mL, LA min {:.1} mL, spike {:.1}, max |2nd diff| {:.2} mmHg, SV_diff {:.2} mL",
            m.edv,
            m.esv,
            m.ef,
            m.p_min,
            m.p_peak,
            m.edp,
            m.edp_at_edv,
            m.e,
            m.a,
            m.kick,
            100.0 * m.kick / m.edv,
            1e3 * m.ivc,
            m.mr,
            m.la_min,
            m.spike,
            m.d2,
            sv_diff(b)
        );
        check_physiology(b, m, v0);
    }
    // the criterion behind the declaration: |SV_diff| < 1 mL at the two beat ends up to beat n
    for b in [n - 1, n] {
        assert!(
            sv_diff(b).abs() < 1.0,
            "limit cycle declared at the end of beat {n}, but SV_diff {} mL at the end of beat {b}",
            sv_diff(b)
        );
    }
    // ... and it holds after it: every later beat within 1 mL, the beats repeating, the second
    // difference not growing (a period-2 mode would grow it beat by beat)
    let lc = &beats[n - 1];
    for (i, m) in beats.iter().enumerate().skip(n) {
        let b = i + 1;
        assert!(
            sv_diff(b).abs() < 1.0,
            "beat {b}, after the limit cycle of beat {n}: SV_diff {} mL",
            sv_diff(b)
        );
        // beat to beat within 0.5 mL, and within 2 mL (1.5 % of EDV) of the declared beat
        let pre = &beats[i - 1];
        assert!(
            (m.edv - pre.edv).abs() < 0.5 && (m.esv - pre.esv).abs() < 0.5,
            "beat {b}: EDV {} ESV {} mL, beat {} {} {}",
            m.edv,
            m.esv,
            b - 1,
            pre.edv,
            pre.esv
        );
        assert!(
            (m.edv - lc.edv).abs() < 2.0 && (m.esv - lc.esv).abs() < 2.0,
            "beat {b}: EDV {} ESV {} mL, at the limit cycle (beat {n}) {} {}",
            m.edv,
            m.esv,
            lc.edv,
            lc.esv
        );
        assert!(
            m.d2 <= 1.5 * lc.d2 + 0.1,
            "beat {b}: max |2nd difference| {} mmHg grew from {} at the limit cycle",
            m.d2,
            lc.d2
        );
    }
}

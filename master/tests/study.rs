//! `cosim study` through local processes (issue 13): the two-case smoke study on the lumped heart
//! writes the summary's columns with numbers checked against the runs' own time series and a
//! direct `cosim run` of the base scene; a resumed study recomputes nothing; a case without its
//! completion marker (killed) is rerun alone; bad study files stop before any run.
mod study_common;
use study_common::*;

const SMOKE: &str = "models/studies/smoke-lumped.toml";

/// LA atrial-systole EF and LV EDV of the last beat, straight from a timeseries.csv (the
/// definition of master/src/report.rs, written out again here): EF_A = (V(t_s) - min V) / V(t_s)
/// over [t_s, t_s + T/3], t_s the beat start; EDV = max V_LV over the beat.
fn la_ef_lv_edv(run: &std::path::Path, t0: f64, period: f64) -> (f64, f64) {
    let t = std::fs::read_to_string(run.join("timeseries.csv")).unwrap();
    let mut lines = t.lines();
    let h: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| h.iter().position(|x| *x == n).unwrap();
    let (it, ila, ilv) = (col("time"), col("heart.V_LA"), col("heart.V_LV"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    let beat: Vec<&Vec<f64>> = rows
        .iter()
        .filter(|r| r[it] >= t0 - 1e-9 && r[it] <= t0 + period + 1e-9)
        .collect();
    let v0 = beat[0][ila];
    let vmin = beat
        .iter()
        .filter(|r| r[it] <= t0 + period / 3.0 + 1e-9)
        .map(|r| r[ila])
        .fold(f64::MAX, f64::min);
    let edv = beat.iter().map(|r| r[ilv]).fold(f64::MIN, f64::max);
    (100.0 * (v0 - vmin) / v0, edv)
}

#[test]
fn smoke_study_summary_and_resume() {
    let dir = tmp("smoke");
    let out = dir.join("study");
    let o = study(SMOKE, &out, &["--jobs", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("2 case(s) run, 0 already finished, 0 failed"),
        "{}",
        text(&o)
    );

    let (header, rows) = summary(&out);
    assert_eq!(header, master::study::COLUMNS);
    for must in [
        "case",
        "LA_SV_mL",
        "LA_EF_pct",
        "dEF_pp",
        "AT_pct",
        "IT_pct",
        "LV_EDV_mL",
        "LV_ESV_mL",
        "LV_SV_mL",
        "LV_p_peak_mmHg",
        "RA_dV_vs_control_mL",
        "AVPD_mitral_atrial_mm",
        "beats_to_limit_cycle",
        "wall_s",
        "paper_LA_EF_pct",
    ] {
        assert!(header.iter().any(|h| h == must), "column {must}");
    }
    assert_eq!(rows.len(), 2);
    let (ctrl, weak) = (&rows[0], &rows[1]);
    assert_eq!(
        (ctrl["case"].as_str(), weak["case"].as_str()),
        ("Control", "weak-LA")
    );
    assert!(rows.iter().all(|r| r["status"] == "ok"));

    // weak-LA starts from the Control's final state (start_from): its beat is [1.2, 2.4] s,
    // started with `cosim run --from`, its first row the Control's last.
    let weak_done = std::fs::read_to_string(out.join("cases/weak-LA/done.toml")).unwrap();
    assert!(weak_done.contains("\"--from\""), "{weak_done}");
    let last_row = |p: &std::path::Path| {
        let t = std::fs::read_to_string(p.join("timeseries.csv")).unwrap();
        t.lines().last().unwrap().to_string()
    };
    let first_row = |p: &std::path::Path| {
        let t = std::fs::read_to_string(p.join("timeseries.csv")).unwrap();
        t.lines().nth(1).unwrap().to_string()
    };
    assert_eq!(
        first_row(&out.join("cases/weak-LA/run")),
        last_row(&out.join("cases/Control/run")),
        "weak-LA starts where the Control ended"
    );

    // Numbers against the time series, recomputed here.
    for r in &rows {
        let run = out.join("cases").join(&r["case"]).join("run");
        let t0 = if r["case"] == "weak-LA" { 1.2 } else { 0.0 };
        let (ef, edv) = la_ef_lv_edv(&run, t0, 1.2);
        assert!(
            (num(r, "LA_EF_pct") - ef).abs() < 1e-3,
            "{}: LA EF",
            r["case"]
        );
        assert!(
            (num(r, "LV_EDV_mL") - edv).abs() < 1e-3,
            "{}: LV EDV",
            r["case"]
        );
        let sv = num(r, "LV_EDV_mL") - num(r, "LV_ESV_mL");
        assert!((num(r, "LV_SV_mL") - sv).abs() < 1e-3);
        assert!(num(r, "beats") == 1.0 && num(r, "wall_s") > 0.0);
    }
    // Delta EF against the control, paper's sign: a weaker LA ejects less (positive loss).
    assert_eq!(num(ctrl, "dEF_pp"), 0.0);
    let d = num(ctrl, "LA_EF_pct") - num(weak, "LA_EF_pct");
    assert!(
        (num(weak, "dEF_pp") - d).abs() < 1e-3 && d > 5.0,
        "Delta EF {d}"
    );
    // The lumped heart has no lesions (its AT_pct/IT_pct outputs are 0) and no AVPD: the AVPD
    // and x_diff columns stay empty.
    for k in ["AT_pct", "IT_pct"] {
        assert!(rows.iter().all(|r| num(r, k) == 0.0), "{k} should be 0");
    }
    for k in ["AVPD_mitral_atrial_mm", "xdiff_p_LA_max"] {
        assert!(rows.iter().all(|r| r[k].is_empty()), "{k} should be empty");
    }
    // Paper beside ours: the Control row carries tab:LASystole's Control.
    assert_eq!(ctrl["paper_case"], "Control");
    assert_eq!(num(ctrl, "paper_LA_EF_pct"), 31.53);
    assert!(weak["paper_case"].is_empty());
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        md.contains("| Control | ok |") && md.contains("/ 31.53"),
        "{md}"
    );
    // fig:LASystole and fig:chambers from the traces; no AVPD and no EDPVR in a lumped heart.
    for (png, there) in [
        ("la_systole.png", true),
        ("chambers.png", true),
        ("avpd.png", false),
        ("edpvr.png", false),
        ("correlation.png", false),
    ] {
        assert_eq!(out.join(png).exists(), there, "{png}");
        assert_eq!(
            md.contains(&format!("({png})")),
            there,
            "{png} in summary.md"
        );
    }

    // The Control case is the base scene unchanged: the same numbers as a direct cosim run.
    let direct = dir.join("direct");
    let o = cosim(&[
        "run",
        "models/scenes/lumped.toml",
        "--beats",
        "1",
        "--out",
        direct.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let (ef, edv) = la_ef_lv_edv(&direct, 0.0, 1.2);
    assert!((num(ctrl, "LA_EF_pct") - ef).abs() < 1e-3);
    assert!((num(ctrl, "LV_EDV_mL") - edv).abs() < 1e-3);

    // Resumed: nothing recomputed, no case file rewritten.
    let cases = out.join("cases");
    let before = mtimes(&cases);
    let o = study(SMOKE, &out, &["--resume"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("0 case(s) run, 2 already finished"),
        "{}",
        text(&o)
    );
    assert_eq!(mtimes(&cases), before, "a resumed study rewrote case files");
    let (_, again) = summary(&out);
    assert_eq!(again, rows);

    // Without --resume an existing study folder is refused.
    let o = study(SMOKE, &out, &[]);
    assert!(
        !o.status.success() && text(&o).contains("--resume"),
        "{}",
        text(&o)
    );

    // A case without its marker (killed before it finished) is rerun, and only it.
    std::fs::remove_file(cases.join("weak-LA").join("done.toml")).unwrap();
    let ctrl_files = mtimes(&cases.join("Control"));
    let o = study(SMOKE, &out, &["--resume"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("1 case(s) run, 1 already finished"),
        "{}",
        text(&o)
    );
    assert_eq!(mtimes(&cases.join("Control")), ctrl_files);
    assert!(cases.join("weak-LA").join("done.toml").exists());
}

#[test]
fn bad_studies_fail_before_any_run() {
    let dir = tmp("bad");
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "unknown-scene-key",
            "base = \"@BASE\"\n[[case]]\nname = \"A\"\nscene = { \"heart.LA.E_akt\" = 0.1 }\n",
            &[
                "case[0].scene.heart.LA.E_akt",
                "no key heart.LA.E_akt",
                "E_act",
            ],
        ),
        (
            "unknown-fmu-parameter",
            "base = \"@BASE\"\n[[case]]\nname = \"A\"\nset = { \"heart.E_akt_LA\" = 0.1 }\n",
            &[
                "case[0].set.heart.E_akt_LA",
                "no variable \"E_akt_LA\"",
                "E_act_LA",
            ],
        ),
        (
            "unknown-fmu",
            "base = \"@BASE\"\n[common]\nset = { \"hart.t_cycle\" = 1.2 }\n[[case]]\nname = \"A\"\n",
            &[
                "common.set.hart.t_cycle",
                "not an FMU",
                "heart, circulation",
            ],
        ),
        (
            "wrong-type",
            "base = \"@BASE\"\n[[case]]\nname = \"A\"\nscene = { \"run.beats\" = \"two\" }\n",
            &["case[0].scene.run.beats", "an integer", "a string"],
        ),
        (
            "out-of-range",
            "base = \"@BASE\"\n[[case]]\nname = \"A\"\nset = { \"heart.t_cycle\" = -1.0 }\n",
            &["case[0].set.heart.t_cycle", "outside the allowed range"],
        ),
        (
            "scene-check",
            "base = \"@BASE\"\n[[case]]\nname = \"A\"\nscene = { \"run.step\" = 5.0 }\n",
            &["case[0]", "run.step", "(0, 1]"],
        ),
        (
            "duplicate",
            "base = \"@BASE\"\n[[case]]\nname = \"A\"\n[[case]]\nname = \"A\"\n",
            &["case[1].name", "\"A\" is used by two cases"],
        ),
        (
            "missing-base",
            "base = \"no-such-scene.toml\"\n[[case]]\nname = \"A\"\n",
            &[
                "missing-base.toml",
                "key `base`",
                "no-such-scene.toml",
                "does not exist",
            ],
        ),
        (
            "unknown-study-key",
            "base = \"@BASE\"\njobs = 3\n[[case]]\nname = \"A\"\n",
            &["unknown-study-key.toml", "unknown field `jobs`"],
        ),
        (
            "bad-start-from",
            "base = \"@BASE\"\n[[case]]\nname = \"A\"\nstart_from = \"B\"\n[[case]]\nname = \"B\"\n",
            &["case[0].start_from", "\"B\" is not a case listed before"],
        ),
        (
            "bad-control",
            "base = \"@BASE\"\n[report]\ncontrol = \"Ctrl\"\n[[case]]\nname = \"A\"\n",
            &["report.control", "\"Ctrl\" is not a case"],
        ),
        (
            "bad-name",
            "base = \"@BASE\"\n[[case]]\nname = \"a/b\"\n",
            &["case[0].name", "letters, digits"],
        ),
        (
            "bad-paper-row",
            "base = \"@BASE\"\n[[case]]\nname = \"A\"\npaper = \"PVI+XL\"\n",
            &["case[0].paper", "not a row of tab:LASystole"],
        ),
        (
            "bad-strain-case",
            "base = \"@BASE\"\n[report]\nstrain_cases = [\"A\", \"PVI\"]\n[[case]]\nname = \"A\"\n",
            &["report.strain_cases[1]", "\"PVI\" is not a case"],
        ),
        (
            "three-strain-cases",
            "base = \"@BASE\"\n[report]\nstrain_cases = [\"A\", \"A\", \"A\"]\n[[case]]\nname = \"A\"\n",
            &["report.strain_cases", "two cases are compared, got 3"],
        ),
        (
            "bad-strain-time",
            "base = \"@BASE\"\n[report]\nstrain_time = -0.1\n[[case]]\nname = \"A\"\n",
            &["report.strain_time", ">= 0 s"],
        ),
    ];
    for (name, body, needles) in cases {
        let f = study_file(&dir, name, body);
        let out = dir.join(format!("{name}-out"));
        let o = study_loud(&f, &out, &[]);
        let t = text(&o);
        assert_eq!(o.status.code(), Some(1), "{name}: {t}");
        assert!(
            t.contains(&format!("{name}.toml")),
            "{name}: names the file: {t}"
        );
        for n in *needles {
            assert!(t.contains(n), "{name}: {t:?} should contain {n:?}");
        }
        assert!(!out.exists(), "{name}: a run started");
    }
}

/// A case whose inputs changed since it ran is recomputed on --resume (never a stale result).
#[test]
fn changed_case_is_recomputed() {
    let dir = tmp("changed");
    let out = dir.join("out");
    let body = "base = \"@BASE\"\n[common]\nscene = { \"run.beats\" = 1 }\n[[case]]\nname = \"A\"\n[[case]]\nname = \"B\"\nscene = { \"heart.LA.E_act\" = 0.10 }\n";
    let f = study_file(&dir, "s", body);
    let o = study(&f, &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let a_files = mtimes(&out.join("cases/A"));
    study_file(&dir, "s", &body.replace("0.10", "0.09"));
    let o = study(&f, &out, &["--resume"]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(
        t.contains("case B: its inputs changed") && t.contains("1 case(s) run, 1 already finished"),
        "{t}"
    );
    assert_eq!(mtimes(&out.join("cases/A")), a_files);
    let scene = std::fs::read_to_string(out.join("cases/B/scene.toml")).unwrap();
    assert!(scene.contains("E_act = 0.09"), "{scene}");
}

/// AT and IT reported by a case's results (`lesions.toml`) enter the summary and the Delta EF
/// regression; R^2 is checked against Pearson's r^2 computed here from the summary's columns.
#[test]
fn regression_uses_reported_lesion_statistics() {
    let dir = tmp("regression");
    let out = dir.join("out");
    let mut body = String::from(
        "base = \"@BASE\"\n[common]\nscene = { \"run.beats\" = 1 }\n[report]\ncontrol = \"C\"\n[[case]]\nname = \"C\"\n",
    );
    let cases = [
        ("L1", 0.10, 5.0, 9.0),
        ("L2", 0.08, 7.0, 16.0),
        ("L3", 0.06, 11.0, 22.0),
    ];
    for (n, e, _, _) in cases {
        body += &format!("[[case]]\nname = \"{n}\"\nscene = {{ \"heart.LA.E_act\" = {e} }}\n");
    }
    let f = study_file(&dir, "reg", &body);
    let o = study(&f, &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("on IT: not available"), "{md}");
    for (n, _, at, it) in cases {
        std::fs::write(
            out.join("cases").join(n).join("run/lesions.toml"),
            format!("AT_pct = {at}\nIT_pct = {it}\n"),
        )
        .unwrap();
    }
    let o = study(&f, &out, &["--resume"]);
    assert!(
        o.status.success() && text(&o).contains("0 case(s) run"),
        "{}",
        text(&o)
    );
    let (_, rows) = summary(&out);
    let pts: Vec<(f64, f64, f64)> = rows[1..]
        .iter()
        .map(|r| (num(r, "AT_pct"), num(r, "IT_pct"), num(r, "dEF_pp")))
        .collect();
    assert_eq!(pts[2].0, 11.0);
    assert!(
        pts.iter().all(|p| p.2 > 0.0),
        "weaker LA, positive Delta EF: {pts:?}"
    );
    let pearson2 = |x: &[f64], y: &[f64]| {
        let n = x.len() as f64;
        let (sx, sy) = (x.iter().sum::<f64>(), y.iter().sum::<f64>());
        let sxy: f64 = x.iter().zip(y).map(|(a, b)| a * b).sum();
        let (sxx, syy) = (
            x.iter().map(|a| a * a).sum::<f64>(),
            y.iter().map(|b| b * b).sum::<f64>(),
        );
        let r = (n * sxy - sx * sy) / ((n * sxx - sx * sx).sqrt() * (n * syy - sy * sy).sqrt());
        r * r
    };
    let y: Vec<f64> = pts.iter().map(|p| p.2).collect();
    let it: Vec<f64> = pts.iter().map(|p| p.1).collect();
    let at: Vec<f64> = pts.iter().map(|p| p.0).collect();
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    for (name, x, paper) in [("IT", &it, "0.95"), ("AT", &at, "0.70")] {
        let want = format!(
            "R^2 = {:.3} over 3 cases (paper: R^2 = {paper})",
            pearson2(x, &y)
        );
        assert!(
            md.contains(&want) && md.contains(&format!(" {name}: R^2")),
            "{want} in {md}"
        );
    }
    assert!(out.join("correlation.png").metadata().unwrap().len() > 1000);
}

/// The paper's study files check on the four-chamber scenes (ablation.toml on the default mesh,
/// ablation-coarse.toml with the same cases and report on the coarse one), and so do the
/// work-precision and four-chamber smoke studies.
#[test]
fn ablation_study_file_checks() {
    for (f, n) in [
        ("ablation.toml", "25 case(s)"),
        ("ablation-coarse.toml", "25 case(s)"),
        ("ablation-work-precision.toml", "4 case(s)"),
        ("ablation-work-precision-coarse.toml", "4 case(s)"),
        ("smoke-four-chamber-coarse.toml", "2 case(s)"),
    ] {
        let o = cosim(&["study", &format!("models/studies/{f}"), "--check"]);
        let t = text(&o);
        assert!(o.status.success() && t.contains(n), "{f}: {t}");
        if f.starts_with("ablation.") || f.starts_with("ablation-coarse") {
            assert!(t.contains("PVI+AL+BL-scar-mu1-alpha1-aniso"), "{t}");
        }
    }
    let read = |f: &str| -> toml::Table {
        toml::from_str(&std::fs::read_to_string(root().join("models/studies").join(f)).unwrap())
            .unwrap()
    };
    let (a, c) = (read("ablation.toml"), read("ablation-coarse.toml"));
    assert_eq!(a["case"], c["case"], "ablation-coarse.toml's cases differ");
    assert_eq!(a["report"], c["report"]);
    assert_eq!(a["common"], c["common"]);
    assert!(
        c["base"]
            .as_str()
            .unwrap()
            .ends_with("four-chamber-coarse.toml")
    );
    // The file itself: tab:LASystole's ten cases (lesion sets spelled as the case names), nine
    // of them in the regression, 9 scar-sensitivity and 6 reduced-conductivity runs.
    let t: toml::Table = toml::from_str(
        &std::fs::read_to_string(root().join("models/studies/ablation.toml")).unwrap(),
    )
    .unwrap();
    let cases = t["case"].as_array().unwrap();
    assert_eq!(cases.len(), 25);
    let lesions = |c: &toml::Value| {
        c.get("scene")
            .and_then(|s| s.get("heart.lesions"))
            .and_then(|v| v.as_str())
            .unwrap_or("Control")
            .to_string()
    };
    for row in master::study::PAPER_LA_SYSTOLE {
        let c = cases
            .iter()
            .find(|c| c["name"].as_str() == Some(row.0))
            .unwrap_or_else(|| panic!("case {}", row.0));
        assert_eq!(lesions(c), row.0);
    }
    let reg = t["report"]["regression"].as_array().unwrap();
    assert_eq!(reg.len(), 9);
    assert!(!reg.iter().any(|r| r.as_str() == Some("Control")));
    let xd = t["report"]["xdiff_cases"].as_array().unwrap();
    assert_eq!(xd.len(), 9);
    let cond = cases
        .iter()
        .filter(|c| {
            c.get("scene")
                .and_then(|s| s.get("heart.atria.conductivity_factor"))
                .is_some()
        })
        .count();
    assert_eq!(cond, 6);
    let o = cosim(&[
        "study",
        SMOKE,
        "--check",
        "--out",
        tmp("check").to_str().unwrap(),
    ]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(
        t.contains("2 case(s)")
            && t.contains(
                "weak-LA (to run, 1.000 beats, from Control): run.beats = 1, heart.LA.E_act = 0.06"
            ),
        "{t}"
    );
}

/// A second driver on a running study is refused; a study killed while a case runs takes the case
/// down with it (no orphan writes on), leaves no marker, and a resumed study (taking over the
/// dead driver's lock) reruns that case to the end.
#[test]
fn killed_study_leaves_no_marker_and_resumes() {
    fmus();
    let dir = tmp("killed");
    let out = dir.join("out");
    let f = study_file(
        &dir,
        "long",
        "base = \"@BASE\"\n[common]\nscene = { \"run.beats\" = 15 }\n[[case]]\nname = \"A\"\n",
    );
    let mut driver = spawn_study(&f, &out, &[], false);
    let ts = out.join("cases/A/run/timeseries.csv");
    let run = out.join("cases/A/run");
    let t0 = std::time::Instant::now();
    // killed after the case saved its state at the end of beat 2 or later
    while master::checkpoint::Checkpoint::read(&run).map_or(true, |c| c.master.k < 2400) {
        assert!(t0.elapsed().as_secs() < 120, "the case did not start");
        assert!(
            driver.try_wait().unwrap().is_none(),
            "the study ended before it was killed"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // One driver per study folder.
    let o = study_loud(&f, &out, &["--resume"]);
    assert!(
        !o.status.success() && text(&o).contains("another cosim study (pid"),
        "{}",
        text(&o)
    );
    driver.kill().unwrap(); // SIGKILL: no handler runs in the study
    driver.wait().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(500));
    let len = std::fs::metadata(&ts).unwrap().len();
    std::thread::sleep(std::time::Duration::from_millis(2000));
    assert_eq!(
        std::fs::metadata(&ts).unwrap().len(),
        len,
        "the case kept running"
    );
    assert!(!out.join("cases/A/done.toml").exists());
    let o = study(&f, &out, &["--resume"]);
    assert!(
        o.status.success()
            && text(&o).contains("case A: unfinished; continuing from its checkpoint")
            && text(&o).contains("1 case(s) run, 0 already finished"),
        "{}",
        text(&o)
    );
    let (_, rows) = summary(&out);
    assert_eq!(
        (rows[0]["status"].as_str(), num(&rows[0], "beats")),
        ("ok", 15.0)
    );
    // continued, not restarted: the run says where it resumed, and its rows are those of an
    // uninterrupted run (one per step, times strictly increasing)
    let meta = std::fs::read_to_string(run.join("meta.toml")).unwrap();
    assert!(meta.contains("resumed at t = "), "{meta}");
    let done = std::fs::read_to_string(out.join("cases/A/done.toml")).unwrap();
    assert!(done.contains("\"--resume\""), "{done}");
    let t: Vec<f64> = std::fs::read_to_string(&ts)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(t.len(), 15 * 1200 + 1);
    assert!(t.windows(2).all(|w| w[1] > w[0]));
}

/// A case whose run exits 2 (a diagnosed stop: the coupling, or its oscillation detector) is
/// failed, not finished: the study exits 2, the summary says "stopped", and `--resume` reruns it.
#[test]
fn stopped_case_is_failed_and_rerun() {
    fmus();
    let dir = tmp("stopped");
    let out = dir.join("out");
    // a base scene whose coupling cannot converge: one try per step, no halving
    let src = root().join("models/scenes/lumped.toml");
    let base = src.with_file_name(".test-study-stops.toml");
    let text0 = std::fs::read_to_string(&src).unwrap();
    std::fs::write(
        &base,
        text0.replacen(
            "predictor = \"quadratic\"",
            "predictor = \"quadratic\"\nmax_iterations = 1\nmax_halvings = 0",
            1,
        ),
    )
    .unwrap();
    let f = dir.join("stops.toml");
    std::fs::write(
        &f,
        format!(
            "base = {:?}\n[common]\nscene = {{ \"run.beats\" = 1 }}\n[[case]]\nname = \"A\"\n",
            base.to_string_lossy()
        ),
    )
    .unwrap();
    let o = study(&f, &out, &[]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    assert!(
        t.contains("case A: stopped") && t.contains("1 failed"),
        "{t}"
    );
    let (_, rows) = summary(&out);
    assert_eq!(rows[0]["status"], "stopped");
    let o = study(&f, &out, &["--resume"]);
    let _ = std::fs::remove_file(&base);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    assert!(
        t.contains("case A: stopped when it last ran (failed); rerunning")
            && t.contains("1 case(s) run, 0 already finished, 1 failed"),
        "{t}"
    );
}

/// A case ended by a signal (someone stopping the study) makes the study start nothing more.
#[test]
fn signalled_case_stops_the_study() {
    fmus();
    let dir = tmp("signalled");
    let out = dir.join("out");
    let f = study_file(
        &dir,
        "three",
        "base = \"@BASE\"\n[common]\nscene = { \"run.beats\" = 15 }\n[[case]]\nname = \"A\"\n[[case]]\nname = \"B\"\n[[case]]\nname = \"C\"\n",
    );
    let driver = spawn_study(&f, &out, &["--jobs", "1"], true);
    let pid = out.join("cases/A/pid");
    let t0 = std::time::Instant::now();
    while !pid.exists() || !out.join("cases/A/run/timeseries.csv").exists() {
        assert!(t0.elapsed().as_secs() < 120, "case A did not start");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let p = std::fs::read_to_string(&pid).unwrap();
    let st = std::process::Command::new("kill")
        .args(["-TERM", p.trim()])
        .status()
        .unwrap();
    assert!(st.success());
    let o = driver.wait_with_output().unwrap();
    let t = text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    assert!(
        t.contains("case A: interrupted") && t.contains("not starting the 2 remaining case(s)"),
        "{t}"
    );
    assert!(
        t.contains("0 case(s) run, 0 already finished, 1 failed"),
        "{t}"
    );
    assert!(!out.join("cases/A/done.toml").exists() && !out.join("cases/B").exists());
    let (_, rows) = summary(&out);
    let status: Vec<&str> = rows.iter().map(|r| r["status"].as_str()).collect();
    assert_eq!(status, ["unfinished", "not run", "not run"]);
}

/// fig:scarSens: x_diff = (x - x_ref) / (max x_ref - min x_ref) of LA pressure and volume over
/// the last beat, against the reference case: the summary's max |x_diff| recomputed here from
/// both runs' time series (same steps, so no interpolation), and the plot in summary.md.
#[test]
fn xdiff_table_and_plot() {
    let dir = tmp("xdiff");
    let out = dir.join("out");
    let body = "base = \"@BASE\"\n[common]\nscene = { \"run.beats\" = 1 }\n[report]\nxdiff_reference = \"R\"\nxdiff_cases = [\"S\"]\n[[case]]\nname = \"R\"\n[[case]]\nname = \"S\"\nscene = { \"heart.LA.E_pass\" = 0.3 }\n";
    let f = study_file(&dir, "x", body);
    let o = study(&f, &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let cols = |case: &str| {
        let t = std::fs::read_to_string(out.join("cases").join(case).join("run/timeseries.csv"))
            .unwrap();
        let mut lines = t.lines();
        let h: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
        let rows: Vec<Vec<f64>> = lines
            .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
            .collect();
        move |c: &str| -> Vec<f64> {
            let i = h.iter().position(|x| x == c).unwrap();
            rows.iter().map(|r| r[i]).collect()
        }
    };
    let (r, s) = (cols("R"), cols("S"));
    let xd = |c: &str| {
        let (x, y) = (s(c), r(c));
        let ptp =
            y.iter().copied().fold(f64::MIN, f64::max) - y.iter().copied().fold(f64::MAX, f64::min);
        x.iter()
            .zip(&y)
            .map(|(a, b)| ((a - b) / ptp).abs())
            .fold(0.0, f64::max)
    };
    let (_, rows) = summary(&out);
    let srow = rows.iter().find(|r| r["case"] == "S").unwrap();
    for (k, c) in [("xdiff_p_LA_max", "p_LA"), ("xdiff_V_LA_max", "heart.V_LA")] {
        let want = xd(c);
        eprintln!("{k}: {} (recomputed {want})", srow[k]);
        assert!(want > 0.01, "{k}: the stiffer LA changes {c}");
        // summary.csv carries 4 decimals
        assert!((num(srow, k) - want).abs() <= 5e-5, "{k}");
    }
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("(scar_sensitivity.png)"), "{md}");
    assert!(out.join("scar_sensitivity.png").metadata().unwrap().len() > 1000);
}

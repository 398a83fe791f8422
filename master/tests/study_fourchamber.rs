//! `cosim study` on the four-chamber heart (issue 13 on issue 12's scene): the paper's lesion
//! cases start from the Control's saved state, and a killed four-chamber case continues from its
//! checkpoint. A study of the coarse four-chamber scene (models/scenes/four-chamber-coarse.toml,
//! unloading off, "short beats" of two 2 ms steps: `run.cycle_length` = 4 ms is the master's beat
//! only, the heart and the circulation keep their 1.2 s cycle; VTU frames every 2 ms):
//!
//! * `Control` (2 short beats), killed with its driver after its first beat's checkpoint and
//!   resumed; `Control-uninterrupted` (the same inputs, never killed) is its reference;
//! * `PVI+AL+BL`, `PVI+AL+BL-scar-mu1-alpha1-aniso` and `Control-continued`, each one short beat
//!   from the Control's final state (t = 8 ms).
//!
//! Checked: the resumed Control keeps its rows before the kill and agrees with the uninterrupted
//! one to the coupling tolerances; the three started cases begin at the Control's last row and
//! state (the same displacement in their frames at t = 8 ms), then carry their own case: the
//! lesion activation (AT, IT of anatomy::case_activation for PVI+AL+BL, 0 for the Control) and the
//! scar material (on the lesion tets, S_ff with the paper's scar differs from the healthy
//! tissue's at the same strain, and with scar factors 1, 1, anisotropic it equals it); the
//! summary has issue 13's columns; a resumed finished study recomputes nothing.
mod study_common;
use study_common::*;

use master::fields::{VtuData, read_vtu};
use std::path::{Path, PathBuf};

fn write_study(dir: &Path) -> PathBuf {
    let base = root().join("models/scenes/four-chamber-coarse.toml");
    let f = dir.join("fourchamber.toml");
    std::fs::write(
        &f,
        format!(
            r#"description = "four-chamber start_from and resume: short beats of two 2 ms steps"
base = {:?}
output = "study"
[common]
scene = {{ "run.cycle_length" = 0.004, "run.beats" = 1, "heart.solid.unloading" = false, "heart.solid.vtu_interval" = 0.002 }}
[report]
control = "Control"
strain_cases = ["Control", "PVI+AL+BL"]
[[case]]
name = "Control"
scene = {{ "run.beats" = 2 }}
[[case]]
name = "Control-uninterrupted"
paper = ""
scene = {{ "run.beats" = 2 }}
[[case]]
name = "PVI+AL+BL"
start_from = "Control"
scene = {{ "heart.lesions" = "PVI+AL+BL" }}
[[case]]
name = "PVI+AL+BL-scar-mu1-alpha1-aniso"
start_from = "Control"
paper = ""
scene = {{ "heart.lesions" = "PVI+AL+BL", "heart.scar.mu_factor" = 1.0, "heart.scar.alpha_factor" = 1.0, "heart.scar.anisotropic" = true }}
[[case]]
name = "Control-continued"
start_from = "Control"
paper = ""
"#,
            base.display().to_string()
        ),
    )
    .unwrap();
    f
}

/// A results table (timeseries.csv) as its header and rows.
struct Table {
    head: Vec<String>,
    rows: Vec<Vec<f64>>,
}

impl Table {
    fn read(p: &Path) -> Table {
        let t = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let mut l = t.lines();
        let head = l.next().unwrap().split(',').map(String::from).collect();
        let rows = l
            .map(|r| {
                r.split(',')
                    .map(|x| x.parse().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect();
        Table { head, rows }
    }
    fn col(&self, k: &str) -> Vec<f64> {
        let i = self
            .head
            .iter()
            .position(|h| h == k)
            .unwrap_or_else(|| panic!("no column {k}"));
        self.rows.iter().map(|r| r[i]).collect()
    }
}

const VOLUMES: [&str; 4] = ["heart.V_LV", "heart.V_RV", "heart.V_LA", "heart.V_RA"];
/// the coupled pressures (mmHg)
const PRESSURES: [&str; 4] = ["p_LV", "p_RV", "p_LA", "p_RA"];

fn run_of(out: &Path, case: &str) -> PathBuf {
    out.join("cases").join(case).join("run")
}

/// The frame of a case at time t (heart.pvd of its run's fourchamber/ folder).
fn frame(out: &Path, case: &str, t: f64) -> VtuData {
    let d = run_of(out, case).join("fourchamber");
    let pvd = std::fs::read_to_string(d.join("heart.pvd")).expect("heart.pvd");
    let f = pvd
        .lines()
        .find_map(|l| {
            let ts: f64 = l
                .split("timestep=\"")
                .nth(1)?
                .split('"')
                .next()?
                .parse()
                .ok()?;
            let f = l.split("file=\"").nth(1)?.split('"').next()?;
            ((ts - t).abs() < 1e-9).then(|| f.to_string())
        })
        .unwrap_or_else(|| panic!("{case}: no frame at t = {t} s in {pvd}"));
    read_vtu(&d.join(f)).unwrap()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn four_chamber_cases_start_from_the_controls_state_and_resume() {
    let dir = tmp("fourchamber");
    let f = write_study(&dir);
    let out = dir.join("study");
    let t0 = std::time::Instant::now();
    // 1. The Control is killed (with its driver, SIGKILL) once it saved its state at the end of
    //    its first short beat (t = 4 ms).
    let mut driver = spawn_study(&f, &out, &["--jobs", "1"], false);
    let control = run_of(&out, "Control");
    while master::checkpoint::Checkpoint::read(&control).map_or(true, |c| c.master.k < 2) {
        assert!(
            t0.elapsed().as_secs() < 600,
            "the Control did not reach 4 ms"
        );
        assert!(
            driver.try_wait().unwrap().is_none(),
            "the study ended before it was killed"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let pid = std::fs::read_to_string(out.join("cases/Control/pid")).unwrap();
    let pid = pid.trim().to_string();
    driver.kill().unwrap();
    driver.wait().unwrap();
    // The case got SIGTERM from its dying driver and finishes its current step (tens of
    // seconds here): the resumed study below waits for it (study::wait_for_previous_run).
    let alive = || Path::new(&format!("/proc/{pid}")).exists();
    let orphan = alive();
    let ck = master::checkpoint::Checkpoint::read(&control).unwrap();
    assert!(
        !ck.master.complete && ck.master.k >= 2,
        "killed after step {} (complete: {})",
        ck.master.k,
        ck.master.complete
    );
    let before = Table::read(&control.join("timeseries.csv"));
    assert!(before.rows.len() > ck.master.k);
    eprintln!(
        "killed at step {} (t = {} s) after {:.1} s",
        ck.master.k,
        ck.master.t,
        t0.elapsed().as_secs_f64()
    );

    // 2. Resumed: the Control continues from its checkpoint, the others run.
    let t1 = std::time::Instant::now();
    let o = study(&f, &out, &["--resume", "--jobs", "2"]);
    eprintln!(
        "resumed study: {:.1} s (the killed case was {} when it started)",
        t1.elapsed().as_secs_f64(),
        if orphan { "still running" } else { "gone" }
    );
    let waited = text(&o).contains(&format!(
        "case Control: its previous run (pid {pid}) is still finishing its step; waiting for it"
    ));
    assert!(!alive(), "the killed case outlived the resumed study");
    // the killed case's unpacked FMUs, if it left any
    for e in std::fs::read_dir("/tmp").unwrap().flatten() {
        if e.file_name()
            .to_string_lossy()
            .starts_with(&format!("cosim-{pid}-"))
        {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
    assert!(
        o.status.success()
            && text(&o).contains("case Control: unfinished; continuing from its checkpoint"),
        "{}",
        text(&o)
    );
    let meta = std::fs::read_to_string(control.join("meta.toml")).unwrap();
    let resumed_at: f64 = meta
        .split("resumed at t = ")
        .nth(1)
        .and_then(|r| r.split(|c: char| !(c.is_ascii_digit() || c == '.')).next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("{meta}"));
    eprintln!(
        "the study waited for the killed case: {waited}; the Control resumed at t = {resumed_at} s"
    );
    assert!(resumed_at >= ck.master.t - 1e-12);
    let c = Table::read(&control.join("timeseries.csv"));
    let u = Table::read(&run_of(&out, "Control-uninterrupted").join("timeseries.csv"));
    let t = c.col("time");
    assert_eq!(t.len(), 5, "rows at 0, 2, 4, 6, 8 ms: {t:?}");
    assert!((t[4] - 0.008).abs() < 1e-12);
    // the rows up to the checkpoint are kept, not recomputed
    let k = ck.master.k;
    for (a, b) in before.rows[..=k].iter().zip(&c.rows[..=k]) {
        assert_eq!(a, b, "row before the kill rewritten");
    }
    // continued correctly: the uninterrupted run's numbers to the coupling and Newton tolerances
    let mut worst_v = 0.0f64;
    let mut worst_p = 0.0f64;
    for (kv, kp) in VOLUMES.iter().zip(PRESSURES) {
        worst_v = worst_v.max(max_abs_diff(&c.col(kv), &u.col(kv)));
        worst_p = worst_p.max(max_abs_diff(&c.col(kp), &u.col(kp)));
    }
    eprintln!(
        "resumed vs uninterrupted Control: max |dV| {worst_v:.3e} mL, max |dp| {worst_p:.3e} mmHg"
    );
    assert!(
        worst_v < 1e-5 && worst_p < 1e-4,
        "{worst_v:e} mL, {worst_p:e} mmHg"
    );

    // 3. start_from: the three cases begin at the Control's last row ...
    let last = c.rows.len() - 1;
    let cases = [
        "PVI+AL+BL",
        "PVI+AL+BL-scar-mu1-alpha1-aniso",
        "Control-continued",
    ];
    let tabs: Vec<Table> = cases
        .iter()
        .map(|n| Table::read(&run_of(&out, n).join("timeseries.csv")))
        .collect();
    for (n, tab) in cases.iter().zip(&tabs) {
        let tt = tab.col("time");
        assert_eq!(tt.len(), 3, "{n}: rows at 8, 10, 12 ms: {tt:?}");
        assert!((tt[0] - 0.008).abs() < 1e-12, "{n} starts at {} s", tt[0]);
        for k in VOLUMES.iter().chain(&PRESSURES) {
            let (a, b) = (tab.col(k)[0], c.col(k)[last]);
            assert!(
                (a - b).abs() <= 1e-9 * b.abs().max(1.0),
                "{n}: {k} starts at {a}, the Control ended at {b}"
            );
        }
        let done = std::fs::read_to_string(out.join("cases").join(n).join("done.toml")).unwrap();
        assert!(done.contains("\"--from\""), "{n}: {done}");
    }
    // ... and in its state: the same displacement and strain in their frames at t = 8 ms
    let frames: Vec<VtuData> = cases.iter().map(|n| frame(&out, n, 0.008)).collect();
    let d0 = &frames[2].point["displacement"];
    let moved = d0.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(
        moved > 1e-4,
        "the Control's state moved the wall by {moved:e} m"
    );
    for (n, fr) in cases.iter().zip(&frames) {
        let d = max_abs_diff(&fr.point["displacement"], d0);
        let e = max_abs_diff(fr.cell("E_ff").unwrap(), frames[2].cell("E_ff").unwrap());
        eprintln!("{n} at 8 ms: displacement differs from the Control's by {d:e} m, E_ff by {e:e}");
        assert!(d == 0.0 && e == 0.0, "{n}: {d:e} m, E_ff {e:e}");
    }

    // 4. ... then their own case. Activation: AT and IT of the case (anatomy::case_activation,
    //    as the heart computes them from the scene's lesions), not the Control's.
    let mesh = anatomy::Heart::load(root().join("models/meshes/heart_coarse.msh")).unwrap();
    let opts = anatomy::case_activation::ActivationOptions {
        ep_levels: 0,
        ..Default::default()
    };
    let stats = |case: &str| {
        let c = anatomy::case_activation::ActivationCase::parse(case).unwrap();
        let s = mesh.case_activation(&c, opts.clone()).unwrap().summary;
        (100.0 * s.at, 100.0 * s.it)
    };
    let (at, it) = stats("PVI+AL+BL");
    let (at0, it0) = stats("Control");
    assert!(at > 1.0 && it > at, "PVI+AL+BL: AT {at} %, IT {it} %");
    for (n, tab) in cases.iter().zip(&tabs) {
        let (a, i) = if n.starts_with("PVI") {
            (at, it)
        } else {
            (at0, it0)
        };
        let (fa, fi) = (tab.col("heart.AT_pct")[0], tab.col("heart.IT_pct")[0]);
        eprintln!("{n}: AT {fa:.3} %, IT {fi:.3} % (case activation: {a:.3}, {i:.3})");
        assert!(
            (fa - a).abs() < 1e-9 && (fi - i).abs() < 1e-9,
            "{n}: AT {fa}, IT {fi}; the case's {a}, {i}"
        );
    }
    // Scar material: on the lesion tets at the shared state, the paper's scar (mu x2, alpha x5,
    // isotropic) gives another fibre stress than the healthy tissue; with factors 1, 1 and the
    // healthy anisotropy, exactly the healthy tissue's (no active tension there at 8 ms: those
    // tets are never activated in the lesion cases and not yet in the Control).
    let lesion: Vec<bool> = frames[0]
        .cell("lesion")
        .unwrap()
        .iter()
        .map(|x| *x > 0.5)
        .collect();
    let n_lesion = lesion.iter().filter(|b| **b).count();
    assert!(n_lesion > 100, "{n_lesion} lesion tets");
    assert_eq!(
        frames[1].cell("lesion").unwrap(),
        frames[0].cell("lesion").unwrap()
    );
    assert!(frames[2].cell("lesion").unwrap().iter().all(|x| *x == 0.0));
    let sff: Vec<Vec<f64>> = frames
        .iter()
        .map(|f| {
            f.cell("S_ff_kPa")
                .unwrap()
                .iter()
                .zip(&lesion)
                .filter(|(_, l)| **l)
                .map(|(s, _)| *s)
                .collect()
        })
        .collect();
    let scale = sff[2].iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let scar_vs_healthy = max_abs_diff(&sff[0], &sff[2]);
    let unit_vs_healthy = max_abs_diff(&sff[1], &sff[2]);
    eprintln!(
        "S_ff on the {n_lesion} lesion tets at 8 ms: max |healthy| {scale:.4} kPa; paper scar - healthy up to {scar_vs_healthy:.4} kPa, scar x1 - healthy up to {unit_vs_healthy:e} kPa"
    );
    assert!(
        scar_vs_healthy > 1e-3 * scale,
        "the scar's stress equals the healthy tissue's"
    );
    assert!(
        unit_vs_healthy <= 1e-12 * scale,
        "scar x1 differs from healthy by {unit_vs_healthy:e} kPa"
    );
    // and the step after the start differs (another material and activation)
    let dv = max_abs_diff(&tabs[0].col("heart.V_LA"), &tabs[2].col("heart.V_LA"));
    eprintln!("V_LA of PVI+AL+BL vs Control-continued over 8-12 ms: up to {dv:e} mL apart");
    assert!(dv > 0.0);

    // 5. The summary: issue 13's columns, for every case.
    let (head, rows) = summary(&out);
    for col in [
        "LA_SV_mL",
        "LA_EF_pct",
        "dEF_pp",
        "AT_pct",
        "IT_pct",
        "LV_EDV_mL",
        "LV_ESV_mL",
        "LV_SV_mL",
        "LV_p_peak_mmHg",
        "RA_SV_mL",
        "RA_dV_vs_control_mL",
        "AVPD_mitral_atrial_mm",
        "AVPD_mitral_ventricular_mm",
        "AVPD_tricuspid_atrial_mm",
        "AVPD_tricuspid_ventricular_mm",
        "beats",
        "beats_to_limit_cycle",
        "wall_s",
    ] {
        assert!(
            head.iter().any(|h| h == col),
            "summary.csv lacks {col}: {head:?}"
        );
    }
    assert_eq!(rows.len(), 5);
    for r in &rows {
        assert_eq!(r["status"], "ok", "{r:?}");
        for col in [
            "LA_EF_pct",
            "LV_EDV_mL",
            "LV_p_peak_mmHg",
            "AT_pct",
            "IT_pct",
            "wall_s",
        ] {
            assert!(num(r, col).is_finite(), "{}: {col}", r["case"]);
        }
        eprintln!(
            "{}: {}",
            r["case"],
            head.iter()
                .map(|h| format!("{h}={}", r[h]))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    let b = rows.iter().find(|r| r["case"] == "PVI+AL+BL").unwrap();
    // (summary.csv has 4 decimals)
    assert!((num(b, "AT_pct") - at).abs() < 1e-4 && (num(b, "IT_pct") - it).abs() < 1e-4);

    // fig:strain compares the cases at the same time of their own last beat (2 ms into it),
    // not at the Control's end
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        md.contains("at t = 0.0020 s after the start of each case's last beat")
            && md.contains("Control t = 0.0060 s, PVI+AL+BL t = 0.0100 s"),
        "{md}"
    );

    // 6. A resumed finished study recomputes nothing.
    let m0 = mtimes(&out.join("cases"));
    let o = study(&f, &out, &["--resume"]);
    assert!(
        o.status.success() && text(&o).contains("0 case(s) run, 5 already finished"),
        "{}",
        text(&o)
    );
    assert_eq!(
        mtimes(&out.join("cases")),
        m0,
        "a finished case was rewritten"
    );
    eprintln!(
        "four-chamber study test: {:.1} s",
        t0.elapsed().as_secs_f64()
    );
}

//! Checkpoint and resume of `cosim run` (issue 15, `master::checkpoint`), on the lumped scene
//! (about 0.3 s per beat) and on the 384-tet variant of the coarse 3D LV scene (a few s per beat):
//! - a run killed with SIGKILL after a beat-end checkpoint, or stopped by SIGTERM mid-beat, and
//!   continued with `cosim run --resume DIR` writes the same timeseries.csv and coupling.csv as
//!   the uninterrupted run: byte for byte on the lumped scene, to the Newton and coupling
//!   tolerances on the 3D LV (its modified Newton's workspace is not part of the FMU state, see
//!   `master::checkpoint`);
//! - resuming a run that ended does nothing;
//! - a damaged checkpoint, a changed scene and a state of another heart are refused with a clear
//!   error;
//! - `--from DIR` continues another run's trajectory with this run's own parameters;
//! - `stop_at_limit_cycle = true` stops at the end of the beat that reaches the limit cycle and
//!   says which beat.

mod study_common;
use master::checkpoint::Checkpoint;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};
use study_common::{fmus, root};

fn out(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("checkpoint")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A scene variant written next to its source (so its relative paths hold), removed on drop.
struct Variant(PathBuf);

impl Variant {
    fn new(rel: &str, name: &str, edits: &[(&str, &str)]) -> Variant {
        let src = root().join(rel);
        let mut text = std::fs::read_to_string(&src).expect("scene");
        for (a, b) in edits {
            assert!(text.contains(a), "scene {rel} has no {a:?}");
            text = text.replacen(a, b, 1);
        }
        let dst = src.with_file_name(format!(".test-checkpoint-{name}.toml"));
        std::fs::write(&dst, text).expect("write variant");
        Variant(dst)
    }
}

impl Drop for Variant {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn cosim(args: &[&str]) -> Command {
    fmus();
    let mut c = Command::new(env!("CARGO_BIN_EXE_cosim"));
    c.args(args).stdin(Stdio::null());
    c
}

fn run(args: &[&str]) -> Output {
    cosim(args).output().expect("cosim runs")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn lumped() -> String {
    root()
        .join("models/scenes/lumped.toml")
        .display()
        .to_string()
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// Start a run and send it `sig` once its checkpoint says `when`; returns the exit status.
fn interrupt(args: &[&str], dir: &Path, sig: i32, when: impl Fn(&Checkpoint) -> bool) -> i32 {
    let mut child = cosim(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("cosim starts");
    let t0 = Instant::now();
    loop {
        if let Ok(ck) = Checkpoint::read(dir)
            && when(&ck)
        {
            break;
        }
        assert!(
            child.try_wait().expect("wait").is_none(),
            "the run ended before it could be interrupted"
        );
        assert!(t0.elapsed() < Duration::from_secs(120), "no checkpoint");
        std::thread::sleep(Duration::from_millis(2));
    }
    // SAFETY: kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, sig) }, 0);
    let st = child.wait().expect("wait");
    std::os::unix::process::ExitStatusExt::signal(&st)
        .map(|s| 128 + s)
        .or(st.code())
        .unwrap_or(-1)
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Same bytes in both runs' CSV files.
fn assert_same_files(a: &Path, b: &Path) {
    for f in ["timeseries.csv", "coupling.csv"] {
        let (x, y) = (read(&a.join(f)), read(&b.join(f)));
        assert!(
            x == y,
            "{f} differs: {} vs {} lines, first difference at line {:?}",
            x.lines().count(),
            y.lines().count(),
            x.lines().zip(y.lines()).position(|(p, q)| p != q)
        );
    }
}

/// Columns of a CSV file by name.
fn columns(p: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let t = master::results::Table::read(p).expect("table");
    (t.header, t.cols)
}

fn col<'a>(t: &'a (Vec<String>, Vec<Vec<f64>>), name: &str) -> &'a [f64] {
    let i = t.0.iter().position(|h| h == name).expect(name);
    &t.1[i]
}

/// Kill-and-resume and stop-and-resume of the lumped scene give the uninterrupted run's files
/// byte for byte; resuming the finished run does nothing.
#[test]
fn lumped_resume_repeats_the_uninterrupted_run_bitwise() {
    let scene = lumped();
    let a = out("lumped-a");
    let o = run(&["run", &scene, "--beats", "4", "--quiet", "--out", &s(&a)]);
    assert!(o.status.success(), "{}", text(&o));
    let ck = Checkpoint::read(&a).expect("checkpoint of the finished run");
    assert!(
        ck.master.complete && ck.master.at_beat_end,
        "{:?}",
        ck.master.reason
    );

    // SIGKILL right after the first beat-end checkpoint: rows beyond it are cut on resume.
    let b = out("lumped-killed");
    let code = interrupt(
        &["run", &scene, "--beats", "4", "--quiet", "--out", &s(&b)],
        &b,
        libc::SIGKILL,
        |ck| ck.master.reason == "beat",
    );
    assert_eq!(code, 128 + libc::SIGKILL);
    let ck = Checkpoint::read(&b).unwrap();
    assert!(!ck.master.complete);
    let o = run(&["run", "--resume", &s(&b), "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_same_files(&a, &b);
    let meta = read(&b.join("meta.toml"));
    assert!(meta.contains("resumed at t = 1.2 s"), "{meta}");

    // SIGTERM mid-beat: the run stops after a whole step with a checkpoint there.
    let c = out("lumped-term");
    let code = interrupt(
        &["run", &scene, "--beats", "4", "--quiet", "--out", &s(&c)],
        &c,
        libc::SIGTERM,
        |ck| ck.master.k >= 1800,
    );
    assert_eq!(code, 128 + libc::SIGTERM);
    let ck = Checkpoint::read(&c).unwrap();
    assert_eq!(ck.master.reason, "signal");
    assert!(!ck.master.at_beat_end && !ck.master.complete);
    let o = run(&["run", "--resume", &s(&c), "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_same_files(&a, &c);

    // A finished run: nothing to do, nothing touched.
    let before = read(&a.join("timeseries.csv"));
    let meta_before = read(&a.join("meta.toml"));
    let o = run(&["run", "--resume", &s(&a)]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("nothing to resume"), "{}", text(&o));
    assert_eq!(read(&a.join("timeseries.csv")), before);
    assert_eq!(read(&a.join("meta.toml")), meta_before);
}

/// A damaged checkpoint, a scene edited since the run, and a lumped heart's state given to a 3D
/// LV scene are refused before any step, each with an error that says what is wrong.
#[test]
fn damaged_or_mismatched_checkpoints_are_refused() {
    let v = Variant::new("models/scenes/lumped.toml", "edited", &[]);
    let a = out("refuse");
    let o = run(&["run", &s(&v.0), "--beats", "1", "--quiet", "--out", &s(&a)]);
    assert!(o.status.success(), "{}", text(&o));
    // make it resumable: an interrupted-looking run
    let mut ck = Checkpoint::read(&a).unwrap();
    ck.master.complete = false;
    ck.write(&a).unwrap();

    let p = a.join("checkpoint.bin");
    let good = std::fs::read(&p).unwrap();
    let mut bad = good.clone();
    let n = bad.len();
    bad[n / 2] ^= 0x10;
    std::fs::write(&p, &bad).unwrap();
    let o = run(&["run", "--resume", &s(&a)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).contains("checkpoint.bin") && text(&o).contains("checksum"),
        "{}",
        text(&o)
    );
    std::fs::write(&p, &good[..n - 100]).unwrap();
    let o = run(&["run", "--resume", &s(&a)]);
    assert!(text(&o).contains("checksum"), "{}", text(&o));

    std::fs::write(&p, &good).unwrap();
    let edited = read(&v.0).replacen("tolerance = 1e-7", "tolerance = 1e-8", 1);
    std::fs::write(&v.0, edited).unwrap();
    let o = run(&["run", "--resume", &s(&a)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("another scene text"), "{}", text(&o));

    // The lumped heart's state into the 3D LV (384 tets): the heart FMU refuses it.
    let lv = Variant::new(
        "models/scenes/lv-ellipsoid-coarse.toml",
        "lv-refuse",
        &[
            ("path = \"lv-ellipsoid-coarse.toml\"", "path = \"@self\""),
            ("mesh = [2, 8, 12]", "mesh = [1, 6, 8]"),
            ("vtu_interval = 0.05", "vtu_interval = 0.0"),
        ],
    );
    let b = out("refuse-lv");
    let o = run(&[
        "run",
        &s(&lv.0),
        "--from",
        &s(&a),
        "--quiet",
        "--out",
        &s(&b),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("does not fit") && text(&o).contains("lumped heart"),
        "{}",
        text(&o)
    );
}

/// `--from`: a run started from another run's beat-end state continues its trajectory (the
/// same as running on, to the coupling tolerance: the new run's predictor starts afresh), and
/// with a changed circulation parameter it follows that parameter, not the saved run's.
#[test]
fn a_run_from_a_saved_state_continues_it_with_its_own_parameters() {
    let scene = lumped();
    let long = out("from-long");
    let o = run(&["run", &scene, "--beats", "3", "--quiet", "--out", &s(&long)]);
    assert!(o.status.success(), "{}", text(&o));
    let src = out("from-source");
    let o = run(&["run", &scene, "--beats", "2", "--quiet", "--out", &s(&src)]);
    assert!(o.status.success(), "{}", text(&o));
    let cont = out("from-same");
    let o = run(&[
        "run",
        &scene,
        "--beats",
        "1",
        "--from",
        &s(&src),
        "--quiet",
        "--out",
        &s(&cont),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let (l, c) = (
        columns(&long.join("timeseries.csv")),
        columns(&cont.join("timeseries.csv")),
    );
    let (tl, tc) = (col(&l, "time"), col(&c, "time"));
    assert!((tc[0] - 2.4).abs() < 1e-12, "starts at {}", tc[0]);
    let off = tl.iter().position(|&t| (t - 2.4).abs() < 1e-9).unwrap();
    assert_eq!(tl.len() - off, tc.len());
    let mut worst: f64 = 0.0;
    for v in ["heart.V_LV", "heart.V_LA", "circulation.V_RA", "p_LV"] {
        let (x, y) = (col(&l, v), col(&c, v));
        assert_eq!(x[off], y[0], "{v}: the first row is the saved state");
        for i in 0..tc.len() {
            worst = worst.max((x[off + i] - y[i]).abs());
        }
    }
    eprintln!("--from vs running on: max |difference| {worst:.2e} (mL, mmHg)");
    assert!(worst < 1e-5, "{worst:e}");

    // its own parameters: a higher systemic peripheral resistance raises p_LV in systole
    // (measured: peak 82.8 mmHg against 79.3 with the saved run's resistance; a state that
    // brought the saved run's parameters along would repeat 79.3 to 1e-7)
    let other = out("from-other");
    let o = run(&[
        "run",
        &scene,
        "--beats",
        "1",
        "--from",
        &s(&src),
        "--set",
        "circulation.R_SysPer=2.0",
        "--quiet",
        "--out",
        &s(&other),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let d = columns(&other.join("timeseries.csv"));
    let peak =
        |t: &(Vec<String>, Vec<Vec<f64>>)| col(t, "p_LV").iter().copied().fold(f64::MIN, f64::max);
    eprintln!("peak p_LV: {:.2} (own R) vs {:.2}", peak(&d), peak(&c));
    assert!(peak(&d) > peak(&c) + 2.0);
}

/// `stop_at_limit_cycle = true`: the lumped scene stops at the end of the beat at which the
/// master declares the limit cycle, says which beat, and its final checkpoint is that beat end.
#[test]
fn stop_at_limit_cycle_stops_and_reports_the_beat() {
    let v = Variant::new(
        "models/scenes/lumped.toml",
        "stop",
        &[("stop_at_limit_cycle = false", "stop_at_limit_cycle = true")],
    );
    let a = out("stop");
    let o = run(&["run", &s(&v.0), "--beats", "40", "--quiet", "--out", &s(&a)]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    let beat: usize = t
        .split("limit cycle reached at the end of beat ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|b| b.parse().ok())
        .unwrap_or_else(|| panic!("no beat in {t}"));
    eprintln!("lumped limit cycle declared at the end of beat {beat}");
    let ck = Checkpoint::read(&a).unwrap();
    assert!(ck.master.complete && ck.master.at_beat_end);
    assert!(
        (ck.master.t - beat as f64 * 1.2).abs() < 1e-9,
        "{}",
        ck.master.t
    );
    assert_eq!(ck.master.counters.limit_cycle_beat, Some(beat));
    assert!(beat > 2 && beat < 40);
}

/// The 3D LV (384-tet variant of the coarse scene, 2 beats): killed after its first beat-end
/// checkpoint and resumed, it repeats the uninterrupted run to the tolerances, not bitwise: the
/// heart's step solver restarts with a fresh workspace (lagged factorization, predictor history;
/// not part of its FMU state, `master::checkpoint`), while beat 1, computed by both runs without
/// a resume, is the same bit for bit.
#[test]
fn lv3d_kill_and_resume_agrees_to_the_tolerances() {
    let lv = Variant::new(
        "models/scenes/lv-ellipsoid-coarse.toml",
        "lv-resume",
        &[
            ("path = \"lv-ellipsoid-coarse.toml\"", "path = \"@self\""),
            ("mesh = [2, 8, 12]", "mesh = [1, 6, 8]"),
            ("step = 0.002", "step = 0.004"),
            ("vtu_interval = 0.05", "vtu_interval = 0.0"),
        ],
    );
    let scene = s(&lv.0);
    let a = out("lv-a");
    let t0 = Instant::now();
    let o = run(&["run", &scene, "--beats", "2", "--quiet", "--out", &s(&a)]);
    assert!(o.status.success(), "{}", text(&o));
    let wall = t0.elapsed().as_secs_f64();
    let b = out("lv-killed");
    let code = interrupt(
        &["run", &scene, "--beats", "2", "--quiet", "--out", &s(&b)],
        &b,
        libc::SIGKILL,
        |ck| ck.master.reason == "beat",
    );
    assert_eq!(code, 128 + libc::SIGKILL);
    let o = run(&["run", "--resume", &s(&b), "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let (x, y) = (
        columns(&a.join("timeseries.csv")),
        columns(&b.join("timeseries.csv")),
    );
    assert_eq!(col(&x, "time"), col(&y, "time"));
    let half = col(&x, "time").iter().position(|&t| t > 1.2).unwrap();
    let dev = |c: &str, rows: std::ops::Range<usize>| {
        col(&x, c)[rows.clone()]
            .iter()
            .zip(&col(&y, c)[rows])
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max)
    };
    let n = col(&x, "time").len();
    // Beat 1 of both runs is computed without a resume, and two uninterrupted runs are the same
    // bit for bit (measured with 1 and 2 threads): the difference is the resume's alone, and it is
    // that of the heart's solver workspace, which is not part of its FMU state (measured: 4.3e-8
    // mmHg, 1.3e-9 mL in beat 2; the printout before this one gave the maximum over both beats as
    // beat 1's).
    let (dp, dv) = (dev("p_LV", half..n), dev("heart.V_LV", half..n));
    let (dp1, dv1) = (dev("p_LV", 0..half), dev("heart.V_LV", 0..half));
    eprintln!(
        "3D LV resume vs uninterrupted ({wall:.1} s per 2-beat run): max |dp_LV| {dp:.2e} mmHg, max |dV_LV| {dv:.2e} mL in beat 2 (after the resume); beat 1: {dp1:.2e} mmHg, {dv1:.2e} mL"
    );
    assert!(
        dp1 == 0.0 && dv1 == 0.0,
        "beat 1, before the resume, differs by {dp1:e} mmHg, {dv1:e} mL: two uninterrupted runs are no longer the same bit for bit"
    );
    assert!(dp < 1e-4 && dv < 1e-5, "{dp:e} mmHg, {dv:e} mL");
}

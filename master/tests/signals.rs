//! `cosim run` stopped from outside (issue 14), on the lumped scene (a few seconds each):
//! - SIGTERM (and SIGINT): the run stops after a whole step, exits with 128 + signal, and leaves
//!   timeseries.csv/coupling.csv in whole rows, meta.toml with the stop, diagnosis.txt that says
//!   where it stopped, and report.md;
//! - two SIGINTs in a row: it stops at once (exit 130), still with whole rows only;
//! - SIGKILL at several instants: every newline-terminated row whole, meta.toml absent or
//!   complete. A SIGKILL can cut the one write in flight at a page boundary (the kernel checks
//!   for a fatal signal before each page of a write; seen here on the first try, the file
//!   16384 bytes long): the file may then end in an unterminated fragment, which the readers
//!   (`Table::read`) drop. The test checks that a fragment only ever ends at a page boundary.

mod study_common;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use study_common::{fmus, root};

fn out(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("signals")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A long lumped run (200 beats, about a minute) writing into `dir`.
fn start(dir: &Path) -> Child {
    fmus();
    Command::new(env!("CARGO_BIN_EXE_cosim"))
        .arg("run")
        .arg(root().join("models/scenes/lumped.toml"))
        .args(["--beats", "200", "--quiet", "--out"])
        .arg(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("cosim starts")
}

/// Wait until timeseries.csv holds at least `rows` data rows (the run is stepping).
fn wait_rows(dir: &Path, rows: usize) {
    let t0 = Instant::now();
    loop {
        let n = std::fs::read_to_string(dir.join("timeseries.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if n > rows {
            return;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the run did not start stepping"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn kill(c: &Child, sig: i32) {
    // SAFETY: plain kill(2) on our child.
    assert_eq!(unsafe { libc::kill(c.id() as i32, sig) }, 0);
}

/// Every line of a CSV file is a whole row: the file ends in a newline and every row has the
/// header's number of numeric fields. Returns the number of data rows.
fn whole_rows(path: &Path) -> usize {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        text.ends_with('\n'),
        "{} ends in a broken row",
        path.display()
    );
    let mut lines = text.lines();
    let n = lines.next().expect("header").split(',').count();
    let mut rows = 0;
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(f.len(), n, "{}: broken row {l:?}", path.display());
        for x in f {
            x.parse::<f64>()
                .unwrap_or_else(|_| panic!("{}: field {x:?} of {l:?}", path.display()));
        }
        rows += 1;
    }
    rows
}

/// After a SIGKILL: the newline-terminated rows are whole; an unterminated fragment may follow
/// only if the file ends at a page boundary. Returns the number of whole data rows.
fn rows_before_a_page_cut(path: &Path) -> usize {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let end = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    if end < bytes.len() {
        assert_eq!(
            bytes.len() % 4096,
            0,
            "{}: an unterminated last row that does not end at a page boundary ({} bytes)",
            path.display(),
            bytes.len()
        );
        eprintln!(
            "{}: SIGKILL cut the last write at byte {}",
            path.display(),
            bytes.len()
        );
    }
    let whole = path.with_extension("whole.csv");
    std::fs::write(&whole, &bytes[..end]).expect("copy");
    let n = whole_rows(&whole);
    let _ = std::fs::remove_file(&whole);
    n
}

fn code(c: Child) -> (Option<i32>, String) {
    let o = c.wait_with_output().expect("wait");
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn sigterm_and_sigint_stop_after_a_whole_step_with_report_and_diagnosis() {
    for (sig, name) in [(libc::SIGTERM, "SIGTERM"), (libc::SIGINT, "SIGINT")] {
        let dir = out(name);
        let c = start(&dir);
        wait_rows(&dir, 300);
        kill(&c, sig);
        let (status, err) = code(c);
        assert_eq!(
            status,
            Some(128 + sig),
            "{name}: exit status; stderr:\n{err}"
        );
        let rows = whole_rows(&dir.join("timeseries.csv"));
        let substeps = whole_rows(&dir.join("coupling.csv"));
        let meta = master::results::Meta::read(&dir.join("meta.toml")).expect("meta.toml");
        let stopped = meta.stopped.expect("meta.toml records the stop");
        assert!(
            stopped.contains(&format!("interrupted by {name}")),
            "{stopped}"
        );
        let diag = std::fs::read_to_string(dir.join("diagnosis.txt")).expect("diagnosis.txt");
        assert!(diag.contains(&format!("interrupted by {name}")), "{diag}");
        assert!(dir.join("report.md").exists(), "report.md");
        // Whole steps: one row per accepted step plus the initial one; the meta agrees.
        assert_eq!(rows, meta.steps + 1, "{name}: rows vs steps");
        assert_eq!(substeps, meta.substeps, "{name}: coupling rows vs substeps");
        assert!(meta.end_time < 200.0 * 1.2, "{name}: stopped early");
        eprintln!(
            "{name}: exit {}, stopped at t = {} s after {} steps, {rows} timeseries rows, report and diagnosis written",
            128 + sig,
            meta.end_time,
            meta.steps
        );
    }
}

#[test]
fn second_sigint_stops_at_once_with_whole_rows() {
    let dir = out("double");
    let c = start(&dir);
    wait_rows(&dir, 300);
    kill(&c, libc::SIGINT);
    kill(&c, libc::SIGINT);
    let (status, err) = code(c);
    assert_eq!(status, Some(130), "exit status; stderr:\n{err}");
    let rows = whole_rows(&dir.join("timeseries.csv"));
    whole_rows(&dir.join("coupling.csv"));
    assert!(rows > 300);
    eprintln!("SIGINT x2: exit 130, {rows} whole timeseries rows");
}

#[test]
fn sigkill_at_any_instant_leaves_whole_rows() {
    for (k, delay_ms) in [0u64, 37, 151, 420, 777].into_iter().enumerate() {
        let dir = out(&format!("kill{k}"));
        let mut c = start(&dir);
        wait_rows(&dir, 1);
        std::thread::sleep(Duration::from_millis(delay_ms));
        c.kill().expect("SIGKILL");
        let _ = c.wait();
        let rows = rows_before_a_page_cut(&dir.join("timeseries.csv"));
        rows_before_a_page_cut(&dir.join("coupling.csv"));
        if dir.join("meta.toml").exists() {
            master::results::Meta::read(&dir.join("meta.toml")).expect("meta.toml complete");
        }
        let tables = master::results::Table::read(&dir.join("timeseries.csv")).expect("readable");
        assert_eq!(tables.rows(), rows);
        eprintln!("SIGKILL after {delay_ms} ms of stepping: {rows} whole rows");
    }
}

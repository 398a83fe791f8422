//! Helpers of master's integration tests (`cosim study`, checkpoint, signals): the FMUs packaged
//! once per test binary, the cosim executable, fresh folders, summary.csv as maps.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// Build (release) and package the FMU crates into target/fmu, once per test binary: all of them,
/// as tests/tests/cosim_common does, so that both share one cargo build (same feature set).
pub fn fmus() {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        master::package::package_workspace(&root(), &root().join("target").join("fmu"), false, &[])
            .map(|_| ())
    })
    .clone()
    .expect("building and packaging the FMUs");
}

pub fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("study")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

pub fn cosim(args: &[&str]) -> Output {
    fmus();
    Command::new(env!("CARGO_BIN_EXE_cosim"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("cosim runs")
}

pub fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// summary.csv: header and one map per row.
pub fn summary(dir: &Path) -> (Vec<String>, Vec<HashMap<String, String>>) {
    let t = std::fs::read_to_string(dir.join("summary.csv")).expect("summary.csv");
    let mut lines = t.lines();
    let header: Vec<String> = lines
        .next()
        .expect("header")
        .split(',')
        .map(String::from)
        .collect();
    let rows = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), header.len(), "row {l:?}");
            header
                .iter()
                .cloned()
                .zip(f.iter().map(|s| s.to_string()))
                .collect()
        })
        .collect();
    (header, rows)
}

pub fn num(row: &HashMap<String, String>, k: &str) -> f64 {
    row[k]
        .parse()
        .unwrap_or_else(|_| panic!("{k} = {:?} is not a number", row[k]))
}

/// Modification times of every file under a folder (to prove nothing was rewritten).
pub fn mtimes(dir: &Path) -> Vec<(PathBuf, std::time::SystemTime)> {
    let mut v = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("read_dir").flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                v.push((p.clone(), e.metadata().unwrap().modified().unwrap()));
            }
        }
    }
    v.sort();
    v
}

fn study_args<'a>(file: &'a Path, out: &'a Path, quiet: bool, extra: &[&'a str]) -> Vec<&'a str> {
    let mut a = vec![
        "study",
        file.to_str().expect("UTF-8 path"),
        "--out",
        out.to_str().expect("UTF-8 path"),
    ];
    if quiet {
        a.push("--quiet");
    }
    a.extend_from_slice(extra);
    a
}

/// `cosim study FILE --out OUT --quiet EXTRA...` (from the workspace root).
pub fn study(file: impl AsRef<Path>, out: &Path, extra: &[&str]) -> Output {
    cosim(&study_args(file.as_ref(), out, true, extra))
}

/// As [`study`] without `--quiet`.
pub fn study_loud(file: impl AsRef<Path>, out: &Path, extra: &[&str]) -> Output {
    cosim(&study_args(file.as_ref(), out, false, extra))
}

/// A `cosim study FILE --out OUT --quiet EXTRA...` driver in the background; its output piped
/// (`wait_with_output`) or dropped.
pub fn spawn_study(file: &Path, out: &Path, extra: &[&str], piped: bool) -> std::process::Child {
    fmus();
    let io = || {
        if piped {
            std::process::Stdio::piped()
        } else {
            std::process::Stdio::null()
        }
    };
    Command::new(env!("CARGO_BIN_EXE_cosim"))
        .args(study_args(file, out, true, extra))
        .current_dir(root())
        .stdout(io())
        .stderr(io())
        .spawn()
        .expect("cosim study starts")
}

/// A study file `DIR/NAME.toml` with the given body, `@BASE` replaced by the absolute path of
/// models/scenes/lumped.toml.
pub fn study_file(dir: &Path, name: &str, body: &str) -> PathBuf {
    let base = root().join("models/scenes/lumped.toml");
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(
        &p,
        body.replace("@BASE", &base.to_string_lossy().replace('\\', "/")),
    )
    .expect("study file");
    p
}

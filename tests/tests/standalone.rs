//! The repository stands on its own: a fresh clone in a temporary folder, with nothing beside it,
//! reads no file outside itself.
//!
//! Goal: every tracked file keeps its paths inside the checkout, the reference data are the exact
//! copies their provenance records, and a scene run from the clone resolves everything inside it.
//! Checks, on `git clone` of the committed tree into a temporary folder:
//! 1. no tracked text file names an absolute path of a machine's layout (a home folder, the
//!    workplace's root, ...) or the sibling folder of inputs beside the checkout, and no relative `../` path in a program,
//!    scene or script (not Markdown, which quotes paths relative to other files) leaves the
//!    clone when resolved from the file's folder (or its package's, after CARGO_MANIFEST_DIR);
//!    paths that stay inside but do not exist yet are printed, not failed (e.g. a study naming a
//!    scene still to come);
//! 2. the files of `tests/reference/` have the sha256 of `tests/reference/README.md`;
//! 3. two small scenes run from the clone with its own scene files and reference data (the
//!    FMUs are build outputs, copied from this checkout's `target/fmu`): the Dahlquist
//!    Reference-FMU scene against the clone's published CSV, and one lumped beat, whose heart FMU
//!    reads its `[heart]` table from the clone.
//!
//! Why not the README's full test command in the clone: it rebuilds the workspace from nothing
//! (about 25 minutes of compilation on 2 cores) and would double the suite's time; what it could
//! find beyond these checks (a file read outside the checkout) is what check 1 looks for.
mod cosim_common;
use cosim_common::*;
use master::run::{RunOptions, run_scene};
use master::scene::LoadedScene;
use sha2::{Digest, Sha256};
use std::path::{Component, Path, PathBuf};
use std::process::Command;

/// A clone of the committed tree in a fresh temporary folder (nothing else in it).
fn clone(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("standalone-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let dst = dir.join("checkout");
    let out = Command::new("git")
        .args(["clone", "--quiet", "--no-hardlinks"])
        .arg(root())
        .arg(&dst)
        .output()
        .expect("git must be installed to run this test");
    assert!(
        out.status.success(),
        "git clone {} failed: {}",
        root().display(),
        String::from_utf8_lossy(&out.stderr)
    );
    dst
}

fn tracked(repo: &Path) -> Vec<String> {
    let out = Command::new("git")
        .arg("-C")
        .arg(repo)
        .args(["ls-files", "-z"])
        .output()
        .unwrap();
    assert!(out.status.success());
    String::from_utf8(out.stdout)
        .unwrap()
        .split('\0')
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect()
}

/// Substrings that name a place outside any checkout: absolute roots of a machine's layout and
/// the sibling folder of inputs. Assembled from parts, so that this file names none of them and
/// is checked like every other file.
fn forbidden() -> Vec<String> {
    let mut v: Vec<String> = ["work", "home", "Users", "root", "mnt"]
        .iter()
        .map(|d| format!("/{d}/"))
        .collect();
    let sibling = "shared";
    v.push(format!("../{sibling}"));
    for f in ["reference", "DESIGN", "STYLE", "FMI-NOTES", "seed"] {
        v.push(format!("{sibling}/{f}"));
    }
    v
}

/// Every `../` path in `text` (a file at `rel`, relative to the root) that leaves the root; those
/// that stay inside but name nothing there are printed.
fn bad_relative_paths(repo: &Path, rel: &str, text: &str) -> Vec<String> {
    let mut bad = vec![];
    let dir: Vec<&str> = Path::new(rel)
        .parent()
        .map(|p| {
            p.components()
                .filter_map(|c| match c {
                    Component::Normal(s) => s.to_str(),
                    _ => None,
                })
                .collect()
        })
        .unwrap_or_default();
    let b = text.as_bytes();
    let mut i = 0;
    while let Some(k) = text[i..].find("../") {
        let start = i + k;
        i = start + 3;
        // only the start of a path token: not inside "a/../b", "..../" or a path glued to a
        // base such as concat!(env!("CARGO_MANIFEST_DIR"), "/../..") (relative to the package)
        if start > 0 && (b"./_-".contains(&b[start - 1]) || b[start - 1].is_ascii_alphanumeric()) {
            continue;
        }
        let end = text[start..]
            .find(|c: char| c.is_whitespace() || "\"'`()[]{}<>,;|*$%#".contains(c))
            .map(|e| start + e)
            .unwrap_or(text.len());
        let token = text[start..end].trim_end_matches(['.', ':']);
        // relative to the file's folder, or to its package's when it follows CARGO_MANIFEST_DIR
        let line_start = text[..start].rfind('\n').map(|p| p + 1).unwrap_or(0);
        let mut parts: Vec<&str> = dir.clone();
        if text[line_start..start].contains("CARGO_MANIFEST_DIR") {
            while !parts.is_empty() && !repo.join(parts.join("/")).join("Cargo.toml").exists() {
                parts.pop();
            }
        }
        let mut escaped = false;
        for c in token.split('/') {
            match c {
                ".." => {
                    if parts.pop().is_none() {
                        escaped = true;
                        break;
                    }
                }
                "." | "" => {}
                c => parts.push(c),
            }
        }
        if escaped {
            bad.push(format!("{rel}: {token} leaves the checkout"));
            continue;
        }
        let p = parts.join("/");
        let output_dir = matches!(parts.first(), Some(&"target") | Some(&"results"));
        if !output_dir && !p.is_empty() && !repo.join(&p).exists() {
            eprintln!("note: {rel}: {token} -> {p} does not exist in the checkout");
        }
        i = end.max(i);
    }
    bad
}

/// Checks 1 and 2.
#[test]
fn clone_reads_nothing_outside_itself() {
    let repo = clone("paths");
    let files = tracked(&repo);
    assert!(files.len() > 100, "only {} tracked files", files.len());
    let mut problems = vec![];
    let mut scanned = 0;
    let forbidden = forbidden();
    for rel in &files {
        let Ok(bytes) = std::fs::read(repo.join(rel)) else {
            continue; // a submodule or a link: nothing to read
        };
        let Ok(text) = String::from_utf8(bytes) else {
            continue; // binary (PNG, meshes)
        };
        scanned += 1;
        for (n, line) in text.lines().enumerate() {
            for f in &forbidden {
                if line.contains(f) && !line.contains("FORBIDDEN-EXAMPLE") {
                    problems.push(format!("{rel}:{}: names {f:?}: {}", n + 1, line.trim()));
                }
            }
        }
        if rel != "tests/tests/standalone.rs" && !rel.ends_with(".md") {
            problems.extend(bad_relative_paths(&repo, rel, &text));
        }
    }
    eprintln!(
        "{} tracked files, {scanned} text files scanned",
        files.len()
    );
    assert!(
        problems.is_empty(),
        "{} path problems:\n{}",
        problems.len(),
        problems.join("\n")
    );

    // 2. the reference copies are the recorded bytes
    let readme = std::fs::read_to_string(repo.join("tests/reference/README.md"))
        .expect("tests/reference/README.md");
    let mut checked = 0;
    for line in readme.lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        if cells.len() < 4 {
            continue;
        }
        let (file, hash) = (cells[1].trim_matches('`'), cells[2].trim_matches('`'));
        if hash.len() != 64 || !hash.bytes().all(|c| c.is_ascii_hexdigit()) {
            continue;
        }
        let path = repo.join("tests/reference").join(file);
        let data = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let got: String = Sha256::digest(&data)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!(
            got, hash,
            "{file}: sha256 differs from tests/reference/README.md"
        );
        checked += 1;
    }
    assert!(
        checked >= 11,
        "only {checked} hashes found in tests/reference/README.md"
    );
}

/// Check 3: scenes of the clone run with the clone's own files.
#[test]
fn clone_runs_its_own_scenes() {
    let repo = clone("scenes");
    let built = fmus();
    let dst = repo.join("target").join("fmu");
    std::fs::create_dir_all(&dst).unwrap();
    for f in ["Dahlquist.fmu", "heart3d.fmu", "circulation.fmu"] {
        std::fs::copy(built.join(f), dst.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
    }
    let out = out_dir("standalone-dahlquist");
    let s = LoadedScene::load(&repo.join("models/scenes/reference/Dahlquist.toml")).unwrap();
    let r = run_scene(
        &s,
        &RunOptions {
            out: Some(out.clone()),
            no_report: true,
            ..Default::default()
        },
    )
    .expect("Dahlquist from the clone");
    assert!(r.ok(), "{:?}", r.stopped);
    let got = table(&out.join("timeseries.csv"));
    let want = table(&repo.join("tests/reference/reference-fmus/Dahlquist_out.csv"));
    assert_eq!(got.rows(), want.rows());
    let (x, xr) = (got.col("Dahlquist.x").unwrap(), want.col("x").unwrap());
    for (a, b) in x.iter().zip(xr) {
        assert!((a - b).abs() <= 1e-12 * b.abs(), "x {a} vs reference {b}");
    }

    let out = out_dir("standalone-lumped");
    let s = LoadedScene::load(&repo.join("models/scenes/lumped.toml")).unwrap();
    let r = run_scene(
        &s,
        &RunOptions {
            out: Some(out.clone()),
            beats: Some(1),
            no_report: true,
            ..Default::default()
        },
    )
    .expect("lumped beat from the clone");
    assert!(r.ok(), "{:?}", r.stopped);
    let res = table(&out.join("coupling.csv"));
    let worst = res
        .col("residual_mL")
        .unwrap()
        .iter()
        .copied()
        .fold(0.0, f64::max);
    assert!(worst < 1e-7, "max residual {worst:e} mL");
}

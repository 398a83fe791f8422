//! `cosim study FILE`: many coupled runs that differ by a few parameters (the paper's ablation
//! study, issue 13), run as `cosim run` child processes (locally, `--jobs` at a time, or as a
//! Slurm job array), resumable, and summarized beside the paper's tab:LASystole.
//!
//! A study file names a base scene and cases; each case overrides keys of the base scene
//! (`scene = { "heart.LA.E_act" = 0.06 }`: any key the base scene has, values of the same type)
//! and FMU parameters (`set = { "heart.LA_E_act" = 0.06 }`: what `cosim run --set` sets, checked
//! against the FMU's modelDescription.xml). Every case gets its own scene file
//! `DIR/cases/<name>/scene.toml` (the base scene with the overrides, relative paths made
//! absolute, heart `output` folders moved into the case) and results folder `.../run/`.
//! A case is finished when its marker `done.toml` exists (written atomically, by rename, after
//! the child exits); `--resume` never reruns a finished case whose inputs did not change.
//!
//! Summary per case, from the last full beat of its `timeseries.csv` (`crate::report`):
//!
//! ```text
//!   LA SV, LA EF       atrial systole: SV_A = V_LA(t_s) - min V_LA, EF_A = SV_A / V_LA(t_s)
//!   Delta EF (pp)      EF_A(control) - EF_A(case)      (tab:LASystole: positive = loss)
//!   regression         Delta EF = a + b x, x = IT or AT (%), R^2 = 1 - SS_res / SS_tot
//!                      (fig:correlation: R^2 = 0.95 on IT, 0.70 on AT, the nine lesion cases)
//!   x_diff (fig:scarSens)  (x - x_ref) / (max x_ref - min x_ref), reported as max |x_diff|
//! ```

use crate::report::{self, BeatMetrics, Meta, Table};
use crate::scene::LoadedScene;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// tab:LASystole of the paper (Indicators of left atrial function): case, LA SV (mL), LA EF (%),
/// Delta EF (pp), AT (%), IT (%). Copied from the paper's LaTeX source, table `tab:LASystole`.
pub const PAPER_LA_SYSTOLE: [(&str, f64, f64, f64, f64, f64); 10] = [
    ("Control", 21.93, 31.53, 0.0, 0.0, 0.0),
    ("PVI", 18.61, 27.73, 3.80, 8.67, 14.30),
    ("PVI+BL", 15.22, 22.55, 8.97, 12.18, 28.96),
    ("PVI+AL", 17.41, 26.18, 5.34, 11.22, 17.69),
    ("PVI+AL+BL", 13.31, 20.09, 11.43, 14.72, 32.35),
    ("PVI+AL+RL", 16.58, 25.13, 6.39, 13.31, 20.28),
    ("PVI+MIL", 18.91, 28.07, 3.45, 10.03, 16.10),
    ("PVI+MIL+BL", 14.99, 22.31, 9.21, 13.53, 30.76),
    ("PVI+MIL+RL", 18.19, 27.18, 4.35, 12.12, 18.68),
    ("PVI+RL", 18.38, 27.34, 4.18, 10.76, 16.88),
];
/// The paper's R^2 of Delta EF on IT and on AT (results section, fig:correlation).
pub const PAPER_R2_IT: f64 = 0.95;
pub const PAPER_R2_AT: f64 = 0.70;

/// Overrides of one case (or of every case: `[common]`).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Overrides {
    /// Keys of the base scene (dotted paths, or nested tables) and their new values.
    #[serde(default)]
    pub scene: toml::Table,
    /// FMU parameters `fmu.parameter` (as `cosim run --set`).
    #[serde(default)]
    pub set: toml::Table,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaseSection {
    pub name: String,
    pub description: Option<String>,
    /// Row of tab:LASystole to show beside this case (default: the case name, if the table has it;
    /// "" for none).
    pub paper: Option<String>,
    /// A case whose final state this case should start from (scheduled after it).
    pub start_from: Option<String>,
    #[serde(default)]
    pub scene: toml::Table,
    #[serde(default)]
    pub set: toml::Table,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyReport {
    /// The case Delta EF and the RA volume change are measured against (default: the first).
    pub control: Option<String>,
    /// Cases of the Delta EF regression (default: every case but the control).
    pub regression: Option<Vec<String>>,
    /// fig:scarSens: reference case of x_diff and the cases compared with it.
    pub xdiff_reference: Option<String>,
    #[serde(default)]
    pub xdiff_cases: Vec<String>,
    /// fig:strain: the two cases whose fibre strain and stress maps are compared (default:
    /// Control and PVI+AL+BL when the study has them, else the control and the next case)
    pub strain_cases: Option<Vec<String>>,
    /// fig:strain: the time (s) after the start of each case's last beat (of `run.cycle_length`)
    /// of the compared frames (the frame of each case's heart.pvd in its last beat nearest to
    /// it; default: the latest such time both cases have)
    pub strain_time: Option<f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyFile {
    pub description: Option<String>,
    /// Base scene, relative to the study file.
    pub base: String,
    /// Study folder, relative to the study file (default: results/<study name>).
    pub output: Option<String>,
    #[serde(default)]
    pub common: Overrides,
    #[serde(default)]
    pub report: StudyReport,
    #[serde(default, rename = "case")]
    pub cases: Vec<CaseSection>,
}

/// A case ready to run: its scene text and `--set` arguments.
#[derive(Debug, Clone)]
pub struct CasePlan {
    pub name: String,
    pub description: Option<String>,
    pub paper: Option<usize>,
    pub start_from: Option<String>,
    pub scene_text: String,
    pub set: Vec<String>,
    /// The overrides as `key = value` (scene keys, then `--set` parameters).
    pub overrides: Vec<String>,
    /// Beats the scene asks for (for the progress display).
    pub beats: f64,
    pub t0: f64,
    pub cycle: Option<f64>,
}

/// A checked study.
#[derive(Debug, Clone)]
pub struct Study {
    pub path: PathBuf,
    pub file: StudyFile,
    pub base: LoadedScene,
    pub cases: Vec<CasePlan>,
    pub control: String,
}

fn err(path: &Path, key: &str, msg: impl std::fmt::Display) -> String {
    format!("{}: key `{key}`: {msg}", path.display())
}

/// Dotted leaves of a table: `{ a = { b = 1 }, "c.d" = 2 }` -> [("a.b", 1), ("c.d", 2)].
fn leaves(prefix: &str, t: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(sub) => leaves(&key, sub, out),
            _ => out.push((key, v.clone())),
        }
    }
}

fn type_name(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "a string",
        toml::Value::Integer(_) => "an integer",
        toml::Value::Float(_) => "a number",
        toml::Value::Boolean(_) => "a boolean",
        toml::Value::Datetime(_) => "a date",
        toml::Value::Array(_) => "an array",
        toml::Value::Table(_) => "a table",
    }
}

/// Set `path` (dotted) in `t` to `v`; the key must exist with a value of the same type
/// (an integer where a number is expected is converted). `Err` is the message.
pub fn override_key(t: &mut toml::Table, path: &str, v: &toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = path.split('.').collect();
    let mut cur = t;
    for (i, p) in parts.iter().enumerate() {
        let hint = keys_hint(&parts[..i].join("."), &cur_keys(cur));
        if i + 1 == parts.len() {
            let Some(old) = cur.get(*p) else {
                return Err(format!("the base scene has no key {path}{hint}"));
            };
            let new = match (old, v) {
                (toml::Value::Float(_), toml::Value::Integer(x)) => toml::Value::Float(*x as f64),
                (toml::Value::Table(_), _) => {
                    return Err(format!(
                        "{path} is a table in the base scene; override its keys one by one"
                    ));
                }
                (o, n) if std::mem::discriminant(o) == std::mem::discriminant(n) => n.clone(),
                (o, n) => {
                    return Err(format!(
                        "{path} is {} in the base scene, got {}",
                        type_name(o),
                        type_name(n)
                    ));
                }
            };
            cur.insert((*p).to_string(), new);
            return Ok(());
        }
        match cur.get_mut(*p) {
            Some(toml::Value::Table(sub)) => cur = sub,
            Some(_) => {
                return Err(format!(
                    "the base scene has no key {path} ({} is not a table)",
                    parts[..=i].join(".")
                ));
            }
            None => return Err(format!("the base scene has no key {path}{hint}")),
        }
    }
    Err(format!("empty key {path:?}"))
}

fn cur_keys(t: &toml::Table) -> Vec<String> {
    t.keys().cloned().collect()
}

fn keys_hint(here: &str, keys: &[String]) -> String {
    if keys.is_empty() {
        String::new()
    } else if here.is_empty() {
        format!("; its top-level keys: {}", keys.join(", "))
    } else {
        format!("; keys of {here}: {}", keys.join(", "))
    }
}

/// modelDescription.xml of an FMU archive or folder, without unpacking the binaries.
pub fn read_model_description(
    fmu: &Path,
) -> Result<crate::model_description::ModelDescription, String> {
    let xml = if fmu.is_dir() {
        std::fs::read_to_string(fmu.join("modelDescription.xml"))
            .map_err(|e| format!("{}: modelDescription.xml: {e}", fmu.display()))?
    } else {
        let f = std::fs::File::open(fmu).map_err(|e| {
            format!(
                "FMU {}: {e} (build the FMUs with `cosim package`)",
                fmu.display()
            )
        })?;
        let mut z = zip::ZipArchive::new(f)
            .map_err(|e| format!("{}: not an FMU (zip) archive: {e}", fmu.display()))?;
        let mut s = String::new();
        z.by_name("modelDescription.xml")
            .map_err(|e| format!("{}: modelDescription.xml: {e}", fmu.display()))?
            .read_to_string(&mut s)
            .map_err(|e| format!("{}: modelDescription.xml: {e}", fmu.display()))?;
        s
    };
    crate::model_description::ModelDescription::parse(&xml)
        .map_err(|e| format!("{}: modelDescription.xml: {e}", fmu.display()))
}

/// Check one `fmu.parameter = value` against the FMUs' model descriptions (as `cosim run --set`
/// would apply it); returns the `--set` argument.
fn check_set(
    base: &LoadedScene,
    mds: &HashMap<String, crate::model_description::ModelDescription>,
    key: &str,
    v: &toml::Value,
) -> Result<String, String> {
    use crate::model_description::VarType;
    let Some((f, p)) = key.split_once('.') else {
        return Err(format!("{key:?}: write <fmu>.<parameter>"));
    };
    let Some(md) = mds.get(f) else {
        let names: Vec<&str> = base.scene.fmu.iter().map(|x| x.name.as_str()).collect();
        return Err(format!(
            "{f:?} is not an FMU of the base scene; its FMUs: {}",
            names.join(", ")
        ));
    };
    let Some(var) = md.var(p) else {
        let ps = md.names_with_causality("parameter");
        return Err(format!(
            "FMU {f} has no variable {p:?}; its parameters: {}",
            ps.join(", ")
        ));
    };
    if !(var.causality == "parameter" || var.causality == "input") || var.variability == "constant"
    {
        return Err(format!(
            "{f}.{p} is a {} {} variable; only parameters and inputs can be set",
            var.variability, var.causality
        ));
    }
    let num = match (var.ty, v) {
        (VarType::Real, toml::Value::Float(x)) => Some(*x),
        (VarType::Real | VarType::Integer | VarType::Enumeration, toml::Value::Integer(x)) => {
            Some(*x as f64)
        }
        (VarType::Boolean, toml::Value::Boolean(_)) | (VarType::String, toml::Value::String(_)) => {
            None
        }
        _ => {
            return Err(format!(
                "{f}.{p} is {}, got {}",
                var.ty.as_str(),
                type_name(v)
            ));
        }
    };
    if let Some(x) = num
        && (!x.is_finite() || var.min.is_some_and(|m| x < m) || var.max.is_some_and(|m| x > m))
    {
        return Err(format!(
            "{x} is outside the allowed range [{}, {}] of {f}.{p}",
            var.min.map(|m| m.to_string()).unwrap_or("-inf".into()),
            var.max.map(|m| m.to_string()).unwrap_or("inf".into())
        ));
    }
    Ok(format!("{key}={v}"))
}

fn valid_case_name(n: &str) -> bool {
    !n.is_empty()
        && !n.starts_with('.')
        && n.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '+' | '-' | '_' | '.'))
}

/// Make relative paths of a scene table absolute (relative to `base_dir`) so the scene works from
/// the case folder; `scene = { path = <the base scene> }` becomes "@self" (the case's own file,
/// which carries the overridden [heart] table); heart `output` folders go into `run_dir`.
fn relocate(t: &mut toml::Table, base_path: &Path, base_dir: &Path, run_dir: &Path) {
    let abs = |p: &str| -> String {
        let q = Path::new(p);
        let full = if q.is_absolute() {
            q.to_path_buf()
        } else {
            base_dir.join(q)
        };
        std::path::absolute(&full)
            .unwrap_or(full)
            .to_string_lossy()
            .into_owned()
    };
    t.remove("output");
    let base_abs = std::path::absolute(base_path).unwrap_or(base_path.to_path_buf());
    let base_canon = std::fs::canonicalize(base_path).unwrap_or(base_abs.clone());
    if let Some(toml::Value::Array(fmus)) = t.get_mut("fmu") {
        for f in fmus {
            let Some(f) = f.as_table_mut() else { continue };
            if let Some(toml::Value::String(p)) = f.get("path") {
                let a = abs(p);
                f.insert("path".into(), toml::Value::String(a));
            }
            if let Some(toml::Value::Table(ps)) = f.get_mut("parameters") {
                for (_, v) in ps.iter_mut() {
                    let Some(pt) = v.as_table_mut() else { continue };
                    let Some(toml::Value::String(p)) = pt.get("path") else {
                        continue;
                    };
                    if p == "@self" {
                        continue;
                    }
                    let a = abs(p);
                    let is_base = std::fs::canonicalize(&a).is_ok_and(|c| c == base_canon);
                    let new = if is_base { "@self".to_string() } else { a };
                    pt.insert("path".into(), toml::Value::String(new));
                }
            }
        }
    }
    fn walk(t: &mut toml::Table, base_dir: &Path, run_dir: &Path, abs: &dyn Fn(&str) -> String) {
        for (k, v) in t.iter_mut() {
            match v {
                toml::Value::Table(sub) => walk(sub, base_dir, run_dir, abs),
                toml::Value::String(s) if k == "output" => {
                    let leaf = Path::new(s.as_str())
                        .file_name()
                        .map(|x| x.to_string_lossy().into_owned())
                        .unwrap_or_else(|| "heart".into());
                    *s = run_dir.join(leaf).to_string_lossy().into_owned();
                }
                toml::Value::String(s)
                    if !s.is_empty()
                        && !Path::new(s.as_str()).is_absolute()
                        && base_dir.join(s.as_str()).exists() =>
                {
                    *s = abs(s);
                }
                _ => {}
            }
        }
    }
    if let Some(toml::Value::Table(h)) = t.get_mut("heart") {
        walk(h, base_dir, run_dir, &abs);
    }
}

impl Study {
    /// Load and check a study file (no run starts before this has passed for every case).
    /// `out` is the study folder (case scenes are relocated into it).
    pub fn load(path: &Path, out: Option<&Path>) -> Result<Self, String> {
        // Absolute paths: the case scenes must not depend on where (or on which node) the study
        // is loaded, so that a case prepared by a Slurm task matches the driver's on --resume.
        let path = &std::path::absolute(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let (file, base_path) = read_study(path)?;
        let base = base_scene(path)?;
        let base_text = std::fs::read_to_string(&base_path)
            .map_err(|e| format!("{}: {e}", base_path.display()))?;
        let base_table: toml::Table = toml::from_str(&base_text)
            .map_err(|e| format!("{}: {}", base_path.display(), e.to_string().trim_end()))?;
        if file.cases.is_empty() {
            return Err(err(path, "case", "the study has no [[case]] tables"));
        }
        let mut names = HashSet::new();
        for (i, c) in file.cases.iter().enumerate() {
            if !valid_case_name(&c.name) {
                return Err(err(
                    path,
                    &format!("case[{i}].name"),
                    format!(
                        "{:?}: use letters, digits, '+', '-', '_' or '.' (not first)",
                        c.name
                    ),
                ));
            }
            if !names.insert(c.name.as_str()) {
                return Err(err(
                    path,
                    &format!("case[{i}].name"),
                    format!("{:?} is used by two cases", c.name),
                ));
            }
        }
        for (i, c) in file.cases.iter().enumerate() {
            if let Some(s) = &c.start_from {
                let j = file.cases.iter().position(|x| &x.name == s);
                if j.is_none_or(|j| j >= i) {
                    return Err(err(
                        path,
                        &format!("case[{i}].start_from"),
                        format!("{s:?} is not a case listed before {:?}", c.name),
                    ));
                }
            }
        }
        let r = &file.report;
        let control = r
            .control
            .clone()
            .unwrap_or_else(|| file.cases[0].name.clone());
        let mut listed: Vec<(String, &String)> = vec![("report.control".into(), &control)];
        for (k, n) in r.regression.iter().flatten().enumerate() {
            listed.push((format!("report.regression[{k}]"), n));
        }
        if let Some(x) = &r.xdiff_reference {
            listed.push(("report.xdiff_reference".into(), x));
        }
        for (k, n) in r.xdiff_cases.iter().enumerate() {
            listed.push((format!("report.xdiff_cases[{k}]"), n));
        }
        for (k, n) in r.strain_cases.iter().flatten().enumerate() {
            listed.push((format!("report.strain_cases[{k}]"), n));
        }
        if let Some(v) = &r.strain_cases
            && v.len() != 2
        {
            return Err(err(
                path,
                "report.strain_cases",
                format!("two cases are compared, got {}", v.len()),
            ));
        }
        if let Some(t) = r.strain_time
            && !(t >= 0.0 && t.is_finite())
        {
            return Err(err(
                path,
                "report.strain_time",
                format!("must be >= 0 s, got {t}"),
            ));
        }
        for (key, n) in listed {
            if !names.contains(n.as_str()) {
                return Err(err(path, &key, format!("{n:?} is not a case of the study")));
            }
        }
        if !r.xdiff_cases.is_empty() && r.xdiff_reference.is_none() {
            return Err(err(
                path,
                "report.xdiff_reference",
                "required with xdiff_cases",
            ));
        }

        // FMU model descriptions, for the `set` overrides.
        let mut mds = HashMap::new();
        let needs_md = !file.common.set.is_empty() || file.cases.iter().any(|c| !c.set.is_empty());
        if needs_md {
            for (i, f) in base.scene.fmu.iter().enumerate() {
                let md = read_model_description(&base.resolve(&f.path))
                    .map_err(|e| err(&base.path, &format!("fmu[{i}].path"), e))?;
                mds.insert(f.name.clone(), md);
            }
        }
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or("study".into());
        let out = match out {
            Some(o) => o.to_path_buf(),
            None => default_out(path, &file, &stem),
        };
        let out = std::path::absolute(&out).map_err(|e| format!("{}: {e}", out.display()))?;
        let mut cases = Vec::new();
        for (i, c) in file.cases.iter().enumerate() {
            let mut t = base_table.clone();
            let mut set = Vec::new();
            let mut overrides = Vec::new();
            for (label, ov) in [
                ("common".to_string(), &file.common.scene),
                (format!("case[{i}]"), &c.scene),
            ] {
                let mut l = Vec::new();
                leaves("", ov, &mut l);
                for (k, v) in l {
                    override_key(&mut t, &k, &v)
                        .map_err(|m| err(path, &format!("{label}.scene.{k}"), m))?;
                    overrides.push(format!("{k} = {v}"));
                }
            }
            for (label, ov) in [
                ("common".to_string(), &file.common.set),
                (format!("case[{i}]"), &c.set),
            ] {
                let mut l = Vec::new();
                leaves("", ov, &mut l);
                for (k, v) in l {
                    set.push(
                        check_set(&base, &mds, &k, &v)
                            .map_err(|m| err(path, &format!("{label}.set.{k}"), m))?,
                    );
                    overrides.push(format!("--set {k}={v}"));
                }
            }
            let case_dir = case_dir(&out, &c.name);
            relocate(&mut t, &base.path, &base.dir, &case_dir.join("run"));
            let scene_text = format!(
                "# Case {:?} of the study {}: the base scene {} with the case's overrides\n# (written by `cosim study`; relative paths made absolute).\n{}",
                c.name,
                path.display(),
                base.path.display(),
                toml::to_string(&t).map_err(|e| format!("case {}: {e}", c.name))?
            );
            let scene_path = case_dir.join("scene.toml");
            let ls = LoadedScene::from_str(&scene_text, &scene_path).map_err(|e| {
                err(
                    path,
                    &format!("case[{i}]"),
                    format!("the case's scene does not check: {e}"),
                )
            })?;
            let paper = match c.paper.as_deref() {
                Some("") => None,
                Some(p) => Some(PAPER_LA_SYSTOLE.iter().position(|r| r.0 == p).ok_or_else(
                    || {
                        err(
                            path,
                            &format!("case[{i}].paper"),
                            format!(
                                "{p:?} is not a row of tab:LASystole; rows: {}",
                                PAPER_LA_SYSTOLE.map(|r| r.0).join(", ")
                            ),
                        )
                    },
                )?),
                None => PAPER_LA_SYSTOLE.iter().position(|r| r.0 == c.name),
            };
            let rs = &ls.scene.run;
            let cycle = rs.cycle_length;
            let beats = cycle
                .map(|cl| (ls.end_time() - rs.start_time) / cl)
                .unwrap_or(1.0);
            cases.push(CasePlan {
                name: c.name.clone(),
                description: c.description.clone(),
                paper,
                start_from: c.start_from.clone(),
                scene_text,
                set,
                overrides,
                beats,
                t0: rs.start_time,
                cycle,
            });
        }
        Ok(Study {
            path: path.to_path_buf(),
            file,
            base,
            cases,
            control,
        })
    }

    /// The plan, one line per case (`cosim study --check`).
    pub fn describe(&self, out: &Path) -> String {
        let mut s = format!(
            "{}: {} case(s) on the base scene {}; study folder {}\n",
            self.path.display(),
            self.cases.len(),
            self.base.path.display(),
            out.display()
        );
        for c in &self.cases {
            let state = match case_state(out, c) {
                CaseState::Done => "finished",
                CaseState::Failed(_) => "failed, to rerun",
                CaseState::Changed => "changed since it ran",
                CaseState::Pending if resumable(out, c).is_some() => "to continue",
                CaseState::Pending => "to run",
            };
            s += &format!("  {} ({state}, {:.3} beats", c.name, c.beats);
            if let Some(f) = &c.start_from {
                s += &format!(", from {f}");
            }
            s += "):";
            if c.overrides.is_empty() {
                s += " the base scene";
            }
            s += &format!(" {}\n", c.overrides.join(", "));
        }
        s
    }

    pub fn case(&self, name: &str) -> Option<&CasePlan> {
        self.cases.iter().find(|c| c.name == name)
    }
}

/// The study file and the path of its base scene (which must exist).
fn read_study(path: &Path) -> Result<(StudyFile, PathBuf), String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let file: StudyFile = toml::from_str(&text)
        .map_err(|e| format!("{}: {}", path.display(), e.to_string().trim_end()))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let base_path = dir.join(&file.base);
    if !base_path.exists() {
        return Err(err(
            path,
            "base",
            format!("the base scene {} does not exist", base_path.display()),
        ));
    }
    Ok((file, base_path))
}

/// The base scene of a study file, loaded and checked.
pub fn base_scene(path: &Path) -> Result<LoadedScene, String> {
    let (_, base_path) = read_study(path)?;
    LoadedScene::load(&base_path)
        .map_err(|e| err(path, "base", format!("the base scene does not load: {e}")))
}

fn default_out(path: &Path, file: &StudyFile, stem: &str) -> PathBuf {
    match &file.output {
        Some(o) => {
            let d = path.parent().unwrap_or(Path::new("."));
            d.join(o)
        }
        None => PathBuf::from("results").join(stem),
    }
}

/// The study folder the study file asks for (`output`, else results/<stem>).
pub fn study_out(path: &Path) -> Result<PathBuf, String> {
    let (file, _) = read_study(path)?;
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or("study".into());
    Ok(default_out(path, &file, &stem))
}

pub fn case_dir(out: &Path, name: &str) -> PathBuf {
    out.join("cases").join(name)
}

/// Completion marker of a case (`done.toml`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Done {
    /// "ok", or "stopped" (the run exited 2: the coupling or its oscillation detector stopped it
    /// with a diagnosis; results up to it are kept, and the case counts as failed: a resumed
    /// study reruns it).
    pub status: String,
    pub exit_code: i32,
    pub wall_s: f64,
    /// Unix time (s) at which the case finished.
    pub finished_at: u64,
    /// How the case ran ("local" or "slurm job <id>").
    pub host: String,
    pub args: Vec<String>,
}

impl Done {
    pub fn read(dir: &Path) -> Option<Done> {
        let t = std::fs::read_to_string(dir.join("done.toml")).ok()?;
        toml::from_str(&t).ok()
    }
}

/// Write `path` atomically (a temporary file in the same folder, then rename).
pub fn write_atomic(path: &Path, data: &[u8]) -> Result<(), String> {
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    let mut f = std::fs::File::create(&tmp).map_err(|e| format!("{}: {e}", tmp.display()))?;
    f.write_all(data)
        .and_then(|_| f.sync_all())
        .map_err(|e| format!("{}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
}

/// How a case stands in the study folder.
#[derive(Debug, Clone, PartialEq)]
pub enum CaseState {
    /// Finished with these inputs: never recomputed.
    Done,
    /// Ended with this status other than "ok" (e.g. "stopped"): rerun on `--resume`.
    Failed(String),
    /// Finished, but the study file changed the case since: recomputed.
    Changed,
    /// Not finished (never started, or killed): continued from its last checkpoint when it has
    /// one with these inputs (`cosim run --resume`), else started.
    Pending,
}

/// Inputs of a case as stored beside its results (compared on `--resume`).
fn inputs_text(c: &CasePlan) -> String {
    format!("{}\n# --set\n# {}\n", c.scene_text, c.set.join("\n# "))
}

pub fn case_state(out: &Path, c: &CasePlan) -> CaseState {
    let d = case_dir(out, &c.name);
    let Some(done) = Done::read(&d) else {
        return CaseState::Pending;
    };
    match std::fs::read_to_string(d.join("inputs.toml")) {
        Ok(t) if t == inputs_text(c) && done.status == "ok" => CaseState::Done,
        Ok(t) if t == inputs_text(c) => CaseState::Failed(done.status),
        _ => CaseState::Changed,
    }
}

/// The results folder of an unfinished case that can continue from its checkpoint: same inputs,
/// a readable checkpoint (`cosim run --resume`).
fn resumable(out: &Path, c: &CasePlan) -> Option<PathBuf> {
    let d = case_dir(out, &c.name);
    if Done::read(&d).is_some() {
        return None;
    }
    let same = std::fs::read_to_string(d.join("inputs.toml")).is_ok_and(|t| t == inputs_text(c));
    let run = d.join("run");
    (same && crate::checkpoint::Checkpoint::read(&run).is_ok()).then_some(run)
}

/// The run folder whose saved state a case starts from (`start_from`): the named case's, when it
/// finished "ok" with a final checkpoint at the end of a beat (its limit cycle, or its last beat);
/// otherwise the case starts from its scene's initial state.
fn start_state(out: &Path, c: &CasePlan) -> Option<PathBuf> {
    let src = c.start_from.as_ref()?;
    let d = case_dir(out, src);
    let ok = Done::read(&d).is_some_and(|done| done.status == "ok");
    let run = d.join("run");
    let ck = crate::checkpoint::Checkpoint::read(&run).ok()?;
    (ok && ck.master.complete && ck.master.at_beat_end).then_some(run)
}

/// Keys of the four-chamber heart's `[heart]` table that do not change its unloaded reference
/// (the unloading is of the body without lesions, fmu-heart3d/src/fourchamber.rs).
const NOT_IN_UNLOADING: [&str; 4] = ["lesions", "scar", "atria", "case_activation"];
const SOLID_NOT_IN_UNLOADING: [&str; 3] = ["vtu_interval", "vtu_start", "reference"];

/// A four-chamber case started from another run (`from`, its `run/` folder) reuses that run's
/// unloaded reference (`fourchamber/unloaded_reference.bin`, the heart key
/// `heart.solid.reference`) instead of unloading again, when both scenes unload and differ only
/// in keys the unloading does not see (lesions, scar, atrial conductivity, output): the same
/// reference by construction, minutes of each case's initialization saved. The case's scene text
/// with the key, or None (the case then unloads itself; `inputs.toml` is unchanged either way).
pub fn shared_reference(case: &str, source: &str, from: &Path) -> Option<String> {
    let file = from.join("fourchamber").join("unloaded_reference.bin");
    if !file.is_file() {
        return None;
    }
    let strip = |text: &str| -> Option<toml::Table> {
        let t: toml::Table = toml::from_str(text).ok()?;
        let mut h = t.get("heart")?.as_table()?.clone();
        for k in NOT_IN_UNLOADING {
            h.remove(k);
        }
        let solid = h.get_mut("solid")?.as_table_mut()?;
        if solid.get("unloading").and_then(|v| v.as_bool()) != Some(true) {
            return None;
        }
        for k in SOLID_NOT_IN_UNLOADING {
            solid.remove(k);
        }
        Some(h)
    };
    let (a, b) = (strip(case)?, strip(source)?);
    if a != b {
        return None;
    }
    let mut t: toml::Table = toml::from_str(case).ok()?;
    let solid = t
        .get_mut("heart")?
        .as_table_mut()?
        .get_mut("solid")?
        .as_table_mut()?;
    if solid.contains_key("reference") {
        return None;
    }
    solid.insert(
        "reference".into(),
        toml::Value::String(file.to_string_lossy().into_owned()),
    );
    toml::to_string(&t).ok()
}

/// Write a case's folder (scene and inputs) afresh, removing any earlier partial results (a case
/// that can continue from its checkpoint keeps them).
fn prepare_case(out: &Path, c: &CasePlan) -> Result<PathBuf, String> {
    if resumable(out, c).is_some() {
        return Ok(case_dir(out, &c.name));
    }
    let d = case_dir(out, &c.name);
    if d.exists() {
        std::fs::remove_dir_all(&d).map_err(|e| format!("{}: {e}", d.display()))?;
    }
    std::fs::create_dir_all(&d).map_err(|e| format!("{}: {e}", d.display()))?;
    let shared = start_state(out, c).and_then(|from| {
        let src = std::fs::read_to_string(from.parent()?.join("scene.toml")).ok()?;
        shared_reference(&c.scene_text, &src, &from)
    });
    std::fs::write(
        d.join("scene.toml"),
        shared.as_deref().unwrap_or(&c.scene_text),
    )
    .map_err(|e| format!("{}: {e}", d.display()))?;
    std::fs::write(d.join("inputs.toml"), inputs_text(c))
        .map_err(|e| format!("{}: {e}", d.display()))?;
    Ok(d)
}

/// The `cosim run` arguments of a case: `--resume` of its results folder when it can continue
/// from a checkpoint, else its scene and overrides (with `--from` the `start_from` case's state).
fn run_args(out: &Path, c: &CasePlan) -> Vec<String> {
    let d = case_dir(out, &c.name);
    if let Some(run) = resumable(out, c) {
        return vec![
            "run".into(),
            "--resume".into(),
            run.to_string_lossy().into_owned(),
            "--quiet".into(),
        ];
    }
    let mut a = vec![
        "run".to_string(),
        d.join("scene.toml").to_string_lossy().into_owned(),
        "--out".into(),
        d.join("run").to_string_lossy().into_owned(),
        "--quiet".into(),
    ];
    for s in &c.set {
        a.push("--set".into());
        a.push(s.clone());
    }
    if let Some(from) = start_state(out, c) {
        a.push("--from".into());
        a.push(from.to_string_lossy().into_owned());
    }
    a
}

fn now_unix() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

fn cosim_exe() -> Result<PathBuf, String> {
    std::env::current_exe().map_err(|e| format!("cannot find the cosim executable: {e}"))
}

/// Start `cosim run` for a case, output to `run.log` (appended to when the case continues from
/// its checkpoint), `threads` worker threads. Returns the child and its arguments.
fn spawn_case(out: &Path, c: &CasePlan, threads: usize) -> Result<(Child, Vec<String>), String> {
    let args = run_args(out, c);
    let d = prepare_case(out, c)?;
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(d.join("run.log"))
        .map_err(|e| format!("{}: {e}", d.join("run.log").display()))?;
    let log2 = log.try_clone().map_err(|e| format!("{e}"))?;
    let mut cmd = Command::new(cosim_exe()?);
    cmd.args(&args)
        .env("RAYON_NUM_THREADS", threads.to_string())
        .env("OMP_NUM_THREADS", threads.to_string())
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(log2);
    die_with_parent(&mut cmd);
    let child = cmd
        .spawn()
        .map_err(|e| format!("starting case {}: {e}", c.name))?;
    // The running case's process id (to stop one case: kill $(cat DIR/cases/NAME/pid)).
    std::fs::write(d.join("pid"), format!("{}\n", child.id()))
        .map_err(|e| format!("{}: {e}", d.display()))?;
    Ok((child, args))
}

/// A case dies with the study that started it (however the study is killed), so that a resumed
/// study never races an orphaned run writing into the folder it restarts.
#[cfg(target_os = "linux")]
fn die_with_parent(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: prctl and getppid are async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        let parent = libc::getpid();
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The parent may have died before prctl took effect.
            if libc::getppid() != parent {
                return Err(std::io::Error::other("the study exited"));
            }
            Ok(())
        });
    }
}

#[cfg(not(target_os = "linux"))]
fn die_with_parent(_cmd: &mut Command) {}

/// Write the marker of a finished child (exit 0: ok; 2: stopped with a diagnosis, which counts
/// as failed); other exits leave the case unfinished. Returns the status.
fn finish_case(
    out: &Path,
    c: &CasePlan,
    code: Option<i32>,
    wall_s: f64,
    host: &str,
    args: Vec<String>,
) -> Result<Option<String>, String> {
    let status = match code {
        Some(0) => "ok",
        Some(2) => "stopped",
        _ => return Ok(None),
    };
    let done = Done {
        status: status.into(),
        exit_code: code.unwrap_or(-1),
        wall_s,
        finished_at: now_unix(),
        host: host.into(),
        args,
    };
    let t = toml::to_string(&done).map_err(|e| e.to_string())?;
    write_atomic(&case_dir(out, &c.name).join("done.toml"), t.as_bytes())?;
    Ok(Some(status.into()))
}

/// Last recorded time of a running case (the last full line of its timeseries.csv).
fn last_time(run_dir: &Path) -> Option<f64> {
    let mut f = std::fs::File::open(run_dir.join("timeseries.csv")).ok()?;
    let len = f.metadata().ok()?.len();
    let from = len.saturating_sub(8192);
    f.seek(SeekFrom::Start(from)).ok()?;
    let mut s = String::new();
    f.read_to_string(&mut s).ok()?;
    let body = s.strip_suffix('\n')?;
    let line = body.rsplit('\n').next()?;
    line.split(',').next()?.parse().ok()
}

/// Options of `cosim study`.
#[derive(Debug, Clone, Default)]
pub struct StudyOptions {
    pub out: Option<PathBuf>,
    pub jobs: Option<usize>,
    pub resume: bool,
    pub progress: bool,
}

/// What a study run did.
#[derive(Debug, Clone, Default)]
pub struct StudyOutcome {
    pub out: PathBuf,
    pub ran: Vec<String>,
    pub skipped: Vec<String>,
    pub failed: Vec<String>,
    /// A case was ended by a signal: the remaining cases were not started.
    pub interrupted: bool,
}

/// `DIR/study.lock`: one driver per study folder. Holds the driver's pid; a lock whose process is
/// gone (a killed driver) is taken over. Removed when dropped.
pub struct StudyLock(PathBuf);

impl StudyLock {
    pub fn take(out: &Path) -> Result<StudyLock, String> {
        std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
        let p = out.join("study.lock");
        for _ in 0..2 {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&p)
            {
                Ok(mut f) => {
                    write!(f, "{}", std::process::id()).map_err(|e| e.to_string())?;
                    return Ok(StudyLock(p));
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let pid: Option<i32> = std::fs::read_to_string(&p)
                        .ok()
                        .and_then(|t| t.trim().parse().ok());
                    // SAFETY: kill with signal 0 only checks that the process exists.
                    let alive = pid.is_some_and(|pid| unsafe { libc::kill(pid, 0) } == 0);
                    if alive {
                        return Err(format!(
                            "another cosim study (pid {}) is running on {}",
                            pid.unwrap_or_default(),
                            out.display()
                        ));
                    }
                    let _ = std::fs::remove_file(&p);
                }
                Err(e) => return Err(format!("{}: {e}", p.display())),
            }
        }
        Err(format!("{}: cannot take the lock", p.display()))
    }
}

impl Drop for StudyLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Decide which cases to run; refuse an existing study folder without `--resume`.
fn plan(study: &Study, out: &Path, resume: bool) -> Result<(Vec<usize>, Vec<String>), String> {
    let marker = out.join("study.toml");
    if marker.exists() && !resume {
        return Err(format!(
            "{} already holds a study: continue it with --resume, or remove it",
            out.display()
        ));
    }
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let text = std::fs::read_to_string(&study.path)
        .map_err(|e| format!("{}: {e}", study.path.display()))?;
    std::fs::write(&marker, text).map_err(|e| format!("{}: {e}", marker.display()))?;
    let mut todo = Vec::new();
    let mut skipped = Vec::new();
    for (i, c) in study.cases.iter().enumerate() {
        wait_for_previous_run(out, c)?;
        match case_state(out, c) {
            CaseState::Done => skipped.push(c.name.clone()),
            CaseState::Failed(st) => {
                eprintln!("case {}: {st} when it last ran (failed); rerunning", c.name);
                todo.push(i);
            }
            CaseState::Pending if resumable(out, c).is_some() => {
                eprintln!(
                    "case {}: unfinished; continuing from its checkpoint",
                    c.name
                );
                todo.push(i);
            }
            CaseState::Changed => {
                eprintln!(
                    "case {}: its inputs changed since it ran; recomputing",
                    c.name
                );
                todo.push(i);
            }
            CaseState::Pending => todo.push(i),
        }
    }
    Ok((todo, skipped))
}

/// How long a resumed study waits for a killed study's case to finish (see below).
const ORPHAN_WAIT: Duration = Duration::from_secs(900);

/// The case's last run, if still alive, is waited for: a study killed while a case runs takes
/// the case down with SIGTERM (`die_with_parent`), and `cosim run` then finishes its current
/// communication step and saves its state, which takes up to a step's wall time (tens of
/// seconds on the four-chamber heart, `master/tests/study_fourchamber.rs`). A resumed study
/// starting meanwhile would race it. The process is recognised by the pid file and by its
/// command line naming this case's folder as this study names it (Linux /proc; elsewhere, or
/// with another spelling of `--out`, no wait).
fn wait_for_previous_run(out: &Path, c: &CasePlan) -> Result<(), String> {
    let d = case_dir(out, &c.name);
    let Some(pid) = std::fs::read_to_string(d.join("pid"))
        .ok()
        .and_then(|t| t.trim().parse::<u32>().ok())
    else {
        return Ok(());
    };
    // the case's arguments name its folder as this study names it (`case_args`)
    let needle = d.join("").to_string_lossy().into_owned();
    let ours = || {
        std::fs::read(format!("/proc/{pid}/cmdline")).is_ok_and(|b| {
            let s = String::from_utf8_lossy(&b);
            s.contains("cosim") && s.contains(&needle)
        })
    };
    if pid == std::process::id() || !ours() {
        return Ok(());
    }
    eprintln!(
        "case {}: its previous run (pid {pid}) is still finishing its step; waiting for it",
        c.name
    );
    let t0 = Instant::now();
    while ours() {
        if t0.elapsed() > ORPHAN_WAIT {
            return Err(format!(
                "case {}: its previous run (pid {pid}) is still running after {} s; stop it (kill {pid}) and resume",
                c.name,
                ORPHAN_WAIT.as_secs()
            ));
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    Ok(())
}

fn cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Run the study's unfinished cases as local `cosim run` processes, then write the summary.
pub fn run_local(study: &Study, opts: &StudyOptions) -> Result<StudyOutcome, String> {
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| study_out(&study.path).unwrap_or_else(|_| "results/study".into()));
    let _lock = StudyLock::take(&out)?;
    let (todo, skipped) = plan(study, &out, opts.resume)?;
    let n_cores = cores();
    let jobs = opts.jobs.unwrap_or(n_cores).max(1).min(todo.len().max(1));
    let threads = (n_cores / jobs).max(1);
    if jobs > n_cores {
        eprintln!("note: {jobs} jobs on {n_cores} cores oversubscribe the machine");
    }
    let mut outcome = StudyOutcome {
        out: out.clone(),
        skipped,
        ..Default::default()
    };
    let tty = opts.progress && std::io::IsTerminal::is_terminal(&std::io::stderr());
    let multi = indicatif::MultiProgress::new();
    let main = if tty {
        let pb = multi.add(indicatif::ProgressBar::new(study.cases.len() as u64));
        pb.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} cases | {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        pb.set_position(outcome.skipped.len() as u64);
        Some(pb)
    } else {
        None
    };
    if !outcome.skipped.is_empty() {
        let m = format!(
            "{} case(s) already finished, not recomputed: {}",
            outcome.skipped.len(),
            outcome.skipped.join(", ")
        );
        match &main {
            Some(pb) => pb.println(m),
            None => eprintln!("{m}"),
        }
    }
    struct Running {
        i: usize,
        child: Child,
        args: Vec<String>,
        t0: Instant,
        bar: Option<indicatif::ProgressBar>,
    }
    let mut queue: Vec<usize> = todo.clone();
    let mut running: Vec<Running> = Vec::new();
    let mut finished: HashSet<String> = outcome.skipped.iter().cloned().collect();
    let mut failed: HashSet<String> = HashSet::new();
    let say = |main: &Option<indicatif::ProgressBar>, m: String| match main {
        Some(pb) => pb.println(m),
        None => eprintln!("{m}"),
    };
    while !queue.is_empty() || !running.is_empty() {
        // Start cases whose start_from case is finished (or failed: then they start fresh).
        let mut k = 0;
        while running.len() < jobs && k < queue.len() {
            let c = &study.cases[queue[k]];
            let ready = c
                .start_from
                .as_ref()
                .is_none_or(|s| finished.contains(s) || failed.contains(s));
            if !ready {
                k += 1;
                continue;
            }
            let i = queue.remove(k);
            let c = &study.cases[i];
            let (child, args) = spawn_case(&out, c, threads)?;
            let bar = main.as_ref().map(|_| {
                let pb = multi.add(indicatif::ProgressBar::new(
                    (c.beats * 100.0).round().max(1.0) as u64,
                ));
                pb.set_style(
                    indicatif::ProgressStyle::with_template("  {prefix:14} {bar:24} {msg}")
                        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
                );
                pb.set_prefix(c.name.clone());
                pb
            });
            if main.is_none() {
                eprintln!("case {} started ({} threads)", c.name, threads);
            }
            running.push(Running {
                i,
                child,
                args,
                t0: Instant::now(),
                bar,
            });
        }
        std::thread::sleep(Duration::from_millis(100));
        let mut r = 0;
        while r < running.len() {
            let run = &mut running[r];
            let c = &study.cases[run.i];
            if let Some(pb) = &run.bar
                && let Some(t) = last_time(&case_dir(&out, &c.name).join("run"))
            {
                let b = c.cycle.map(|cl| (t - c.t0) / cl).unwrap_or(0.0);
                pb.set_position((b * 100.0).round() as u64);
                let of = c.beats.ceil().max(1.0);
                pb.set_message(format!(
                    "beat {:.0}/{of:.0}, t = {t:.3} s",
                    (b.floor() + 1.0).min(of)
                ));
            }
            match run.child.try_wait() {
                Ok(None) => r += 1,
                Ok(Some(st)) => {
                    let wall = run.t0.elapsed().as_secs_f64();
                    let run = running.remove(r);
                    if let Some(pb) = run.bar {
                        pb.finish_and_clear();
                        multi.remove(&pb);
                    }
                    let status = finish_case(&out, c, st.code(), wall, "local", run.args)?;
                    match status {
                        Some(s) => {
                            say(&main, format!("case {}: {s} in {wall:.1} s", c.name));
                            finished.insert(c.name.clone());
                            outcome.ran.push(c.name.clone());
                            if s != "ok" {
                                outcome.failed.push(c.name.clone());
                            }
                        }
                        None => {
                            // Ended by a signal (or exit 128 + signal after a clean stop on one):
                            // someone is stopping the study, so start nothing more.
                            let signalled = st.code().is_none_or(|c| c >= 128);
                            say(
                                &main,
                                format!(
                                    "case {}: {} ({st}); see {}",
                                    c.name,
                                    if signalled { "interrupted" } else { "failed" },
                                    case_dir(&out, &c.name).join("run.log").display()
                                ),
                            );
                            if signalled && !queue.is_empty() {
                                say(
                                    &main,
                                    format!(
                                        "not starting the {} remaining case(s); continue with --resume",
                                        queue.len()
                                    ),
                                );
                                queue.clear();
                            }
                            outcome.interrupted |= signalled;
                            failed.insert(c.name.clone());
                            outcome.failed.push(c.name.clone());
                        }
                    }
                    if let Some(pb) = &main {
                        pb.inc(1);
                    }
                }
                Err(e) => return Err(format!("waiting for case {}: {e}", c.name)),
            }
        }
    }
    if let Some(pb) = main {
        pb.finish_and_clear();
    }
    write_summary(study, &out)?;
    Ok(outcome)
}

/// Run one case in the foreground (what each Slurm array task does); a finished case is skipped.
pub fn run_one(study: &Study, out: &Path, name: &str, host: &str) -> Result<String, String> {
    let c = study.case(name).ok_or_else(|| {
        format!(
            "{}: no case {name:?}; cases: {}",
            study.path.display(),
            study
                .cases
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )
    })?;
    if case_state(out, c) == CaseState::Done {
        return Ok("already finished".into());
    }
    let threads = ["SLURM_CPUS_PER_TASK", "RAYON_NUM_THREADS"]
        .iter()
        .find_map(|v| std::env::var(v).ok()?.parse().ok())
        .unwrap_or_else(cores);
    let t0 = Instant::now();
    let (mut child, args) = spawn_case(out, c, threads)?;
    let st = child.wait().map_err(|e| format!("case {name}: {e}"))?;
    let wall = t0.elapsed().as_secs_f64();
    match finish_case(out, c, st.code(), wall, host, args)? {
        Some(s) => Ok(format!("{s} in {wall:.1} s")),
        None => Err(format!(
            "case {name} failed ({st}); see {}",
            case_dir(out, name).join("run.log").display()
        )),
    }
}

/// Options of the Slurm submission.
#[derive(Debug, Clone, Default)]
pub struct SlurmOptions {
    /// At most this many array tasks at once (`--array=...%N`).
    pub jobs: Option<usize>,
    /// CPUs per task (default 1 per case).
    pub cpus_per_task: Option<usize>,
    /// Seconds between squeue polls.
    pub poll_s: f64,
}

fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

/// The job-array script of the pending cases (task k runs line k+1 of `cases.txt`).
pub fn slurm_script(
    study: &Study,
    out: &Path,
    n: usize,
    jobs: Option<usize>,
    cpus: usize,
) -> Result<String, String> {
    let exe = std::path::absolute(cosim_exe()?).map_err(|e| e.to_string())?;
    let file = std::path::absolute(&study.path).map_err(|e| e.to_string())?;
    let out = std::path::absolute(out).map_err(|e| e.to_string())?;
    let sl = out.join("slurm");
    let limit = jobs.map(|j| format!("%{j}")).unwrap_or_default();
    let stem = study
        .path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or("study".into());
    Ok(format!(
        "#!/bin/bash\n\
# Slurm job array of the study {file}: one task per unfinished case (written by `cosim study --slurm`).\n\
#SBATCH --job-name=cosim-{stem}\n\
#SBATCH --array=0-{last}{limit}\n\
#SBATCH --ntasks=1\n\
#SBATCH --cpus-per-task={cpus}\n\
#SBATCH --output={log}/%A_%a.out\n\
set -euo pipefail\n\
CASE=$(sed -n \"$((SLURM_ARRAY_TASK_ID + 1))p\" {cases})\n\
export RAYON_NUM_THREADS=${{SLURM_CPUS_PER_TASK:-{cpus}}}\n\
exec {exe} study {file_q} --out {out_q} --case \"$CASE\"\n",
        file = file.display(),
        last = n.saturating_sub(1),
        log = sl.display(),
        cases = sh_quote(&sl.join("cases.txt").to_string_lossy()),
        exe = sh_quote(&exe.to_string_lossy()),
        file_q = sh_quote(&file.to_string_lossy()),
        out_q = sh_quote(&out.to_string_lossy()),
    ))
}

/// Submit the unfinished cases as a Slurm job array (`sbatch`), wait for it (`squeue`), then
/// write the summary. Cases are run by `cosim study FILE --out DIR --case NAME` on the nodes, so
/// the study folder must be on a file system the nodes share.
pub fn run_slurm(
    study: &Study,
    opts: &StudyOptions,
    sopts: &SlurmOptions,
) -> Result<StudyOutcome, String> {
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| study_out(&study.path).unwrap_or_else(|_| "results/study".into()));
    let _lock = StudyLock::take(&out)?;
    let (todo, skipped) = plan(study, &out, opts.resume)?;
    let mut outcome = StudyOutcome {
        out: out.clone(),
        skipped,
        ..Default::default()
    };
    if !outcome.skipped.is_empty() {
        eprintln!(
            "{} case(s) already finished, not recomputed: {}",
            outcome.skipped.len(),
            outcome.skipped.join(", ")
        );
    }
    let sl = out.join("slurm");
    // Waves: a case whose start_from case is also to run goes into a later job array, submitted
    // when the earlier one has left the queue (so it starts from that case's saved state).
    let mut remaining = todo.clone();
    while !remaining.is_empty() {
        let names_left: HashSet<&str> = remaining
            .iter()
            .map(|&i| study.cases[i].name.as_str())
            .collect();
        let (wave, later): (Vec<usize>, Vec<usize>) = remaining.iter().partition(|&&i| {
            study.cases[i]
                .start_from
                .as_deref()
                .is_none_or(|s| !names_left.contains(s))
        });
        remaining = later;
        let todo = wave;
        if todo.is_empty() {
            break;
        }
        std::fs::create_dir_all(&sl).map_err(|e| format!("{}: {e}", sl.display()))?;
        let names: Vec<&str> = todo.iter().map(|&i| study.cases[i].name.as_str()).collect();
        std::fs::write(sl.join("cases.txt"), names.join("\n") + "\n")
            .map_err(|e| format!("{}: {e}", sl.display()))?;
        let cpus = sopts.cpus_per_task.unwrap_or(1).max(1);
        let script = slurm_script(study, &out, todo.len(), sopts.jobs, cpus)?;
        let sp = sl.join("study.sbatch");
        std::fs::write(&sp, script).map_err(|e| format!("{}: {e}", sp.display()))?;
        let o = Command::new("sbatch")
            .arg("--parsable")
            .arg(&sp)
            .output()
            .map_err(|e| format!("sbatch: {e} (is Slurm installed and on PATH?)"))?;
        if !o.status.success() {
            return Err(format!(
                "sbatch {} failed: {}",
                sp.display(),
                String::from_utf8_lossy(&o.stderr).trim()
            ));
        }
        let id = String::from_utf8_lossy(&o.stdout)
            .trim()
            .split(';')
            .next()
            .unwrap_or_default()
            .to_string();
        eprintln!(
            "submitted {} case(s) as Slurm job array {id} ({})",
            todo.len(),
            sp.display()
        );
        std::fs::write(sl.join("job_id"), format!("{id}\n"))
            .map_err(|e| format!("{}: {e}", sl.display()))?;
        let poll = Duration::from_secs_f64(sopts.poll_s.max(0.1));
        let mut last_done = usize::MAX;
        let mut squeue_errors = 0;
        loop {
            let q = Command::new("squeue")
                .args(["-h", "-j", &id, "-o", "%i %T"])
                .output()
                .map_err(|e| format!("squeue: {e}"))?;
            let text = String::from_utf8_lossy(&q.stdout).to_string();
            let n_done = todo
                .iter()
                .filter(|&&i| Done::read(&case_dir(&out, &study.cases[i].name)).is_some())
                .count();
            if n_done != last_done && opts.progress {
                eprintln!(
                    "slurm job {id}: {n_done}/{} case(s) finished, {} task(s) queued or running",
                    todo.len(),
                    text.lines().filter(|l| !l.trim().is_empty()).count()
                );
                last_done = n_done;
            }
            // The job has left the queue: squeue prints nothing, or (once the controller has
            // forgotten it) fails with "Invalid job id". Other failures (controller busy) retry.
            let gone = if q.status.success() {
                text.trim().is_empty()
            } else {
                let e = String::from_utf8_lossy(&q.stderr);
                squeue_errors += 1;
                if squeue_errors > 150 {
                    return Err(format!("squeue -j {id} keeps failing: {}", e.trim()));
                }
                e.contains("Invalid job id")
            };
            if gone {
                break;
            }
            std::thread::sleep(poll);
        }
    }
    {
        for &i in &todo {
            let c = &study.cases[i];
            match Done::read(&case_dir(&out, &c.name)) {
                Some(d) => {
                    outcome.ran.push(c.name.clone());
                    if d.status != "ok" {
                        outcome.failed.push(c.name.clone());
                    }
                }
                None => {
                    eprintln!(
                        "case {}: no completion marker after the Slurm job (see {}/*.out and {})",
                        c.name,
                        sl.display(),
                        case_dir(&out, &c.name).join("run.log").display()
                    );
                    outcome.failed.push(c.name.clone());
                }
            }
        }
    }
    write_summary(study, &out)?;
    Ok(outcome)
}

// ---------------------------------------------------------------------------------------------
// Summary

/// Ordinary least squares y = a + b x: (a, b, R^2).
pub fn linear_regression(x: &[f64], y: &[f64]) -> Option<(f64, f64, f64)> {
    let n = x.len();
    if n < 3 || y.len() != n {
        return None;
    }
    let mx = x.iter().sum::<f64>() / n as f64;
    let my = y.iter().sum::<f64>() / n as f64;
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let syy: f64 = y.iter().map(|b| (b - my).powi(2)).sum();
    if sxx <= 0.0 || syy <= 0.0 {
        return None;
    }
    let b = sxy / sxx;
    let a = my - b * mx;
    let ss_res: f64 = x.iter().zip(y).map(|(p, q)| (q - a - b * p).powi(2)).sum();
    Some((a, b, 1.0 - ss_res / syy))
}

/// One row of the summary (None: the scene's outputs do not allow it).
#[derive(Debug, Clone, Default)]
pub struct Row {
    pub case: String,
    pub status: String,
    pub la_sv: Option<f64>,
    pub la_ef: Option<f64>,
    pub d_ef: Option<f64>,
    pub at: Option<f64>,
    pub it: Option<f64>,
    pub lv_edv: Option<f64>,
    pub lv_esv: Option<f64>,
    pub lv_sv: Option<f64>,
    pub lv_ef: Option<f64>,
    pub lv_p_peak: Option<f64>,
    pub ra_sv: Option<f64>,
    pub ra_dv_control: Option<f64>,
    pub avpd_mitral_atrial: Option<f64>,
    pub avpd_mitral_ventricular: Option<f64>,
    pub avpd_tricuspid_atrial: Option<f64>,
    pub avpd_tricuspid_ventricular: Option<f64>,
    pub beats: Option<f64>,
    pub beats_to_limit_cycle: Option<f64>,
    pub wall_s: Option<f64>,
    pub xdiff_p_la: Option<f64>,
    pub xdiff_v_la: Option<f64>,
    pub paper: Option<usize>,
}

/// The summary's columns, in order (summary.csv's header).
pub const COLUMNS: [&str; 29] = [
    "case",
    "status",
    "LA_SV_mL",
    "LA_EF_pct",
    "dEF_pp",
    "AT_pct",
    "IT_pct",
    "LV_EDV_mL",
    "LV_ESV_mL",
    "LV_SV_mL",
    "LV_EF_pct",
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
    "xdiff_p_LA_max",
    "xdiff_V_LA_max",
    "paper_case",
    "paper_LA_SV_mL",
    "paper_LA_EF_pct",
    "paper_dEF_pp",
    "paper_AT_pct",
    "paper_IT_pct",
];

/// What the results folder of one case gives.
struct CaseData {
    meta: Meta,
    ts: Table,
    metrics: report::ChamberMetrics,
}

impl CaseData {
    fn load(dir: &Path) -> Option<CaseData> {
        let (meta, metrics) = report::folder_metrics(dir).ok()?;
        let ts = Table::read(&dir.join("timeseries.csv")).ok()?;
        Some(CaseData { meta, ts, metrics })
    }
    fn last(&self, chamber: &str) -> Option<BeatMetrics> {
        self.metrics
            .iter()
            .find(|(c, _)| c == chamber)
            .and_then(|(_, m)| m.last().copied())
    }
    fn heart(&self) -> String {
        self.meta.heart.clone().unwrap_or("heart".into())
    }
    /// Start of the last full beat.
    fn last_beat(&self) -> Option<(f64, f64)> {
        let c = self.meta.cycle_length?;
        let n = self.last("LV").or(self.last("LA"))?.beat;
        Some((self.meta.start_time + (n - 1) as f64 * c, c))
    }
    /// A column over the last full beat, against the time in the beat.
    fn beat_trace(&self, col: &str) -> Option<(Vec<f64>, Vec<f64>)> {
        let (s, c) = self.last_beat()?;
        let t = self.ts.col("time")?;
        let y = self.ts.col(col)?;
        let eps = 1e-9 * c;
        let (mut tt, mut yy) = (Vec::new(), Vec::new());
        for i in 0..t.len() {
            if t[i] >= s - eps && t[i] <= s + c + eps {
                tt.push(t[i] - s);
                yy.push(y[i]);
            }
        }
        (tt.len() >= 2).then_some((tt, yy))
    }
    /// AT and IT (%) from the case's results when the heart reports them: a `lesions.toml`
    /// (`AT_pct`, `IT_pct`) in the results folder, else the last value of the outputs
    /// `<heart>.AT_pct` and `<heart>.IT_pct`.
    fn at_it(&self, dir: &Path) -> (Option<f64>, Option<f64>) {
        #[derive(Deserialize)]
        struct L {
            #[serde(rename = "AT_pct")]
            at: Option<f64>,
            #[serde(rename = "IT_pct")]
            it: Option<f64>,
        }
        if let Ok(t) = std::fs::read_to_string(dir.join("lesions.toml"))
            && let Ok(l) = toml::from_str::<L>(&t)
        {
            return (l.at, l.it);
        }
        let h = self.heart();
        let last = |c: &str| {
            self.ts
                .col(&format!("{h}.{c}"))
                .and_then(|v| v.last().copied())
                .filter(|x| x.is_finite())
        };
        (last("AT_pct"), last("IT_pct"))
    }
}

/// Linear interpolation of (t, y) at s (t increasing).
fn interp(t: &[f64], y: &[f64], s: f64) -> f64 {
    match t.iter().position(|&x| x >= s) {
        Some(0) => y[0],
        Some(i) => {
            let w = (s - t[i - 1]) / (t[i] - t[i - 1]).max(1e-300);
            y[i - 1] + w * (y[i] - y[i - 1])
        }
        None => *y.last().unwrap_or(&f64::NAN),
    }
}

/// max over the beat of |x - x_ref| / scale, x_ref sampled at x's times in the beat.
fn max_dev(a: &(Vec<f64>, Vec<f64>), r: &(Vec<f64>, Vec<f64>), scale: f64) -> f64 {
    a.0.iter()
        .zip(&a.1)
        .map(|(&t, &y)| ((y - interp(&r.0, &r.1, t)) / scale).abs())
        .fold(0.0, f64::max)
}

fn extremes_in(tr: &(Vec<f64>, Vec<f64>), lo: f64, hi: f64) -> (Option<f64>, Option<f64>) {
    let v: Vec<f64> =
        tr.0.iter()
            .zip(&tr.1)
            .filter(|(t, _)| **t >= lo && **t <= hi)
            .map(|(_, y)| *y)
            .filter(|y| y.is_finite())
            .collect();
    if v.is_empty() {
        return (None, None);
    }
    (
        Some(v.iter().copied().fold(f64::MAX, f64::min)),
        Some(v.iter().copied().fold(f64::MIN, f64::max)),
    )
}

/// The rows of the summary, from the case folders of `out`.
pub fn summary_rows(study: &Study, out: &Path) -> Vec<Row> {
    let data: BTreeMap<String, (Option<CaseData>, Option<Done>)> = study
        .cases
        .iter()
        .map(|c| {
            let d = case_dir(out, &c.name);
            (
                c.name.clone(),
                (CaseData::load(&d.join("run")), Done::read(&d)),
            )
        })
        .collect();
    let ctrl = data.get(&study.control).and_then(|x| x.0.as_ref());
    let ctrl_la_ef = ctrl.and_then(|d| d.last("LA")).map(|m| m.a_ef);
    let ctrl_ra = ctrl.and_then(|d| d.beat_trace(&format!("{}.V_RA", d.heart())));
    let xref = study.file.report.xdiff_reference.as_ref().and_then(|r| {
        let d = data.get(r)?.0.as_ref()?;
        Some((
            d.beat_trace("p_LA")?,
            d.beat_trace(&format!("{}.V_LA", d.heart()))?,
        ))
    });
    let mut rows = Vec::new();
    for c in &study.cases {
        let (cd, done) = &data[&c.name];
        let mut r = Row {
            case: c.name.clone(),
            status: match done {
                Some(d) => d.status.clone(),
                None if case_dir(out, &c.name).exists() => "unfinished".into(),
                None => "not run".into(),
            },
            wall_s: done.as_ref().map(|d| d.wall_s),
            paper: c.paper,
            ..Default::default()
        };
        if let Some(d) = cd {
            let h = d.heart();
            if let Some(m) = d.last("LA") {
                r.la_sv = Some(m.a_sv).filter(|x| x.is_finite());
                r.la_ef = Some(m.a_ef).filter(|x| x.is_finite());
                r.d_ef = ctrl_la_ef.zip(r.la_ef).map(|(a, b)| a - b);
            }
            if let Some(m) = d.last("LV") {
                r.lv_edv = Some(m.edv);
                r.lv_esv = Some(m.esv);
                r.lv_sv = Some(m.sv);
                r.lv_ef = Some(m.ef);
                r.lv_p_peak = Some(m.p_max);
            }
            if let Some(m) = d.last("RA") {
                r.ra_sv = Some(m.sv);
            }
            if let (Some(a), Some(b)) = (d.beat_trace(&format!("{h}.V_RA")), &ctrl_ra) {
                r.ra_dv_control = Some(max_dev(&a, b, 1.0));
            }
            let (at, it) = d.at_it(&case_dir(out, &c.name).join("run"));
            r.at = at;
            r.it = it;
            // AVPD (fig:AVPD): the extreme towards the atria in atrial systole (stimulus to
            // stimulus + window), towards the apex over the rest of the beat.
            if let Some(cl) = d.meta.cycle_length {
                let a0 = d.meta.atrial_systole_start;
                let a1 = a0 + d.meta.atrial_systole_window.unwrap_or(cl / 3.0);
                for (cols, atr, ven) in [
                    (
                        AVPD_COLUMNS[1].1,
                        &mut r.avpd_mitral_atrial,
                        &mut r.avpd_mitral_ventricular,
                    ),
                    (
                        AVPD_COLUMNS[0].1,
                        &mut r.avpd_tricuspid_atrial,
                        &mut r.avpd_tricuspid_ventricular,
                    ),
                ] {
                    // the first of the columns the heart reports that is not zero throughout
                    let tr = cols.iter().find_map(|c| {
                        d.beat_trace(&format!("{h}.{c}"))
                            .filter(|tr| tr.1.iter().any(|x| *x != 0.0))
                    });
                    if let Some(tr) = tr {
                        *atr = extremes_in(&tr, a0, a1).1;
                        *ven = extremes_in(&tr, a1, cl).0;
                    }
                }
                r.beats = Some(((d.meta.end_time - d.meta.start_time) / cl * 1e6).round() / 1e6);
                r.beats_to_limit_cycle = d
                    .meta
                    .limit_cycle_at
                    .map(|t| ((t - d.meta.start_time) / cl).round());
            }
            if let Some((rp, rv)) = &xref
                && study.file.report.xdiff_cases.contains(&c.name)
            {
                let max_abs = |x: Option<Vec<(f64, f64)>>| {
                    x.map(|v| v.iter().map(|p| p.1.abs()).fold(0.0, f64::max))
                };
                r.xdiff_p_la = max_abs(d.beat_trace("p_LA").and_then(|x| xdiff_trace(&x, rp)));
                r.xdiff_v_la = max_abs(
                    d.beat_trace(&format!("{h}.V_LA"))
                        .and_then(|x| xdiff_trace(&x, rv)),
                );
            }
        }
        rows.push(r);
    }
    rows
}

fn cell(x: Option<f64>) -> String {
    x.filter(|v| v.is_finite())
        .map(|v| format!("{v:.4}"))
        .unwrap_or_default()
}

fn md_cell(x: Option<f64>) -> String {
    x.filter(|v| v.is_finite())
        .map(|v| format!("{v:.2}"))
        .unwrap_or("-".into())
}

impl Row {
    fn values(&self) -> Vec<String> {
        let p = self.paper.map(|i| PAPER_LA_SYSTOLE[i]);
        vec![
            self.case.clone(),
            self.status.clone(),
            cell(self.la_sv),
            cell(self.la_ef),
            cell(self.d_ef),
            cell(self.at),
            cell(self.it),
            cell(self.lv_edv),
            cell(self.lv_esv),
            cell(self.lv_sv),
            cell(self.lv_ef),
            cell(self.lv_p_peak),
            cell(self.ra_sv),
            cell(self.ra_dv_control),
            cell(self.avpd_mitral_atrial),
            cell(self.avpd_mitral_ventricular),
            cell(self.avpd_tricuspid_atrial),
            cell(self.avpd_tricuspid_ventricular),
            cell(self.beats),
            cell(self.beats_to_limit_cycle),
            cell(self.wall_s),
            cell(self.xdiff_p_la),
            cell(self.xdiff_v_la),
            p.map(|r| r.0.to_string()).unwrap_or_default(),
            cell(p.map(|r| r.1)),
            cell(p.map(|r| r.2)),
            cell(p.map(|r| r.3)),
            cell(p.map(|r| r.4)),
            cell(p.map(|r| r.5)),
        ]
    }
}

/// The Delta EF regressions (on IT, on AT) over the study's regression cases, when they have the
/// data: (x name, points (x, dEF, case), fit).
type Regression = (
    &'static str,
    Vec<(f64, f64, String)>,
    Option<(f64, f64, f64)>,
);

fn regressions(study: &Study, rows: &[Row]) -> Vec<Regression> {
    let members: Vec<&Row> = rows
        .iter()
        .filter(|r| match &study.file.report.regression {
            Some(l) => l.contains(&r.case),
            None => r.case != study.control,
        })
        .collect();
    let mut out = Vec::new();
    for (name, get) in [
        ("IT", (|r: &Row| r.it) as fn(&Row) -> Option<f64>),
        ("AT", |r: &Row| r.at),
    ] {
        let pts: Vec<(f64, f64, String)> = members
            .iter()
            .filter_map(|r| Some((get(r)?, r.d_ef?, r.case.clone())))
            .collect();
        let x: Vec<f64> = pts.iter().map(|p| p.0).collect();
        let y: Vec<f64> = pts.iter().map(|p| p.1).collect();
        let fit = linear_regression(&x, &y);
        out.push((name, pts, fit));
    }
    out
}

/// Write summary.csv, summary.md and the plots of a study folder.
pub fn write_summary(study: &Study, out: &Path) -> Result<(), String> {
    let rows = summary_rows(study, out);
    let mut csv = COLUMNS.join(",") + "\n";
    for r in &rows {
        csv += &r.values().join(",");
        csv += "\n";
    }
    write_atomic(&out.join("summary.csv"), csv.as_bytes())?;

    let name = study
        .path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut md = format!("# Study {name}\n\n");
    if let Some(d) = &study.file.description {
        md += &format!("{}\n\n", d.trim());
    }
    md += &format!(
        "- study file: `{}`\n- base scene: `{}`\n- control (Delta EF = EF_LA(control) - EF_LA(case)): {}\n- every value is from the last full beat of the case's run; `-`: the scene's outputs do not give it (or the case did not finish)\n\n",
        study.path.display(),
        study.base.path.display(),
        study.control
    );
    md += "## Left atrium beside tab:LASystole\n\nOurs / paper (the paper's numbers where it has the case).\n\n| case | status | LA SV (mL) | LA EF (%) | Delta EF (pp) | AT (%) | IT (%) |\n| --- | --- | --- | --- | --- | --- | --- |\n";
    for r in &rows {
        let p = r.paper.map(|i| PAPER_LA_SYSTOLE[i]);
        let pair = |a: Option<f64>, b: Option<f64>| match b {
            Some(b) => format!("{} / {b:.2}", md_cell(a)),
            None => md_cell(a),
        };
        md += &format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            r.case,
            r.status,
            pair(r.la_sv, p.map(|x| x.1)),
            pair(r.la_ef, p.map(|x| x.2)),
            pair(r.d_ef, p.map(|x| x.3)),
            pair(r.at, p.map(|x| x.4)),
            pair(r.it, p.map(|x| x.5)),
        );
    }
    md += "\n## Ventricles, right atrium, AVPD, runs\n\n| case | LV EDV (mL) | LV ESV (mL) | LV SV (mL) | LV EF (%) | peak p_LV (mmHg) | RA SV (mL) | max abs(V_RA - V_RA control) (mL) | mitral AVPD atrial / ventricular (mm) | tricuspid AVPD atrial / ventricular (mm) | beats | beats to limit cycle | wall (s) |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
    for r in &rows {
        md += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} / {} | {} / {} | {} | {} | {} |\n",
            r.case,
            md_cell(r.lv_edv),
            md_cell(r.lv_esv),
            md_cell(r.lv_sv),
            md_cell(r.lv_ef),
            md_cell(r.lv_p_peak),
            md_cell(r.ra_sv),
            md_cell(r.ra_dv_control),
            md_cell(r.avpd_mitral_atrial),
            md_cell(r.avpd_mitral_ventricular),
            md_cell(r.avpd_tricuspid_atrial),
            md_cell(r.avpd_tricuspid_ventricular),
            md_cell(r.beats),
            r.beats_to_limit_cycle
                .map(|b| format!("{b:.0}"))
                .unwrap_or("not reached".into()),
            md_cell(r.wall_s),
        );
    }
    let regs = regressions(study, &rows);
    md += "\n## Delta EF against inactive (IT) and ablated (AT) tissue (fig:correlation)\n\n";
    let mut any_fit = false;
    for (n, pts, fit) in &regs {
        let paper = if *n == "IT" { PAPER_R2_IT } else { PAPER_R2_AT };
        match fit {
            Some((a, b, r2)) => {
                any_fit = true;
                md += &format!(
                    "- Delta EF = {a:.3} + {b:.3} {n}: R^2 = {r2:.3} over {} cases (paper: R^2 = {paper:.2})\n",
                    pts.len()
                );
            }
            None => {
                md += &format!(
                    "- on {n}: not available ({} case(s) with Delta EF and {n}; the heart reports {n} as `lesions.toml` or the output `{n}_pct`)\n",
                    pts.len()
                )
            }
        }
    }
    if any_fit {
        plot_correlation(&out.join("correlation.png"), &regs)?;
        md += "\n![Delta EF against IT and AT](correlation.png)\n";
    }
    if !study.file.report.xdiff_cases.is_empty() {
        md += &format!(
            "\n## Scar-stiffness sensitivity (fig:scarSens)\n\nmax over the beat of abs(x_diff), x_diff = (x - x_ref) / (max x_ref - min x_ref), reference {}:\n\n| case | LA pressure | LA volume |\n| --- | --- | --- |\n",
            study.file.report.xdiff_reference.as_deref().unwrap_or("-")
        );
        for r in rows
            .iter()
            .filter(|r| study.file.report.xdiff_cases.contains(&r.case))
        {
            md += &format!(
                "| {} | {} | {} |\n",
                r.case,
                md_cell(r.xdiff_p_la),
                md_cell(r.xdiff_v_la)
            );
        }
        if plot_xdiff(study, out)? {
            md += "\nx_diff over the last beat (the paper's figure):\n\n![x_diff of LA pressure and volume](scar_sensitivity.png)\n";
        }
    }
    if plot_la_systole(study, out)? {
        md += "\n## LA volume in atrial systole (fig:LASystole)\n\n![LA volume in atrial systole](la_systole.png)\n";
    }
    if plot_traces(study, out)? {
        md += "\n## Chambers (fig:chambers)\n\nLast beat; left heart solid, right heart dashed.\n\n![pressures and volumes](chambers.png)\n";
    }
    if plot_avpd(study, out)? {
        md += "\n## AVPD (fig:AVPD)\n\n![AVPD](avpd.png)\n";
    }
    if plot_edpvr(study, out)? {
        md += "\n## EDPVR (fig:EDPVR)\n\nThe heart's `edpvr*.csv` of every case (inflation of the unloaded state).\n\n![EDPVR](edpvr.png)\n";
    }
    md += &field_figures(study, out)?;
    write_atomic(&out.join("summary.md"), md.as_bytes())
}

use crate::plot::{self, Panel, Series, color, perr, range, tick_label};
use plotters::prelude::*;

/// fig:correlation: Delta EF against AT (blue squares) and IT (orange squares) with the fits.
fn plot_correlation(path: &Path, regs: &[Regression]) -> Result<(), String> {
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let (x0, x1) = range(
        regs.iter()
            .flat_map(|r| r.1.iter().map(|p| p.0))
            .chain([0.0]),
    );
    let (y0, y1) = range(
        regs.iter()
            .flat_map(|r| r.1.iter().map(|p| p.1))
            .chain([0.0]),
    );
    let mut ch = ChartBuilder::on(&root)
        .caption("Delta EF against tissue fractions", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(perr)?;
    ch.configure_mesh()
        .x_desc("tissue (%)")
        .y_desc("Delta EF (pp)")
        .x_label_formatter(&|x| tick_label(*x))
        .y_label_formatter(&|y| tick_label(*y))
        .draw()
        .map_err(perr)?;
    for (name, pts, fit) in regs {
        let col = if *name == "AT" { color(0) } else { color(1) };
        let label = match fit {
            Some((_, _, r2)) => format!("{name} (R^2 = {r2:.3})"),
            None => name.to_string(),
        };
        ch.draw_series(pts.iter().map(|p| {
            Rectangle::new(
                [(p.0 - 0.15, p.1 - 0.15), (p.0 + 0.15, p.1 + 0.15)],
                col.filled(),
            )
        }))
        .map_err(perr)?
        .label(label)
        .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 8, y + 4)], col.filled()));
        if let Some((a, b, _)) = fit {
            ch.draw_series(LineSeries::new(
                [x0, x1].map(|x| (x, a + b * x)),
                col.stroke_width(2),
            ))
            .map_err(perr)?;
        }
    }
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(perr)?;
    root.present().map_err(perr)
}

/// A case's line in a study plot: its colour is its place in the study; dashed lines (the right
/// heart) stay out of the legend.
fn case_line(study: &Study, case: &str, points: Vec<(f64, f64)>, dashed: bool) -> Series {
    let k = study.cases.iter().position(|c| c.name == case).unwrap_or(0);
    let mut s = Series::line(case, points, color(k));
    if dashed {
        s.dashed = true;
        s.label = None;
    }
    s
}

fn panel(title: &str, x_label: &str, y_label: &str, series: Vec<Series>) -> Panel {
    Panel {
        title: title.into(),
        x_label: x_label.into(),
        y_label: y_label.into(),
        series,
    }
}

/// Draw the panels unless they are all empty; whether a file was written.
fn draw_some(path: &Path, grid: (usize, usize), ps: &[Panel]) -> Result<bool, String> {
    if ps.iter().all(|p| p.series.is_empty()) {
        return Ok(false);
    }
    let cell = if ps.len() == 1 {
        (900, 600)
    } else {
        (560, 420)
    };
    plot::draw(path, grid, cell, ps)?;
    Ok(true)
}

/// fig:LASystole: LA volume from the stimulus to the end of the atrial-systole window, every case.
fn plot_la_systole(study: &Study, out: &Path) -> Result<bool, String> {
    let mut series = Vec::new();
    for c in &study.cases {
        let Some(d) = CaseData::load(&case_dir(out, &c.name).join("run")) else {
            continue;
        };
        let Some(cl) = d.meta.cycle_length else {
            continue;
        };
        let a0 = d.meta.atrial_systole_start;
        let a1 = a0 + d.meta.atrial_systole_window.unwrap_or(cl / 3.0);
        if let Some((t, v)) = d.beat_trace(&format!("{}.V_LA", d.heart())) {
            let pts: Vec<(f64, f64)> = t
                .iter()
                .zip(&v)
                .filter(|(t, _)| **t >= a0 && **t <= a1)
                .map(|(t, v)| (1e3 * (t - a0), *v))
                .collect();
            if pts.len() > 1 {
                series.push(case_line(study, &c.name, pts, false));
            }
        }
    }
    let p = panel(
        "LA volume in atrial systole",
        "time after the stimulus (ms)",
        "V_LA (mL)",
        series,
    );
    draw_some(&out.join("la_systole.png"), (1, 1), &[p])
}

/// Last-beat traces (time in the beat, value) of `col(heart)` for every case that has them
/// (a trace that is zero throughout, e.g. the AVPD of a lumped chamber, is left out).
fn case_traces(
    study: &Study,
    out: &Path,
    col: &dyn Fn(&str) -> String,
) -> Vec<(String, Vec<(f64, f64)>)> {
    let mut v = Vec::new();
    for c in &study.cases {
        let Some(d) = CaseData::load(&case_dir(out, &c.name).join("run")) else {
            continue;
        };
        if let Some((t, y)) = d.beat_trace(&col(&d.heart()))
            && y.iter().any(|x| *x != 0.0)
        {
            v.push((c.name.clone(), t.into_iter().zip(y).collect()));
        }
    }
    v
}

/// fig:chambers: atrial and ventricular pressure and volume over the last beat, every case.
fn plot_traces(study: &Study, out: &Path) -> Result<bool, String> {
    let mut ps = Vec::new();
    for (title, ylabel, l, r, vol) in [
        ("Atrial pressure", "p (mmHg)", "LA", "RA", false),
        ("Ventricular pressure", "p (mmHg)", "LV", "RV", false),
        ("Atrial volume", "V (mL)", "LA", "RA", true),
        ("Ventricular volume", "V (mL)", "LV", "RV", true),
    ] {
        let mut series = Vec::new();
        for (ch, dashed) in [(l, false), (r, true)] {
            let col = |h: &str| {
                if vol {
                    format!("{h}.V_{ch}")
                } else {
                    format!("p_{ch}")
                }
            };
            for (n, pts) in case_traces(study, out, &col) {
                series.push(case_line(study, &n, pts, dashed));
            }
        }
        ps.push(panel(title, "time in the beat (s)", ylabel, series));
    }
    draw_some(&out.join("chambers.png"), (2, 2), &ps)
}

/// The heart's AVPD outputs: the four-chamber heart's mitral and tricuspid AVPD, or a 3D LV's
/// long-axis shortening `AVPD_LV` (apex towards the clamped base, the mitral AVPD's analogue).
pub const AVPD_COLUMNS: [(&str, &[&str]); 2] = [
    ("Tricuspid", &["AVPD_Tricuspid"]),
    ("Mitral", &["AVPD_Mitral", "AVPD_LV"]),
];

/// fig:AVPD: tricuspid and mitral AVPD over the last beat (when the heart reports them).
fn plot_avpd(study: &Study, out: &Path) -> Result<bool, String> {
    let ps: Vec<Panel> = AVPD_COLUMNS
        .iter()
        .map(|(valve, cols)| {
            let mut series = Vec::new();
            for c in *cols {
                if series.is_empty() {
                    series = case_traces(study, out, &|h| format!("{h}.{c}"))
                        .into_iter()
                        .map(|(n, p)| case_line(study, &n, p, false))
                        .collect();
                }
            }
            panel(
                &format!("{valve} AVPD"),
                "time in the beat (s)",
                "AVPD (mm)",
                series,
            )
        })
        .collect();
    draw_some(&out.join("avpd.png"), (1, 2), &ps)
}

/// x_diff(t) = (x(t) - x_ref(t)) / (max x_ref - min x_ref) over the last beat (fig:scarSens),
/// x_ref interpolated at x's times; None if the reference is flat.
pub fn xdiff_trace(x: &(Vec<f64>, Vec<f64>), r: &(Vec<f64>, Vec<f64>)) -> Option<Vec<(f64, f64)>> {
    let (lo, hi) = extremes_in(r, f64::MIN, f64::MAX);
    let scale = hi.zip(lo).map(|(a, b)| a - b).filter(|s| *s > 0.0)?;
    Some(
        x.0.iter()
            .zip(&x.1)
            .map(|(&t, &y)| (t, (y - interp(&r.0, &r.1, t)) / scale))
            .collect(),
    )
}

/// fig:scarSens: x_diff of LA pressure and LA volume over the last beat, every case of
/// `report.xdiff_cases` against `report.xdiff_reference`.
fn plot_xdiff(study: &Study, out: &Path) -> Result<bool, String> {
    let r = &study.file.report;
    let Some(reference) = &r.xdiff_reference else {
        return Ok(false);
    };
    let Some(rd) = CaseData::load(&case_dir(out, reference).join("run")) else {
        return Ok(false);
    };
    let mut ps = Vec::new();
    for (title, col) in [("LA pressure", "p_LA"), ("LA volume", "V_LA")] {
        let name = |d: &CaseData| {
            if col == "p_LA" {
                col.to_string()
            } else {
                format!("{}.{col}", d.heart())
            }
        };
        let mut series = Vec::new();
        if let Some(rt) = rd.beat_trace(&name(&rd)) {
            for c in &r.xdiff_cases {
                let Some(d) = CaseData::load(&case_dir(out, c).join("run")) else {
                    continue;
                };
                if let Some(pts) = d.beat_trace(&name(&d)).and_then(|x| xdiff_trace(&x, &rt)) {
                    series.push(case_line(study, c, pts, false));
                }
            }
        }
        ps.push(panel(
            &format!("{title} against {reference}"),
            "time in the beat (s)",
            "x_diff (1)",
            series,
        ));
    }
    draw_some(&out.join("scar_sensitivity.png"), (1, 2), &ps)
}

/// The atrial conductivity factor of a case's scene (`heart.atria.conductivity_factor`, 1
/// when absent).
fn conductivity_factor(c: &CasePlan) -> f64 {
    toml::from_str::<toml::Table>(&c.scene_text)
        .ok()
        .and_then(|t| {
            t.get("heart")?
                .get("atria")?
                .get("conductivity_factor")?
                .as_float()
        })
        .unwrap_or(1.0)
}

/// The four-chamber heart's field folder of a case (`run/fourchamber`).
fn fields_dir(out: &Path, case: &str) -> PathBuf {
    case_dir(out, case).join("run").join("fourchamber")
}

/// fig:LAT, fig:reducedCV and fig:strain from the cases' VTU files (`crate::fields`); the
/// summary.md sections (empty when no case has them).
fn field_figures(study: &Study, out: &Path) -> Result<String, String> {
    use crate::fields::*;
    let mut md = String::new();
    // activation maps: one scale for all cases
    let mut act = Vec::new();
    for c in &study.cases {
        let d = fields_dir(out, &c.name);
        let (Ok(v), Ok(names)) = (
            read_vtu(&d.join("activation.vtu")),
            read_regions(&d.join("regions.csv")),
        ) else {
            continue;
        };
        act.push((c, v, names));
    }
    if !act.is_empty() {
        let mut t_max: f64 = 0.0;
        for (_, v, n) in &act {
            t_max = t_max.max(latest_atrial_activation(v, n)?);
        }
        let (mut lat, mut cv) = (String::new(), String::new());
        for (c, v, n) in &act {
            let k = conductivity_factor(c);
            let file = format!("lat_{}.png", c.name);
            let title = format!(
                "Atrial activation time, case {} (atrial conductivity x{k}); common scale 0-{t_max:.0} ms",
                c.name
            );
            render_lat(v, n, t_max, &title, &out.join(&file))
                .map_err(|e| format!("{}: {e}", out.join(&file).display()))?;
            let line = format!(
                "\n### {} (conductivity x{k})\n\n![LAT {}]({file})\n",
                c.name, c.name
            );
            if (k - 1.0).abs() < 1e-12 {
                lat += &line
            } else {
                cv += &line
            }
        }
        md += &format!(
            "\n## Activation maps (fig:LAT)\n\nActivation time of the atria (the heart's `run/fourchamber/activation.vtu`); lesion tets dark grey, tissue never activated light grey; one colour scale for all cases (0 to the latest atrial activation of any case, {t_max:.0} ms).\n{lat}"
        );
        if !cv.is_empty() {
            md += &format!(
                "\n## Reduced atrial conductivity (fig:reducedCV)\n\nSame scale as fig:LAT.\n{cv}"
            );
        }
    }
    // fig:strain: two cases, one frame each
    let names: Vec<&str> = study.cases.iter().map(|c| c.name.as_str()).collect();
    let pair: Vec<String> = match &study.file.report.strain_cases {
        Some(v) => v.clone(),
        None if names.contains(&"Control") && names.contains(&"PVI+AL+BL") => {
            vec!["Control".into(), "PVI+AL+BL".into()]
        }
        None => {
            let other = names.iter().find(|n| **n != study.control);
            match other {
                Some(o) => vec![study.control.clone(), o.to_string()],
                None => return Ok(md),
            }
        }
    };
    let series: Vec<Vec<(f64, String)>> = pair
        .iter()
        .map(|c| {
            std::fs::read_to_string(fields_dir(out, c).join("heart.pvd"))
                .map(|s| parse_pvd_entries(&s))
                .unwrap_or_default()
        })
        .collect();
    if series.iter().any(|s| s.is_empty()) {
        return Ok(md);
    }
    // Each case's last beat (the master's beat, run.cycle_length, counted from the run's start:
    // a case started from another begins at that one's beat end): the compared frames are at
    // the same time in the beat, so that a lesion case started from the Control's limit cycle
    // is compared at its own last beat, not at the Control's end.
    let beats: Vec<Option<(f64, f64)>> = pair
        .iter()
        .zip(&series)
        .map(|(c, s)| {
            let m =
                crate::results::Meta::read(&case_dir(out, c).join("run").join("meta.toml")).ok()?;
            let cl = m.cycle_length?;
            let t_last = s.iter().map(|e| e.0).fold(f64::MIN, f64::max);
            let n = ((t_last - m.start_time) / cl + 1e-9).floor().max(0.0);
            Some((m.start_time + n * cl, cl))
        })
        .collect();
    let start_of = |i: usize| beats[i].map_or(0.0, |b| b.0);
    let phase = |i: usize, t: f64| t - start_of(i);
    let in_last = |i: usize, t: f64| beats[i].is_none_or(|b| t >= b.0 - 1e-9 * b.1);
    let t_star = study.file.report.strain_time.unwrap_or_else(|| {
        (0..pair.len())
            .map(|i| {
                series[i]
                    .iter()
                    .filter(|e| in_last(i, e.0))
                    .map(|e| phase(i, e.0))
                    .fold(f64::MIN, f64::max)
            })
            .fold(f64::MAX, f64::min)
    });
    let mut frames = Vec::new();
    for (i, (c, s)) in pair.iter().zip(&series).enumerate() {
        let (t, f) = s
            .iter()
            .filter(|e| in_last(i, e.0))
            .min_by(|a, b| {
                (phase(i, a.0) - t_star)
                    .abs()
                    .total_cmp(&(phase(i, b.0) - t_star).abs())
            })
            .expect("non-empty");
        let d = fields_dir(out, c);
        let v = read_vtu(&d.join(f))?;
        let n = read_regions(&d.join("regions.csv"))?;
        std::fs::copy(d.join(f), out.join(format!("strain_{c}.vtu")))
            .map_err(|e| format!("copying {}: {e}", d.join(f).display()))?;
        frames.push((c.clone(), *t, v, n));
    }
    md += &format!(
        "\n## Fibre strain and stress (fig:strain)\n\n{} vs {} at t = {t_star:.4} s after the start of each case's last beat (each case's frame nearest to it: {}). E_ff = f0 . E f0 (Green-Lagrange), S_ff = f0 . S f0 (second Piola-Kirchhoff, passive + active) on the atria in the current configuration; one diverging scale per quantity for both cases, symmetric about 0 and clipped at the 98th percentile of |x| over both. The frames: {}.\n",
        pair[0],
        pair[1],
        frames
            .iter()
            .map(|f| format!("{} t = {:.4} s", f.0, f.1))
            .collect::<Vec<_>>()
            .join(", "),
        pair.iter()
            .map(|c| format!("`strain_{c}.vtu`"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    for (field, label, key) in [
        ("E_ff", "E_ff (fibre strain, 1)", "Eff"),
        ("S_ff_kPa", "S_ff (fibre stress, kPa)", "Sff"),
    ] {
        let masks: Vec<Vec<bool>> = frames
            .iter()
            .map(|f| atrial_tets(&f.2, &f.3))
            .collect::<Result<_, _>>()?;
        let vals: Vec<&[f64]> = frames
            .iter()
            .map(|f| f.2.cell(field))
            .collect::<Result<_, _>>()?;
        let sel: Vec<(&[f64], &[bool])> = vals
            .iter()
            .zip(&masks)
            .map(|(v, m)| (*v, m.as_slice()))
            .collect();
        let m = abs_percentile(&sel, 0.98);
        for (c, t, v, n) in &frames {
            let file = format!("strain_{key}_{c}.png");
            render_field(
                v,
                n,
                field,
                label,
                m,
                &format!("{label}, case {c}, t = {t:.4} s (atria, current configuration)"),
                &out.join(&file),
            )
            .map_err(|e| format!("{}: {e}", out.join(&file).display()))?;
            md += &format!("\n![{field} {c}]({file})\n");
        }
    }
    Ok(md)
}

/// (timestep, file) of the DataSet lines of a .pvd.
fn parse_pvd_entries(s: &str) -> Vec<(f64, String)> {
    let attr = |l: &str, k: &str| -> Option<String> {
        let key = format!("{k}=\"");
        let i = l.find(&key)? + key.len();
        Some(l[i..i + l[i..].find('"')?].to_string())
    };
    s.lines()
        .filter(|l| l.contains("<DataSet"))
        .filter_map(|l| Some((attr(l, "timestep")?.parse().ok()?, attr(l, "file")?)))
        .collect()
}

/// Files named edpvr*.csv anywhere under a folder.
fn find_edpvr(dir: &Path, found: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            find_edpvr(&p, found);
        } else if p
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.starts_with("edpvr") && n.ends_with(".csv"))
        {
            found.push(p);
        }
    }
}

/// The curves (chamber, [(V, p)]) of an EDPVR table: `p_mmHg,V_mL` (one 3D LV) or
/// `p_<C>_mmHg,...,V_<C>_mL,...` (crates/heart's layout, one pair per chamber).
pub fn edpvr_curves(t: &Table) -> Vec<(String, Vec<(f64, f64)>)> {
    let mut out = Vec::new();
    for (h, v) in t.header.iter().zip(&t.cols) {
        let Some(rest) = h.strip_prefix('V') else {
            continue;
        };
        let ch = rest
            .trim_start_matches('_')
            .trim_end_matches("mL")
            .trim_end_matches('_');
        let p = if ch.is_empty() {
            t.col("p_mmHg")
        } else {
            t.col(&format!("p_{ch}_mmHg")).or(t.col("p_mmHg"))
        };
        if let Some(p) = p {
            let name = if ch.is_empty() { "LV" } else { ch };
            out.push((
                name.to_string(),
                v.iter().copied().zip(p.iter().copied()).collect(),
            ));
        }
    }
    out
}

/// fig:EDPVR: pressure against volume of every chamber in every case's edpvr*.csv.
fn plot_edpvr(study: &Study, out: &Path) -> Result<bool, String> {
    let mut series = Vec::new();
    for c in &study.cases {
        let mut files = Vec::new();
        find_edpvr(&case_dir(out, &c.name).join("run"), &mut files);
        files.sort();
        for f in files {
            let Ok(t) = Table::read(&f) else { continue };
            for (k, (_, pts)) in edpvr_curves(&t).into_iter().enumerate() {
                let mut s = case_line(study, &c.name, pts, false);
                if k > 0 {
                    s.label = None;
                }
                series.push(s);
            }
        }
    }
    draw_some(
        &out.join("edpvr.png"),
        (1, 1),
        &[panel("EDPVR", "V (mL)", "p (mmHg)", series)],
    )
}

#[cfg(test)]
mod tests {
    /// A lesion case started from the Control reuses the Control's unloaded reference; not when
    /// something the unloading sees differs, when a scene does not unload, or without the file.
    #[test]
    fn shared_reference_only_for_what_the_unloading_does_not_see() {
        let dir = std::env::temp_dir().join(format!("cosim-shared-ref-{}", std::process::id()));
        let run = dir.join("run");
        let scene = |extra: &str, unloading: bool| {
            format!(
                "[run]\nstep = 0.002\n[heart]\nmesh = \"m.msh\"\n{extra}\n[heart.solid]\nunloading = {unloading}\nvtu_interval = 0.0\n"
            )
        };
        let control = scene("lesions = \"Control\"", true);
        let lesion = scene(
            "lesions = \"PVI+AL+BL\"\n[heart.scar]\nmu_factor = 1.0\n[heart.atria]\nconductivity_factor = 0.5",
            true,
        );
        assert_eq!(
            super::shared_reference(&lesion, &control, &run),
            None,
            "no file"
        );
        std::fs::create_dir_all(run.join("fourchamber")).unwrap();
        let f = run.join("fourchamber/unloaded_reference.bin");
        std::fs::write(&f, [0u8; 24]).unwrap();
        let t = super::shared_reference(&lesion, &control, &run).expect("shared");
        let t: toml::Table = toml::from_str(&t).unwrap();
        assert_eq!(
            t["heart"]["solid"]["reference"].as_str(),
            Some(f.to_string_lossy().as_ref())
        );
        assert_eq!(t["heart"]["lesions"].as_str(), Some("PVI+AL+BL"));
        assert_eq!(t["run"]["step"].as_float(), Some(0.002));
        let stiffer = scene("lesions = \"PVI\"\n[heart.myocardium]\nmu = 400.0", true);
        assert_eq!(super::shared_reference(&stiffer, &control, &run), None);
        let off = scene("lesions = \"PVI\"", false);
        assert_eq!(super::shared_reference(&off, &scene("", false), &run), None);
        // on the real coarse scene: the rewritten text is the same scene (the master's checks
        // pass, every table equal) plus the key
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../models/scenes/four-chamber-coarse.toml");
        let control = std::fs::read_to_string(&path).unwrap();
        let lesion = control.replace("lesions = \"Control\"", "lesions = \"PVI+AL+BL\"");
        assert_ne!(lesion, control);
        let t = super::shared_reference(&lesion, &control, &run).expect("shared");
        crate::scene::LoadedScene::from_str(&t, &path).unwrap();
        let mut a: toml::Table = toml::from_str(&t).unwrap();
        let r = a["heart"]["solid"]
            .as_table()
            .unwrap()
            .get("reference")
            .cloned();
        assert_eq!(
            r.as_ref().and_then(|v| v.as_str()),
            Some(f.to_string_lossy().as_ref())
        );
        a.get_mut("heart")
            .and_then(|h| h.get_mut("solid"))
            .and_then(|s| s.as_table_mut())
            .unwrap()
            .remove("reference");
        let b: toml::Table = toml::from_str(&lesion).unwrap();
        assert_eq!(a, b);
        let _ = std::fs::remove_dir_all(&dir);
    }

    use super::*;

    /// x_diff of x = x_ref + 0.1 (max x_ref - min x_ref) sin is 0.1 sin, at x's own times (the
    /// reference sampled twice as finely is interpolated); a flat reference has none.
    #[test]
    fn xdiff_of_a_known_offset() {
        let tr: Vec<f64> = (0..=200).map(|i| i as f64 * 0.005).collect();
        let r = (
            tr.clone(),
            tr.iter().map(|t| 10.0 + 4.0 * t).collect::<Vec<_>>(),
        );
        let tx: Vec<f64> = (0..=100).map(|i| i as f64 * 0.01).collect();
        let x = (
            tx.clone(),
            tx.iter()
                .map(|t| 10.0 + 4.0 * t + 0.4 * (6.0 * t).sin())
                .collect::<Vec<_>>(),
        );
        let d = xdiff_trace(&x, &r).unwrap();
        assert_eq!(d.len(), tx.len());
        for (t, v) in d {
            assert!((v - 0.1 * (6.0 * t).sin()).abs() < 1e-12, "{t}: {v}");
        }
        let flat = (tr.clone(), vec![1.0; tr.len()]);
        assert!(xdiff_trace(&x, &flat).is_none());
    }

    /// The regression on the paper's own tab:LASystole (the nine lesion cases) gives the paper's
    /// R^2 (0.95 on IT, 0.70 on AT): an independent check of the fit and of which cases enter.
    #[test]
    fn regression_of_the_paper_table_gives_the_papers_r2() {
        let rows = &PAPER_LA_SYSTOLE[1..];
        let y: Vec<f64> = rows.iter().map(|r| r.3).collect();
        let it: Vec<f64> = rows.iter().map(|r| r.5).collect();
        let at: Vec<f64> = rows.iter().map(|r| r.4).collect();
        let (_, _, r2_it) = linear_regression(&it, &y).unwrap();
        let (_, _, r2_at) = linear_regression(&at, &y).unwrap();
        assert!((r2_it - PAPER_R2_IT).abs() < 0.005, "R^2 on IT {r2_it}");
        assert!((r2_at - PAPER_R2_AT).abs() < 0.005, "R^2 on AT {r2_at}");
        // Delta EF of the table is EF(control) - EF(case).
        for r in rows {
            assert!((PAPER_LA_SYSTOLE[0].2 - r.2 - r.3).abs() < 0.011, "{}", r.0);
        }
    }

    #[test]
    fn regression_of_an_exact_line() {
        let x = [1.0, 2.0, 4.0, 7.0];
        let y: Vec<f64> = x.iter().map(|v| 0.5 - 2.0 * v).collect();
        let (a, b, r2) = linear_regression(&x, &y).unwrap();
        assert!((a - 0.5).abs() < 1e-12 && (b + 2.0).abs() < 1e-12 && (r2 - 1.0).abs() < 1e-12);
        assert!(linear_regression(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]).is_none());
    }

    fn table(s: &str) -> toml::Table {
        toml::from_str(s).unwrap()
    }

    #[test]
    fn overrides_need_existing_keys_of_the_same_type() {
        let mut t =
            table("[run]\nbeats = 2\nstep = 0.001\n[heart.LA]\nE_act = 0.12\nlesions = []\n");
        override_key(&mut t, "run.beats", &toml::Value::Integer(1)).unwrap();
        override_key(&mut t, "heart.LA.E_act", &toml::Value::Integer(1)).unwrap();
        override_key(
            &mut t,
            "heart.LA.lesions",
            &toml::Value::Array(vec!["PVI".into()]),
        )
        .unwrap();
        assert_eq!(t["run"]["beats"].as_integer(), Some(1));
        assert_eq!(t["heart"]["LA"]["E_act"].as_float(), Some(1.0));
        let e = override_key(&mut t, "heart.LA.E_akt", &toml::Value::Float(1.0)).unwrap_err();
        assert!(
            e.contains("no key heart.LA.E_akt") && e.contains("E_act, lesions"),
            "{e}"
        );
        let e = override_key(&mut t, "heart.LB.E_act", &toml::Value::Float(1.0)).unwrap_err();
        assert!(e.contains("keys of heart: LA"), "{e}");
        let e = override_key(&mut t, "run.beats", &toml::Value::Float(1.5)).unwrap_err();
        assert!(e.contains("an integer") && e.contains("a number"), "{e}");
        let e = override_key(&mut t, "heart.LA", &toml::Value::Float(1.5)).unwrap_err();
        assert!(e.contains("is a table"), "{e}");
    }

    #[test]
    fn nested_and_dotted_overrides_flatten_alike() {
        let t = table("a = { b = { c = 1 } }\n\"x.y\" = 2\n");
        let mut l = Vec::new();
        leaves("", &t, &mut l);
        let keys: Vec<&str> = l.iter().map(|x| x.0.as_str()).collect();
        assert_eq!(keys, ["a.b.c", "x.y"]);
    }

    #[test]
    fn relocation_makes_paths_absolute_and_self_references_self() {
        let dir = std::env::temp_dir().join(format!("cosim-study-reloc-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("meshes")).unwrap();
        std::fs::write(dir.join("meshes/m.msh"), "").unwrap();
        let base = dir.join("base.toml");
        std::fs::write(&base, "").unwrap();
        let mut t = table(
            "output = \"x\"\n[[fmu]]\nname = \"heart\"\npath = \"h.fmu\"\nparameters = { scene = { path = \"base.toml\" } }\n[heart.LV.solid]\nmesh = \"meshes/m.msh\"\noutput = \"../r/lv3d\"\nformulation = \"P1\"\n",
        );
        relocate(&mut t, &base, &dir, Path::new("/study/cases/A/run"));
        assert!(t.get("output").is_none());
        let f = &t["fmu"].as_array().unwrap()[0];
        assert!(Path::new(f["path"].as_str().unwrap()).is_absolute());
        assert_eq!(f["parameters"]["scene"]["path"].as_str(), Some("@self"));
        let s = &t["heart"]["LV"]["solid"];
        assert!(Path::new(s["mesh"].as_str().unwrap()).is_absolute());
        assert_eq!(s["output"].as_str(), Some("/study/cases/A/run/lv3d"));
        assert_eq!(s["formulation"].as_str(), Some("P1"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn edpvr_tables_of_both_layouts() {
        let dir = std::env::temp_dir().join(format!("cosim-study-edpvr-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let a = dir.join("a.csv");
        std::fs::write(&a, "p_mmHg,V_mL\n0,100\n10,120\n").unwrap();
        let b = dir.join("b.csv");
        std::fs::write(
            &b,
            "fraction,p_LV_mmHg,p_LA_mmHg,V_LV_mL,V_LA_mL\n0,0,0,100,50\n1,8,8,130,70\n",
        )
        .unwrap();
        let ca = edpvr_curves(&Table::read(&a).unwrap());
        assert_eq!(
            ca,
            vec![("LV".to_string(), vec![(100.0, 0.0), (120.0, 10.0)])]
        );
        let cb = edpvr_curves(&Table::read(&b).unwrap());
        assert_eq!(cb.len(), 2);
        assert_eq!(cb[1], ("LA".to_string(), vec![(50.0, 0.0), (70.0, 8.0)]));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn marker_is_written_atomically() {
        let dir = std::env::temp_dir().join(format!("cosim-study-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("done.toml");
        write_atomic(&p, b"status = \"ok\"\n").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "status = \"ok\"\n");
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(left.len(), 1, "no temporary file left");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

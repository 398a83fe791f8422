//! Scene files of `cosim run` (TOML; docs/design.md section 5): which FMUs to load with which
//! parameter overrides, the coupled pressure/volume pairs, the communication step, tolerance,
//! duration, recording and the results folder.
//!
//! Every table rejects unknown keys. Errors name the file, the key and the allowed values. The
//! checks that need the FMUs (variable names, causality, types, units, ranges) are in
//! `crate::run` when the FMUs are loaded. A `[heart]` table is not read by the master: it is the
//! heart FMU's own scene (heart3d.fmu reads the same file through its `scene` parameter).
//!
//! ```toml
//! [run]
//! step = 0.001              # communication step, s
//! beats = 10                # or end_time = 12.0 (s)
//! cycle_length = 1.2        # s, for beats and the per-beat report
//! stop_at_limit_cycle = false  # stop at the end of the beat that reaches the limit cycle
//! # start_from = "../results/control"  # start from that run's saved beat-end state
//!
//! [[fmu]]
//! name = "heart"
//! path = "../../target/fmu/heart3d.fmu"      # relative to this file
//! parameters = { scene = { path = "@self" } }   # { path = .. } is resolved here; "@self" is this file
//!
//! [coupling]
//! heart = "heart"
//! circulation = "circulation"
//! tolerance = 1e-7          # mL
//! pairs = [ { input = "p_LV", output = "V_LV", initial_pressure = 8.0, initial_volume_parameter = "V_LV_0" } ]
//! ```

use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub run: RunSection,
    #[serde(default)]
    pub fmu: Vec<FmuSection>,
    pub coupling: Option<CouplingSection>,
    #[serde(default)]
    pub record: RecordSection,
    #[serde(default)]
    pub report: ReportSection,
    /// Results folder (relative to the scene file); `cosim run --out` overrides it.
    pub output: Option<String>,
    /// The heart FMU's own scene table (read by heart3d.fmu, not by the master).
    pub heart: Option<toml::Value>,
    /// Free text shown in the report.
    pub description: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// Communication step (s).
    pub step: f64,
    #[serde(default)]
    pub start_time: f64,
    pub end_time: Option<f64>,
    pub beats: Option<u32>,
    /// Heart cycle length (s): needed for `beats`, the per-beat report and the limit-cycle stop.
    pub cycle_length: Option<f64>,
    #[serde(default)]
    pub stop_at_limit_cycle: bool,
    /// `<fmu>.<variable>` (Boolean or Real > 0.5) that says the limit cycle is reached.
    pub limit_cycle_variable: Option<String>,
    /// Passed to fmi2SetupExperiment as the FMUs' relative tolerance, if given.
    pub fmu_tolerance: Option<f64>,
    /// A results folder (relative to the scene file) whose saved beat-end state the run starts
    /// from, e.g. a control run's limit cycle (`crate::checkpoint`; `cosim run --from`).
    pub start_from: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FmuSection {
    pub name: String,
    pub path: String,
    #[serde(default)]
    pub parameters: BTreeMap<String, toml::Value>,
    /// "auto" (default), "directional" or "finite-difference".
    pub jacobian: Option<String>,
    #[serde(default)]
    pub logging: bool,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CouplingSection {
    /// The FMU whose volumes set the circulation's initial chamber volumes.
    pub heart: String,
    pub circulation: String,
    #[serde(default = "default_tol")]
    pub tolerance: f64,
    #[serde(default = "default_max_iter")]
    pub max_iterations: usize,
    #[serde(default = "default_max_halvings")]
    pub max_halvings: usize,
    /// "constant", "linear" or "quadratic" (default).
    pub predictor: Option<String>,
    /// "ramp" (default: linear from p(t) to p(t+h)) or "held" (p(t+h) over the step).
    pub inputs: Option<String>,
    /// "broyden" (default: reuse across steps, Broyden updates, refresh when slow), "exact"
    /// (fresh directional derivatives at every try, a true Newton) or "iqn-ils" (least-squares
    /// quasi-Newton from the residual history of the step and the steps before).
    pub jacobian_update: Option<String>,
    /// With "exact": "secant" (default) adds the heart's curvature along the last Newton
    /// correction, measured at the last tries, to the correction; "none" is the plain Newton.
    pub curvature: Option<String>,
    /// With "exact": "exact" (default) solves the circulation by its own Newton iteration with
    /// rollback against the heart's model before each heart try; "linearized" uses its dV/dp.
    pub circulation_solve: Option<String>,
    /// With "exact": how often the heart's dV/dp is asked within a step. "per-step" (default):
    /// once, after the step's first failed try; the later tries reuse it with the curvature
    /// model's correction, and ask again only where the reuse is predicted to miss the
    /// tolerance. "every-try": after every failed try (a true Newton at every try). "across-steps":
    /// kept across steps with Broyden updates, asked again when a try contracted less than 100x.
    pub heart_jacobian: Option<String>,
    pub pairs: Vec<PairSection>,
}

fn default_tol() -> f64 {
    1e-7
}
fn default_max_iter() -> usize {
    25
}
fn default_max_halvings() -> usize {
    6
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairSection {
    /// Input name on both FMUs (a pressure, mmHg).
    pub input: String,
    /// Output name on both FMUs (a volume, mL).
    pub output: String,
    /// Input value at the start (the diastatic pressure).
    pub initial_pressure: f64,
    /// Parameter of the circulation FMU set to the heart's initial output.
    pub initial_volume_parameter: Option<String>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordSection {
    /// Recording interval (s); default: every communication step.
    pub interval: Option<f64>,
    /// `<fmu>.<variable>` names; default: every output of every FMU.
    pub variables: Option<Vec<String>>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReportSection {
    /// Start of atrial systole within a beat (s after the beat start; the sinus stimulus).
    pub atrial_systole_start: Option<f64>,
    #[serde(default = "yes")]
    pub plots: bool,
    /// Chambers of the per-beat metrics with their pressure and volume columns; default: one per
    /// coupled pair, `p_<label>` and `<heart>.<output>` (`p_LV` -> LV, `heart.V_LV`).
    pub chambers: Option<Vec<crate::results::MetricChamber>>,
    /// Chambers that also get the atrial-systole table (SV and EF from the stimulus to the
    /// volume minimum).
    #[serde(default)]
    pub atria: Vec<String>,
}

fn yes() -> bool {
    true
}

impl Default for ReportSection {
    fn default() -> Self {
        Self {
            atrial_systole_start: None,
            plots: true,
            chambers: None,
            atria: Vec::new(),
        }
    }
}

/// A scene with its location, checked.
#[derive(Debug, Clone)]
pub struct LoadedScene {
    pub path: PathBuf,
    pub dir: PathBuf,
    pub scene: Scene,
}

pub const JACOBIAN_VALUES: &str = "\"auto\", \"directional\", \"finite-difference\"";

impl LoadedScene {
    pub fn load(path: &Path) -> Result<Self, String> {
        let path = &tidy_path(path);
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::from_str(&text, path)
    }

    pub fn from_str(text: &str, path: &Path) -> Result<Self, String> {
        let scene: Scene = toml::from_str(text)
            .map_err(|e| format!("{}: {}", path.display(), e.to_string().trim_end()))?;
        let dir = path
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."));
        let dir = if dir.as_os_str().is_empty() {
            PathBuf::from(".")
        } else {
            dir
        };
        let s = LoadedScene {
            path: path.to_path_buf(),
            dir,
            scene,
        };
        s.validate()?;
        Ok(s)
    }

    fn err(&self, key: &str, msg: impl std::fmt::Display) -> String {
        format!("{}: key `{key}`: {msg}", self.path.display())
    }

    fn validate(&self) -> Result<(), String> {
        let s = &self.scene;
        let r = &s.run;
        if !(r.step > 0.0 && r.step <= 1.0) {
            return Err(self.err(
                "run.step",
                format!("communication step must be in (0, 1] s, got {}", r.step),
            ));
        }
        if !r.start_time.is_finite() {
            return Err(self.err("run.start_time", "must be a finite number of seconds"));
        }
        match (r.end_time, r.beats) {
            (Some(_), Some(_)) => {
                return Err(self.err("run", "give either `end_time` or `beats`, not both"));
            }
            (None, None) => {
                return Err(self.err(
                    "run",
                    "give `end_time` (s) or `beats` (with `cycle_length`)",
                ));
            }
            (Some(t), None) if !(t > r.start_time && t.is_finite()) => {
                return Err(self.err(
                    "run.end_time",
                    format!("must be after run.start_time = {} s, got {t}", r.start_time),
                ));
            }
            (None, Some(0)) => return Err(self.err("run.beats", "must be at least 1")),
            _ => {}
        }
        if let Some(c) = r.cycle_length
            && !(c > 0.0 && c <= 10.0)
        {
            return Err(self.err("run.cycle_length", format!("must be in (0, 10] s, got {c}")));
        }
        if (r.beats.is_some() || r.stop_at_limit_cycle) && r.cycle_length.is_none() {
            return Err(self.err(
                "run.cycle_length",
                "required with `beats` or `stop_at_limit_cycle`",
            ));
        }
        if let Some(t) = r.fmu_tolerance
            && !(t > 0.0 && t < 1.0)
        {
            return Err(self.err("run.fmu_tolerance", format!("must be in (0, 1), got {t}")));
        }
        if s.fmu.is_empty() {
            return Err(self.err(
                "fmu",
                "the scene lists no FMU ([[fmu]] tables with `name` and `path`)",
            ));
        }
        let mut names = std::collections::HashSet::new();
        for (i, f) in s.fmu.iter().enumerate() {
            if f.name.is_empty()
                || !f
                    .name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
            {
                return Err(self.err(
                    &format!("fmu[{i}].name"),
                    format!("{:?}: use letters, digits, '_' or '-'", f.name),
                ));
            }
            if !names.insert(f.name.as_str()) {
                return Err(self.err(
                    &format!("fmu[{i}].name"),
                    format!("{:?} is used twice", f.name),
                ));
            }
            if let Some(j) = &f.jacobian
                && !matches!(j.as_str(), "auto" | "directional" | "finite-difference")
            {
                return Err(self.err(
                    &format!("fmu[{i}].jacobian"),
                    format!("{j:?}; allowed: {JACOBIAN_VALUES}"),
                ));
            }
            for (k, v) in &f.parameters {
                if let toml::Value::Table(t) = v
                    && let Some(extra) = t.keys().find(|x| x.as_str() != "path")
                {
                    return Err(self.err(
                        &format!("fmu[{i}].parameters.{k}.{extra}"),
                        "unknown key; a file parameter is { path = \"file\" }",
                    ));
                }
                let ok = match v {
                    toml::Value::Float(_)
                    | toml::Value::Integer(_)
                    | toml::Value::Boolean(_)
                    | toml::Value::String(_) => true,
                    toml::Value::Table(t) => {
                        t.len() == 1 && matches!(t.get("path"), Some(toml::Value::String(_)))
                    }
                    _ => false,
                };
                if !ok {
                    return Err(self.err(
                        &format!("fmu[{i}].parameters.{k}"),
                        "allowed values: a number, a boolean, a string or { path = \"file\" }",
                    ));
                }
            }
        }
        if let Some(c) = &s.coupling {
            for (key, n) in [
                ("coupling.heart", &c.heart),
                ("coupling.circulation", &c.circulation),
            ] {
                if !names.contains(n.as_str()) {
                    let all: Vec<_> = s.fmu.iter().map(|f| format!("{:?}", f.name)).collect();
                    return Err(self.err(
                        key,
                        format!(
                            "{n:?} is not an FMU of this scene; allowed: {}",
                            all.join(", ")
                        ),
                    ));
                }
            }
            if c.heart == c.circulation {
                return Err(self.err(
                    "coupling",
                    "heart and circulation must be two different FMUs",
                ));
            }
            if !(c.tolerance > 0.0 && c.tolerance <= 1.0) {
                return Err(self.err(
                    "coupling.tolerance",
                    format!("must be in (0, 1] mL, got {}", c.tolerance),
                ));
            }
            if !(1..=1000).contains(&c.max_iterations) {
                return Err(self.err(
                    "coupling.max_iterations",
                    format!("must be in 1..=1000, got {}", c.max_iterations),
                ));
            }
            if c.max_halvings > 30 {
                return Err(self.err(
                    "coupling.max_halvings",
                    format!("must be in 0..=30, got {}", c.max_halvings),
                ));
            }
            for (key, value, allowed) in [
                (
                    "predictor",
                    &c.predictor,
                    &["constant", "linear", "quadratic"][..],
                ),
                ("inputs", &c.inputs, &["ramp", "held"]),
                (
                    "jacobian_update",
                    &c.jacobian_update,
                    &["exact", "broyden", "iqn-ils"],
                ),
                ("curvature", &c.curvature, &["secant", "none"]),
                (
                    "circulation_solve",
                    &c.circulation_solve,
                    &["exact", "linearized"],
                ),
                (
                    "heart_jacobian",
                    &c.heart_jacobian,
                    &["per-step", "every-try", "across-steps"],
                ),
            ] {
                if let Some(p) = value
                    && !allowed.contains(&p.as_str())
                {
                    let list: Vec<String> = allowed.iter().map(|a| format!("{a:?}")).collect();
                    return Err(self.err(
                        &format!("coupling.{key}"),
                        format!("{p:?}; allowed: {}", list.join(", ")),
                    ));
                }
            }
            if c.pairs.is_empty() {
                return Err(self.err(
                    "coupling.pairs",
                    "at least one { input, output, initial_pressure } pair",
                ));
            }
            let mut seen = std::collections::HashSet::new();
            for (i, p) in c.pairs.iter().enumerate() {
                if !seen.insert(&p.input) {
                    return Err(self.err(
                        &format!("coupling.pairs[{i}].input"),
                        format!("{:?} is coupled twice", p.input),
                    ));
                }
                if !p.initial_pressure.is_finite() {
                    return Err(self.err(
                        &format!("coupling.pairs[{i}].initial_pressure"),
                        "must be finite (mmHg)",
                    ));
                }
            }
        }
        if let Some(iv) = s.record.interval
            && (iv.is_nan() || iv < r.step * (1.0 - 1e-9))
        {
            return Err(self.err(
                "record.interval",
                format!("must be at least run.step = {} s, got {iv}", r.step),
            ));
        }
        if let Some(vars) = &s.record.variables {
            for (i, v) in vars.iter().enumerate() {
                let Some((f, _)) = v.split_once('.') else {
                    return Err(self.err(
                        &format!("record.variables[{i}]"),
                        format!("{v:?}: write <fmu>.<variable>"),
                    ));
                };
                if !names.contains(f) {
                    return Err(self.err(
                        &format!("record.variables[{i}]"),
                        format!("{f:?} is not an FMU of this scene"),
                    ));
                }
            }
        }
        let rep = &s.report;
        if let Some(a) = rep.atrial_systole_start
            && !(a.is_finite() && a >= 0.0 && r.cycle_length.is_none_or(|c| a < c))
        {
            return Err(self.err(
                "report.atrial_systole_start",
                format!("must be in [0, run.cycle_length) s, got {a}"),
            ));
        }
        let metric_names: Vec<String> = match (&rep.chambers, &s.coupling) {
            (Some(ch), _) => {
                for (i, c) in ch.iter().enumerate() {
                    for (k, v) in [
                        ("name", &c.name),
                        ("pressure", &c.pressure),
                        ("volume", &c.volume),
                    ] {
                        if v.trim().is_empty() {
                            return Err(
                                self.err(&format!("report.chambers[{i}].{k}"), "must not be empty")
                            );
                        }
                    }
                }
                ch.iter().map(|c| c.name.clone()).collect()
            }
            (None, Some(c)) => c
                .pairs
                .iter()
                .map(|p| p.input.strip_prefix("p_").unwrap_or(&p.input).to_string())
                .collect(),
            (None, None) => vec![],
        };
        for (i, a) in rep.atria.iter().enumerate() {
            if !metric_names.contains(a) {
                return Err(self.err(
                    &format!("report.atria[{i}]"),
                    format!(
                        "{a:?} is not a chamber of the metrics; allowed: {}",
                        metric_names
                            .iter()
                            .map(|n| format!("{n:?}"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
        }
        if r.stop_at_limit_cycle {
            let v = self.limit_cycle_variable();
            let Some((f, _)) = v.split_once('.') else {
                return Err(self.err(
                    "run.limit_cycle_variable",
                    format!("{v:?}: write <fmu>.<variable>"),
                ));
            };
            if !names.contains(f) {
                return Err(self.err(
                    "run.limit_cycle_variable",
                    format!("{f:?} is not an FMU of this scene"),
                ));
            }
        }
        Ok(())
    }

    pub fn limit_cycle_variable(&self) -> String {
        self.scene
            .run
            .limit_cycle_variable
            .clone()
            .unwrap_or_else(|| {
                let c = self
                    .scene
                    .coupling
                    .as_ref()
                    .map(|c| c.circulation.as_str())
                    .unwrap_or("circulation");
                format!("{c}.limit_cycle_reached")
            })
    }

    /// End time of the run.
    pub fn end_time(&self) -> f64 {
        let r = &self.scene.run;
        match (r.end_time, r.beats) {
            (Some(t), _) => t,
            (None, Some(b)) => r.start_time + b as f64 * r.cycle_length.unwrap_or(1.0),
            _ => r.start_time,
        }
    }

    pub fn resolve(&self, rel: &str) -> PathBuf {
        let p = Path::new(rel);
        if p.is_absolute() {
            tidy_path(p)
        } else {
            tidy_path(&self.dir.join(p))
        }
    }

    pub fn output_dir(&self) -> PathBuf {
        match &self.scene.output {
            Some(o) => self.resolve(o),
            None => {
                let stem = self
                    .path
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or("run".into());
                PathBuf::from("results").join(stem)
            }
        }
    }
}

/// A path as a person writes it: `.` and `name/..` removed lexically, and relative to the
/// working directory when inside it (`master/../models/scenes/../../results/x` -> `results/x`).
pub fn tidy_path(p: &Path) -> PathBuf {
    use std::path::Component;
    let mut out: Vec<Component> = Vec::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => match out.last() {
                Some(Component::Normal(_)) => {
                    out.pop();
                }
                Some(Component::RootDir | Component::Prefix(_)) => {}
                _ => out.push(c),
            },
            c => out.push(c),
        }
    }
    let t: PathBuf = out.iter().collect();
    let t = if t.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        t
    };
    if t.is_absolute()
        && let Ok(cwd) = std::env::current_dir()
        && let Ok(rel) = t.strip_prefix(&cwd)
    {
        return if rel.as_os_str().is_empty() {
            PathBuf::from(".")
        } else {
            rel.to_path_buf()
        };
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[run]
step = 0.001
beats = 2
cycle_length = 1.2
[[fmu]]
name = "heart"
path = "h.fmu"
[[fmu]]
name = "circulation"
path = "c.fmu"
parameters = { R_SysArt = 0.03, scene = { path = "x.toml" } }
[coupling]
heart = "heart"
circulation = "circulation"
pairs = [{ input = "p_LV", output = "V_LV", initial_pressure = 8.0 }]
"#;

    fn load(t: &str) -> Result<LoadedScene, String> {
        LoadedScene::from_str(t, Path::new("scenes/test.toml"))
    }

    #[test]
    fn paths_are_tidy() {
        assert_eq!(
            tidy_path(Path::new(
                "master/../models/scenes/../../results/lv-ellipsoid"
            )),
            PathBuf::from("results/lv-ellipsoid")
        );
        assert_eq!(tidy_path(Path::new("./a/./b/..")), PathBuf::from("a"));
        assert_eq!(tidy_path(Path::new("../x/../y")), PathBuf::from("../y"));
        assert_eq!(tidy_path(Path::new("/../a")), PathBuf::from("/a"));
        let cwd = std::env::current_dir().unwrap();
        assert_eq!(
            tidy_path(&cwd.join("m/../results/r")),
            PathBuf::from("results/r")
        );
        let s = load(&GOOD.replace("[run]", "output = \"../../results/t\"\n[run]")).unwrap();
        assert_eq!(s.output_dir(), PathBuf::from("../results/t"));
    }

    #[test]
    fn good_scene_loads_with_defaults() {
        let s = load(GOOD).unwrap();
        let c = s.scene.coupling.as_ref().unwrap();
        assert_eq!(c.tolerance, 1e-7);
        assert!((s.end_time() - 2.4).abs() < 1e-12);
        assert_eq!(s.resolve("h.fmu"), PathBuf::from("scenes/h.fmu"));
    }

    /// Each bad scene names the file and the key (and where it applies, the allowed values).
    #[test]
    fn bad_scenes_give_errors_naming_file_and_key() {
        let cases: &[(&str, &str, &[&str])] = &[
            (
                "step = 0.001",
                "stpe = 0.001",
                &["test.toml", "unknown field `stpe`", "step"],
            ),
            (
                "step = 0.001",
                "step = -1.0",
                &["test.toml", "run.step", "(0, 1]"],
            ),
            (
                "step = 0.001",
                "step = \"fast\"",
                &["test.toml", "step", "string"],
            ),
            (
                "heart = \"heart\"",
                "heart = \"hart\"",
                &[
                    "coupling.heart",
                    "\"hart\"",
                    "allowed: \"heart\", \"circulation\"",
                ],
            ),
            (
                "beats = 2",
                "beats = 2\nend_time = 3.0",
                &["key `run`", "not both"],
            ),
            (
                "[coupling]",
                "[coupling]\ntolerance = 0.0",
                &["coupling.tolerance", "(0, 1] mL"],
            ),
            (
                "[coupling]",
                "[coupling]\npredictor = \"cubic\"",
                &["coupling.predictor", "\"quadratic\""],
            ),
            (
                "[coupling]",
                "[coupling]\ncurvature = \"cubic\"",
                &["coupling.curvature", "\"secant\", \"none\""],
            ),
            (
                "[coupling]",
                "[coupling]\ncirculation_solve = \"implicit\"",
                &["coupling.circulation_solve", "\"exact\", \"linearized\""],
            ),
            (
                "[coupling]",
                "[coupling]\nheart_jacobian = \"never\"",
                &["coupling.heart_jacobian", "\"per-step\", \"every-try\""],
            ),
            (
                "path = \"h.fmu\"",
                "path = \"h.fmu\"\njacobian = \"exact\"",
                &["fmu[0].jacobian", "finite-difference"],
            ),
            (
                "R_SysArt = 0.03",
                "R_SysArt = [1, 2]",
                &["fmu[1].parameters.R_SysArt", "allowed values"],
            ),
            ("cycle_length = 1.2", "", &["run.cycle_length", "required"]),
        ];
        for (from, to, needles) in cases {
            let text = GOOD.replacen(from, to, 1);
            let e = load(&text).expect_err(&format!("should fail: {to}"));
            for n in *needles {
                assert!(e.contains(n), "error {e:?} should contain {n:?}");
            }
        }
    }
}

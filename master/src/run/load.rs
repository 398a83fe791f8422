//! Stage `load` of `cosim run`: load every FMU of the scene, instantiate it and apply the
//! parameter overrides of the scene and of `--set`, each checked against the model description
//! (name, causality, variability, type, declared range; issue 3, item 2).
//!
//! An FMU that declares a String parameter `results_dir` gets the run's results folder (unless
//! the scene sets it), so `cosim run --out DIR` puts the FMU's own files (the 3D heart's VTU
//! and EDPVR files) under DIR too (issue 16).

use crate::coupling::UnitError;
use crate::fmu::{Fmu, Instance};
use crate::model_description::VarType;
use crate::scene::LoadedScene;

use super::RunOptions;
use std::path::Path;

/// The String parameter through which an FMU learns the run's results folder.
const RESULTS_DIR: &str = "results_dir";

/// A loaded, instantiated FMU of the scene.
pub(super) struct Member {
    pub name: String,
    pub inst: Instance,
    /// Recorded variables: (column, vr, type).
    pub record: Vec<(String, u32, VarType)>,
}

pub(super) fn unit_err(e: UnitError) -> String {
    e.to_string()
}

/// Load and instantiate the scene's FMUs in scene order, parameters applied.
pub(super) fn load(
    scene: &LoadedScene,
    opts: &RunOptions,
    out_dir: &Path,
) -> Result<Vec<Member>, String> {
    let mut members = Vec::new();
    for (i, f) in scene.scene.fmu.iter().enumerate() {
        let path = scene.resolve(&f.path);
        let fmu = Fmu::load(&path)
            .map_err(|e| format!("{}: key `fmu[{i}].path`: {e}", scene.path.display()))?;
        let mut inst = fmu.instantiate(&f.name, f.logging)?;
        for (k, v) in &f.parameters {
            apply_param(scene, &format!("fmu[{i}].parameters.{k}"), &mut inst, k, v)?;
        }
        for (fm, k, v) in &opts.set {
            if fm == &f.name {
                apply_param(scene, &format!("--set {fm}.{k}"), &mut inst, k, v)?;
            }
        }
        let set_here = f.parameters.contains_key(RESULTS_DIR)
            || opts
                .set
                .iter()
                .any(|(fm, k, _)| fm == &f.name && k == RESULTS_DIR);
        if let Some(var) = inst.md().var(RESULTS_DIR).cloned()
            && var.ty == VarType::String
            && var.causality == "parameter"
            && !set_here
        {
            let abs = std::path::absolute(out_dir).unwrap_or_else(|_| out_dir.to_path_buf());
            inst.set_string(var.vr, &abs.to_string_lossy())
                .map_err(|e| format!("{}: {RESULTS_DIR}: {e}", f.name))?;
        }
        members.push(Member {
            name: f.name.clone(),
            inst,
            record: Vec::new(),
        });
    }
    Ok(members)
}

/// Apply one parameter override with the checks of issue 3, item 2.
fn apply_param(
    scene: &LoadedScene,
    key: &str,
    inst: &mut Instance,
    name: &str,
    v: &toml::Value,
) -> Result<(), String> {
    let err = |m: String| format!("{}: key `{key}`: {m}", scene.path.display());
    let md = inst.md();
    let Some(var) = md.var(name).cloned() else {
        let params = md.names_with_causality("parameter");
        let near: Vec<&str> = params
            .iter()
            .copied()
            .filter(|p| {
                p.to_lowercase()
                    .contains(&name.to_lowercase()[..name.len().min(3)])
            })
            .take(8)
            .collect();
        return Err(err(format!(
            "{} has no variable {name:?}; its parameters include: {}",
            inst.fmu.source.display(),
            if near.is_empty() {
                params
                    .iter()
                    .take(12)
                    .copied()
                    .collect::<Vec<_>>()
                    .join(", ")
            } else {
                near.join(", ")
            }
        )));
    };
    if !(var.causality == "parameter" || var.causality == "input") || var.variability == "constant"
    {
        return Err(err(format!(
            "{name} is a {} {} variable; only parameters and inputs can be set",
            var.variability, var.causality
        )));
    }
    let range = |x: f64| -> Result<(), String> {
        if var.min.is_some_and(|m| x < m) || var.max.is_some_and(|m| x > m) || !x.is_finite() {
            return Err(err(format!(
                "{x} is outside the allowed range [{}, {}] of {name}",
                var.min.map(|m| m.to_string()).unwrap_or("-inf".into()),
                var.max.map(|m| m.to_string()).unwrap_or("inf".into())
            )));
        }
        Ok(())
    };
    let mismatch = |got: &str| err(format!("{name} is {}, got {got}", var.ty.as_str()));
    match (var.ty, v) {
        (VarType::Real, toml::Value::Float(x)) => {
            range(*x)?;
            inst.set_real(&[var.vr], &[*x]).map_err(unit_err)
        }
        (VarType::Real, toml::Value::Integer(x)) => {
            range(*x as f64)?;
            inst.set_real(&[var.vr], &[*x as f64]).map_err(unit_err)
        }
        (VarType::Integer | VarType::Enumeration, toml::Value::Integer(x)) => {
            range(*x as f64)?;
            let x =
                i32::try_from(*x).map_err(|_| err(format!("{x} does not fit a 32-bit Integer")))?;
            inst.set_integer(&[var.vr], &[x]).map_err(unit_err)
        }
        (VarType::Boolean, toml::Value::Boolean(x)) => {
            inst.set_boolean(&[var.vr], &[*x]).map_err(unit_err)
        }
        (VarType::String, toml::Value::String(s)) => inst.set_string(var.vr, s).map_err(unit_err),
        (VarType::String, toml::Value::Table(t)) => {
            let p = t.get("path").and_then(|x| x.as_str()).unwrap_or_default();
            // "@self": the scene file itself (e.g. its [heart] table is the heart FMU's scene).
            let full = if p == "@self" {
                scene.path.clone()
            } else {
                scene.resolve(p)
            };
            if !full.exists() {
                return Err(err(format!("file {} does not exist", full.display())));
            }
            let full = std::path::absolute(&full).unwrap_or(full);
            inst.set_string(var.vr, &full.to_string_lossy())
                .map_err(unit_err)
        }
        (_, toml::Value::Float(_)) => Err(mismatch("a number with a fraction")),
        (_, toml::Value::Integer(_)) => Err(mismatch("an integer")),
        (_, toml::Value::Boolean(_)) => Err(mismatch("a boolean")),
        (_, toml::Value::String(_)) => Err(mismatch("a string")),
        (_, toml::Value::Table(_)) => Err(mismatch("a { path } table")),
        _ => Err(mismatch("an unsupported value")),
    }
}

pub(super) fn read_value(inst: &mut Instance, vr: u32, ty: VarType) -> Result<f64, UnitError> {
    match ty {
        VarType::Real => {
            let mut x = [0.0];
            inst.get_real(&[vr], &mut x)?;
            Ok(x[0])
        }
        VarType::Integer | VarType::Enumeration => {
            let mut x = [0];
            inst.get_integer(&[vr], &mut x)?;
            Ok(x[0] as f64)
        }
        VarType::Boolean => {
            let mut x = [false];
            inst.get_boolean(&[vr], &mut x)?;
            Ok(if x[0] { 1.0 } else { 0.0 })
        }
        VarType::String => Ok(f64::NAN),
    }
}

/// Parse `fmu.param=value` (value as TOML: 1.5, true, "text").
pub fn parse_set(s: &str) -> Result<(String, String, toml::Value), String> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| format!("--set {s:?}: write fmu.parameter=value"))?;
    let (f, p) = k
        .trim()
        .split_once('.')
        .ok_or_else(|| format!("--set {s:?}: write fmu.parameter=value"))?;
    let t: toml::Table = toml::from_str(&format!("x = {}", v.trim()))
        .or_else(|_| toml::from_str(&format!("x = {:?}", v.trim())))
        .map_err(|e| format!("--set {s:?}: {e}"))?;
    Ok((f.to_string(), p.to_string(), t["x"].clone()))
}

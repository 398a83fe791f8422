//! `cosim run`: load the FMUs of a scene, check them against the scene, initialize, step
//! (strongly coupled pair plus any uncoupled FMUs), record, and write the results folder
//! (DESIGN.md section 5): `timeseries.csv`, `coupling.csv`, `meta.toml`, `report.md`, plots.
//!
//! Results are streamed to disk while the run goes, so a diagnosed stop (or a crash) leaves
//! everything up to the last accepted step intact.
//!
//! Initialization (issue 3, item 3): the heart FMU gets the initial (diastatic) pressures and is
//! initialized first; its volumes then set the circulation's initial-volume parameters, so both
//! sides start consistent.

use crate::coupling::{
    Coupler, CouplingOptions, Diagnosis, InputHold, JacobianSource, Predictor, StepStatus, Unit,
    UnitError,
};
use crate::fmu::{CoupledView, Fmu, Instance};
use crate::model_description::VarType;
use crate::scene::LoadedScene;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Overrides from the command line or from studies.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    pub out: Option<PathBuf>,
    pub step: Option<f64>,
    pub tolerance: Option<f64>,
    pub beats: Option<u32>,
    pub end_time: Option<f64>,
    /// Show a progress bar on a terminal.
    pub progress: bool,
    /// Skip report.md and plots (studies write their own).
    pub no_report: bool,
    /// Extra parameter overrides `fmu.param = value` applied after the scene's.
    pub set: Vec<(String, String, toml::Value)>,
}

/// What happened.
#[derive(Debug, Clone)]
pub struct RunSummary {
    pub out_dir: PathBuf,
    pub t_end: f64,
    pub steps: usize,
    pub substeps: usize,
    pub mean_iterations: f64,
    pub max_residual: f64,
    pub rollbacks: usize,
    pub fd_steps: usize,
    pub wall_s: f64,
    /// Diagnosed stop of the coupling.
    pub stopped: Option<Diagnosis>,
    /// An FMU ended the run (terminated) at this time.
    pub terminated: Option<(String, f64)>,
    /// Time at which the limit-cycle variable became true.
    pub limit_cycle_at: Option<f64>,
    pub notes: Vec<String>,
}

impl RunSummary {
    pub fn ok(&self) -> bool {
        self.stopped.is_none()
    }
}

/// A loaded, instantiated FMU of the scene.
struct Member {
    name: String,
    inst: Instance,
    /// Recorded variables: (column, vr, type).
    record: Vec<(String, u32, VarType)>,
}

fn unit_err(e: UnitError) -> String {
    e.to_string()
}

fn jac_source(s: Option<&str>) -> JacobianSource {
    match s {
        Some("directional") => JacobianSource::Directional,
        Some("finite-difference") => JacobianSource::FiniteDifference,
        _ => JacobianSource::Auto,
    }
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

fn read_value(inst: &mut Instance, vr: u32, ty: VarType) -> Result<f64, UnitError> {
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

/// Streaming writer of the two CSV files.
struct Recorder {
    ts: std::io::BufWriter<std::fs::File>,
    cp: std::io::BufWriter<std::fs::File>,
}

impl Recorder {
    fn row(&mut self, vals: &[f64]) -> std::io::Result<()> {
        let mut first = true;
        for v in vals {
            if !first {
                self.ts.write_all(b",")?;
            }
            first = false;
            write!(self.ts, "{v}")?;
        }
        self.ts.write_all(b"\n")
    }
}

/// Run a scene. `Err` only for problems before stepping (scene/FMU mismatch, missing files);
/// a coupling that fails mid-run returns `Ok` with `stopped` set, results written.
pub fn run_scene(scene: &LoadedScene, opts: &RunOptions) -> Result<RunSummary, String> {
    crate::fmu::install_logger(true);
    let wall0 = Instant::now();
    let sc = &scene.scene;
    let step = opts.step.unwrap_or(sc.run.step);
    if step.is_nan() || step <= 0.0 {
        return Err(format!("step must be > 0, got {step}"));
    }
    let t0 = sc.run.start_time;
    let t_end = if let Some(t) = opts.end_time {
        t
    } else if let Some(b) = opts.beats {
        t0 + b as f64
            * sc.run.cycle_length.ok_or_else(|| {
                format!("{}: --beats needs run.cycle_length", scene.path.display())
            })?
    } else {
        scene.end_time()
    };
    let n_steps = ((t_end - t0) / step - 1e-9).ceil().max(0.0) as usize;
    let out_dir = opts.out.clone().unwrap_or_else(|| scene.output_dir());
    std::fs::create_dir_all(&out_dir)
        .map_err(|e| format!("results folder {}: {e}", out_dir.display()))?;

    // Load and instantiate.
    let mut members: Vec<Member> = Vec::new();
    for (i, f) in sc.fmu.iter().enumerate() {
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
        members.push(Member {
            name: f.name.clone(),
            inst,
            record: Vec::new(),
        });
    }
    let idx = |n: &str| members.iter().position(|m| m.name == n).expect("validated");

    // Coupling set-up and checks against the model descriptions.
    struct Pairing {
        ia: usize,
        ib: usize,
        in_a: Vec<u32>,
        out_a: Vec<u32>,
        in_b: Vec<u32>,
        out_b: Vec<u32>,
        init_vol_b: Vec<Option<u32>>,
        p0: Vec<f64>,
        labels: Vec<String>,
        opts: CouplingOptions,
    }
    let mut pairing: Option<Pairing> = None;
    if let Some(c) = &sc.coupling {
        let (ia, ib) = (idx(&c.heart), idx(&c.circulation));
        let mut pr = Pairing {
            ia,
            ib,
            in_a: vec![],
            out_a: vec![],
            in_b: vec![],
            out_b: vec![],
            init_vol_b: vec![],
            p0: vec![],
            labels: vec![],
            opts: CouplingOptions {
                tol: opts.tolerance.unwrap_or(c.tolerance),
                max_iter: c.max_iterations,
                max_halvings: c.max_halvings,
                predictor: match c.predictor.as_deref() {
                    Some("constant") => Predictor::Constant,
                    Some("linear") => Predictor::Linear,
                    _ => Predictor::Quadratic,
                },
                inputs: match c.inputs.as_deref() {
                    Some("held") => InputHold::Held,
                    _ => InputHold::Ramp,
                },
                jacobian_a: jac_source(sc.fmu[ia].jacobian.as_deref()),
                jacobian_b: jac_source(sc.fmu[ib].jacobian.as_deref()),
                ..Default::default()
            },
        };
        for &m in &[ia, ib] {
            let inst = &members[m].inst;
            if !inst.can_get_and_set_state() {
                return Err(format!(
                    "{}: FMU {} ({}) cannot get and set its state (canGetAndSetFMUstate); the strong coupling rolls back every iteration",
                    scene.path.display(),
                    members[m].name,
                    inst.fmu.source.display()
                ));
            }
        }
        for (k, p) in c.pairs.iter().enumerate() {
            let key = |f: &str| format!("coupling.pairs[{k}].{f}");
            let mut units: [Option<String>; 2] = [None, None];
            for (side, &m) in [ia, ib].iter().enumerate() {
                let inst = &members[m].inst;
                let md = inst.md();
                for (nm, want, field) in [
                    (&p.input, "input", "input"),
                    (&p.output, "output", "output"),
                ] {
                    let Some(v) = md.var(nm) else {
                        let have = md.names_with_causality(want).join(", ");
                        return Err(format!(
                            "{}: key `{}`: FMU {} has no variable {nm:?}; its {want}s are: {have}",
                            scene.path.display(),
                            key(field),
                            members[m].name
                        ));
                    };
                    if v.causality != want || v.ty != VarType::Real {
                        return Err(format!(
                            "{}: key `{}`: {nm:?} of FMU {} is a {} {}; a coupled {field} must be a Real {want}",
                            scene.path.display(),
                            key(field),
                            members[m].name,
                            v.ty.as_str(),
                            v.causality
                        ));
                    }
                    if field == "output" {
                        units[side] = v.unit.clone();
                    }
                }
            }
            if let (Some(ua), Some(ub)) = (&units[0], &units[1])
                && ua != ub
            {
                return Err(format!(
                    "{}: key `{}`: unit mismatch: {} declares {ua:?}, {} declares {ub:?}",
                    scene.path.display(),
                    key("output"),
                    members[ia].name,
                    members[ib].name
                ));
            }
            let a = &members[ia].inst;
            let b = &members[ib].inst;
            pr.in_a.push(a.vr(&p.input, VarType::Real)?);
            pr.out_a.push(a.vr(&p.output, VarType::Real)?);
            pr.in_b.push(b.vr(&p.input, VarType::Real)?);
            pr.out_b.push(b.vr(&p.output, VarType::Real)?);
            pr.init_vol_b.push(match &p.initial_volume_parameter {
                Some(n) => Some(b.vr(n, VarType::Real).map_err(|e| {
                    format!(
                        "{}: key `{}`: {e}",
                        scene.path.display(),
                        key("initial_volume_parameter")
                    )
                })?),
                None => None,
            });
            pr.p0.push(p.initial_pressure);
            pr.labels
                .push(p.input.strip_prefix("p_").unwrap_or(&p.input).to_string());
        }
        pairing = Some(pr);
    }

    // Initialization: heart first, its volumes into the circulation's initial-volume parameters.
    let tol_fmu = sc.run.fmu_tolerance;
    let init = |m: &mut Member| -> Result<(), String> {
        m.inst
            .setup_experiment(tol_fmu, t0, Some(t_end))
            .map_err(unit_err)?;
        m.inst.enter_initialization_mode().map_err(unit_err)?;
        m.inst.exit_initialization_mode().map_err(unit_err)
    };
    let mut v_heart0 = Vec::new();
    if let Some(pr) = &pairing {
        let a = &mut members[pr.ia];
        a.inst.set_real(&pr.in_a, &pr.p0).map_err(unit_err)?;
        init(a)?;
        v_heart0 = vec![0.0; pr.p0.len()];
        a.inst
            .get_real(&pr.out_a, &mut v_heart0)
            .map_err(unit_err)?;
        let b = &mut members[pr.ib];
        b.inst.set_real(&pr.in_b, &pr.p0).map_err(unit_err)?;
        for (k, vr) in pr.init_vol_b.iter().enumerate() {
            if let Some(vr) = vr {
                b.inst.set_real(&[*vr], &[v_heart0[k]]).map_err(unit_err)?;
            }
        }
        init(b)?;
    }
    for (i, m) in members.iter_mut().enumerate() {
        if pairing.as_ref().is_none_or(|p| i != p.ia && i != p.ib) {
            init(m)?;
        }
    }

    // Recorded columns.
    let wanted: Option<Vec<(String, String)>> = sc.record.variables.as_ref().map(|v| {
        v.iter()
            .map(|s| {
                let (a, b) = s.split_once('.').expect("validated");
                (a.to_string(), b.to_string())
            })
            .collect()
    });
    for m in &mut members {
        let md = m.inst.md().clone();
        match &wanted {
            Some(w) => {
                for (f, v) in w.iter().filter(|(f, _)| f == &m.name) {
                    let var = md.var(v).ok_or_else(|| {
                        format!(
                            "{}: key `record.variables`: FMU {f} has no variable {v:?}",
                            scene.path.display()
                        )
                    })?;
                    if var.ty == VarType::String {
                        return Err(format!(
                            "{}: key `record.variables`: {f}.{v} is a String; only numbers are recorded",
                            scene.path.display()
                        ));
                    }
                    m.record.push((format!("{f}.{v}"), var.vr, var.ty));
                }
            }
            None => {
                for var in md
                    .variables
                    .iter()
                    .filter(|v| v.causality == "output" && v.ty != VarType::String)
                {
                    m.record
                        .push((format!("{}.{}", m.name, var.name), var.vr, var.ty));
                }
            }
        }
    }
    let limit_var = if sc.run.stop_at_limit_cycle || sc.coupling.is_some() {
        let lv = scene.limit_cycle_variable();
        let (f, v) = lv
            .split_once('.')
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .unwrap_or_default();
        members.iter().position(|m| m.name == f).and_then(|i| {
            let var = members[i].inst.md().var(&v)?;
            Some((i, var.vr, var.ty))
        })
    } else {
        None
    };
    if sc.run.stop_at_limit_cycle && limit_var.is_none() {
        return Err(format!(
            "{}: key `run.limit_cycle_variable`: {} does not exist",
            scene.path.display(),
            scene.limit_cycle_variable()
        ));
    }

    let mut header: Vec<String> = vec!["time".into()];
    if let Some(pr) = &pairing {
        for l in &pr.labels {
            header.push(format!("p_{l}"));
        }
    }
    for m in &members {
        header.extend(m.record.iter().map(|r| r.0.clone()));
    }
    let ts = std::fs::File::create(out_dir.join("timeseries.csv"))
        .map_err(|e| format!("{}: {e}", out_dir.display()))?;
    let cp = std::fs::File::create(out_dir.join("coupling.csv"))
        .map_err(|e| format!("{}: {e}", out_dir.display()))?;
    let mut rec = Recorder {
        ts: std::io::BufWriter::new(ts),
        cp: std::io::BufWriter::new(cp),
    };
    let io = |e: std::io::Error| format!("writing results: {e}");
    writeln!(rec.ts, "{}", header.join(",")).map_err(io)?;
    writeln!(rec.cp, "step,t,h,iterations,residual_mL,rollbacks,fd_steps").map_err(io)?;

    let mut coupler = pairing.as_ref().map(|pr| {
        let (a, b) = two(&mut members, pr.ia, pr.ib);
        let va = CoupledView {
            inst: &mut a.inst,
            inputs: &pr.in_a,
            outputs: &pr.out_a,
        };
        let vb = CoupledView {
            inst: &mut b.inst,
            inputs: &pr.in_b,
            outputs: &pr.out_b,
        };
        let mut c = Coupler::new(pr.p0.len(), pr.opts.clone(), t0, pr.p0.clone(), &va, &vb);
        c.watch(pr.labels.clone(), t0, sc.run.cycle_length);
        c
    });
    let mut limit_cycle = sc
        .run
        .cycle_length
        .map(|c| crate::safeguards::LimitCycle::new(t0, c));
    let mut notes = Vec::new();
    if let (Some(pr), Some(_)) = (&pairing, &coupler) {
        let mut vb = vec![0.0; pr.p0.len()];
        members[pr.ib]
            .inst
            .get_real(&pr.out_b, &mut vb)
            .map_err(unit_err)?;
        let r0 = v_heart0
            .iter()
            .zip(&vb)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        notes.push(format!(
            "initial residual max |V_heart - V_circ| = {r0:.3e} mL"
        ));
    }

    let write_row = |members: &mut Vec<Member>,
                     rec: &mut Recorder,
                     t: f64,
                     p: Option<&[f64]>|
     -> Result<(), String> {
        let mut row = vec![t];
        if let Some(p) = p {
            row.extend_from_slice(p);
        }
        for m in members.iter_mut() {
            for (_, vr, ty) in &m.record {
                row.push(read_value(&mut m.inst, *vr, *ty).map_err(unit_err)?);
            }
        }
        rec.row(&row).map_err(io)
    };
    write_row(
        &mut members,
        &mut rec,
        t0,
        coupler.as_ref().map(|c| c.current()),
    )?;

    let record_every = sc
        .record
        .interval
        .map(|iv| ((iv / step).round() as usize).max(1))
        .unwrap_or(1);
    let bar = if opts.progress && std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        let pb = indicatif::ProgressBar::new(n_steps as u64);
        pb.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} t = {msg} | {per_sec} steps | ETA {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Some(pb)
    } else {
        None
    };

    let mut summary = RunSummary {
        out_dir: out_dir.clone(),
        t_end: t0,
        steps: 0,
        substeps: 0,
        mean_iterations: 0.0,
        max_residual: 0.0,
        rollbacks: 0,
        fd_steps: 0,
        wall_s: 0.0,
        stopped: None,
        terminated: None,
        limit_cycle_at: None,
        notes,
    };
    let mut it_sum = 0usize;
    let cycle = sc.run.cycle_length;
    'steps: for k in 0..n_steps {
        let t = t0 + k as f64 * step;
        let t_next = if k + 1 == n_steps {
            t_end
        } else {
            t0 + (k + 1) as f64 * step
        };
        let h = t_next - t;
        let mut t_done = t_next;
        if let (Some(pr), Some(c)) = (&pairing, coupler.as_mut()) {
            let (a, b) = two(&mut members, pr.ia, pr.ib);
            let mut va = CoupledView {
                inst: &mut a.inst,
                inputs: &pr.in_a,
                outputs: &pr.out_a,
            };
            let mut vb = CoupledView {
                inst: &mut b.inst,
                inputs: &pr.in_b,
                outputs: &pr.out_b,
            };
            match c.advance(&mut va as &mut dyn Unit, &mut vb as &mut dyn Unit, t, h) {
                Ok(reps) => {
                    for r in &reps {
                        summary.substeps += 1;
                        it_sum += r.iterations;
                        summary.max_residual = summary.max_residual.max(r.residual);
                        summary.rollbacks += r.rollbacks;
                        summary.fd_steps += r.fd_steps;
                        writeln!(
                            rec.cp,
                            "{},{},{},{},{:e},{},{}",
                            k + 1,
                            r.t,
                            r.h,
                            r.iterations,
                            r.residual,
                            r.rollbacks,
                            r.fd_steps
                        )
                        .map_err(io)?;
                        if r.terminated {
                            summary.terminated = Some((pr_name(&members, pr.ia, pr.ib), r.t + r.h));
                            t_done = r.t + r.h;
                        }
                    }
                }
                Err(d) => {
                    summary.stopped = Some(d);
                    break 'steps;
                }
            }
        }
        for (i, m) in members.iter_mut().enumerate() {
            if pairing.as_ref().is_some_and(|p| i == p.ia || i == p.ib) {
                continue;
            }
            match m.inst.do_step(t, h) {
                Ok(StepStatus::Ok) => {}
                Ok(StepStatus::Terminated) => {
                    let ts = m.inst.last_successful_time().unwrap_or(t + h);
                    summary.terminated = Some((m.name.clone(), ts));
                    t_done = ts;
                }
                Err(e) => {
                    summary.stopped = Some(Diagnosis {
                        t,
                        h,
                        reason: e.to_string(),
                        ..Default::default()
                    });
                    break 'steps;
                }
            }
        }
        summary.steps = k + 1;
        summary.t_end = t_done;
        let last = k + 1 == n_steps || summary.terminated.is_some();
        let mut lc_now = false;
        if let Some((i, vr, ty)) = limit_var {
            let v = read_value(&mut members[i].inst, vr, ty).map_err(unit_err)?;
            let osc = coupler.as_ref().is_some_and(|c| c.oscillation_active());
            // declared when the criterion held at consecutive beat ends without oscillation
            let declared = match &mut limit_cycle {
                Some(lc) => lc.observe(t_done, v > 0.5, osc).map(|b| {
                    format!(
                        "limit cycle declared at the end of beat {b} (t = {t_done} s): the criterion held at {} consecutive beat ends with no oscillation active",
                        lc.consecutive
                    )
                }),
                None => (v > 0.5).then(|| format!("limit cycle criterion true at t = {t_done} s")),
            };
            if let Some(note) = declared
                && summary.limit_cycle_at.is_none()
            {
                summary.limit_cycle_at = Some(t_done);
                summary.notes.push(note);
                lc_now = sc.run.stop_at_limit_cycle;
            }
        }
        if (k + 1) % record_every == 0 || last || lc_now {
            write_row(
                &mut members,
                &mut rec,
                t_done,
                coupler.as_ref().map(|c| c.current()),
            )?;
        }
        if let Some(pb) = &bar
            && (k % 50 == 0 || last)
        {
            pb.set_position(k as u64 + 1);
            let beat = cycle
                .map(|c| format!(" s | beat {}", ((t_done - t0) / c).floor() as u64 + 1))
                .unwrap_or(" s".into());
            pb.set_message(format!("{t_done:.3}{beat}"));
        }
        if k % 200 == 0 {
            rec.ts.flush().map_err(io)?;
            rec.cp.flush().map_err(io)?;
        }
        if summary.terminated.is_some() || lc_now {
            break;
        }
    }
    if let Some(pb) = bar {
        pb.finish_and_clear();
    }
    rec.ts.flush().map_err(io)?;
    rec.cp.flush().map_err(io)?;
    summary.mean_iterations = if summary.substeps > 0 {
        it_sum as f64 / summary.substeps as f64
    } else {
        0.0
    };
    summary.wall_s = wall0.elapsed().as_secs_f64();
    if let Some(c) = &coupler {
        summary.notes.extend(c.notes.iter().cloned());
        let pr = pairing.as_ref().expect("coupler implies pairing");
        for (i, side) in [(0, pr.ia), (1, pr.ib)] {
            summary.notes.push(format!(
                "Jacobian of {}: {}",
                members[side].name,
                if c.uses_directional(i) {
                    "directional derivatives"
                } else {
                    "finite differences with rollback + Broyden"
                }
            ));
        }
    }
    for m in &mut members {
        let _ = m.inst.terminate();
    }
    let msgs = crate::fmu::take_messages();
    if !msgs.is_empty() {
        let mut f = std::fs::File::create(out_dir.join("fmu.log")).map_err(io)?;
        for m in msgs {
            writeln!(f, "[{}] {}: {}", m.level, m.instance, m.message).map_err(io)?;
        }
    }
    let meta = crate::report::Meta::from_run(
        scene,
        &summary,
        step,
        pairing.as_ref().map(|p| {
            (
                p.labels.clone(),
                sc.coupling.as_ref().expect("pairing").heart.clone(),
                sc.coupling.as_ref().expect("pairing").circulation.clone(),
                p.opts.tol,
            )
        }),
        t0,
    );
    meta.write(&out_dir.join("meta.toml"))?;
    if let Some(d) = &summary.stopped {
        let labels = pairing
            .as_ref()
            .map(|p| p.labels.clone())
            .unwrap_or_default();
        std::fs::write(out_dir.join("diagnosis.txt"), d.text(&labels)).map_err(io)?;
    }
    if !opts.no_report {
        crate::report::write_report(&out_dir)?;
    }
    Ok(summary)
}

fn pr_name(m: &[Member], a: usize, b: usize) -> String {
    format!("{}/{}", m[a].name, m[b].name)
}

/// Two distinct mutable elements of a slice.
fn two<T>(v: &mut [T], i: usize, j: usize) -> (&mut T, &mut T) {
    assert_ne!(i, j);
    if i < j {
        let (l, r) = v.split_at_mut(j);
        (&mut l[i], &mut r[0])
    } else {
        let (l, r) = v.split_at_mut(i);
        (&mut r[0], &mut l[j])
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

pub fn default_out(scene: &Path) -> PathBuf {
    PathBuf::from("results").join(
        scene
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or("run".into()),
    )
}

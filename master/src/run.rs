//! `cosim run` (docs/design.md section 5) as a pipeline of named stages, each in its own module:
//!
//! ```text
//!   plan -> load -> pair -> initialize -> record (open files) -> step -> write -> report
//! ```
//!
//! - [`Plan`]: times, step count and results folder from the scene and the overrides.
//! - `load`: load and instantiate every FMU, apply the parameter overrides (with the checks of
//!   issue 3, item 2).
//! - `pair`: the strongly coupled heart/circulation pair, checked against the model descriptions.
//! - `initialize`: heart first with the initial (diastatic) pressures; its volumes then set the
//!   circulation's initial-volume parameters, so both sides start consistent (issue 3, item 3).
//! - `write`: the recorded columns and the streaming `timeseries.csv`/`coupling.csv`; at the end
//!   `meta.toml`, `diagnosis.txt`, `fmu.log`.
//! - `step`: the communication-step loop (the coupled pair through `crate::coupling`, any other
//!   FMU with a plain doStep), recording as it goes.
//! - `crate::report`: `report.md` and plots, from the results folder alone.
//!
//! Results are streamed to disk in whole rows while the run goes, so a diagnosed stop, a signal
//! or a crash leaves everything up to the last accepted step intact.

mod initialize;
mod load;
mod pair;
mod step;
mod write;

pub use load::parse_set;

use crate::checkpoint::{self, Checkpoint, RunRecord};
use crate::coupling::Diagnosis;
use crate::scene::LoadedScene;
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
    /// Continue the run in `out` from its checkpoint (`cosim run --resume`, see [`resume`]).
    pub resume: bool,
    /// Start from the state saved in this run folder (or checkpoint file) instead of the
    /// scene's initial state (`--from`; the scene key `run.start_from` is the default).
    pub from: Option<PathBuf>,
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
    /// The beat (1-based, counted from the start of this run) at whose end the limit cycle was
    /// declared.
    pub limit_cycle_beat: Option<usize>,
    pub notes: Vec<String>,
    /// The signal (SIGINT, SIGTERM) that stopped the run after a whole step (`stopped` says where).
    pub signal: Option<i32>,
}

impl RunSummary {
    pub fn ok(&self) -> bool {
        self.stopped.is_none()
    }
}

/// Times and places of one run.
#[derive(Debug, Clone)]
pub struct Plan {
    pub t0: f64,
    pub t_end: f64,
    /// Communication step (s).
    pub step: f64,
    pub n_steps: usize,
    pub out_dir: PathBuf,
    /// Write a timeseries row every this many communication steps.
    pub record_every: usize,
}

impl Plan {
    pub fn new(scene: &LoadedScene, opts: &RunOptions) -> Result<Self, String> {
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
        let out_dir =
            crate::scene::tidy_path(&opts.out.clone().unwrap_or_else(|| scene.output_dir()));
        let record_every = sc
            .record
            .interval
            .map(|iv| ((iv / step).round() as usize).max(1))
            .unwrap_or(1);
        Ok(Plan {
            t0,
            t_end,
            step,
            n_steps,
            out_dir,
            record_every,
        })
    }

    /// Time at the end of communication step k (the last one ends exactly at t_end).
    pub fn t_of(&self, k: usize) -> f64 {
        if k == self.n_steps {
            self.t_end
        } else {
            self.t0 + k as f64 * self.step
        }
    }
}

/// Run a scene. `Err` only for problems before stepping (scene/FMU mismatch, missing files,
/// an unfit checkpoint); a coupling that fails mid-run returns `Ok` with `stopped` set, results
/// written.
pub fn run_scene(scene: &LoadedScene, opts: &RunOptions) -> Result<RunSummary, String> {
    crate::fmu::install_logger(true);
    let wall0 = Instant::now();
    let mut plan = Plan::new(scene, opts)?;
    let from_dir = opts.from.clone().or_else(|| {
        scene
            .scene
            .run
            .start_from
            .as_ref()
            .map(|p| scene.resolve(p))
    });
    let resumed = if opts.resume {
        let ck = Checkpoint::read(&plan.out_dir)?;
        plan.t0 = ck.master.run.t0;
        plan.t_end = ck.master.run.t_end;
        plan.n_steps = ck.master.run.n_steps;
        Some(ck)
    } else {
        None
    };
    let from = match (&resumed, &from_dir) {
        (None, Some(d)) => {
            let ck = Checkpoint::read(d)?;
            if !ck.master.at_beat_end {
                return Err(format!(
                    "{}: written at t = {} s, not at the end of a beat ({}); a run starts only from a beat-end state",
                    checkpoint::path_in(d).display(),
                    ck.master.t,
                    ck.master.reason
                ));
            }
            // The same duration, from the saved time on.
            let dt = ck.master.t - plan.t0;
            plan.t0 += dt;
            plan.t_end += dt;
            Some(ck)
        }
        _ => None,
    };
    std::fs::create_dir_all(&plan.out_dir)
        .map_err(|e| format!("results folder {}: {e}", plan.out_dir.display()))?;

    let mut members = load::load(scene, opts, &plan.out_dir)?;
    let mut pairing = pair::pair(scene, opts, &members)?;
    let fmus = step::fmu_records(&members);
    let labels = pairing
        .as_ref()
        .map(|p| p.labels.clone())
        .unwrap_or_default();
    let start = match (&resumed, &from) {
        (Some(ck), _) => {
            checkpoint::check_compatible(ck, &plan.out_dir, &fmus, &labels)?;
            step::Start::Resume(ck)
        }
        (None, Some(ck)) => {
            let d = from_dir.clone().expect("from");
            checkpoint::check_compatible(ck, &d, &fmus, &labels)?;
            // Initialize around the saved pressures (the saved states replace the rest).
            if let Some(pr) = pairing.as_mut() {
                pr.p0 = ck.master.inputs.clone();
            }
            step::Start::From(ck, d)
        }
        _ => step::Start::Fresh,
    };
    let record = RunRecord {
        scene: std::path::absolute(&scene.path)
            .unwrap_or_else(|_| scene.path.clone())
            .display()
            .to_string(),
        scene_hash: scene_hash(&scene.path)?,
        set: opts
            .set
            .iter()
            .map(|(f, k, v)| format!("{f}.{k}={v}"))
            .collect(),
        step: plan.step,
        tolerance: opts.tolerance,
        t0: plan.t0,
        t_end: plan.t_end,
        n_steps: plan.n_steps,
        record_every: plan.record_every,
        from: from_dir.as_ref().map(|d| d.display().to_string()),
    };
    if let Some(ck) = &resumed
        && ck.master.run != record
    {
        return Err(format!(
            "{}: the run was started with other options or another scene text (checkpoint: {:?}; now: {:?}); start it afresh instead",
            checkpoint::path_in(&plan.out_dir).display(),
            ck.master.run,
            record
        ));
    }
    let v_heart0 = initialize::initialize(scene, &plan, &mut members, pairing.as_ref())?;
    let columns = write::select_columns(scene, &mut members, pairing.as_ref())?;
    let limit_var = step::limit_variable(scene, &members)?;
    let rec = match &resumed {
        Some(ck) => write::Recorder::reopen(
            &plan.out_dir,
            ck.master.timeseries_bytes,
            ck.master.coupling_bytes,
        )?,
        None => write::Recorder::create(&plan.out_dir, &columns.header)?,
    };
    let mut stepper = step::Stepper::new(
        scene, &plan, members, pairing, &v_heart0, limit_var, rec, &start, record,
    )?;
    stepper.run(opts.progress)?;
    let summary = stepper.finish(wall0)?;
    write::finish(scene, &plan, &summary, stepper.pairing(), &columns.units)?;
    if !opts.no_report {
        crate::report::write_report(&plan.out_dir)?;
    }
    Ok(summary)
}

/// FNV-1a of a scene file's text (a resumed run must see the same scene).
fn scene_hash(path: &Path) -> Result<String, String> {
    let b = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(format!("{:016x}", checkpoint::fnv1a(&b)))
}

/// What `cosim run --resume DIR` found.
pub enum Resumed {
    /// The run had ended normally (at t, after `steps` communication steps): nothing was done.
    Complete { t: f64, steps: usize },
    /// The run was continued to its end.
    Ran(Box<RunSummary>),
}

/// `cosim run --resume DIR`: continue a killed (or interrupted) run from its checkpoint, with the
/// scene and options it was started with; a run that had ended is left as it is.
pub fn resume(dir: &Path, progress: bool) -> Result<Resumed, String> {
    let ck = Checkpoint::read(dir)?;
    if ck.master.complete {
        return Ok(Resumed::Complete {
            t: ck.master.t,
            steps: ck.master.k,
        });
    }
    let r = &ck.master.run;
    let scene = LoadedScene::load(Path::new(&r.scene))?;
    let set = r
        .set
        .iter()
        .map(|x| parse_set(x))
        .collect::<Result<Vec<_>, _>>()?;
    let opts = RunOptions {
        out: Some(dir.to_path_buf()),
        step: Some(r.step),
        tolerance: r.tolerance,
        end_time: Some(r.t_end),
        progress,
        set,
        resume: true,
        from: r.from.as_ref().map(PathBuf::from),
        ..Default::default()
    };
    run_scene(&scene, &opts).map(|r| Resumed::Ran(Box::new(r)))
}

pub fn default_out(scene: &Path) -> PathBuf {
    PathBuf::from("results").join(
        scene
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or("run".into()),
    )
}

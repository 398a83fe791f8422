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

/// Run a scene. `Err` only for problems before stepping (scene/FMU mismatch, missing files);
/// a coupling that fails mid-run returns `Ok` with `stopped` set, results written.
pub fn run_scene(scene: &LoadedScene, opts: &RunOptions) -> Result<RunSummary, String> {
    crate::fmu::install_logger(true);
    let wall0 = Instant::now();
    let plan = Plan::new(scene, opts)?;
    std::fs::create_dir_all(&plan.out_dir)
        .map_err(|e| format!("results folder {}: {e}", plan.out_dir.display()))?;

    let mut members = load::load(scene, opts, &plan.out_dir)?;
    let pairing = pair::pair(scene, opts, &members)?;
    let v_heart0 = initialize::initialize(scene, &plan, &mut members, pairing.as_ref())?;
    let columns = write::select_columns(scene, &mut members, pairing.as_ref())?;
    let limit_var = step::limit_variable(scene, &members)?;
    let rec = write::Recorder::create(&plan.out_dir, &columns.header)?;
    let mut stepper =
        step::Stepper::new(scene, &plan, members, pairing, &v_heart0, limit_var, rec)?;
    stepper.run(opts.progress)?;
    let summary = stepper.finish(wall0)?;
    write::finish(scene, &plan, &summary, stepper.pairing(), &columns.units)?;
    if !opts.no_report {
        crate::report::write_report(&plan.out_dir)?;
    }
    Ok(summary)
}

pub fn default_out(scene: &Path) -> PathBuf {
    PathBuf::from("results").join(
        scene
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or("run".into()),
    )
}

//! Stage `write` of `cosim run`: which columns are recorded, the streaming `timeseries.csv`
//! (time, coupled pressures, recorded variables) and `coupling.csv` (one row per accepted
//! substep), and at the end `fmu.log`, `meta.toml` and `diagnosis.txt`. The file formats are
//! `crate::results`' (whole rows, atomic small files).

use crate::coupling::StepReport;
use crate::model_description::VarType;
use crate::results::{CsvFile, Meta, MetricChamber, write_atomic};
use crate::scene::LoadedScene;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use super::load::{Member, read_value, unit_err};
use super::pair::Pairing;
use super::{Plan, RunSummary};

/// The timeseries columns and the unit of each (for the plot axes).
pub(super) struct Columns {
    pub header: Vec<String>,
    pub units: BTreeMap<String, String>,
}

/// Fill each member's `record` list: the scene's `record.variables`, else every non-String
/// output.
pub(super) fn select_columns(
    scene: &LoadedScene,
    members: &mut [Member],
    pairing: Option<&Pairing>,
) -> Result<Columns, String> {
    let mut units = BTreeMap::new();
    let wanted: Option<Vec<(String, String)>> = scene.scene.record.variables.as_ref().map(|v| {
        v.iter()
            .map(|s| {
                let (a, b) = s.split_once('.').expect("validated");
                (a.to_string(), b.to_string())
            })
            .collect()
    });
    for m in members.iter_mut() {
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
                    if let Some(u) = &var.unit {
                        units.insert(format!("{f}.{v}"), u.clone());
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
                    if let Some(u) = &var.unit {
                        units.insert(format!("{}.{}", m.name, var.name), u.clone());
                    }
                    m.record
                        .push((format!("{}.{}", m.name, var.name), var.vr, var.ty));
                }
            }
        }
    }
    let mut header: Vec<String> = vec!["time".into()];
    if let Some(pr) = pairing {
        for (l, u) in pr.labels.iter().zip(&pr.input_units) {
            header.push(format!("p_{l}"));
            if let Some(u) = u {
                units.insert(format!("p_{l}"), u.clone());
            }
        }
    }
    for m in members.iter() {
        header.extend(m.record.iter().map(|r| r.0.clone()));
    }
    Ok(Columns { header, units })
}

/// The two streaming CSV files of a run.
pub(super) struct Recorder {
    ts: CsvFile,
    cp: CsvFile,
}

impl Recorder {
    pub fn create(out_dir: &Path, header: &[String]) -> Result<Self, String> {
        Ok(Recorder {
            ts: CsvFile::create(&out_dir.join("timeseries.csv"), &header.join(","))?,
            cp: CsvFile::create(
                &out_dir.join("coupling.csv"),
                "step,t,h,iterations,residual_mL,rollbacks,fd_steps,jacobian_requests,first_residual_mL",
            )?,
        })
    }

    /// The files of a resumed run, cut to their lengths at the checkpoint.
    pub fn reopen(out_dir: &Path, ts_len: u64, cp_len: u64) -> Result<Self, String> {
        Ok(Recorder {
            ts: CsvFile::reopen(&out_dir.join("timeseries.csv"), ts_len)?,
            cp: CsvFile::reopen(&out_dir.join("coupling.csv"), cp_len)?,
        })
    }

    /// Bytes of timeseries.csv and coupling.csv on disk (after a flush).
    pub fn lengths(&self) -> (u64, u64) {
        (self.ts.written(), self.cp.written())
    }

    /// One timeseries row at time t: the coupled pressures, then every recorded variable.
    pub fn sample(
        &mut self,
        members: &mut [Member],
        t: f64,
        p: Option<&[f64]>,
    ) -> Result<(), String> {
        let mut row = vec![t];
        if let Some(p) = p {
            row.extend_from_slice(p);
        }
        for m in members.iter_mut() {
            for (_, vr, ty) in &m.record {
                row.push(read_value(&mut m.inst, *vr, *ty).map_err(unit_err)?);
            }
        }
        self.ts.row(&row);
        Ok(())
    }

    /// One coupling.csv row per accepted substep of communication step `step` (1-based).
    pub fn substep(&mut self, step: usize, r: &StepReport) {
        self.cp.line(&format!(
            "{},{},{},{},{:e},{},{},{},{:e}",
            step,
            r.t,
            r.h,
            r.iterations,
            r.residual,
            r.rollbacks,
            r.fd_steps,
            r.jacobian_requests,
            r.first_residual
        ));
    }

    /// Hand every queued whole row to the kernel.
    pub fn flush(&mut self) -> Result<(), String> {
        self.ts.flush()?;
        self.cp.flush()
    }
}

/// The closing files of a run: `fmu.log` (collected FMU messages), `meta.toml`, and for a
/// stopped run `diagnosis.txt`.
pub(super) fn finish(
    scene: &LoadedScene,
    plan: &Plan,
    summary: &RunSummary,
    pairing: Option<&Pairing>,
    units: &BTreeMap<String, String>,
) -> Result<(), String> {
    let out_dir = &plan.out_dir;
    let msgs = crate::fmu::take_messages();
    if !msgs.is_empty() {
        let mut s = String::new();
        for m in msgs {
            let _ = writeln!(s, "{m}");
        }
        write_atomic(&out_dir.join("fmu.log"), s.as_bytes())?;
    }
    let mut m = meta(scene, plan, summary, pairing);
    m.units = units.clone();
    m.write(&out_dir.join("meta.toml"))?;
    if let Some(d) = &summary.stopped {
        let labels = pairing.map(|p| p.labels.clone()).unwrap_or_default();
        // A stop on a signal has no failed attempt to show: the reason says where it stopped.
        let text = match summary.signal {
            Some(_) => format!("{d}\n"),
            None => d.text(&labels),
        };
        write_atomic(&out_dir.join("diagnosis.txt"), text.as_bytes())?;
    }
    Ok(())
}

/// The run's metadata for the results folder.
fn meta(scene: &LoadedScene, plan: &Plan, s: &RunSummary, pairing: Option<&Pairing>) -> Meta {
    let sc = &scene.scene;
    let (chambers, heart, circulation, tolerance) = match (pairing, &sc.coupling) {
        (Some(p), Some(c)) => (
            p.labels.clone(),
            Some(c.heart.clone()),
            Some(c.circulation.clone()),
            Some(p.opts.tol),
        ),
        _ => (vec![], None, None, None),
    };
    Meta {
        scene: scene.path.display().to_string(),
        description: sc.description.clone(),
        fmus: sc
            .fmu
            .iter()
            .map(|f| format!("{} = {}", f.name, f.path))
            .collect(),
        step: plan.step,
        tolerance,
        start_time: plan.t0,
        end_time: s.t_end,
        cycle_length: sc.run.cycle_length,
        atrial_systole_start: sc.report.atrial_systole_start.unwrap_or(0.0),
        atrial_systole_window: None,
        chambers,
        heart,
        circulation,
        steps: s.steps,
        substeps: s.substeps,
        mean_iterations: s.mean_iterations,
        max_residual_ml: s.max_residual,
        rollbacks: s.rollbacks,
        fd_steps: s.fd_steps,
        wall_s: s.wall_s,
        stopped: s.stopped.as_ref().map(|d| d.to_string()),
        terminated: s
            .terminated
            .as_ref()
            .map(|(n, t)| format!("{n} ended the run at t = {t} s")),
        limit_cycle_at: s.limit_cycle_at,
        notes: s.notes.clone(),
        plots: sc.report.plots,
        metrics: match (&sc.report.chambers, pairing, &sc.coupling) {
            (Some(ch), _, _) => ch.clone(),
            (None, Some(p), Some(c)) => p
                .labels
                .iter()
                .zip(&c.pairs)
                .map(|(l, pair)| MetricChamber {
                    name: l.clone(),
                    pressure: format!("p_{l}"),
                    volume: format!("{}.{}", c.heart, pair.output),
                })
                .collect(),
            _ => vec![],
        },
        atria: sc.report.atria.clone(),
        units: BTreeMap::new(),
    }
}

//! Stage `step` of `cosim run`: the communication-step loop. Step k covers [t_k, t_{k+1}]
//! (t_k = t0 + k h, the last step ends at t_end). The coupled pair advances through
//! `crate::coupling::Coupler::advance` (iterate to the tolerance, roll back and halve on
//! failure); every other FMU takes a plain doStep. A row is recorded every `record_every`
//! steps, at the last step and when the limit cycle stops the run; the rows reach the disk
//! after every step, whole.
//!
//! The loop stops at the end time, when an FMU terminates, at the limit cycle (if the scene
//! asks), with a diagnosis when a step cannot be completed (the coupler has then restored the
//! last accepted state, so what was recorded stays consistent), or after a whole step when
//! SIGINT/SIGTERM asked for a stop (`crate::signals`).

use crate::checkpoint::{Checkpoint, Counters, FmuRecord, MasterState, RunRecord};
use crate::coupling::{Coupler, Diagnosis, StepStatus, Unit};
use crate::model_description::VarType;
use crate::scene::LoadedScene;
use std::path::PathBuf;
use std::time::Instant;

use super::load::{Member, read_value, unit_err};
use super::pair::Pairing;
use super::write::Recorder;
use super::{Plan, RunSummary};

/// The limit-cycle variable (member, vr, type), when the scene stops at the limit cycle or
/// couples a pair (the report states when it was reached).
pub(super) fn limit_variable(
    scene: &LoadedScene,
    members: &[Member],
) -> Result<Option<(usize, u32, VarType)>, String> {
    let sc = &scene.scene;
    if !(sc.run.stop_at_limit_cycle || sc.coupling.is_some()) {
        return Ok(None);
    }
    let lv = scene.limit_cycle_variable();
    let (f, v) = lv.split_once('.').unwrap_or_default();
    let found = members.iter().position(|m| m.name == f).and_then(|i| {
        let var = members[i].inst.md().var(v)?;
        Some((i, var.vr, var.ty))
    });
    if sc.run.stop_at_limit_cycle && found.is_none() {
        return Err(format!(
            "{}: key `run.limit_cycle_variable`: {lv} does not exist",
            scene.path.display()
        ));
    }
    Ok(found)
}

/// How a run starts.
pub(super) enum Start<'c> {
    /// From the scene's initial state.
    Fresh,
    /// Continue this run from its own checkpoint (`cosim run --resume`).
    Resume(&'c Checkpoint),
    /// A new run from another run's saved state (`--from DIR`, `run.start_from`).
    From(&'c Checkpoint, PathBuf),
}

/// The running state of a scene between communication steps.
pub(super) struct Stepper<'s> {
    scene: &'s LoadedScene,
    plan: &'s Plan,
    members: Vec<Member>,
    pairing: Option<Pairing>,
    coupler: Option<Coupler>,
    limit_var: Option<(usize, u32, VarType)>,
    /// The limit-cycle criterion over consecutive beat ends (`crate::safeguards`).
    limit_cycle: Option<crate::safeguards::LimitCycle>,
    rec: Recorder,
    summary: RunSummary,
    /// Sum of the tries of all accepted substeps (for the mean).
    it_sum: usize,
    /// The first communication step to take (> 0 on a resumed run).
    k0: usize,
    /// What the checkpoints record of this run; None: some FMU cannot serialize its state.
    record: Option<RunRecord>,
    fmus: Vec<FmuRecord>,
    /// Wall time of the run before a resume (s), and when this process started stepping.
    wall_before: f64,
    started: Instant,
}

/// The FMUs of a run as a checkpoint names them.
pub(super) fn fmu_records(members: &[Member]) -> Vec<FmuRecord> {
    members
        .iter()
        .map(|m| FmuRecord {
            name: m.name.clone(),
            guid: m.inst.md().guid.clone(),
            model: m.inst.md().model_name.clone(),
        })
        .collect()
}

impl<'s> Stepper<'s> {
    /// Set up the coupler at t0 (or restore the checkpoint) and record the initial row.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        scene: &'s LoadedScene,
        plan: &'s Plan,
        mut members: Vec<Member>,
        pairing: Option<Pairing>,
        v_heart0: &[f64],
        limit_var: Option<(usize, u32, VarType)>,
        mut rec: Recorder,
        start: &Start,
        record: RunRecord,
    ) -> Result<Self, String> {
        let mut notes = Vec::new();
        let fmus = fmu_records(&members);
        let cycle = scene.scene.run.cycle_length;
        let ck = match start {
            Start::Fresh => None,
            Start::Resume(ck) => Some((*ck, None)),
            Start::From(ck, dir) => Some((*ck, Some(dir))),
        };
        if let Some((ck, dir)) = ck {
            let src = crate::checkpoint::path_in(dir.map_or(&plan.out_dir, |d| d));
            for m in members.iter_mut() {
                let st = ck
                    .state_of(&m.name)
                    .ok_or_else(|| format!("{}: no state of FMU {}", src.display(), m.name))?;
                m.inst.deserialize_state(st).map_err(|e| {
                    format!(
                        "{}: the state of FMU {} does not fit this scene's: {e}",
                        src.display(),
                        m.name
                    )
                })?;
            }
            if let Some(d) = dir {
                notes.push(format!(
                    "started from the state of {} at t = {} s",
                    d.display(),
                    crate::results::tidy_time(ck.master.t)
                ));
            }
        }
        let resume = match start {
            Start::Resume(ck) => Some(*ck),
            _ => None,
        };
        let coupler = match (&pairing, resume) {
            (Some(pr), Some(ck)) => {
                let mut c = ck.master.coupler.clone().ok_or_else(|| {
                    format!(
                        "{}: the checkpoint has no coupler state",
                        plan.out_dir.display()
                    )
                })?;
                c.opts = pr.opts.clone();
                Some(c)
            }
            (Some(pr), None) => {
                let p0 = match start {
                    Start::From(ck, _) => ck.master.inputs.clone(),
                    _ => pr.p0.clone(),
                };
                let (va, vb) = pr.views(&mut members);
                let mut c = Coupler::new(pr.p0.len(), pr.opts.clone(), plan.t0, p0, &va, &vb);
                c.watch(pr.labels.clone(), plan.t0, cycle);
                let mut v_a = v_heart0.to_vec();
                let mut v_circ = vec![0.0; pr.p0.len()];
                members[pr.ia]
                    .inst
                    .get_real(&pr.out_a, &mut v_a)
                    .map_err(unit_err)?;
                members[pr.ib]
                    .inst
                    .get_real(&pr.out_b, &mut v_circ)
                    .map_err(unit_err)?;
                let r0 = v_a
                    .iter()
                    .zip(&v_circ)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                notes.push(format!(
                    "initial residual max |V_heart - V_circ| = {r0:.3e} mL"
                ));
                Some(c)
            }
            _ => None,
        };
        let mut summary = RunSummary {
            out_dir: plan.out_dir.clone(),
            t_end: plan.t0,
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
            limit_cycle_beat: None,
            notes,
            signal: None,
        };
        let mut limit_cycle = cycle.map(|c| crate::safeguards::LimitCycle::new(plan.t0, c));
        let (mut it_sum, mut k0, mut wall_before) = (0, 0, 0.0);
        match resume {
            Some(ck) => {
                let m = &ck.master;
                let c = &m.counters;
                summary.t_end = m.t;
                summary.steps = c.steps;
                summary.substeps = c.substeps;
                summary.max_residual = c.max_residual;
                summary.rollbacks = c.rollbacks;
                summary.fd_steps = c.fd_steps;
                summary.limit_cycle_at = c.limit_cycle_at;
                summary.limit_cycle_beat = c.limit_cycle_beat;
                summary.terminated = c.terminated.clone();
                summary.notes = c.notes.clone();
                summary.notes.push(format!(
                    "resumed at t = {} s from the checkpoint of step {} ({})",
                    crate::results::tidy_time(m.t),
                    m.k,
                    m.reason
                ));
                limit_cycle = m.limit_cycle.clone();
                it_sum = c.it_sum;
                k0 = m.k;
                wall_before = c.wall_s;
            }
            None => {
                rec.sample(&mut members, plan.t0, coupler.as_ref().map(|c| c.current()))?;
                rec.flush()?;
            }
        }
        let serializable = members.iter().all(|m| m.inst.can_serialize_state());
        if !serializable {
            let names: Vec<&str> = members
                .iter()
                .filter(|m| !m.inst.can_serialize_state())
                .map(|m| m.name.as_str())
                .collect();
            summary.notes.push(format!(
                "no checkpoints: {} cannot serialize its state (canSerializeFMUstate)",
                names.join(", ")
            ));
        }
        let mut s = Stepper {
            scene,
            plan,
            members,
            pairing,
            coupler,
            limit_var,
            limit_cycle,
            rec,
            summary,
            it_sum,
            k0,
            record: serializable.then_some(record),
            fmus,
            wall_before,
            started: Instant::now(),
        };
        if resume.is_none() {
            s.checkpoint("start", false)?;
        }
        Ok(s)
    }

    /// Whether t is the end of a beat (or the start time).
    fn at_beat_end(&self, t: f64) -> bool {
        self.scene.scene.run.cycle_length.is_some_and(|c| {
            let b = (t - self.plan.t0) / c;
            (b - b.round()).abs() < 1e-6
        })
    }

    /// Save the run's state to `checkpoint.bin` (`crate::checkpoint`); `complete`: the run ended
    /// normally.
    fn checkpoint(&mut self, reason: &str, complete: bool) -> Result<(), String> {
        let Some(record) = self.record.clone() else {
            return Ok(());
        };
        self.rec.flush()?;
        let mut states = Vec::new();
        for m in self.members.iter_mut() {
            m.inst.save_state().map_err(unit_err)?;
            states.push((m.name.clone(), m.inst.serialize_state().map_err(unit_err)?));
        }
        let s = &self.summary;
        let (ts, cp) = self.rec.lengths();
        let ck = Checkpoint {
            master: MasterState {
                format: crate::checkpoint::FORMAT,
                run: record,
                fmus: self.fmus.clone(),
                labels: self
                    .pairing
                    .as_ref()
                    .map(|p| p.labels.clone())
                    .unwrap_or_default(),
                k: s.steps,
                t: s.t_end,
                at_beat_end: self.at_beat_end(s.t_end),
                complete,
                reason: reason.into(),
                counters: Counters {
                    steps: s.steps,
                    substeps: s.substeps,
                    it_sum: self.it_sum,
                    max_residual: s.max_residual,
                    rollbacks: s.rollbacks,
                    fd_steps: s.fd_steps,
                    limit_cycle_at: s.limit_cycle_at,
                    limit_cycle_beat: s.limit_cycle_beat,
                    terminated: s.terminated.clone(),
                    notes: s.notes.clone(),
                    wall_s: self.wall_before + self.started.elapsed().as_secs_f64(),
                },
                limit_cycle: self.limit_cycle.clone(),
                coupler: self.coupler.clone(),
                inputs: self
                    .coupler
                    .as_ref()
                    .map(|c| c.current().to_vec())
                    .unwrap_or_default(),
                timeseries_bytes: ts,
                coupling_bytes: cp,
            },
            states,
        };
        ck.write(&self.plan.out_dir)
    }

    pub fn pairing(&self) -> Option<&Pairing> {
        self.pairing.as_ref()
    }

    /// Step until the end time or a stop, with a progress bar on a terminal.
    pub fn run(&mut self, progress: bool) -> Result<(), String> {
        let n_steps = self.plan.n_steps;
        let bar = (progress && std::io::IsTerminal::is_terminal(&std::io::stderr())).then(|| {
            let pb = indicatif::ProgressBar::new(n_steps as u64);
            pb.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:30} t = {msg} | {per_sec} steps | ETA {eta}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            pb
        });
        let cycle = self.scene.scene.run.cycle_length;
        let mut ended = self.k0 >= n_steps;
        for k in self.k0..n_steps {
            let go_on = self.step(k)?;
            if let Some(pb) = &bar
                && (k % 50 == 0 || !go_on || k + 1 == n_steps)
            {
                let t = self.summary.t_end;
                pb.set_position(k as u64 + 1);
                let beat = cycle
                    .map(|c| format!(" s | beat {}", ((t - self.plan.t0) / c).floor() as u64 + 1))
                    .unwrap_or(" s".into());
                pb.set_message(format!("{t:.3}{beat}"));
            }
            if !go_on {
                ended = self.summary.stopped.is_none();
                break;
            }
            if let Some(sig) = crate::signals::requested() {
                self.interrupted(sig);
                self.checkpoint("signal", false)?;
                break;
            }
            if k + 1 == n_steps {
                ended = true;
            } else if self.at_beat_end(self.summary.t_end) {
                self.checkpoint("beat", false)?;
            }
        }
        if ended {
            self.checkpoint("end", true)?;
        }
        if let Some(pb) = bar {
            pb.finish_and_clear();
        }
        Ok(())
    }

    /// Communication step k. `Ok(false)`: the run ends here (stopped, terminated, limit cycle).
    pub fn step(&mut self, k: usize) -> Result<bool, String> {
        let t = self.plan.t_of(k);
        let h = self.plan.t_of(k + 1) - t;
        let mut t_done = t + h;
        if let (Some(pr), Some(c)) = (&self.pairing, self.coupler.as_mut()) {
            let (mut va, mut vb) = pr.views(&mut self.members);
            match c.advance(&mut va as &mut dyn Unit, &mut vb as &mut dyn Unit, t, h) {
                Ok(reps) => {
                    for r in &reps {
                        let s = &mut self.summary;
                        s.substeps += 1;
                        self.it_sum += r.iterations;
                        s.max_residual = s.max_residual.max(r.residual);
                        s.rollbacks += r.rollbacks;
                        s.fd_steps += r.fd_steps;
                        self.rec.substep(k + 1, r);
                        if r.terminated {
                            let names = format!(
                                "{}/{}",
                                self.members[pr.ia].name, self.members[pr.ib].name
                            );
                            s.terminated = Some((names, r.t + r.h));
                            t_done = r.t + r.h;
                        }
                    }
                }
                Err(mut d) => {
                    d.messages = self.unit_messages().into();
                    self.summary.stopped = Some(d);
                    return Ok(false);
                }
            }
        }
        for (i, m) in self.members.iter_mut().enumerate() {
            if self.pairing.as_ref().is_some_and(|p| p.is_member(i)) {
                continue;
            }
            match m.inst.do_step(t, h) {
                Ok(StepStatus::Ok) => {}
                Ok(StepStatus::Terminated) => {
                    let ts = m.inst.last_successful_time().unwrap_or(t + h);
                    self.summary.terminated = Some((m.name.clone(), ts));
                    t_done = ts;
                }
                Err(e) => {
                    let messages = self.unit_messages();
                    self.summary.stopped = Some(Diagnosis {
                        t,
                        h,
                        reason: e.to_string(),
                        messages: messages.into(),
                        ..Default::default()
                    });
                    return Ok(false);
                }
            }
        }
        self.summary.steps = k + 1;
        self.summary.t_end = t_done;
        let last = k + 1 == self.plan.n_steps || self.summary.terminated.is_some();
        let mut lc_now = false;
        if let Some((i, vr, ty)) = self.limit_var {
            let v = read_value(&mut self.members[i].inst, vr, ty).map_err(unit_err)?;
            let osc = self
                .coupler
                .as_ref()
                .is_some_and(|c| c.oscillation_active());
            // declared when the criterion held at consecutive beat ends without oscillation
            let declared = match &mut self.limit_cycle {
                Some(lc) => lc.observe(t_done, v > 0.5, osc).map(|b| {
                    (Some(b), format!(
                        "limit cycle declared at the end of beat {b} (t = {t_done} s): the criterion held at {} consecutive beat ends with no oscillation active",
                        lc.consecutive
                    ))
                }),
                None => (v > 0.5)
                    .then(|| (None, format!("limit cycle criterion true at t = {t_done} s"))),
            };
            if let Some((beat, note)) = declared
                && self.summary.limit_cycle_at.is_none()
            {
                self.summary.limit_cycle_at = Some(t_done);
                self.summary.limit_cycle_beat = beat;
                self.summary.notes.push(note);
                lc_now = self.scene.scene.run.stop_at_limit_cycle;
            }
        }
        if (k + 1).is_multiple_of(self.plan.record_every) || last || lc_now {
            let p = self.coupler.as_ref().map(|c| c.current());
            self.rec.sample(&mut self.members, t_done, p)?;
        }
        self.rec.flush()?;
        Ok(!(self.summary.terminated.is_some() || lc_now))
    }

    /// The last messages of every FMU instance, for a stop's diagnosis.
    fn unit_messages(&self) -> Vec<String> {
        self.members
            .iter()
            .flat_map(|m| m.inst.recent_messages())
            .map(|m| m.to_string())
            .collect()
    }

    /// Stop after a whole step on SIGINT/SIGTERM: a diagnosis that says where.
    fn interrupted(&mut self, sig: i32) {
        let s = &mut self.summary;
        s.signal = Some(sig);
        s.stopped = Some(Diagnosis {
            t: s.t_end,
            h: self.plan.step,
            reason: format!(
                "interrupted by {} after {} of {} communication steps; everything up to t = {} s is recorded",
                crate::signals::name(sig),
                s.steps,
                self.plan.n_steps,
                crate::results::tidy_time(s.t_end)
            ),
            ..Default::default()
        });
    }

    /// Close the run: flush, summary statistics and notes, terminate every FMU.
    pub fn finish(&mut self, wall0: Instant) -> Result<RunSummary, String> {
        self.rec.flush()?;
        let s = &mut self.summary;
        s.mean_iterations = if s.substeps > 0 {
            self.it_sum as f64 / s.substeps as f64
        } else {
            0.0
        };
        s.wall_s = self.wall_before + wall0.elapsed().as_secs_f64();
        if let (Some(c), Some(pr)) = (&self.coupler, &self.pairing) {
            s.notes.extend(c.notes.iter().cloned());
            for (i, side) in [(0, pr.ia), (1, pr.ib)] {
                s.notes.push(format!(
                    "Jacobian of {}: {}",
                    self.members[side].name,
                    if c.uses_directional(i) {
                        "directional derivatives"
                    } else {
                        "finite differences with rollback + Broyden"
                    }
                ));
            }
            if s.steps > 0 {
                s.notes.push(format!(
                    "Jacobian requests of {}: {} ({:.3} per step)",
                    self.members[pr.ia].name,
                    c.requests_a,
                    c.requests_a as f64 / s.steps as f64
                ));
            }
        }
        for m in &mut self.members {
            let _ = m.inst.terminate();
        }
        Ok(self.summary.clone())
    }
}

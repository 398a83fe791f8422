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

use crate::coupling::{Coupler, Diagnosis, StepStatus, Unit};
use crate::model_description::VarType;
use crate::scene::LoadedScene;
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
}

impl<'s> Stepper<'s> {
    /// Set up the coupler at t0 and record the initial row.
    pub fn new(
        scene: &'s LoadedScene,
        plan: &'s Plan,
        mut members: Vec<Member>,
        pairing: Option<Pairing>,
        v_heart0: &[f64],
        limit_var: Option<(usize, u32, VarType)>,
        mut rec: Recorder,
    ) -> Result<Self, String> {
        let mut notes = Vec::new();
        let coupler = match &pairing {
            Some(pr) => {
                let (va, vb) = pr.views(&mut members);
                let mut c = Coupler::new(
                    pr.p0.len(),
                    pr.opts.clone(),
                    plan.t0,
                    pr.p0.clone(),
                    &va,
                    &vb,
                );
                c.watch(pr.labels.clone(), plan.t0, scene.scene.run.cycle_length);
                let mut v_circ = vec![0.0; pr.p0.len()];
                members[pr.ib]
                    .inst
                    .get_real(&pr.out_b, &mut v_circ)
                    .map_err(unit_err)?;
                let r0 = v_heart0
                    .iter()
                    .zip(&v_circ)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                notes.push(format!(
                    "initial residual max |V_heart - V_circ| = {r0:.3e} mL"
                ));
                Some(c)
            }
            None => None,
        };
        rec.sample(&mut members, plan.t0, coupler.as_ref().map(|c| c.current()))?;
        rec.flush()?;
        Ok(Stepper {
            scene,
            plan,
            members,
            pairing,
            coupler,
            limit_var,
            limit_cycle: scene
                .scene
                .run
                .cycle_length
                .map(|c| crate::safeguards::LimitCycle::new(plan.t0, c)),
            rec,
            summary: RunSummary {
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
                notes,
                signal: None,
            },
            it_sum: 0,
        })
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
        for k in 0..n_steps {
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
                break;
            }
            if let Some(sig) = crate::signals::requested() {
                self.interrupted(sig);
                break;
            }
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
                Err(d) => {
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
                    self.summary.stopped = Some(Diagnosis {
                        t,
                        h,
                        reason: e.to_string(),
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
                    format!(
                        "limit cycle declared at the end of beat {b} (t = {t_done} s): the criterion held at {} consecutive beat ends with no oscillation active",
                        lc.consecutive
                    )
                }),
                None => (v > 0.5).then(|| format!("limit cycle criterion true at t = {t_done} s")),
            };
            if let Some(note) = declared
                && self.summary.limit_cycle_at.is_none()
            {
                self.summary.limit_cycle_at = Some(t_done);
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
        // Hook for the checkpoints of issue 15 (crate::checkpoint): a scene with checkpoints
        // saves one here, so `cosim run --resume` continues from this step.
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
        s.wall_s = wall0.elapsed().as_secs_f64();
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
        }
        for m in &mut self.members {
            let _ = m.inst.terminate();
        }
        Ok(self.summary.clone())
    }
}

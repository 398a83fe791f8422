//! Checkpoints of `cosim run` (issue 15): the whole state of a run at a communication point, so
//! that a killed run continues (`cosim run --resume DIR`) and another run starts from it
//! (`cosim run SCENE --from DIR`, scene key `run.start_from`; the study starts its ablation
//! cases from the control's limit cycle).
//!
//! What is saved, in one file `DIR/checkpoint.bin`, rewritten atomically (temporary file +
//! rename) after the first row, at every beat end, on SIGINT/SIGTERM and at the end of the run:
//!
//! ```text
//!   "COSIM-CHECKPOINT\n" | u64 n | master state (TOML, n bytes)
//!   | u64 m | m x (u64 len, FMU name | u64 len, fmi2SerializeFMUstate bytes)
//!   | u64 FNV-1a hash of everything before
//! ```
//!
//! The master state ([`MasterState`]) holds the run's options (scene file and its hash, `--set`,
//! step, tolerance, times), the communication steps done, the summary counters, the limit-cycle
//! detector, the coupler (predictor history, Jacobian blocks and their Broyden state, the
//! oscillation monitor, the residual trace) and the byte lengths of `timeseries.csv` and
//! `coupling.csv` at that point (a resumed run cuts them there and appends). Floats go through
//! TOML, whose writer prints the shortest representation that parses back to the same bits
//! (`nan` and `inf` included), so a resumed lumped run repeats the uninterrupted one bit for bit
//! (`master/tests/checkpoint.rs`).
//!
//! Why a 3D run resumes to the tolerances and not bitwise: the heart's step solver
//! (`heart::dynamics::Stepper`, for the 3D LV and the four-chamber body) keeps workspace data
//! outside its FMU state (the lagged factorization that preconditions its GMRES, the displacement
//! history of its predictor, du/dp); a resumed run starts with a fresh workspace, so its Newton
//! and GMRES iterates differ within their tolerances. Two uninterrupted runs are the same bit for
//! bit (the 384-tet LV, 2 beats, with 1 and with 2 threads, 2026-12-18), so the difference is the
//! resume's alone: 4.3e-8 mmHg, 1.3e-9 mL after the resume on the 384-tet LV
//! (`master/tests/checkpoint.rs`, which now asserts that beat 1, before the resume, is the same
//! bit for bit; its earlier "beat 1" printout was the maximum over both beats). Bitwise resumes
//! would need that workspace
//! in the heart's serialized state. The heart's own output folder (`lv3d/` VTU series) restarts its frame
//! numbering on a resumed run.

use crate::coupling::Coupler;
use crate::safeguards::LimitCycle;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub const FILE: &str = "checkpoint.bin";
const MAGIC: &[u8] = b"COSIM-CHECKPOINT\n";
/// Version of [`MasterState`]'s layout.
pub const FORMAT: u32 = 1;

/// The options a run was started with (what `--resume` repeats).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RunRecord {
    /// Scene file (absolute) and the FNV-1a hash of its text.
    pub scene: String,
    pub scene_hash: String,
    /// `--set` overrides as `fmu.parameter=value`.
    pub set: Vec<String>,
    pub step: f64,
    pub tolerance: Option<f64>,
    pub t0: f64,
    pub t_end: f64,
    pub n_steps: usize,
    pub record_every: usize,
    /// The run folder whose state this run started from (`--from`), if any.
    pub from: Option<String>,
}

/// An FMU of the checkpoint: its instance name and GUID.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FmuRecord {
    pub name: String,
    pub guid: String,
    pub model: String,
}

/// The run summary's counters so far.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct Counters {
    pub steps: usize,
    pub substeps: usize,
    pub it_sum: usize,
    pub max_residual: f64,
    pub rollbacks: usize,
    pub fd_steps: usize,
    pub limit_cycle_at: Option<f64>,
    pub limit_cycle_beat: Option<usize>,
    pub terminated: Option<(String, f64)>,
    pub notes: Vec<String>,
    /// Wall time spent so far (s).
    pub wall_s: f64,
}

/// The master's side of a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MasterState {
    pub format: u32,
    pub run: RunRecord,
    pub fmus: Vec<FmuRecord>,
    /// Coupled chamber labels (e.g. LV, RV, LA, RA).
    pub labels: Vec<String>,
    /// Communication steps done; the state is at t.
    pub k: usize,
    pub t: f64,
    /// Written at the end of a beat (a state another run may start from).
    pub at_beat_end: bool,
    /// The run ended normally (end time, limit cycle, an FMU terminated): nothing to resume.
    pub complete: bool,
    /// Why it was written: "start", "beat", "signal", "end".
    pub reason: String,
    pub counters: Counters,
    pub limit_cycle: Option<LimitCycle>,
    pub coupler: Option<Coupler>,
    /// Accepted coupled inputs at t (what a run started from this state ramps from).
    pub inputs: Vec<f64>,
    pub timeseries_bytes: u64,
    pub coupling_bytes: u64,
}

/// A checkpoint: master state and each FMU's serialized state.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    pub master: MasterState,
    pub states: Vec<(String, Vec<u8>)>,
}

/// FNV-1a (64 bit): detects a damaged or cut file (not an adversary).
pub fn fnv1a(b: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &x in b {
        h ^= x as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The checkpoint file of a run folder, or the file itself.
pub fn path_in(dir: &Path) -> PathBuf {
    if dir.is_file() {
        dir.to_path_buf()
    } else {
        dir.join(FILE)
    }
}

fn put_bytes(out: &mut Vec<u8>, b: &[u8]) {
    fmi2::bytes::put_u64(out, b.len() as u64);
    out.extend_from_slice(b);
}

impl Checkpoint {
    pub fn to_bytes(&self) -> Result<Vec<u8>, String> {
        let text =
            toml::to_string(&self.master).map_err(|e| format!("checkpoint master state: {e}"))?;
        let mut out = MAGIC.to_vec();
        put_bytes(&mut out, text.as_bytes());
        fmi2::bytes::put_u64(&mut out, self.states.len() as u64);
        for (name, s) in &self.states {
            put_bytes(&mut out, name.as_bytes());
            put_bytes(&mut out, s);
        }
        let h = fnv1a(&out);
        fmi2::bytes::put_u64(&mut out, h);
        Ok(out)
    }

    pub fn from_bytes(b: &[u8]) -> Result<Self, String> {
        if !b.starts_with(MAGIC) {
            return Err("not a cosim checkpoint (bad magic)".into());
        }
        if b.len() < MAGIC.len() + 8 {
            return Err("checkpoint truncated".into());
        }
        let (body, tail) = b.split_at(b.len() - 8);
        let stored = u64::from_le_bytes(tail.try_into().expect("8 bytes"));
        if fnv1a(body) != stored {
            return Err(
                "checkpoint damaged: its checksum does not match (cut or modified file)".into(),
            );
        }
        let mut r = fmi2::bytes::Reader::new(&body[MAGIC.len()..]);
        let bytes = |r: &mut fmi2::bytes::Reader| -> Result<Vec<u8>, String> {
            let n = r.u64()? as usize;
            Ok(r.take(n)?.to_vec())
        };
        let text = String::from_utf8(bytes(&mut r)?)
            .map_err(|_| "checkpoint master state is not UTF-8".to_string())?;
        let master: MasterState =
            toml::from_str(&text).map_err(|e| format!("checkpoint master state: {e}"))?;
        if master.format != FORMAT {
            return Err(format!(
                "checkpoint format {} (this cosim reads format {FORMAT})",
                master.format
            ));
        }
        let n = r.u64()? as usize;
        let mut states = Vec::new();
        for _ in 0..n.min(1 << 16) {
            let name = String::from_utf8(bytes(&mut r)?)
                .map_err(|_| "checkpoint FMU name is not UTF-8".to_string())?;
            states.push((name, bytes(&mut r)?));
        }
        r.done()?;
        Ok(Checkpoint { master, states })
    }

    /// Write atomically into the run folder.
    pub fn write(&self, dir: &Path) -> Result<(), String> {
        crate::results::write_atomic(&dir.join(FILE), &self.to_bytes()?)
    }

    /// Read `DIR/checkpoint.bin` (or the file DIR), every error naming the file.
    pub fn read(dir: &Path) -> Result<Self, String> {
        let p = path_in(dir);
        let b = std::fs::read(&p).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => format!(
                "{}: no checkpoint (the run was started by a cosim without checkpoints, or killed before its first row)",
                p.display()
            ),
            _ => format!("{}: {e}", p.display()),
        })?;
        Self::from_bytes(&b).map_err(|e| format!("{}: {e}", p.display()))
    }

    /// The state of FMU `name`.
    pub fn state_of(&self, name: &str) -> Option<&[u8]> {
        self.states
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, s)| s.as_slice())
    }
}

/// Whether a run with these FMUs and chamber labels can take the FMU states of `ck`: the same
/// instance names, the same FMUs (GUIDs) and the same coupled chambers. The FMUs themselves
/// check that a state fits their model (e.g. the 3D heart its mesh) when it is set.
pub fn check_compatible(
    ck: &Checkpoint,
    source: &Path,
    fmus: &[FmuRecord],
    labels: &[String],
) -> Result<(), String> {
    let src = source.display();
    let names = |v: &[FmuRecord]| {
        v.iter()
            .map(|f| format!("{} ({})", f.name, f.model))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if ck.master.fmus.len() != fmus.len()
        || ck
            .master
            .fmus
            .iter()
            .zip(fmus)
            .any(|(a, b)| a.name != b.name || a.model != b.model)
    {
        return Err(format!(
            "{src}: the checkpoint's FMUs are {}, this scene's are {}: the scenes are incompatible",
            names(&ck.master.fmus),
            names(fmus)
        ));
    }
    for (a, b) in ck.master.fmus.iter().zip(fmus) {
        if a.guid != b.guid {
            return Err(format!(
                "{src}: FMU {} was built as GUID {}, this scene's {} is GUID {}: the scenes are incompatible (rebuilt or different FMU)",
                a.name, a.guid, b.name, b.guid
            ));
        }
    }
    if ck.master.labels != labels {
        return Err(format!(
            "{src}: the checkpoint couples the chambers [{}], this scene [{}]: the scenes are incompatible",
            ck.master.labels.join(", "),
            labels.join(", ")
        ));
    }
    Ok(())
}

/// Serde of the coupler's oscillation monitor `Option<(monitor, labels, t0, cycle)>` as a
/// table: TOML cannot hold the `None` of a cycle-less scene inside an array.
pub mod monitor_serde {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    struct Watch<T> {
        monitor: T,
        labels: Vec<String>,
        t0: f64,
        cycle: Option<f64>,
    }

    type Tuple<T> = Option<(T, Vec<String>, f64, Option<f64>)>;

    pub fn serialize<S: Serializer, T: Serialize + Clone>(
        v: &Tuple<T>,
        s: S,
    ) -> Result<S::Ok, S::Error> {
        v.as_ref()
            .map(|(monitor, labels, t0, cycle)| Watch {
                monitor: monitor.clone(),
                labels: labels.clone(),
                t0: *t0,
                cycle: *cycle,
            })
            .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>, T: Deserialize<'de>>(
        d: D,
    ) -> Result<Tuple<T>, D::Error> {
        Ok(Option::<Watch<T>>::deserialize(d)?.map(|w| (w.monitor, w.labels, w.t0, w.cycle)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Checkpoint {
        let mut lc = LimitCycle::new(0.0, 0.8);
        lc.observe(0.8, false, false);
        Checkpoint {
            master: MasterState {
                format: FORMAT,
                run: RunRecord {
                    scene: "/x/s.toml".into(),
                    scene_hash: "00".into(),
                    set: vec!["heart.E_act_LA=0.06".into()],
                    step: 1e-3,
                    tolerance: None,
                    t0: 0.0,
                    t_end: 2.4,
                    n_steps: 2400,
                    record_every: 1,
                    from: None,
                },
                fmus: vec![],
                labels: vec!["LV".into()],
                k: 800,
                t: 0.8,
                at_beat_end: true,
                complete: false,
                reason: "beat".into(),
                counters: Counters {
                    max_residual: 0.1 + 0.2,
                    limit_cycle_at: None,
                    ..Default::default()
                },
                limit_cycle: Some(lc),
                coupler: None,
                inputs: vec![1.0 / 3.0, f64::NAN, f64::INFINITY, -0.0, 5e-324],
                timeseries_bytes: 12345,
                coupling_bytes: 678,
            },
            states: vec![("heart".into(), vec![1, 2, 3]), ("c".into(), vec![])],
        }
    }

    /// Floats survive the TOML text bit for bit (shortest round-trip printing, nan, inf, -0,
    /// subnormals), and the container round-trips.
    #[test]
    fn round_trip_is_bitwise() {
        let c = sample();
        let b = c.to_bytes().unwrap();
        let d = Checkpoint::from_bytes(&b).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let (x, y) = (&c.master.inputs, &d.master.inputs);
        assert_eq!(bits(&x[..1]), bits(&y[..1]));
        assert!(y[1].is_nan());
        assert_eq!(bits(&x[2..]), bits(&y[2..]));
        assert_eq!(
            c.master.counters.max_residual.to_bits(),
            d.master.counters.max_residual.to_bits()
        );
        assert_eq!(d.states, c.states);
        assert_eq!(d.master.run, c.master.run);
        assert_eq!(
            d.master.limit_cycle.unwrap().history(),
            c.master.limit_cycle.unwrap().history()
        );
    }

    /// A flipped byte or a cut file is refused with a clear message.
    #[test]
    fn damaged_files_are_refused() {
        let b = sample().to_bytes().unwrap();
        let mut flipped = b.clone();
        flipped[40] ^= 1;
        let e = Checkpoint::from_bytes(&flipped).unwrap_err();
        assert!(e.contains("checksum"), "{e}");
        let e = Checkpoint::from_bytes(&b[..b.len() / 2]).unwrap_err();
        assert!(e.contains("checksum"), "{e}");
        let e = Checkpoint::from_bytes(b"hello").unwrap_err();
        assert!(e.contains("not a cosim checkpoint"), "{e}");
    }
}

//! `cosim study --slurm` on a single-node Slurm cluster that this test starts and stops itself
//! (munged, slurmctld, slurmd of the Debian packages `slurm-wlm` and `munge`; tests/run-all.sh
//! installs them): the two-case smoke study runs as two job arrays (weak-LA starts from the
//! Control's final state), its summary has the columns and
//! the numbers of the local run, and a resumed study submits nothing; then the four-chamber smoke
//! study (Control and PVI+AL+BL on the coarse mesh, two 2 ms steps each) through the same cluster.
mod study_common;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};
use study_common::*;

const BINARIES: [&str; 6] = ["munged", "slurmctld", "slurmd", "sbatch", "squeue", "sinfo"];

fn which(b: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain(["/usr/sbin".into(), "/sbin".into()])
        .map(|d| d.join(b))
        .find(|p| p.is_file())
}

fn out(cmd: &str, args: &[&str]) -> String {
    Command::new(cmd)
        .args(args)
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default()
}

/// A one-node cluster in a folder; dropping it stops the daemons it started (by their pid files).
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
}

impl Cluster {
    fn start(dir: &Path) -> Cluster {
        let bin = |b: &str| which(b).unwrap_or_else(|| panic!("{b} not found"));
        let host = out("hostname", &["-s"]);
        let user = out("id", &["-un"]);
        let port = 20000 + (std::process::id() % 10000) as u16 * 2;
        for d in ["state", "spool"] {
            std::fs::create_dir_all(dir.join(d)).unwrap();
        }
        let key = dir.join("munge.key");
        let mut k = vec![0u8; 1024];
        std::io::Read::read_exact(&mut std::fs::File::open("/dev/urandom").unwrap(), &mut k)
            .unwrap();
        std::fs::write(&key, k).unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
        let d = dir.display();
        let conf = dir.join("slurm.conf");
        std::fs::write(
            &conf,
            format!(
                "ClusterName=cosimtest\nSlurmctldHost={host}(127.0.0.1)\nSlurmUser={user}\nSlurmdUser={user}\n\
AuthType=auth/munge\nAuthInfo=socket={d}/munge.socket\nCredType=cred/munge\n\
StateSaveLocation={d}/state\nSlurmdSpoolDir={d}/spool\n\
SlurmctldPidFile={d}/slurmctld.pid\nSlurmdPidFile={d}/slurmd.pid\n\
SlurmctldPort={port}\nSlurmdPort={}\nSlurmctldLogFile={d}/slurmctld.log\nSlurmdLogFile={d}/slurmd.log\n\
ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\nJobAcctGatherType=jobacct_gather/none\n\
AccountingStorageType=accounting_storage/none\nSelectType=select/cons_tres\nSelectTypeParameters=CR_Core\n\
ReturnToService=2\nMpiDefault=none\n\
NodeName={host} NodeAddr=127.0.0.1 CPUs=2 State=UNKNOWN\n\
PartitionName=debug Nodes={host} Default=YES MaxTime=INFINITE State=UP\n",
                port + 1
            ),
        )
        .unwrap();
        let c = Cluster {
            dir: dir.to_path_buf(),
            conf: conf.clone(),
        };
        let run = |cmd: &mut Command, what: &str| {
            let o = cmd.output().unwrap_or_else(|e| panic!("{what}: {e}"));
            assert!(
                o.status.success(),
                "{what} failed: {}{}",
                String::from_utf8_lossy(&o.stdout),
                String::from_utf8_lossy(&o.stderr)
            );
        };
        run(
            Command::new(bin("munged")).args([
                "--force".to_string(),
                format!("--socket={d}/munge.socket"),
                format!("--key-file={d}/munge.key"),
                format!("--log-file={d}/munged.log"),
                format!("--pid-file={d}/munged.pid"),
                format!("--seed-file={d}/munged.seed"),
            ]),
            "munged",
        );
        run(
            Command::new(bin("slurmctld"))
                .arg("-i")
                .env("SLURM_CONF", &conf),
            "slurmctld",
        );
        run(
            Command::new(bin("slurmd"))
                .args(["-N", &host])
                .env("SLURM_CONF", &conf),
            "slurmd",
        );
        let t0 = Instant::now();
        loop {
            let st = Command::new("sinfo")
                .args(["-h", "-o", "%t"])
                .env("SLURM_CONF", &conf)
                .output()
                .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
                .unwrap_or_default();
            if st == "idle" {
                break;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "the Slurm node did not become idle (sinfo: {st:?}); logs in {d}"
            );
            std::thread::sleep(Duration::from_millis(300));
        }
        c
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        for p in ["slurmd.pid", "slurmctld.pid", "munged.pid"] {
            if let Ok(pid) = std::fs::read_to_string(self.dir.join(p)) {
                let _ = Command::new("kill").arg(pid.trim()).status();
            }
        }
        let _ = &self.conf;
    }
}

#[test]
fn smoke_study_through_slurm() {
    let missing: Vec<&str> = BINARIES
        .iter()
        .copied()
        .filter(|b| which(b).is_none())
        .collect();
    assert!(
        missing.is_empty(),
        "Slurm is not installed (missing {}): install the Debian packages slurm-wlm and munge \
         (tests/run-all.sh does)",
        missing.join(", ")
    );
    let dir = tmp("slurm");
    let cluster = Cluster::start(&dir.join("cluster"));
    let study = dir.join("study");
    let cosim_slurm = |extra: &[&str]| {
        fmus();
        let mut a = vec![
            "study",
            "models/studies/smoke-lumped.toml",
            "--out",
            study.to_str().unwrap(),
            "--slurm",
        ];
        a.extend_from_slice(extra);
        Command::new(env!("CARGO_BIN_EXE_cosim"))
            .args(&a)
            .current_dir(root())
            .env("SLURM_CONF", &cluster.conf)
            .output()
            .expect("cosim runs")
    };
    let o = cosim_slurm(&[]);
    let t = text(&o);
    assert!(
        o.status.success(),
        "{t}\nslurmctld.log, slurmd.log in {}",
        cluster.dir.display()
    );
    // two waves: Control, then weak-LA from the Control's final state (start_from)
    assert_eq!(
        t.matches("submitted 1 case(s) as Slurm job array").count(),
        2,
        "{t}"
    );
    let script = std::fs::read_to_string(study.join("slurm/study.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-0"), "{script}");
    let weak = std::fs::read_to_string(study.join("cases/weak-LA/done.toml")).unwrap();
    assert!(weak.contains("\"--from\""), "{weak}");

    let (header, rows) = summary(&study);
    assert_eq!(header, master::study::COLUMNS);
    assert_eq!(rows.len(), 2);
    for r in &rows {
        assert_eq!(r["status"], "ok", "{r:?}");
        assert!(num(r, "LA_EF_pct") > 0.0 && num(r, "LV_EDV_mL") > 0.0);
        let done = std::fs::read_to_string(study.join("cases").join(&r["case"]).join("done.toml"))
            .unwrap();
        assert!(done.contains("host = \"slurm job"), "{done}");
    }
    assert!(num(&rows[1], "dEF_pp") > 5.0);

    // The same study through local processes gives the same numbers.
    let local = dir.join("local");
    let o = cosim(&[
        "study",
        "models/studies/smoke-lumped.toml",
        "--out",
        local.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let (_, lrows) = summary(&local);
    for (a, b) in rows.iter().zip(&lrows) {
        for k in [
            "LA_SV_mL",
            "LA_EF_pct",
            "dEF_pp",
            "LV_EDV_mL",
            "LV_ESV_mL",
            "LV_p_peak_mmHg",
        ] {
            assert_eq!(a[k], b[k], "{} {k}: slurm vs local", a["case"]);
        }
    }

    // Resumed: nothing submitted, nothing rewritten.
    let before = mtimes(&study.join("cases"));
    let o = cosim_slurm(&["--resume"]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(
        !t.contains("submitted") && t.contains("0 case(s) run, 2 already finished"),
        "{t}"
    );
    assert_eq!(mtimes(&study.join("cases")), before);

    four_chamber_smoke_through_slurm(&dir, &cluster);
    drop(cluster);
}

/// The four-chamber smoke study (models/studies/smoke-four-chamber-coarse.toml: Control and
/// PVI+AL+BL from the Control's state, two 2 ms steps each) through the same cluster: two job
/// arrays, issue 13's summary columns, PVI+AL+BL's own AT and IT, and a resume submits nothing.
/// (master/tests/study_fourchamber.rs checks the state handover itself, locally.)
fn four_chamber_smoke_through_slurm(dir: &Path, cluster: &Cluster) {
    let study = dir.join("fourchamber");
    let cosim_slurm = |extra: &[&str]| {
        fmus();
        let mut a = vec![
            "study",
            "models/studies/smoke-four-chamber-coarse.toml",
            "--out",
            study.to_str().unwrap(),
            "--slurm",
            "--cpus-per-task",
            "2",
        ];
        a.extend_from_slice(extra);
        Command::new(env!("CARGO_BIN_EXE_cosim"))
            .args(&a)
            .current_dir(root())
            .env("SLURM_CONF", &cluster.conf)
            .output()
            .expect("cosim runs")
    };
    let t0 = Instant::now();
    let o = cosim_slurm(&[]);
    let t = text(&o);
    eprintln!(
        "four-chamber smoke study through Slurm: {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    assert!(
        o.status.success(),
        "{t}\nslurmctld.log, slurmd.log in {}",
        cluster.dir.display()
    );
    assert_eq!(
        t.matches("submitted 1 case(s) as Slurm job array").count(),
        2,
        "{t}"
    );
    let done = std::fs::read_to_string(study.join("cases/PVI+AL+BL/done.toml")).unwrap();
    assert!(
        done.contains("\"--from\"") && done.contains("host = \"slurm job"),
        "{done}"
    );
    let (header, rows) = summary(&study);
    assert_eq!(header, master::study::COLUMNS);
    assert_eq!(rows.len(), 2);
    for r in &rows {
        assert_eq!(r["status"], "ok", "{r:?}");
        for k in [
            "LA_EF_pct",
            "LV_EDV_mL",
            "LV_p_peak_mmHg",
            "AT_pct",
            "IT_pct",
        ] {
            assert!(num(r, k).is_finite(), "{} {k}", r["case"]);
        }
    }
    assert_eq!(
        (num(&rows[0], "AT_pct"), num(&rows[0], "IT_pct")),
        (0.0, 0.0)
    );
    assert!(num(&rows[1], "AT_pct") > 1.0 && num(&rows[1], "IT_pct") > num(&rows[1], "AT_pct"));
    let before = mtimes(&study.join("cases"));
    let o = cosim_slurm(&["--resume"]);
    let t = text(&o);
    assert!(
        o.status.success()
            && !t.contains("submitted")
            && t.contains("0 case(s) run, 2 already finished"),
        "{t}"
    );
    assert_eq!(mtimes(&study.join("cases")), before);
}

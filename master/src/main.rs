//! `cosim`: command-line front door of the co-simulation master (docs/design.md section 5).
use clap::{Parser, Subcommand};
use master::{convergence, package, report, run, scene::LoadedScene, study};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "cosim",
    about = "FMI 2.0 co-simulation master: strongly coupled heart + circulation, any CS FMU"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a scene and write its results folder. Without SCENE: the default scene (the 3D left
    /// ventricle with physiological filling coupled to the circulation,
    /// models/scenes/lv-ellipsoid-anp.toml); FMUs that the scene names but that are not built yet
    /// are packaged first.
    Run {
        scene: Option<PathBuf>,
        /// Results folder (default: the scene's `output`, else results/<scene name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Communication step (s), overriding the scene's.
        #[arg(long)]
        step: Option<f64>,
        /// Coupling tolerance (mL), overriding the scene's.
        #[arg(long)]
        tol: Option<f64>,
        /// Number of beats, overriding the scene's duration.
        #[arg(long)]
        beats: Option<u32>,
        /// Parameter override `fmu.parameter=value` (repeatable).
        #[arg(long = "set")]
        set: Vec<String>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Continue the killed or interrupted run in DIR from its checkpoint (DIR/checkpoint.bin),
        /// with the scene and options it was started with; a run that ended is left alone.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["scene", "out", "step", "tol", "beats", "set", "from"])]
        resume: Option<PathBuf>,
        /// Start from the state another run saved (its folder or checkpoint.bin; the end of its
        /// last beat, e.g. its limit cycle) instead of the scene's initial state. The FMUs and the
        /// mesh must be the same; parameters may differ.
        #[arg(long, value_name = "DIR")]
        from: Option<PathBuf>,
    },
    /// Regenerate report.md and the plots of a results folder.
    Report { dir: PathBuf },
    /// Error against run time over communication steps and tolerances.
    Convergence {
        scene: PathBuf,
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long)]
        beats: Option<u32>,
        /// Communication steps in ms.
        #[arg(long, value_delimiter = ',', default_values_t = vec![4.0, 2.0, 1.0, 0.5, 0.25])]
        steps_ms: Vec<f64>,
        /// Coupling tolerances in mL.
        #[arg(long, value_delimiter = ',', default_values_t = vec![1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9])]
        tols: Vec<f64>,
    },
    /// Run a study file (a base scene and cases of overrides, docs/study.md): every unfinished
    /// case as a `cosim run` process, then summary.csv, summary.md and plots in the study folder.
    Study {
        file: PathBuf,
        /// Study folder (default: the study file's `output`, else results/<study name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Cases at once (default: the number of cores; each gets cores / jobs threads). With
        /// --slurm: at most this many array tasks at once.
        #[arg(long)]
        jobs: Option<usize>,
        /// Submit the cases as a Slurm job array (sbatch), wait for it and collect.
        #[arg(long)]
        slurm: bool,
        /// CPUs per Slurm array task (default 1).
        #[arg(long)]
        cpus_per_task: Option<usize>,
        /// Continue a study folder: finished cases are not recomputed.
        #[arg(long)]
        resume: bool,
        /// Run only this case, in the foreground (what each Slurm array task runs).
        #[arg(long)]
        case: Option<String>,
        /// Check the study file and list its cases; run nothing.
        #[arg(long)]
        check: bool,
        /// No progress display.
        #[arg(long)]
        quiet: bool,
    },
    /// Build every FMU crate of the workspace and zip it into target/fmu/.
    Package {
        #[arg(long)]
        out: Option<PathBuf>,
        /// Debug build instead of release.
        #[arg(long)]
        debug: bool,
        /// Only these packages (repeatable).
        #[arg(short = 'p', long = "package")]
        packages: Vec<String>,
    },
}

/// The default scene of `cosim run` (the README's main job): the LV with the limit-cycle
/// calibration of issue 15 (docs/performance-lv3d.md, "Which scene is the default"); the
/// paper-parameter P1 scene is models/scenes/lv-ellipsoid.toml.
const DEFAULT_SCENE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/scenes/lv-ellipsoid-anp.toml"
);

/// Package the workspace's FMUs when a scene names an FMU file that does not exist yet.
fn package_missing_fmus(s: &LoadedScene) -> Result<(), String> {
    let missing: Vec<PathBuf> = s
        .scene
        .fmu
        .iter()
        .map(|f| s.dir.join(&f.path))
        .filter(|p| !p.exists())
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    let root = package::workspace_root(&s.dir).ok_or_else(|| {
        format!(
            "{} does not exist and the scene is not inside a cargo workspace to build it from",
            missing[0].display()
        )
    })?;
    eprintln!(
        "packaging FMUs (missing: {})",
        missing
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    package::package_workspace(&root, &root.join("target").join("fmu"), false, &[])?;
    match missing.iter().find(|p| !p.exists()) {
        Some(p) => Err(format!(
            "{} is still missing after `cosim package`",
            p.display()
        )),
        None => Ok(()),
    }
}

fn main() -> ExitCode {
    // Before any thread exists (see master::signals).
    master::signals::install();
    match real_main() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

fn real_main() -> Result<ExitCode, String> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Run {
            scene,
            out,
            step,
            tol,
            beats,
            set,
            quiet,
            resume,
            from,
        } => {
            let (r, scene_path) = if let Some(dir) = resume {
                match run::resume(&dir, !quiet)? {
                    run::Resumed::Complete { t, steps } => {
                        println!(
                            "{}: the run ended at t = {} s ({steps} steps); nothing to resume",
                            dir.display(),
                            report::tidy_time(t),
                        );
                        return Ok(ExitCode::SUCCESS);
                    }
                    run::Resumed::Ran(r) => (*r, dir),
                }
            } else {
                let scene = scene.unwrap_or_else(|| PathBuf::from(DEFAULT_SCENE));
                let s = LoadedScene::load(&scene)?;
                package_missing_fmus(&s)?;
                let set = set
                    .iter()
                    .map(|x| run::parse_set(x))
                    .collect::<Result<Vec<_>, _>>()?;
                let opts = run::RunOptions {
                    out,
                    step,
                    tolerance: tol,
                    beats,
                    progress: !quiet,
                    set,
                    from,
                    ..Default::default()
                };
                (run::run_scene(&s, &opts)?, s.path)
            };
            println!(
                "{}: {} steps to t = {} s in {:.3} s wall; mean {:.2} tries/step, max residual {:.2e} mL; results in {}",
                scene_path.display(),
                r.steps,
                report::tidy_time(r.t_end),
                r.wall_s,
                r.mean_iterations,
                r.max_residual,
                r.out_dir.display()
            );
            if let Some((n, t)) = &r.terminated {
                println!("{n} ended the run at t = {t} s");
            }
            match (r.limit_cycle_at, r.limit_cycle_beat) {
                (Some(t), Some(b)) => {
                    println!("limit cycle reached at the end of beat {b} (t = {t} s)")
                }
                (Some(t), None) => println!("limit cycle reached at t = {t} s"),
                _ => {}
            }
            if let Some(d) = &r.stopped {
                eprintln!("stopped: {d} (see {}/diagnosis.txt)", r.out_dir.display());
                if !d.messages.is_empty() {
                    eprintln!("last messages of the FMUs (oldest first):");
                    for m in &d.messages {
                        eprintln!("  {m}");
                    }
                }
                // 128 + signal, as a shell reports a process ended by it.
                return Ok(ExitCode::from(r.signal.map_or(2, |s| (128 + s) as u8)));
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Report { dir } => {
            report::write_report(&dir)?;
            println!("wrote {}", dir.join("report.md").display());
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Convergence {
            scene,
            out,
            beats,
            steps_ms,
            tols,
        } => {
            let s = LoadedScene::load(&scene)?;
            package_missing_fmus(&s)?;
            let out = out.unwrap_or_else(|| run::default_out(&scene).with_extension("convergence"));
            let steps: Vec<f64> = steps_ms.iter().map(|x| x * 1e-3).collect();
            convergence::convergence(&s, &steps, &tols, beats, &out)?;
            println!("wrote {}", out.join("convergence.md").display());
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Study {
            file,
            out,
            jobs,
            slurm,
            cpus_per_task,
            resume,
            case,
            check,
            quiet,
        } => {
            package_missing_fmus(&study::base_scene(&file)?)?;
            let out = match out {
                Some(o) => o,
                None => study::study_out(&file)?,
            };
            let st = study::Study::load(&file, Some(&out))?;
            if check {
                print!("{}", st.describe(&out));
                return Ok(ExitCode::SUCCESS);
            }
            if let Some(name) = case {
                let host = std::env::var("SLURM_JOB_ID")
                    .map(|j| format!("slurm job {j}"))
                    .unwrap_or("local".into());
                let r = study::run_one(&st, &out, &name, &host)?;
                println!("case {name}: {r}");
                return Ok(ExitCode::SUCCESS);
            }
            let opts = study::StudyOptions {
                out: Some(out),
                jobs,
                resume,
                progress: !quiet,
            };
            let r = if slurm {
                let so = study::SlurmOptions {
                    jobs,
                    cpus_per_task,
                    poll_s: 2.0,
                };
                study::run_slurm(&st, &opts, &so)?
            } else {
                study::run_local(&st, &opts)?
            };
            if r.interrupted {
                eprintln!("interrupted: continue with --resume");
            }
            println!(
                "{}: {} case(s) run, {} already finished, {} failed; summary in {}",
                file.display(),
                r.ran.len(),
                r.skipped.len(),
                r.failed.len(),
                r.out.join("summary.md").display()
            );
            Ok(if r.failed.is_empty() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(2)
            })
        }
        Cmd::Package {
            out,
            debug,
            packages,
        } => {
            let cwd = std::env::current_dir().map_err(|e| e.to_string())?;
            let root = package::workspace_root(&cwd).ok_or("not inside a cargo workspace")?;
            let out = out.unwrap_or_else(|| root.join("target").join("fmu"));
            for f in package::package_workspace(&root, &out, debug, &packages)? {
                println!("{}", f.display());
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

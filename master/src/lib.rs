//! `cosim`: the FMI 2.0 co-simulation master of the whole-heart simulator (docs/design.md sections
//! 2 and 5). It knows only FMI: it loads FMUs, couples a heart and a circulation strongly
//! (Newton/quasi-Newton with rollback to 1e-7 mL), runs any other Co-Simulation FMU like a
//! plain master would, and writes results folders with reports and plots.
//!
//! - [`fmu`]: FMI import: FMUs, instances, every call (and why each is done our way);
//!   [`fmi2_sys`]: the FMI 2.0 C declarations, by hand (no libclang at build time).
//! - [`model_description`]: modelDescription.xml reader.
//! - [`scene`]: scene files.
//! - [`coupling`]: the coupling algorithm, against a small trait (unit-tested with mock units).
//! - [`run`]: `cosim run`. [`report`]: `cosim report`. [`convergence`]: `cosim convergence`.
//!   [`package`]: `cosim package`. [`plot`]: the line plots of reports and studies. [`study`]: `cosim study` (many runs, summary, Slurm).
//!   [`results`]: the results-folder files that `run` writes and `report` reads.
//!   [`signals`]: Ctrl-C and SIGTERM. [`checkpoint`]: saved run states (`--resume`, `--from`).
//!   [`fields`]: the study's field figures (fig:LAT, fig:reducedCV, fig:strain) from the VTU files
//!   the heart FMU writes, drawn with the surface renderer of `crates/anatomy`.

pub mod checkpoint;
pub mod convergence;
pub mod coupling;
pub mod fields;
pub mod fmi2_sys;
pub mod fmu;
pub mod model_description;
pub mod package;
pub mod plot;
pub mod report;
pub mod results;
pub mod run;
pub mod safeguards;
pub mod scene;
pub mod signals;
pub mod study;
pub mod unpack;

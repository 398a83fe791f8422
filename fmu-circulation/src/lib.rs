//! Closed-loop 0D circulation with valve dynamics (the paper's circulatory model, docs/design.md section 3),
//! as a plain library ([`model::Circulation`]) and as the FMI 2.0 Co-Simulation FMU `circulation`.
//!
//! Modules: [`params`] (tab:CircWholeHeartParameter, tab:circInitial), [`valve`] (valve law),
//! [`radau`] (Radau IIA integrator), [`model`] (the 17-state model and its stepping), [`fmu`]
//! (variable table and the FMI mapping).

// Index loops mirror the equations (stage i, state r) and are clearer than iterator chains here.
#![allow(clippy::needless_range_loop)]

pub mod fmu;
pub mod model;
pub mod params;
pub mod radau;
pub mod valve;

fmi2::export_fmu!(fmu::CirculationFmu);

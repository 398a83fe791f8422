//! The four-chamber solid: the body's `MechanicsProblem` (eq:linearMomentum, Newmark
//! eq:UpdateDisplacement..eq:UpdateAcceleration, one solver for every configuration) with N
//! cavities, the contact term of [`crate::contact`], and what the circulation needs from it:
//!
//! * V_C = the enclosed volume of `<C>_endo` (closed by its lid faces, [`mechanics::surface`]);
//! * dV_k/dp_l = -grad V_k . K^{-1} dR/dp_l, the exact N x N compliance at the converged state;
//! * a Newmark step to given cavity pressures with eq:Sa active tension per chamber
//!   (tab:ActiveTension via the regions' materials) at the per-tet activation times;
//! * AVPD: the mean displacement of the mitral / tricuspid annulus nodes along the long axis
//!   (apex to base positive; fig:AVPD).

use crate::body::HeartBody;
use crate::{HeartError, Result};
use mechanics::{Activation, Loads, MechanicsProblem, Report};
use std::sync::Arc;

pub struct HeartSolid {
    pub body: HeartBody,
    pub problem: MechanicsProblem,
}

/// Wall-time split of the solves since the solid was built (s).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Timings {
    pub assembly_s: f64,
    pub factor_solve_s: f64,
    pub newton_iterations: usize,
    pub solves: usize,
}

impl HeartSolid {
    /// The solid on the body's input geometry.
    pub fn new(body: HeartBody) -> Result<Self> {
        let nodes = body.mesh.nodes.clone();
        Self::with_reference(body, nodes)
    }

    /// The solid with reference node positions `nodes` (e.g. an unloaded configuration); the
    /// contact pairs keep the pairing of the input geometry.
    pub fn with_reference(body: HeartBody, nodes: Vec<[f64; 3]>) -> Result<Self> {
        if nodes.len() != body.mesh.n_nodes() {
            return Err(HeartError::Invalid {
                file: body.file.display().to_string(),
                msg: format!(
                    "reference geometry has {} nodes, the mesh {}",
                    nodes.len(),
                    body.mesh.n_nodes()
                ),
            });
        }
        let mut mesh = body.mesh.clone();
        mesh.nodes = nodes;
        let mut problem = MechanicsProblem::new(mesh, body.problem.clone())?;
        if body.anp_stabilization != 0.0 {
            problem.set_anp_stabilization(body.anp_stabilization)?;
        }
        if let Some(c) = &body.contact {
            problem.set_extra_term(Arc::new(c.clone()))?;
        }
        Ok(Self { body, problem })
    }

    pub fn n_cavities(&self) -> usize {
        self.body.chambers.len()
    }

    /// Cavity volumes (m^3) in the current configuration, in the order of `body.chambers`.
    pub fn volumes(&self) -> Vec<f64> {
        (0..self.n_cavities())
            .map(|k| self.problem.cavity_volume(k))
            .collect()
    }

    /// dV_k/dp_l (m^3/Pa) at the last converged state.
    pub fn compliance(&mut self) -> Result<Vec<Vec<f64>>> {
        Ok(self.problem.dvolume_dpressure()?)
    }

    fn check_pressures(&self, p: &[f64]) -> Result<()> {
        if p.len() != self.n_cavities() || p.iter().any(|v| !v.is_finite()) {
            return Err(HeartError::Invalid {
                file: self.body.file.display().to_string(),
                msg: format!(
                    "{} pressures {p:?} for the {} cavities {:?}",
                    p.len(),
                    self.n_cavities(),
                    self.body.chambers
                ),
            });
        }
        Ok(())
    }

    /// Quasi-static solve to cavity pressures `p` (Pa), passive, in `steps` load increments.
    pub fn inflate(&mut self, p: &[f64], steps: usize) -> Result<Report> {
        self.check_pressures(p)?;
        let loads = Loads {
            pressures: p.to_vec(),
            activation: Activation::None,
        };
        Ok(self.problem.solve_static(&loads, steps)?)
    }

    /// Per-tet activation times (s); `INFINITY` never contracts.
    pub fn set_activation_times(&mut self, t: Vec<f64>) -> Result<()> {
        Ok(self.problem.set_activation_times(t)?)
    }

    /// One Newmark step of size dt (s) to cavity pressures `p` (Pa) at t + dt, with eq:Sa active
    /// tension at t + dt. On failure the state is unchanged.
    pub fn step(&mut self, dt: f64, p: &[f64]) -> Result<Report> {
        self.check_pressures(p)?;
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(HeartError::Invalid {
                file: self.body.file.display().to_string(),
                msg: format!("time step {dt} s: must be > 0"),
            });
        }
        let t1 = self.problem.state().t + dt;
        let loads = Loads {
            pressures: p.to_vec(),
            activation: Activation::Time(t1),
        };
        Ok(self.problem.newmark_step(dt, &loads)?)
    }

    /// Set the simulated time of the current state (s), e.g. the start of a beat.
    pub fn set_time(&mut self, t: f64) {
        let mut s = self.problem.save_state();
        s.t = t;
        self.problem.restore_state(&s);
    }

    fn mean_axial(&self, nodes: &[u32]) -> f64 {
        let ax = self.body.long_axis;
        nodes
            .iter()
            .map(|&a| {
                let d = self.problem.displacement(a as usize);
                d[0] * ax[0] + d[1] * ax[1] + d[2] * ax[2]
            })
            .sum::<f64>()
            / nodes.len() as f64
    }

    /// (mitral, tricuspid) annulus displacement along the long axis (m, towards the base
    /// positive) relative to the reference configuration; AVPD of a beat is its change from the
    /// chosen reference state (subtract the value there).
    pub fn annulus_displacement(&self) -> (f64, f64) {
        (
            self.mean_axial(&self.body.mitral_annulus),
            self.mean_axial(&self.body.tricuspid_annulus),
        )
    }
}

impl HeartSolid {
    /// The step solver of [`crate::dynamics`] for this solid's cavities.
    pub fn stepper(
        &mut self,
        opts: crate::dynamics::StepOptions,
    ) -> Result<crate::dynamics::Stepper> {
        let surfaces = self.body.problem.bcs.pressure_surfaces.clone();
        crate::dynamics::Stepper::new(&mut self.problem, &surfaces, opts)
    }
}

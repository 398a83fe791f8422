//! Outputs of the 3D LV: a VTU time series (ParaView .pvd) of the displacement u, the fibre
//! Green-Lagrange strain E_ff = (f0 . C f0 - 1) / 2, the fibre second Piola-Kirchhoff stress
//! S_ff = f0 . (S_pass + S_act) f0 (eq:usyk + eq:Sa, S_act,ff = T_a / lambda_f^2) and the activation
//! time; the EDPVR (p mmHg, V mL) and unloading history as CSV; the timing summary.

use super::geometry::REGION_SCAR;
use super::unload::Unloaded;
use super::{SolidLv, Timings};
use fem::vtu::{Encoding, Pvd, Vtu};
use mechanics::State;
use mechanics::laws::{Hyperelastic, Law, Usyk};
use mechanics::tensor::M3;
use nalgebra::Vector3;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes into one folder.
#[derive(Debug)]
pub struct Writer {
    pub dir: PathBuf,
    interval: f64,
    next: f64,
    pvd: Pvd,
    pub frames: usize,
}

impl Writer {
    pub fn new(dir: &Path, interval: f64) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            interval,
            next: f64::NEG_INFINITY,
            pvd: Pvd::new(),
            frames: 0,
        })
    }

    pub fn write_edpvr(&self, edpvr: &[(f64, f64)]) -> std::io::Result<()> {
        let mut f = std::fs::File::create(self.dir.join("edpvr.csv"))?;
        writeln!(f, "p_mmHg,V_mL")?;
        for (p, v) in edpvr {
            writeln!(f, "{p},{v}")?;
        }
        Ok(())
    }

    pub fn write_unloading(&self, u: &Unloaded) -> std::io::Result<()> {
        let mut f = std::fs::File::create(self.dir.join("unloading.csv"))?;
        writeln!(
            f,
            "iterate,max_error_m,reference_volume_mL,newton_iterations"
        )?;
        for (k, h) in u.history.iter().enumerate() {
            writeln!(
                f,
                "{k},{},{},{}",
                h.error,
                h.reference_volume * 1e6,
                h.newton_iterations
            )?;
        }
        Ok(())
    }

    /// The chamber's cost split and counters; `peak_rss_MB`: the process's peak resident memory
    /// when written (the FMU is freed at the end of the run).
    pub fn write_timings(&self, t: &Timings) -> std::io::Result<()> {
        let mut f = std::fs::File::create(self.dir.join("timings.csv"))?;
        writeln!(f, "quantity,value")?;
        let (a, b) = (&t.step, &t.dvdp);
        for (k, v) in [
            ("steps", t.steps as f64),
            ("newton_iterations", t.newton_iterations as f64),
            ("step_assemblies", a.assemblies as f64),
            ("step_residuals", a.residuals as f64),
            ("dvdp_assemblies", b.assemblies as f64),
            ("step_factorizations", a.factorizations as f64),
            ("step_gmres_products", a.gmres_products as f64),
            ("step_halvings", a.halvings as f64),
            ("step_assembly_s", a.assembly_s),
            ("step_factorization_s", a.factor_s),
            ("step_krylov_s", a.krylov_s),
            (
                "step_other_s",
                t.step_s - a.assembly_s - a.factor_s - a.krylov_s,
            ),
            ("step_s", t.step_s),
            ("dvdp_requests", t.dvdp_requests as f64),
            ("dvdp_factorizations", b.factorizations as f64),
            ("dvdp_gmres_products", b.gmres_products as f64),
            ("dvdp_factorization_s", b.factor_s),
            ("dvdp_krylov_s", b.krylov_s),
            ("dvdp_s", t.dvdp_s),
            ("state_copy_s", t.state_copy_s),
            ("output_s", t.output_s),
            ("init_s", t.init_s),
            ("peak_rss_MB", peak_rss_mb()),
        ] {
            writeln!(f, "{k},{v}")?;
        }
        Ok(())
    }

    /// Write a frame of `st` when st.t has reached the next output time.
    pub fn maybe_write(&mut self, lv: &SolidLv, st: &State) -> std::io::Result<()> {
        if self.interval <= 0.0 || st.t < self.next - 1e-9 {
            return Ok(());
        }
        let name = format!("lv_{:05}.vtu", self.frames);
        let (eff, sff) = fibre_strain_stress(lv, st);
        let n = lv.prob.mesh.n_nodes();
        let u: Vec<[f64; 3]> = (0..n)
            .map(|a| [st.u[3 * a], st.u[3 * a + 1], st.u[3 * a + 2]])
            .collect();
        let regions: Vec<i32> = lv.prob.mesh.regions.clone();
        Vtu::new(&lv.prob.mesh)
            .displaced(&u)
            .point_vector("displacement", &u)
            .cell_scalar("E_ff", &eff)
            .cell_scalar("S_ff", &sff)
            .cell_scalar("activation_time", &lv.activation_times)
            .cell_int("region", &regions)
            .write(self.dir.join(&name), Encoding::Base64)?;
        self.pvd.add(st.t, name);
        self.pvd.write(self.dir.join("lv.pvd"))?;
        self.frames += 1;
        self.next = st.t + self.interval;
        Ok(())
    }
}

/// Per-tet (E_ff, S_ff in Pa) of state `st`.
pub fn fibre_strain_stress(lv: &SolidLv, st: &State) -> (Vec<f64>, Vec<f64>) {
    let mesh = &lv.prob.mesh;
    let spec = &lv.spec;
    // the scene's myocardium (mu, tension-only terms), as in SolidSpec::problem_config
    let mut myo = Usyk::myocardium().with_tension_only(spec.tension_only);
    myo.mu = spec.mu;
    myo.alpha = spec.alpha;
    myo.vol = Some(mechanics::laws::Volumetric::LogSquared { kappa: spec.kappa });
    let mut scar = Usyk::scar();
    scar.vol = myo.vol;
    let t_now = match st.loads.activation {
        mechanics::Activation::Time(t) => Some(t),
        _ => None,
    };
    let mut eff = Vec::with_capacity(mesh.n_tets());
    let mut sff = Vec::with_capacity(mesh.n_tets());
    let fr = mesh.fibres.as_ref();
    for (e, t) in mesh.tets.iter().enumerate() {
        let x = t.map(|a| mesh.nodes[a as usize]);
        let Some((g, _)) = fem::p1::gradients(x) else {
            eff.push(f64::NAN);
            sff.push(f64::NAN);
            continue;
        };
        let mut f = M3::identity();
        for a in 0..4 {
            for i in 0..3 {
                for j in 0..3 {
                    f[(i, j)] += st.u[3 * t[a] as usize + i] * g[a][j];
                }
            }
        }
        let c = f.transpose() * f;
        let (f0, s0, n0) = match fr {
            Some(fr) => (
                Vector3::from(fr.f0[e]),
                Vector3::from(fr.s0[e]),
                Vector3::from(fr.n0[e]),
            ),
            None => (Vector3::x(), Vector3::y(), Vector3::z()),
        };
        let frame = M3::from_columns(&[f0, s0, n0]);
        let lam2 = (f0.transpose() * c * f0)[0];
        eff.push(0.5 * (lam2 - 1.0));
        let scarred = mesh.regions[e] == REGION_SCAR;
        let law = Law::Usyk(if scarred { scar } else { myo });
        let s = law.stress(&c, &frame);
        let mut s_ff = (f0.transpose() * s * f0)[0];
        if let (Some(tn), false) = (t_now, scarred) {
            let (ta, _) = spec.active.tension(tn, lv.activation_times[e], lam2.sqrt());
            s_ff += ta / lam2;
        }
        sff.push(s_ff);
    }
    (eff, sff)
}

pub use fem::clock::peak_rss_mb;

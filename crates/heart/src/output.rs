//! Field outputs of the four-chamber body (issue 12 "outputs per run", issue 13 fig:strain): per
//! tet, at a state u of the solid,
//!
//! * fibre Green-Lagrange strain  E_ff = f0 . E f0 = (f0 . C f0 - 1) / 2,  C = F^T F, F = I + grad u;
//! * fibre second Piola-Kirchhoff stress  S_ff = f0 . S f0,  S = S_pass + S_act, S_pass of the
//!   region's law (eq:usyk for myocardium and scar, eq:NH for valves, vessels, pericardium, each
//!   with its volumetric term on the element's J) and S_act of eq:Sa
//!   (T_a(t, lambda) f0 (x) f0 / lambda^2, tab:ActiveTension, zero in passive regions and scar);
//! * fibre Cauchy stress  sigma_ff = f . sigma f,  sigma = J^-1 F S F^T,  f = F f0 / |F f0|,
//!   i.e. sigma_ff = (C f0) . S (C f0) / (J lambda^2),  lambda^2 = f0 . C f0: the true stress along
//!   the deformed fibre;
//!
//! with f0 the reference fibre of the tet (`crates/anatomy`) and the reference the solid's
//! (the unloaded configuration when unloading is on). Region means are volume weighted over the
//! reference volumes of the tets: <x>_R = sum_{e in R} V_e x_e / sum_{e in R} V_e, for the LV,
//! RV, LA, RA myocardium (without the lesion tets) and the scar (the lesion tets). The VTU / PVD
//! series writes the body in the current configuration with these fields.
//!
//! The stress is that of the P1 formulation (the element's own J in the volumetric term); it is
//! evaluated without the tangent, and tested equal to `Hyperelastic::stress`. Under the
//! averaged-nodal-pressure formulation (`Formulation::AveragedNodalPressure`, `[heart.solid]
//! formulation = "ANP"`) the solver's volumetric stress is the nodal average instead, and S_ff
//! here differs from it by that (isotropic) term; E_ff and the isochoric and active parts are
//! the solver's.

use crate::solid::HeartSolid;
use crate::{HeartError, Result};
use fem::TetMesh;
use fem::vtu::{Encoding, Pvd, Vtu};
use mechanics::active::{ActiveForm, Tension, active_stress};
use mechanics::laws::{Hyperelastic, Law, Volumetric};
use mechanics::tensor::{M3, tet_deformation_gradient};
use mechanics::{Activation, Material};
use nalgebra::Vector3;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The regions whose means are reported, in this order.
pub const MEAN_REGIONS: [&str; 5] = ["LV", "RV", "LA", "RA", "scar"];

/// Per-tet fibre fields (strain dimensionless, stresses in Pa).
#[derive(Debug, Clone, PartialEq)]
pub struct FibreFields {
    pub e_ff: Vec<f64>,
    pub s_ff: Vec<f64>,
    pub sigma_ff: Vec<f64>,
}

/// Volume-weighted means of the fibre fields per region of [`MEAN_REGIONS`]; a region with no
/// tet (e.g. the scar of the control) has `volume = 0` and means 0.
#[derive(Debug, Clone, PartialEq)]
pub struct RegionMeans {
    /// reference volume of the region (m^3)
    pub volume: [f64; 5],
    pub e_ff: [f64; 5],
    pub s_ff: [f64; 5],
    pub sigma_ff: [f64; 5],
}

/// What evaluating the fibre fields needs: the reference mesh (nodes, tets, fibres, regions with
/// the scar region), the P1 gradients, a material per tet, the eq:Sa form and the activation times.
#[derive(Debug, Clone)]
pub struct FieldModel {
    pub mesh: TetMesh,
    grads: Vec<[[f64; 3]; 4]>,
    pub volumes: Vec<f64>,
    /// material of each tet (index into `materials`)
    mat: Vec<usize>,
    materials: Vec<Material>,
    active_form: ActiveForm,
    /// per tet (s); INFINITY: never activated
    pub activation_times: Vec<f64>,
    /// per tet: lesion (scar) tet
    pub lesion: Vec<bool>,
    /// tets of each region of [`MEAN_REGIONS`]
    groups: [Vec<usize>; 5],
}

/// Second Piola-Kirchhoff stress of `law` at C (no tangent).
pub fn second_piola(law: &Law, c: &M3, frame: &M3) -> M3 {
    let vol = |v: &Option<Volumetric>| match v {
        Some(v) => {
            let j = c.determinant().sqrt();
            let ci = c
                .try_inverse()
                .unwrap_or_else(|| M3::from_element(f64::NAN));
            ci * (j * v.eval(j).1)
        }
        None => M3::zeros(),
    };
    match law {
        // S^loc = mu alpha e^{alpha Q} (b o E^loc), E^loc = R^T E R (eq:usyk; tension-only terms too)
        Law::Usyk(l) => l.stress(c, frame),
        Law::NeoHooke(l) => {
            // S = mu J^{-2/3} (I - I1/3 C^{-1}) (eq:NH)
            let j = c.determinant().sqrt();
            let ci = c
                .try_inverse()
                .unwrap_or_else(|| M3::from_element(f64::NAN));
            (M3::identity() - ci * (c.trace() / 3.0)) * (l.mu * j.powf(-2.0 / 3.0)) + vol(&l.vol)
        }
    }
}

impl FieldModel {
    /// The model of a reference mesh (with fibres; identity frames without), the materials per
    /// region tag, the eq:Sa form and the per-tet activation times (s).
    pub fn new(
        mesh: &TetMesh,
        materials: &BTreeMap<i32, Material>,
        active_form: ActiveForm,
        activation_times: Vec<f64>,
    ) -> Result<Self> {
        let invalid = |msg: String| HeartError::Invalid {
            file: "field output".into(),
            msg,
        };
        if activation_times.len() != mesh.n_tets() {
            return Err(invalid(format!(
                "{} activation times for {} tets",
                activation_times.len(),
                mesh.n_tets()
            )));
        }
        let geo = fem::p1::P1Geometry::new(mesh)
            .map_err(|e| invalid(format!("degenerate reference tet {e}")))?;
        let index: BTreeMap<i32, usize> =
            materials.keys().enumerate().map(|(i, t)| (*t, i)).collect();
        let mat = mesh
            .regions
            .iter()
            .map(|r| {
                index
                    .get(r)
                    .copied()
                    .ok_or_else(|| invalid(format!("region tag {r} has no material")))
            })
            .collect::<Result<Vec<_>>>()?;
        let tag = |n: &str| {
            mesh.region_names
                .iter()
                .find(|(_, m)| m.as_str() == n)
                .map(|(t, _)| *t)
        };
        let groups: [Vec<usize>; 5] = std::array::from_fn(|k| match tag(MEAN_REGIONS[k]) {
            Some(t) => (0..mesh.n_tets())
                .filter(|&e| mesh.regions[e] == t)
                .collect(),
            None => vec![],
        });
        let scar = tag("scar");
        let lesion = mesh.regions.iter().map(|r| Some(*r) == scar).collect();
        Ok(Self {
            mesh: mesh.clone(),
            grads: geo.grads,
            volumes: geo.volumes,
            mat,
            materials: materials.values().copied().collect(),
            active_form,
            activation_times,
            lesion,
            groups,
        })
    }

    /// The model of a four-chamber solid (its reference mesh, the body's materials and eq:Sa
    /// form) with the activation times it was given.
    pub fn for_solid(solid: &HeartSolid, activation_times: Vec<f64>) -> Result<Self> {
        Self::new(
            &solid.problem.mesh,
            &solid.body.problem.materials,
            solid.body.problem.active_form,
            activation_times,
        )
    }

    pub fn n_tets(&self) -> usize {
        self.mesh.n_tets()
    }

    /// Deformation gradient of tet e for displacement u (3 per node).
    pub fn deformation_gradient(&self, u: &[f64], e: usize) -> M3 {
        tet_deformation_gradient(self.mesh.tets[e], &self.grads[e], u)
    }

    /// (E_ff, S_ff, sigma_ff) of tet e.
    pub fn tet_fields(&self, u: &[f64], activation: &Activation, e: usize) -> (f64, f64, f64) {
        let f = self.deformation_gradient(u, e);
        let c = f.transpose() * f;
        let frame = match &self.mesh.fibres {
            Some(fr) => M3::from_columns(&[fr.f0[e].into(), fr.s0[e].into(), fr.n0[e].into()]),
            None => M3::identity(),
        };
        let f0: Vector3<f64> = frame.column(0).into();
        let lam2 = f0.dot(&(c * f0));
        let m = &self.materials[self.mat[e]];
        let mut s = second_piola(&m.law, &c, &frame);
        let tension = match (activation, m.active) {
            (Activation::None, _) | (_, None) => Tension::None,
            (Activation::Constant(t), Some(_)) => Tension::Constant(*t),
            (Activation::Time(t), Some(p)) => Tension::Transient {
                params: p,
                t: *t,
                t_a: self.activation_times[e],
            },
        };
        if tension != Tension::None {
            s += active_stress(&tension, self.active_form, &f0, &c).0;
        }
        let cf = c * f0;
        let j = f.determinant();
        (
            0.5 * (lam2 - 1.0),
            f0.dot(&(s * f0)),
            cf.dot(&(s * cf)) / (j * lam2),
        )
    }

    /// Per-tet fibre fields at displacement u (3 per node) and activation (the state's loads:
    /// `Activation::Time(t)` is eq:Sa at time t in the cycle).
    pub fn fields(&self, u: &[f64], activation: &Activation) -> Result<FibreFields> {
        if u.len() != 3 * self.mesh.n_nodes() {
            return Err(HeartError::Invalid {
                file: "field output".into(),
                msg: format!(
                    "{} displacement values for {} nodes",
                    u.len(),
                    self.mesh.n_nodes()
                ),
            });
        }
        let v: Vec<(f64, f64, f64)> = (0..self.n_tets())
            .into_par_iter()
            .map(|e| self.tet_fields(u, activation, e))
            .collect();
        Ok(FibreFields {
            e_ff: v.iter().map(|x| x.0).collect(),
            s_ff: v.iter().map(|x| x.1).collect(),
            sigma_ff: v.iter().map(|x| x.2).collect(),
        })
    }

    /// Volume-weighted mean of the per-tet field x over the tets `tets` (0 for none).
    pub fn volume_mean(&self, tets: &[usize], x: &[f64]) -> f64 {
        let v: f64 = tets.iter().map(|&e| self.volumes[e]).sum();
        if v > 0.0 {
            tets.iter().map(|&e| self.volumes[e] * x[e]).sum::<f64>() / v
        } else {
            0.0
        }
    }

    /// Means of the fibre fields over the regions of [`MEAN_REGIONS`].
    pub fn region_means(&self, f: &FibreFields) -> RegionMeans {
        let m = |x: &[f64]| std::array::from_fn(|k| self.volume_mean(&self.groups[k], x));
        RegionMeans {
            volume: std::array::from_fn(|k| self.groups[k].iter().map(|&e| self.volumes[e]).sum()),
            e_ff: m(&f.e_ff),
            s_ff: m(&f.s_ff),
            sigma_ff: m(&f.sigma_ff),
        }
    }

    /// The body as a VTU in the configuration displaced by u (None: the reference), with the
    /// point vector `displacement` (m), cell data `region` (the mesh's tags, scar included),
    /// `lesion` (1 on lesion tets), `activation_time_ms` (-1: never activated) and, with
    /// fields, `E_ff`, `S_ff_kPa`, `sigma_ff_kPa`.
    pub fn vtu_xml(&self, u: Option<&[f64]>, fields: Option<&FibreFields>) -> String {
        let n = self.mesh.n_nodes();
        let d: Vec<[f64; 3]> = match u {
            Some(u) => (0..n)
                .map(|a| [u[3 * a], u[3 * a + 1], u[3 * a + 2]])
                .collect(),
            None => vec![[0.0; 3]; n],
        };
        let lesion: Vec<i32> = self.lesion.iter().map(|&l| l as i32).collect();
        let t_ms: Vec<f64> = self
            .activation_times
            .iter()
            .map(|&t| if t.is_finite() { 1e3 * t } else { -1.0 })
            .collect();
        let mut v = Vtu::new(&self.mesh)
            .displaced(&d)
            .point_vector("displacement", &d)
            .cell_int("lesion", &lesion)
            .cell_scalar("activation_time_ms", &t_ms);
        if let Some(f) = fields {
            let kpa = |x: &[f64]| x.iter().map(|s| 1e-3 * s).collect::<Vec<_>>();
            v = v
                .cell_scalar("E_ff", &f.e_ff)
                .cell_scalar("S_ff_kPa", &kpa(&f.s_ff))
                .cell_scalar("sigma_ff_kPa", &kpa(&f.sigma_ff));
        }
        v.to_xml(Encoding::Base64)
    }
}

/// A VTU time series `DIR/<prefix>_<t in 0.1 ms, 7 digits>.vtu` with its `DIR/<prefix>.pvd`,
/// one frame per `interval` of simulated time. Frames are named by their time and the .pvd is
/// re-read at creation and rewritten without entries at or after a new frame's time, so that a
/// run resumed from a checkpoint or rolled back continues the same series.
#[derive(Debug, Clone)]
pub struct VtuSeries {
    pub dir: PathBuf,
    pub prefix: String,
    pub interval: f64,
    next: f64,
    entries: Vec<(f64, String)>,
    pub frames_written: usize,
}

impl VtuSeries {
    pub fn new(dir: &Path, prefix: &str, interval: f64) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let pvd = dir.join(format!("{prefix}.pvd"));
        let entries = match std::fs::read_to_string(&pvd) {
            Ok(s) => parse_pvd(&s),
            Err(_) => vec![],
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            prefix: prefix.into(),
            interval,
            next: f64::NEG_INFINITY,
            entries,
            frames_written: 0,
        })
    }

    /// No frame before `t0` (s): the first one is written at the first step at or after it.
    /// A study that needs only the last beat's fields (fig:strain) writes only those.
    pub fn starting_at(mut self, t0: f64) -> Self {
        self.next = self.next.max(t0);
        self
    }

    /// Whether a frame is due at time t (s).
    pub fn due(&self, t: f64) -> bool {
        self.interval > 0.0 && t >= self.next - 1e-9 * self.interval
    }

    /// Write the frame of time t (s) from its XML and update the .pvd.
    pub fn write(&mut self, t: f64, xml: &str) -> std::io::Result<PathBuf> {
        let name = format!("{}_{:07}.vtu", self.prefix, (t * 1e4).round() as i64);
        let path = self.dir.join(&name);
        std::fs::write(&path, xml)?;
        let eps = 1e-9 * self.interval.max(1e-6);
        self.entries.retain(|(s, _)| *s < t - eps);
        self.entries.push((t, name));
        let mut pvd = Pvd::new();
        for (s, n) in &self.entries {
            pvd.add(*s, n.clone());
        }
        pvd.write(self.dir.join(format!("{}.pvd", self.prefix)))?;
        self.frames_written += 1;
        // the next output time on the grid k * interval (a rolled-back or resumed run lands on
        // the same grid)
        self.next = ((t / self.interval + 1e-6).floor() + 1.0) * self.interval;
        Ok(path)
    }

    /// The series' entries (time s, file name relative to the folder).
    pub fn entries(&self) -> &[(f64, String)] {
        &self.entries
    }
}

/// (timestep, file) of the DataSet lines of a .pvd written by [`fem::vtu::Pvd`].
pub fn parse_pvd(s: &str) -> Vec<(f64, String)> {
    let attr = |line: &str, key: &str| -> Option<String> {
        let k = format!("{key}=\"");
        let i = line.find(&k)? + k.len();
        let j = line[i..].find('"')?;
        Some(line[i..i + j].to_string())
    };
    s.lines()
        .filter(|l| l.contains("<DataSet"))
        .filter_map(|l| {
            let t = attr(l, "timestep")?.parse::<f64>().ok()?;
            Some((t, attr(l, "file")?))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use fem::generate::{HexSplit, box_mesh, uniform_fibres};
    use mechanics::active::ActiveParams;
    use mechanics::laws::{Hyperelastic, NeoHooke, Usyk};

    fn rot(axis: [f64; 3], deg: f64) -> M3 {
        let a = Vector3::from(axis).normalize();
        nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(a), deg.to_radians())
            .into_inner()
    }

    /// A 2 x 2 x 2 block with a rotated fibre frame; regions LV (x < 0.5) and LA (x > 0.5).
    fn block(frame: &M3) -> (TetMesh, BTreeMap<i32, Material>) {
        let mut m = box_mesh([2, 2, 2], [1.0, 1.0, 1.0], HexSplit::Six);
        let col = |k: usize| [frame[(0, k)], frame[(1, k)], frame[(2, k)]];
        uniform_fibres(&mut m, col(0), col(1), col(2));
        m.region_names = [(1, "LV".to_string()), (3, "LA".to_string())]
            .into_iter()
            .collect();
        for e in 0..m.n_tets() {
            let cx: f64 = m.tets[e]
                .iter()
                .map(|&a| m.nodes[a as usize][0])
                .sum::<f64>()
                / 4.0;
            m.regions[e] = if cx < 0.5 { 1 } else { 3 };
        }
        let mut mats = BTreeMap::new();
        mats.insert(
            1,
            Material {
                law: Law::Usyk(Usyk::myocardium()),
                density: 1082.0,
                active: Some(ActiveParams::lv()),
            },
        );
        mats.insert(
            3,
            Material {
                law: Law::NeoHooke(NeoHooke::vessels()),
                density: 1082.0,
                active: None,
            },
        );
        (m, mats)
    }

    /// u = (F - I) X at every node.
    fn homogeneous(m: &TetMesh, f: &M3) -> Vec<f64> {
        m.nodes
            .iter()
            .flat_map(|x| {
                let d = (f - M3::identity()) * Vector3::from(*x);
                [d[0], d[1], d[2]]
            })
            .collect()
    }

    /// eq:Sa of tab:ActiveTension (LV) typed from the paper, independent of `ActiveParams`.
    fn ta_lv(t: f64, t_a: f64, lambda: f64) -> f64 {
        let ts = t - t_a - 0.03;
        if !(ts > 0.0 && ts < 0.54) {
            return 0.0;
        }
        let phi = (5.0 * (lambda - 0.7)).tanh().max(0.0);
        let tau_c = 0.25 + 0.5 * (1.0 - phi);
        450e3 * phi * (ts / tau_c).tanh().powi(2) * ((0.54 - ts) / 0.08).tanh().powi(2)
    }

    /// A homogeneous stretch lambda along f0 gives E_ff = (lambda^2 - 1)/2 exactly, and S_ff
    /// of the law's closed form: Usyk (uniaxial in the fibre frame, J = lambda)
    /// S_ff = mu alpha b_ff e exp(alpha b_ff e^2) + kappa ln(lambda) / lambda^2 (+ T_a/lambda^2
    /// active), Neo-Hooke S_ff = mu lambda^{-2/3} (1 - (lambda^2 + 2)/(3 lambda^2))
    /// + kappa lambda (lambda - 1)/lambda^2; sigma_ff = lambda S_ff (J = lambda).
    #[test]
    fn fibre_stretch_matches_closed_form() {
        let frame = rot([1.0, 2.0, 0.5], 37.0);
        let (m, mats) = block(&frame);
        let f0: Vector3<f64> = frame.column(0).into();
        let t_act = 0.2;
        let model = FieldModel::new(
            &m,
            &mats,
            ActiveForm::OverLambdaSquared,
            vec![0.0; m.n_tets()],
        )
        .unwrap();
        for lam in [0.9, 1.0, 1.07, 1.15] {
            let f = M3::identity() + f0 * f0.transpose() * (lam - 1.0);
            let u = homogeneous(&m, &f);
            for act in [Activation::None, Activation::Time(t_act)] {
                let fl = model.fields(&u, &act).unwrap();
                let e = 0.5 * (lam * lam - 1.0);
                let (mu, alpha, kappa) = (325.56, 22.0, 1e6);
                let l2 = lam * lam;
                let mut usyk = mu * alpha * e * (alpha * e * e).exp() + kappa * lam.ln() / l2;
                if act != Activation::None {
                    usyk += ta_lv(t_act, 0.0, lam) / l2;
                }
                let (mu_v, kappa_v) = (14.9e3, 1e6);
                let nh = mu_v * lam.powf(-2.0 / 3.0) * (1.0 - (l2 + 2.0) / (3.0 * l2))
                    + kappa_v * lam * (lam - 1.0) / l2;
                for k in 0..m.n_tets() {
                    assert!((fl.e_ff[k] - e).abs() < 1e-14, "{} vs {e}", fl.e_ff[k]);
                    let want = if m.regions[k] == 1 { usyk } else { nh };
                    let tol = 1e-9 * want.abs().max(1.0);
                    assert!(
                        (fl.s_ff[k] - want).abs() < tol,
                        "lam {lam}: {} vs {want}",
                        fl.s_ff[k]
                    );
                    assert!((fl.sigma_ff[k] - lam * want).abs() < tol * lam);
                }
            }
            if lam == 1.07 {
                // an active LV block in fibre stretch carries T_a: the active part is visible
                let a = model.fields(&u, &Activation::Time(t_act)).unwrap();
                let p = model.fields(&u, &Activation::None).unwrap();
                assert!(a.s_ff[0] - p.s_ff[0] > 1e4, "{} {}", a.s_ff[0], p.s_ff[0]);
            }
        }
    }

    /// A rigid rotation gives zero strain and zero passive stress.
    #[test]
    fn rigid_rotation_gives_zero_strain() {
        let frame = rot([0.3, -1.0, 2.0], 71.0);
        let (m, mats) = block(&frame);
        let model = FieldModel::new(
            &m,
            &mats,
            ActiveForm::OverLambdaSquared,
            vec![0.0; m.n_tets()],
        )
        .unwrap();
        let u = homogeneous(&m, &rot([1.0, 1.0, -0.4], 53.0));
        let f = model.fields(&u, &Activation::None).unwrap();
        for k in 0..m.n_tets() {
            assert!(f.e_ff[k].abs() < 1e-14, "{}", f.e_ff[k]);
            assert!(f.s_ff[k].abs() < 1e-7 && f.sigma_ff[k].abs() < 1e-7);
        }
    }

    /// The stress-only path equals the laws' S (FD-tested in crates/mechanics) on random F.
    #[test]
    fn second_piola_equals_the_laws_stress() {
        let frame = rot([1.0, 0.2, 0.1], 20.0);
        for (k, law) in [
            Law::Usyk(Usyk::myocardium()),
            Law::Usyk(crate::body::scar(2.0, 5.0)),
            Law::NeoHooke(NeoHooke::valves()),
            Law::NeoHooke(NeoHooke::pericardium_basal()),
        ]
        .iter()
        .enumerate()
        {
            for s in 0..5 {
                let r = (k * 5 + s) as f64;
                let f = M3::from_fn(|i, j| {
                    let d = if i == j { 1.0 } else { 0.0 };
                    d + 0.08 * ((1.3 * r + 2.1 * i as f64 + 0.7 * j as f64).sin())
                });
                let c = f.transpose() * f;
                let a = second_piola(law, &c, &frame);
                let b = law.stress(&c, &frame);
                assert!((a - b).norm() <= 1e-10 * b.norm().max(1.0), "{a} vs {b}");
            }
        }
    }

    /// Means of a piecewise field equal the hand-computed volume average: the block's x > 0.5
    /// half stretched to twice its length (so its tets have twice the volume), LV tets
    /// (x < 0.5) carry 1 (y < 0.5) and 3, LA tets 4 (z < 0.5) and 10.
    #[test]
    fn region_means_are_volume_weighted() {
        let (mut m, mats) = block(&M3::identity());
        for x in &mut m.nodes {
            if x[0] > 0.5 {
                x[0] = 0.5 + 2.0 * (x[0] - 0.5);
            }
        }
        // LV: x in [0, 0.5] (volume 0.5), LA: x in [0.5, 1.5] (volume 1.0); make the LV field 1
        // for y < 0.5 and 3 for y > 0.5: mean 2; LA field 4 for z < 0.5 and 10 above: mean 7.
        let model = FieldModel::new(
            &m,
            &mats,
            ActiveForm::OverLambdaSquared,
            vec![0.0; m.n_tets()],
        )
        .unwrap();
        let centre = |e: usize, k: usize| {
            m.tets[e]
                .iter()
                .map(|&a| m.nodes[a as usize][k])
                .sum::<f64>()
                / 4.0
        };
        let x: Vec<f64> = (0..m.n_tets())
            .map(
                |e| match (m.regions[e], centre(e, 1) < 0.5, centre(e, 2) < 0.5) {
                    (1, true, _) => 1.0,
                    (1, false, _) => 3.0,
                    (_, _, true) => 4.0,
                    _ => 10.0,
                },
            )
            .collect();
        let f = FibreFields {
            e_ff: x.clone(),
            s_ff: x.iter().map(|v| 2.0 * v).collect(),
            sigma_ff: x.clone(),
        };
        let r = model.region_means(&f);
        assert!((r.volume[0] - 0.5).abs() < 1e-14 && (r.volume[2] - 1.0).abs() < 1e-14);
        assert!((r.e_ff[0] - 2.0).abs() < 1e-13, "{}", r.e_ff[0]);
        assert!((r.e_ff[2] - 7.0).abs() < 1e-13, "{}", r.e_ff[2]);
        assert!((r.s_ff[2] - 14.0).abs() < 1e-13);
        // no RV, RA, scar in this mesh: zero volume, zero mean
        assert_eq!((r.volume[1], r.e_ff[4]), (0.0, 0.0));
        // over both regions (as many LV as LA tets, the LA ones twice as large): the weighted
        // mean (0.5 * 2 + 1.0 * 7) / 1.5 = 16/3, not the plain tet average (2 + 7) / 2 = 4.5
        let all: Vec<usize> = (0..m.n_tets()).collect();
        assert!((model.volume_mean(&all, &x) - 16.0 / 3.0).abs() < 1e-13);
    }

    /// The series writes named frames and a .pvd; a new series on the same folder (a resumed
    /// run) keeps the earlier entries and replaces those at or after its first frame.
    #[test]
    fn vtu_series_resumes() {
        let (m, mats) = block(&M3::identity());
        let mut ta = vec![0.01; m.n_tets()];
        ta[0] = f64::INFINITY;
        let model = FieldModel::new(&m, &mats, ActiveForm::OverLambdaSquared, ta).unwrap();
        let u = vec![1e-3; 3 * m.n_nodes()];
        let fl = model.fields(&u, &Activation::Time(0.1)).unwrap();
        let xml = model.vtu_xml(Some(&u), Some(&fl));
        for name in [
            "displacement",
            "region",
            "lesion",
            "activation_time_ms",
            "E_ff",
            "S_ff_kPa",
            "sigma_ff_kPa",
        ] {
            assert!(xml.contains(&format!("Name=\"{name}\"")), "{name}");
        }
        let dir = tempfile::tempdir().unwrap();
        let mut s = VtuSeries::new(dir.path(), "heart", 0.01).unwrap();
        for k in 0..5 {
            let t = 0.004 * k as f64; // due at 0 and 0.012 (grid 0.01)
            if s.due(t) {
                s.write(t, &xml).unwrap();
            }
        }
        let times: Vec<f64> = s.entries().iter().map(|e| e.0).collect();
        assert_eq!(times, vec![0.0, 0.012]);
        let mut r = VtuSeries::new(dir.path(), "heart", 0.01).unwrap();
        assert_eq!(r.entries().len(), 2);
        r.write(0.012, &xml).unwrap();
        r.write(0.02, &xml).unwrap();
        let pvd = std::fs::read_to_string(dir.path().join("heart.pvd")).unwrap();
        let e = parse_pvd(&pvd);
        assert_eq!(e.len(), 3, "{pvd}");
        assert_eq!(e[2].1, "heart_0000200.vtu");
        assert!(dir.path().join("heart_0000120.vtu").exists());

        // vtu_start 0.015 s: nothing before it, then the first step at or after it and the grid
        let dir = tempfile::tempdir().unwrap();
        let mut s = VtuSeries::new(dir.path(), "heart", 0.01)
            .unwrap()
            .starting_at(0.015);
        for k in 0..8 {
            let t = 0.004 * k as f64;
            if s.due(t) {
                s.write(t, &xml).unwrap();
            }
        }
        let times: Vec<f64> = s.entries().iter().map(|e| e.0).collect();
        assert_eq!(times, vec![0.016, 0.02]);
    }
}

//! The four-chamber solid body (paper section "Whole heart finite element model",
//! tab:PassiveMech, fig:BoundaryConditions): the mechanics mesh with its fibres and one material per
//! region,
//!
//! * LV, RV, LA, RA: eq:usyk (mu 325.56 Pa, alpha 22, kappa 1e6 Pa) with the fibres of
//!   `crates/anatomy` (LDRB ventricles, rule-based atria) and the chamber's eq:Sa parameters
//!   (tab:ActiveTension); both configurable ([`BodyConfig::myocardium`], [`BodyConfig::active`])
//!   for a calibration whose deviations the scene documents;
//! * valves, vessels, peri_apical: eq:NH (mu 1e6, 14.9e3, 2e3 Pa; kappa 1e6 Pa);
//!   peri_basal: eq:NH with the smaller bulk modulus 5e4 Pa of the atrial and basal pericardium;
//! * scar on the lesion tets of a case: eq:usyk with mu x2, alpha x5 (both factors configurable)
//!   and b = (1, 1, 1, 0.5, 0.5, 0.5), passive (moved to an extra region `scar`);
//!
//! Dirichlet u = 0 (eq:BCDirichlet) on the distal ends of the four pulmonary veins and the venae
//! cavae and on `pericardium_outer`; the pressure cavities are the closed `<C>_endo` surfaces
//! (myocardium plus the `<C>_lid` faces), one per 3D chamber.

use crate::contact::{Contact, ContactParams};
use crate::{HeartError, Result};
use fem::TetMesh;
use mechanics::active::{ActiveForm, ActiveParams};
use mechanics::laws::{Law, NeoHooke, Usyk, Volumetric};
use mechanics::{Bcs, Dynamics, Formulation, Material, NewtonOptions, ProblemConfig};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Mass density of every tissue (tab:PassiveMech), kg/m^3.
pub const DENSITY: f64 = 1082.0;

/// A heart chamber that can be a 3D cavity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Chamber {
    LV,
    RV,
    LA,
    RA,
}

impl Chamber {
    pub const ALL: [Chamber; 4] = [Chamber::LV, Chamber::RV, Chamber::LA, Chamber::RA];
    pub fn name(self) -> &'static str {
        match self {
            Chamber::LV => "LV",
            Chamber::RV => "RV",
            Chamber::LA => "LA",
            Chamber::RA => "RA",
        }
    }
    pub fn parse(s: &str) -> Option<Chamber> {
        Self::ALL.into_iter().find(|c| c.name() == s)
    }
    /// eq:Sa parameters of tab:ActiveTension.
    pub fn active(self) -> ActiveParams {
        match self {
            Chamber::LV => ActiveParams::lv(),
            Chamber::RV => ActiveParams::rv(),
            Chamber::LA => ActiveParams::la(),
            Chamber::RA => ActiveParams::ra(),
        }
    }
    /// Diastatic pressure of the paper's initialization (Pa): LV, LA 8 mmHg; RV, RA 4 mmHg.
    pub fn diastatic_pressure(self) -> f64 {
        crate::MMHG * self.diastatic_pressure_mmhg()
    }
    /// The same in mmHg (the unit of the FMI interface).
    pub fn diastatic_pressure_mmhg(self) -> f64 {
        match self {
            Chamber::LV | Chamber::LA => 8.0,
            Chamber::RV | Chamber::RA => 4.0,
        }
    }
}

/// Regions of the mechanics mesh and their materials (the names `models/geometry/build_heart.py`
/// writes).
pub const MYOCARDIUM: [&str; 4] = ["LV", "RV", "LA", "RA"];
pub const VALVES: [&str; 4] = [
    "valve_mitral",
    "valve_aortic",
    "valve_tricuspid",
    "valve_pulmonary",
];
pub const VESSELS: [&str; 8] = [
    "vessel_LSPV",
    "vessel_LIPV",
    "vessel_RSPV",
    "vessel_RIPV",
    "vessel_SVC",
    "vessel_IVC",
    "vessel_aorta",
    "vessel_pulmonary_artery",
];
/// Surfaces of Gamma_D (fig:BoundaryConditions).
pub const DIRICHLET: [&str; 7] = [
    "LSPV_end",
    "LIPV_end",
    "RSPV_end",
    "RIPV_end",
    "SVC_end",
    "IVC_end",
    "pericardium_outer",
];

/// How to build the body.
#[derive(Debug, Clone)]
pub struct BodyConfig {
    /// the 3D cavities, in the order of the pressures and volumes
    pub chambers: Vec<Chamber>,
    /// scar: mu and alpha of the myocardium times these (paper: 2 and 5)
    pub scar_mu_factor: f64,
    pub scar_alpha_factor: f64,
    /// scar keeps the myocardium's orthotropic b (true) or takes the paper's isotropic
    /// b = (1, 1, 1, 0.5, 0.5, 0.5) (false, default)
    pub scar_anisotropic: bool,
    /// lesion tets (one flag per tet of the mesh; None: control case)
    pub lesions: Option<Vec<bool>>,
    /// epicardium-pericardium contact (None: no contact term)
    pub contact: Option<ContactParams>,
    pub formulation: Formulation,
    /// ANP only: share theta in [0, 1) of each tet's volumetric energy kept on its own J
    /// (`MechanicsProblem::set_anp_stabilization`; 0 = plain ANP)
    pub anp_stabilization: f64,
    pub dynamics: Dynamics,
    pub newton: NewtonOptions,
    /// passive law of the four myocardial regions (default tab:PassiveMech's eq:usyk); the scar
    /// keeps the paper's values (mu x factor, alpha x factor of tab:PassiveMech)
    pub myocardium: Usyk,
    /// eq:Sa parameters of LV, RV, LA, RA (in [`Chamber::ALL`] order; default tab:ActiveTension)
    pub active: [ActiveParams; 4],
}

impl Default for BodyConfig {
    fn default() -> Self {
        Self {
            chambers: Chamber::ALL.to_vec(),
            scar_mu_factor: 2.0,
            scar_alpha_factor: 5.0,
            scar_anisotropic: false,
            lesions: None,
            contact: Some(ContactParams::default()),
            formulation: Formulation::P1,
            anp_stabilization: 0.0,
            dynamics: Dynamics::default(),
            newton: NewtonOptions {
                rtol: 1e-8,
                atol: 1e-12,
                max_iter: 25,
                ..Default::default()
            },
            myocardium: myocardium(),
            active: Chamber::ALL.map(Chamber::active),
        }
    }
}

/// The body: mesh (input geometry, fibres, scar region), problem configuration, contact term,
/// and the tags the solid needs.
#[derive(Debug, Clone)]
pub struct HeartBody {
    pub file: PathBuf,
    pub mesh: TetMesh,
    pub landmarks: anatomy::landmarks::Landmarks,
    pub chambers: Vec<Chamber>,
    pub problem: ProblemConfig,
    pub contact: Option<Contact>,
    /// region tag of the scar tets (present only when some tet is a lesion)
    pub scar_region: Option<i32>,
    /// mitral and tricuspid annulus nodes (shared by the valve and its ventricle)
    pub mitral_annulus: Vec<u32>,
    pub tricuspid_annulus: Vec<u32>,
    /// unit long axis, apex to base
    pub long_axis: [f64; 3],
    /// nodes in no tet (fixed)
    pub unattached: Vec<u32>,
    /// ANP stabilization theta (0: none; [`BodyConfig::anp_stabilization`])
    pub anp_stabilization: f64,
}

fn file_of(p: &Path) -> String {
    p.display().to_string()
}

/// Region tag `name` or an error naming the file and the key.
pub fn region_tag(mesh: &TetMesh, file: &Path, name: &str) -> Result<i32> {
    mesh.region_names
        .iter()
        .find(|(_, n)| *n == name)
        .map(|(t, _)| *t)
        .ok_or_else(|| HeartError::Missing {
            file: file_of(file),
            kind: "region",
            key: name.into(),
            known: mesh
                .region_names
                .values()
                .cloned()
                .collect::<Vec<_>>()
                .join(", "),
        })
}

/// Boundary tag `name` (with at least one triangle) or an error naming the file and the key.
pub fn surface_tag(mesh: &TetMesh, file: &Path, name: &str) -> Result<i32> {
    let t = mesh
        .boundary_names
        .iter()
        .find(|(_, n)| *n == name)
        .map(|(t, _)| *t);
    match t {
        Some(t) if mesh.boundary.iter().any(|(_, g)| *g == t) => Ok(t),
        _ => Err(HeartError::Missing {
            file: file_of(file),
            kind: "surface",
            key: name.into(),
            known: mesh
                .boundary_names
                .values()
                .cloned()
                .collect::<Vec<_>>()
                .join(", "),
        }),
    }
}

fn check_factor(file: &Path, key: &str, v: f64) -> Result<()> {
    if !(v.is_finite() && v > 0.0 && v <= 100.0) {
        return Err(HeartError::OutOfRange {
            file: file_of(file),
            key: key.into(),
            value: format!("{v}"),
            allowed: "allowed: 0 < factor <= 100".into(),
        });
    }
    Ok(())
}

/// A configured myocardium and tension inside the ranges the solver is known to handle.
fn check_myocardium(file: &Path, law: &Usyk, active: &[ActiveParams; 4]) -> Result<()> {
    let out = |key: &str, value: f64, allowed: &str| {
        Err(HeartError::OutOfRange {
            file: file_of(file),
            key: key.into(),
            value: format!("{value}"),
            allowed: allowed.into(),
        })
    };
    if !(law.mu.is_finite() && (1.0..=1e5).contains(&law.mu)) {
        return out("myocardium.mu", law.mu, "allowed: 1 <= mu <= 1e5 Pa");
    }
    if !(law.alpha.is_finite() && (0.1..=200.0).contains(&law.alpha)) {
        return out(
            "myocardium.alpha",
            law.alpha,
            "allowed: 0.1 <= alpha <= 200",
        );
    }
    for (c, a) in Chamber::ALL.iter().zip(active) {
        if !(a.s_peak.is_finite() && (0.0..=1e7).contains(&a.s_peak)) {
            return out(
                &format!("active.S_peak_{}", c.name()),
                a.s_peak,
                "allowed: 0 <= S_peak <= 1e7 Pa",
            );
        }
    }
    Ok(())
}

/// The tab:PassiveMech myocardium law with the paper's orthotropy.
pub fn myocardium() -> Usyk {
    Usyk::myocardium()
}

/// Scar law: the myocardium's mu and alpha times the factors, isotropic b of the paper.
pub fn scar(mu_factor: f64, alpha_factor: f64) -> Usyk {
    scar_with(mu_factor, alpha_factor, false)
}

/// Scar law; `anisotropic` keeps the myocardium's b instead of the isotropic one.
pub fn scar_with(mu_factor: f64, alpha_factor: f64, anisotropic: bool) -> Usyk {
    let m = Usyk::myocardium();
    if anisotropic {
        let mut s = m;
        s.mu *= mu_factor;
        s.alpha *= alpha_factor;
        return s;
    }
    let kappa = match m.vol {
        Some(Volumetric::LogSquared { kappa }) => kappa,
        _ => 1e6,
    };
    Usyk::new(
        m.mu * mu_factor,
        m.alpha * alpha_factor,
        [1.0, 1.0, 1.0, 0.5, 0.5, 0.5],
        kappa,
    )
}

/// Nodes of the tets of region `a` that are also nodes of tets of region `b`.
fn interface_nodes(mesh: &TetMesh, a: i32, b: i32) -> Vec<u32> {
    let mut in_a = vec![false; mesh.n_nodes()];
    let mut in_b = vec![false; mesh.n_nodes()];
    for (t, r) in mesh.tets.iter().zip(&mesh.regions) {
        for &v in t {
            if *r == a {
                in_a[v as usize] = true;
            }
            if *r == b {
                in_b[v as usize] = true;
            }
        }
    }
    (0..mesh.n_nodes() as u32)
        .filter(|&v| in_a[v as usize] && in_b[v as usize])
        .collect()
}

/// Gamma_D (fig:BoundaryConditions) fixes the vessel ends and the outer pericardium, never the
/// heart itself: a node of a myocardium or valve tet on a Dirichlet surface is an error. (The
/// builder once left the heart's node of the epicardium-pericardium interface in the
/// `pericardium_outer` triangles along the rim of the valve plane, so that 80 valve-rim nodes
/// were fixed and the AV plane could not move: docs/verification-fourchamber.md, "What held the
/// base".)
fn check_gamma_d(mesh: &TetMesh, file: &Path, dirichlet: &[(i32, [bool; 3])]) -> Result<()> {
    let heart_tags: Vec<i32> = MYOCARDIUM
        .iter()
        .chain(VALVES.iter())
        .map(|r| region_tag(mesh, file, r))
        .collect::<Result<_>>()?;
    let mut in_heart = vec![false; mesh.n_nodes()];
    for (t, r) in mesh.tets.iter().zip(&mesh.regions) {
        if heart_tags.contains(r) {
            for &v in t {
                in_heart[v as usize] = true;
            }
        }
    }
    for (tag, _) in dirichlet {
        let mut bad: Vec<u32> = mesh
            .boundary
            .iter()
            .filter(|(_, g)| g == tag)
            .flat_map(|(t, _)| *t)
            .filter(|&v| in_heart[v as usize])
            .collect();
        bad.sort_unstable();
        bad.dedup();
        if !bad.is_empty() {
            return Err(HeartError::Invalid {
                file: file_of(file),
                msg: format!(
                    "Dirichlet surface '{}' holds {} nodes of the myocardium or the valves (e.g. node {}): \
                     Gamma_D may fix only vessel ends and the outer pericardium; regenerate the mesh \
                     with models/geometry/build_heart.py",
                    mesh.boundary_names.get(tag).cloned().unwrap_or_default(),
                    bad.len(),
                    bad[0] + 1
                ),
            });
        }
    }
    Ok(())
}

impl HeartBody {
    /// Load `path` (MSH 4.1 + landmarks) and compute the fibres with `crates/anatomy`.
    pub fn load(path: impl AsRef<Path>, cfg: &BodyConfig) -> Result<Self> {
        let path = path.as_ref();
        let heart = anatomy::Heart::load(path)?;
        let v = heart.ventricular_fields(&anatomy::ldrb::LdrbAngles::PAPER)?;
        let a = heart.atrial_fields()?;
        let fibres = heart.fibres(&v, &a);
        let mut mesh = heart.mesh;
        mesh.fibres = Some(fibres);
        Self::from_mesh(path, mesh, heart.landmarks, cfg)
    }

    /// Build the body from a mesh that already carries its fibres (`file` names it in errors).
    pub fn from_mesh(
        file: &Path,
        mut mesh: TetMesh,
        landmarks: anatomy::landmarks::Landmarks,
        cfg: &BodyConfig,
    ) -> Result<Self> {
        check_factor(file, "scar_mu_factor", cfg.scar_mu_factor)?;
        check_factor(file, "scar_alpha_factor", cfg.scar_alpha_factor)?;
        if cfg.chambers.is_empty() {
            return Err(HeartError::Invalid {
                file: file_of(file),
                msg: "chambers: at least one 3D chamber (LV, RV, LA, RA) is needed".into(),
            });
        }
        for (i, c) in cfg.chambers.iter().enumerate() {
            if cfg.chambers[..i].contains(c) {
                return Err(HeartError::Invalid {
                    file: file_of(file),
                    msg: format!("chambers: {} is listed twice", c.name()),
                });
            }
        }
        if mesh.fibres.is_none() {
            return Err(HeartError::Invalid {
                file: file_of(file),
                msg: "the mesh has no fibre frames".into(),
            });
        }
        let mut materials = BTreeMap::new();
        let passive = |law: Law| Material {
            law,
            density: DENSITY,
            active: None,
        };
        check_myocardium(file, &cfg.myocardium, &cfg.active)?;
        for (c, act) in Chamber::ALL.into_iter().zip(cfg.active) {
            let t = region_tag(&mesh, file, c.name())?;
            materials.insert(
                t,
                Material {
                    law: Law::Usyk(cfg.myocardium),
                    density: DENSITY,
                    active: Some(act),
                },
            );
        }
        for r in VALVES {
            materials.insert(
                region_tag(&mesh, file, r)?,
                passive(Law::NeoHooke(NeoHooke::valves())),
            );
        }
        for r in VESSELS {
            materials.insert(
                region_tag(&mesh, file, r)?,
                passive(Law::NeoHooke(NeoHooke::vessels())),
            );
        }
        materials.insert(
            region_tag(&mesh, file, "peri_apical")?,
            passive(Law::NeoHooke(NeoHooke::pericardium_apical())),
        );
        materials.insert(
            region_tag(&mesh, file, "peri_basal")?,
            passive(Law::NeoHooke(NeoHooke::pericardium_basal())),
        );
        // every region of the file must have a material
        for (t, n) in &mesh.region_names {
            if !materials.contains_key(t) && mesh.regions.contains(t) {
                return Err(HeartError::Invalid {
                    file: file_of(file),
                    msg: format!("region '{n}' (tag {t}) has no material of tab:PassiveMech"),
                });
            }
        }
        let myo_tags: Vec<i32> = MYOCARDIUM
            .iter()
            .map(|r| region_tag(&mesh, file, r))
            .collect::<Result<_>>()?;
        let mut scar_region = None;
        if let Some(mask) = &cfg.lesions {
            if mask.len() != mesh.n_tets() {
                return Err(HeartError::Invalid {
                    file: file_of(file),
                    msg: format!(
                        "lesion mask has {} entries, the mesh {} tets",
                        mask.len(),
                        mesh.n_tets()
                    ),
                });
            }
            if let Some(e) =
                (0..mask.len()).find(|&e| mask[e] && !myo_tags.contains(&mesh.regions[e]))
            {
                return Err(HeartError::Invalid {
                    file: file_of(file),
                    msg: format!(
                        "lesion tet {e} lies in region '{}', not in the myocardium",
                        mesh.region_names
                            .get(&mesh.regions[e])
                            .cloned()
                            .unwrap_or_default()
                    ),
                });
            }
            if mask.iter().any(|&m| m) {
                let tag = mesh
                    .region_names
                    .keys()
                    .max()
                    .copied()
                    .unwrap_or(0)
                    .max(mesh.regions.iter().copied().max().unwrap_or(0))
                    + 1;
                for e in 0..mask.len() {
                    if mask[e] {
                        mesh.regions[e] = tag;
                    }
                }
                mesh.region_names.insert(tag, "scar".into());
                materials.insert(
                    tag,
                    passive(Law::Usyk(scar_with(
                        cfg.scar_mu_factor,
                        cfg.scar_alpha_factor,
                        cfg.scar_anisotropic,
                    ))),
                );
                scar_region = Some(tag);
            }
        }
        let mut dirichlet = DIRICHLET
            .iter()
            .map(|s| Ok((surface_tag(&mesh, file, s)?, [true; 3])))
            .collect::<Result<Vec<_>>>()?;
        check_gamma_d(&mesh, file, &dirichlet)?;
        // Nodes in no tet carry no stiffness (geometry points of the file, the inner nodes of the
        // lid disks across the vein ends, whose rims are Gamma_D): fix them, through a boundary
        // group `unattached` of degenerate triangles, so that the system stays regular.
        let mut in_tet = vec![false; mesh.n_nodes()];
        for t in &mesh.tets {
            for &v in t {
                in_tet[v as usize] = true;
            }
        }
        let unattached: Vec<u32> = (0..mesh.n_nodes() as u32)
            .filter(|&a| !in_tet[a as usize])
            .collect();
        if !unattached.is_empty() {
            let tag = mesh.boundary_names.keys().max().copied().unwrap_or(0) + 1;
            mesh.boundary_names.insert(tag, "unattached".into());
            mesh.boundary
                .extend(unattached.iter().map(|&a| ([a, a, a], tag)));
            dirichlet.push((tag, [true; 3]));
        }
        let pressure_surfaces = cfg
            .chambers
            .iter()
            .map(|c| {
                surface_tag(&mesh, file, &format!("{}_lid", c.name()))?;
                Ok(vec![surface_tag(
                    &mesh,
                    file,
                    &format!("{}_endo", c.name()),
                )?])
            })
            .collect::<Result<Vec<_>>>()?;
        let contact = match &cfg.contact {
            Some(p) => Some(
                Contact::build(
                    &mesh,
                    surface_tag(&mesh, file, "epicardium")?,
                    surface_tag(&mesh, file, "pericardium_inner")?,
                    *p,
                )
                .map_err(|msg| HeartError::Invalid {
                    file: file_of(file),
                    msg,
                })?,
            ),
            None => None,
        };
        let lv = region_tag(&mesh, file, "LV")?;
        let rv = region_tag(&mesh, file, "RV")?;
        let mitral_annulus = interface_nodes(&mesh, region_tag(&mesh, file, "valve_mitral")?, lv);
        let tricuspid_annulus =
            interface_nodes(&mesh, region_tag(&mesh, file, "valve_tricuspid")?, rv);
        for (n, v) in [
            ("mitral", &mitral_annulus),
            ("tricuspid", &tricuspid_annulus),
        ] {
            if v.is_empty() {
                return Err(HeartError::Invalid {
                    file: file_of(file),
                    msg: format!("the {n} valve shares no node with its ventricle (no annulus)"),
                });
            }
        }
        let ax = &landmarks.lv_axis;
        let d: Vec<f64> = (0..3).map(|k| ax.base_center[k] - ax.apex_epi[k]).collect();
        let nd = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if !(nd > 0.0) {
            return Err(HeartError::Invalid {
                file: file_of(file),
                msg: "landmarks: lv_axis base_center equals apex_epi".into(),
            });
        }
        let long_axis = [d[0] / nd, d[1] / nd, d[2] / nd];
        let problem = ProblemConfig {
            formulation: cfg.formulation,
            materials,
            bcs: Bcs {
                dirichlet,
                pressure_surfaces,
                springs: None,
            },
            active_form: ActiveForm::OverLambdaSquared,
            dynamics: cfg.dynamics,
            newton: cfg.newton,
        };
        Ok(Self {
            file: file.to_path_buf(),
            mesh,
            landmarks,
            chambers: cfg.chambers.clone(),
            problem,
            contact,
            scar_region,
            mitral_annulus,
            tricuspid_annulus,
            long_axis,
            unattached,
            anp_stabilization: cfg.anp_stabilization,
        })
    }
}

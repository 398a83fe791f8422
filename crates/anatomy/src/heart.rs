//! A heart mesh with its landmarks, and everything derived from them: ventricular and atrial
//! Laplace fields, fibres, coordinates, stimulus sites, lesions. Expects the tag names written by
//! `models/geometry/build_heart.py` (regions LV, RV, LA, RA, valve_*, vessel_*, peri_apical,
//! peri_basal; surfaces <C>_endo, <C>_lid, V_epi, LA_epi, RA_epi, V_base, LA_base, RA_base,
//! ostium_<vein>, epicardium, pericardium_inner, pericardium_outer, <vessel>_end, dirichlet).

use crate::atrial_fibres::Bundle;
use crate::coords::{VentricularCoords, ventricular_coords};
use crate::landmarks::Landmarks;
use crate::laplace::{Laplace, tet_mean};
use crate::ldrb::{LdrbAngles, LdrbPoint, fibre_frame};
use crate::lesions::{LesionMap, LesionParams};
use crate::sites::Site;
use crate::submesh::SubMesh;
use crate::vec3::{V3, dist, normalize, sub};
use crate::{AnatomyError, Result};
use fem::{FibreFrame, TetMesh};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Half-widths (m) of the bundle bands around their centre lines: Bachmann's bundle and the
/// crista terminalis about 10 mm wide, a pectinate muscle about 6 mm.
pub const BB_RADIUS: f64 = 5e-3;
pub const CT_RADIUS: f64 = 5e-3;
pub const PM_RADIUS: f64 = 3e-3;

pub struct Heart {
    pub mesh: TetMesh,
    pub landmarks: Landmarks,
    pub path: PathBuf,
}

/// Laplace fields and coordinates on the ventricles (per node of `sub`).
pub struct VentricularFields {
    pub sub: SubMesh,
    pub psi: Vec<f64>,
    pub phi_epi: Vec<f64>,
    pub phi_lv: Vec<f64>,
    pub phi_rv: Vec<f64>,
    pub coords: VentricularCoords,
    /// per tet of `sub`
    pub frames: Vec<crate::ldrb::Frame>,
}

/// Laplace fields on the atria (per node of `sub`).
pub struct AtrialFields {
    pub sub: SubMesh,
    /// 0 endocardium -> 1 epicardium
    pub phi: Vec<f64>,
    /// 0 atrioventricular annulus -> 1 vein ostia
    pub psi: Vec<f64>,
    pub frames: Vec<crate::ldrb::Frame>,
    /// per tet of `sub`: the bundle it belongs to
    pub bundle: Vec<crate::atrial_fibres::Bundle>,
    /// centre lines of the bundles (m): crista terminalis, Bachmann's bundle, pectinate muscles
    pub paths: Vec<(crate::atrial_fibres::Bundle, Vec<V3>)>,
}

/// Rename physical groups (regions and surfaces) from the file's names to the project's:
/// `map` holds (project name, name in the file).
pub fn apply_tag_map(
    mesh: &mut TetMesh,
    map: &[(String, String)],
) -> std::result::Result<(), String> {
    for (ours, theirs) in map {
        let mut hit = false;
        for names in [&mut mesh.region_names, &mut mesh.boundary_names] {
            if names.values().any(|n| n == ours) && ours != theirs {
                return Err(format!(
                    "'{theirs}' -> '{ours}': the file already has a group named '{ours}'"
                ));
            }
            for n in names.values_mut() {
                if n == theirs {
                    *n = ours.clone();
                    hit = true;
                }
            }
        }
        if !hit {
            let all: Vec<&str> = mesh
                .region_names
                .values()
                .chain(mesh.boundary_names.values())
                .map(|s| s.as_str())
                .collect();
            return Err(format!(
                "'{theirs}' (for '{ours}') is not a physical group of the file (it has: {})",
                all.join(", ")
            ));
        }
    }
    Ok(())
}

/// Parse `OURS=THEIRS` pairs (command line `--tag LV=lv_myocardium`).
pub fn parse_tag_pairs(pairs: &[String]) -> std::result::Result<Vec<(String, String)>, String> {
    pairs
        .iter()
        .map(|p| match p.split_once('=') {
            Some((a, b)) if !a.trim().is_empty() && !b.trim().is_empty() => {
                Ok((a.trim().to_string(), b.trim().to_string()))
            }
            _ => Err(format!(
                "--tag '{p}': expected PROJECT_NAME=NAME_IN_FILE, e.g. LV=lv_myocardium"
            )),
        })
        .collect()
}

/// The landmark file of a mesh: `x.msh` -> `x.landmarks.json`.
pub fn landmarks_path(msh: &Path) -> PathBuf {
    msh.with_extension("landmarks.json")
}

impl Heart {
    /// Read `path` (MSH 4.1, metres) and its landmark file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        Self::load_mapped(path, &[])
    }

    /// [`Heart::load`] for a mesh whose physical groups carry the user's names: `map` pairs the
    /// project's name (`LV`, `LA_endo`, `V_base`, ...) with the name in the file. Each pair must
    /// name a group of the file, and the renamed groups must not clash with ones it already has.
    pub fn load_mapped(path: impl AsRef<Path>, map: &[(String, String)]) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let mut mesh = fem::gmsh::read_msh(&path)?;
        apply_tag_map(&mut mesh, map)
            .map_err(|m| AnatomyError::Invalid(format!("{}: tag map: {m}", path.display())))?;
        mesh.validate()?;
        let landmarks = Landmarks::read(landmarks_path(&path))?;
        let h = Heart {
            mesh,
            landmarks,
            path,
        };
        for r in ["LV", "RV", "LA", "RA"] {
            h.region(r)?;
        }
        Ok(h)
    }

    pub fn region(&self, name: &str) -> Result<i32> {
        Ok(self.mesh.region_tag(name)?)
    }

    /// Nodes of the boundary group `name` (error naming the group if absent).
    pub fn surface_nodes(&self, name: &str) -> Result<Vec<u32>> {
        let t = self.mesh.boundary_tag(name)?;
        Ok(self.mesh.boundary_nodes(t)?)
    }

    /// Nodes of the triangles of `name` that are not triangles of `minus` (the myocardial part of a
    /// cavity surface: `<c>_endo` without `<c>_lid`; the rim nodes shared with the lid are kept).
    fn surface_nodes_minus(&self, name: &str, minus: &str) -> Result<Vec<u32>> {
        let key = |mut t: [u32; 3]| {
            t.sort_unstable();
            t
        };
        // absent or empty (the EP mesh keeps only faces of myocardial tets, so no lid): nothing
        let lid: std::collections::HashSet<[u32; 3]> = match self.mesh.boundary_tag(minus) {
            Ok(t) => self
                .mesh
                .boundary_triangles(t)
                .unwrap_or_default()
                .into_iter()
                .map(key)
                .collect(),
            Err(_) => Default::default(),
        };
        let mut keep: Vec<u32> = Vec::new();
        for t in self
            .mesh
            .boundary_triangles(self.mesh.boundary_tag(name)?)?
        {
            if !lid.contains(&key(t)) {
                keep.extend(t);
            }
        }
        keep.sort_unstable();
        keep.dedup();
        Ok(keep)
    }

    /// Myocardial endocardial nodes of chamber `c` proper: `<c>_endo` without the lid and without
    /// the lumen faces where a vein crosses the wall (those run from endo- to epicardium by
    /// construction). Used for wall-thickness checks.
    pub fn endo_wall_nodes(&self, c: &str) -> Result<Vec<u32>> {
        let nodes = self.surface_nodes_minus(&format!("{c}_endo"), &format!("{c}_lid"))?;
        let veins: Vec<&crate::landmarks::Vein> = self
            .landmarks
            .veins
            .values()
            .filter(|v| v.atrium == c)
            .collect();
        Ok(nodes
            .into_iter()
            .filter(|&i| {
                let x = self.mesh.nodes[i as usize];
                veins.iter().all(|v| {
                    let d = sub(x, v.ostium);
                    let along = crate::vec3::dot(d, v.axis);
                    let radial = crate::vec3::norm(sub(d, crate::vec3::scale(v.axis, along)));
                    radial > v.radius + 0.5e-3 || along < -0.012
                })
            })
            .collect())
    }

    fn regions_of(&self, names: &[&str]) -> Result<Vec<i32>> {
        names.iter().map(|n| self.region(n)).collect()
    }

    /// Laplace fields, Cobiveco-like coordinates and LDRB fibre frames on the ventricles.
    pub fn ventricular_fields(&self, ang: &LdrbAngles) -> Result<VentricularFields> {
        let tags = self.regions_of(&["LV", "RV"])?;
        let sub = SubMesh::extract(&self.mesh, |r| tags.contains(&r));
        let lv_endo = sub.local_nodes(&self.surface_nodes_minus("LV_endo", "LV_lid")?);
        let rv_endo = sub.local_nodes(&self.surface_nodes_minus("RV_endo", "RV_lid")?);
        let epi = sub.local_nodes(&self.surface_nodes("V_epi")?);
        let base = sub.local_nodes(&self.surface_nodes("V_base")?);
        if lv_endo.is_empty() || rv_endo.is_empty() || epi.is_empty() || base.is_empty() {
            return Err(AnatomyError::Invalid(
                "ventricular surfaces LV_endo, RV_endo, V_epi, V_base must not be empty".into(),
            ));
        }
        // apex: epicardial nodes within 5 mm of the apex landmark (at least the nearest)
        let apex_x = self.landmarks.lv_axis.apex_epi;
        let mut apex: Vec<u32> = epi
            .iter()
            .copied()
            .filter(|&i| dist(sub.mesh.nodes[i as usize], apex_x) < 5e-3)
            .collect();
        if apex.is_empty() {
            let n = *epi
                .iter()
                .min_by(|&&a, &&b| {
                    dist(sub.mesh.nodes[a as usize], apex_x)
                        .total_cmp(&dist(sub.mesh.nodes[b as usize], apex_x))
                })
                .unwrap();
            apex.push(n);
        }
        let mut lap = Laplace::new(&sub.mesh)?;
        let bc = |sets: &[(&[u32], f64)]| -> Vec<(u32, f64)> {
            sets.iter()
                .flat_map(|(s, v)| s.iter().map(move |&i| (i, *v)))
                .collect()
        };
        let psi = lap.solve(&bc(&[(&base, 1.0), (&apex, 0.0)]))?;
        let phi_epi = lap.solve(&bc(&[(&epi, 1.0), (&lv_endo, 0.0), (&rv_endo, 0.0)]))?;
        let phi_lv = lap.solve(&bc(&[(&epi, 0.0), (&rv_endo, 0.0), (&lv_endo, 1.0)]))?;
        let phi_rv = lap.solve(&bc(&[(&epi, 0.0), (&lv_endo, 0.0), (&rv_endo, 1.0)]))?;
        let g_psi = lap.gradient(&sub.mesh, &psi);
        let g_epi = lap.gradient(&sub.mesh, &phi_epi);
        let g_lv = lap.gradient(&sub.mesh, &phi_lv);
        let g_rv = lap.gradient(&sub.mesh, &phi_rv);
        let (m_epi, m_lv, m_rv) = (
            tet_mean(&sub.mesh, &phi_epi),
            tet_mean(&sub.mesh, &phi_lv),
            tet_mean(&sub.mesh, &phi_rv),
        );
        let frames = (0..sub.mesh.n_tets())
            .map(|e| {
                let p = LdrbPoint {
                    grad_psi: g_psi[e],
                    phi_epi: m_epi[e],
                    grad_phi_epi: g_epi[e],
                    phi_lv: m_lv[e],
                    grad_phi_lv: g_lv[e],
                    phi_rv: m_rv[e],
                    grad_phi_rv: g_rv[e],
                };
                fibre_frame(&p, ang).ok_or_else(|| {
                    AnatomyError::Invalid(format!(
                        "LDRB: vanishing Laplace gradient in ventricular tet {}",
                        sub.tet_global[e]
                    ))
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let lm = &self.landmarks;
        let axis = normalize(sub_v(lm.lv_axis.base_center, lm.lv_axis.apex_epi))
            .unwrap_or([0.0, 0.0, 1.0]);
        let a = crate::coords::apicobasal(&mut lap, &sub.mesh, &psi, &apex, &base)?;
        let coords = ventricular_coords(
            &sub,
            a,
            &phi_epi,
            &phi_lv,
            &phi_rv,
            &rv_endo,
            self.region("RV")?,
            lm.lv_axis.base_center,
            axis,
            lm.anterior,
        );
        Ok(VentricularFields {
            sub,
            psi,
            phi_epi,
            phi_lv,
            phi_rv,
            coords,
            frames,
        })
    }

    /// Transmural and annulus-to-vein Laplace fields and rule-based fibre frames on the atria.
    pub fn atrial_fields(&self) -> Result<AtrialFields> {
        let tags = self.regions_of(&["LA", "RA"])?;
        let sub = SubMesh::extract(&self.mesh, |r| tags.contains(&r));
        let mut endo = sub.local_nodes(&self.surface_nodes_minus("LA_endo", "LA_lid")?);
        endo.extend(sub.local_nodes(&self.surface_nodes_minus("RA_endo", "RA_lid")?));
        let mut epi = sub.local_nodes(&self.surface_nodes("LA_epi")?);
        epi.extend(sub.local_nodes(&self.surface_nodes("RA_epi")?));
        let mut annulus = sub.local_nodes(&self.surface_nodes("LA_base")?);
        annulus.extend(sub.local_nodes(&self.surface_nodes("RA_base")?));
        let mut ostia = Vec::new();
        for v in self.landmarks.veins.keys() {
            if let Ok(n) = self.surface_nodes(&format!("ostium_{v}")) {
                ostia.extend(sub.local_nodes(&n));
            }
        }
        if endo.is_empty() || epi.is_empty() || annulus.is_empty() || ostia.is_empty() {
            return Err(AnatomyError::Invalid(
                "atrial surfaces (LA/RA _endo, _epi, _base, ostium_*) must not be empty".into(),
            ));
        }
        let mut lap = Laplace::new(&sub.mesh)?;
        let mut bc: Vec<(u32, f64)> = epi.iter().map(|&i| (i, 1.0)).collect();
        bc.extend(endo.iter().map(|&i| (i, 0.0)));
        let phi = lap.solve(&bc)?;
        let mut bc: Vec<(u32, f64)> = annulus.iter().map(|&i| (i, 0.0)).collect();
        bc.extend(ostia.iter().map(|&i| (i, 1.0)));
        let psi = lap.solve(&bc)?;
        let g_phi = lap.gradient(&sub.mesh, &phi);
        let g_psi = lap.gradient(&sub.mesh, &psi);
        let mut frames: Vec<crate::ldrb::Frame> = (0..sub.mesh.n_tets())
            .map(|e| crate::atrial_fibres::atrial_frame(g_phi[e], g_psi[e]))
            .collect();
        let paths = self.bundle_paths(&sub)?;
        let ra = self.region("RA")?;
        let mut bundle = vec![Bundle::Bulk; sub.mesh.n_tets()];
        for e in 0..sub.mesh.n_tets() {
            let x = crate::vec3::centroid(&sub.mesh, e);
            let in_ra = sub.mesh.regions[e] == ra;
            // priority: Bachmann's bundle, crista terminalis, pectinate muscles
            for (b, path) in paths.iter().rev() {
                let (radius, allowed) = match b {
                    Bundle::Bachmann => (BB_RADIUS, true),
                    Bundle::CristaTerminalis => (CT_RADIUS, in_ra),
                    _ => (PM_RADIUS, in_ra),
                };
                if !allowed {
                    continue;
                }
                let (d, tan) = crate::atrial_fibres::nearest_on_path(path, x);
                if d <= radius
                    && let Some(fr) = crate::atrial_fibres::bundle_frame(g_phi[e], tan)
                {
                    bundle[e] = *b;
                    frames[e] = fr;
                }
            }
        }
        Ok(AtrialFields {
            sub,
            phi,
            psi,
            frames,
            bundle,
            paths,
        })
    }

    /// Centre lines of the atrial bundles on the wall of the atrial sub-mesh `sub`, from the
    /// landmarks (rule-based, in the spirit of Wachter et al. 2015; directions relative to the
    /// atrial centres, `up` the long axis, `lat` from the LA centre to the RA centre):
    /// * crista terminalis: on the lateral RA wall from beside the SVC ostium down to beside the
    ///   IVC ostium;
    /// * pectinate muscles: three bands from the crista across the anterolateral RA wall to the
    ///   tricuspid annulus;
    /// * Bachmann's bundle: from the anterior-superior RA (medial of the SVC) over the
    ///   anterior-superior end of the interatrial contact to the anterior LA wall, towards the
    ///   left (where the appendage would be).
    ///
    /// Listed in increasing priority (later paths win where bands overlap).
    pub fn bundle_paths(&self, sub: &SubMesh) -> Result<Vec<(Bundle, Vec<V3>)>> {
        use crate::atrial_fibres::wall_path;
        use crate::vec3::{add, dot, scale};
        let (la, ra) = (self.region("LA")?, self.region("RA")?);
        let nodes_of = |tag: i32| -> Vec<V3> {
            let mut v: Vec<u32> = (0..sub.mesh.n_tets())
                .filter(|&e| sub.mesh.regions[e] == tag)
                .flat_map(|e| sub.mesh.tets[e])
                .collect();
            v.sort_unstable();
            v.dedup();
            v.into_iter().map(|i| sub.mesh.nodes[i as usize]).collect()
        };
        let (la_nodes, ra_nodes) = (nodes_of(la), nodes_of(ra));
        let both: Vec<V3> = la_nodes.iter().chain(&ra_nodes).copied().collect();
        let lm = &self.landmarks;
        let up = normalize(sub_v(lm.lv_axis.base_center, lm.lv_axis.apex_epi))
            .unwrap_or([0.0, 0.0, 1.0]);
        let ant = lm.anterior;
        let horiz = |d: V3| sub_v(d, scale(up, dot(d, up)));
        let lat = normalize(horiz(sub_v(lm.ra_center, lm.la_center))).unwrap_or([1.0, 0.0, 0.0]);
        let comb = |a: f64, b: f64, c: f64, extra: V3| {
            normalize(add(
                add(add(scale(lat, a), scale(ant, b)), scale(up, c)),
                extra,
            ))
            .expect("non-zero direction")
        };
        // a point well outside the wall in direction d from the centre (snapped by wall_path)
        let out = |c: V3, d: V3| add(c, scale(d, 0.05));
        let (rc, lc) = (lm.ra_center, lm.la_center);
        let vein_axis = |n: &str| {
            lm.veins.get(n).map(|v| v.axis).ok_or_else(|| {
                AnatomyError::Invalid(format!("landmarks: vein {n} missing (bundle rules)"))
            })
        };
        let (svc, ivc) = (vein_axis("SVC")?, vein_axis("IVC")?);
        let seg = 3e-3;
        let ct = wall_path(
            &ra_nodes,
            &[
                out(rc, comb(1.0, -0.2, 0.0, svc)),
                out(rc, comb(1.0, -0.3, 0.5, [0.0; 3])),
                out(rc, comb(1.0, -0.4, -0.3, [0.0; 3])),
                out(rc, comb(0.8, 0.5, 0.0, ivc)),
            ],
            seg,
        );
        let ra_base: Vec<V3> = self
            .surface_nodes("RA_base")?
            .iter()
            .map(|&i| self.mesh.nodes[i as usize])
            .collect();
        let mut paths = vec![(Bundle::CristaTerminalis, ct.clone())];
        for (k, ang) in [(0.3, 15.0f64), (0.5, 45.0), (0.7, 75.0)] {
            let start = ct[((ct.len() - 1) as f64 * k) as usize];
            let (s, c) = ang.to_radians().sin_cos();
            let dir = add(scale(lat, c), scale(ant, s));
            let end = *ra_base
                .iter()
                .max_by(|a, b| {
                    dot(sub_v(**a, lm.valves.tricuspid), dir)
                        .total_cmp(&dot(sub_v(**b, lm.valves.tricuspid), dir))
                })
                .ok_or_else(|| AnatomyError::Invalid("surface RA_base is empty".into()))?;
            paths.push((Bundle::Pectinate, wall_path(&ra_nodes, &[start, end], seg)));
        }
        let ia_top = match self.surface_nodes("interatrial") {
            Ok(n) if !n.is_empty() => {
                let d = comb(0.0, 0.6, 0.8, [0.0; 3]);
                n.iter()
                    .map(|&i| self.mesh.nodes[i as usize])
                    .max_by(|a, b| dot(*a, d).total_cmp(&dot(*b, d)))
                    .unwrap()
            }
            _ => scale(add(rc, lc), 0.5),
        };
        let bb = wall_path(
            &both,
            &[
                out(rc, comb(-0.3, 0.7, 0.45, [0.0; 3])),
                ia_top,
                out(lc, comb(-0.4, 0.7, 0.45, [0.0; 3])),
                out(lc, comb(-0.8, 0.8, 0.15, [0.0; 3])),
            ],
            seg,
        );
        paths.push((Bundle::Bachmann, bb));
        Ok(paths)
    }

    /// Fibre frames for every tet: LDRB in the ventricles, the atrial rule in the atria, the global
    /// axes elsewhere (isotropic materials).
    pub fn fibres(&self, v: &VentricularFields, a: &AtrialFields) -> FibreFrame {
        let n = self.mesh.n_tets();
        let mut f = FibreFrame {
            f0: vec![[1.0, 0.0, 0.0]; n],
            s0: vec![[0.0, 1.0, 0.0]; n],
            n0: vec![[0.0, 0.0, 1.0]; n],
        };
        for (sub, frames) in [(&v.sub, &v.frames), (&a.sub, &a.frames)] {
            for (le, &g) in sub.tet_global.iter().enumerate() {
                f.f0[g] = frames[le][0];
                f.s0[g] = frames[le][1];
                f.n0[g] = frames[le][2];
            }
        }
        f
    }

    /// Fascicle sites (tab:fascicles) from the ventricular coordinates.
    pub fn fascicle_sites(&self, v: &VentricularFields) -> Vec<Site> {
        crate::sites::place_fascicles(&v.sub, &v.coords)
    }

    /// Sinus node (radius 3 mm, at least one node) in the RA.
    pub fn sinus_node(&self) -> Result<Site> {
        let ra = self.region("RA")?;
        Ok(crate::sites::sinus_node(
            &self.mesh,
            |e| self.mesh.regions[e] == ra,
            self.landmarks.sinus_node,
            3e-3,
        ))
    }

    /// The five lesions on this mesh.
    pub fn lesions(&self, p: &LesionParams) -> Result<LesionMap> {
        let mut ost = BTreeMap::new();
        for v in ["LSPV", "LIPV", "RSPV", "RIPV"] {
            ost.insert(v.to_string(), self.surface_nodes(&format!("ostium_{v}"))?);
        }
        crate::lesions::place(&self.mesh, self.region("LA")?, &self.landmarks, &ost, p)
    }

    /// The EP mesh: the myocardium (LV, RV, LA, RA) refined `levels` times by 1:8 edge-midpoint
    /// splits ([`crate::refine`]), as a `Heart` with the same landmarks (so fibres, coordinates,
    /// sites and lesions are recomputed on it by the same rules), with the map of each fine tet to
    /// its mechanics tet and of each fine node to the mechanics nodes (`Refined::mesh` is empty:
    /// the fine mesh is the returned heart's).
    pub fn ep_heart(&self, levels: u32) -> Result<(Heart, crate::refine::Refined)> {
        let tags = self.regions_of(&["LV", "RV", "LA", "RA"])?;
        let mut r = crate::refine::refine_regions(&self.mesh, Some(&tags), levels);
        let mesh = std::mem::take(&mut r.mesh);
        mesh.validate()?;
        let h = Heart {
            mesh,
            landmarks: self.landmarks.clone(),
            path: self.path.clone(),
        };
        Ok((h, r))
    }

    /// Closed cavity surface of chamber `c` (LV, RV, LA, RA): the `<c>_endo` triangles.
    pub fn cavity_surface(&self, c: &str) -> Result<Vec<[u32; 3]>> {
        Ok(self
            .mesh
            .boundary_triangles(self.mesh.boundary_tag(&format!("{c}_endo"))?)?)
    }
}

fn sub_v(a: V3, b: V3) -> V3 {
    sub(a, b)
}

/// One row of the ablation study table (fractions of the LA myocardial volume).
#[derive(Debug, Clone)]
pub struct CaseRow {
    pub name: String,
    /// ablated tissue (0..1)
    pub at: f64,
    /// inactive tissue: ablated or not reached from the sinus node (0..1)
    pub it: f64,
    pub paper_at: f64,
    pub paper_it: f64,
    /// last activation in the atria (s), graph stand-in
    pub total_activation: f64,
}

/// Control activation summary (graph stand-in, isotropic speed).
#[derive(Debug, Clone)]
pub struct ControlActivation {
    /// first activation of an LA node (s)
    pub la_first: f64,
    /// where the LA is first reached
    pub la_first_at: V3,
    /// last activation in both atria (s)
    pub total: f64,
    pub times: Vec<f64>,
}

impl Heart {
    /// Graph activation from the sinus node through the atria, excluding `ablated` tets.
    pub fn atrial_activation(&self, ablated: &[bool], speed: f64) -> Result<Vec<f64>> {
        let (la, ra) = (self.region("LA")?, self.region("RA")?);
        let sn = self.sinus_node()?;
        let src: Vec<(u32, f64)> = sn.nodes.iter().map(|&v| (v, 0.0)).collect();
        let m = &self.mesh;
        Ok(crate::activation::graph_activation(
            m,
            |e| (m.regions[e] == la || m.regions[e] == ra) && !ablated[e],
            &src,
            speed,
        ))
    }

    pub fn control_activation(&self, speed: f64) -> Result<ControlActivation> {
        let none = vec![false; self.mesh.n_tets()];
        let times = self.atrial_activation(&none, speed)?;
        self.control_activation_from(times)
    }

    /// Control summary from activation times per global node (s; `INFINITY` = not reached), e.g.
    /// an eikonal solution mapped by [`crate::conduction::AtrialConduction::to_global_seconds`].
    pub fn control_activation_from(&self, times: Vec<f64>) -> Result<ControlActivation> {
        if times.len() != self.mesh.n_nodes() {
            return Err(AnatomyError::Invalid(format!(
                "activation times: {} values for {} nodes",
                times.len(),
                self.mesh.n_nodes()
            )));
        }
        let la = self.region("LA")?;
        let ra = self.region("RA")?;
        let mut la_first = f64::INFINITY;
        let mut la_first_at = [0.0; 3];
        let mut total: f64 = 0.0;
        for (e, t) in self.mesh.tets.iter().enumerate() {
            let r = self.mesh.regions[e];
            if r != la && r != ra {
                continue;
            }
            for &v in t {
                let tv = times[v as usize];
                if tv.is_finite() {
                    total = total.max(tv);
                    if r == la && tv < la_first {
                        la_first = tv;
                        la_first_at = self.mesh.nodes[v as usize];
                    }
                }
            }
        }
        Ok(ControlActivation {
            la_first,
            la_first_at,
            total,
            times,
        })
    }

    /// AT and IT of the paper's nine cases (tab:LASystole), IT from the graph activation at `speed`.
    pub fn ablation_table(&self, map: &LesionMap, speed: f64) -> Result<Vec<CaseRow>> {
        self.ablation_table_with(map, |mask| self.atrial_activation(mask, speed))
    }

    /// AT and IT of the nine cases with any activation model: `activate(ablated)` returns the
    /// activation time (s) of every global node, `INFINITY` where not reached.
    pub fn ablation_table_with(
        &self,
        map: &LesionMap,
        mut activate: impl FnMut(&[bool]) -> Result<Vec<f64>>,
    ) -> Result<Vec<CaseRow>> {
        let la = self.region("LA")?;
        let mut rows = Vec::new();
        for (name, ls, p_at, p_it) in crate::lesions::CASES {
            let mask = map.union(ls);
            let t = activate(&mask)?;
            if t.len() != self.mesh.n_nodes() {
                return Err(AnatomyError::Invalid(format!(
                    "activation of case {name}: {} values for {} nodes",
                    t.len(),
                    self.mesh.n_nodes()
                )));
            }
            let inactive: Vec<bool> = (0..self.mesh.n_tets())
                .map(|e| {
                    mask[e]
                        || self.mesh.tets[e]
                            .iter()
                            .any(|&v| t[v as usize].is_infinite())
                })
                .collect();
            let total = (0..self.mesh.n_tets())
                .filter(|&e| !mask[e] && self.mesh.regions[e] == la)
                .flat_map(|e| self.mesh.tets[e])
                .map(|v| t[v as usize])
                .filter(|x| x.is_finite())
                .fold(0.0, f64::max);
            rows.push(CaseRow {
                name: name.to_string(),
                at: crate::lesions::fraction(&self.mesh, la, &mask),
                it: crate::lesions::fraction(&self.mesh, la, &inactive),
                paper_at: p_at / 100.0,
                paper_it: p_it / 100.0,
                total_activation: total,
            });
        }
        Ok(rows)
    }
}

//! The four-chamber body on the committed coarse mesh: materials of tab:PassiveMech per region,
//! scar on lesion tets, Dirichlet and cavity surfaces, and the errors for bad input. The fibres are
//! replaced by a uniform frame here (the materials do not depend on them; `HeartBody::load`
//! computes the real ones, exercised by the solid tests).

use heart::body::{BodyConfig, HeartBody};
use heart::{Chamber, HeartError};
use mechanics::laws::{Law, Volumetric};
use std::path::PathBuf;

fn coarse() -> (PathBuf, fem::TetMesh, anatomy::landmarks::Landmarks) {
    let path = anatomy::meshes_dir().join("heart_coarse.msh");
    let mut mesh = fem::gmsh::read_msh(&path).unwrap();
    fem::generate::uniform_fibres(&mut mesh, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
    let lm = anatomy::landmarks::Landmarks::read(anatomy::heart::landmarks_path(&path)).unwrap();
    (path, mesh, lm)
}

fn kappa(l: &Law) -> f64 {
    match l.volumetric() {
        Some(Volumetric::LogSquared { kappa }) | Some(Volumetric::Quadratic { kappa }) => kappa,
        None => f64::NAN,
    }
}

#[test]
fn materials_follow_tab_passive_mech() {
    let (path, mesh, lm) = coarse();
    let body = HeartBody::from_mesh(&path, mesh, lm, &BodyConfig::default()).unwrap();
    let m = &body.problem.materials;
    let tag = |n: &str| heart::body::region_tag(&body.mesh, &path, n).unwrap();
    // tab:PassiveMech, typed from the paper: (mu Pa, alpha, kappa Pa)
    for (r, act) in [
        ("LV", mechanics::active::ActiveParams::lv()),
        ("RV", mechanics::active::ActiveParams::rv()),
        ("LA", mechanics::active::ActiveParams::la()),
        ("RA", mechanics::active::ActiveParams::ra()),
    ] {
        let mat = &m[&tag(r)];
        let Law::Usyk(u) = mat.law else {
            panic!("{r}: not Usyk")
        };
        assert_eq!((u.mu, u.alpha, kappa(&mat.law)), (325.56, 22.0, 1e6), "{r}");
        assert_eq!(u.b[0][0], 1.0);
        assert_eq!(
            (u.b[1][1], u.b[2][2], u.b[0][1], u.b[0][2], u.b[1][2]),
            (0.4, 0.3, 0.7, 0.6, 0.2)
        );
        assert_eq!(mat.active, Some(act), "{r}: tab:ActiveTension");
        assert_eq!(mat.density, 1082.0);
    }
    let nh = |r: &str| {
        let mat = &m[&tag(r)];
        assert!(mat.active.is_none(), "{r} is passive");
        let Law::NeoHooke(n) = mat.law else {
            panic!("{r}: not Neo-Hooke")
        };
        (n.mu, kappa(&mat.law))
    };
    for v in [
        "valve_mitral",
        "valve_aortic",
        "valve_tricuspid",
        "valve_pulmonary",
    ] {
        assert_eq!(nh(v), (1e6, 1e6), "{v}");
    }
    for v in [
        "vessel_LSPV",
        "vessel_SVC",
        "vessel_aorta",
        "vessel_pulmonary_artery",
    ] {
        assert_eq!(nh(v), (14.9e3, 1e6), "{v}");
    }
    assert_eq!(nh("peri_apical"), (2e3, 1e6));
    assert_eq!(
        nh("peri_basal"),
        (2e3, 5e4),
        "smaller bulk modulus in the basal pericardium"
    );
    // Gamma_D: six vein ends and the outer pericardium; four closed cavities
    assert_eq!(
        body.problem.bcs.dirichlet.len(),
        8,
        "Gamma_D + the unattached nodes"
    );
    // the nodes of the file in no tet (geometry points, lid-disk centres): 169, counted by gmsh's
    // own reader in numpy (155 before issue 12's broad atrial floor)
    assert_eq!(body.unattached.len(), 169);
    assert_eq!(body.problem.bcs.pressure_surfaces.len(), 4);
    assert!(body.scar_region.is_none());
    assert!(!body.mitral_annulus.is_empty() && !body.tricuspid_annulus.is_empty());
    // every epicardial node has its coincident pericardium partner
    let c = body.contact.as_ref().unwrap();
    assert!(c.n_pairs() > 100, "{} pairs", c.n_pairs());
    let g = c.gaps(&body.mesh.nodes, &vec![0.0; 3 * body.mesh.n_nodes()]);
    assert!(
        g.iter().all(|s| s.abs() < 1e-9),
        "coincident surfaces: zero gap"
    );
}

#[test]
fn scar_on_lesion_tets() {
    let (path, mesh, lm) = coarse();
    let heart = anatomy::Heart::load(&path).unwrap();
    let map = heart
        .lesions(&anatomy::lesions::LesionParams::default())
        .unwrap();
    let mask = map.union(&[anatomy::lesions::Lesion::Pvi]);
    let n_scar = mask.iter().filter(|&&m| m).count();
    assert!(n_scar > 0);
    for (fm, fa, mu, alpha) in [(2.0, 5.0, 651.12, 110.0), (10.0, 10.0, 3255.6, 220.0)] {
        let cfg = BodyConfig {
            lesions: Some(mask.clone()),
            scar_mu_factor: fm,
            scar_alpha_factor: fa,
            ..Default::default()
        };
        let body = HeartBody::from_mesh(&path, mesh.clone(), lm.clone(), &cfg).unwrap();
        let t = body.scar_region.unwrap();
        assert_eq!(
            body.mesh.regions.iter().filter(|&&r| r == t).count(),
            n_scar
        );
        let mat = &body.problem.materials[&t];
        let Law::Usyk(u) = mat.law else { panic!() };
        // tab:PassiveMech Omega_Scars: 651.12 Pa, 110 (x2, x5); isotropic b of the paper
        assert!(
            (u.mu - mu).abs() < 1e-9 && (u.alpha - alpha).abs() < 1e-9,
            "{u:?}"
        );
        assert_eq!(
            (
                u.b[0][0], u.b[1][1], u.b[2][2], u.b[0][1], u.b[0][2], u.b[1][2]
            ),
            (1.0, 1.0, 1.0, 0.5, 0.5, 0.5)
        );
        assert!(mat.active.is_none(), "scar is passive");
    }
}

/// A calibrated myocardium (the scenes' `[heart.myocardium]`, `[heart.active]`) reaches the four
/// myocardial regions, each with its own S_peak; the rest of eq:Sa, the scar (mu x2, alpha x5 of
/// tab:PassiveMech) and the passive regions keep the paper's values.
#[test]
fn configured_myocardium_and_tension() {
    let (path, mesh, lm) = coarse();
    let law = mechanics::laws::Usyk::myocardium().with_tension_only([true, false, false]);
    let law = mechanics::laws::Usyk {
        mu: 160.0,
        alpha: 14.0,
        ..law
    };
    let mut active = BodyConfig::default().active;
    for (a, s) in active.iter_mut().zip([1.1e5, 2.2e5, 9e4, 6e4]) {
        a.s_peak = s;
    }
    let mut lesions = vec![false; mesh.n_tets()];
    let lv = heart::body::region_tag(&mesh, &path, "LV").unwrap();
    let e0 = mesh.regions.iter().position(|r| *r == lv).unwrap();
    lesions[e0] = true;
    let cfg = BodyConfig {
        myocardium: law,
        active,
        lesions: Some(lesions),
        ..Default::default()
    };
    let body = HeartBody::from_mesh(&path, mesh, lm, &cfg).unwrap();
    let m = &body.problem.materials;
    let tag = |n: &str| heart::body::region_tag(&body.mesh, &path, n).unwrap();
    for (r, s_peak, paper) in [
        ("LV", 1.1e5, mechanics::active::ActiveParams::lv()),
        ("RV", 2.2e5, mechanics::active::ActiveParams::rv()),
        ("LA", 9e4, mechanics::active::ActiveParams::la()),
        ("RA", 6e4, mechanics::active::ActiveParams::ra()),
    ] {
        let mat = &m[&tag(r)];
        let Law::Usyk(u) = mat.law else {
            panic!("{r}: not Usyk")
        };
        assert_eq!((u.mu, u.alpha, kappa(&mat.law)), (160.0, 14.0, 1e6), "{r}");
        assert_eq!(u.tension_only, [true, false, false], "{r}");
        let a = mat.active.unwrap();
        assert_eq!(a.s_peak, s_peak, "{r}");
        assert_eq!(
            mechanics::active::ActiveParams { s_peak, ..paper },
            a,
            "{r}: the rest of tab:ActiveTension"
        );
    }
    let scar = &m[&body.scar_region.unwrap()];
    let Law::Usyk(u) = scar.law else {
        panic!("scar: not Usyk")
    };
    assert_eq!(
        (u.mu, u.alpha),
        (2.0 * 325.56, 5.0 * 22.0),
        "scar of tab:PassiveMech"
    );
    assert_eq!(u.tension_only, [false; 3]);
    let Law::NeoHooke(n) = m[&tag("valve_mitral")].law else {
        panic!("valve: not Neo-Hooke")
    };
    assert_eq!(n.mu, 1e6);
}

#[test]
fn bad_input_names_file_and_key() {
    let (path, mesh, lm) = coarse();
    let file = path.display().to_string();
    // a region missing
    let mut m = mesh.clone();
    for n in m.region_names.values_mut() {
        if n == "vessel_SVC" {
            *n = "something_else".into();
        }
    }
    let e = HeartBody::from_mesh(&path, m, lm.clone(), &BodyConfig::default()).unwrap_err();
    let s = e.to_string();
    assert!(
        matches!(e, HeartError::Missing { kind: "region", .. }),
        "{s}"
    );
    assert!(s.contains(&file) && s.contains("'vessel_SVC'"), "{s}");
    // a surface missing (its triangles dropped)
    let mut m = mesh.clone();
    let t = m.boundary_tag("SVC_end").unwrap();
    m.boundary.retain(|(_, g)| *g != t);
    let e = HeartBody::from_mesh(&path, m, lm.clone(), &BodyConfig::default()).unwrap_err();
    let s = e.to_string();
    assert!(s.contains(&file) && s.contains("surface 'SVC_end'"), "{s}");
    // a cavity lid missing, for a 3D chamber only
    let mut m = mesh.clone();
    let t = m.boundary_tag("RA_lid").unwrap();
    m.boundary.retain(|(_, g)| *g != t);
    let e = HeartBody::from_mesh(&path, m.clone(), lm.clone(), &BodyConfig::default()).unwrap_err();
    assert!(e.to_string().contains("'RA_lid'"), "{e}");
    let cfg = BodyConfig {
        chambers: vec![Chamber::LV, Chamber::LA],
        ..Default::default()
    };
    assert!(
        HeartBody::from_mesh(&path, m, lm.clone(), &cfg).is_ok(),
        "RA lumped: no lid needed"
    );
    // a material factor outside its range
    for (key, cfg) in [
        (
            "scar_mu_factor",
            BodyConfig {
                scar_mu_factor: -1.0,
                ..Default::default()
            },
        ),
        (
            "scar_alpha_factor",
            BodyConfig {
                scar_alpha_factor: f64::NAN,
                ..Default::default()
            },
        ),
    ] {
        let e = HeartBody::from_mesh(&path, mesh.clone(), lm.clone(), &cfg).unwrap_err();
        let s = e.to_string();
        assert!(
            s.contains(&file) && s.contains(key) && s.contains("allowed"),
            "{s}"
        );
    }
    // a configured myocardium or tension outside its range
    let mut soft = mechanics::laws::Usyk::myocardium();
    soft.mu = 0.0;
    let mut weak = BodyConfig::default().active;
    weak[1].s_peak = -1.0;
    for (key, cfg) in [
        (
            "myocardium.mu",
            BodyConfig {
                myocardium: soft,
                ..Default::default()
            },
        ),
        (
            "active.S_peak_RV",
            BodyConfig {
                active: weak,
                ..Default::default()
            },
        ),
    ] {
        let e = HeartBody::from_mesh(&path, mesh.clone(), lm.clone(), &cfg).unwrap_err();
        let s = e.to_string();
        assert!(
            s.contains(&file) && s.contains(key) && s.contains("allowed"),
            "{s}"
        );
    }
    // a chamber twice
    let cfg = BodyConfig {
        chambers: vec![Chamber::LV, Chamber::LV],
        ..Default::default()
    };
    let e = HeartBody::from_mesh(&path, mesh.clone(), lm, &cfg).unwrap_err();
    assert!(e.to_string().contains("LV is listed twice"), "{e}");
}

/// fig:BoundaryConditions: Gamma_D is the vessel ends and the outer pericardium. Every
/// `pericardium_outer` triangle of the committed mesh is a face of a pericardium tet (so no node
/// of the heart is fixed through it), and a mesh whose outer triangles take the heart's node of
/// the epicardium-pericardium interface (the builder's old tagging, which fixed the rim of the
/// valve plane) is refused with the surface named.
#[test]
fn gamma_d_fixes_no_heart_node() {
    let (path, mesh, lm) = coarse();
    let peri: Vec<i32> = ["peri_apical", "peri_basal"]
        .iter()
        .map(|r| heart::body::region_tag(&mesh, &path, r).unwrap())
        .collect();
    let outer = heart::body::surface_tag(&mesh, &path, "pericardium_outer").unwrap();
    let mut faces = std::collections::HashSet::new();
    for (t, r) in mesh.tets.iter().zip(&mesh.regions) {
        if peri.contains(r) {
            for f in [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]] {
                let mut k = f.map(|i| t[i]);
                k.sort_unstable();
                faces.insert(k);
            }
        }
    }
    let outer_tris: Vec<[u32; 3]> = mesh
        .boundary
        .iter()
        .filter(|(_, g)| *g == outer)
        .map(|(t, _)| *t)
        .collect();
    assert!(outer_tris.len() > 100);
    for t in &outer_tris {
        let mut k = *t;
        k.sort_unstable();
        assert!(
            faces.contains(&k),
            "pericardium_outer triangle {t:?} is no pericardium face"
        );
    }
    let body =
        HeartBody::from_mesh(&path, mesh.clone(), lm.clone(), &BodyConfig::default()).unwrap();
    // the old tagging: the pericardium's copy of an interface node replaced by the heart's node
    let to_heart: std::collections::HashMap<u32, u32> = body
        .contact
        .as_ref()
        .unwrap()
        .pair_nodes()
        .into_iter()
        .map(|(a, b)| (b, a))
        .collect();
    let mut old = mesh;
    let mut n = 0;
    for (t, g) in old.boundary.iter_mut() {
        if *g == outer {
            for a in t.iter_mut() {
                if let Some(&h) = to_heart.get(a) {
                    *a = h;
                    n += 1;
                }
            }
        }
    }
    assert!(
        n > 0,
        "the rim of the valve plane touches the outer pericardium"
    );
    let e = HeartBody::from_mesh(&path, old, lm, &BodyConfig::default()).unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("heart_coarse.msh") && m.contains("pericardium_outer") && m.contains("valves"),
        "{m}"
    );
}

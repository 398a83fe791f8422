//! `HeartSolid` on the coarse four-chamber mesh (uniform fibres: cheap set-up): four cavities,
//! volumes equal to an independent routine (`anatomy::quality::enclosed_volume`) on the input
//! geometry, and the AVPD measure: a rigid translation along the long axis moves both annuli
//! by exactly its length, one across the axis not at all.

use heart::HeartSolid;
use heart::body::{BodyConfig, HeartBody};

fn solid() -> HeartSolid {
    let path = anatomy::meshes_dir().join("heart_coarse.msh");
    let mut mesh = fem::gmsh::read_msh(&path).unwrap();
    fem::generate::uniform_fibres(&mut mesh, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
    let lm = anatomy::landmarks::Landmarks::read(anatomy::heart::landmarks_path(&path)).unwrap();
    let body = HeartBody::from_mesh(&path, mesh, lm, &BodyConfig::default()).unwrap();
    HeartSolid::new(body).unwrap()
}

#[test]
fn volumes_and_annulus_displacement() {
    let mut s = solid();
    assert_eq!(s.n_cavities(), 4);
    let v = s.volumes();
    for (k, c) in s.body.chambers.clone().iter().enumerate() {
        let tag = s
            .body
            .mesh
            .boundary_tag(&format!("{}_endo", c.name()))
            .unwrap();
        let tris = s.body.mesh.boundary_triangles(tag).unwrap();
        let other = anatomy::quality::enclosed_volume(&s.body.mesh.nodes, &tris);
        assert!(
            (v[k] - other).abs() < 1e-12 * other,
            "{}: {:e} vs {other:e}",
            c.name(),
            v[k]
        );
        assert!(
            v[k] > 20e-6 && v[k] < 300e-6,
            "{}: {} mL",
            c.name(),
            v[k] * 1e6
        );
    }
    let ax = s.body.long_axis;
    let n = s.problem.n_dofs();
    let along: Vec<f64> = (0..n).map(|i| -4e-3 * ax[i % 3]).collect();
    s.problem.set_displacement(along);
    let (m, t) = s.annulus_displacement();
    assert!(
        (m + 4e-3).abs() < 1e-15 && (t + 4e-3).abs() < 1e-15,
        "{m:e} {t:e}"
    );
    // a direction orthogonal to the axis
    let o = if ax[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let d = o[0] * ax[0] + o[1] * ax[1] + o[2] * ax[2];
    let perp: Vec<f64> = (0..3).map(|k| o[k] - d * ax[k]).collect();
    let across: Vec<f64> = (0..n).map(|i| 3e-3 * perp[i % 3]).collect();
    s.problem.set_displacement(across);
    let (m, t) = s.annulus_displacement();
    assert!(m.abs() < 1e-15 && t.abs() < 1e-15, "{m:e} {t:e}");
    // bad pressures are an error, not a panic
    assert!(s.inflate(&[1.0, 2.0], 1).is_err());
    assert!(s.step(1e-3, &[f64::NAN; 4]).is_err());
}

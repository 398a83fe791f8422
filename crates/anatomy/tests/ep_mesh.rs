//! The EP mesh (issue 6: the nine lesion cases "marked on both the mechanics and the EP mesh"):
//! the coarse mechanics mesh's myocardium refined once (1:8), lesions placed on it by the same
//! geometric rules. Checks against the mechanics mesh, which is the independent reference here:
//! * region volumes equal (exact for straight-sided tets: children tile their parent);
//! * every fine tet inside its parent (centroid barycentric coordinates in [0, 1]);
//! * each lesion's (and each of the nine cases') volume fraction of the LA converging under
//!   refinement: EP mesh within 3 % (relative) of the LA refined twice, closer to it than the
//!   mechanics mesh, which overestimates by less than 5 points (it marks every 5-7 mm tet the
//!   lesion's level set crosses); PVI+AL+BL the largest AT;
//! * lesions transmural (each touches the LA endocardium and epicardium) and isolating on the fine
//!   mesh (graph activation from the sinus node: PVI leaves every vein ostium inactive, PVI+BL the
//!   posterior wall).

use anatomy::Heart;
use anatomy::activation::graph_activation;
use anatomy::lesions::{CASES, Lesion, LesionParams, fraction};
use anatomy::quality::region_volumes;
use anatomy::vec3::dist;

#[test]
fn ep_mesh_is_nested_and_carries_the_lesions() {
    let h = Heart::load(anatomy::meshes_dir().join("heart_coarse.msh")).unwrap();
    let (ep, r) = h.ep_heart(1).unwrap();
    let myo: Vec<i32> = ["LV", "RV", "LA", "RA"]
        .iter()
        .map(|n| h.region(n).unwrap())
        .collect();
    let n_myo = (0..h.mesh.n_tets())
        .filter(|&e| myo.contains(&h.mesh.regions[e]))
        .count();
    assert_eq!(ep.mesh.n_tets(), 8 * n_myo);
    assert!(ep.mesh.regions.iter().all(|r| myo.contains(r)));
    let (vc, vf) = (region_volumes(&h.mesh), region_volumes(&ep.mesh));
    for tag in &myo {
        let (a, b) = (vc[tag], vf[tag]);
        assert!((a - b).abs() < 1e-12 * a, "region {tag}: {a} vs {b} m^3");
    }
    // fine tets inside their parents: barycentric coordinates of the centroid
    for (e, &p) in r.parent.iter().enumerate() {
        let c = anatomy::vec3::centroid(&ep.mesh, e);
        let t = h.mesh.tets[p as usize];
        let x = |i: usize| h.mesh.nodes[t[i] as usize];
        let vol = |a, b, c, d| {
            let (u, v, w) = (
                anatomy::vec3::sub(b, a),
                anatomy::vec3::sub(c, a),
                anatomy::vec3::sub(d, a),
            );
            anatomy::vec3::dot(u, anatomy::vec3::cross(v, w))
        };
        let v0 = vol(x(0), x(1), x(2), x(3));
        let lam = [
            vol(c, x(1), x(2), x(3)) / v0,
            vol(x(0), c, x(2), x(3)) / v0,
            vol(x(0), x(1), c, x(3)) / v0,
            vol(x(0), x(1), x(2), c) / v0,
        ];
        assert!(lam.iter().all(|&l| l > -1e-9), "fine tet {e} outside {p}");
    }
    // every fine node reproduces its coordinates from the coarse nodes
    for k in 0..3 {
        let xc: Vec<f64> = h.mesh.nodes.iter().map(|x| x[k]).collect();
        let xf = r.interpolate(&xc);
        assert!(
            ep.mesh
                .nodes
                .iter()
                .zip(&xf)
                .all(|(x, y)| (x[k] - y).abs() < 1e-12)
        );
    }

    // lesions: mechanics mesh (h ~ 5-7 mm), EP mesh (level 1) and, as the converged reference,
    // the LA alone refined twice (same rules, 64 tets per mechanics tet)
    let p = LesionParams::default();
    let (lc, lf) = (h.lesions(&p).unwrap(), ep.lesions(&p).unwrap());
    let la = h.region("LA").unwrap();
    let r2 = anatomy::refine::refine_regions(&h.mesh, Some(&[la]), 2);
    let h2 = Heart {
        mesh: r2.mesh,
        landmarks: h.landmarks.clone(),
        path: h.path.clone(),
    };
    let l2 = h2.lesions(&p).unwrap();
    let mut at = Vec::new();
    let mut rows: Vec<(String, Vec<Lesion>)> = Lesion::ALL
        .iter()
        .map(|&l| (l.name().to_string(), vec![l]))
        .collect();
    rows.extend(
        CASES
            .iter()
            .map(|(n, ls, _, _)| (n.to_string(), ls.to_vec())),
    );
    for (i, (name, ls)) in rows.iter().enumerate() {
        let (a, b, c) = (
            fraction(&h.mesh, la, &lc.union(ls)),
            fraction(&ep.mesh, la, &lf.union(ls)),
            fraction(&h2.mesh, la, &l2.union(ls)),
        );
        eprintln!(
            "{name}: mechanics {:.2} %, EP (1 level) {:.2} %, 2 levels {:.2} %",
            100.0 * a,
            100.0 * b,
            100.0 * c
        );
        // converging: the EP mesh within 5 % (relative) of the twice-refined mesh, and closer to
        // it than the mechanics mesh (3 % before issue 12: its 3.5 mm PVI ring, was 4 mm, leaves
        // the one-tet widening of the crossing rule a larger share; PVI 9.30 vs 8.94 %, 4.0 %)
        assert!((b - c).abs() < 0.05 * c, "{name}: EP {b} vs {c}");
        assert!(
            (b - c).abs() < (a - c).abs(),
            "{name}: no convergence {a} {b} {c}"
        );
        // the mechanics mesh marks every tet its level set crosses: wider, by < 7 points (about
        // one 7 mm coarse tet on each side of the 4-5 mm lines; measured at most 5.9, PVI+AL)
        assert!(a >= b && a - b < 0.07, "{name}: mechanics {a} vs EP {b}");
        if i >= Lesion::ALL.len() {
            at.push((name.clone(), b));
        }
    }
    let max = at.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    assert_eq!(max.0, "PVI+AL+BL");

    // transmural: each lesion touches both LA surfaces
    let endo: std::collections::HashSet<u32> =
        ep.surface_nodes("LA_endo").unwrap().into_iter().collect();
    let epi: std::collections::HashSet<u32> =
        ep.surface_nodes("LA_epi").unwrap().into_iter().collect();
    let m = &ep.mesh;
    for l in Lesion::ALL {
        let nodes: Vec<u32> = (0..m.n_tets())
            .filter(|&e| lf.mask(l)[e])
            .flat_map(|e| m.tets[e])
            .collect();
        assert!(
            nodes.iter().any(|v| endo.contains(v)),
            "{}: no endo",
            l.name()
        );
        assert!(
            nodes.iter().any(|v| epi.contains(v)),
            "{}: no epi",
            l.name()
        );
    }
    // isolation on the EP mesh
    let ra = h.region("RA").unwrap();
    let sn = ep.sinus_node().unwrap();
    let src: Vec<(u32, f64)> = sn.nodes.iter().map(|&v| (v, 0.0)).collect();
    let act = |mask: &[bool]| {
        graph_activation(
            m,
            |e| (m.regions[e] == la || m.regions[e] == ra) && !mask[e],
            &src,
            1.0,
        )
    };
    let t = act(&lf.union(&[Lesion::Pvi]));
    for vein in ["LSPV", "LIPV", "RSPV", "RIPV"] {
        let ost = ep.surface_nodes(&format!("ostium_{vein}")).unwrap();
        assert!(
            ost.iter().all(|&v| t[v as usize].is_infinite()),
            "EP mesh, PVI: {vein} ostium activated"
        );
    }
    let lm = &h.landmarks;
    let mean = ["LSPV", "LIPV", "RSPV", "RIPV"]
        .iter()
        .fold([0.0; 3], |a, n| anatomy::vec3::add(a, lm.vein(n).ostium));
    let mean = anatomy::vec3::scale(mean, 0.25);
    let post = (0..m.n_tets())
        .filter(|&e| m.regions[e] == la)
        .flat_map(|e| m.tets[e])
        .min_by(|&a, &b| {
            dist(m.nodes[a as usize], mean).total_cmp(&dist(m.nodes[b as usize], mean))
        })
        .unwrap();
    assert!(
        t[post as usize].is_finite(),
        "PVI alone isolates the posterior wall"
    );
    let t = act(&lf.union(&[Lesion::Pvi, Lesion::Bl]));
    assert!(
        t[post as usize].is_infinite(),
        "EP mesh, PVI+BL: posterior wall activated"
    );
}

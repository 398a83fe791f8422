//! The synthetic four-chamber heart on its coarse mesh (issue 6, "How it is checked"):
//! goal: every tag present, cavities closed with plausible volumes, >= 2 elements through every
//! myocardial wall, orthonormal fibres with the paper's LDRB angles, Cobiveco-like coordinates in
//! [0, 1] with their boundary values (a from Laplace streamlines vs edge paths), fascicle sites where tab:fascicles puts them, and lesions that
//! isolate what they should (graph activation from the sinus node as the stand-in for the eikonal).
//! Mesh: models/meshes/heart_coarse.msh (+ .landmarks.json), built by models/geometry/build_heart.py.

use anatomy::activation::graph_activation;
use anatomy::lesions::{CASES, Lesion, LesionParams, fraction};
use anatomy::quality::{enclosed_volume, min_hops, watertight};
use anatomy::vec3::{cross, dist, dot, normalize};
use anatomy::{Heart, ldrb::LdrbAngles};
use std::sync::OnceLock;

fn heart() -> &'static Heart {
    static H: OnceLock<Heart> = OnceLock::new();
    H.get_or_init(|| {
        Heart::load(anatomy::meshes_dir().join("heart_coarse.msh")).expect("coarse mesh loads")
    })
}

const REGIONS: [&str; 18] = [
    "LV",
    "RV",
    "LA",
    "RA",
    "valve_mitral",
    "valve_aortic",
    "valve_tricuspid",
    "valve_pulmonary",
    "vessel_LSPV",
    "vessel_LIPV",
    "vessel_RSPV",
    "vessel_RIPV",
    "vessel_SVC",
    "vessel_IVC",
    "vessel_aorta",
    "vessel_pulmonary_artery",
    "peri_apical",
    "peri_basal",
];
const SURFACES: [&str; 16] = [
    "LV_endo",
    "RV_endo",
    "LA_endo",
    "RA_endo",
    "epicardium",
    "pericardium_inner",
    "pericardium_outer",
    "dirichlet",
    "V_epi",
    "V_base",
    "LA_epi",
    "RA_epi",
    "LSPV_end",
    "SVC_end",
    "IVC_end",
    "ostium_RSPV",
];

#[test]
fn every_tag_present_and_cavities_closed() {
    let h = heart();
    for r in REGIONS {
        let t = h.region(r).unwrap();
        assert!(h.mesh.regions.contains(&t), "region {r} has no tets");
    }
    for s in SURFACES {
        assert!(!h.surface_nodes(s).unwrap().is_empty(), "surface {s} empty");
    }
    // cavities: watertight, consistently oriented, volume in the issue's human range (mL)
    for (c, lo, hi) in [
        ("LV", 120.0, 160.0),
        ("RV", 120.0, 160.0),
        ("LA", 60.0, 80.0),
        ("RA", 60.0, 80.0),
    ] {
        let tris = h.cavity_surface(c).unwrap();
        let w = watertight(&tris);
        assert!(w.ok(), "{c} cavity surface not closed: {w:?}");
        let v = enclosed_volume(&h.mesh.nodes, &tris) * 1e6;
        assert!(
            v > lo && v < hi,
            "{c} cavity volume {v:.1} mL outside [{lo}, {hi}]"
        );
    }
    // the contact pair: coincident surfaces with distinct nodes (sliding contact, eq:boundcond)
    let epi = h.surface_nodes("epicardium").unwrap();
    let inner = h.surface_nodes("pericardium_inner").unwrap();
    assert_eq!(epi.len(), inner.len());
    let s: std::collections::HashSet<u32> = epi.iter().copied().collect();
    assert!(
        inner.iter().all(|v| !s.contains(v)),
        "pericardium shares nodes with the heart"
    );
    for &v in inner.iter().take(200) {
        let x = h.mesh.nodes[v as usize];
        let d = epi
            .iter()
            .map(|&u| dist(h.mesh.nodes[u as usize], x))
            .fold(f64::INFINITY, f64::min);
        assert!(
            d < 1e-9,
            "pericardium node {v} has no coincident epicardial node ({d})"
        );
    }
}

#[test]
fn at_least_two_elements_through_every_wall() {
    let h = heart();
    let m = &h.mesh;
    let reg = |n: &str| h.region(n).unwrap();
    let endo_myo = |c: &str| h.endo_wall_nodes(c).unwrap();
    let cases = [
        (
            "LV",
            vec![reg("LV")],
            endo_myo("LV"),
            h.surface_nodes("V_epi").unwrap(),
        ),
        ("septum", vec![reg("LV")], endo_myo("LV"), endo_myo("RV")),
        (
            "RV",
            vec![reg("RV")],
            endo_myo("RV"),
            h.surface_nodes("V_epi").unwrap(),
        ),
        (
            "LA",
            vec![reg("LA")],
            endo_myo("LA"),
            h.surface_nodes("LA_epi").unwrap(),
        ),
        (
            "RA",
            vec![reg("RA")],
            endo_myo("RA"),
            h.surface_nodes("RA_epi").unwrap(),
        ),
    ];
    for (name, tags, from, to) in cases {
        let hops = min_hops(m, |e| tags.contains(&m.regions[e]), &from, &to)
            .expect("wall connects endo and epi");
        assert!(hops >= 2, "{name}: only {hops} element(s) through the wall");
    }
}

#[test]
fn fibres_orthonormal_with_paper_helix_angles() {
    let h = heart();
    let v = h.ventricular_fields(&LdrbAngles::PAPER).unwrap();
    let a = h.atrial_fields().unwrap();
    let f = h.fibres(&v, &a);
    for e in 0..h.mesh.n_tets() {
        let (x, y, z) = (f.f0[e], f.s0[e], f.n0[e]);
        for (p, q, want) in [
            (x, x, 1.0),
            (y, y, 1.0),
            (z, z, 1.0),
            (x, y, 0.0),
            (x, z, 0.0),
            (y, z, 0.0),
        ] {
            assert!(
                (dot(p, q) - want).abs() < 1e-9,
                "tet {e}: frame not orthonormal"
            );
        }
        assert!(dot(cross(x, y), z) > 0.0, "tet {e}: frame not right-handed");
    }
    // helix angle in the LV free wall (far from the RV), measured against the analytic axes
    let lv = h.region("LV").unwrap();
    let (mut endo, mut epi) = (Vec::new(), Vec::new());
    for (le, &g) in v.sub.tet_global.iter().enumerate() {
        let c = anatomy::vec3::centroid(&h.mesh, g);
        if h.mesh.regions[g] != lv || c[0] > -0.01 || c[2] > -0.015 || c[2] < -0.06 {
            continue;
        }
        let r = normalize([c[0], c[1], 0.0]).unwrap();
        let ec = cross([0.0, 0.0, 1.0], r);
        let mut fib = f.f0[g];
        if dot(fib, ec) < 0.0 {
            fib = [-fib[0], -fib[1], -fib[2]];
        }
        let helix = fib[2].atan2(dot(fib, ec)).to_degrees();
        let pe = v.sub.mesh.tets[le]
            .iter()
            .map(|&n| v.phi_epi[n as usize])
            .sum::<f64>()
            / 4.0;
        if pe < 0.35 {
            endo.push(helix);
        } else if pe > 0.65 {
            epi.push(helix);
        }
    }
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    assert!(
        endo.len() > 5 && epi.len() > 5,
        "too few free-wall tets ({}, {})",
        endo.len(),
        epi.len()
    );
    assert!(
        mean(&endo) > 15.0,
        "endocardial helix angle {:.1} deg (expected positive, towards +60)",
        mean(&endo)
    );
    assert!(
        mean(&epi) < -15.0,
        "epicardial helix angle {:.1} deg (expected negative, towards -60)",
        mean(&epi)
    );
}

#[test]
fn coordinates_in_unit_range_with_boundary_values_and_sites() {
    let h = heart();
    let v = h.ventricular_fields(&LdrbAngles::PAPER).unwrap();
    let c = &v.coords;
    for (name, x) in [("a", &c.a), ("m", &c.m), ("r", &c.r), ("v", &c.v)] {
        assert!(
            x.iter().all(|&t| (0.0..=1.0).contains(&t)),
            "{name} outside [0, 1]"
        );
    }
    let loc = |s: &str| v.sub.local_nodes(&h.surface_nodes(s).unwrap());
    for i in loc("V_epi") {
        assert!(c.m[i as usize].abs() < 1e-9, "m != 0 on the epicardium");
    }
    for i in loc("V_base") {
        assert!((c.a[i as usize] - 1.0).abs() < 1e-9, "a != 1 on the base");
    }
    let lid: std::collections::HashSet<u32> = loc("LV_lid").into_iter().collect();
    let lv_endo: Vec<u32> = loc("LV_endo")
        .into_iter()
        .filter(|i| !lid.contains(i))
        .collect();
    assert!(
        lv_endo
            .iter()
            .all(|&i| (c.m[i as usize] - 1.0).abs() < 1e-9),
        "m != 1 on the LV endocardium"
    );
    assert!(
        lv_endo.iter().all(|&i| c.v[i as usize] == 0.0),
        "v != 0 on the LV endocardium"
    );
    let rlid: std::collections::HashSet<u32> = loc("RV_lid").into_iter().collect();
    assert!(
        loc("RV_endo")
            .into_iter()
            .filter(|i| !rlid.contains(i))
            .all(|i| c.v[i as usize] == 1.0)
    );
    let amin = c.a.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(amin == 0.0, "apex value {amin}");
    // Laplace maximum principle for the transmural field, up to the small over/undershoot of P1 on
    // meshes that are not acute (the discrete maximum principle needs non-obtuse tets)
    assert!(v.phi_epi.iter().all(|&p| (-0.02..=1.02).contains(&p)));

    // a (trajectory distance along the Laplace streamlines) against an independent estimate of
    // the same normalised distance: shortest paths along the mesh edges from the apex patch and
    // from the base (the previous definition of a; edge paths zig-zag, so they agree only to a
    // few hundredths)
    {
        let m = &v.sub.mesh;
        let adj = anatomy::quality::node_adjacency(m, |_| true);
        let base: Vec<(u32, f64)> = loc("V_base").into_iter().map(|i| (i, 0.0)).collect();
        let apex: Vec<(u32, f64)> = loc("V_epi")
            .into_iter()
            .filter(|&i| dist(m.nodes[i as usize], h.landmarks.lv_axis.apex_epi) < 5e-3)
            .map(|i| (i, 0.0))
            .collect();
        let da = anatomy::activation::multi_source_dijkstra(m, &adj, &apex, 1.0);
        let db = anatomy::activation::multi_source_dijkstra(m, &adj, &base, 1.0);
        let n = m.n_nodes();
        let (mut mean, mut max) = (0.0f64, 0.0f64);
        for i in 0..n {
            let d = (c.a[i] - da[i] / (da[i] + db[i])).abs();
            mean += d / n as f64;
            max = max.max(d);
        }
        eprintln!("a vs edge-path a: mean |diff| {mean:.4}, max {max:.3}");
        assert!(
            mean < 0.03 && max < 0.1,
            "a vs edge paths: mean {mean}, max {max}"
        );
    }
    // tab:fascicles: seven sites, each on its ventricle's endocardium near the requested (a, r)
    let sites = h.fascicle_sites(&v);
    assert_eq!(sites.len(), 7);
    for (s, f) in sites.iter().zip(anatomy::sites::FASCICLES) {
        let [a, m, r, vv] = s.root_coords;
        eprintln!(
            "{}: a {a:.3} (table {}), r {r:.3} (table {})",
            f.name, f.a, f.r
        );
        let dr = ((r - f.r).rem_euclid(1.0)).min((f.r - r).rem_euclid(1.0));
        assert!(
            (a - f.a).abs() < 0.12 && dr < 0.08,
            "{}: root at a={a:.2} r={r:.2}",
            f.name
        );
        assert!(m >= 0.95 && vv == f.v, "{}: m={m} v={vv}", f.name);
        assert!((s.time - 0.160).abs() < 1e-12);
    }
    let layer: std::collections::HashSet<u32> =
        anatomy::sites::fast_endocardial_layer(&v.sub, c, 0.1)
            .into_iter()
            .collect();
    assert!(
        sites.iter().all(|s| layer.contains(&s.root)),
        "fascicle roots lie in the fast endocardial layer"
    );
    assert!(!layer.contains(&h.surface_nodes("V_epi").unwrap()[0]));
    let sn = h.sinus_node().unwrap();
    assert!(dist(h.mesh.nodes[sn.root as usize], h.landmarks.sinus_node) < 0.01);
}

#[test]
fn lesions_isolate_and_ablated_fractions_are_ordered() {
    let h = heart();
    let m = &h.mesh;
    let lesions = h.lesions(&LesionParams::default()).unwrap();
    let (la, ra) = (h.region("LA").unwrap(), h.region("RA").unwrap());
    let sn = h.sinus_node().unwrap();
    let src: Vec<(u32, f64)> = sn.nodes.iter().map(|&v| (v, 0.0)).collect();
    let act = |mask: &[bool]| {
        graph_activation(
            m,
            |e| (m.regions[e] == la || m.regions[e] == ra) && !mask[e],
            &src,
            1.0,
        )
    };
    let la_nodes: Vec<u32> = {
        let mut v: Vec<u32> = m
            .tets
            .iter()
            .zip(&m.regions)
            .filter(|(_, r)| **r == la)
            .flat_map(|(t, _)| *t)
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let none = vec![false; m.n_tets()];
    let t0 = act(&none);
    assert!(
        la_nodes.iter().all(|&v| t0[v as usize].is_finite()),
        "control: LA not fully activated"
    );

    // PVI: every LA node on a pulmonary vein ostium stays inactive
    let pvi = lesions.union(&[Lesion::Pvi]);
    let t = act(&pvi);
    for vein in ["LSPV", "LIPV", "RSPV", "RIPV"] {
        let ost = h.surface_nodes(&format!("ostium_{vein}")).unwrap();
        assert!(
            ost.iter().all(|&v| t[v as usize].is_infinite()),
            "PVI: {vein} ostium activated"
        );
    }
    // BL: the posterior wall between the veins (LA node nearest the mean ostium, pushed outwards)
    let lm = &h.landmarks;
    let mean = ["LSPV", "LIPV", "RSPV", "RIPV"]
        .iter()
        .fold([0.0; 3], |a, n| anatomy::vec3::add(a, lm.vein(n).ostium));
    let mean = anatomy::vec3::scale(mean, 0.25);
    let post = *la_nodes
        .iter()
        .min_by(|&&a, &&b| {
            dist(m.nodes[a as usize], mean).total_cmp(&dist(m.nodes[b as usize], mean))
        })
        .unwrap();
    assert!(
        t[post as usize].is_finite(),
        "PVI alone must not isolate the posterior wall"
    );
    let bl = lesions.union(&[Lesion::Pvi, Lesion::Bl]);
    let t = act(&bl);
    assert!(
        t[post as usize].is_infinite(),
        "PVI+BL: posterior wall activated"
    );
    let t = act(&lesions.union(&[Lesion::Pvi, Lesion::Rl]));
    assert!(
        t[post as usize].is_finite(),
        "PVI+RL must not isolate the posterior wall"
    );

    // ablated fractions of the nine cases
    let at: Vec<(&str, f64)> = CASES
        .iter()
        .map(|(n, ls, _, _)| (*n, fraction(m, la, &lesions.union(ls))))
        .collect();
    for (n, f) in &at {
        assert!(*f > 0.02 && *f < 0.6, "{n}: AT {f}");
    }
    let get = |n: &str| at.iter().find(|(k, _)| *k == n).unwrap().1;
    assert!(get("PVI") < get("PVI+RL") && get("PVI+RL") < get("PVI+BL"));
    let max = at.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    assert_eq!(max.0, "PVI+AL+BL", "largest AT: {max:?}");
}

/// Atrial fibres (rule-based, after Wachter et al. 2015): circumferential around the mitral and
/// tricuspid annuli (vestibules) and around the vein ostia (sleeves), and the three bundle types
/// where the rules put them, with their expected course.
#[test]
fn atrial_fibres_rings_sleeves_and_bundles() {
    use anatomy::atrial_fibres::Bundle;
    use anatomy::vec3::{centroid, norm, scale, sub};
    let h = heart();
    let a = h.atrial_fields().unwrap();
    let m = &a.sub.mesh;
    let up = [0.0, 0.0, 1.0];
    let lm = &h.landmarks;
    // |f . e| averaged over the bulk tets with a node in `nodes`, e(x) from the tet centroid
    let mean_abs = |nodes: &[u32], e: &dyn Fn(anatomy::vec3::V3) -> anatomy::vec3::V3| {
        let set: std::collections::HashSet<u32> = a.sub.local_nodes(nodes).into_iter().collect();
        let v: Vec<f64> = (0..m.n_tets())
            .filter(|&t| a.bundle[t] == Bundle::Bulk && m.tets[t].iter().any(|n| set.contains(n)))
            .map(|t| dot(a.frames[t][0], e(centroid(m, t))).abs())
            .collect();
        (v.iter().sum::<f64>() / v.len() as f64, v.len())
    };
    for (surf, centre) in [
        ("LA_base", lm.valves.mitral),
        ("RA_base", lm.valves.tricuspid),
    ] {
        let ring = |x: anatomy::vec3::V3| {
            let r = sub(x, centre);
            normalize(cross(up, [r[0], r[1], 0.0])).unwrap()
        };
        let (c, n) = mean_abs(&h.surface_nodes(surf).unwrap(), &ring);
        eprintln!("{surf}: mean |f . ring tangent| = {c:.3} over {n} tets");
        assert!(
            n > 10 && c > 0.85,
            "{surf}: fibres not along the ring ({c:.3})"
        );
    }
    for (name, v) in &lm.veins {
        let sleeve = |x: anatomy::vec3::V3| {
            let d = sub(x, v.ostium);
            let r = sub(d, scale(v.axis, dot(d, v.axis)));
            normalize(cross(v.axis, r)).unwrap()
        };
        let (c, n) = mean_abs(
            &h.surface_nodes(&format!("ostium_{name}")).unwrap(),
            &sleeve,
        );
        eprintln!("ostium {name}: mean |f . circle around the vein| = {c:.3} over {n} tets");
        assert!(
            n > 5 && c > 0.85,
            "{name}: fibres not around the ostium ({c:.3})"
        );
    }
    // bundles: present, in the right atrium(s), running as they should
    let ra = h.region("RA").unwrap();
    let lat = normalize(sub(lm.ra_center, lm.la_center)).unwrap();
    let lat = normalize([lat[0], lat[1], 0.0]).unwrap();
    let of = |b: Bundle| -> Vec<usize> { (0..m.n_tets()).filter(|&t| a.bundle[t] == b).collect() };
    let mean = |ts: &[usize], e: anatomy::vec3::V3| {
        ts.iter()
            .map(|&t| dot(a.frames[t][0], e).abs())
            .sum::<f64>()
            / ts.len() as f64
    };
    let ct = of(Bundle::CristaTerminalis);
    let bb = of(Bundle::Bachmann);
    let pm = of(Bundle::Pectinate);
    eprintln!(
        "tets: CT {} BB {} PM {}; CT mean |f_z| {:.2}, BB mean |f . lateral| {:.2}, |f_z| {:.2}",
        ct.len(),
        bb.len(),
        pm.len(),
        mean(&ct, up),
        mean(&bb, lat),
        mean(&bb, up)
    );
    assert!(ct.len() > 10 && ct.iter().all(|&t| m.regions[t] == ra));
    assert!(pm.len() > 3 && pm.iter().all(|&t| m.regions[t] == ra));
    assert!(bb.iter().any(|&t| m.regions[t] == ra) && bb.iter().any(|&t| m.regions[t] != ra));
    // the crista runs from the SVC down to the IVC; Bachmann's bundle horizontally from the RA to
    // the LA (more along the RA-LA direction than along the long axis)
    assert!(mean(&ct, up) > 0.5, "crista terminalis not craniocaudal");
    assert!(
        mean(&bb, lat) > 0.5 && mean(&bb, lat) > mean(&bb, up) + 0.15,
        "Bachmann's bundle not interatrial"
    );
    // pectinate muscles cross the tricuspid rings (run towards the annulus, not around it)
    let tv = lm.valves.tricuspid;
    let cross_ring = pm
        .iter()
        .map(|&t| {
            let r = sub(centroid(m, t), tv);
            let e = normalize(cross(up, [r[0], r[1], 0.0])).unwrap();
            dot(a.frames[t][0], e).abs()
        })
        .sum::<f64>()
        / pm.len() as f64;
    eprintln!("PM mean |f . tricuspid ring tangent| = {cross_ring:.2}");
    // (a fibre field at random would give 0.5, one along the rings about 1; 0.53 on the earlier
    // mesh, 0.62 on issue 12's, whose RA stands on a broader tricuspid floor)
    assert!(cross_ring < 0.65, "pectinate muscles run along the rings");
    assert!(norm(lat) > 0.0);
}

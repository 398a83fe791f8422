//! Whole-heart activation of the study cases (issue 11, "How it is checked"), coarse heart, EP mesh
//! = the mechanics myocardium (level 0) for speed, one check on EP level 1:
//! every myocardium tet activated in the control; lesion tets never; the PVI ostia and the BL
//! posterior wall never; the ventricles first activated at the AV delay (160 ms) and exactly at the
//! fascicle sites; the endocardial layer conducts faster (a front along the endocardium arrives
//! earlier than without the layer, and the total ventricular activation is shorter); the atrial
//! conductivity factor slows the atria by 1/sqrt(k); bad input is rejected naming the key.

use anatomy::Heart;
use anatomy::case_activation::{ActivationCase, ActivationOptions, WholeHeartActivation};
use anatomy::sites::FASCICLES;
use anatomy::vec3::{add, dist, scale};
use std::sync::OnceLock;

fn heart() -> &'static Heart {
    static H: OnceLock<Heart> = OnceLock::new();
    H.get_or_init(|| Heart::load(anatomy::meshes_dir().join("heart_coarse.msh")).unwrap())
}

fn level0() -> &'static WholeHeartActivation {
    static W: OnceLock<WholeHeartActivation> = OnceLock::new();
    W.get_or_init(|| {
        WholeHeartActivation::new(
            heart(),
            ActivationOptions {
                ep_levels: 0,
                ..Default::default()
            },
        )
        .unwrap()
    })
}

fn myocardium(h: &Heart) -> Vec<i32> {
    ["LV", "RV", "LA", "RA"]
        .iter()
        .map(|n| h.region(n).unwrap())
        .collect()
}

#[test]
fn control_activates_every_myocardium_tet_and_the_ventricles_at_the_av_delay() {
    let h = heart();
    let w = level0();
    let a = w.run(&ActivationCase::control()).unwrap();
    let myo = myocardium(h);
    for e in 0..h.mesh.n_tets() {
        let inside = myo.contains(&h.mesh.regions[e]);
        assert_eq!(
            a.tet_times[e].is_finite(),
            inside,
            "tet {e} (region {}): time {}",
            h.mesh.regions[e],
            a.tet_times[e]
        );
    }
    let s = &a.summary;
    eprintln!("control coarse level 0: {s:?}");
    // ventricles: first activation exactly at the AV delay, on the fascicle sites only
    assert!((s.ventricles_first - 0.160).abs() < 1e-12, "{s:?}");
    let v = &w.ventricular;
    let site_nodes: std::collections::HashSet<usize> =
        w.ventricular_sources.iter().map(|s| s.0).collect();
    assert!(site_nodes.len() >= FASCICLES.len());
    for l in 0..v.sub.mesh.n_nodes() {
        let t = a.ep_node_times[v.sub.node_global[l] as usize];
        assert!(t >= 0.160 - 1e-12);
        if (t - 0.160).abs() < 1e-12 {
            assert!(
                site_nodes.contains(&l),
                "node {l} at 160 ms is not a site node"
            );
        }
    }
    // atria start at 0 (sinus node) and finish before the ventricles start
    assert!(s.la_first > 0.01 && s.atria_last < 0.160, "{s:?}");
    assert!(s.ventricles_last > 0.160 + 0.03 && s.ventricles_last < 0.160 + 0.2);
    assert_eq!(s.at, 0.0);
    assert_eq!(s.it, 0.0);
}

#[test]
fn lesion_tets_and_isolated_regions_never_activate() {
    let h = heart();
    let w = level0();
    let la = h.region("LA").unwrap();
    let ctrl = w.run(&ActivationCase::control()).unwrap();
    for name in ["PVI", "PVI+AL+BL", "PVI+MIL+RL"] {
        let a = w.run(&ActivationCase::parse(name).unwrap()).unwrap();
        let mask = w.lesions_mask(&ActivationCase::parse(name).unwrap().lesions);
        assert!(mask.iter().any(|&b| b));
        // at level 0 the EP mesh is the mechanics myocardium: EP tet e has mechanics parent p
        for (e, &p) in w.refined.parent.iter().enumerate() {
            if mask[e] {
                assert!(a.ablated[p as usize] && a.tet_times[p as usize].is_infinite());
            }
        }
        // the vein ostia behind the PVI rings
        for vein in ["LSPV", "LIPV", "RSPV", "RIPV"] {
            let ost = h.surface_nodes(&format!("ostium_{vein}")).unwrap();
            assert!(
                ost.iter().all(|&v| a.node_times[v as usize].is_infinite()),
                "{name}: {vein}"
            );
            assert!(ost.iter().any(|&v| ctrl.node_times[v as usize].is_finite()));
        }
        assert!(a.summary.it > a.summary.at && a.summary.at > 0.0);
        // nothing outside the LA is touched by an LA lesion
        for e in 0..h.mesh.n_tets() {
            if h.mesh.regions[e] != la && ctrl.tet_times[e].is_finite() {
                assert!(a.tet_times[e].is_finite());
            }
        }
    }
    // BL isolates the posterior wall (LA node nearest the mean of the four ostia)
    let lm = &h.landmarks;
    let mean = ["LSPV", "LIPV", "RSPV", "RIPV"]
        .iter()
        .fold([0.0; 3], |s, n| add(s, lm.vein(n).ostium));
    let mean = scale(mean, 0.25);
    let post = (0..h.mesh.n_nodes())
        .filter(|&v| ctrl.node_times[v].is_finite())
        .filter(|&v| {
            h.mesh
                .tets
                .iter()
                .zip(&h.mesh.regions)
                .any(|(t, r)| *r == la && t.contains(&(v as u32)))
        })
        .min_by(|&a, &b| dist(h.mesh.nodes[a], mean).total_cmp(&dist(h.mesh.nodes[b], mean)))
        .unwrap();
    for (name, isolated) in [
        ("PVI", false),
        ("PVI+RL", false),
        ("PVI+BL", true),
        ("PVI+AL+BL", true),
    ] {
        let a = w.run(&ActivationCase::parse(name).unwrap()).unwrap();
        assert_eq!(
            a.node_times[post].is_infinite(),
            isolated,
            "{name}: posterior wall"
        );
    }
}

#[test]
fn fast_endocardial_layer_conducts_faster() {
    let h = heart();
    let w = level0();
    let frac = w.fast_layer.iter().filter(|&&b| b).count() as f64 / w.fast_layer.len() as f64;
    let without = WholeHeartActivation::new(
        h,
        ActivationOptions {
            ep_levels: 0,
            fast_layer_factor: 1.0,
            ..Default::default()
        },
    )
    .unwrap();
    let a = w.run(&ActivationCase::control()).unwrap();
    let b = without.run(&ActivationCase::control()).unwrap();
    // mean over the endocardial nodes (m = 1) and over the epicardium (m = 0)
    let v = &w.ventricular;
    let mean = |t: &[f64], want: f64| {
        let sel: Vec<f64> = (0..v.sub.mesh.n_nodes())
            .filter(|&l| (v.coords.m[l] - want).abs() < 1e-9)
            .map(|l| t[v.sub.node_global[l] as usize] - 0.160)
            .collect();
        sel.iter().sum::<f64>() / sel.len() as f64
    };
    let (endo_a, endo_b) = (mean(&a.ep_node_times, 1.0), mean(&b.ep_node_times, 1.0));
    let (tot_a, tot_b) = (
        a.summary.ventricles_last - 0.160,
        b.summary.ventricles_last - 0.160,
    );
    eprintln!(
        "fast layer: {:.1} % of the ventricular tets; mean endocardial AT {:.1} vs {:.1} ms, total {:.1} vs {:.1} ms, epicardial mean {:.1} vs {:.1} ms",
        100.0 * frac,
        endo_a * 1e3,
        endo_b * 1e3,
        tot_a * 1e3,
        tot_b * 1e3,
        mean(&a.ep_node_times, 0.0) * 1e3,
        mean(&b.ep_node_times, 0.0) * 1e3
    );
    assert!(frac > 0.05 && frac < 0.7, "layer fraction {frac}");
    assert!(endo_a < 0.8 * endo_b);
    assert!(tot_a < 0.9 * tot_b);
    // every tet with a face on the endocardium is in the layer
    for (e, t) in v.sub.mesh.tets.iter().enumerate() {
        if t.iter()
            .filter(|&&i| v.coords.m[i as usize] >= 1.0 - 1e-9)
            .count()
            >= 3
        {
            assert!(w.fast_layer[e]);
        }
    }
}

#[test]
fn atrial_conductivity_factor_scales_the_atrial_times() {
    let w = level0();
    let a = w.run(&ActivationCase::control()).unwrap();
    let b = w
        .run(&ActivationCase::control().with_conductivity(0.5).unwrap())
        .unwrap();
    // eikonal: T scales exactly with 1/v = 1/sqrt(k) when every velocity is scaled, up to the
    // solver's stopping tolerance (tol_ms 1e-4 per update, relative to 1 + T): the ratio was
    // within 1e-6 on the earlier meshes, 1.4e-6 on issue 12's broad-floor mesh
    let r = b.summary.atria_last / a.summary.atria_last;
    assert!((r - 2f64.sqrt()).abs() < 1e-5, "ratio {r}");
    assert!((b.summary.la_first / a.summary.la_first - 2f64.sqrt()).abs() < 1e-5);
    // the ventricles are not affected (AV delay from the atrial stimulus)
    assert_eq!(a.summary.ventricles_last, b.summary.ventricles_last);
}

#[test]
fn ep_level_one_maps_to_the_mechanics_mesh() {
    let h = heart();
    let w = WholeHeartActivation::new(h, ActivationOptions::default()).unwrap();
    let a = w.run(&ActivationCase::parse("PVI+AL+BL").unwrap()).unwrap();
    let c = level0()
        .run(&ActivationCase::parse("PVI+AL+BL").unwrap())
        .unwrap();
    eprintln!("level 1: {:?}\nlevel 0: {:?}", a.summary, c.summary);
    let myo = myocardium(h);
    let mut n = 0;
    for e in 0..h.mesh.n_tets() {
        if !myo.contains(&h.mesh.regions[e]) {
            assert!(a.tet_times[e].is_infinite());
        } else if a.tet_times[e].is_finite() {
            n += 1;
        }
        if a.ablated[e] {
            assert!(a.tet_times[e].is_infinite());
        }
    }
    assert!(n > 0);
    assert!((a.summary.ventricles_first - 0.160).abs() < 1e-12);
    // refinement changes the numbers, but not by much
    assert!((a.summary.it - c.summary.it).abs() < 0.1);
    assert!((a.summary.la_last / c.summary.la_last - 1.0).abs() < 0.25);
}

#[test]
fn bad_input_is_rejected_naming_the_key() {
    let h = heart();
    let err = |o: ActivationOptions| {
        WholeHeartActivation::new(h, o)
            .err()
            .expect("must fail")
            .to_string()
    };
    let mut f = FASCICLES[0];
    f.a = 1.4;
    let e = err(ActivationOptions {
        ep_levels: 0,
        fascicles: vec![f],
        ..Default::default()
    });
    assert!(
        e.contains("LV mid-posterior superior") && e.contains("a = 1.4"),
        "{e}"
    );
    let e = err(ActivationOptions {
        ep_levels: 0,
        sinus_node: Some([0.5, 0.5, 0.5]),
        ..Default::default()
    });
    assert!(
        e.contains("sinus_node") && e.contains("outside the right atrial myocardium"),
        "{e}"
    );
    let e = ActivationCase::parse("PVI+FOO").unwrap_err().to_string();
    assert!(e.contains("FOO"), "{e}");
    let e = ActivationCase::control()
        .with_conductivity(3.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("conductivity_factor = 3"), "{e}");
    let mut c = ActivationCase::control();
    c.conductivity_factor = 0.0;
    let e = level0().run(&c).unwrap_err().to_string();
    assert!(e.contains("conductivity_factor = 0"), "{e}");
    c.conductivity_factor = 1.0;
    c.scar = Some(vec![false; 3]);
    let e = level0().run(&c).unwrap_err().to_string();
    assert!(e.contains("scar"), "{e}");
}

/// The nine cases of tab:LASystole on the default mesh and EP level 1 (what the study uses): AT and
/// IT within 20 % of the paper's. AT is calibrated (the PVI and AL widths), and so is the BL floor
/// line's placement (at the inferior aspects of the PVI rings); this pins those calibrations, it
/// does not verify them.
#[test]
fn default_mesh_fractions_within_20_percent_of_tab_lasystole() {
    let h = Heart::load(anatomy::meshes_dir().join("heart_default.msh")).unwrap();
    let w = WholeHeartActivation::new(&h, ActivationOptions::default()).unwrap();
    for case in ActivationCase::study_cases().into_iter().skip(1) {
        let (at, it) = case.paper_at_it().unwrap();
        let s = w.run(&case).unwrap().summary;
        let (at_m, it_m) = (100.0 * s.at, 100.0 * s.it);
        eprintln!(
            "{}: AT {at_m:.2} (paper {at}), IT {it_m:.2} (paper {it})",
            case.name()
        );
        assert!(
            (at_m / at - 1.0).abs() < 0.2,
            "{}: AT {at_m:.2} vs {at}",
            case.name()
        );
        assert!(
            (it_m / it - 1.0).abs() < 0.2,
            "{}: IT {it_m:.2} vs {it}",
            case.name()
        );
    }
}

#[test]
fn run_all_in_parallel_equals_one_case_at_a_time() {
    let w = level0();
    let cases = ActivationCase::study_cases();
    let all = w.run_all(&cases).unwrap();
    assert_eq!(all.len(), cases.len());
    for (c, r) in cases.iter().zip(&all) {
        let one = w.run(c).unwrap();
        assert_eq!(r.case.name(), c.name());
        assert_eq!(r.tet_times, one.tet_times, "{}", c.name());
        assert_eq!(r.ablated, one.ablated, "{}", c.name());
    }
}

//! Unloading round trip with four cavities together (the algorithm of `heart::unload`, on the
//! four-hole block so that it runs in seconds): unload the block's geometry from pressures
//! (8, 4, 8, 4 mmHg, the paper's diastatic values), then inflate the unloaded reference with the
//! same pressures from rest: it must land on the input geometry (every node within the
//! tolerance) and on its cavity volumes; the unloaded cavities are smaller.

mod common;
use heart::MMHG;
use heart::unload::{geometry_error, unload_with};
use mechanics::{Activation, Loads};

#[test]
fn unload_then_inflate_returns_to_the_input_geometry() {
    let target = common::block_with_holes();
    let p = [8.0 * MMHG, 4.0 * MMHG, 8.0 * MMHG, 4.0 * MMHG];
    let tol = 1e-8;
    let un = unload_with(
        &target.nodes,
        &target.tets,
        &p,
        tol,
        40,
        4,
        |x| {
            let mut m = target.clone();
            m.nodes = x;
            Ok(common::problem_on(m))
        },
        |_| {},
    )
    .unwrap();
    eprintln!(
        "unloading errors: {:?}",
        un.history.iter().map(|h| h.error).collect::<Vec<_>>()
    );
    // independent round trip: a fresh problem on the unloaded nodes, inflated from rest
    let mut m = target.clone();
    m.nodes = un.nodes.clone();
    let mut prob = common::problem_on(m);
    let v_unloaded: Vec<f64> = (0..4).map(|k| prob.cavity_volume(k)).collect();
    prob.solve_static(
        &Loads {
            pressures: p.to_vec(),
            activation: Activation::None,
        },
        4,
    )
    .unwrap();
    let err = geometry_error(&un.nodes, &prob.state().u, &target.nodes);
    assert!(err < 2.0 * tol, "round trip: max node error {err:e} m");
    let v_target = common::H.powi(3);
    for (k, vu) in v_unloaded.iter().enumerate() {
        let v = prob.cavity_volume(k);
        assert!(
            (v - v_target).abs() < 1e-6 * v_target,
            "cavity {k}: {v:e} vs {v_target:e}"
        );
        assert!(*vu < v_target, "unloaded cavity {k} is smaller");
    }
    assert!(
        un.history.len() > 1,
        "the unloaded reference differs from the input"
    );
}

/// EDPVR of four cavities: volumes grow with the pressure in every increment, and the last point
/// equals an independent static solve straight to the end pressures (the hyperelastic static
/// solution does not depend on the load path).
#[test]
fn edpvr_is_monotone_and_path_independent() {
    let p = [8.0 * MMHG, 4.0 * MMHG, 8.0 * MMHG, 4.0 * MMHG];
    let mut prob = common::problem();
    let pts = heart::unload::edpvr_problem(&mut prob, &p, 8).unwrap();
    assert_eq!(pts.len(), 9);
    for w in pts.windows(2) {
        for k in 0..4 {
            assert!(
                w[1].volumes[k] > w[0].volumes[k],
                "cavity {k} at {}",
                w[1].fraction
            );
        }
    }
    let mut direct = common::problem();
    direct
        .solve_static(
            &Loads {
                pressures: p.to_vec(),
                activation: Activation::None,
            },
            1,
        )
        .unwrap();
    for k in 0..4 {
        let (a, b) = (pts[8].volumes[k], direct.cavity_volume(k));
        assert!((a - b).abs() < 1e-9 * b, "cavity {k}: {a:e} vs {b:e}");
    }
    let csv = heart::unload::edpvr_csv(
        &[
            heart::Chamber::LV,
            heart::Chamber::RV,
            heart::Chamber::LA,
            heart::Chamber::RA,
        ],
        &pts,
    );
    assert!(csv.starts_with("fraction,p_LV_mmHg,p_RV_mmHg,p_LA_mmHg,p_RA_mmHg,V_LV_mL"));
    assert_eq!(csv.lines().count(), 10);
}

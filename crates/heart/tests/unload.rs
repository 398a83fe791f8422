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
    let un = unload_with(&target.nodes, &p, tol, 40, 4, |x| {
        let mut m = target.clone();
        m.nodes = x;
        Ok(common::problem_on(m))
    })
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

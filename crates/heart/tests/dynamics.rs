//! The N-cavity step solver (`heart::dynamics`) on the four-hole block, P1 and the averaged nodal
//! pressure (ANP): against the independent Newmark step of `crates/mechanics` (full Newton with
//! fresh factorizations), and its exact N x N dV/dp against central differences of re-solved
//! steps.

mod common;

use heart::dynamics::{Integrator, StepOptions, Stepper};
use mechanics::{Activation, Dynamics, Formulation, Loads};

const TAGS: [i32; 4] = [101, 102, 103, 104];

fn surfaces() -> Vec<Vec<i32>> {
    TAGS.iter().map(|t| vec![*t]).collect()
}

fn loads(p: [f64; 4]) -> Loads {
    Loads {
        pressures: p.to_vec(),
        activation: Activation::None,
    }
}

fn rel(a: &[f64], b: &[f64]) -> f64 {
    let d = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt();
    d / b.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Newmark (beta 0.3, gamma 0.6, alpha1 500 1/s, no stiffness damping): five steps of 1 ms with
/// rising pressures, each solved twice (a first try at other pressures, as a coupling iteration
/// does), give the displacements and accelerations of `MechanicsProblem::newmark_step`.
#[test]
fn newmark_steps_match_mechanics() {
    let dy = Dynamics {
        beta: 0.3,
        gamma: 0.6,
        alpha1: 500.0,
        alpha2: 0.0,
    };
    let mut reference = common::problem_with(common::block_with_holes(), dy);
    let mut prob = common::problem_with(common::block_with_holes(), dy);
    let opts = StepOptions {
        integrator: Integrator::Newmark {
            beta: 0.3,
            gamma: 0.6,
        },
        alpha1: 500.0,
        rtol: 1e-12,
        atol: 1e-16,
        ..Default::default()
    };
    let mut st = Stepper::new(&mut prob, &surfaces(), opts).unwrap();
    let mut state = prob.save_state();
    let h = 1e-3;
    for n in 1..=5 {
        let p = [400.0, 800.0, 1200.0, 1600.0].map(|v| v * n as f64);
        let first = st
            .step(&prob, &state, h, &loads(p.map(|v| v * 1.01)))
            .unwrap();
        assert!(first.iterations > 0);
        let info = st.step(&prob, &state, h, &loads(p)).unwrap();
        reference.newmark_step(h, &loads(p)).unwrap();
        let r = reference.state();
        let (eu, ea) = (rel(&info.state.u, &r.u), rel(&info.state.a, &r.a));
        eprintln!("step {n}: relative difference u {eu:e}, a {ea:e}");
        assert!(eu < 1e-8 && ea < 1e-6, "step {n}: u {eu:e}, a {ea:e}");
        state = info.state;
    }
    let v = st.volumes(&prob, &state.u);
    for (k, vk) in v.iter().enumerate() {
        assert!((vk - reference.cavity_volume(k)).abs() < 1e-8 * vk);
    }
    eprintln!("{:?}", st.counters);
    // the stale factorization served most solves
    assert!(
        st.counters.factorizations < st.counters.iterations,
        "{:?}",
        st.counters
    );
}

/// Generalized-alpha (rho_inf 0.5), P1: the exact 4 x 4 dV/dp of a step against central
/// differences of the same step re-solved at p +- dp.
#[test]
fn step_dvdp_matches_finite_differences() {
    step_dvdp_against_fd(Formulation::P1, 0.0, "P1");
}

/// Five Newmark steps (beta 0.3, gamma 0.6, alpha1 500 1/s, alpha2 `alpha2`) of the block in
/// `formulation`, each solved at other pressures first (a coupling try), against
/// `MechanicsProblem::newmark_step`; returns the largest relative differences of u and a.
fn against_mechanics(formulation: Formulation, alpha2: f64) -> (f64, f64) {
    let dy = Dynamics {
        beta: 0.3,
        gamma: 0.6,
        alpha1: 500.0,
        alpha2,
    };
    let mut reference = common::problem_formulation(common::block_with_holes(), dy, formulation);
    let mut prob = common::problem_formulation(common::block_with_holes(), dy, formulation);
    let opts = StepOptions {
        integrator: Integrator::Newmark {
            beta: 0.3,
            gamma: 0.6,
        },
        alpha1: 500.0,
        alpha2,
        rtol: 1e-12,
        atol: 1e-16,
        ..Default::default()
    };
    let mut st = Stepper::new(&mut prob, &surfaces(), opts).unwrap();
    let mut state = prob.save_state();
    let h = 1e-3;
    let (mut wu, mut wa) = (0.0f64, 0.0f64);
    for n in 1..=5 {
        let p = [400.0, 800.0, 1200.0, 1600.0].map(|v| v * n as f64);
        st.step(&prob, &state, h, &loads(p.map(|v| v * 1.01)))
            .unwrap();
        let info = st.step(&prob, &state, h, &loads(p)).unwrap();
        reference.newmark_step(h, &loads(p)).unwrap();
        let r = reference.state();
        let (eu, ea) = (rel(&info.state.u, &r.u), rel(&info.state.a, &r.a));
        eprintln!(
            "{formulation:?}, alpha2 {alpha2}: step {n}: relative difference u {eu:e}, a {ea:e}"
        );
        wu = wu.max(eu);
        wa = wa.max(ea);
        state = info.state;
    }
    for (k, vk) in st.volumes(&prob, &state.u).iter().enumerate() {
        assert!((vk - reference.cavity_volume(k)).abs() < 1e-8 * vk);
    }
    (wu, wa)
}

/// The ANP formulation (one pressure unknown per node) and the stiffness-proportional damping
/// (alpha2 = 0.005 s, the paper's) give `MechanicsProblem::newmark_step`'s steps; P1 with alpha2
/// too.
#[test]
fn anp_and_stiffness_damping_match_mechanics() {
    for (f, a2) in [
        (Formulation::AveragedNodalPressure, 0.0),
        (Formulation::AveragedNodalPressure, 0.005),
        (Formulation::P1, 0.005),
    ] {
        let (eu, ea) = against_mechanics(f, a2);
        assert!(
            eu < 1e-8 && ea < 1e-6,
            "{f:?}, alpha2 {a2}: u {eu:e}, a {ea:e}"
        );
    }
}

/// ANP, generalized-alpha (rho_inf 0.5), alpha2 = 0.005 s: the exact 4 x 4 dV/dp against central
/// differences of the step re-solved at p +- dp from the same start state.
#[test]
fn anp_step_dvdp_matches_finite_differences() {
    step_dvdp_against_fd(Formulation::AveragedNodalPressure, 0.005, "ANP");
}

/// The exact 4 x 4 dV/dp of a generalized-alpha step of the block in `formulation` (Rayleigh
/// alpha2 `alpha2`) against central differences of the same step re-solved at p +- dp (rollback to
/// the same start state).
fn step_dvdp_against_fd(formulation: Formulation, alpha2: f64, label: &str) {
    let dy = Dynamics {
        alpha2,
        ..Default::default()
    };
    let mut prob = common::problem_formulation(common::block_with_holes(), dy, formulation);
    let opts = StepOptions {
        alpha2,
        rtol: 1e-13,
        atol: 1e-18,
        ..Default::default()
    };
    let mut st = Stepper::new(&mut prob, &surfaces(), opts).unwrap();
    let h = 1e-3;
    let mut state = prob.save_state();
    for n in 1..=3 {
        let p = [300.0, 600.0, 900.0, 1200.0].map(|v| v * n as f64);
        state = st.step(&prob, &state, h, &loads(p)).unwrap().state;
    }
    let p0 = [1000.0, 1500.0, 2000.0, 2500.0];
    let end = st.step(&prob, &state, h, &loads(p0)).unwrap().state;
    let c = st.dvolume_dpressure(&prob, &end).unwrap();
    let dp = 1.0;
    let mut err: f64 = 0.0;
    let scale = c.iter().flatten().fold(0.0f64, |a, b| a.max(b.abs()));
    for l in 0..4 {
        let mut v = [vec![], vec![]];
        for (j, s) in [1.0, -1.0].iter().enumerate() {
            let mut p = p0;
            p[l] += s * dp;
            let e = st.step(&prob, &state, h, &loads(p)).unwrap().state;
            v[j] = st.volumes(&prob, &e.u);
        }
        for k in 0..4 {
            let fd = (v[0][k] - v[1][k]) / (2.0 * dp);
            err = err.max((fd - c[k][l]).abs());
        }
    }
    eprintln!(
        "{label} dV/dp: diagonal {:e}, off-diagonal {:e}; max |exact - fd| / max entry {:e}",
        c[0][0],
        c[0][1],
        err / scale
    );
    assert!(c[0][0] > 0.0 && c[0][1].abs() > 0.0);
    assert!(err < 1e-6 * scale, "max |exact - fd| {err:e} of {scale:e}");
}

/// A further try of a step gets G first and its tangent only when dV/dp is asked for (the lazy
/// K_G of `Stepper::step`): dV/dp after a retry at p0 equals that of a first try at p0 by a fresh
/// stepper, and the retry made fewer tangents than its Newton iterates plus one.
#[test]
fn dvdp_after_a_lazy_retry_matches_a_first_try() {
    let dy = Dynamics {
        alpha2: 0.005,
        ..Default::default()
    };
    let mut prob = common::problem_with(common::block_with_holes(), dy);
    let opts = StepOptions {
        alpha2: 0.005,
        rtol: 1e-12,
        atol: 1e-16,
        ..Default::default()
    };
    let state = prob.save_state();
    let h = 1e-3;
    let p0 = [1000.0, 1500.0, 2000.0, 2500.0];
    let mut fresh = Stepper::new(&mut prob, &surfaces(), opts).unwrap();
    let end0 = fresh.step(&prob, &state, h, &loads(p0)).unwrap().state;
    let c0 = fresh.dvolume_dpressure(&prob, &end0).unwrap();
    let mut st = Stepper::new(&mut prob, &surfaces(), opts).unwrap();
    let first = st
        .step(&prob, &state, h, &loads(p0.map(|v| v * 1.01)))
        .unwrap()
        .state;
    st.dvolume_dpressure(&prob, &first).unwrap();
    let before = st.counters;
    let info = st.step(&prob, &state, h, &loads(p0)).unwrap();
    let retry = st.counters;
    assert!(retry.residuals > before.residuals, "{retry:?}");
    assert!(
        retry.assemblies - before.assemblies <= info.iterations,
        "retry: {} tangents for {} iterations",
        retry.assemblies - before.assemblies,
        info.iterations
    );
    assert!(rel(&info.state.u, &end0.u) < 1e-9);
    let c = st.dvolume_dpressure(&prob, &info.state).unwrap();
    let scale = c0.iter().flatten().fold(0.0f64, |a, b| a.max(b.abs()));
    let err = c
        .iter()
        .flatten()
        .zip(c0.iter().flatten())
        .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
    eprintln!("lazy retry: dV/dp max difference {err:e} of {scale:e}; {retry:?}");
    assert!(err < 1e-7 * scale, "{err:e} of {scale:e}");
}

/// The N dV/dp columns, solved together by block GMRES to the default `dvdp_rtol` (1e-8), equal
/// those of a solve to 1e-13 to 1e-7 of the largest entry (what the master's Newton and the
/// u + du/dp dp predictor need, `StepOptions::dvdp_rtol`), with fewer preconditioner
/// applications than products (the columns share them).
#[test]
fn block_dvdp_at_the_default_tolerance_matches_a_tight_solve() {
    let dy = Dynamics {
        alpha2: 0.005,
        ..Default::default()
    };
    let mut prob = common::problem_with(common::block_with_holes(), dy);
    let state = prob.save_state();
    let h = 1e-3;
    let p0 = [1000.0, 1500.0, 2000.0, 2500.0];
    let mut c = vec![];
    for rtol in [StepOptions::default().dvdp_rtol, 1e-13] {
        let opts = StepOptions {
            alpha2: 0.005,
            rtol: 1e-12,
            atol: 1e-16,
            dvdp_rtol: rtol,
            ..Default::default()
        };
        let mut st = Stepper::new(&mut prob, &surfaces(), opts).unwrap();
        let end = st.step(&prob, &state, h, &loads(p0)).unwrap().state;
        let before = st.counters;
        c.push(st.dvolume_dpressure(&prob, &end).unwrap());
        let n = st.counters;
        eprintln!(
            "dvdp_rtol {rtol:e}: {} products, {} block solves",
            n.gmres_products - before.gmres_products,
            n.block_solves - before.block_solves
        );
        assert!(n.block_solves - before.block_solves < n.gmres_products - before.gmres_products);
    }
    let scale = c[1].iter().flatten().fold(0.0f64, |a, b| a.max(b.abs()));
    let err = c[0]
        .iter()
        .flatten()
        .zip(c[1].iter().flatten())
        .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
    eprintln!("dV/dp at the default tolerance: max difference {err:e} of {scale:e}");
    assert!(err < 1e-7 * scale, "{err:e} of {scale:e}");
}

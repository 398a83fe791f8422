//! Tests of the assembled problem: tangent vs finite differences, Newton's quadratic rate, cut-back on
//! inverted elements, dV/dp, Land problem 1 at a coarse level.

use crate::active::{ActiveForm, ActiveParams};
use crate::bench::land;
use crate::laws::{Hyperelastic, Law, NeoHooke, Usyk};
use crate::problem::*;
use fem::generate::{HexSplit, box_mesh, land_ellipsoid, uniform_fibres};
use std::collections::BTreeMap;

fn cfg(law: Law, formulation: Formulation, bcs: Bcs) -> ProblemConfig {
    let mut materials = BTreeMap::new();
    materials.insert(
        1,
        Material {
            law,
            density: 1082.0,
            active: Some(ActiveParams::lv()),
        },
    );
    ProblemConfig {
        formulation,
        materials,
        bcs,
        active_form: ActiveForm::OverLambdaSquared,
        dynamics: Dynamics::default(),
        newton: NewtonOptions::default(),
    }
}

fn small_box(formulation: Formulation, law: Law) -> MechanicsProblem {
    let mut mesh = box_mesh([3, 2, 2], [3e-3, 2e-3, 2e-3], HexSplit::Five);
    let s = 0.5f64.sqrt();
    uniform_fibres(&mut mesh, [s, s, 0.0], [-s, s, 0.0], [0.0, 0.0, 1.0]);
    let bcs = Bcs {
        dirichlet: vec![(1, [true; 3])],
        pressure_surfaces: vec![vec![5, 2]],
        springs: None,
    };
    MechanicsProblem::new(mesh, cfg(law, formulation, bcs)).unwrap()
}

/// Central differences of the residual against the assembled tangent (all terms: material,
/// geometric, ANP, follower pressure, stretch-dependent active stress).
#[test]
fn tangent_matches_finite_differences_of_residual() {
    for formulation in [Formulation::P1, Formulation::AveragedNodalPressure] {
        for law in [
            Law::Usyk(Usyk::myocardium()),
            // issue 15's fibre- and sheet-tension-only variant (strains of both signs here)
            Law::Usyk(Usyk::myocardium().with_tension_only([true, true, false])),
            Law::NeoHooke(NeoHooke::new(2e3, 5e4)),
        ] {
            let p = small_box(formulation, law);
            let n = p.n_dofs();
            let u: Vec<f64> = (0..n).map(|i| 2e-4 * ((i as f64) * 1.7).sin()).collect();
            for act in [Activation::None, Activation::Time(0.15)] {
                let loads = Loads {
                    pressures: vec![2e3],
                    activation: act.clone(),
                };
                let mut pp = small_box(formulation, law);
                pp.set_activation_times(vec![0.0; pp.mesh.n_tets()])
                    .unwrap();
                let (_, k) = pp.tangent_raw(&u, &loads).unwrap();
                let kmat = pp.pattern().to_matrix(&k);
                let ds = kmat.to_dense();
                let blk = pp.block();
                let nn = pp.mesh.n_nodes();
                // condensed tangent K_uu - K_up K_pp^-1 K_pu (K_pp diagonal) in the u layout
                let dense = nalgebra::DMatrix::<f64>::from_fn(n, n, |i, j| {
                    let (si, sj) = (blk * (i / 3) + i % 3, blk * (j / 3) + j % 3);
                    let mut v = ds[(si, sj)];
                    if blk == 4 {
                        for a in 0..nn {
                            let pa = 4 * a + 3;
                            v -= ds[(si, pa)] * ds[(pa, sj)] / ds[(pa, pa)];
                        }
                    }
                    v
                });
                let to_u = |r: Vec<f64>| -> Vec<f64> {
                    (0..n).map(|i| r[blk * (i / 3) + i % 3]).collect()
                };
                let h = 1e-9;
                let mut max_err: f64 = 0.0;
                let kmax = dense.iter().fold(0.0f64, |a, b| a.max(b.abs()));
                for j in (0..n).step_by(5) {
                    let mut up = u.clone();
                    up[j] += h;
                    let mut um = u.clone();
                    um[j] -= h;
                    let rp = to_u(pp.tangent_raw(&up, &loads).unwrap().0);
                    let rm = to_u(pp.tangent_raw(&um, &loads).unwrap().0);
                    for i in 0..n {
                        let fd = (rp[i] - rm[i]) / (2.0 * h);
                        max_err = max_err.max((fd - dense[(i, j)]).abs());
                    }
                }
                assert!(
                    max_err < 1e-5 * kmax,
                    "{formulation:?} {law:?} {act:?}: max err {max_err:e} vs |K| {kmax:e}"
                );
                let _ = &p;
            }
        }
    }
}

/// Objectivity of the whole F -> S -> P -> nodal force -> tangent path: rotating the deformed body
/// rigidly (x -> Q x, so F -> Q F at every element) must rotate every nodal force, r(u') = Q r(u),
/// and the tangent, K(u') = Q K(u) Q^T per 3 x 3 node block (pressure dofs unchanged), for each law,
/// both formulations, with follower pressure and active stress. (The law checks cannot test this:
/// a law takes C, which is invariant under F -> Q F by construction; this fails if the element
/// builds the fibre stretch, the active stress or P = F S from anything but C and F correctly.)
#[test]
fn element_forces_and_tangent_are_objective() {
    let q = nalgebra::Rotation3::from_euler_angles(0.7, -0.4, 1.1).into_inner();
    for formulation in [Formulation::P1, Formulation::AveragedNodalPressure] {
        for law in [
            Law::Usyk(Usyk::myocardium()),
            Law::NeoHooke(NeoHooke::new(2e3, 5e4)),
        ] {
            let mut p = small_box(formulation, law);
            p.set_activation_times(vec![0.0; p.mesh.n_tets()]).unwrap();
            let n = p.n_dofs();
            let nn = p.mesh.n_nodes();
            let u: Vec<f64> = (0..n).map(|i| 2e-4 * ((i as f64) * 1.7).sin()).collect();
            // u' = Q (X + u) - X
            let mut ur = vec![0.0; n];
            for a in 0..nn {
                let x = nalgebra::Vector3::from(p.mesh.nodes[a])
                    + nalgebra::Vector3::new(u[3 * a], u[3 * a + 1], u[3 * a + 2]);
                let y = q * x - nalgebra::Vector3::from(p.mesh.nodes[a]);
                ur[3 * a..3 * a + 3].copy_from_slice(y.as_slice());
            }
            let loads = Loads {
                pressures: vec![2e3],
                activation: Activation::Time(0.15),
            };
            let (r, k) = p.tangent_raw(&u, &loads).unwrap();
            let (rr, kr) = p.tangent_raw(&ur, &loads).unwrap();
            let blk = p.block();
            let rmax = r.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            assert!(rmax > 0.0);
            let mut err_r: f64 = 0.0;
            for a in 0..nn {
                let fa = nalgebra::Vector3::new(r[blk * a], r[blk * a + 1], r[blk * a + 2]);
                let fr = nalgebra::Vector3::new(rr[blk * a], rr[blk * a + 1], rr[blk * a + 2]);
                err_r = err_r.max((q * fa - fr).amax());
                if blk == 4 {
                    err_r = err_r.max((r[4 * a + 3] - rr[4 * a + 3]).abs());
                }
            }
            assert!(
                err_r < 1e-9 * rmax,
                "{formulation:?} {law:?}: forces not objective, {err_r:e} vs {rmax:e}"
            );
            // tangent: per node pair, the displacement block rotates as Q K Q^T, the coupling to a
            // pressure dof as Q k (a vector), the pressure-pressure entry stays
            let (d, dr) = (
                p.pattern().to_matrix(&k).to_dense(),
                p.pattern().to_matrix(&kr).to_dense(),
            );
            let nd = blk * nn;
            let d = nalgebra::DMatrix::<f64>::from_fn(nd, nd, |i, j| d[(i, j)]);
            let dr = nalgebra::DMatrix::<f64>::from_fn(nd, nd, |i, j| dr[(i, j)]);
            let kmax = d.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            let mut qb = nalgebra::DMatrix::<f64>::zeros(blk, blk);
            qb.view_mut((0, 0), (3, 3)).copy_from(&q);
            if blk == 4 {
                qb[(3, 3)] = 1.0;
            }
            let mut err_k: f64 = 0.0;
            for a in 0..nn {
                for b in 0..nn {
                    let kab = d.view((blk * a, blk * b), (blk, blk)).into_owned();
                    let krab = dr.view((blk * a, blk * b), (blk, blk)).into_owned();
                    err_k = err_k.max((&qb * kab * qb.transpose() - krab).amax());
                }
            }
            assert!(
                err_k < 1e-8 * kmax,
                "{formulation:?} {law:?}: tangent not objective, {err_k:e} vs {kmax:e}"
            );
        }
    }
}

/// Newton on Land problem 1 (level 2, first of 5 load steps): in the last iteration above round-off
/// the residual (relative to the largest of the history) must fall quadratically,
/// log(r_{k+1}) / log(r_k) >= 1.8.
#[test]
fn newton_converges_quadratically_on_beam() {
    // exact (non-symmetric) tangent, general LU
    let o = land::problem1_dims(2, land::beam_dims(2), Formulation::P1, 100.0, 5, false).unwrap();
    let h = &o.report.histories[0];
    eprintln!("residual history of load step 1: {h:?}");
    let hmax = h.iter().cloned().fold(0.0, f64::max);
    let rel: Vec<f64> = h.iter().map(|x| x / hmax).collect();
    let k: Vec<usize> = (0..rel.len()).filter(|&i| rel[i] > 1e-12).collect();
    assert!(k.len() >= 3, "{rel:?}");
    let i = k[k.len() - 1];
    let order = rel[i].ln() / rel[i - 1].ln();
    assert!(order > 1.8, "rate {order} in {rel:?}");
    assert!(*rel.last().unwrap() < 1e-9, "{rel:?}");
}

/// Inexact Newton with the symmetric part of the follower-load tangent (LDL^T) converges to the
/// same beam solution as exact Newton with the general LU, linearly (at most 15 iterations per
/// load step to 1e-9 of the largest residual; exact Newton takes about 8).
#[test]
fn symmetrized_tangent_reaches_the_exact_newton_solution() {
    let dims = [20, 2, 2];
    let f = Formulation::AveragedNodalPressure;
    let exact = land::problem1_dims(2, dims, f, 1000.0, 5, false).unwrap();
    let sym = land::problem1_dims(2, dims, f, 1000.0, 5, true).unwrap();
    let (a, b) = (exact.rows[0].value_mm, sym.rows[0].value_mm);
    eprintln!(
        "tip_z exact {a} ({} its), symmetrized {b} ({} its); step 1 {:?}",
        exact.report.iterations, sym.report.iterations, sym.report.histories[0]
    );
    assert!((a - b).abs() < 1e-6, "{a} vs {b}");
    assert!(sym.report.iterations > exact.report.iterations);
    for h in &sym.report.histories {
        let hmax = h.iter().cloned().fold(0.0, f64::max);
        assert!(h.len() <= 16 && *h.last().unwrap() < 1e-9 * hmax, "{h:?}");
    }
}

/// An inverted element is reported (never NaN) and the load stepping cuts the increment back.
#[test]
fn inverted_element_is_detected_and_step_cut_back() {
    let mut p = small_box(
        Formulation::P1,
        Law::Usyk(Usyk::guccione(2e3, 8.0, 2.0, 4.0, 2e5)),
    );
    let n = p.n_dofs();
    let mut u = vec![0.0; n];
    // push one free node far through its neighbours
    let a = p.mesh.nearest_node([3e-3, 2e-3, 2e-3]);
    u[3 * a] = -5e-3;
    let err = p
        .residual(
            &u,
            &Loads {
                pressures: vec![0.0],
                activation: Activation::None,
            },
        )
        .unwrap_err();
    assert!(matches!(err, Error::Inverted { .. }), "{err}");
    // a big pressure in one step: the Newton step would invert elements; the solver must cut back
    let rep = p
        .solve_static(
            &Loads {
                pressures: vec![4e4],
                activation: Activation::None,
            },
            1,
        )
        .unwrap();
    assert!(rep.halvings > 0 || rep.load_steps > 1, "{rep:?}");
    assert!(p.state().u.iter().all(|x| x.is_finite()));
}

/// dV/dp from one extra solve with the factored tangent against a central difference of two solves.
#[test]
fn cavity_compliance_matches_finite_difference_of_solves() {
    let e = land_ellipsoid(1, 6, 12, 90.0, -90.0);
    let bcs = Bcs {
        dirichlet: vec![(3, [true; 3])],
        pressure_surfaces: vec![vec![1]],
        springs: None,
    };
    let law = Law::Usyk(Usyk::guccione(10e3, 1.0, 1.0, 1.0, 1e6));
    let mut p =
        MechanicsProblem::new(e.mesh.clone(), cfg(law, Formulation::P1, bcs.clone())).unwrap();
    let p0 = 1e3;
    p.solve_static(
        &Loads {
            pressures: vec![p0],
            activation: Activation::None,
        },
        2,
    )
    .unwrap();
    let dvdp = p.dvolume_dpressure().unwrap()[0][0];
    let dp = 1.0;
    let mut vols = vec![];
    for s in [-1.0, 1.0] {
        let mut q =
            MechanicsProblem::new(e.mesh.clone(), cfg(law, Formulation::P1, bcs.clone())).unwrap();
        q.solve_static(
            &Loads {
                pressures: vec![p0 + s * dp],
                activation: Activation::None,
            },
            2,
        )
        .unwrap();
        vols.push(q.cavity_volume(0));
    }
    let fd = (vols[1] - vols[0]) / (2.0 * dp);
    assert!(dvdp > 0.0);
    assert!(
        (fd - dvdp).abs() < 1e-4 * dvdp.abs(),
        "fd {fd:e} vs {dvdp:e}"
    );
}

/// The cheap variants give what the exact path gives: dV/dp with the factorization of the last
/// Newton iteration is within 1e-3 of the re-factored one (it differs by O(last update)); a Newton
/// guess and a modified-Newton first iteration reach the same converged displacement.
#[test]
fn dvdp_reuse_and_newton_guess_match_exact_path() {
    let e = land_ellipsoid(1, 6, 12, 90.0, -90.0);
    let bcs = Bcs {
        dirichlet: vec![(3, [true; 3])],
        pressure_surfaces: vec![vec![1]],
        springs: None,
    };
    let law = Law::Usyk(Usyk::guccione(10e3, 1.0, 1.0, 1.0, 1e6));
    let mut c = cfg(law, Formulation::P1, bcs);
    let mut p = MechanicsProblem::new(e.mesh.clone(), c.clone()).unwrap();
    let loads = |p: f64| Loads {
        pressures: vec![p],
        activation: Activation::None,
    };
    p.solve_static(&loads(1e3), 2).unwrap();
    let reuse = p.dvolume_dpressure_reuse().unwrap()[0][0];
    let exact = p.dvolume_dpressure().unwrap()[0][0];
    eprintln!("dV/dp reuse {reuse:e} exact {exact:e}");
    assert!(
        (reuse - exact).abs() < 1e-3 * exact.abs(),
        "{reuse:e} {exact:e}"
    );
    let u_ref = p.state().u.clone();
    // second solve 1.0 -> 1.2 kPa: plain, from a guess (the answer itself), with modified first step
    let s0 = p.save_state();
    p.solve_static(&loads(1.2e3), 1).unwrap();
    let u_plain = p.state().u.clone();
    p.restore_state(&s0);
    p.set_newton_guess(u_plain.clone()).unwrap();
    let rep = p.solve_static(&loads(1.2e3), 1).unwrap();
    assert!(rep.iterations <= 1, "{rep:?}");
    c.newton.reuse_first_factorization = true;
    let mut q = MechanicsProblem::new(e.mesh.clone(), c).unwrap();
    q.solve_static(&loads(1e3), 2).unwrap();
    let rep = q.solve_static(&loads(1.2e3), 1).unwrap();
    let dmax = q
        .state()
        .u
        .iter()
        .zip(&u_plain)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    let umax = u_plain.iter().fold(0.0f64, |m, a| m.max(a.abs()));
    eprintln!("modified first iteration: {:?}", rep.residuals);
    assert!(dmax < 1e-6 * umax, "{dmax:e} {umax:e} {rep:?}");
    assert_eq!(rep.reused_factorizations, 1, "{rep:?}");
    assert!(u_ref.iter().zip(&u_plain).any(|(a, b)| a != b));
    assert!(p.set_newton_guess(vec![0.0; 3]).is_err());
}

/// Land problem 1 at a coarse level (960 tets). Converged reference 4.17 mm (docs/benchmarks.md); both
/// discretizations are too stiff and converge from below (docs/verification-mechanics.md: ANP 2.78,
/// 3.64, 4.00, 4.10 at levels 2, 4, 8, 16, extrapolated 4.15), the locking P1 far more (1.13).
#[test]
fn land_problem1_coarse() {
    let p1 = land::problem1(2, Formulation::P1, 1000.0, 5).unwrap().rows[0].value_mm;
    let anp = land::problem1(2, Formulation::AveragedNodalPressure, 1000.0, 5)
        .unwrap()
        .rows[0]
        .value_mm;
    eprintln!("problem 1 level 2: P1 {p1} ANP {anp}");
    assert!(p1 > 1.0 && p1 < 4.17, "{p1}");
    assert!(anp > 2.0 * p1 && anp > 2.5 && anp < 4.17, "{anp}");
}

/// Land problem 2 at level 1 (720 tets, ANP). The finest level (20 304 tets) gives -26.50 / -28.33 mm
/// (docs/verification-mechanics.md), the consensus is -26.5 / -28.2; the apex descends with
/// refinement (level 2: -26.30 / -28.15), so level 1 lies above the finest values and within 2 mm.
#[test]
fn land_problem2_coarse() {
    let o = land::ellipsoid_problem(
        2,
        1,
        land::ellipsoid_dims(1),
        Formulation::AveragedNodalPressure,
        1000.0,
        10,
    )
    .unwrap();
    let (endo, epi) = (o.rows[0].value_mm, o.rows[1].value_mm);
    eprintln!("problem 2 level 1: endo {endo} epi {epi}");
    assert!(endo > -26.50 && endo < -26.50 + 2.0, "{endo}");
    assert!(epi > -28.33 && epi < -28.33 + 2.0, "{epi}");
}

/// Land problem 2 at level 1 with quadratic tets (720 P2 tets, 4 473 dofs, the whole law at the
/// 4 points of the degree-2 rule): P2 does not lock like P1 (-16.8 / -19.4 mm at this level), so
/// already the coarsest mesh lies inside the benchmark's +-1% band around the consensus -26.5 /
/// -28.2 mm (docs/benchmarks.md). dolfinx 0.11 with P2 and the same rules on the same mesh gives
/// -26.585558 / -28.163483 mm (tests/bench/land_vs_dolfinx.py, docs/performance-mechanics.md).
#[test]
fn land_problem2_coarse_p2_is_inside_the_benchmark_range() {
    let newton = NewtonOptions {
        max_iter: 60,
        max_halvings: 0,
        ..Default::default()
    };
    let o = land::ellipsoid_problem_element(
        2,
        1,
        land::ellipsoid_dims(1),
        land::Element::P2(crate::p2::VolumetricQuadrature::Full),
        Formulation::P1,
        1000.0,
        1,
        newton,
    )
    .unwrap();
    let (endo, epi) = (o.rows[0].value_mm, o.rows[1].value_mm);
    eprintln!("problem 2 level 1 P2: endo {endo} epi {epi}");
    for (v, q) in [(endo, "apex_endo_z"), (epi, "apex_epi_z")] {
        let (_, lo, hi) = land::reference(2, q).unwrap();
        assert!(v > lo && v < hi, "{q} = {v} outside [{lo}, {hi}]");
    }
    // the independent implementation (dolfinx, same discrete problem)
    assert!((endo - -26.585558).abs() < 1e-5 && (epi - -28.163483).abs() < 1e-5);
}

/// Land problem 3 at level 1 (1 440 tets, ANP, T_a 60 kPa and 15 kPa). Levels 2 and 3 give
/// -12.17 / -15.63 and -12.18 / -15.59 mm (docs/verification-mechanics.md; reference about -12.5 /
/// -15.5): level 1 must lie within 0.6 mm of the finest values, and contraction must lift the apex
/// (above its -17 / -20 mm reference position by more than 3.5 mm).
#[test]
fn land_problem3_coarse() {
    let o = land::ellipsoid_problem(
        3,
        1,
        land::problem3_dims(1),
        Formulation::AveragedNodalPressure,
        1000.0,
        20,
    )
    .unwrap();
    let (endo, epi) = (o.rows[0].value_mm, o.rows[1].value_mm);
    eprintln!("problem 3 level 1: endo {endo} epi {epi}");
    assert!((endo + 12.18).abs() < 0.6, "{endo}");
    assert!((epi + 15.59).abs() < 0.6, "{epi}");
    assert!(endo > -17.0 + 3.5 && epi > -20.0 + 3.5);
}

/// Newmark (beta 0.3, gamma 0.6) with Rayleigh damping against the exact solution of the semi-discrete
/// system in the small-strain limit. Start from the lowest eigenmode phi (K phi = w^2 M phi, inverse
/// iteration): the modal amplitude obeys q'' + (a1 + a2 w^2) q' + w^2 q = 0, q(0) = eps, q'(0) = 0.
/// gamma != 1/2 makes the scheme first order: halving dt must halve the error. Run underdamped
/// (a1 = 2 /s, a2 = 1e-4 s) and with the paper's values (overdamped for this beam).
#[test]
fn newmark_matches_damped_modal_oscillation() {
    use fem::solver::SparseLu;
    for (a1, a2, t_end) in [(2.0, 1e-4, 0.06), (500.0, 0.005, 0.02)] {
        let mesh = box_mesh([8, 1, 1], [10e-3, 1e-3, 1e-3], HexSplit::Six);
        let law = Law::NeoHooke(NeoHooke::new(1e4, 2e4));
        let bcs = Bcs {
            dirichlet: vec![(1, [true; 3])],
            pressure_surfaces: vec![],
            springs: None,
        };
        let mut c = cfg(law, Formulation::P1, bcs);
        c.dynamics = Dynamics {
            alpha1: a1,
            alpha2: a2,
            ..Dynamics::default()
        };
        c.newton.rtol = 1e-12;
        let mut p = MechanicsProblem::new(mesh.clone(), c.clone()).unwrap();
        let n = p.n_dofs();
        let loads = Loads {
            pressures: vec![],
            activation: Activation::None,
        };
        let (_, mut k) = p.tangent_raw(&vec![0.0; n], &loads).unwrap();
        let mut m = p.mass_matrix().to_vec();
        let fixed = p.fixed().to_vec();
        let pat = p.pattern().clone();
        fem::solver::apply_dirichlet(&pat, &mut k, None, &fixed, None);
        let k_free = k.clone();
        fem::solver::apply_dirichlet(&pat, &mut m, None, &fixed, None);
        for (d, f) in fixed.iter().enumerate() {
            if *f {
                let s = pat.find(d, d).unwrap();
                m[s] = 0.0;
            }
        }
        let mut lu = SparseLu::new(&pat).unwrap();
        lu.factor(&k).unwrap();
        let mut phi: Vec<f64> = (0..n).map(|i| if fixed[i] { 0.0 } else { 1.0 }).collect();
        let mut y = vec![0.0; n];
        for _ in 0..200 {
            pat.mul_vec(&m, &phi, &mut y);
            lu.solve_in_place(&mut y).unwrap();
            let mx = y.iter().fold(0.0f64, |a, b| a.max(b.abs()));
            phi = y.iter().map(|v| v / mx).collect();
        }
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        pat.mul_vec(&k_free, &phi, &mut y);
        let kk = dot(&phi, &y);
        pat.mul_vec(&m, &phi, &mut y);
        let mphi = y.clone();
        let mm = dot(&phi, &mphi);
        let w2 = kk / mm;
        let w = w2.sqrt();
        let cdamp = a1 + a2 * w2;
        let eps = 1e-9;
        let exact = |t: f64| {
            let disc = cdamp * cdamp / 4.0 - w2;
            if disc < 0.0 {
                let wd = (-disc).sqrt();
                let s = cdamp / 2.0;
                eps * (-s * t).exp() * ((wd * t).cos() + s / wd * (wd * t).sin())
            } else {
                let r1 = -cdamp / 2.0 + disc.sqrt();
                let r2 = -cdamp / 2.0 - disc.sqrt();
                eps * (r2 * (r1 * t).exp() - r1 * (r2 * t).exp()) / (r2 - r1)
            }
        };
        let mut errs = vec![];
        for nsteps in [200usize, 400] {
            let mut q = MechanicsProblem::new(mesh.clone(), c.clone()).unwrap();
            let u0: Vec<f64> = phi.iter().map(|v| eps * v).collect();
            let a0: Vec<f64> = u0.iter().map(|v| -w2 * v).collect();
            q.restore_state(&State {
                u: u0,
                v: vec![0.0; n],
                a: a0,
                t: 0.0,
                loads: loads.clone(),
            });
            let dt = t_end / nsteps as f64;
            let mut err: f64 = 0.0;
            for s in 1..=nsteps {
                q.newmark_step(dt, &loads).unwrap();
                let qt = dot(&mphi, &q.state().u) / mm;
                err = err.max((qt - exact(s as f64 * dt)).abs() / eps);
            }
            errs.push(err);
        }
        eprintln!("omega {w:.2} rad/s, c {cdamp:.2} /s: max rel errors {errs:?}");
        assert!(errs[0] < 0.05, "{errs:?}");
        let order = (errs[0] / errs[1]).log2();
        assert!(order > 0.8 && order < 1.3, "order {order} from {errs:?}");
    }
}

/// Pericardial springs (eq:boundcond) on a laterally confined column: top face clamped, bottom face
/// pulled by springs towards a plane delta below it. The deformation is uniaxial, F = diag(1, 1, l),
/// and equilibrium of the first Piola-Kirchhoff stress of eq:NH with the spring traction,
/// P_zz(l) = k g(delta - H (l - 1)), is a scalar equation solved here by bisection.
#[test]
fn springs_match_confined_column_solution() {
    let h = 1e-3;
    let mesh = box_mesh([2, 2, 2], [h, h, h], HexSplit::Six);
    let (mu, kappa, k, delta) = (2e3, 5e4, 1e7, 0.5e-3);
    let target = vec![
        [
            [-1e-2, -1e-2, -delta],
            [1e-2, -1e-2, -delta],
            [1e-2, 1e-2, -delta],
        ],
        [
            [-1e-2, -1e-2, -delta],
            [1e-2, 1e-2, -delta],
            [-1e-2, 1e-2, -delta],
        ],
    ];
    let springs = Springs {
        tag: 5,
        target,
        k,
        d_t: 0.1e-3,
        d_max: 8e-3,
    };
    let mut dir: Vec<(i32, [bool; 3])> = (1..=5).map(|t| (t, [true, true, false])).collect();
    dir.push((6, [true; 3]));
    let bcs = Bcs {
        dirichlet: dir,
        pressure_surfaces: vec![],
        springs: Some(springs.clone()),
    };
    let mut p = MechanicsProblem::new(
        mesh,
        cfg(
            Law::NeoHooke(NeoHooke::new(mu, kappa)),
            Formulation::P1,
            bcs,
        ),
    )
    .unwrap();
    p.solve_static(
        &Loads {
            pressures: vec![],
            activation: Activation::None,
        },
        1,
    )
    .unwrap();
    let a = p.mesh.nearest_node([0.5e-3, 0.5e-3, 0.0]);
    let l_fe = 1.0 - p.displacement(a)[2] / h; // bottom moves down by H (l - 1)
    let pzz = |l: f64| {
        let s = mu * l.powf(-2.0 / 3.0) * (1.0 - (2.0 + l * l) / (3.0 * l * l))
            + kappa * l * (l - 1.0) / (l * l);
        l * s
    };
    let f = |l: f64| pzz(l) - k * springs.gap(delta - h * (l - 1.0)).0;
    let (mut lo, mut hi) = (1.0, 1.5);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if f(mid) > 0.0 { hi = mid } else { lo = mid }
    }
    eprintln!("stretch FE {l_fe} analytic {lo}");
    assert!(lo > 1.01);
    assert!((l_fe - lo).abs() < 1e-8, "FE {l_fe} vs analytic {lo}");
}

/// The follower-pressure tangent on a surface with free edges (the problem 1 beam's loaded face)
/// is non-symmetric; its skew part (K - K^T)/2 matches central differences of the residual, so
/// the Krylov-corrected Newton solves with the true Jacobian.
#[test]
fn nonsymmetric_follower_pressure_tangent_matches_finite_differences() {
    let mesh = land::beam_mesh([4, 2, 2]);
    let z0 = mesh.boundary_tag("z0").unwrap();
    let x0 = mesh.boundary_tag("x0").unwrap();
    let bcs = Bcs {
        dirichlet: vec![(x0, [true; 3])],
        pressure_surfaces: vec![vec![z0]],
        springs: None,
    };
    let law = Law::Usyk(Usyk::guccione(2e3, 8.0, 2.0, 4.0, 2e4));
    let p = MechanicsProblem::new(mesh, cfg(law, Formulation::P1, bcs)).unwrap();
    let n = p.n_dofs();
    let u: Vec<f64> = (0..n).map(|i| 5e-5 * ((i as f64) * 0.77).sin()).collect();
    let loads = Loads {
        pressures: vec![2e3],
        activation: Activation::None,
    };
    let k = p
        .pattern()
        .to_matrix(&p.tangent_raw(&u, &loads).unwrap().1)
        .to_dense();
    let h = 1e-9;
    let mut fd = nalgebra::DMatrix::<f64>::zeros(n, n);
    for j in 0..n {
        let mut up = u.clone();
        up[j] += h;
        let mut um = u.clone();
        um[j] -= h;
        let rp = p.tangent_raw(&up, &loads).unwrap().0;
        let rm = p.tangent_raw(&um, &loads).unwrap().0;
        for i in 0..n {
            fd[(i, j)] = (rp[i] - rm[i]) / (2.0 * h);
        }
    }
    let (mut skew, mut skew_err) = (0.0f64, 0.0f64);
    for i in 0..n {
        for j in 0..n {
            skew = skew.max(0.5 * (k[(i, j)] - k[(j, i)]).abs());
            let s_fd = 0.5 * (fd[(i, j)] - fd[(j, i)]);
            skew_err = skew_err.max((0.5 * (k[(i, j)] - k[(j, i)]) - s_fd).abs());
        }
    }
    let mut kmax = 0.0f64;
    for i in 0..n {
        for j in 0..n {
            kmax = kmax.max(k[(i, j)].abs());
        }
    }
    eprintln!("max |K|: {kmax:e}, max |skew K|: {skew:e}, skew vs FD: {skew_err:e}");
    assert!(skew > 1e-4 * kmax, "the tangent should be non-symmetric");
    assert!(
        skew_err < 1e-4 * skew,
        "skew part vs FD: {skew_err:e} of {skew:e}"
    );
}

/// Exact Newton (LDL^T of the symmetric part preconditioning GMRES on the non-symmetric tangent)
/// on Land problem 1, level 2 (960 tets), full load in one step, against dolfinx 0.11 + PETSc
/// SNES (newtonls, basic line search, MUMPS) on the same mesh, law, penalty and tolerance
/// (tests/bench/dolfinx_land.py): the residual history of that independent code is matched
/// iteration by iteration, the rate is quadratic at the end, and tip_z agrees to 1e-9 mm.
#[test]
fn newton_history_matches_dolfinx_on_beam() {
    let newton = NewtonOptions {
        max_iter: 60,
        ..Default::default()
    };
    let o = land::problem1_with(2, land::beam_dims(2), Formulation::P1, 1000.0, 1, newton).unwrap();
    // dolfinx 0.11.0 (dolfinx-solver-real wheel, PETSc 3.25.5), |R| per SNES iteration (N)
    let peer = [
        4.105e-06, 8.347e-4, 4.513e-07, 1.155e-05, 2.226e-11, 2.18e-13, 1.099e-15,
    ];
    let peer_tip_z = 1.1261899798809956;
    let h = &o.report.histories[0];
    eprintln!("ours {h:?}\npeer {peer:?}");
    assert_eq!(o.report.load_steps, 1);
    assert_eq!(h.len(), peer.len(), "{h:?}");
    // down to 1e-9 of the largest residual the iterates agree to 1% (the last ones are round-off)
    for (a, b) in h.iter().zip(&peer).take(4) {
        assert!((a / b - 1.0).abs() < 0.01, "{h:?} vs {peer:?}");
    }
    assert!((h[4] / peer[4]).log10().abs() < 0.5, "{h:?} vs {peer:?}");
    let (r3, r4) = (h[3] / 8.347e-4, h[4] / 8.347e-4);
    assert!(
        r4.ln() / r3.ln() > 1.8,
        "rate {} in {h:?}",
        r4.ln() / r3.ln()
    );
    assert!(
        (o.rows[0].value_mm - peer_tip_z).abs() < 1e-9,
        "{}",
        o.rows[0].value_mm
    );
    assert!(o.report.krylov_iterations > 0 && o.report.factorizations == 6);
}

/// Lagged factorizations (GMRES preconditioned by the factorization of an earlier tangent) give
/// the same Newton iterates with fewer factorizations (Land problem 1, level 4, one load step).
#[test]
fn lagged_factorization_keeps_the_newton_iterates() {
    let run = |lag| {
        let newton = NewtonOptions {
            max_iter: 60,
            lagged_krylov_max: lag,
            ..Default::default()
        };
        land::problem1_with(4, [20, 2, 4], Formulation::P1, 1000.0, 1, newton).unwrap()
    };
    let (a, b) = (run(0), run(10));
    eprintln!(
        "fresh: {} its {} factorizations {:?}\nlagged: {} its {} factorizations {} products {:?}",
        a.report.iterations,
        a.report.factorizations,
        a.report.histories,
        b.report.iterations,
        b.report.factorizations,
        b.report.krylov_iterations,
        b.report.histories
    );
    assert_eq!(a.report.iterations, b.report.iterations);
    assert!(b.report.factorizations < a.report.factorizations);
    assert!((a.rows[0].value_mm - b.rows[0].value_mm).abs() < 1e-9);
}

/// The small box with its tets of centroid x < 1.4 mm in region 1 (law `l1`) and the others in
/// region 2 (law `l2`); region 1 active.
fn two_material_box(formulation: Formulation, l1: Law, l2: Law) -> MechanicsProblem {
    let mut mesh = box_mesh([3, 2, 2], [3e-3, 2e-3, 2e-3], HexSplit::Five);
    let s = 0.5f64.sqrt();
    uniform_fibres(&mut mesh, [s, s, 0.0], [-s, s, 0.0], [0.0, 0.0, 1.0]);
    for e in 0..mesh.n_tets() {
        let xc: f64 = mesh.tets[e]
            .iter()
            .map(|&a| mesh.nodes[a as usize][0])
            .sum::<f64>()
            / 4.0;
        mesh.regions[e] = if xc < 1.4e-3 { 1 } else { 2 };
    }
    let bcs = Bcs {
        dirichlet: vec![(1, [true; 3])],
        pressure_surfaces: vec![vec![5, 2]],
        springs: None,
    };
    let mut c = cfg(l1, formulation, bcs);
    c.materials.insert(
        2,
        Material {
            law: l2,
            density: 1082.0,
            active: None,
        },
    );
    MechanicsProblem::new(mesh, c).unwrap()
}

/// Softer in volume (kappa 5e4, as the basal pericardium) and stiffer (kappa 1e6, myocardium).
fn soft_and_stiff() -> (Law, Law) {
    (
        Law::NeoHooke(NeoHooke::new(2e3, 5e4)),
        Law::Usyk(Usyk::myocardium()),
    )
}

/// ANP with two regions of one law is the one-region problem, bit for bit (the per-material
/// patches change nothing inside one material).
#[test]
fn anp_patches_of_one_law_are_unchanged_bitwise() {
    for law in [
        Law::Usyk(Usyk::myocardium()),
        Law::NeoHooke(NeoHooke::new(2e3, 5e4)),
    ] {
        let one = small_box(Formulation::AveragedNodalPressure, law);
        let mut two = two_material_box(Formulation::AveragedNodalPressure, law, law);
        assert_eq!(two.anp_split_corners(), (0, 0, 0));
        // region 2 passive in `two`: compare passive states
        two.set_activation_times(vec![f64::INFINITY; two.mesh.n_tets()])
            .unwrap();
        let n = one.n_dofs();
        let u: Vec<f64> = (0..n).map(|i| 2e-4 * ((i as f64) * 1.7).sin()).collect();
        let loads = Loads {
            pressures: vec![2e3],
            activation: Activation::None,
        };
        let (r1, k1) = one.tangent_raw(&u, &loads).unwrap();
        let (r2, k2) = two.tangent_raw(&u, &loads).unwrap();
        assert!(r1 == r2 && k1 == k2, "{law:?}: not bitwise equal");
    }
}

/// Under a homogeneous deformation every tet of a two-law box has the same J, so with patches per
/// law each tet's volumetric stress is its own law's U_e'(J): the ANP forces must equal those of
/// P1 (the element's own J) to round-off. A patch mixing the two laws (kappa 5e4 and 1e6 averaged
/// at the interface nodes) fails this by the kappa jump.
#[test]
fn anp_patches_do_not_mix_laws() {
    let (l1, l2) = soft_and_stiff();
    let anp = two_material_box(Formulation::AveragedNodalPressure, l1, l2);
    let p1 = two_material_box(Formulation::P1, l1, l2);
    let (tets, corners, nodes) = anp.anp_split_corners();
    eprintln!("split tets {tets}, corners {corners}, interface nodes {nodes}");
    assert!(tets > 0 && corners > 0 && nodes > 0);
    let f = nalgebra::Matrix3::new(1.02, 0.01, 0.0, 0.0, 0.99, 0.005, 0.003, 0.0, 1.03);
    let mut u = vec![0.0; anp.n_dofs()];
    for (a, x) in anp.mesh.nodes.iter().enumerate() {
        let x = nalgebra::Vector3::from(*x);
        let y = f * x - x;
        u[3 * a..3 * a + 3].copy_from_slice(y.as_slice());
    }
    let loads = Loads {
        pressures: vec![0.0],
        activation: Activation::None,
    };
    let (ra, _) = anp.tangent_raw(&u, &loads).unwrap();
    let (rp, _) = p1.tangent_raw(&u, &loads).unwrap();
    let rmax = rp.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let mut err: f64 = 0.0;
    for a in 0..anp.mesh.n_nodes() {
        for i in 0..3 {
            err = err.max((ra[4 * a + i] - rp[3 * a + i]).abs());
        }
    }
    eprintln!("homogeneous F: max |r_ANP - r_P1| {err:e} of {rmax:e}");
    assert!(rmax > 0.0 && err < 1e-9 * rmax, "{err:e} vs {rmax:e}");
}

/// The residual of ANP with per-law patches is the gradient of its energy, written here
/// independently: W = sum_e V_e W_dev(C_e) + sum_a V_a U_a(v_a / V_a) over each node's patch (the
/// adjacent tets of the law with the largest volume at the node) + sum of (V_e / 4) U_e(J_e) over
/// the corners left out; with the stabilization theta, a share theta of each corner in a patch
/// stays on the tet's J too. Central differences of W against the residual (passive, no
/// pressure), and the assembled tangent against central differences of the residual (active,
/// pressure), for theta 0 and 0.1.
#[test]
fn anp_two_law_residual_is_the_energy_gradient_and_tangent_exact() {
    for theta in [0.0, 0.1] {
        anp_two_law_energy_and_tangent(theta);
    }
}

fn anp_two_law_energy_and_tangent(theta: f64) {
    let (l1, l2) = soft_and_stiff();
    let mut p = two_material_box(Formulation::AveragedNodalPressure, l1, l2);
    p.set_anp_stabilization(theta).unwrap();
    let mesh = p.mesh.clone();
    let law_of = |e: usize| if mesh.regions[e] == 1 { l1 } else { l2 };
    let frame = {
        let fr = mesh.fibres.as_ref().unwrap();
        crate::tensor::M3::from_columns(&[fr.f0[0].into(), fr.s0[0].into(), fr.n0[0].into()])
    };
    let nn = mesh.n_nodes();
    let pos = |u: &[f64], a: usize| {
        nalgebra::Vector3::from(mesh.nodes[a])
            + nalgebra::Vector3::new(u[3 * a], u[3 * a + 1], u[3 * a + 2])
    };
    let zero = vec![0.0; 3 * nn];
    let vol = |u: &[f64], e: usize| {
        let x = mesh.tets[e].map(|a| pos(u, a as usize));
        (x[1] - x[0]).cross(&(x[2] - x[0])).dot(&(x[3] - x[0])) / 6.0
    };
    // node's law: region with the larger adjacent volume (1 on a tie)
    let mut by_region = vec![[0.0f64; 2]; nn];
    for e in 0..mesh.n_tets() {
        for &a in &mesh.tets[e] {
            by_region[a as usize][(mesh.regions[e] - 1) as usize] += vol(&zero, e);
        }
    }
    let node_region: Vec<i32> = by_region
        .iter()
        .map(|v| if v[1] > v[0] { 2 } else { 1 })
        .collect();
    let energy = |u: &[f64]| -> f64 {
        let mut w = 0.0;
        let mut vref = vec![0.0; nn];
        let mut vcur = vec![0.0; nn];
        for e in 0..mesh.n_tets() {
            let (v0, v) = (vol(&zero, e), vol(u, e));
            let x0 = mesh.tets[e].map(|a| nalgebra::Vector3::from(mesh.nodes[a as usize]));
            let x = mesh.tets[e].map(|a| pos(u, a as usize));
            let dx0 =
                crate::tensor::M3::from_columns(&[x0[1] - x0[0], x0[2] - x0[0], x0[3] - x0[0]]);
            let dx = crate::tensor::M3::from_columns(&[x[1] - x[0], x[2] - x[0], x[3] - x[0]]);
            let f = dx * dx0.try_inverse().unwrap();
            let law = law_of(e);
            w += v0 * law.deviatoric_part().energy(&(f.transpose() * f), &frame);
            for &a in &mesh.tets[e] {
                if node_region[a as usize] == mesh.regions[e] {
                    vref[a as usize] += (1.0 - theta) * v0 / 4.0;
                    vcur[a as usize] += (1.0 - theta) * v / 4.0;
                    w += theta * v0 / 4.0 * law.volumetric().unwrap().eval(v / v0).0;
                } else {
                    w += v0 / 4.0 * law.volumetric().unwrap().eval(v / v0).0;
                }
            }
        }
        for a in 0..nn {
            let law = if node_region[a] == 1 { l1 } else { l2 };
            w += vref[a] * law.volumetric().unwrap().eval(vcur[a] / vref[a]).0;
        }
        w
    };
    let n = p.n_dofs();
    let u: Vec<f64> = (0..n).map(|i| 2e-4 * ((i as f64) * 1.7).sin()).collect();
    let passive = Loads {
        pressures: vec![0.0],
        activation: Activation::None,
    };
    let (r, _) = p.tangent_raw(&u, &passive).unwrap();
    let rmax = (0..n).fold(0.0f64, |m, i| m.max(r[4 * (i / 3) + i % 3].abs()));
    let h = 1e-9;
    let mut err: f64 = 0.0;
    for j in 0..n {
        let (mut up, mut um) = (u.clone(), u.clone());
        up[j] += h;
        um[j] -= h;
        let fd = (energy(&up) - energy(&um)) / (2.0 * h);
        err = err.max((fd - r[4 * (j / 3) + j % 3]).abs());
    }
    eprintln!("theta {theta}: dW/du: max err {err:e} of {rmax:e}");
    assert!(err < 1e-5 * rmax, "{err:e} vs {rmax:e}");
    // the tangent (condensed over the nodal pressures) against central differences of R
    p.set_activation_times(vec![0.0; p.mesh.n_tets()]).unwrap();
    let loads = Loads {
        pressures: vec![2e3],
        activation: Activation::Time(0.15),
    };
    let (_, k) = p.tangent_raw(&u, &loads).unwrap();
    let ds = p.pattern().to_matrix(&k).to_dense();
    let dense = nalgebra::DMatrix::<f64>::from_fn(n, n, |i, j| {
        let (si, sj) = (4 * (i / 3) + i % 3, 4 * (j / 3) + j % 3);
        let mut v = ds[(si, sj)];
        for a in 0..nn {
            let pa = 4 * a + 3;
            v -= ds[(si, pa)] * ds[(pa, sj)] / ds[(pa, pa)];
        }
        v
    });
    let kmax = dense.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    let mut kerr: f64 = 0.0;
    for j in 0..n {
        let (mut up, mut um) = (u.clone(), u.clone());
        up[j] += h;
        um[j] -= h;
        let rp = p.tangent_raw(&up, &loads).unwrap().0;
        let rm = p.tangent_raw(&um, &loads).unwrap().0;
        for i in 0..n {
            let fd = (rp[4 * (i / 3) + i % 3] - rm[4 * (i / 3) + i % 3]) / (2.0 * h);
            kerr = kerr.max((fd - dense[(i, j)]).abs());
        }
    }
    eprintln!("theta {theta}: tangent: max err {kerr:e} of {kmax:e}");
    assert!(kerr < 1e-5 * kmax, "{kerr:e} vs {kmax:e}");
}

/// The stabilization is refused outside [0, 1) and without ANP; theta = 0 is plain ANP bit for bit.
#[test]
fn anp_stabilization_bounds_and_zero() {
    let law = Law::Usyk(Usyk::myocardium());
    let mut p = small_box(Formulation::AveragedNodalPressure, law);
    assert!(p.set_anp_stabilization(1.0).is_err());
    assert!(p.set_anp_stabilization(-0.1).is_err());
    assert!(p.set_anp_stabilization(f64::NAN).is_err());
    assert!(
        small_box(Formulation::P1, law)
            .set_anp_stabilization(0.1)
            .is_err()
    );
    let n = p.n_dofs();
    let u: Vec<f64> = (0..n).map(|i| 2e-4 * ((i as f64) * 1.3).cos()).collect();
    let loads = Loads {
        pressures: vec![2e3],
        activation: Activation::None,
    };
    let before = p.tangent_raw(&u, &loads).unwrap();
    p.set_anp_stabilization(0.3).unwrap();
    assert!(p.tangent_raw(&u, &loads).unwrap() != before);
    p.set_anp_stabilization(0.0).unwrap();
    assert!(p.tangent_raw(&u, &loads).unwrap() == before);
}

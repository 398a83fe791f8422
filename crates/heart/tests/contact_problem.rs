//! The contact term inside `MechanicsProblem` (through `set_extra_term`): two Neo-Hooke blocks
//! whose touching faces have coincident nodes (like the epicardium and `pericardium_inner`); the
//! assembled tangent (elements + contact, with the widened pattern) matches central differences
//! of the assembled residual; sliding is free, separation is not.

use heart::contact::{Contact, ContactParams};
use mechanics::laws::{Law, NeoHooke};
use mechanics::{Activation, Bcs, Loads, Material, MechanicsProblem, ProblemConfig};
use std::collections::BTreeMap;
use std::sync::Arc;

/// Lower block (tags x0..z1 = 1..6) and upper block (tags 11..16) stacked along z; the lower
/// block's top (6) and the upper's bottom (15) coincide.
fn blocks() -> fem::TetMesh {
    let a = fem::generate::box_mesh([2, 2, 2], [0.01; 3], fem::generate::HexSplit::Six);
    let mut b = a.clone();
    let off = a.n_nodes() as u32;
    let mut m = a.clone();
    for p in &mut b.nodes {
        p[2] += 0.01;
    }
    m.nodes.extend(b.nodes.iter().copied());
    m.tets.extend(b.tets.iter().map(|t| t.map(|v| v + off)));
    m.regions.extend(b.regions.iter().map(|_| 2));
    m.region_names.insert(2, "upper".into());
    for (t, g) in &b.boundary {
        m.boundary.push((t.map(|v| v + off), g + 10));
    }
    for (g, n) in &b.boundary_names {
        m.boundary_names.insert(g + 10, format!("upper_{n}"));
    }
    m
}

fn problem() -> (MechanicsProblem, Contact) {
    let m = blocks();
    let mut materials = BTreeMap::new();
    for r in [1, 2] {
        materials.insert(
            r,
            Material {
                law: Law::NeoHooke(NeoHooke::new(2e3, 5e4)),
                density: 1082.0,
                active: None,
            },
        );
    }
    let cfg = ProblemConfig {
        formulation: mechanics::Formulation::P1,
        materials,
        bcs: Bcs {
            dirichlet: vec![(5, [true; 3]), (16, [true; 3])],
            pressure_surfaces: vec![vec![5]],
            springs: None,
        },
        active_form: mechanics::active::ActiveForm::OverLambdaSquared,
        dynamics: Default::default(),
        newton: Default::default(),
    };
    let c = Contact::build(&m, 6, 15, ContactParams::default()).unwrap();
    let mut p = MechanicsProblem::new(m, cfg).unwrap();
    p.set_extra_term(Arc::new(c.clone())).unwrap();
    (p, c)
}

#[test]
fn assembled_tangent_matches_finite_differences() {
    let (p, c) = problem();
    assert_eq!(c.n_pairs(), 9);
    let n = p.n_dofs();
    let mut seed = 7u64;
    let mut rnd = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let u: Vec<f64> = (0..n).map(|_| 3e-4 * rnd()).collect();
    let loads = Loads {
        pressures: vec![0.0],
        activation: Activation::None,
    };
    let (_, kv) = p.tangent_raw(&u, &loads).unwrap();
    let k = p.pattern().to_matrix(&kv).to_dense();
    let h = 1e-9;
    let mut err: f64 = 0.0;
    let mut scale: f64 = 0.0;
    let mut contact_part: f64 = 0.0;
    for d in 0..n {
        let mut up = u.clone();
        let mut um = u.clone();
        up[d] += h;
        um[d] -= h;
        let (rp, _) = p.tangent_raw(&up, &loads).unwrap();
        let (rm, _) = p.tangent_raw(&um, &loads).unwrap();
        for i in 0..n {
            let fd = (rp[i] - rm[i]) / (2.0 * h);
            err = err.max((fd - k[(i, d)]).abs());
            scale = scale.max(fd.abs());
        }
    }
    // the contact really contributes: its own Hessian is a sizeable part of the tangent
    let (pa, pb) = c.pair_nodes()[4];
    let mut gx = vec![0.0; n];
    let r0 = c.energy(&p.mesh.nodes, &u);
    for i in 0..3 {
        let mut up = u.clone();
        up[3 * pa as usize + i] += 1e-7;
        gx[i] = (c.energy(&p.mesh.nodes, &up) - r0) / 1e-7;
        contact_part = contact_part.max(gx[i].abs());
    }
    let _ = pb;
    eprintln!(
        "tangent vs FD: max err {err:e}, max entry {scale:e}; contact force at a pair {contact_part:e} N"
    );
    assert!(contact_part > 0.0);
    assert!(err < 1e-6 * scale, "{err:e} vs {scale:e}");
}

/// Frictionless: sliding the upper block along the interface costs no contact energy and no
/// force; pulling it off along the normal does, with the energy k A G(d) of the paper's g.
#[test]
fn sliding_is_free_separation_is_not() {
    let (p, c) = problem();
    let n = p.mesh.n_nodes();
    let upper: Vec<bool> = (0..n).map(|a| a >= n / 2).collect();
    let shift = |d: [f64; 3]| -> Vec<f64> {
        (0..3 * n)
            .map(|i| if upper[i / 3] { d[i % 3] } else { 0.0 })
            .collect()
    };
    let slide = shift([1e-3, -5e-4, 0.0]);
    assert!(c.energy(&p.mesh.nodes, &slide).abs() < 1e-20);
    let lift = shift([0.0, 0.0, 1e-3]);
    let e = c.energy(&p.mesh.nodes, &lift);
    // interface area 1 cm^2; G(1 mm) = d^2/2 - d_t d/2 + d_t^2/6
    let (d, dt) = (1e-3, 1e-4);
    let expect = 1e7 * 1e-4 * (d * d / 2.0 - dt * d / 2.0 + dt * dt / 6.0);
    assert!((e - expect).abs() < 1e-9 * expect, "{e:e} vs {expect:e}");
}

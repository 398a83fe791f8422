//! Mesh generators for the benchmark geometries (Land et al. 2015, docs/benchmarks.md):
//!
//! * [`box_mesh`]: structured box of nx x ny x nz hexahedra, each split into 6 tets (Kuhn/Freudenthal,
//!   translation invariant, hence conforming) or 5 tets (alternating parity so that face diagonals
//!   match). Faces tagged x0=1, x1=2, y0=3, y1=4, z0=5, z1=6 (names "x0" ... "z1"), region 1 "box".
//! * [`land_ellipsoid`]: the truncated ellipsoid of Land problems 2 and 3 from prolate spheroidal
//!   coordinates, x = r_s(t) sin u cos v, y = r_s(t) sin u sin v, z = r_l(t) cos u with
//!   r_s = 7 + 3t mm, r_l = 17 + 3t mm, t in [0, 1] transmural, u in [-pi, u_base(t)],
//!   u_base = -arccos(5 / r_l) (so the base is the plane z = 5 mm). The structured (t, u, v) grid is
//!   Kuhn-split; at the apex (u = -pi) the ring of nodes collapses to one node per t layer and the
//!   degenerate tets are dropped (3 of the 6 survive, they tile the apical wedge). Fibres per tet at
//!   the cell centre: alpha(t) linear from alpha_endo to alpha_epi, f0 = sin(alpha) e_u + cos(alpha) e_v,
//!   n0 the transmural normal e_u x e_v, s0 = n0 x f0. Tags: boundary 1 "endo", 2 "epi", 3 "base",
//!   region 1 "myocardium". Output in metres.

use crate::mesh::{FibreFrame, TetMesh, cross, dot};
use std::f64::consts::PI;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HexSplit {
    Five,
    Six,
}

/// The 6 Kuhn tets of the unit cube: vertex = sum of the first k axis steps of a permutation.
fn kuhn_tets() -> [[[usize; 3]; 4]; 6] {
    let perms = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut out = [[[0usize; 3]; 4]; 6];
    for (p, perm) in perms.iter().enumerate() {
        let mut v = [0usize; 3];
        out[p][0] = v;
        for (s, &ax) in perm.iter().enumerate() {
            v[ax] = 1;
            out[p][s + 1] = v;
        }
    }
    out
}

/// Structured box [0, size] split into hexes and then tets. Lengths in metres.
pub fn box_mesh(n: [usize; 3], size: [f64; 3], split: HexSplit) -> TetMesh {
    let [nx, ny, nz] = n;
    assert!(nx > 0 && ny > 0 && nz > 0);
    let id = |i: usize, j: usize, k: usize| (i + (nx + 1) * (j + (ny + 1) * k)) as u32;
    let mut nodes = Vec::with_capacity((nx + 1) * (ny + 1) * (nz + 1));
    for k in 0..=nz {
        for j in 0..=ny {
            for i in 0..=nx {
                nodes.push([
                    size[0] * i as f64 / nx as f64,
                    size[1] * j as f64 / ny as f64,
                    size[2] * k as f64 / nz as f64,
                ]);
            }
        }
    }
    let mut tets = Vec::new();
    let kuhn = kuhn_tets();
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let c = |d: [usize; 3]| id(i + d[0], j + d[1], k + d[2]);
                match split {
                    HexSplit::Six => {
                        for t in &kuhn {
                            tets.push(t.map(c));
                        }
                    }
                    HexSplit::Five => {
                        let even = (i + j + k) % 2 == 0;
                        let odd_v = [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]];
                        let even_v = [[0, 0, 0], [1, 1, 0], [1, 0, 1], [0, 1, 1]];
                        let (center, corners) = if even {
                            (odd_v, even_v)
                        } else {
                            (even_v, odd_v)
                        };
                        tets.push(center.map(c));
                        for corner in corners {
                            let nb = |ax: usize| {
                                let mut d = corner;
                                d[ax] = 1 - d[ax];
                                d
                            };
                            tets.push([c(corner), c(nb(0)), c(nb(1)), c(nb(2))]);
                        }
                    }
                }
            }
        }
    }
    let mut mesh = TetMesh {
        regions: vec![1; tets.len()],
        nodes,
        tets,
        ..Default::default()
    };
    mesh.fix_orientation();
    mesh.region_names.insert(1, "box".into());
    for (t, name) in ["x0", "x1", "y0", "y1", "z0", "z1"].iter().enumerate() {
        mesh.boundary_names.insert(t as i32 + 1, name.to_string());
    }
    let tol = 1e-9 * size.iter().cloned().fold(0.0, f64::max);
    mesh.tag_exterior_faces(|m, f| {
        let p = f.map(|v| m.nodes[v as usize]);
        for ax in 0..3 {
            if p.iter().all(|q| q[ax].abs() < tol) {
                return Some(2 * ax as i32 + 1);
            }
            if p.iter().all(|q| (q[ax] - size[ax]).abs() < tol) {
                return Some(2 * ax as i32 + 2);
            }
        }
        None
    });
    mesh
}

/// Set the same fibre frame on every tet.
pub fn uniform_fibres(mesh: &mut TetMesh, f0: [f64; 3], s0: [f64; 3], n0: [f64; 3]) {
    let n = mesh.n_tets();
    mesh.fibres = Some(FibreFrame {
        f0: vec![f0; n],
        s0: vec![s0; n],
        n0: vec![n0; n],
    });
}

/// The Land problem 2/3 ellipsoid and its benchmark points.
#[derive(Debug, Clone)]
pub struct LandEllipsoid {
    pub mesh: TetMesh,
    /// Node at (0, 0, -17) mm.
    pub endo_apex: usize,
    /// Node at (0, 0, -20) mm.
    pub epi_apex: usize,
    /// Nodes of the endocardial meridian v = 0 from apex to base (the benchmark's line plot).
    pub endo_meridian: Vec<usize>,
    /// Nodes of the epicardial meridian v = 0 from apex to base.
    pub epi_meridian: Vec<usize>,
}

/// Where the fibre frame of a tet is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FibreSampling {
    /// at the centre of the (t, u, v) cell: the 6 tets of a cell share one frame (with one cell
    /// across the wall every fibre gets the mid-wall angle)
    CellCentre,
    /// at each tet's own centroid in (t, u, v): three transmural angles per cell
    TetCentroid,
}

/// Land et al. 2015 truncated ellipsoid with `n_t` elements through the wall, `n_u` from apex to
/// base, `n_v` around. About 6 n_t n_u n_v tets. Fibre angles in degrees (problem 3: +90, -90),
/// evaluated at the cell centres ([`land_ellipsoid_sampled`] chooses).
pub fn land_ellipsoid(
    n_t: usize,
    n_u: usize,
    n_v: usize,
    alpha_endo_deg: f64,
    alpha_epi_deg: f64,
) -> LandEllipsoid {
    land_ellipsoid_sampled(
        n_t,
        n_u,
        n_v,
        alpha_endo_deg,
        alpha_epi_deg,
        FibreSampling::CellCentre,
    )
}

/// [`land_ellipsoid`] with the fibre frame evaluated as `sampling` says.
pub fn land_ellipsoid_sampled(
    n_t: usize,
    n_u: usize,
    n_v: usize,
    alpha_endo_deg: f64,
    alpha_epi_deg: f64,
    sampling: FibreSampling,
) -> LandEllipsoid {
    assert!(n_t >= 1 && n_u >= 1 && n_v >= 3);
    let mm = 1e-3;
    let rs = |t: f64| (7.0 + 3.0 * t) * mm;
    let rl = |t: f64| (17.0 + 3.0 * t) * mm;
    let ub = |t: f64| -(5.0 * mm / rl(t)).acos();
    let uu = |t: f64, s: f64| -PI + s * (ub(t) + PI);
    let pos = |t: f64, u: f64, v: f64| {
        [
            rs(t) * u.sin() * v.cos(),
            rs(t) * u.sin() * v.sin(),
            rl(t) * u.cos(),
        ]
    };
    let n_apex = n_t + 1;
    let node = |i: usize, j: usize, k: usize| -> u32 {
        if j == 0 {
            i as u32
        } else {
            (n_apex + (i * n_u + (j - 1)) * n_v + k % n_v) as u32
        }
    };
    let mut nodes = vec![[0.0; 3]; n_apex + (n_t + 1) * n_u * n_v];
    let mut ti = vec![0usize; nodes.len()];
    let mut sj = vec![0usize; nodes.len()];
    for i in 0..=n_t {
        let t = i as f64 / n_t as f64;
        nodes[i] = [0.0, 0.0, -rl(t)];
        ti[i] = i;
        for j in 1..=n_u {
            for k in 0..n_v {
                let id = node(i, j, k) as usize;
                let v = 2.0 * PI * k as f64 / n_v as f64;
                let mut p = pos(t, uu(t, j as f64 / n_u as f64), v);
                if j == n_u {
                    p[2] = 5.0 * mm; // exact base plane
                }
                nodes[id] = p;
                ti[id] = i;
                sj[id] = j;
            }
        }
    }
    let kuhn = kuhn_tets();
    let mut tets = Vec::new();
    let (mut f0, mut s0, mut n0) = (Vec::new(), Vec::new(), Vec::new());
    let unit = |a: [f64; 3]| {
        let l = dot(a, a).sqrt();
        [a[0] / l, a[1] / l, a[2] / l]
    };
    for i in 0..n_t {
        for j in 0..n_u {
            for k in 0..n_v {
                // fibre frame at (i + dt, j + du, k + dv) in cell units
                let frame = |dt: f64, du: f64, dv: f64| {
                    let t = (i as f64 + dt) / n_t as f64;
                    let u = uu(t, (j as f64 + du) / n_u as f64);
                    let v = 2.0 * PI * (k as f64 + dv) / n_v as f64;
                    let eu = unit([
                        rs(t) * u.cos() * v.cos(),
                        rs(t) * u.cos() * v.sin(),
                        -rl(t) * u.sin(),
                    ]);
                    let ev = unit([-rs(t) * u.sin() * v.sin(), rs(t) * u.sin() * v.cos(), 0.0]);
                    let alpha =
                        (alpha_endo_deg + (alpha_epi_deg - alpha_endo_deg) * t).to_radians();
                    let f = unit([
                        alpha.sin() * eu[0] + alpha.cos() * ev[0],
                        alpha.sin() * eu[1] + alpha.cos() * ev[1],
                        alpha.sin() * eu[2] + alpha.cos() * ev[2],
                    ]);
                    let nn = unit(cross(eu, ev));
                    let s = unit(cross(nn, f));
                    (f, s, nn)
                };
                for kt in &kuhn {
                    let tet = kt.map(|d| node(i + d[0], j + d[1], k + d[2]));
                    let mut sorted = tet;
                    sorted.sort_unstable();
                    if sorted.windows(2).any(|w| w[0] == w[1]) {
                        continue;
                    }
                    let c = |m: usize| match sampling {
                        FibreSampling::TetCentroid => {
                            kt.iter().map(|d| d[m] as f64).sum::<f64>() / 4.0
                        }
                        FibreSampling::CellCentre => 0.5,
                    };
                    let (f, s, nn) = frame(c(0), c(1), c(2));
                    tets.push(tet);
                    f0.push(f);
                    s0.push(s);
                    n0.push(nn);
                }
            }
        }
    }
    let mut mesh = TetMesh {
        regions: vec![1; tets.len()],
        nodes,
        tets,
        ..Default::default()
    };
    mesh.fix_orientation();
    mesh.fibres = Some(FibreFrame { f0, s0, n0 });
    mesh.region_names.insert(1, "myocardium".into());
    mesh.boundary_names.insert(1, "endo".into());
    mesh.boundary_names.insert(2, "epi".into());
    mesh.boundary_names.insert(3, "base".into());
    mesh.tag_exterior_faces(|_, f| {
        let f = f.map(|v| v as usize);
        if f.iter().all(|&v| ti[v] == 0) {
            Some(1)
        } else if f.iter().all(|&v| ti[v] == n_t) {
            Some(2)
        } else if f.iter().all(|&v| sj[v] == n_u) {
            Some(3)
        } else {
            None
        }
    });
    let meridian = |i: usize| (0..=n_u).map(|j| node(i, j, 0) as usize).collect();
    LandEllipsoid {
        endo_apex: 0,
        epi_apex: n_t,
        endo_meridian: meridian(0),
        epi_meridian: meridian(n_t),
        mesh,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Helix angle of each tet against the circumferential direction at its physical centroid:
    /// one cell across the wall (+90 -> -90 deg) gives 0 deg everywhere at the cell centre, and
    /// the three transmural centroid levels t = 1/4, 1/2, 3/4 (45, 0, -45 deg) per tet.
    #[test]
    fn tet_centroid_sampling_resolves_the_transmural_helix() {
        for (sampling, want) in [
            (FibreSampling::CellCentre, vec![0.0]),
            (FibreSampling::TetCentroid, vec![0.0, 45.0]),
        ] {
            let e = land_ellipsoid_sampled(1, 8, 32, 90.0, -90.0, sampling);
            let fr = e.mesh.fibres.as_ref().unwrap();
            let mut seen = Vec::new();
            for (k, t) in e.mesh.tets.iter().enumerate() {
                let c = t.iter().fold([0.0; 3], |a, &v| {
                    let x = e.mesh.nodes[v as usize];
                    [a[0] + x[0] / 4.0, a[1] + x[1] / 4.0, a[2] + x[2] / 4.0]
                });
                let r = (c[0] * c[0] + c[1] * c[1]).sqrt();
                if c[2] > -5e-3 || r < 4e-3 {
                    continue; // near the apex the cell is degenerate
                }
                let ev = [-c[1] / r, c[0] / r, 0.0];
                let cosa = dot(fr.f0[k], ev).abs().min(1.0);
                let a = cosa.acos().to_degrees();
                assert!(
                    want.iter().any(|w| (a - w).abs() < 6.0),
                    "{sampling:?}: tet {k} angle {a}"
                );
                seen.push(a);
            }
            for w in &want {
                assert!(seen.iter().any(|a| (a - w).abs() < 6.0), "{sampling:?} {w}");
            }
        }
    }

    #[test]
    fn box_meshes_are_valid_and_fully_tagged() {
        for split in [HexSplit::Five, HexSplit::Six] {
            let m = box_mesh([3, 2, 4], [1.0, 2.0, 0.5], split);
            m.validate().unwrap();
            let per = if split == HexSplit::Six { 6 } else { 5 };
            assert_eq!(m.n_tets(), 24 * per);
            assert!((m.volume() - 1.0).abs() < 1e-12);
            // every exterior face tagged, 2 triangles per boundary quad
            assert_eq!(m.boundary.len(), m.exterior_faces().len());
            assert_eq!(m.boundary.len(), 2 * 2 * (3 * 2 + 3 * 4 + 2 * 4));
        }
    }

    /// The exact volume of the truncated ellipsoidal shell is the difference of two truncated
    /// spheroid volumes, V(a, c) = pi a^2 (z_b^3 / (3 c^2) - z_b + ... ); we integrate
    /// pi a^2 (1 - z^2 / c^2) from -c to 5 mm in closed form. The P1 mesh volume converges to it.
    #[test]
    fn ellipsoid_is_valid_tagged_and_converges_to_exact_volume() {
        let cap = |a: f64, c: f64| {
            let zb = 5e-3;
            std::f64::consts::PI * a * a * ((zb + c) - (zb.powi(3) + c.powi(3)) / (3.0 * c * c))
        };
        let exact = cap(10e-3, 20e-3) - cap(7e-3, 17e-3);
        let mut errs = vec![];
        for n in [1usize, 2] {
            let e = land_ellipsoid(2 * n, 8 * n, 12 * n, 90.0, -90.0);
            e.mesh.validate().unwrap();
            assert_eq!(
                e.mesh.boundary.len(),
                e.mesh.exterior_faces().len(),
                "untagged exterior face"
            );
            assert!((e.mesh.nodes[e.endo_apex][2] + 17e-3).abs() < 1e-15);
            assert!((e.mesh.nodes[e.epi_apex][2] + 20e-3).abs() < 1e-15);
            errs.push((e.mesh.volume() - exact).abs() / exact);
        }
        // inscribed polyhedra: second-order convergence of the volume in h
        assert!(errs[1] < errs[0] / 3.0, "{errs:?}");
        assert!(errs[1] < 0.03, "{errs:?}");
    }
}

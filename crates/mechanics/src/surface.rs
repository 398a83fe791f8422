//! Surface terms on tagged boundary triangles, in the current configuration x = X + u.
//!
//! **Follower pressure** (eq:pressurebc): the traction J p F^{-T} N dA = p n da acts against the
//! outward normal of the solid, f_ext = -p A / 3 at each vertex of a flat triangle with area vector
//! A = 1/2 (x2 - x1) x (x3 - x1). Its exact linearization is dA/dx1 = 1/2 [x3 - x2]_x,
//! dA/dx2 = 1/2 [x1 - x3]_x, dA/dx3 = 1/2 [x2 - x1]_x ([w]_x d = w x d).
//!
//! **Cavity volume** (docs/design.md section 4): V = 1/3 closed-surface integral of x . n over the
//! endocardium (normal out of the cavity, i.e. into the solid) plus lids over its openings. A flat
//! triangle contributes 1/6 x1 . (x2 x x3). Each opening (a loop of boundary edges of the tagged
//! surface) is closed by a fan of triangles to the mean of its loop nodes, so V and its exact
//! derivative dV/dx depend only on surface nodes: d/dx1 = 1/6 x2 x x3 (cyclic), the fan centre
//! c = mean(loop) passes its derivative 1/m to every loop node.

use nalgebra::Vector3;
use std::collections::HashMap;

pub type V3 = Vector3<f64>;

/// Current position of node a.
#[inline]
pub fn pos(x0: &[[f64; 3]], u: &[f64], a: u32) -> V3 {
    let a = a as usize;
    V3::new(
        x0[a][0] + u[3 * a],
        x0[a][1] + u[3 * a + 1],
        x0[a][2] + u[3 * a + 2],
    )
}

/// Skew matrix [w]_x with [w]_x d = w x d.
pub fn skew(w: &V3) -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::new(0.0, -w[2], w[1], w[2], 0.0, -w[0], -w[1], w[0], 0.0)
}

/// Area vector of a triangle and its derivatives with respect to the three vertices.
pub fn area_vector(x: [V3; 3]) -> (V3, [nalgebra::Matrix3<f64>; 3]) {
    let a = (x[1] - x[0]).cross(&(x[2] - x[0])) * 0.5;
    let d = [
        skew(&((x[2] - x[1]) * 0.5)),
        skew(&((x[0] - x[2]) * 0.5)),
        skew(&((x[1] - x[0]) * 0.5)),
    ];
    (a, d)
}

/// A closed cavity: the tagged triangles (oriented out of the solid, as in the mesh) plus the fan
/// lids of their boundary loops.
#[derive(Debug, Clone)]
pub struct Cavity {
    pub tris: Vec<[u32; 3]>,
    /// Each loop: its nodes and its lid triangles (centre, i, j) written as (i, j) pairs, oriented so
    /// the lid normal points out of the cavity.
    pub lids: Vec<(Vec<u32>, Vec<(u32, u32)>)>,
}

impl Cavity {
    pub fn new(tris: Vec<[u32; 3]>) -> Self {
        // boundary edges: directed edges (i -> j) of the solid-oriented triangles whose reverse is absent
        let mut count: HashMap<(u32, u32), i32> = HashMap::new();
        for t in &tris {
            for k in 0..3 {
                let (i, j) = (t[k], t[(k + 1) % 3]);
                *count.entry((i.min(j), i.max(j))).or_insert(0) += 1;
            }
        }
        let mut bedges: Vec<(u32, u32)> = Vec::new();
        for t in &tris {
            for k in 0..3 {
                let (i, j) = (t[k], t[(k + 1) % 3]);
                if count[&(i.min(j), i.max(j))] == 1 {
                    bedges.push((i, j));
                }
            }
        }
        // group edges into connected loops (union-find on nodes)
        let mut parent: HashMap<u32, u32> = HashMap::new();
        fn find(p: &mut HashMap<u32, u32>, a: u32) -> u32 {
            let mut r = a;
            while p[&r] != r {
                r = p[&r];
            }
            let mut c = a;
            while p[&c] != r {
                let n = p[&c];
                p.insert(c, r);
                c = n;
            }
            r
        }
        for &(i, j) in &bedges {
            parent.entry(i).or_insert(i);
            parent.entry(j).or_insert(j);
            let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
            if ri != rj {
                parent.insert(ri, rj);
            }
        }
        let mut groups: HashMap<u32, (Vec<u32>, Vec<(u32, u32)>)> = HashMap::new();
        for &(i, j) in &bedges {
            let r = find(&mut parent, i);
            let g = groups.entry(r).or_default();
            g.1.push((i, j));
        }
        let mut lids: Vec<(Vec<u32>, Vec<(u32, u32)>)> = groups
            .into_values()
            .map(|(_, edges)| {
                let mut nodes: Vec<u32> = edges.iter().flat_map(|e| [e.0, e.1]).collect();
                nodes.sort_unstable();
                nodes.dedup();
                (nodes, edges)
            })
            .collect();
        lids.sort();
        Self { tris, lids }
    }

    /// Enclosed volume and (optionally) dV/du (3 per node, written into `grad`, which is zeroed).
    pub fn volume(&self, x0: &[[f64; 3]], u: &[f64], mut grad: Option<&mut [f64]>) -> f64 {
        if let Some(g) = grad.as_deref_mut() {
            g.iter_mut().for_each(|v| *v = 0.0);
        }
        let add = |g: &mut Option<&mut [f64]>, a: u32, d: V3| {
            if let Some(g) = g.as_deref_mut() {
                for k in 0..3 {
                    g[3 * a as usize + k] += d[k];
                }
            }
        };
        let mut vol = 0.0;
        let s = 1.0 / 6.0;
        for t in &self.tris {
            // reversed orientation: out of the cavity
            let [a, b, c] = [t[0], t[2], t[1]];
            let (xa, xb, xc) = (pos(x0, u, a), pos(x0, u, b), pos(x0, u, c));
            vol += s * xa.dot(&xb.cross(&xc));
            add(&mut grad, a, xb.cross(&xc) * s);
            add(&mut grad, b, xc.cross(&xa) * s);
            add(&mut grad, c, xa.cross(&xb) * s);
        }
        for (nodes, edges) in &self.lids {
            let m = nodes.len() as f64;
            let c: V3 = nodes.iter().map(|&a| pos(x0, u, a)).sum::<V3>() / m;
            let mut dc = V3::zeros();
            for &(i, j) in edges {
                let (xi, xj) = (pos(x0, u, i), pos(x0, u, j));
                vol += s * c.dot(&xi.cross(&xj));
                dc += xi.cross(&xj) * s;
                add(&mut grad, i, xj.cross(&c) * s);
                add(&mut grad, j, c.cross(&xi) * s);
            }
            for &a in nodes {
                add(&mut grad, a, dc / m);
            }
        }
        vol
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fem::generate::land_ellipsoid;

    /// The cavity of the Land ellipsoid in the reference configuration is an inscribed polyhedron of
    /// the truncated spheroid pi a^2 ((z_b + c) - (z_b^3 + c^3) / (3 c^2)), a = 7, c = 17, z_b = 5 mm.
    /// dV/du against central differences at a random displaced state.
    #[test]
    fn cavity_volume_converges_and_derivative_matches_fd() {
        let exact = std::f64::consts::PI
            * 49e-6
            * ((5e-3 + 17e-3) - (125e-9 + 17e-3f64.powi(3)) / (3.0 * 289e-6));
        let mut errs = vec![];
        for n in [1, 2] {
            let e = land_ellipsoid(1, 8 * n, 12 * n, 0.0, 0.0);
            let tag = e.mesh.boundary_tag("endo").unwrap();
            let cav = Cavity::new(e.mesh.boundary_triangles(tag).unwrap());
            assert_eq!(cav.lids.len(), 1);
            let u = vec![0.0; 3 * e.mesh.n_nodes()];
            errs.push((cav.volume(&e.mesh.nodes, &u, None) - exact).abs() / exact);
        }
        assert!(errs[1] < errs[0] / 3.0 && errs[1] < 0.02, "{errs:?}");
        let e = land_ellipsoid(1, 6, 8, 0.0, 0.0);
        let cav = Cavity::new(e.mesh.boundary_triangles(1).unwrap());
        let n = 3 * e.mesh.n_nodes();
        let u: Vec<f64> = (0..n).map(|i| 1e-3 * ((i as f64) * 0.37).sin()).collect();
        let mut g = vec![0.0; n];
        cav.volume(&e.mesh.nodes, &u, Some(&mut g));
        let h = 1e-7;
        for i in 0..n {
            let mut up = u.clone();
            up[i] += h;
            let mut um = u.clone();
            um[i] -= h;
            let fd = (cav.volume(&e.mesh.nodes, &up, None) - cav.volume(&e.mesh.nodes, &um, None))
                / (2.0 * h);
            assert!((fd - g[i]).abs() < 1e-9, "dof {i}: {fd} vs {}", g[i]);
        }
        // a rigid translation does not change the volume
        let t: Vec<f64> = (0..n).map(|i| [1e-3, -2e-3, 0.5e-3][i % 3]).collect();
        let v0 = cav.volume(&e.mesh.nodes, &vec![0.0; n], None);
        assert!((cav.volume(&e.mesh.nodes, &t, None) - v0).abs() < 1e-15);
    }
}

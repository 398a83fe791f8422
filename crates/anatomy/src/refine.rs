//! The EP mesh: a nested uniform refinement of the mechanics mesh (docs/design.md section 4; the paper's
//! electrophysiology runs on a finer mesh than the mechanics, section "Whole heart finite element
//! model"). Each tet is split into 8 by its edge midpoints (Bey 1995 "Tetrahedral grid refinement":
//! 4 corner tets and the inner octahedron cut along its shortest diagonal); each boundary triangle
//! into 4. Region and boundary tags are inherited. A child tet lies inside its parent, so for
//! straight-sided tets the children's volumes sum to the parent's exactly (up to round-off), and
//! every coarse quantity can be pulled to the fine mesh through [`Refined::parent`].
//!
//! [`refine_regions`] first keeps only the tets of selected regions (the myocardium the EP needs)
//! together with the boundary triangles that are faces of kept tets, then refines `levels` times.

use crate::vec3::{dist, sub};
use fem::TetMesh;
use std::collections::{HashMap, HashSet};

/// A refined mesh and its maps to the mesh it came from.
#[derive(Debug, Clone)]
pub struct Refined {
    pub mesh: TetMesh,
    /// coarse tet (index into the original mesh) of each fine tet
    pub parent: Vec<u32>,
    /// each fine node as a convex combination of original nodes (index, weight): one entry for a
    /// node of the original mesh, two for an edge midpoint, up to four after several levels (the
    /// node lies in one coarse tet).
    pub node_weights: Vec<Vec<(u32, f64)>>,
    /// number of refinement levels applied
    pub levels: u32,
}

impl Refined {
    /// Linear interpolation of a coarse nodal field to the fine nodes (exact for P1 fields: the
    /// fine mesh is nested in the coarse one).
    pub fn interpolate(&self, coarse: &[f64]) -> Vec<f64> {
        self.node_weights
            .iter()
            .map(|w| w.iter().map(|&(i, c)| c * coarse[i as usize]).sum())
            .collect()
    }

    /// A per-coarse-tet field pulled to the fine tets.
    pub fn per_fine_tet<T: Clone>(&self, coarse: &[T]) -> Vec<T> {
        self.parent
            .iter()
            .map(|&p| coarse[p as usize].clone())
            .collect()
    }
}

/// The tets of the regions `keep` (all if `None`) with the boundary triangles that are faces of
/// them, refined `levels` times.
pub fn refine_regions(mesh: &TetMesh, keep: Option<&[i32]>, levels: u32) -> Refined {
    let sel = |e: usize| keep.is_none_or(|k| k.contains(&mesh.regions[e]));
    // extraction with node renumbering
    let mut local = vec![u32::MAX; mesh.n_nodes()];
    let mut global = Vec::new();
    let mut tets = Vec::new();
    let mut regions = Vec::new();
    let mut parent = Vec::new();
    let mut faces: HashSet<[u32; 3]> = HashSet::new();
    for (e, t) in mesh.tets.iter().enumerate() {
        if !sel(e) {
            continue;
        }
        let lt = t.map(|v| {
            if local[v as usize] == u32::MAX {
                local[v as usize] = global.len() as u32;
                global.push(v);
            }
            local[v as usize]
        });
        for f in [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]] {
            let mut k = f.map(|i| t[i]);
            k.sort_unstable();
            faces.insert(k);
        }
        tets.push(lt);
        regions.push(mesh.regions[e]);
        parent.push(e as u32);
    }
    let boundary = mesh
        .boundary
        .iter()
        .filter(|(t, _)| {
            let mut k = *t;
            k.sort_unstable();
            faces.contains(&k)
        })
        .map(|(t, tag)| (t.map(|v| local[v as usize]), *tag))
        .collect();
    let mut m = TetMesh {
        nodes: global.iter().map(|&g| mesh.nodes[g as usize]).collect(),
        tets,
        regions,
        boundary,
        region_names: mesh.region_names.clone(),
        boundary_names: mesh.boundary_names.clone(),
        fibres: None,
    };
    let mut node_weights: Vec<Vec<(u32, f64)>> = global.iter().map(|&g| vec![(g, 1.0)]).collect();
    for _ in 0..levels {
        let (fine, tet_parent, edge) = refine_once(&m);
        parent = tet_parent.iter().map(|&p| parent[p as usize]).collect();
        for &(i, j) in &edge {
            let mut w: Vec<(u32, f64)> = Vec::with_capacity(4);
            for &(k, c) in node_weights[i as usize]
                .iter()
                .chain(&node_weights[j as usize])
            {
                match w.iter_mut().find(|(kk, _)| *kk == k) {
                    Some(e) => e.1 += 0.5 * c,
                    None => w.push((k, 0.5 * c)),
                }
            }
            node_weights.push(w);
        }
        m = fine;
    }
    Refined {
        mesh: m,
        parent,
        node_weights,
        levels,
    }
}

/// One level of 1:8 refinement. Returns the fine mesh, the parent tet of each fine tet and, for
/// each new node (index n_nodes + k), the coarse edge (i, j) it bisects.
pub fn refine_once(mesh: &TetMesh) -> (TetMesh, Vec<u32>, Vec<(u32, u32)>) {
    let n0 = mesh.n_nodes() as u32;
    let mut nodes = mesh.nodes.clone();
    let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
    let mut edge_list = Vec::new();
    let mut mid = |a: u32, b: u32, nodes: &mut Vec<[f64; 3]>| -> u32 {
        let k = (a.min(b), a.max(b));
        *edges.entry(k).or_insert_with(|| {
            let (x, y) = (nodes[a as usize], nodes[b as usize]);
            nodes.push([
                0.5 * (x[0] + y[0]),
                0.5 * (x[1] + y[1]),
                0.5 * (x[2] + y[2]),
            ]);
            edge_list.push(k);
            n0 + edge_list.len() as u32 - 1
        })
    };
    let mut tets = Vec::with_capacity(8 * mesh.n_tets());
    let mut regions = Vec::with_capacity(8 * mesh.n_tets());
    let mut parent = Vec::with_capacity(8 * mesh.n_tets());
    for (e, t) in mesh.tets.iter().enumerate() {
        let [v0, v1, v2, v3] = *t;
        let m01 = mid(v0, v1, &mut nodes);
        let m02 = mid(v0, v2, &mut nodes);
        let m03 = mid(v0, v3, &mut nodes);
        let m12 = mid(v1, v2, &mut nodes);
        let m13 = mid(v1, v3, &mut nodes);
        let m23 = mid(v2, v3, &mut nodes);
        let mut children = vec![
            [v0, m01, m02, m03],
            [m01, v1, m12, m13],
            [m02, m12, v2, m23],
            [m03, m13, m23, v3],
        ];
        // inner octahedron: opposite vertex pairs (m01, m23), (m02, m13), (m03, m12); cut along
        // the shortest of the three diagonals (keeps the children's shape bounded, Bey 1995)
        let pairs = [(m01, m23), (m02, m13), (m03, m12)];
        let len = |(a, b): (u32, u32)| dist(nodes[a as usize], nodes[b as usize]);
        let d = (0..3)
            .min_by(|&i, &j| len(pairs[i]).total_cmp(&len(pairs[j])))
            .unwrap();
        let (p, q) = pairs[d];
        let (r1, r2) = (pairs[(d + 1) % 3], pairs[(d + 2) % 3]);
        let ring = [r1.0, r2.0, r1.1, r2.1];
        for i in 0..4 {
            children.push([p, q, ring[i], ring[(i + 1) % 4]]);
        }
        for mut c in children {
            if signed_volume(&nodes, c) < 0.0 {
                c.swap(2, 3);
            }
            tets.push(c);
            regions.push(mesh.regions[e]);
            parent.push(e as u32);
        }
    }
    let mut boundary = Vec::with_capacity(4 * mesh.boundary.len());
    for &([a, b, c], tag) in &mesh.boundary {
        let (ab, bc, ca) = (
            mid(a, b, &mut nodes),
            mid(b, c, &mut nodes),
            mid(c, a, &mut nodes),
        );
        for t in [[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]] {
            boundary.push((t, tag));
        }
    }
    let fine = TetMesh {
        nodes,
        tets,
        regions,
        boundary,
        region_names: mesh.region_names.clone(),
        boundary_names: mesh.boundary_names.clone(),
        fibres: None,
    };
    (fine, parent, edge_list)
}

fn signed_volume(nodes: &[[f64; 3]], t: [u32; 4]) -> f64 {
    let p = |i: usize| nodes[t[i] as usize];
    let (a, b, c) = (sub(p(1), p(0)), sub(p(2), p(0)), sub(p(3), p(0)));
    crate::vec3::dot(a, crate::vec3::cross(b, c)) / 6.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use fem::generate::{HexSplit, box_mesh};

    /// On a box: 8x the tets, positive volumes, total volume kept, boundary area kept, and a linear
    /// field interpolated through `node_weights` equals the field at the fine nodes (after two
    /// levels, where some new nodes lie inside coarse faces and tets).
    #[test]
    fn refinement_of_a_box_is_nested_and_exact() {
        let m = box_mesh([2, 2, 1], [0.02, 0.01, 0.005], HexSplit::Six);
        let r = refine_regions(&m, None, 2);
        assert_eq!(r.mesh.n_tets(), 64 * m.n_tets());
        assert_eq!(r.mesh.boundary.len(), 16 * m.boundary.len());
        r.mesh.validate().unwrap();
        let vol = |m: &TetMesh| (0..m.n_tets()).map(|e| m.tet_volume(e)).sum::<f64>();
        assert!((vol(&r.mesh) - 0.02 * 0.01 * 0.005).abs() < 1e-18);
        let mut per_parent = vec![0.0; m.n_tets()];
        for (e, &p) in r.parent.iter().enumerate() {
            per_parent[p as usize] += r.mesh.tet_volume(e);
        }
        for (e, v) in per_parent.iter().enumerate() {
            assert!((v - m.tet_volume(e)).abs() < 1e-12 * m.tet_volume(e));
        }
        let f = |x: [f64; 3]| 3.0 * x[0] - 2.0 * x[1] + 7.0 * x[2] + 0.1;
        let coarse: Vec<f64> = m.nodes.iter().map(|&x| f(x)).collect();
        let fine = r.interpolate(&coarse);
        for (i, x) in r.mesh.nodes.iter().enumerate() {
            assert!((fine[i] - f(*x)).abs() < 1e-12, "node {i}");
        }
        let area = |m: &TetMesh| {
            m.boundary
                .iter()
                .map(|(t, _)| {
                    let p = |k: usize| m.nodes[t[k] as usize];
                    0.5 * crate::vec3::norm(crate::vec3::cross(sub(p(1), p(0)), sub(p(2), p(0))))
                })
                .sum::<f64>()
        };
        assert!((area(&r.mesh) - area(&m)).abs() < 1e-12 * area(&m));
    }
}

//! Stimulus sites (paper section "Electrical propagation model"): the seven earliest-activation
//! sites of tab:fascicles in Cobiveco coordinates (a apicobasal, m transmural with 1 on the
//! endocardium, r rotational, v transventricular 0 LV / 1 RV), each with transmural extent
//! delta_m = 0.05 and radial extent 3 mm, stimulated 160 ms after the sinus node; the sinus node at
//! the junction of the right atrial appendage and the superior vena cava (loewe16e).

use crate::coords::VentricularCoords;
use crate::submesh::SubMesh;
use crate::vec3::{V3, dist};
use fem::TetMesh;

/// Atrioventricular delay: ventricular sites fire this long after the sinus node (s).
pub const AV_DELAY_S: f64 = 0.160;

#[derive(Debug, Clone, Copy)]
pub struct Fascicle {
    pub name: &'static str,
    pub a: f64,
    pub m: f64,
    pub r: f64,
    pub v: f64,
    pub delta_m: f64,
    /// radial extent (m)
    pub delta_rad: f64,
}

/// tab:fascicles.
pub const FASCICLES: [Fascicle; 7] = [
    Fascicle {
        name: "LV mid-posterior superior",
        a: 0.62,
        m: 1.0,
        r: 0.075,
        v: 0.0,
        delta_m: 0.05,
        delta_rad: 3e-3,
    },
    Fascicle {
        name: "LV mid-posterior inferior",
        a: 0.55,
        m: 1.0,
        r: 0.175,
        v: 0.0,
        delta_m: 0.05,
        delta_rad: 3e-3,
    },
    Fascicle {
        name: "LV basal anterior paraseptal",
        a: 0.85,
        m: 1.0,
        r: 0.57,
        v: 0.0,
        delta_m: 0.05,
        delta_rad: 3e-3,
    },
    Fascicle {
        name: "LV mid septal",
        a: 0.40,
        m: 1.0,
        r: 0.825,
        v: 0.0,
        delta_m: 0.05,
        delta_rad: 3e-3,
    },
    Fascicle {
        name: "RV mid septal",
        a: 0.45,
        m: 1.0,
        r: 0.825,
        v: 1.0,
        delta_m: 0.05,
        delta_rad: 3e-3,
    },
    Fascicle {
        name: "RV free wall anterior",
        a: 0.80,
        m: 1.0,
        r: 0.44,
        v: 1.0,
        delta_m: 0.05,
        delta_rad: 3e-3,
    },
    Fascicle {
        name: "RV free wall posterior",
        a: 0.85,
        m: 1.0,
        r: 0.25,
        v: 1.0,
        delta_m: 0.05,
        delta_rad: 3e-3,
    },
];

/// A placed stimulus site: global node indices, their stimulus time and the root's coordinates.
#[derive(Debug, Clone)]
pub struct Site {
    pub name: String,
    pub root: u32,
    pub nodes: Vec<u32>,
    pub time: f64,
    /// (a, m, r, v) at the root node
    pub root_coords: [f64; 4],
}

fn circ(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(1.0);
    d.min(1.0 - d)
}

/// Place the fascicle sites on the ventricular sub-mesh `sub` with coordinates `c` (per local node).
/// The root is the node of ventricle v with m >= 1 - delta_m closest to (a, r) in coordinate space;
/// the site is every node of that ventricle within delta_rad of the root with m >= 1 - delta_m.
pub fn place_fascicles(sub: &SubMesh, c: &VentricularCoords) -> Vec<Site> {
    place_fascicles_from(sub, c, &FASCICLES)
}

/// [`place_fascicles`] for any list of sites (a site with no candidate node is left out).
pub fn place_fascicles_from(sub: &SubMesh, c: &VentricularCoords, sites: &[Fascicle]) -> Vec<Site> {
    let mut out = Vec::new();
    for &f in sites {
        let ok = |i: usize| c.m[i] >= f.m - f.delta_m - 1e-9 && (c.v[i] - f.v).abs() < 0.5;
        let mut best = None;
        let mut bd = f64::INFINITY;
        for i in 0..sub.mesh.n_nodes() {
            if !ok(i) {
                continue;
            }
            let d = (c.a[i] - f.a).powi(2) + circ(c.r[i], f.r).powi(2);
            if d < bd {
                bd = d;
                best = Some(i);
            }
        }
        let Some(root) = best else { continue };
        let x0 = sub.mesh.nodes[root];
        let nodes: Vec<u32> = (0..sub.mesh.n_nodes())
            .filter(|&i| ok(i) && dist(sub.mesh.nodes[i], x0) <= f.delta_rad)
            .map(|i| sub.node_global[i])
            .collect();
        out.push(Site {
            name: f.name.to_string(),
            root: sub.node_global[root],
            nodes,
            time: AV_DELAY_S,
            root_coords: [c.a[root], c.m[root], c.r[root], c.v[root]],
        });
    }
    out
}

/// Sinus node: the nodes of the tets selected by `in_ra` within `radius` of the landmark (at least
/// the nearest such node), firing at t = 0.
pub fn sinus_node(
    mesh: &TetMesh,
    in_ra: impl Fn(usize) -> bool,
    landmark: V3,
    radius: f64,
) -> Site {
    let mut cand: Vec<u32> = Vec::new();
    for (e, t) in mesh.tets.iter().enumerate() {
        if in_ra(e) {
            cand.extend_from_slice(t);
        }
    }
    cand.sort_unstable();
    cand.dedup();
    let root = *cand
        .iter()
        .min_by(|&&a, &&b| {
            dist(mesh.nodes[a as usize], landmark)
                .total_cmp(&dist(mesh.nodes[b as usize], landmark))
        })
        .expect("right atrium has nodes");
    let mut nodes: Vec<u32> = cand
        .iter()
        .copied()
        .filter(|&v| dist(mesh.nodes[v as usize], landmark) <= radius)
        .collect();
    if nodes.is_empty() {
        nodes.push(root);
    }
    Site {
        name: "sinus node".into(),
        root,
        nodes,
        time: 0.0,
        root_coords: [f64::NAN; 4],
    }
}

/// The fast-conducting endocardial layer (paper: a thin layer mimicking the His-Purkinje system,
/// conduction velocity twice the bulk): the ventricular nodes with m >= 1 - `depth` (global indices).
pub fn fast_endocardial_layer(sub: &SubMesh, c: &VentricularCoords, depth: f64) -> Vec<u32> {
    (0..sub.mesh.n_nodes())
        .filter(|&i| c.m[i] >= 1.0 - depth - 1e-12)
        .map(|i| sub.node_global[i])
        .collect()
}

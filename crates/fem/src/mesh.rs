//! Linear tetrahedral mesh with region tags, tagged boundary triangles and an optional per-tet fibre
//! frame (f0, s0, n0). Coordinates are in metres inside the solver (SI, docs/design.md section 4); readers of
//! files in millimetres call [`TetMesh::scale`].

use std::collections::{BTreeMap, HashMap};

/// Per-tet orthonormal fibre frame: fibre f0, sheet s0, sheet-normal n0 (paper eq:usyk, E_ij = E i0 . j0).
#[derive(Debug, Clone, PartialEq)]
pub struct FibreFrame {
    pub f0: Vec<[f64; 3]>,
    pub s0: Vec<[f64; 3]>,
    pub n0: Vec<[f64; 3]>,
}

/// A linear tetrahedral mesh.
///
/// * `tets[e]` are node indices; positive orientation (det[x1-x0, x2-x0, x3-x0] > 0) is required by
///   [`TetMesh::validate`].
/// * `regions[e]` is the region (physical volume) tag of tet `e`.
/// * `boundary` holds tagged triangles, vertex order counter-clockwise seen from outside the tet it
///   bounds (normal points out of the solid).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TetMesh {
    pub nodes: Vec<[f64; 3]>,
    pub tets: Vec<[u32; 4]>,
    pub regions: Vec<i32>,
    pub boundary: Vec<([u32; 3], i32)>,
    /// Names of region tags (physical volumes).
    pub region_names: BTreeMap<i32, String>,
    /// Names of boundary tags (physical surfaces).
    pub boundary_names: BTreeMap<i32, String>,
    pub fibres: Option<FibreFrame>,
}

/// Problems found by [`TetMesh::validate`] or by tag look-ups.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MeshError {
    #[error("tet {tet}: node index {node} out of range (mesh has {n_nodes} nodes)")]
    NodeOutOfRange {
        tet: usize,
        node: u32,
        n_nodes: usize,
    },
    #[error("tet {tet}: non-positive signed volume {volume:e} m^3 (inverted or degenerate)")]
    BadVolume { tet: usize, volume: f64 },
    #[error("boundary triangle {tri}: node index {node} out of range")]
    BoundaryNodeOutOfRange { tri: usize, node: u32 },
    #[error("{what} has length {got}, expected {expected} (one per tet)")]
    LengthMismatch {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("no boundary tag named '{0}' (known: {1})")]
    UnknownBoundaryName(String, String),
    #[error("no region tag named '{0}' (known: {1})")]
    UnknownRegionName(String, String),
    #[error("no boundary triangle carries tag {0}")]
    EmptyBoundaryTag(i32),
    #[error("fibre frame of tet {tet} is not orthonormal (error {err:e})")]
    FibreNotOrthonormal { tet: usize, err: f64 },
}

/// Signed volume of the tet with vertices a, b, c, d.
pub fn signed_volume(a: [f64; 3], b: [f64; 3], c: [f64; 3], d: [f64; 3]) -> f64 {
    let u = sub(b, a);
    let v = sub(c, a);
    let w = sub(d, a);
    dot(u, cross(v, w)) / 6.0
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The four faces of a tet (local indices), each oriented with its normal pointing out of the tet
/// when the tet is positively oriented.
pub const TET_FACES: [[usize; 3]; 4] = [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]];

impl TetMesh {
    pub fn n_nodes(&self) -> usize {
        self.nodes.len()
    }
    pub fn n_tets(&self) -> usize {
        self.tets.len()
    }

    /// Multiply all coordinates by `factor` (e.g. 1e-3 for a file in millimetres).
    pub fn scale(&mut self, factor: f64) {
        for p in &mut self.nodes {
            for c in p.iter_mut() {
                *c *= factor;
            }
        }
    }

    /// Signed volume of tet `e`.
    pub fn tet_volume(&self, e: usize) -> f64 {
        let t = self.tets[e];
        signed_volume(
            self.nodes[t[0] as usize],
            self.nodes[t[1] as usize],
            self.nodes[t[2] as usize],
            self.nodes[t[3] as usize],
        )
    }

    /// Total volume of the mesh.
    pub fn volume(&self) -> f64 {
        (0..self.n_tets()).map(|e| self.tet_volume(e)).sum()
    }

    /// Swap two vertices of every negatively oriented tet so all volumes are positive.
    pub fn fix_orientation(&mut self) {
        for e in 0..self.tets.len() {
            if self.tet_volume(e) < 0.0 {
                self.tets[e].swap(2, 3);
            }
        }
    }

    /// Check indices, positive volumes, per-tet array lengths and fibre orthonormality.
    pub fn validate(&self) -> Result<(), MeshError> {
        let n = self.nodes.len();
        if self.regions.len() != self.tets.len() {
            return Err(MeshError::LengthMismatch {
                what: "regions",
                got: self.regions.len(),
                expected: self.tets.len(),
            });
        }
        for (e, t) in self.tets.iter().enumerate() {
            for &v in t {
                if v as usize >= n {
                    return Err(MeshError::NodeOutOfRange {
                        tet: e,
                        node: v,
                        n_nodes: n,
                    });
                }
            }
            let vol = self.tet_volume(e);
            if !(vol > 0.0) {
                return Err(MeshError::BadVolume {
                    tet: e,
                    volume: vol,
                });
            }
        }
        for (i, (t, _)) in self.boundary.iter().enumerate() {
            for &v in t {
                if v as usize >= n {
                    return Err(MeshError::BoundaryNodeOutOfRange { tri: i, node: v });
                }
            }
        }
        if let Some(fr) = &self.fibres {
            for (what, v) in [("f0", &fr.f0), ("s0", &fr.s0), ("n0", &fr.n0)] {
                if v.len() != self.tets.len() {
                    return Err(MeshError::LengthMismatch {
                        what,
                        got: v.len(),
                        expected: self.tets.len(),
                    });
                }
            }
            for e in 0..self.tets.len() {
                let (f, s, nn) = (fr.f0[e], fr.s0[e], fr.n0[e]);
                let err = (dot(f, f) - 1.0).abs()
                    + (dot(s, s) - 1.0).abs()
                    + (dot(nn, nn) - 1.0).abs()
                    + dot(f, s).abs()
                    + dot(f, nn).abs()
                    + dot(s, nn).abs();
                if !(err < 1e-8) {
                    return Err(MeshError::FibreNotOrthonormal { tet: e, err });
                }
            }
        }
        Ok(())
    }

    /// The tag of the boundary named `name`.
    pub fn boundary_tag(&self, name: &str) -> Result<i32, MeshError> {
        self.boundary_names
            .iter()
            .find(|(_, n)| n.as_str() == name)
            .map(|(t, _)| *t)
            .ok_or_else(|| {
                MeshError::UnknownBoundaryName(
                    name.to_string(),
                    self.boundary_names
                        .values()
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(", "),
                )
            })
    }

    /// The tag of the region named `name`.
    pub fn region_tag(&self, name: &str) -> Result<i32, MeshError> {
        self.region_names
            .iter()
            .find(|(_, n)| n.as_str() == name)
            .map(|(t, _)| *t)
            .ok_or_else(|| {
                MeshError::UnknownRegionName(
                    name.to_string(),
                    self.region_names
                        .values()
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(", "),
                )
            })
    }

    /// Boundary triangles carrying `tag` (error if there is none: a missing tag is a mesh error).
    pub fn boundary_triangles(&self, tag: i32) -> Result<Vec<[u32; 3]>, MeshError> {
        let v: Vec<[u32; 3]> = self
            .boundary
            .iter()
            .filter(|(_, t)| *t == tag)
            .map(|(tri, _)| *tri)
            .collect();
        if v.is_empty() {
            Err(MeshError::EmptyBoundaryTag(tag))
        } else {
            Ok(v)
        }
    }

    /// Sorted, deduplicated node indices of all boundary triangles carrying `tag`.
    pub fn boundary_nodes(&self, tag: i32) -> Result<Vec<u32>, MeshError> {
        let mut v: Vec<u32> = self
            .boundary_triangles(tag)?
            .into_iter()
            .flatten()
            .collect();
        v.sort_unstable();
        v.dedup();
        Ok(v)
    }

    /// Index of the node nearest to `p`.
    pub fn nearest_node(&self, p: [f64; 3]) -> usize {
        let mut best = (f64::INFINITY, 0);
        for (i, q) in self.nodes.iter().enumerate() {
            let d = sub(*q, p);
            let d2 = dot(d, d);
            if d2 < best.0 {
                best = (d2, i);
            }
        }
        best.1
    }

    /// All faces that belong to exactly one tet, oriented outward (normal out of the solid).
    pub fn exterior_faces(&self) -> Vec<[u32; 3]> {
        let mut count: HashMap<[u32; 3], (usize, [u32; 3])> =
            HashMap::with_capacity(self.tets.len() * 2);
        for t in &self.tets {
            for f in TET_FACES {
                let tri = [t[f[0]], t[f[1]], t[f[2]]];
                let mut key = tri;
                key.sort_unstable();
                count
                    .entry(key)
                    .and_modify(|c| c.0 += 1)
                    .or_insert((1, tri));
            }
        }
        let mut out: Vec<[u32; 3]> = count
            .into_values()
            .filter(|c| c.0 == 1)
            .map(|c| c.1)
            .collect();
        out.sort_unstable();
        out
    }

    /// Tag every exterior face with `classify(face) -> Some(tag)`; faces mapped to `None` stay untagged.
    /// Replaces `boundary`.
    pub fn tag_exterior_faces(&mut self, classify: impl Fn(&TetMesh, [u32; 3]) -> Option<i32>) {
        let faces = self.exterior_faces();
        self.boundary = faces
            .into_iter()
            .filter_map(|f| classify(self, f).map(|t| (f, t)))
            .collect();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_tet() -> TetMesh {
        TetMesh {
            nodes: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            tets: vec![[0, 1, 2, 3]],
            regions: vec![1],
            ..Default::default()
        }
    }

    #[test]
    fn unit_tet_volume_and_faces_point_outward() {
        let m = unit_tet();
        assert!((m.volume() - 1.0 / 6.0).abs() < 1e-15);
        m.validate().unwrap();
        let faces = m.exterior_faces();
        assert_eq!(faces.len(), 4);
        let c = [0.25, 0.25, 0.25];
        for f in faces {
            let [a, b, cc] = f.map(|i| m.nodes[i as usize]);
            let n = cross(sub(b, a), sub(cc, a));
            assert!(dot(n, sub(a, c)) > 0.0, "face {f:?} points inward");
        }
    }

    #[test]
    fn inverted_tet_is_rejected_and_fixed() {
        let mut m = unit_tet();
        m.tets[0].swap(0, 1);
        assert!(matches!(
            m.validate(),
            Err(MeshError::BadVolume { tet: 0, .. })
        ));
        m.fix_orientation();
        m.validate().unwrap();
    }

    #[test]
    fn unknown_tag_name_is_a_clear_error() {
        let m = unit_tet();
        let e = m.boundary_tag("endo").unwrap_err();
        assert!(e.to_string().contains("endo"));
        assert!(matches!(
            m.boundary_triangles(7),
            Err(MeshError::EmptyBoundaryTag(7))
        ));
    }
}

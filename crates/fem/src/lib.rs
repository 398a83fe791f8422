//! `fem`: linear-tetrahedron meshes and finite-element kernels shared by the tissue electrophysiology,
//! the anatomy builder and the mechanics (docs/design.md section 4). SI units (metres) throughout.
//!
//! # API overview
//!
//! * [`mesh::TetMesh`]: `nodes: Vec<[f64;3]>`, `tets: Vec<[u32;4]>` (positively oriented),
//!   `regions: Vec<i32>` (per-tet tag), `boundary: Vec<([u32;3], i32)>` (tagged triangles, outward),
//!   `region_names` / `boundary_names` (tag -> name), `fibres: Option<FibreFrame>` (per-tet f0, s0, n0).
//!   Helpers: `validate`, `fix_orientation`, `scale`, `volume`, `boundary_tag(name)`,
//!   `boundary_triangles(tag)`, `boundary_nodes(tag)`, `exterior_faces`, `nearest_node`.
//! * [`gmsh::read_msh`] / [`gmsh::parse_msh`]: Gmsh MSH 4.1 ASCII, physical groups -> tags and names,
//!   errors carry `file:line:`.
//! * [`vtu::Vtu`] (builder: `point_scalar`, `point_vector`, `cell_scalar`, `cell_vector`, `cell_int`,
//!   `displaced`, `write(path, Encoding::Ascii | Base64)`) and [`vtu::Pvd`] (time-series index).
//! * [`generate::box_mesh`] (`HexSplit::Five | Six`, faces tagged x0..z1 = 1..6),
//!   [`generate::land_ellipsoid`] (Land et al. 2015 problems 2/3, tags endo=1, epi=2, base=3, with
//!   fibres), [`generate::uniform_fibres`].
//! * [`p1::gradients`] (shape-function gradients + signed volume), [`p1::P1Geometry`] (for all tets).
//! * [`p2`]: quadratic 10-node tets on the same mesh ([`p2::P2Mesh::from_p1`]: mid-edge nodes,
//!   6-node boundary triangles), shape functions, quadrature rules; [`pattern::Pattern::with_elements`]
//!   and [`assemble::assemble_elements`] take any node count per element.
//! * [`pattern::Pattern`]: CSC sparsity (faer `SymbolicSparseColMat`, full, sorted) for 1 or 3 dofs
//!   per node with a precomputed element-to-slot map (`slots(e)`, row-major local 4b x 4b).
//! * [`assemble::assemble`]: generic parallel element loop (rayon, deterministic serial scatter) with a
//!   fallible kernel writing a local matrix and/or vector; [`assemble::stiffness`] (per-element 3x3
//!   tensor), [`assemble::mass_consistent`], [`assemble::mass_lumped`].
//! * [`solver::Cholesky`] / [`solver::Ldlt`] (symmetric, no pivoting) / [`solver::SparseLu`]: symbolic factorization once per pattern, `factor(vals)`
//!   many times, `solve_in_place`; [`solver::apply_dirichlet`] (symmetric elimination with lifting).
//!
//! ```
//! use fem::{generate::{box_mesh, HexSplit}, p1::P1Geometry, pattern::Pattern, assemble, solver};
//! let mesh = box_mesh([4, 4, 4], [1e-3, 1e-3, 1e-3], HexSplit::Six);
//! let geo = P1Geometry::new(&mesh).unwrap();
//! let pat = Pattern::new(mesh.n_nodes(), &mesh.tets, 1);
//! let mut k = assemble::stiffness(&pat, &mesh.tets, &geo, |_| [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
//! let m = assemble::mass_consistent(&pat, &mesh.tets, &geo, |_| 1.0);
//! for (kv, mv) in k.iter_mut().zip(&m) { *kv += 1e6 * mv; } // K + M/dt: SPD
//! let mut chol = solver::Cholesky::new(&pat).unwrap();
//! chol.factor(&k).unwrap();
//! let mut rhs = vec![1.0; pat.n_dofs];
//! chol.solve_in_place(&mut rhs).unwrap();
//! ```

// `!(x > 0.0)` is deliberate: it also rejects NaN. Index loops mirror the index notation of the maths.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod assemble;
pub mod clock;
pub mod generate;
pub mod gmsh;
pub mod mesh;
pub mod p1;
pub mod p2;
pub mod pattern;
pub mod solver;
pub mod vtu;

pub use mesh::{FibreFrame, MeshError, TetMesh};

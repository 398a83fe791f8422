//! `anatomy`: everything the heart model needs to know about its geometry beyond the mesh itself
//! (paper section "Whole heart finite element model", "Modeling of ablation scars", tab:fascicles;
//! docs/design.md section 4).
//!
//! * [`landmarks::Landmarks`]: the JSON written next to each mesh by `models/geometry/build_heart.py`
//!   (vein ostia, valve centres, sinus node, long axis).
//! * [`submesh::SubMesh`]: the tets of some regions with renumbered nodes (Laplace problems live on
//!   the ventricles or the atria only).
//! * [`laplace::Laplace`]: P1 Laplace-Dirichlet solves on the project's FE kernels (`fem`).
//! * [`ldrb`]: Bayer et al. (2012) rule-based fibres in the ventricles with the paper's angles.
//! * [`atrial_fibres`]: a rule-based atrial fibre field (circumferential around the orifices) with
//!   the crista terminalis, Bachmann's bundle and the pectinate muscles (after Wachter et al. 2015).
//! * [`coords`]: ventricular coordinates after Cobiveco (a, m, r, v) and left-atrial coordinates.
//! * [`sites`]: the seven earliest-activation sites of tab:fascicles, the sinus node, AV delay.
//! * [`lesions`]: rule-based PVI, MIL, AL, RL, BL and the paper's nine combinations, ablated fraction.
//! * [`conduction`]: input of an eikonal activation of the atria from the sinus node (solved by
//!   `ep::Eikonal`), ablated tets blocked.
//! * [`case_activation`]: whole-heart activation times of a study case (lesions, atrial
//!   conductivity factor, scar) by the eikonal (`ep::Eikonal`) on the EP mesh, mapped to the
//!   mechanics mesh: fascicle sites at the AV delay, fast endocardial layer, sinus node.
//! * [`activation`]: graph (Dijkstra) activation times, a stand-in used to check lesion isolation.
//! * [`refine`]: the EP mesh, a nested 1:8 refinement of the mechanics mesh with maps to it.
//! * [`quality`]: element quality, elements through the wall, region and cavity volumes,
//!   watertightness of the cavity surfaces.
//! * [`render`]: PNG views (anterior, posterior) of the heart surface, z-buffer rasterizer.
//! * [`heart::Heart`]: loads a mesh + landmarks and computes all of the above.
//!
//! Units: SI (metres) throughout.

pub mod activation;
pub mod atrial_fibres;
pub mod case_activation;
pub mod conduction;
pub mod coords;
pub mod heart;
pub mod landmarks;
pub mod laplace;
pub mod ldrb;
pub mod lesions;
pub mod quality;
pub mod refine;
pub mod render;
pub mod sites;
pub mod submesh;
pub mod vec3;

pub use heart::Heart;

/// Errors of this crate; each names the file, tag or quantity at fault.
#[derive(Debug, thiserror::Error)]
pub enum AnatomyError {
    #[error(transparent)]
    Msh(#[from] fem::gmsh::MshError),
    #[error(transparent)]
    Mesh(#[from] fem::MeshError),
    #[error("linear solver: {0}")]
    Solver(#[from] fem::solver::SolverError),
    #[error("{file}: {msg}")]
    Landmarks { file: String, msg: String },
    #[error("{0}")]
    Invalid(String),
}

pub type Result<T> = std::result::Result<T, AnatomyError>;

/// Directory of the committed meshes (for tests and tools run from the workspace).
pub fn meshes_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/meshes")
}

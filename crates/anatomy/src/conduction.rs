//! Atrial conduction set-up for an eikonal activation from the sinus node (paper section
//! "Electrophysiology": the conductivity of the atria is set so that the total atrial activation
//! takes about 100 ms; eikonal counterpart `sqrt(grad T . V grad T) = 1`,
//! `V = v_f^2 f0 f0 + v_t^2 (s0 s0 + n0 n0)`, with (v_f, v_t) per atrial bundle).
//!
//! The solver is `ep::Eikonal`; this module builds its input
//! on the atrial sub-mesh - per-tet frames and velocities, ablated tets blocked with zero velocity,
//! the sinus-node sources at t = 0 - and maps the solution back to the global mesh.

use crate::atrial_fibres::Bundle;
use crate::heart::{AtrialFields, Heart};
use crate::ldrb::Frame;
use crate::submesh::SubMesh;
use crate::{AnatomyError, Result};

/// Conduction velocities (m/s) of the atrial myocardium, (along, across) the fibres, per bundle.
#[derive(Debug, Clone, Copy)]
pub struct AtrialVelocities {
    pub bulk: [f64; 2],
    pub crista_terminalis: [f64; 2],
    pub bachmann: [f64; 2],
    pub pectinate: [f64; 2],
}

impl AtrialVelocities {
    /// The defaults of `heart3d mesh lesions`: bundles faster than the bulk (human atrial
    /// conduction is fastest in Bachmann's bundle and the crista terminalis, anisotropy about
    /// 2-3); the overall level is set like the paper's, for a total atrial activation of about
    /// 100 ms on the default mesh (a single scale factor, see [`AtrialVelocities::scaled`]).
    pub const DEFAULT: AtrialVelocities = AtrialVelocities {
        bulk: [1.2, 0.6],
        crista_terminalis: [1.6, 0.6],
        bachmann: [2.0, 0.7],
        pectinate: [1.6, 0.6],
    };
    pub fn isotropic(v: f64) -> Self {
        Self {
            bulk: [v, v],
            crista_terminalis: [v, v],
            bachmann: [v, v],
            pectinate: [v, v],
        }
    }
    /// Every velocity times `k`.
    pub fn scaled(self, k: f64) -> Self {
        let s = |v: [f64; 2]| [v[0] * k, v[1] * k];
        Self {
            bulk: s(self.bulk),
            crista_terminalis: s(self.crista_terminalis),
            bachmann: s(self.bachmann),
            pectinate: s(self.pectinate),
        }
    }
    pub fn of(&self, b: Bundle) -> [f64; 2] {
        match b {
            Bundle::Bulk => self.bulk,
            Bundle::CristaTerminalis => self.crista_terminalis,
            Bundle::Bachmann => self.bachmann,
            Bundle::Pectinate => self.pectinate,
        }
    }
    fn check(&self) -> Result<()> {
        for b in Bundle::ALL {
            for (n, v) in ["along", "across"].iter().zip(self.of(b)) {
                if !(v.is_finite() && v > 0.0 && v < 20.0) {
                    return Err(AnatomyError::Invalid(format!(
                        "atrial conduction velocity of the {} {n} the fibres = {v} m/s; allowed: 0 < v < 20 m/s",
                        b.name()
                    )));
                }
            }
        }
        Ok(())
    }
}

/// Input of an eikonal solve on the atria (`ep::Eikonal::new(&sub.mesh.nodes, &sub.mesh.tets,
/// &frames, &velocities)`, then `solve(&sources, tol)`; times in ms).
pub struct AtrialConduction<'a> {
    pub sub: &'a SubMesh,
    /// per tet of `sub`: (f0, s0, n0)
    pub frames: &'a [Frame],
    /// per tet of `sub`: (v_f, v_s, v_n) in m/s, all zero where ablated
    pub velocities: Vec<[f64; 3]>,
    /// (local node, time in ms): the sinus node at 0
    pub sources: Vec<(usize, f64)>,
}

impl<'a> AtrialConduction<'a> {
    /// Times (ms, per local node) -> seconds per global node, `INFINITY` outside the atria and
    /// where the front did not arrive.
    pub fn to_global_seconds(&self, n_global: usize, t_ms: &[f64]) -> Vec<f64> {
        let mut t = vec![f64::INFINITY; n_global];
        for (l, &g) in self.sub.node_global.iter().enumerate() {
            t[g as usize] = t_ms[l] * 1e-3;
        }
        t
    }
}

impl Heart {
    /// Eikonal input for the atria of `fields` (LA + RA), tets with `ablated[global tet]` blocked.
    pub fn atrial_conduction<'a>(
        &self,
        fields: &'a AtrialFields,
        ablated: &[bool],
        v: AtrialVelocities,
    ) -> Result<AtrialConduction<'a>> {
        v.check()?;
        if ablated.len() != self.mesh.n_tets() {
            return Err(AnatomyError::Invalid(format!(
                "ablation mask has {} entries, the mesh {} tets",
                ablated.len(),
                self.mesh.n_tets()
            )));
        }
        let sub = &fields.sub;
        let velocities = sub
            .tet_global
            .iter()
            .zip(&fields.bundle)
            .map(|(&g, &b)| {
                if ablated[g] {
                    [0.0; 3]
                } else {
                    let [f, t] = v.of(b);
                    [f, t, t]
                }
            })
            .collect();
        let sn = self.sinus_node()?;
        let sources: Vec<(usize, f64)> = sub
            .local_nodes(&sn.nodes)
            .into_iter()
            .map(|l| (l as usize, 0.0))
            .collect();
        if sources.is_empty() {
            return Err(AnatomyError::Invalid(
                "sinus node has no node in the atrial sub-mesh".into(),
            ));
        }
        Ok(AtrialConduction {
            sub,
            frames: &fields.frames,
            velocities,
            sources,
        })
    }
}

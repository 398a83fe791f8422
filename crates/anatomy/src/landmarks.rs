//! Landmarks of a heart mesh: the JSON file `<mesh>.landmarks.json` written by
//! `models/geometry/build_heart.py` (SI units). A user's own mesh comes with its own landmark file;
//! only the fields below are read, unknown fields are ignored.

use crate::vec3::V3;
use crate::{AnatomyError, Result};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, Clone, Deserialize)]
pub struct LvAxis {
    /// Centre of the LV base (valve plane side), m.
    pub base_center: V3,
    /// Epicardial apex of the LV, m.
    pub apex_epi: V3,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Vein {
    /// "LA" or "RA".
    pub atrium: String,
    /// Centre of the ostium on the atrial mid-wall, m.
    pub ostium: V3,
    /// Unit vector along the vein, pointing away from the atrium.
    pub axis: V3,
    /// Lumen radius, m.
    pub radius: f64,
}

/// An atrial appendage (`appendages.LAA`, `appendages.RAA`): the appendage is the part of its
/// atrium beyond the ostium plane (normal `axis`) within `radius` of the axis.
#[derive(Debug, Clone, Deserialize)]
pub struct Appendage {
    /// Centre of the appendage's opening onto the atrial body, m.
    pub ostium: V3,
    /// Unit vector from the ostium towards the tip.
    pub axis: V3,
    /// Radius of the cylinder that contains the appendage, m.
    pub radius: f64,
    /// Tip of the appendage, m.
    pub tip: V3,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Valves {
    pub mitral: V3,
    pub tricuspid: V3,
    pub aortic: V3,
    pub pulmonary: V3,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Landmarks {
    pub lv_axis: LvAxis,
    /// Unit vector pointing anteriorly (separates the posterior and anterior RV insertion).
    pub anterior: V3,
    pub la_center: V3,
    pub ra_center: V3,
    pub valves: Valves,
    /// LSPV, LIPV, RSPV, RIPV (LA) and SVC, IVC (RA).
    pub veins: BTreeMap<String, Vein>,
    /// Stimulus site of the sinus node (RA, junction of appendage and SVC), m.
    pub sinus_node: V3,
    /// Nominal wall thicknesses by region name, m.
    pub wall_thickness: BTreeMap<String, f64>,
    /// Atrial appendages (LAA, RAA), absent in meshes without them.
    #[serde(default)]
    pub appendages: BTreeMap<String, Appendage>,
}

impl Landmarks {
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| AnatomyError::Landmarks {
            file: file.clone(),
            msg: e.to_string(),
        })?;
        let lm: Landmarks = serde_json::from_str(&text).map_err(|e| AnatomyError::Landmarks {
            file: file.clone(),
            msg: e.to_string(),
        })?;
        for name in ["LSPV", "LIPV", "RSPV", "RIPV"] {
            if !lm.veins.contains_key(name) {
                return Err(AnatomyError::Landmarks {
                    file,
                    msg: format!("veins.{name} missing (need LSPV, LIPV, RSPV, RIPV)"),
                });
            }
        }
        Ok(lm)
    }
    pub fn vein(&self, name: &str) -> &Vein {
        &self.veins[name]
    }
}

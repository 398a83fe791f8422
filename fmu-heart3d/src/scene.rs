//! Heart scenes (docs/design.md section 4): which chambers are lumped and which are 3D, and their
//! parameters. The scene is the `[heart]` table of a TOML file (the same file can hold the
//! master's scene: heart3d.fmu reads only `[heart]`), given by the FMU's String parameter
//! `scene`; an empty `scene` means the default: four lumped chambers with the docs/design.md table.
//!
//! ```toml
//! [heart]
//! cycle_length = 1.2            # s
//! [heart.LV]                    # LV, RV, LA, RA; each optional
//! model = "lumped"              # or "3d" (LV only: a [heart.LV.solid] table, crate::solid)
//! E_pass = 0.10                 # mmHg/mL
//! E_act = 1.20                  # mmHg/mL
//! V0 = 5.0                      # mL
//! t_C = 0.16                    # s, onset of contraction in the cycle
//! T_C = 0.30                    # s, contraction
//! T_R = 0.15                    # s, relaxation
//! ```
//!
//! With `heart.mesh` set (the synthetic four-chamber mesh), every chamber with `model = "3d"` is
//! a cavity of one four-chamber body (`crate::fourchamber`, its keys `heart.lesions`,
//! `heart.scar`, `heart.atria`, `heart.case_activation`, `heart.myocardium`, `heart.active`,
//! `heart.solid`); without it only the LV can
//! be 3D (the ellipsoid of `crate::solid`). A lumped-only scene loads no mesh. Every table rejects unknown keys; errors name the file,
//! the key and the allowed range.

use crate::lumped::LumpedChamber;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The four chambers, in the order of the FMI interface (p_LV, p_RV, p_LA, p_RA): the same type
/// as crates/heart's, so a chamber means one thing in the 3D and the lumped code.
pub use heart::Chamber;

/// How a chamber is modelled.
#[derive(Debug, Clone, PartialEq)]
pub enum ChamberModel {
    Lumped(LumpedChamber),
    /// 3D finite-element chamber (`crate::solid`; LV only so far, `model = "3d"` with a
    /// `[heart.LV.solid]` table).
    Solid(Box<crate::solid::SolidSpec>),
    /// A cavity of the four-chamber body (`heart.mesh`, [`HeartScene::body`]).
    Body,
}

/// A checked heart scene.
#[derive(Debug, Clone, PartialEq)]
pub struct HeartScene {
    /// Where it came from (None: the built-in default).
    pub source: Option<PathBuf>,
    pub cycle_length: f64,
    /// Indexed like [`Chamber::ALL`].
    pub chambers: [ChamberModel; 4],
    /// The four-chamber body of the `ChamberModel::Body` chambers.
    pub body: Option<Box<crate::fourchamber::FourChamberSpec>>,
}

impl Default for HeartScene {
    fn default() -> Self {
        Self {
            source: None,
            cycle_length: 1.2,
            chambers: Chamber::ALL.map(|c| ChamberModel::Lumped(LumpedChamber::default_for(c))),
            body: None,
        }
    }
}

#[derive(Deserialize)]
struct File {
    heart: Option<HeartTable>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct HeartTable {
    cycle_length: Option<f64>,
    #[serde(rename = "LV")]
    lv: Option<ChamberTable>,
    #[serde(rename = "RV")]
    rv: Option<ChamberTable>,
    #[serde(rename = "LA")]
    la: Option<ChamberTable>,
    #[serde(rename = "RA")]
    ra: Option<ChamberTable>,
    /// the four-chamber mesh (crate::fourchamber) and its tables
    mesh: Option<String>,
    lesions: Option<String>,
    scar: Option<crate::fourchamber::ScarTable>,
    atria: Option<crate::fourchamber::AtriaTable>,
    case_activation: Option<crate::fourchamber::CaseActivationTable>,
    myocardium: Option<crate::fourchamber::MyocardiumTable>,
    active: Option<crate::fourchamber::ActiveTable>,
    solid: Option<crate::fourchamber::BodyTable>,
}

#[allow(non_snake_case)]
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ChamberTable {
    model: Option<String>,
    E_pass: Option<f64>,
    E_act: Option<f64>,
    V0: Option<f64>,
    t_C: Option<f64>,
    T_C: Option<f64>,
    T_R: Option<f64>,
    solid: Option<crate::solid::SolidTable>,
}

impl HeartScene {
    /// Read the `[heart]` table of a TOML file.
    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("heart scene {}: {e}", path.display()))?;
        Self::parse(&text, path)
    }

    pub fn parse(text: &str, path: &Path) -> Result<Self, String> {
        let f: File = toml::from_str(text).map_err(|e| {
            format!(
                "heart scene {}: {}",
                path.display(),
                e.to_string().trim_end()
            )
        })?;
        let Some(h) = f.heart else {
            return Err(format!("heart scene {}: no [heart] table", path.display()));
        };
        let err = |key: &str, msg: String| {
            format!("heart scene {}: key `heart.{key}`: {msg}", path.display())
        };
        let mut s = HeartScene {
            source: Some(path.to_path_buf()),
            ..Default::default()
        };
        if let Some(c) = h.cycle_length {
            if !(c > 0.0 && c <= 10.0) {
                return Err(err(
                    "cycle_length",
                    format!("must be in (0, 10] s, got {c}"),
                ));
            }
            s.cycle_length = c;
        }
        for (i, t) in [h.lv, h.rv, h.la, h.ra].into_iter().enumerate() {
            let ch = Chamber::ALL[i];
            let Some(t) = t else { continue };
            match t.model.as_deref().unwrap_or("lumped") {
                "lumped" => {
                    if t.solid.is_some() {
                        return Err(err(
                            &format!("{}.solid", ch.name()),
                            "a [solid] table needs model = \"3d\"".into(),
                        ));
                    }
                }
                "3d" if h.mesh.is_some() => {
                    if t.solid.is_some() {
                        return Err(err(
                            &format!("{}.solid", ch.name()),
                            "the [solid] table belongs to the LV ellipsoid; with heart.mesh the body's numerics are [heart.solid]".into(),
                        ));
                    }
                    s.chambers[i] = ChamberModel::Body;
                    continue;
                }
                "3d" if ch == Chamber::LV => {
                    let spec = crate::solid::SolidSpec::from_table(
                        &t.solid.clone().unwrap_or_default(),
                        path.parent(),
                        s.cycle_length,
                    )
                    .map_err(|(k, m)| err(&format!("LV.solid.{k}"), m))?;
                    s.chambers[i] = ChamberModel::Solid(Box::new(spec));
                    continue;
                }
                m => {
                    return Err(err(
                        &format!("{}.model", ch.name()),
                        format!(
                            "{m:?}; allowed: \"lumped\", \"3d\" (LV only, or any chamber with heart.mesh)"
                        ),
                    ));
                }
            }
            let mut l = LumpedChamber::default_for(ch);
            let set = |v: Option<f64>, dst: &mut f64| {
                if let Some(v) = v {
                    *dst = v;
                }
            };
            set(t.E_pass, &mut l.e_pass);
            set(t.E_act, &mut l.e_act);
            set(t.V0, &mut l.v0);
            set(t.t_C, &mut l.t_c);
            set(t.T_C, &mut l.dur_c);
            set(t.T_R, &mut l.dur_r);
            s.chambers[i] = ChamberModel::Lumped(l);
        }
        let body: Vec<Chamber> = Chamber::ALL
            .iter()
            .zip(&s.chambers)
            .filter(|(_, m)| matches!(m, ChamberModel::Body))
            .map(|(c, _)| *c)
            .collect();
        match &h.mesh {
            Some(mesh) => {
                if body.is_empty() {
                    return Err(err(
                        "mesh",
                        "no chamber has model = \"3d\": the four-chamber body needs at least one"
                            .into(),
                    ));
                }
                let tables = crate::fourchamber::Tables {
                    mesh,
                    lesions: h.lesions.as_deref(),
                    scar: h.scar.as_ref(),
                    atria: h.atria.as_ref(),
                    case_activation: h.case_activation.as_ref(),
                    myocardium: h.myocardium.as_ref(),
                    active: h.active.as_ref(),
                    solid: h.solid.as_ref(),
                };
                let spec = crate::fourchamber::FourChamberSpec::from_tables(
                    &tables,
                    body,
                    path.parent(),
                    s.cycle_length,
                )
                .map_err(|(k, m)| err(&k, m))?;
                s.body = Some(Box::new(spec));
            }
            None => {
                for (k, set) in [
                    ("lesions", h.lesions.is_some()),
                    ("scar", h.scar.is_some()),
                    ("atria", h.atria.is_some()),
                    ("case_activation", h.case_activation.is_some()),
                    ("myocardium", h.myocardium.is_some()),
                    ("active", h.active.is_some()),
                    ("solid", h.solid.is_some()),
                ] {
                    if set {
                        return Err(err(k, "needs heart.mesh (the four-chamber body)".into()));
                    }
                }
            }
        }
        s.check().map_err(|(k, m)| err(&k, m))?;
        Ok(s)
    }

    /// Whether any chamber is 3D (initialization then unloads a mesh: not cheap).
    pub fn has_solid(&self) -> bool {
        self.chambers
            .iter()
            .any(|c| matches!(c, ChamberModel::Solid(_) | ChamberModel::Body))
    }

    /// Range checks of every chamber; returns (key below `heart.`, message).
    pub fn check(&self) -> Result<(), (String, String)> {
        let t = self.cycle_length;
        if !(t > 0.0 && t <= 10.0) {
            return Err((
                "cycle_length".into(),
                format!("must be in (0, 10] s, got {t}"),
            ));
        }
        for (i, m) in self.chambers.iter().enumerate() {
            let n = Chamber::ALL[i].name();
            let ChamberModel::Lumped(l) = m else {
                continue;
            };
            let bad = |k: &str, r: &str, v: f64| {
                Err((format!("{n}.{k}"), format!("must be {r}, got {v}")))
            };
            if !(l.e_pass > 0.0 && l.e_pass.is_finite()) {
                return bad("E_pass", "> 0 mmHg/mL", l.e_pass);
            }
            if !(l.e_act >= 0.0 && l.e_act.is_finite()) {
                return bad("E_act", ">= 0 mmHg/mL", l.e_act);
            }
            if !l.v0.is_finite() {
                return bad("V0", "finite (mL)", l.v0);
            }
            if !(l.t_c >= 0.0 && l.t_c < t) {
                return bad("t_C", &format!("in [0, cycle_length = {t}) s"), l.t_c);
            }
            if l.dur_c.is_nan() || l.dur_c <= 0.0 {
                return bad("T_C", "> 0 s", l.dur_c);
            }
            if !(l.dur_r > 0.0 && l.dur_c + l.dur_r <= t) {
                return bad(
                    "T_R",
                    &format!("> 0 s with T_C + T_R <= cycle_length = {t} s"),
                    l.dur_r,
                );
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_overrides_defaults_and_ignores_other_tables() {
        let s = HeartScene::parse(
            "[run]\nstep = 1\n[heart]\ncycle_length = 0.8\n[heart.LV]\nE_act = 2.0\n",
            Path::new("x.toml"),
        )
        .unwrap();
        assert_eq!(s.cycle_length, 0.8);
        let ChamberModel::Lumped(lv) = &s.chambers[0] else {
            panic!("lumped")
        };
        assert_eq!((lv.e_act, lv.e_pass), (2.0, 0.10));
        let ChamberModel::Lumped(ra) = &s.chambers[3] else {
            panic!("lumped")
        };
        assert_eq!(*ra, LumpedChamber::default_for(Chamber::RA));
    }

    #[test]
    fn bad_heart_scenes_name_file_key_and_range() {
        for (text, needles) in [
            (
                "[heart]\n[heart.LV]\nE_pas = 1.0\n",
                vec!["x.toml", "unknown field `E_pas`", "E_pass"],
            ),
            (
                "[heart]\n[heart.LV]\nE_pass = -1.0\n",
                vec!["heart.LV.E_pass", "> 0"],
            ),
            (
                "[heart]\n[heart.RV]\nmodel = \"fem\"\n",
                vec!["heart.RV.model", "\"lumped\""],
            ),
            (
                "[heart]\ncycle_length = 0.4\n",
                vec!["heart.LV.T_R", "cycle_length = 0.4"],
            ),
            ("[run]\n", vec!["no [heart] table"]),
            ("[heart]\n[heart.XX]\n", vec!["unknown field `XX`"]),
        ] {
            let e = HeartScene::parse(text, Path::new("x.toml")).unwrap_err();
            for n in needles {
                assert!(e.contains(n), "{e:?} should contain {n:?}");
            }
        }
    }
}

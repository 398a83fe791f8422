//! Field outputs of the four-chamber body in heart3d.fmu (issue 12): the FMU outputs of the
//! per-region means of `heart::output` (fibre Green-Lagrange strain E_ff, fibre second
//! Piola-Kirchhoff stress S_ff and fibre Cauchy stress sigma_ff, volume weighted over the LV, RV,
//! LA, RA myocardium and the scar), and the files under the run's `fourchamber/` folder:
//!
//! * `activation.vtu`: the reference body with `activation_time_ms` (-1: never activated),
//!   `region`, `lesion` (written at initialization whenever the run has an output folder), and
//!   `regions.csv` (tag,name of the `region` values);
//! * `heart.pvd` + `heart_<t in 0.1 ms>.vtu`: every `[heart.solid] vtu_interval` seconds of
//!   simulated time (0: none), the body in the current configuration with `displacement` (m),
//!   `E_ff`, `S_ff_kPa`, `sigma_ff_kPa` and the fields above. A frame is the state at the start
//!   of a communication step (an accepted state).
//!
//! Units at the FMI interface: E_ff dimensionless, stresses in kPa.

use crate::heart::Heart;
use fmi2::Variable;
use heart::HeartSolid;
use heart::output::{FieldModel, MEAN_REGIONS, RegionMeans, VtuSeries};
use mechanics::State;
use std::path::Path;
use std::time::Instant;

/// Value references: VR_FIELDS + 10 q + r, q = 0 E_ff, 1 S_ff, 2 sigma_ff; r indexes
/// [`MEAN_REGIONS`].
pub const VR_FIELDS: u32 = 200;
const QUANTITIES: [(&str, &str, &str); 3] = [
    (
        "Eff_",
        "1",
        "mean fibre Green-Lagrange strain E_ff = f0 . E f0 (dimensionless)",
    ),
    (
        "Sff_",
        "kPa",
        "mean fibre second Piola-Kirchhoff stress S_ff = f0 . S f0 in kPa, S passive (eq:usyk / eq:NH) + active (eq:Sa)",
    ),
    (
        "sigma_ff_",
        "kPa",
        "mean fibre Cauchy stress sigma_ff = f . sigma f in kPa, sigma = F S F^T / J, f = F f0 / |F f0|",
    ),
];

fn name(q: usize, r: usize) -> String {
    let unit = if q == 0 { "" } else { "_kPa" };
    format!("{}{}{unit}", QUANTITIES[q].0, MEAN_REGIONS[r])
}

/// The FMU output variables (declared once here; modelDescription.xml is generated from them).
pub fn variables() -> Vec<Variable> {
    let mut v = Vec::new();
    for (q, (_, unit, desc)) in QUANTITIES.iter().enumerate() {
        for (r, region) in MEAN_REGIONS.iter().enumerate() {
            let over = if *region == "scar" {
                "the scar (lesion tets; 0 when the case has none)".to_string()
            } else {
                format!("the {region} myocardium (lesion tets excluded)")
            };
            v.push(Variable::output(
                &name(q, r),
                VR_FIELDS + 10 * q as u32 + r as u32,
                unit,
                &format!(
                    "four-chamber body: {desc}, volume-weighted over {over} (heart::output); 0 without the body"
                ),
            ));
        }
    }
    v
}

/// The value of an output of [`variables`] (None: `vr` is not one of them).
pub fn get_real(heart: &Heart, vr: u32) -> Option<Result<f64, String>> {
    if !(VR_FIELDS..VR_FIELDS + 30).contains(&vr) || (vr - VR_FIELDS) % 10 >= 5 {
        return None;
    }
    let (q, r) = (
        ((vr - VR_FIELDS) / 10) as usize,
        ((vr - VR_FIELDS) % 10) as usize,
    );
    let (Some(b), Some(st)) = (&heart.body, &heart.state.solid) else {
        return Some(Ok(0.0));
    };
    Some((|| {
        let mut b = b
            .lock()
            .map_err(|_| "four-chamber solver poisoned".to_string())?;
        let m = b.fields.means(st)?;
        Ok(match q {
            0 => m.e_ff[r],
            1 => 1e-3 * m.s_ff[r],
            _ => 1e-3 * m.sigma_ff[r],
        })
    })())
}

/// The field model of the body, its VTU series and the means of the last state asked for.
#[derive(Debug)]
pub struct FieldOutput {
    pub model: FieldModel,
    pub series: Option<VtuSeries>,
    cache: Option<(f64, Vec<f64>, RegionMeans)>,
    /// wall time spent in field evaluation and writing (s)
    pub output_s: f64,
}

impl FieldOutput {
    /// The outputs of `solid` with its activation times; with `dir`, writes `activation.vtu`
    /// there and, if `vtu_interval > 0`, prepares the series.
    pub fn new(
        solid: &HeartSolid,
        activation_times: Vec<f64>,
        dir: Option<&Path>,
        vtu_interval: f64,
        vtu_start: f64,
    ) -> Result<Self, String> {
        let t0 = Instant::now();
        let model = FieldModel::for_solid(solid, activation_times)
            .map_err(|e| format!("four-chamber heart: field output: {e}"))?;
        let mut series = None;
        if let Some(dir) = dir {
            let e = |f: &str, err: std::io::Error| {
                format!(
                    "four-chamber heart: writing {}: {err}",
                    dir.join(f).display()
                )
            };
            std::fs::create_dir_all(dir).map_err(|err| e("", err))?;
            std::fs::write(dir.join("activation.vtu"), model.vtu_xml(None, None))
                .map_err(|err| e("activation.vtu", err))?;
            let mut names = String::from("tag,name\n");
            for (t, n) in &model.mesh.region_names {
                names += &format!("{t},{n}\n");
            }
            std::fs::write(dir.join("regions.csv"), names).map_err(|err| e("regions.csv", err))?;
            if vtu_interval > 0.0 {
                series = Some(
                    VtuSeries::new(dir, "heart", vtu_interval)
                        .map_err(|err| e("heart.pvd", err))?
                        .starting_at(vtu_start),
                );
            }
        }
        Ok(Self {
            model,
            series,
            cache: None,
            output_s: t0.elapsed().as_secs_f64(),
        })
    }

    /// Region means at state `st` (computed once per state).
    pub fn means(&mut self, st: &State) -> Result<&RegionMeans, String> {
        let fresh = matches!(&self.cache, Some((t, u, _)) if *t == st.t && *u == st.u);
        if !fresh {
            let t0 = Instant::now();
            let f = self
                .model
                .fields(&st.u, &st.loads.activation)
                .map_err(|e| format!("four-chamber heart: fibre fields: {e}"))?;
            let m = self.model.region_means(&f);
            self.cache = Some((st.t, st.u.clone(), m));
            self.output_s += t0.elapsed().as_secs_f64();
        }
        Ok(&self.cache.as_ref().expect("just set").2)
    }

    /// Write a VTU frame of `st` if one is due at st.t.
    pub fn maybe_write(&mut self, st: &State) -> Result<(), String> {
        let Some(s) = &mut self.series else {
            return Ok(());
        };
        if !s.due(st.t) {
            return Ok(());
        }
        let t0 = Instant::now();
        let f = self
            .model
            .fields(&st.u, &st.loads.activation)
            .map_err(|e| format!("four-chamber heart: fibre fields: {e}"))?;
        let xml = self.model.vtu_xml(Some(&st.u), Some(&f));
        s.write(st.t, &xml).map_err(|e| {
            format!(
                "four-chamber heart: writing a VTU frame into {}: {e}",
                s.dir.display()
            )
        })?;
        self.output_s += t0.elapsed().as_secs_f64();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 15 outputs with unique names and value references, each with its unit named.
    #[test]
    fn variables_are_unique_and_named_with_units() {
        let v = variables();
        assert_eq!(v.len(), 15);
        let xml = fmi2::xml::model_description(&fmi2::ModelInfo::new("t", "t", "t", v));
        for n in ["Eff_LA", "Sff_LA_kPa", "sigma_ff_scar_kPa", "Eff_RV"] {
            assert!(xml.contains(&format!("name=\"{n}\"")), "{n}");
        }
        assert!(xml.contains("in kPa") && xml.contains("(dimensionless)"));
    }

    /// A negative or non-finite VTU interval or start is refused, naming the key.
    #[test]
    fn bad_vtu_interval_names_the_key() {
        let mesh = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/meshes/heart_coarse.msh");
        for key in ["vtu_interval", "vtu_start"] {
            for x in ["-0.01", "nan"] {
                let text = format!(
                    "[heart]\nmesh = {:?}\n[heart.solid]\n{key} = {x}\n[heart.LV]\nmodel = \"3d\"\n",
                    mesh.display().to_string()
                );
                let e = crate::scene::HeartScene::parse(&text, Path::new("x.toml")).unwrap_err();
                assert!(
                    e.contains("x.toml")
                        && e.contains(&format!("heart.solid.{key}"))
                        && e.contains(">= 0 s"),
                    "{e}"
                );
            }
        }
    }
}

//! Unloading of all 3D cavities together (paper sec. "Simulation setup and initialization":
//! backward displacement, Marx et al. 2021, to the diastatic pressures LV, LA 8 mmHg and RV, RA
//! 4 mmHg), and the EDPVR of each chamber (fig:EDPVR: the inflation of the pressure-free state).
//!
//! ```text
//!   X_0 = x*;   u_k = u(X_k; p_d) (static solve, all cavities at once);   X_{k+1} = X_k + w_k r_k,
//!   r_k = x* - u_k - X_k,   w_k = -w_{k-1} r_{k-1}.(r_k - r_{k-1}) / |r_k - r_{k-1}|^2 (Aitken)
//! ```
//!
//! stopped when max_a |X_k + u_k - x*| < tol. Each iterate builds the solid on X_k; the inflation
//! starts from the displacement the iterate aims at, x* - X_k (one Newton solve at full pressure),
//! with load stepping from zero as the fallback.
//!
//! Guard: the relaxed update must leave every reference tet with at least `MIN_VOLUME_RATIO` of
//! its volume in x* (an inverted or collapsed reference tet has a negative or vanishing stiffness
//! and no load step converges on it); otherwise w is halved (at most 8 times).

use crate::body::HeartBody;
use crate::solid::HeartSolid;
use crate::{HeartError, Result};
use mechanics::{Activation, Loads, MechanicsProblem};

#[derive(Debug, Clone, PartialEq)]
pub struct UnloadIterate {
    /// max_a |X_k + u_k - x*| (m)
    pub error: f64,
    /// cavity volumes of X_k (m^3)
    pub reference_volumes: Vec<f64>,
    pub newton_iterations: usize,
    /// the relaxation factor w_k applied after this iterate (NaN for the last)
    pub relaxation: f64,
    /// min over tets of vol(X_k) / vol(x*)
    pub min_volume_ratio: f64,
}

/// Smallest allowed vol(X) / vol(x*) of a reference tet in the unloading iteration.
pub const MIN_VOLUME_RATIO: f64 = 0.25;

/// min over `tets` of the signed volume in `x` over that in `target`.
pub fn min_volume_ratio(tets: &[[u32; 4]], x: &[[f64; 3]], target: &[[f64; 3]]) -> f64 {
    let vol = |p: &[[f64; 3]], t: &[u32; 4]| {
        let a = p[t[0] as usize];
        let d: Vec<[f64; 3]> = (1..4)
            .map(|i| {
                let b = p[t[i] as usize];
                [b[0] - a[0], b[1] - a[1], b[2] - a[2]]
            })
            .collect();
        d[0][0] * (d[1][1] * d[2][2] - d[1][2] * d[2][1])
            - d[0][1] * (d[1][0] * d[2][2] - d[1][2] * d[2][0])
            + d[0][2] * (d[1][0] * d[2][1] - d[1][1] * d[2][0])
    };
    tets.iter()
        .map(|t| vol(x, t) / vol(target, t))
        .fold(f64::INFINITY, f64::min)
}

#[derive(Debug, Clone)]
pub struct Unloaded {
    pub nodes: Vec<[f64; 3]>,
    /// static displacement of `nodes` at the diastatic pressures
    pub u: Vec<f64>,
    pub history: Vec<UnloadIterate>,
}

/// Max nodal distance between X + u and the target.
pub fn geometry_error(x: &[[f64; 3]], u: &[f64], target: &[[f64; 3]]) -> f64 {
    x.iter()
        .zip(target)
        .enumerate()
        .map(|(a, (p, q))| {
            (0..3)
                .map(|k| (p[k] + u[3 * a + k] - q[k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max)
}

/// The diastatic pressures (Pa) of the body's chambers.
pub fn diastatic_pressures(body: &HeartBody) -> Vec<f64> {
    body.chambers
        .iter()
        .map(|c| c.diastatic_pressure())
        .collect()
}

/// Unload the body's input geometry, which is taken to be loaded by `p` (Pa, one per cavity).
pub fn unload(
    body: &HeartBody,
    p: &[f64],
    tol_m: f64,
    max_iter: usize,
    n_load_steps: usize,
) -> Result<Unloaded> {
    unload_with(
        &body.mesh.nodes,
        &body.mesh.tets,
        p,
        tol_m,
        max_iter,
        n_load_steps,
        |x| Ok(HeartSolid::with_reference(body.clone(), x)?.problem),
        |_| {},
    )
    .map_err(|e| match e {
        HeartError::Invalid { msg, .. } => HeartError::Invalid {
            file: body.file.display().to_string(),
            msg,
        },
        e => e,
    })
}

/// The unloading iteration for any body: `make(X)` builds the problem with reference nodes X and
/// the cavities in the order of `p`; `target` is the loaded (input) geometry, `tets` the mesh's
/// tets (for the guard); `observe` sees each iterate as it is done (progress logs).
pub fn unload_with(
    target: &[[f64; 3]],
    tets: &[[u32; 4]],
    p: &[f64],
    tol_m: f64,
    max_iter: usize,
    n_load_steps: usize,
    make: impl Fn(Vec<[f64; 3]>) -> Result<MechanicsProblem>,
    mut observe: impl FnMut(&UnloadIterate),
) -> Result<Unloaded> {
    let target = target.to_vec();
    let mut x = target.clone();
    let mut history = Vec::new();
    let mut guess: Option<Vec<f64>> = None;
    let mut prev_r: Option<Vec<f64>> = None;
    let mut w = 1.0f64;
    let loads = Loads {
        pressures: p.to_vec(),
        activation: Activation::None,
    };
    let invalid = |msg: String| HeartError::Invalid {
        file: String::new(),
        msg,
    };
    for k in 0..max_iter {
        let mut prob = make(x.clone())?;
        let v_ref: Vec<f64> = (0..p.len()).map(|c| prob.cavity_volume(c)).collect();
        let warm = guess.take().and_then(|g| {
            prob.set_newton_guess(g).ok()?;
            prob.solve_static(&loads, 1).ok()
        });
        let rep = match warm {
            Some(r) => r,
            None => {
                prob = make(x.clone())?;
                prob.solve_static(&loads, n_load_steps).map_err(|e| {
                    invalid(format!(
                        "unloading iterate {k}: inflation to {p:?} Pa failed: {e} (history: {})",
                        summary(&history)
                    ))
                })?
            }
        };
        let u = prob.state().u.clone();
        let err = geometry_error(&x, &u, &target);
        if !err.is_finite() {
            return Err(invalid(format!(
                "unloading iterate {k}: non-finite geometry error"
            )));
        }
        history.push(UnloadIterate {
            error: err,
            reference_volumes: v_ref,
            newton_iterations: rep.iterations,
            relaxation: f64::NAN,
            min_volume_ratio: min_volume_ratio(tets, &x, &target),
        });
        if err < tol_m {
            observe(history.last().unwrap());
            return Ok(Unloaded {
                nodes: x,
                u,
                history,
            });
        }
        let r: Vec<f64> = (0..3 * x.len())
            .map(|d| target[d / 3][d % 3] - u[d] - x[d / 3][d % 3])
            .collect();
        if let Some(pr) = &prev_r {
            let dr: Vec<f64> = r.iter().zip(pr).map(|(a, b)| a - b).collect();
            let dd: f64 = dr.iter().map(|v| v * v).sum();
            if dd > 0.0 {
                let num: f64 = pr.iter().zip(&dr).map(|(a, b)| a * b).sum();
                w = (-w * num / dd).clamp(0.2, 4.0);
            }
        }
        let mut wk = w;
        let mut xn = x.clone();
        for _ in 0..=8 {
            for (a, xa) in xn.iter_mut().enumerate() {
                for i in 0..3 {
                    xa[i] = x[a][i] + wk * r[3 * a + i];
                }
            }
            if min_volume_ratio(tets, &xn, &target) >= MIN_VOLUME_RATIO {
                break;
            }
            wk *= 0.5;
        }
        if min_volume_ratio(tets, &xn, &target) < MIN_VOLUME_RATIO {
            return Err(invalid(format!(
                "unloading iterate {k}: every relaxed update collapses a reference tet below {MIN_VOLUME_RATIO} of its volume (history: {})",
                summary(&history)
            )));
        }
        w = wk;
        x = xn;
        history.last_mut().unwrap().relaxation = w;
        observe(history.last().unwrap());
        guess = Some(
            (0..3 * x.len())
                .map(|d| target[d / 3][d % 3] - x[d / 3][d % 3])
                .collect(),
        );
        prev_r = Some(r);
    }
    Err(invalid(format!(
        "unloading did not reach {tol_m:e} m in {max_iter} iterations (history: {})",
        summary(&history)
    )))
}

fn summary(h: &[UnloadIterate]) -> String {
    h.iter()
        .enumerate()
        .map(|(k, i)| {
            format!(
                "{k}: error {:.3e} m, w {:.3}, min vol ratio {:.3}, {} its",
                i.error, i.relaxation, i.min_volume_ratio, i.newton_iterations
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// One point of the EDPVR: the load fraction, the pressures (Pa) and volumes (m^3) per cavity.
#[derive(Debug, Clone, PartialEq)]
pub struct PvPoint {
    pub fraction: f64,
    pub pressures: Vec<f64>,
    pub volumes: Vec<f64>,
}

/// EDPVR: inflate `solid` (from its current state, normally the unloaded reference at rest) with
/// all cavities together along p(s) = s p_end, recording each of `n` equal increments.
pub fn edpvr(solid: &mut HeartSolid, p_end: &[f64], n: usize) -> Result<Vec<PvPoint>> {
    if p_end.len() != solid.n_cavities() {
        return Err(HeartError::Invalid {
            file: solid.body.file.display().to_string(),
            msg: format!(
                "EDPVR: {} end pressures for {} cavities",
                p_end.len(),
                solid.n_cavities()
            ),
        });
    }
    edpvr_problem(&mut solid.problem, p_end, n)
}

/// [`edpvr`] for any problem whose pressure surfaces are the cavities.
pub fn edpvr_problem(prob: &mut MechanicsProblem, p_end: &[f64], n: usize) -> Result<Vec<PvPoint>> {
    let vols = |p: &MechanicsProblem| (0..p_end.len()).map(|k| p.cavity_volume(k)).collect();
    let mut out = vec![PvPoint {
        fraction: 0.0,
        pressures: vec![0.0; p_end.len()],
        volumes: vols(prob),
    }];
    for i in 1..=n {
        let s = i as f64 / n as f64;
        let p: Vec<f64> = p_end.iter().map(|v| v * s).collect();
        prob.solve_static(
            &Loads {
                pressures: p.clone(),
                activation: Activation::None,
            },
            1,
        )?;
        out.push(PvPoint {
            fraction: s,
            pressures: p,
            volumes: vols(prob),
        });
    }
    Ok(out)
}

/// The EDPVR as CSV: `fraction,p_<C>_mmHg,V_<C>_mL...`.
pub fn edpvr_csv(chambers: &[crate::Chamber], pts: &[PvPoint]) -> String {
    let mut s = String::from("fraction");
    for c in chambers {
        s += &format!(",p_{}_mmHg", c.name());
    }
    for c in chambers {
        s += &format!(",V_{}_mL", c.name());
    }
    s.push('\n');
    for p in pts {
        s += &format!("{}", p.fraction);
        for v in &p.pressures {
            s += &format!(",{:.6}", v / crate::MMHG);
        }
        for v in &p.volumes {
            s += &format!(",{:.6}", v * 1e6);
        }
        s.push('\n');
    }
    s
}

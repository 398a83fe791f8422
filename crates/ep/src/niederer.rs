//! The Niederer et al. 2011 N-version tissue benchmark (Phil. Trans. R. Soc. A 369:4331-4351;
//! `docs/benchmarks.md`): monodomain on a 20 x 7 x 3 mm slab, fibres along x, ten Tusscher &
//! Panfilov 2006 epicardial cells, sigma_l = 0.1334177 S/m and sigma_t = 0.0176062 S/m (the harmonic
//! means of the intra- and extracellular conductivities), beta = 1400 /cm, Cm = 1 uF/cm^2, stimulus
//! 50 000 uA/cm^3 for 2 ms in the cube [0, 1.5]^3 mm, activation time = first crossing of 0 mV,
//! read at the points P1..P9.
//!
//! Our choices (docs/benchmarks.md asks to state them): linear tetrahedra (each hexahedron of the
//! structured dx grid split into 6 Kuhn tetrahedra), consistent mass (lumped as an option),
//! Godunov splitting with the cell model stepped at the nodes (nodal I_ion) by the `ionic` crate's
//! Rush-Larsen step, implicit Euler diffusion. Activation times between nodes (P9 when dx = 0.2 mm)
//! are interpolated linearly inside the containing tetrahedron.

use fem::TetMesh;
use fem::generate::{HexSplit, box_mesh, uniform_fibres};

use crate::error::EpError;
use crate::monodomain::{
    DiffusionSolver, MassKind, Monodomain, MonodomainConfig, RegionEp, StimShape, Stimulus, Timings,
};

/// Slab size (m).
pub const SLAB: [f64; 3] = [0.020, 0.007, 0.003];
/// Monodomain conductivities (S/m) along and across the fibres.
pub const SIGMA_L: f64 = 0.1334177;
pub const SIGMA_T: f64 = 0.0176062;
/// beta = 1400 /cm, Cm = 1 uF/cm^2 in SI.
pub const BETA: f64 = 140_000.0;
pub const CM: f64 = 0.01;
/// Stimulus: 50 000 uA/cm^3 = 5e4 A/m^3 for 2 ms in [0, 1.5 mm]^3.
pub const STIM_A_PER_M3: f64 = 5.0e4;
pub const STIM_MS: f64 = 2.0;
pub const STIM_EDGE: f64 = 0.0015;

/// The benchmark's read-out points P1..P9 (m).
pub const POINTS: [[f64; 3]; 9] = [
    [0.0, 0.0, 0.0],
    [0.0, 0.007, 0.0],
    [0.020, 0.0, 0.0],
    [0.020, 0.007, 0.0],
    [0.0, 0.0, 0.003],
    [0.0, 0.007, 0.003],
    [0.020, 0.0, 0.003],
    [0.020, 0.007, 0.003],
    [0.010, 0.0035, 0.0015],
];

/// The published resolutions.
pub const DX_MM: [f64; 3] = [0.5, 0.2, 0.1];
pub const DT_MS: [f64; 3] = [0.05, 0.01, 0.005];

/// The linear-FE reproduction's activation time at P8 for dt = 0.005 ms (docs/benchmarks.md), by dx.
pub fn reference_p8_ms(dx_mm: f64) -> Option<f64> {
    [(0.5, 55.8), (0.2, 38.2), (0.1, 37.9)]
        .iter()
        .find(|(d, _)| (d - dx_mm).abs() < 1e-9)
        .map(|p| p.1)
}

/// The slab at resolution dx (mm), fibres along x.
pub fn slab_mesh(dx_mm: f64) -> Result<TetMesh, EpError> {
    let dx = dx_mm * 1e-3;
    let mut n = [0usize; 3];
    for k in 0..3 {
        let c = SLAB[k] / dx;
        if dx_mm.is_nan() || dx_mm <= 0.0 || (c - c.round()).abs() > 1e-6 || c.round() < 1.0 {
            return Err(EpError::Input(format!(
                "--dx {dx_mm} mm does not divide the 20 x 7 x 3 mm slab (allowed e.g. 0.1, 0.2, 0.5)"
            )));
        }
        n[k] = c.round() as usize;
    }
    let mut mesh = box_mesh(n, SLAB, HexSplit::Six);
    uniform_fibres(&mut mesh, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
    Ok(mesh)
}

/// The benchmark's monodomain configuration.
pub fn config(dt_ms: f64, mass: MassKind) -> MonodomainConfig {
    MonodomainConfig {
        beta: BETA,
        cm: CM,
        dt_ms,
        regions: vec![RegionEp {
            tag: 1,
            sigma: [SIGMA_L, SIGMA_T, SIGMA_T],
            cell_model: "tp06-epi".into(),
        }],
        stimuli: vec![Stimulus {
            shape: StimShape::Box {
                min: [0.0; 3],
                max: [STIM_EDGE; 3],
            },
            start_ms: 0.0,
            duration_ms: STIM_MS,
            current: Stimulus::current_from_volume_density(STIM_A_PER_M3, BETA, CM),
        }],
        lat_threshold_mv: 0.0,
        mass,
        solver: DiffusionSolver::Cholesky,
    }
}

/// Barycentric interpolation of a nodal field at a point (the first tetrahedron containing it).
pub fn interpolate(mesh: &TetMesh, field: &[f64], p: [f64; 3]) -> Option<f64> {
    for t in &mesh.tets {
        let x = t.map(|i| mesh.nodes[i as usize]);
        let (g, _) = fem::p1::gradients(x)?;
        // lambda_i(p) = 1/4 + grad N_i . (p - centroid)
        let c: [f64; 3] = std::array::from_fn(|k| x.iter().map(|q| q[k]).sum::<f64>() / 4.0);
        let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        let l: [f64; 4] =
            std::array::from_fn(|i| 0.25 + g[i][0] * d[0] + g[i][1] * d[1] + g[i][2] * d[2]);
        if l.iter().all(|&v| v >= -1e-9) {
            return Some((0..4).map(|i| l[i] * field[t[i] as usize]).sum());
        }
    }
    None
}

/// Result of one benchmark run.
pub struct NiedererResult {
    pub dx_mm: f64,
    pub dt_ms: f64,
    /// Activation times (ms) at P1..P9; `INFINITY` where not activated before `t_max`.
    pub points_ms: [f64; 9],
    pub mesh: TetMesh,
    pub lat: Vec<f64>,
    pub timings: Timings,
    pub setup_s: f64,
}

/// Run the benchmark at (dx, dt) until every node has activated or `t_max_ms`.
pub fn run(
    dx_mm: f64,
    dt_ms: f64,
    mass: MassKind,
    solver: DiffusionSolver,
    t_max_ms: f64,
) -> Result<NiedererResult, EpError> {
    let mesh = slab_mesh(dx_mm)?;
    let t0 = std::time::Instant::now();
    let mut cfg = config(dt_ms, mass);
    cfg.solver = solver;
    let mut m = Monodomain::new(&mesh, cfg)?;
    let setup_s = t0.elapsed().as_secs_f64();
    let check_every = (1.0 / dt_ms).round().max(1.0) as usize;
    let mut k = 0;
    while m.time_ms() < t_max_ms {
        m.step()?;
        k += 1;
        if k % check_every == 0 && m.activation_times().iter().all(|t| t.is_finite()) {
            break;
        }
    }
    let lat = m.activation_times().to_vec();
    let mut points_ms = [f64::INFINITY; 9];
    for (j, p) in POINTS.iter().enumerate() {
        points_ms[j] = interpolate(&mesh, &lat, *p).ok_or_else(|| {
            EpError::Numerical(format!("point P{} {p:?} not found in the slab mesh", j + 1))
        })?;
        if points_ms[j].is_nan() {
            points_ms[j] = f64::INFINITY;
        }
    }
    Ok(NiedererResult {
        dx_mm,
        dt_ms,
        points_ms,
        mesh,
        lat,
        timings: m.timings(),
        setup_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Goal: Niederer et al. 2011 at dx = 0.5 mm, dt = 0.05 ms (the coarsest combination; the
    /// finer ones are benchmark runs, docs/verification-ep.md). Reference: the linear-FE
    /// reproduction (consistent mass, Godunov splitting) gives 55.8 ms at P8 for dt = 0.005 ms;
    /// the published codes spread widely at this dx (some above 100 ms). Checks: the wave
    /// reaches every point, activation grows with distance from the stimulus corner along the
    /// P1-P8 diagonal, and P8 lies within 10% of the reference.
    #[test]
    fn niederer_dx05_dt005() {
        let r = run(
            0.5,
            0.05,
            MassKind::Consistent,
            DiffusionSolver::Cholesky,
            200.0,
        )
        .unwrap();
        let p = r.points_ms;
        assert!(p.iter().all(|t| t.is_finite()), "{p:?}");
        assert!(p[0] < 3.0, "P1 inside the stimulus: {}", p[0]);
        assert!(p[0] < p[8] && p[8] < p[7], "P1 < P9 < P8: {p:?}");
        let r8 = reference_p8_ms(0.5).unwrap();
        assert!((p[7] - r8).abs() < 0.1 * r8, "P8 {} ms vs {r8} ms", p[7]);
        // Eikonal at the monodomain's own plane-wave velocities on the same mesh.
        let c = crate::comparison::compare(
            &r.mesh,
            &config(0.05, MassKind::Consistent),
            &r.lat,
            0.0005,
        )
        .unwrap();
        eprintln!(
            "eikonal vs monodomain: {c:?}",
            c = (
                c.velocities.clone(),
                c.rms_ms,
                c.max_abs_ms,
                c.mean_ms,
                c.mismatched
            )
        );
        assert_eq!(c.mismatched, 0);
        assert!(c.rms_ms < 0.1 * p[7], "RMS {} ms", c.rms_ms);
    }
}

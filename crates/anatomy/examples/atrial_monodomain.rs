//! Eikonal against monodomain on the atria (issue 11): the atrial activation of a case by the
//! eikonal of `anatomy::case_activation` and by the monodomain (`ep::Monodomain`, Courtemanche
//! cells, the paper's beta and Cm) on the same EP mesh, with the monodomain conductivities of each
//! bundle and direction tuned (`ep::cv_tuning::tune`, Mendonca Costa et al. 2013, the paper's
//! method) to the eikonal's velocities at the mesh's mean edge length, so that the two differ only
//! in what the eikonal equation leaves out (front curvature, source-sink effects, boundaries) and
//! in the discretisation. Prints RMS / max / mean of t_eik - t_mono over the nodes activated in
//! both, nodes activated in one only, and the wall time of each.
//!
//! `cargo run -p anatomy --release --example atrial_monodomain -- [MESH.msh] [EP levels] [cases] [dt ms]`
//! (defaults: heart_default.msh, 1, `Control,PVI+AL+BL`, 0.02). The strands of the tuning have the
//! mean extent of the atrial EP tets along their fibre as their cell size (the extent of a Kuhn
//! tetrahedron of the strand along its axis is its cube size).

use anatomy::Heart;
use anatomy::atrial_fibres::Bundle;
use anatomy::case_activation::{ActivationCase, ActivationOptions, WholeHeartActivation};
use ep::cv_tuning::{CvTuning, tune};
use ep::{DiffusionSolver, MassKind, Monodomain, MonodomainConfig, RegionEp, StimShape, Stimulus};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| anatomy::meshes_dir().join("heart_default.msh"));
    let levels: u32 = args.get(2).map_or(Ok(1), |s| s.parse())?;
    let cases: Vec<ActivationCase> = args
        .get(3)
        .map_or("Control,PVI+AL+BL", |s| s.as_str())
        .split(',')
        .map(ActivationCase::parse)
        .collect::<Result<_, _>>()?;
    let dt: f64 = args.get(4).map_or(Ok(0.02), |s| s.parse())?;
    // simulated window (ms); default 1.6 x the eikonal's last atrial activation + 20 ms
    let t_window: Option<f64> = args.get(5).map(|s| s.parse()).transpose()?;
    // directory for the per-node times (atrial node, eikonal ms, monodomain ms)
    let out_dir = args.get(6).map(std::path::PathBuf::from);
    let h = Heart::load(&path)?;
    let w = WholeHeartActivation::new(
        &h,
        ActivationOptions {
            ep_levels: levels,
            ..Default::default()
        },
    )?;
    let a = &w.atrial;
    let sub = &a.sub;
    // mean extent of the atrial EP tets along their fibre
    let mut ext = 0.0;
    for (t, f) in sub.mesh.tets.iter().zip(&a.frames) {
        let p: Vec<f64> = t
            .iter()
            .map(|&i| anatomy::vec3::dot(sub.mesh.nodes[i as usize], f[0]))
            .collect();
        ext += p.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - p.iter().cloned().fold(f64::INFINITY, f64::min);
    }
    let dx = ext / sub.mesh.n_tets() as f64;
    println!(
        "{} level(s): atria {} nodes, {} tets, mean extent along the fibre {:.2} mm",
        levels,
        sub.mesh.n_nodes(),
        sub.mesh.n_tets(),
        dx * 1e3
    );
    // tune sigma for each distinct velocity at the strand resolution dx
    let t = Instant::now();
    let v = w.opts.atrial;
    let mut targets: Vec<f64> = Bundle::ALL.iter().flat_map(|&b| v.of(b)).collect();
    targets.sort_by(f64::total_cmp);
    targets.dedup();
    let mut c = CvTuning::new("courtemanche", dx, dt);
    c.length = 16.0 * dx;
    c.rel_tol = 0.02;
    let mut sigma_of = Vec::new();
    for &vt in &targets {
        // paper's atrial bulk: 1.0812 S/m along the fibre; start from the sqrt scaling
        let s0 = 1.0812 * (vt / 1.2).powi(2);
        let r = tune(&c, vt, s0)?;
        println!(
            "  v = {vt} m/s: sigma = {:.4} S/m (strand {:.3} m/s, {} iterations)",
            r.sigma,
            r.velocity,
            r.history.len()
        );
        sigma_of.push((vt, r.sigma));
    }
    let sig = |vt: f64| sigma_of.iter().find(|p| p.0 == vt).unwrap().1;
    let t_tune = t.elapsed().as_secs_f64();
    for case in &cases {
        let t = Instant::now();
        let eik = w.run(case)?;
        let t_eik = t.elapsed().as_secs_f64();
        // atrial mesh with fibres and one region per bundle (+ scar)
        let blocked = w.lesions_mask(&case.lesions);
        let mut mesh = sub.mesh.clone();
        let tag = |b: Bundle| 1 + Bundle::ALL.iter().position(|&x| x == b).unwrap() as i32;
        const SCAR: i32 = 9;
        for e in 0..mesh.n_tets() {
            mesh.regions[e] = if blocked[sub.tet_global[e]] {
                SCAR
            } else {
                tag(a.bundle[e])
            };
        }
        mesh.fibres = Some(fem::FibreFrame {
            f0: a.frames.iter().map(|f| f[0]).collect(),
            s0: a.frames.iter().map(|f| f[1]).collect(),
            n0: a.frames.iter().map(|f| f[2]).collect(),
        });
        let mut regions: Vec<RegionEp> = Bundle::ALL
            .iter()
            .map(|&b| {
                let [f, tr] = v.of(b);
                RegionEp {
                    tag: tag(b),
                    sigma: [sig(f), sig(tr), sig(tr)],
                    cell_model: "courtemanche".into(),
                }
            })
            .collect();
        regions.push(RegionEp {
            tag: SCAR,
            sigma: ep::monodomain::paper::SCAR,
            cell_model: "courtemanche".into(),
        });
        let stim: Vec<usize> = w.atrial_sources.iter().map(|s| s.0).collect();
        let cfg = MonodomainConfig {
            dt_ms: dt,
            stimuli: vec![Stimulus {
                shape: StimShape::Nodes(stim),
                start_ms: 0.0,
                duration_ms: 2.0,
                current: -60.0,
            }],
            mass: MassKind::Consistent,
            solver: DiffusionSolver::Cholesky,
            ..MonodomainConfig::paper(regions, vec![])
        };
        let t = Instant::now();
        let t_end = t_window.unwrap_or(1.6 * eik.summary.atria_last * 1e3 + 20.0);
        // MONO_TIMES=FILE: the monodomain times (little-endian f64 per atrial node, ms) of an
        // earlier run instead of a new one
        let (lat, timings) = if let Ok(f) = std::env::var("MONO_TIMES") {
            let b = std::fs::read(&f)?;
            let v: Vec<f64> = b
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                .collect();
            if v.len() != sub.mesh.n_nodes() {
                return Err(format!(
                    "{f}: {} values, the atria have {} nodes",
                    v.len(),
                    sub.mesh.n_nodes()
                )
                .into());
            }
            (v, None)
        } else {
            let mut m = Monodomain::new(&mesh, cfg)?;
            // to half a step: t_ms accumulates dt, so `time_ms() < t_end` may never turn false
            while m.time_ms() + 0.5 * dt < t_end {
                m.advance_to((m.time_ms() + 10.0).min(t_end))?;
            }
            (m.activation_times().to_vec(), Some(m.timings()))
        };
        let lat = &lat;
        let t_mono = t.elapsed().as_secs_f64();
        if let Some(d) = &out_dir {
            std::fs::create_dir_all(d)?;
            let mut csv = String::from("atrial_node,ep_node,t_eikonal_ms,t_monodomain_ms\n");
            for (i, (&g, &tm)) in sub.node_global.iter().zip(lat).enumerate() {
                let te = eik.ep_node_times[g as usize] * 1e3;
                csv.push_str(&format!("{i},{g},{te},{tm}\n"));
            }
            std::fs::write(d.join(format!("{}_dt{dt}.csv", case.name())), csv)?;
        }
        let (mut n, mut s1, mut s2, mut mx, mut only_e, mut only_m) = (0.0, 0.0, 0.0, 0.0f64, 0, 0);
        let mut last_m: f64 = 0.0;
        for (&g, &tm) in sub.node_global.iter().zip(lat) {
            let te = eik.ep_node_times[g as usize] * 1e3;
            match (te.is_finite(), tm.is_finite()) {
                (true, true) => {
                    let d = te - tm;
                    n += 1.0;
                    s1 += d;
                    s2 += d * d;
                    mx = mx.max(d.abs());
                    last_m = last_m.max(tm);
                }
                (true, false) => only_e += 1,
                (false, true) => only_m += 1,
                _ => {}
            }
        }
        println!(
            "{}: RMS(t_eik - t_mono) = {:.2} ms, max |.| = {:.2} ms, mean = {:.2} ms over {} nodes; active in the eikonal only {only_e}, in the monodomain only {only_m}; last atrial activation eikonal {:.1} ms, monodomain {:.1} ms",
            case.name(),
            (s2 / n).sqrt(),
            mx,
            s1 / n,
            n,
            eik.summary.atria_last * 1e3,
            last_m
        );
        println!(
            "wall: eikonal {t_eik:.2} s (whole heart), CV tuning {t_tune:.1} s, monodomain {t_mono:.1} s ({:.0} ms simulated at dt {dt} ms; timings {:?})",
            t_end, timings
        );
    }
    Ok(())
}

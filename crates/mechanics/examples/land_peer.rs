//! Our side of the dolfinx comparison (tests/bench/land_vs_dolfinx.py): Land problem 1 or 2 at a
//! level with P1 tets, or P2 (10-node) tets on the same mesh, optionally writing the mesh for the
//! peer first.
//!
//! `land_peer PROBLEM LEVEL [--mesh FILE] [--steps N] [--lag N] [--rtol R] [--no-krylov] [--grow N]
//! [--element p1|p2|p2c] [--dtol D] [--halvings N]
//! [--mesh-only]`
//!
//! `--element`: p1 (default), p2 (P2, the whole law at the 4 points of the degree-2 rule), p2c
//! (P2, the volumetric term at the centroid). `--dtol D`: an iterate with |R| > D |R_0| ends the
//! increment as diverged (default 1e4, PETSc's; P2's first update raises |R| about 1e4-fold on
//! these penalty problems whatever the increment). `--halvings N`: step halvings when a trial
//! inverts an element before the increment is given up (default 8; 0 gives up at once, as SNES
//! with the `basic` line search does at a NaN residual).
//!
//! Mesh file (text, SI units): `nodes N` then N lines `x y z`; `tets M` then M lines of 4 node
//! indices (0-based, our orientation); `facets K` then K lines `a b c marker` (marker 1: clamped,
//! 2: pressure); `probes P` then P lines `name x y z` (the benchmark points, which are nodes).
//! Prints one JSON object: iterations, load steps, factorizations, GMRES products, per-step
//! residual histories, solve wall time (s) and the benchmark quantities (mm).
use fem::clock::process_cpu_s;
use mechanics::bench::land::{self, Element};
use mechanics::p2::VolumetricQuadrature;
use mechanics::{Formulation, NewtonOptions};
use std::io::Write;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let usage = "land_peer PROBLEM LEVEL [--mesh FILE] [--steps N] [--lag N] [--rtol R] [--no-krylov] [--grow N] [--element p1|p2|p2c] [--dtol D] [--halvings N]";
    let problem: u8 = a.get(1).and_then(|s| s.parse().ok()).expect(usage);
    let level: usize = a.get(2).and_then(|s| s.parse().ok()).expect(usage);
    let opt = |k: &str| a.iter().position(|x| x == k).map(|i| a[i + 1].clone());
    let steps: usize = opt("--steps").map_or(1, |s| s.parse().expect(usage));
    let element = match opt("--element").as_deref() {
        None | Some("p1") => Element::P1,
        Some("p2") => Element::P2(VolumetricQuadrature::Full),
        Some("p2c") => Element::P2(VolumetricQuadrature::Centroid),
        Some(other) => panic!("--element {other}: expected p1, p2 or p2c"),
    };
    let mut newton = NewtonOptions {
        max_iter: 60,
        lagged_krylov_max: opt("--lag").map_or(0, |s| s.parse().expect(usage)),
        ..Default::default()
    };
    if let Some(t) = opt("--rtol") {
        newton.rtol = t.parse().expect(usage);
    }
    if let Some(h) = opt("--halvings") {
        newton.max_halvings = h.parse().expect(usage);
    }
    if let Some(d) = opt("--dtol") {
        newton.divergence_tol = d.parse().expect(usage);
    }
    if let Some(g) = opt("--grow") {
        newton.grow_below = g.parse().expect(usage);
    }
    if a.iter().any(|x| x == "--no-krylov") {
        newton.krylov = false;
        newton.symmetrize_tangent = true;
    }
    let mm = 1e-3;
    if let Some(path) = opt("--mesh") {
        let (mesh, clamp, press, probes) = if problem == 1 {
            let m = land::beam_mesh(land::beam_dims(level));
            let (c, p) = (m.boundary_tag("x0").unwrap(), m.boundary_tag("z0").unwrap());
            (m, c, p, vec![("tip_z", [10.0 * mm, 0.5 * mm, mm])])
        } else {
            let e = land::ellipsoid_mesh(land::ellipsoid_dims(level));
            let (c, p) = (
                e.mesh.boundary_tag("base").unwrap(),
                e.mesh.boundary_tag("endo").unwrap(),
            );
            let (pa, pb) = (e.mesh.nodes[e.endo_apex], e.mesh.nodes[e.epi_apex]);
            (e.mesh, c, p, vec![("apex_endo_z", pa), ("apex_epi_z", pb)])
        };
        let mut w = std::io::BufWriter::new(std::fs::File::create(&path).expect("mesh file"));
        writeln!(w, "nodes {}", mesh.nodes.len()).unwrap();
        for x in &mesh.nodes {
            writeln!(w, "{:.17e} {:.17e} {:.17e}", x[0], x[1], x[2]).unwrap();
        }
        writeln!(w, "tets {}", mesh.tets.len()).unwrap();
        for t in &mesh.tets {
            writeln!(w, "{} {} {} {}", t[0], t[1], t[2], t[3]).unwrap();
        }
        let facets: Vec<_> = mesh
            .boundary
            .iter()
            .filter_map(|(t, tag)| {
                if *tag == clamp {
                    Some((t, 1))
                } else if *tag == press {
                    Some((t, 2))
                } else {
                    None
                }
            })
            .collect();
        writeln!(w, "facets {}", facets.len()).unwrap();
        for (t, m) in facets {
            writeln!(w, "{} {} {} {m}", t[0], t[1], t[2]).unwrap();
        }
        writeln!(w, "probes {}", probes.len()).unwrap();
        for (n, x) in probes {
            writeln!(w, "{n} {:.17e} {:.17e} {:.17e}", x[0], x[1], x[2]).unwrap();
        }
        if a.iter().any(|x| x == "--mesh-only") {
            return;
        }
    }
    let (t0, c0) = (std::time::Instant::now(), process_cpu_s());
    let o = if problem == 1 {
        land::problem1_element(
            level,
            land::beam_dims(level),
            element,
            Formulation::P1,
            1000.0,
            steps,
            newton,
        )
    } else {
        land::ellipsoid_problem_element(
            2,
            level,
            land::ellipsoid_dims(level),
            element,
            Formulation::P1,
            1000.0,
            steps,
            newton,
        )
    };
    let wall = t0.elapsed().as_secs_f64();
    let cpu = process_cpu_s() - c0;
    let o = match o {
        Ok(o) => o,
        Err(e) => {
            println!(
                "{{\"code\": \"ours\", \"error\": \"{}\"}}",
                e.to_string().replace('"', "'")
            );
            std::process::exit(1);
        }
    };
    let r = &o.report;
    let hist: Vec<String> = r
        .histories
        .iter()
        .map(|h| {
            let v: Vec<String> = h.iter().map(|x| format!("{x:.3e}")).collect();
            format!("[{}]", v.join(", "))
        })
        .collect();
    let q: Vec<String> = o
        .rows
        .iter()
        .map(|row| format!("\"{}\": {:.6}", row.quantity, row.value_mm))
        .collect();
    println!(
        "{{\"code\": \"ours\", \"problem\": {problem}, \"level\": {level}, \"tets\": {}, \"iterations\": {}, \"load_steps\": {}, \"failed_steps\": {}, \"failed_iterations\": {}, \"factorizations\": {}, \"gmres\": {}, \"lagged\": {}, \"assembly_s\": {:.3}, \"factor_solve_s\": {:.3}, \"wall_s\": {wall:.3}, \"solve_cpu_s\": {cpu:.2}, {}, \"histories\": [{}]}}",
        o.rows[0].n_tets,
        r.iterations,
        r.load_steps,
        r.cutbacks.len(),
        r.failed_iterations,
        r.factorizations,
        r.krylov_iterations,
        r.lagged_solves,
        r.assembly_s,
        r.factor_s,
        q.join(", "),
        hist.join(", ")
    );
}

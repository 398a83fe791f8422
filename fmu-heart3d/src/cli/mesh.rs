//! `heart3d mesh info|fibres|lesions|activation MESH.msh`: the synthetic (or a user's) four-chamber heart mesh
//! as the `anatomy` crate sees it (issue 6): element quality, elements through the walls, region
//! and cavity volumes; LDRB/atrial fibres and ventricular coordinates (VTU); the five ablation
//! lesions, the nine cases' ablated fractions next to the paper's tab:LASystole (VTU + CSV), the
//! atrial activation from the sinus node with the eikonal solver of `ep` (control: LA first
//! reached, total activation; per case: tissue not reached); PNG views (anterior, posterior) of the
//! fibres and the lesions; with `--ep-refine N` the lesions also on the EP mesh (the myocardium
//! refined N times, 1:8); `activation`: the whole-heart activation times of the study cases
//! (`anatomy::case_activation`, issue 11) per mechanics tet, with the paper's activation numbers
//! beside ours. The landmark file `MESH.landmarks.json` must sit next to the mesh.

use anatomy::Heart;
use anatomy::ldrb::LdrbAngles;
use anatomy::lesions::{Lesion, LesionParams};
use anatomy::quality::{enclosed_volume, min_hops, quality, region_volumes, watertight};
use anyhow::Context;
use clap::{Args, Subcommand};
use fem::vtu::{Encoding, Vtu};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Subcommand)]
pub enum MeshCmd {
    /// Quality (dihedral angles, aspect ratio), elements through each wall, region and cavity volumes.
    Info(MeshArgs),
    /// Fibres (LDRB ventricles, rule-based atria), coordinates and stimulus sites -> DIR/<mesh>_fibres.vtu, .png.
    Fibres(OutArgs),
    /// The five lesions and the nine cases (AT, IT vs the paper) -> DIR/<mesh>_lesions.vtu, .png, DIR/lesions.csv.
    Lesions(OutArgs),
    /// Whole-heart activation times (atria from the sinus node, ventricles from the fascicle sites
    /// at the AV delay) per case on the EP mesh, per tet of the mechanics mesh -> DIR/<mesh>_activation.vtu,
    /// DIR/activation.csv; the paper's activation numbers beside ours.
    Activation(ActivationArgs),
}

#[derive(Args)]
pub struct ActivationArgs {
    pub mesh: PathBuf,
    /// physical group of the file under another name: PROJECT_NAME=NAME_IN_FILE (repeat)
    #[arg(long = "tag")]
    pub tags: Vec<String>,
    /// output directory
    #[arg(long, default_value = "results/mesh")]
    pub out: PathBuf,
    /// case: Control or lesions joined by '+' (PVI+AL+BL); repeat; `paper` = the ten cases of
    /// tab:LASystole; `study` = those plus Control, PVI+AL, PVI+RL at conductivity x 0.75 and x 0.5
    #[arg(long = "case", default_values_t = vec!["study".to_string()])]
    pub cases: Vec<String>,
    /// factor on the atrial conductivity for the named cases (0 < k <= 2; velocity x sqrt(k))
    #[arg(long, default_value_t = 1.0)]
    pub conductivity: f64,
    /// EP mesh: the myocardium refined this many times (1:8 each; 0 = the mechanics mesh)
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(0..=3))]
    pub ep_refine: u32,
    /// do not write the VTU
    #[arg(long)]
    pub no_vtu: bool,
}

#[derive(Args)]
pub struct MeshArgs {
    /// MSH 4.1 mesh (metres) with its .landmarks.json
    pub mesh: PathBuf,
    /// physical group of the file under another name: PROJECT_NAME=NAME_IN_FILE (repeat), e.g.
    /// --tag LV=lv_myocardium --tag LA_endo=la_endocardium
    #[arg(long = "tag")]
    pub tags: Vec<String>,
}

#[derive(Args)]
pub struct OutArgs {
    pub mesh: PathBuf,
    /// physical group of the file under another name: PROJECT_NAME=NAME_IN_FILE (repeat)
    #[arg(long = "tag")]
    pub tags: Vec<String>,
    /// output directory
    #[arg(long, default_value = "results/mesh")]
    pub out: PathBuf,
    /// atrial activation model: eikonal (ep::Eikonal, anisotropic) or graph (Dijkstra, isotropic --speed)
    #[arg(long, default_value = "eikonal", value_parser = ["eikonal", "graph"])]
    pub activation: String,
    /// factor on the default atrial conduction velocities (eikonal; bulk 1.2 / 0.6 m/s along /
    /// across the fibres, crista terminalis and pectinate muscles 1.6 / 0.6, Bachmann's bundle 2.0 / 0.7)
    #[arg(long, default_value_t = 1.0)]
    pub cv_scale: f64,
    /// conduction speed of the graph activation (m/s)
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// do not write the PNG views
    #[arg(long)]
    pub no_png: bool,
    /// lesions only: also build the EP mesh, the myocardium refined this many times (1:8 each),
    /// place the lesions on it and write DIR/<mesh>_ep<N>_lesions.vtu (0: mechanics mesh only)
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=3))]
    pub ep_refine: u32,
}

/// Activation times (s, per global node, INFINITY = not reached) from the sinus node with the
/// `ablated` tets blocked, by the model chosen in `a`.
fn atrial_times(
    h: &Heart,
    fields: &anatomy::heart::AtrialFields,
    ablated: &[bool],
    a: &OutArgs,
) -> anatomy::Result<Vec<f64>> {
    if a.activation == "graph" {
        return h.atrial_activation(ablated, a.speed);
    }
    let v = anatomy::conduction::AtrialVelocities::DEFAULT.scaled(a.cv_scale);
    let c = h.atrial_conduction(fields, ablated, v)?;
    let m = &c.sub.mesh;
    let eik = ep::eikonal::Eikonal::new(&m.nodes, &m.tets, c.frames, &c.velocities)
        .map_err(|e| anatomy::AnatomyError::Invalid(format!("eikonal: {e}")))?;
    let (t, _) = eik
        .solve(&c.sources, 1e-6)
        .map_err(|e| anatomy::AnatomyError::Invalid(format!("eikonal: {e}")))?;
    Ok(c.to_global_seconds(h.mesh.n_nodes(), &t))
}

pub fn run(cmd: MeshCmd) -> anyhow::Result<()> {
    match cmd {
        MeshCmd::Info(a) => info(a),
        MeshCmd::Fibres(a) => fibres(a),
        MeshCmd::Lesions(a) => lesions(a),
        MeshCmd::Activation(a) => activation(a),
    }
}

fn load(p: &PathBuf, tags: &[String]) -> anyhow::Result<Heart> {
    let t = Instant::now();
    let map = anatomy::heart::parse_tag_pairs(tags).map_err(|e| anyhow::anyhow!(e))?;
    let h = Heart::load_mapped(p, &map).with_context(|| format!("loading {}", p.display()))?;
    eprintln!(
        "loaded {} ({} nodes, {} tets) in {:.2} s",
        p.display(),
        h.mesh.n_nodes(),
        h.mesh.n_tets(),
        t.elapsed().as_secs_f64()
    );
    Ok(h)
}

fn stem(p: &std::path::Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "mesh".into())
}

fn endo_myo(h: &Heart, c: &str) -> Vec<u32> {
    h.endo_wall_nodes(c).unwrap_or_default()
}

fn info(a: MeshArgs) -> anyhow::Result<()> {
    let h = load(&a.mesh, &a.tags)?;
    let m = &h.mesh;
    println!("| region | tets | volume (mL) | min dihedral (deg) | max AR | mean AR | AR > 10 |");
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    let vols = region_volumes(m);
    for (tag, name) in &m.region_names {
        let q = quality(m, |e| m.regions[e] == *tag);
        if q.n_tets == 0 {
            continue;
        }
        println!(
            "| {name} | {} | {:.2} | {:.2} | {:.1} | {:.2} | {:.2} % |",
            q.n_tets,
            vols.get(tag).copied().unwrap_or(0.0) * 1e6,
            q.min_dihedral_deg,
            q.max_aspect_ratio,
            q.mean_aspect_ratio,
            100.0 * q.frac_ar_above_10
        );
    }
    let q = quality(m, |_| true);
    println!(
        "| all | {} | {:.2} | {:.2} | {:.1} | {:.2} | {:.2} % |",
        q.n_tets,
        m.volume() * 1e6,
        q.min_dihedral_deg,
        q.max_aspect_ratio,
        q.mean_aspect_ratio,
        100.0 * q.frac_ar_above_10
    );
    println!();
    println!("| cavity | volume (mL) | triangles | watertight |");
    println!("| --- | --- | --- | --- |");
    for c in ["LV", "RV", "LA", "RA"] {
        let tris = h.cavity_surface(c)?;
        println!(
            "| {c} | {:.2} | {} | {} |",
            enclosed_volume(&m.nodes, &tris) * 1e6,
            tris.len(),
            watertight(&tris).ok()
        );
    }
    println!();
    println!("| wall | min elements through the wall |");
    println!("| --- | --- |");
    let reg = |n: &str| h.region(n).unwrap_or(i32::MIN);
    for (name, tag, from, to) in [
        (
            "LV free wall",
            reg("LV"),
            endo_myo(&h, "LV"),
            h.surface_nodes("V_epi")?,
        ),
        ("septum", reg("LV"), endo_myo(&h, "LV"), endo_myo(&h, "RV")),
        (
            "RV free wall",
            reg("RV"),
            endo_myo(&h, "RV"),
            h.surface_nodes("V_epi")?,
        ),
        (
            "LA",
            reg("LA"),
            endo_myo(&h, "LA"),
            h.surface_nodes("LA_epi")?,
        ),
        (
            "RA",
            reg("RA"),
            endo_myo(&h, "RA"),
            h.surface_nodes("RA_epi")?,
        ),
    ] {
        let hops = min_hops(m, |e| m.regions[e] == tag, &from, &to);
        println!(
            "| {name} | {} |",
            hops.map_or("not connected".into(), |x| x.to_string())
        );
    }
    Ok(())
}

fn fibres(a: OutArgs) -> anyhow::Result<()> {
    let h = load(&a.mesh, &a.tags)?;
    std::fs::create_dir_all(&a.out)?;
    let t = Instant::now();
    let v = h.ventricular_fields(&LdrbAngles::PAPER)?;
    let tv = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let at = h.atrial_fields()?;
    let ta = t.elapsed().as_secs_f64();
    let f = h.fibres(&v, &at);
    let n = h.mesh.n_nodes();
    let mut coord = vec![vec![-1.0; n]; 4];
    for (l, &g) in v.sub.node_global.iter().enumerate() {
        coord[0][g as usize] = v.coords.a[l];
        coord[1][g as usize] = v.coords.m[l];
        coord[2][g as usize] = v.coords.r[l];
        coord[3][g as usize] = v.coords.v[l];
    }
    let mut phi_a = vec![-1.0; n];
    let mut psi_a = vec![-1.0; n];
    for (l, &g) in at.sub.node_global.iter().enumerate() {
        phi_a[g as usize] = at.phi[l];
        psi_a[g as usize] = at.psi[l];
    }
    let mut site = vec![0.0; n];
    for (k, s) in h.fascicle_sites(&v).iter().enumerate() {
        println!(
            "site {} '{}': root node {} at (a, m, r, v) = ({:.3}, {:.3}, {:.3}, {}), {} nodes, t = {} s",
            k + 1,
            s.name,
            s.root,
            s.root_coords[0],
            s.root_coords[1],
            s.root_coords[2],
            s.root_coords[3],
            s.nodes.len(),
            s.time
        );
        for &x in &s.nodes {
            site[x as usize] = (k + 1) as f64;
        }
    }
    let sn = h.sinus_node()?;
    for &x in &sn.nodes {
        site[x as usize] = 10.0;
    }
    let path = a.out.join(format!("{}_fibres.vtu", stem(&a.mesh)));
    Vtu::new(&h.mesh)
        .cell_int("region", &h.mesh.regions)
        .cell_vector("f0", &f.f0)
        .cell_vector("s0", &f.s0)
        .cell_vector("n0", &f.n0)
        .point_scalar("cobiveco_a", &coord[0])
        .point_scalar("cobiveco_m", &coord[1])
        .point_scalar("cobiveco_r", &coord[2])
        .point_scalar("cobiveco_v", &coord[3])
        .point_scalar("atrial_transmural", &phi_a)
        .point_scalar("atrial_annulus_to_veins", &psi_a)
        .point_scalar("stimulus_site", &site)
        .write(&path, Encoding::Base64)?;
    println!(
        "ventricular Laplace fields, coordinates, LDRB fibres: {tv:.2} s; atrial fields and fibres: {ta:.2} s"
    );
    println!("wrote {}", path.display());
    if !a.no_png {
        let t = Instant::now();
        let png = a.out.join(format!("{}_fibres.png", stem(&a.mesh)));
        let (col, legend) = anatomy::render::atrial_bundle_colours(&h, &at);
        anatomy::render::render_fibres(&h, &f.f0, col, &legend, &png)?;
        println!(
            "wrote {} in {:.2} s",
            png.display(),
            t.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

fn lesions(a: OutArgs) -> anyhow::Result<()> {
    let h = load(&a.mesh, &a.tags)?;
    std::fs::create_dir_all(&a.out)?;
    let t = Instant::now();
    let params = LesionParams::default();
    let map = h.lesions(&params)?;
    let tl = t.elapsed().as_secs_f64();
    let la = h.region("LA")?;
    let t = Instant::now();
    let fields = h.atrial_fields()?;
    let tf = t.elapsed().as_secs_f64();
    let model = if a.activation == "graph" {
        format!("graph activation at {} m/s", a.speed)
    } else {
        format!("eikonal, default atrial velocities x {}", a.cv_scale)
    };
    let t = Instant::now();
    let none = vec![false; h.mesh.n_tets()];
    let ctrl = h.control_activation_from(atrial_times(&h, &fields, &none, &a)?)?;
    let tc = t.elapsed().as_secs_f64();
    println!(
        "control ({model}): LA first reached at {:.1} ms at ({:.1}, {:.1}, {:.1}) mm; total atrial activation {:.1} ms ({tc:.2} s)",
        ctrl.la_first * 1e3,
        ctrl.la_first_at[0] * 1e3,
        ctrl.la_first_at[1] * 1e3,
        ctrl.la_first_at[2] * 1e3,
        ctrl.total * 1e3
    );
    if let Ok(ia) = h.surface_nodes("interatrial") {
        // where on the RA-LA connection the LA is entered: relative to the contact patch's centre
        let c = ia.iter().fold([0.0; 3], |s, &v| {
            anatomy::vec3::add(s, h.mesh.nodes[v as usize])
        });
        let c = anatomy::vec3::scale(c, 1.0 / ia.len() as f64);
        let d = anatomy::vec3::sub(ctrl.la_first_at, c);
        let entry = h.mesh.nearest_node(ctrl.la_first_at) as u32;
        let l = fields.sub.node_local[entry as usize];
        let in_bb = (0..fields.sub.mesh.n_tets()).any(|e| {
            fields.bundle[e] == anatomy::atrial_fibres::Bundle::Bachmann
                && fields.sub.mesh.tets[e].contains(&l)
        });
        println!(
            "LA entry relative to the centre of the interatrial contact: {:.1} mm anterior, {:.1} mm superior; in Bachmann's bundle: {in_bb}",
            anatomy::vec3::dot(d, h.landmarks.anterior) * 1e3,
            d[2] * 1e3
        );
    }
    let t = Instant::now();
    let rows = h.ablation_table_with(&map, |mask| atrial_times(&h, &fields, mask, &a))?;
    println!(
        "atrial fields {tf:.2} s; nine cases ({model}) {:.2} s",
        t.elapsed().as_secs_f64()
    );
    let mut csv = String::from(
        "case,AT_percent,IT_percent,paper_AT_percent,paper_IT_percent,last_LA_activation_ms\n",
    );
    println!("| case | AT (%) | paper AT (%) | IT (%) | paper IT (%) | last LA activation (ms) |");
    println!("| --- | --- | --- | --- | --- | --- |");
    for r in &rows {
        println!(
            "| {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} |",
            r.name,
            100.0 * r.at,
            100.0 * r.paper_at,
            100.0 * r.it,
            100.0 * r.paper_it,
            r.total_activation * 1e3
        );
        csv += &format!(
            "{},{:.4},{:.4},{:.2},{:.2},{:.2}\n",
            r.name,
            100.0 * r.at,
            100.0 * r.it,
            100.0 * r.paper_at,
            100.0 * r.paper_it,
            r.total_activation * 1e3
        );
    }
    for l in Lesion::ALL {
        println!(
            "{}: {:.2} % of the LA",
            l.name(),
            100.0 * anatomy::lesions::fraction(&h.mesh, la, map.mask(l))
        );
    }
    std::fs::write(a.out.join("lesions.csv"), csv)?;
    {
        // the paper's activation numbers beside ours: whole-heart eikonal (case_activation) on
        // the EP mesh of --ep-refine (0: this mesh)
        use anatomy::case_activation::{ActivationOptions, WholeHeartActivation};
        let t = Instant::now();
        let w = WholeHeartActivation::new(
            &h,
            ActivationOptions {
                ep_levels: a.ep_refine,
                ..Default::default()
            },
        )?;
        let res = w.run_all(&paper_activation_cases()?)?;
        println!(
            "\nactivation beside the paper's (whole-heart eikonal, EP mesh {} level(s), {:.2} s; all cases: heart3d mesh activation):",
            a.ep_refine,
            t.elapsed().as_secs_f64()
        );
        paper_activation_table(&res);
    }
    let vtu = with_lesion_masks(Vtu::new(&h.mesh).cell_int("region", &h.mesh.regions), &map);
    let ctrl_t: Vec<f64> = ctrl
        .times
        .iter()
        .map(|t| if t.is_finite() { *t } else { -1.0 })
        .collect();
    let path = a.out.join(format!("{}_lesions.vtu", stem(&a.mesh)));
    vtu.point_scalar("control_activation_s", &ctrl_t)
        .write(&path, Encoding::Base64)?;
    if !a.no_png {
        let png = a.out.join(format!("{}_lesions.png", stem(&a.mesh)));
        anatomy::render::render_lesions(&h, &map, &png)?;
        println!("wrote {}", png.display());
    }
    println!(
        "lesion placement: {tl:.2} s; wrote {} and {}",
        path.display(),
        a.out.join("lesions.csv").display()
    );
    if a.ep_refine > 0 {
        ep_lesions(&h, &map, &params, &a)?;
    }
    Ok(())
}

/// The cases [`paper_activation_table`] needs: Control, PVI+AL, PVI+AL+RL, PVI+RL, and Control and
/// PVI+AL at 50 % atrial conductivity.
fn paper_activation_cases() -> anyhow::Result<Vec<anatomy::case_activation::ActivationCase>> {
    use anatomy::case_activation::ActivationCase;
    let mut v = Vec::new();
    for n in ["Control", "PVI+AL", "PVI+AL+RL", "PVI+RL"] {
        v.push(ActivationCase::parse(n)?);
    }
    for n in ["Control", "PVI+AL"] {
        v.push(ActivationCase::parse(n)?.with_conductivity(0.5)?);
    }
    Ok(v)
}

/// The paper's activation numbers (section "Results" and "Reduction of conduction velocity")
/// beside ours, from whichever of the cases were run.
fn paper_activation_table(results: &[anatomy::case_activation::CaseActivation]) {
    use anatomy::case_activation::ActivationSummary;
    type Pick = fn(&ActivationSummary) -> f64;
    let rows: [(&str, &str, f64, Pick, &str); 12] = [
        (
            "LA first activation, control",
            "Control",
            1.0,
            |s| s.la_first,
            "29 ms",
        ),
        (
            "last atrial activation, control",
            "Control",
            1.0,
            |s| s.atria_last,
            "97 ms",
        ),
        (
            "LA roof activation (patch mean), control",
            "Control",
            1.0,
            |s| s.roof_mean,
            "about 70 ms",
        ),
        (
            "LA roof activation (patch mean), PVI+AL+RL",
            "PVI+AL+RL",
            1.0,
            |s| s.roof_mean,
            "about 100 ms",
        ),
        (
            "LA roof activation (patch mean), PVI+RL",
            "PVI+RL",
            1.0,
            |s| s.roof_mean,
            "(delayed by RL)",
        ),
        (
            "last atrial activation, PVI+AL",
            "PVI+AL",
            1.0,
            |s| s.atria_last,
            "147 ms",
        ),
        (
            "LAA last activation, control",
            "Control",
            1.0,
            |s| s.laa_last,
            "-",
        ),
        (
            "LAA last activation, PVI+AL",
            "PVI+AL",
            1.0,
            |s| s.laa_last,
            "(147 ms total with AL)",
        ),
        (
            "LAA last activation, PVI+AL at 50 % conductivity",
            "PVI+AL",
            0.5,
            |s| s.laa_last,
            "up to 200 ms",
        ),
        (
            "last atrial activation, control at 50 % conductivity",
            "Control",
            0.5,
            |s| s.atria_last,
            "-",
        ),
        (
            "ventricles: first activation",
            "Control",
            1.0,
            |s| s.ventricles_first,
            "160 ms (AV delay)",
        ),
        (
            "ventricles: total activation (last - first)",
            "Control",
            1.0,
            |s| s.ventricles_last - s.ventricles_first,
            "not stated",
        ),
    ];
    println!();
    println!("| quantity | this model | paper |");
    println!("| --- | --- | --- |");
    for (q, n, k, pick, paper) in rows {
        let ours = results
            .iter()
            .find(|r| {
                r.case.name().split(' ').next() == Some(n)
                    && (r.case.conductivity_factor - k).abs() < 1e-12
            })
            .map_or("(case not run)".to_string(), |r| {
                format!("{:.1} ms", 1e3 * pick(&r.summary))
            });
        println!("| {q} | {ours} | {paper} |");
    }
}

/// One 0/1 cell field per lesion, named after it.
fn with_lesion_masks<'a>(mut vtu: Vtu<'a>, map: &anatomy::lesions::LesionMap) -> Vtu<'a> {
    for l in Lesion::ALL {
        let m: Vec<i32> = map.mask(l).iter().map(|&b| b as i32).collect();
        vtu = vtu.cell_int(l.name(), &m);
    }
    vtu
}

/// The lesions on the EP mesh (the myocardium refined `a.ep_refine` times) by the same rules `p`,
/// next to the mechanics mesh's fractions; VTU with the regions, lesions and the parent mechanics tet.
fn ep_lesions(
    h: &Heart,
    map: &anatomy::lesions::LesionMap,
    p: &LesionParams,
    a: &OutArgs,
) -> anyhow::Result<()> {
    let t = Instant::now();
    let (ep, r) = h.ep_heart(a.ep_refine)?;
    let tr = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let lf = ep.lesions(p)?;
    let tl = t.elapsed().as_secs_f64();
    println!(
        "EP mesh ({} level(s)): {} nodes, {} tets, {} boundary triangles; refinement {tr:.2} s, lesion placement {tl:.2} s",
        a.ep_refine,
        ep.mesh.n_nodes(),
        ep.mesh.n_tets(),
        ep.mesh.boundary.len()
    );
    let la = h.region("LA")?;
    println!("| lesion / case | mechanics mesh (% of LA) | EP mesh (% of LA) |");
    println!("| --- | --- | --- |");
    let mut rows: Vec<(String, Vec<Lesion>)> = Lesion::ALL
        .iter()
        .map(|&l| (l.name().to_string(), vec![l]))
        .collect();
    rows.extend(
        anatomy::lesions::CASES
            .iter()
            .skip(1)
            .map(|(n, ls, _, _)| (n.to_string(), ls.to_vec())),
    );
    for (name, ls) in &rows {
        println!(
            "| {name} | {:.2} | {:.2} |",
            100.0 * anatomy::lesions::fraction(&h.mesh, la, &map.union(ls)),
            100.0 * anatomy::lesions::fraction(&ep.mesh, la, &lf.union(ls))
        );
    }
    let parent: Vec<i32> = r.parent.iter().map(|&p| p as i32).collect();
    let vtu = with_lesion_masks(
        Vtu::new(&ep.mesh)
            .cell_int("region", &ep.mesh.regions)
            .cell_int("mechanics_tet", &parent),
        &lf,
    );
    let path = a
        .out
        .join(format!("{}_ep{}_lesions.vtu", stem(&a.mesh), a.ep_refine));
    let t = Instant::now();
    vtu.write(&path, Encoding::Base64)?;
    println!(
        "wrote {} ({:.2} s)",
        path.display(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

/// `heart3d mesh activation`: [`anatomy::case_activation::WholeHeartActivation`] for each case.
fn activation(a: ActivationArgs) -> anyhow::Result<()> {
    use anatomy::case_activation::{ActivationCase, ActivationOptions, WholeHeartActivation};
    // the cases first, so that a bad name fails before the set-up
    let mut cases = Vec::new();
    for c in &a.cases {
        if c == "paper" {
            cases.extend(ActivationCase::study_cases());
        } else if c == "study" {
            cases.extend(ActivationCase::study_cases());
            for k in [0.75, 0.5] {
                for n in ["Control", "PVI+AL", "PVI+RL"] {
                    cases.push(ActivationCase::parse(n)?.with_conductivity(k)?);
                }
            }
        } else {
            cases.push(
                ActivationCase::parse(c)
                    .with_context(|| "--case")?
                    .with_conductivity(a.conductivity)
                    .with_context(|| "--conductivity")?,
            );
        }
    }
    let h = load(&a.mesh, &a.tags)?;
    let t = Instant::now();
    let w = WholeHeartActivation::new(
        &h,
        ActivationOptions {
            ep_levels: a.ep_refine,
            ..Default::default()
        },
    )?;
    let t_setup = t.elapsed().as_secs_f64();
    println!(
        "EP mesh ({} level(s)): {} nodes, {} tets; set-up (refinement, fields, lesions, sites, ventricular eikonal) {t_setup:.2} s; fast layer {:.1} % of the ventricular tets",
        a.ep_refine,
        w.ep.mesh.n_nodes(),
        w.ep.mesh.n_tets(),
        100.0 * w.fast_layer.iter().filter(|&&b| b).count() as f64
            / w.fast_layer.len().max(1) as f64
    );
    let laa = if w.laa_is_appendage {
        "LAA"
    } else {
        "LAA stand-in patch"
    };
    println!(
        "| case | AT (%) | paper AT | IT (%) | paper IT | LA first (ms) | LA last (ms) | atria last (ms) | roof mean / last (ms) | {laa} last (ms) | ventricles first / last (ms) |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    let mut csv = String::from(
        "case,conductivity_factor,AT_percent,IT_percent,paper_AT_percent,paper_IT_percent,LA_first_ms,LA_last_ms,atria_last_ms,roof_mean_ms,roof_last_ms,LAA_last_ms,ventricles_first_ms,ventricles_last_ms\n",
    );
    let t_all = Instant::now();
    // the cases in parallel (one rayon task each)
    let results = w.run_all(&cases)?;
    let t_cases = t_all.elapsed().as_secs_f64();
    for r in &results {
        let (c, s) = (&r.case, &r.summary);
        let (pat, pit) = match (c.conductivity_factor == 1.0, c.paper_at_it()) {
            (true, Some((x, y))) => (format!("{x:.2}"), format!("{y:.2}")),
            _ => ("".into(), "".into()),
        };
        // the times of the table and the CSV, in their column order (ms)
        let ms = [
            s.la_first,
            s.la_last,
            s.atria_last,
            s.roof_mean,
            s.roof_last,
            s.laa_last,
            s.ventricles_first,
            s.ventricles_last,
        ]
        .map(|x| x * 1e3);
        let (at, it) = (100.0 * s.at, 100.0 * s.it);
        println!(
            "| {} | {at:.2} | {pat} | {it:.2} | {pit} | {:.1} | {:.1} | {:.1} | {:.1} / {:.1} | {:.1} | {:.1} / {:.1} |",
            c.name(),
            ms[0],
            ms[1],
            ms[2],
            ms[3],
            ms[4],
            ms[5],
            ms[6],
            ms[7]
        );
        let times: Vec<String> = ms.iter().map(|x| format!("{x:.3}")).collect();
        csv += &format!(
            "{},{},{at:.4},{it:.4},{pat},{pit},{}\n",
            c.name().split(' ').next().unwrap_or(""),
            c.conductivity_factor,
            times.join(",")
        );
    }
    println!(
        "{} cases in {t_cases:.2} s (in parallel; + set-up {t_setup:.2} s)",
        cases.len()
    );
    paper_activation_table(&results);
    std::fs::create_dir_all(&a.out)?;
    std::fs::write(a.out.join("activation.csv"), csv)?;
    if !a.no_vtu {
        let fields: Vec<(String, Vec<f64>)> = results
            .iter()
            .map(|r| {
                let name = format!(
                    "activation_s_{}",
                    r.case.name().replace(' ', "").replace(['(', ')'], "")
                );
                let v = r
                    .tet_times
                    .iter()
                    .map(|t| if t.is_finite() { *t } else { -1.0 })
                    .collect();
                (name, v)
            })
            .collect();
        let mut vtu = Vtu::new(&h.mesh).cell_int("region", &h.mesh.regions);
        for (n, v) in &fields {
            vtu = vtu.cell_scalar(n, v);
        }
        let path = a.out.join(format!("{}_activation.vtu", stem(&a.mesh)));
        vtu.write(&path, Encoding::Base64)?;
        println!(
            "wrote {} and {}",
            path.display(),
            a.out.join("activation.csv").display()
        );
    }
    Ok(())
}

//! Lesion isolation checked with the project's eikonal solver (`ep::Eikonal`, anisotropic, fast
//! iterative method) on the coarse heart (issue 6, "How it is checked"): the activation from the
//! sinus node reaches the whole left atrium in the control, never reaches the vein ostia behind the
//! PVI rings, reaches the posterior wall with PVI and PVI+RL but not with PVI+BL (the box), and
//! does not cross any single line (RL, MIL, AL): a wave started just beside the middle of a line
//! reaches the point just across it only after a detour around the line's end, at least twice the
//! time it needs without the line. On the default mesh, the control activation is compared with
//! the paper's (LA first reached after 29 ms at Bachmann's bundle, total atrial activation 97 ms).
//! Mesh: models/meshes/heart_coarse.msh, heart_default.msh (+ .landmarks.json).

use anatomy::Heart;
use anatomy::conduction::AtrialVelocities;
use anatomy::heart::AtrialFields;
use anatomy::lesions::{Lesion, LesionMap, LesionParams};
use anatomy::vec3::{V3, add, cross, dist, dot, normalize, scale, sub};
use ep::eikonal::Eikonal;
use std::sync::OnceLock;

/// The atrial conduction of `heart3d mesh lesions` (bundles faster than the bulk).
const V: AtrialVelocities = AtrialVelocities::DEFAULT;

struct Setup {
    h: Heart,
    fields: AtrialFields,
    lesions: LesionMap,
}

fn setup() -> &'static Setup {
    static S: OnceLock<Setup> = OnceLock::new();
    S.get_or_init(|| {
        let h = Heart::load(anatomy::meshes_dir().join("heart_coarse.msh")).expect("coarse mesh");
        let fields = h.atrial_fields().expect("atrial fields");
        let lesions = h.lesions(&LesionParams::default()).expect("lesions");
        Setup { h, fields, lesions }
    })
}

/// Eikonal activation (s per global node, INFINITY = never reached) with the `ablated` tets
/// blocked, from the sinus node or, if given, from one global node.
fn activate(s: &Setup, ablated: &[bool], source: Option<u32>) -> Vec<f64> {
    let mut c = s.h.atrial_conduction(&s.fields, ablated, V).unwrap();
    if let Some(g) = source {
        let l = c.sub.node_local[g as usize];
        assert_ne!(l, anatomy::submesh::NONE);
        c.sources = vec![(l as usize, 0.0)];
    }
    let m = &c.sub.mesh;
    let eik = Eikonal::new(&m.nodes, &m.tets, c.frames, &c.velocities).unwrap();
    let (t, _) = eik.solve(&c.sources, 1e-9).unwrap();
    c.to_global_seconds(s.h.mesh.n_nodes(), &t)
}

fn la_nodes(h: &Heart) -> Vec<u32> {
    let la = h.region("LA").unwrap();
    let mut v: Vec<u32> = h
        .mesh
        .tets
        .iter()
        .zip(&h.mesh.regions)
        .filter(|(_, r)| **r == la)
        .flat_map(|(t, _)| *t)
        .collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// The LA node on the posterior wall between the four veins (nearest the mean ostium).
fn posterior_wall(h: &Heart) -> u32 {
    let lm = &h.landmarks;
    let mean = ["LSPV", "LIPV", "RSPV", "RIPV"]
        .iter()
        .fold([0.0; 3], |a, n| add(a, lm.vein(n).ostium));
    let mean = scale(mean, 0.25);
    *la_nodes(h)
        .iter()
        .min_by(|&&a, &&b| {
            dist(h.mesh.nodes[a as usize], mean).total_cmp(&dist(h.mesh.nodes[b as usize], mean))
        })
        .unwrap()
}

#[test]
fn eikonal_control_pvi_and_box_isolation() {
    let s = setup();
    let h = &s.h;
    let la = la_nodes(h);
    let none = vec![false; h.mesh.n_tets()];
    let t0 = activate(s, &none, None);
    assert!(
        la.iter().all(|&v| t0[v as usize].is_finite()),
        "control: LA not fully activated"
    );
    // the LA is entered through Bachmann's bundle: its earliest node is a vertex of a BB tet
    let first = *la
        .iter()
        .min_by(|&&a, &&b| t0[a as usize].total_cmp(&t0[b as usize]))
        .unwrap();
    let f = &s.fields;
    let in_bb = (0..f.sub.mesh.n_tets()).any(|e| {
        f.bundle[e] == anatomy::atrial_fibres::Bundle::Bachmann
            && f.sub.mesh.tets[e].contains(&f.sub.node_local[first as usize])
    });
    eprintln!(
        "control: LA first reached at {:.1} ms",
        t0[first as usize] * 1e3
    );
    assert!(in_bb, "LA first reached outside Bachmann's bundle");
    let pvi = s.lesions.union(&[Lesion::Pvi]);
    let t = activate(s, &pvi, None);
    for vein in ["LSPV", "LIPV", "RSPV", "RIPV"] {
        let ost = h.surface_nodes(&format!("ostium_{vein}")).unwrap();
        assert!(
            ost.iter().all(|&v| t[v as usize].is_infinite()),
            "PVI: {vein} ostium activated"
        );
        // control: the same ostium is active
        assert!(ost.iter().any(|&v| t0[v as usize].is_finite()));
    }
    let post = posterior_wall(h);
    assert!(
        t[post as usize].is_finite(),
        "PVI alone isolates the posterior wall"
    );
    let t_rl = activate(s, &s.lesions.union(&[Lesion::Pvi, Lesion::Rl]), None);
    assert!(
        t_rl[post as usize].is_finite(),
        "PVI+RL isolates the posterior wall"
    );
    let t_bl = activate(s, &s.lesions.union(&[Lesion::Pvi, Lesion::Bl]), None);
    assert!(
        t_bl[post as usize].is_infinite(),
        "PVI+BL: posterior wall activated"
    );
    // the box isolates a patch of the wall, not a single node
    let isolated_bl = la
        .iter()
        .filter(|&&v| t_bl[v as usize].is_infinite())
        .count();
    let isolated_pvi = la.iter().filter(|&&v| t[v as usize].is_infinite()).count();
    assert!(
        isolated_bl > isolated_pvi + 10,
        "box adds only {} isolated nodes",
        isolated_bl - isolated_pvi
    );
}

/// Middle of the arc of a line lesion (from `c` towards p and q) on the LA wall, and the unit
/// normal of its plane.
fn arc_middle(h: &Heart, c: V3, p: V3, q: V3) -> (V3, V3) {
    let (u, w) = (normalize(sub(p, c)).unwrap(), normalize(sub(q, c)).unwrap());
    let d = normalize(add(u, w)).unwrap();
    let n = normalize(cross(u, w)).unwrap();
    // LA node closest to the ray c + s d, s > 0 (not to its backward extension, which meets the
    // opposite wall)
    let off_ray = |x: V3| {
        let r = sub(x, c);
        if dot(r, d) <= 0.0 {
            f64::INFINITY
        } else {
            anatomy::vec3::norm(sub(r, scale(d, dot(r, d))))
        }
    };
    let best = la_nodes(h)
        .into_iter()
        .map(|v| h.mesh.nodes[v as usize])
        .min_by(|a, b| off_ray(*a).total_cmp(&off_ray(*b)))
        .unwrap();
    (best, n)
}

/// A node of a conducting LA tet near `x` (not a vertex of an ablated tet).
fn conducting_node_near(h: &Heart, ablated: &[bool], x: V3) -> u32 {
    let la = h.region("LA").unwrap();
    let mut touched = vec![false; h.mesh.n_nodes()];
    for (e, t) in h.mesh.tets.iter().enumerate() {
        if ablated[e] {
            for &v in t {
                touched[v as usize] = true;
            }
        }
    }
    let mut best = (f64::INFINITY, u32::MAX);
    for (e, t) in h.mesh.tets.iter().enumerate() {
        if h.mesh.regions[e] != la || ablated[e] {
            continue;
        }
        for &v in t {
            let d = dist(h.mesh.nodes[v as usize], x);
            if !touched[v as usize] && d < best.0 {
                best = (d, v);
            }
        }
    }
    best.1
}

#[test]
fn eikonal_front_does_not_cross_the_lines() {
    let s = setup();
    let h = &s.h;
    let lm = &h.landmarks;
    let c = lm.la_center;
    let o = |n: &str| lm.vein(n).ostium;
    let up = [0.0, 0.0, 1.0];
    let roof = add(
        c,
        scale(
            normalize(add(scale(up, 0.8), scale(lm.anterior, 0.6))).unwrap(),
            0.02,
        ),
    );
    let none = vec![false; h.mesh.n_tets()];
    for (lesion, p, q) in [
        (Lesion::Rl, o("LSPV"), o("RSPV")),
        (Lesion::Mil, o("LIPV"), lm.valves.mitral),
        (Lesion::Al, o("RSPV"), roof),
    ] {
        let mask = s.lesions.mask(lesion);
        let (mid, n) = arc_middle(h, c, p, q);
        let off = 0.5 * LesionParams::default().width + 4e-3;
        let a = conducting_node_near(h, mask, add(mid, scale(n, off)));
        let b = conducting_node_near(h, mask, add(mid, scale(n, -off)));
        let (xa, xb) = (h.mesh.nodes[a as usize], h.mesh.nodes[b as usize]);
        assert!(
            dot(sub(xa, mid), n) > 0.0 && dot(sub(xb, mid), n) < 0.0,
            "{}: probe nodes not on opposite sides",
            lesion.name()
        );
        let open = activate(s, &none, Some(a))[b as usize];
        let blocked = activate(s, mask, Some(a))[b as usize];
        eprintln!(
            "{}: |a-b| = {:.1} mm, t open {:.1} ms, with the line {:.1} ms",
            lesion.name(),
            dist(xa, xb) * 1e3,
            open * 1e3,
            blocked * 1e3
        );
        assert!(open.is_finite() && blocked.is_finite());
        assert!(
            blocked > 2.0 * open,
            "{}: the front crosses the line ({:.1} ms with it, {:.1} ms without)",
            lesion.name(),
            blocked * 1e3,
            open * 1e3
        );
    }
}

/// The control activation on the default mesh against the paper's numbers (section "Results",
/// healthy control: LA entered via Bachmann's bundle after 29 ms, last atrial activation 97 ms),
/// within 25 %.
#[test]
fn default_mesh_control_activation_near_the_papers() {
    let h = Heart::load(anatomy::meshes_dir().join("heart_default.msh")).expect("default mesh");
    let fields = h.atrial_fields().unwrap();
    let s = Setup {
        lesions: h.lesions(&LesionParams::default()).unwrap(),
        h,
        fields,
    };
    let none = vec![false; s.h.mesh.n_tets()];
    let c =
        s.h.control_activation_from(activate(&s, &none, None))
            .unwrap();
    eprintln!(
        "default mesh: LA first {:.1} ms, total {:.1} ms",
        c.la_first * 1e3,
        c.total * 1e3
    );
    assert!(
        (c.la_first * 1e3 - 29.0).abs() < 0.25 * 29.0,
        "LA first reached after {:.1} ms (paper 29 ms)",
        c.la_first * 1e3
    );
    assert!(
        (c.total * 1e3 - 97.0).abs() < 0.25 * 97.0,
        "total atrial activation {:.1} ms (paper 97 ms)",
        c.total * 1e3
    );
    let entry = s.h.mesh.nearest_node(c.la_first_at) as u32;
    let l = s.fields.sub.node_local[entry as usize];
    assert!(
        (0..s.fields.sub.mesh.n_tets()).any(|e| s.fields.bundle[e]
            == anatomy::atrial_fibres::Bundle::Bachmann
            && s.fields.sub.mesh.tets[e].contains(&l)),
        "LA entered outside Bachmann's bundle"
    );
}

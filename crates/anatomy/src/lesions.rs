//! Rule-based ablation lesions in the left atrium (paper section "Modeling of ablation scars", after
//! Krueger et al. 2013 and Loewe et al. 2016): transmural; the paper's mean width is 5 mm, here the
//! lines RL, BL, MIL are 5 mm wide and the PVI rings and the AL 4 mm ([`PVI_WIDTH`], [`AL_WIDTH`]),
//! which brings the ablated fractions of this smaller LA within 13 % of tab:LASystole on the EP mesh.
//!
//! * PVI: a wide circumferential ring around each ipsilateral vein pair: the level set
//!   d_pair(x) = R of the shortest path distance (along the LA's mesh edges) from the pair's ostia,
//!   R = gap/2 + `pvi_margin`, gap the distance between the two ostia of the pair; a single closed
//!   curve on the LA wall around both veins.
//! * RL (roof line): the arc of the LA wall in the plane through the LA centre and the two superior
//!   ostia, between them (over the roof). BL (posterior box) = RL plus the floor line between the
//!   inferior aspects of the two PVI rings (the arc in the plane through the LA centre and the two
//!   inferior ostia moved down by the vein radius plus the ring radius); with the PVI rings it
//!   encloses the posterior wall. Through the inferior ostia centres instead (`bl_floor = 0`) the
//!   box of this LA, whose inferior veins sit at its equator, left IT at 0.71-0.78x tab:LASystole's.
//! * MIL: the arc from the left inferior ostium to the lateral mitral annulus.
//! * AL: the arc from the right superior ostium over the anterior roof to the anterior mitral annulus.
//!
//! A tet is ablated when its centroid is within w/2 of the curve's level set / plane, or when the
//! level set passes through it (its vertices lie on both sides). The second rule makes the lesion
//! electrically closed: two conducting tets on opposite sides never share a vertex. Lesions are
//! applied to LA tets only and work on any mesh with the same tags and landmarks (mechanics or EP).

use crate::activation::multi_source_dijkstra;
use crate::landmarks::Landmarks;
use crate::quality::node_adjacency;
use crate::vec3::{V3, add, angle, centroid, cross, dot, normalize, scale, sub};
use fem::TetMesh;

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Lesion {
    Pvi,
    Mil,
    Al,
    Rl,
    Bl,
}

impl Lesion {
    pub const ALL: [Lesion; 5] = [Lesion::Pvi, Lesion::Mil, Lesion::Al, Lesion::Rl, Lesion::Bl];
    pub fn name(self) -> &'static str {
        match self {
            Lesion::Pvi => "PVI",
            Lesion::Mil => "MIL",
            Lesion::Al => "AL",
            Lesion::Rl => "RL",
            Lesion::Bl => "BL",
        }
    }
}

/// The nine ablation cases of the paper's study (tab:LASystole), with the paper's AT and IT (%).
pub const CASES: [(&str, &[Lesion], f64, f64); 9] = [
    ("PVI", &[Lesion::Pvi], 8.67, 14.30),
    ("PVI+BL", &[Lesion::Pvi, Lesion::Bl], 12.18, 28.96),
    ("PVI+AL", &[Lesion::Pvi, Lesion::Al], 11.22, 17.69),
    (
        "PVI+AL+BL",
        &[Lesion::Pvi, Lesion::Al, Lesion::Bl],
        14.72,
        32.35,
    ),
    (
        "PVI+AL+RL",
        &[Lesion::Pvi, Lesion::Al, Lesion::Rl],
        13.31,
        20.28,
    ),
    ("PVI+MIL", &[Lesion::Pvi, Lesion::Mil], 10.03, 16.10),
    (
        "PVI+MIL+BL",
        &[Lesion::Pvi, Lesion::Mil, Lesion::Bl],
        13.53,
        30.76,
    ),
    (
        "PVI+MIL+RL",
        &[Lesion::Pvi, Lesion::Mil, Lesion::Rl],
        12.12,
        18.68,
    ),
    ("PVI+RL", &[Lesion::Pvi, Lesion::Rl], 10.76, 16.88),
];

/// Default PVI ring width (m): narrower than the paper's 5 mm mean so that the ablated fractions of
/// this smaller LA match tab:LASystole within 20 % (docs/verification-anatomy.md, issue 11; 4 mm
/// until the LA got its broad floor in issue 12, which left it 10 % less wall: at 4 mm PVI+AL then
/// ablated 22.5 % more than the paper's, at 3.5 mm 10.9 %).
pub const PVI_WIDTH: f64 = 3.5e-3;
/// Default anterior-line width (m), likewise (this AL is long relative to the LA; at 3 mm the EP
/// mesh's band leaks).
pub const AL_WIDTH: f64 = 4e-3;

#[derive(Debug, Clone, Copy)]
pub struct LesionParams {
    /// width (m) of the line lesions RL, BL, MIL (the paper: 5 mm on average)
    pub width: f64,
    /// width (m) of the PVI rings
    pub pvi_width: f64,
    /// width (m) of the anterior line
    pub al_width: f64,
    /// distance of the PVI ring beyond half the gap between the ostia of a pair (m)
    pub pvi_margin: f64,
    /// how far line ends are extended past the mitral annulus point (m)
    pub annulus_overshoot: f64,
    /// where the BL floor line meets the PVI rings: 1 = at their lowest point (the ostium moved
    /// down by the vein radius plus the ring radius), 0 = through the inferior ostia centres
    pub bl_floor: f64,
}

impl Default for LesionParams {
    fn default() -> Self {
        Self {
            width: 5e-3,
            pvi_width: PVI_WIDTH,
            al_width: AL_WIDTH,
            pvi_margin: 3e-3,
            annulus_overshoot: 6e-3,
            bl_floor: 1.0,
        }
    }
}

/// Ablated tets of the left atrium for each basic lesion.
#[derive(Debug, Clone)]
pub struct LesionMap {
    /// per lesion, per tet of the mesh
    pub masks: Vec<(Lesion, Vec<bool>)>,
    pub la_tag: i32,
}

impl LesionMap {
    pub fn mask(&self, l: Lesion) -> &[bool] {
        &self
            .masks
            .iter()
            .find(|(k, _)| *k == l)
            .expect("all lesions built")
            .1
    }
    /// Union of the lesions of a case.
    pub fn union(&self, ls: &[Lesion]) -> Vec<bool> {
        let n = self.masks[0].1.len();
        (0..n)
            .map(|e| ls.iter().any(|&l| self.mask(l)[e]))
            .collect()
    }
}

/// Place the five lesions on the LA tets (`la_tag`) of `mesh`; `ostium_nodes[name]` are the mesh
/// nodes of the LA-vein interface of that vein.
pub fn place(
    mesh: &TetMesh,
    la_tag: i32,
    lm: &Landmarks,
    ostium_nodes: &std::collections::BTreeMap<String, Vec<u32>>,
    p: &LesionParams,
) -> crate::Result<LesionMap> {
    let in_la = |e: usize| mesh.regions[e] == la_tag;
    let adj = node_adjacency(mesh, in_la);
    let hw = 0.5 * p.width;
    let mut masks = Vec::new();

    // --- PVI: level set of the pair distance
    let mut pvi = vec![false; mesh.n_tets()];
    // ring radius beyond the ostium rim, per pair (left, right): where the BL floor line meets it
    let mut ring_r = [0.0; 2];
    for (k, (a, b)) in [("LSPV", "LIPV"), ("RSPV", "RIPV")].into_iter().enumerate() {
        let src = |name: &str| -> crate::Result<Vec<(u32, f64)>> {
            let v = ostium_nodes
                .get(name)
                .filter(|v| !v.is_empty())
                .ok_or_else(|| {
                    crate::AnatomyError::Invalid(format!(
                        "no LA nodes on the ostium of {name} (surface 'ostium_{name}')"
                    ))
                })?;
            Ok(v.iter().map(|&i| (i, 0.0)).collect())
        };
        let da = multi_source_dijkstra(mesh, &adj, &src(a)?, 1.0);
        let gap = ostium_nodes[b]
            .iter()
            .map(|&i| da[i as usize])
            .fold(f64::INFINITY, f64::min);
        let mut s = src(a)?;
        s.extend(src(b)?);
        let d = multi_source_dijkstra(mesh, &adj, &s, 1.0);
        let r = 0.5 * gap + p.pvi_margin;
        ring_r[k] = r;
        level_set_band(
            mesh,
            &in_la,
            |v| d[v as usize] - r,
            0.5 * p.pvi_width,
            &mut pvi,
        );
    }
    masks.push((Lesion::Pvi, pvi));

    let c = lm.la_center;
    let o = |n: &str| lm.vein(n).ostium;
    let mitral = lm.valves.mitral;
    let up = normalize(sub(lm.lv_axis.base_center, lm.lv_axis.apex_epi)).unwrap_or([0.0, 0.0, 1.0]);
    let ant = lm.anterior;
    let lateral = {
        // away from the RA, in the valve plane
        let d = sub(mitral, lm.ra_center);
        let d = sub(d, scale(up, dot(d, up)));
        normalize(d).unwrap_or([-1.0, 0.0, 0.0])
    };
    // annulus points: on the mitral orifice rim, pushed below the valve plane so the line reaches it
    let ann_r = annulus_radius(mesh, &in_la, mitral, up);
    let below = scale(up, -p.annulus_overshoot);
    let m_lat = add(add(mitral, scale(lateral, ann_r)), below);
    let m_ant = add(add(mitral, scale(ant, ann_r)), below);

    let mut rl = vec![false; mesh.n_tets()];
    arc_band(mesh, &in_la, c, o("LSPV"), o("RSPV"), hw, &mut rl);
    masks.push((Lesion::Rl, rl.clone()));
    // BL floor: the inferior line joins the inferior aspects of the two PVI rings (the box's lower
    // corners), not the inferior ostia centres, which on this LA sit at its equator; each end is
    // the ostium moved down by the vein radius plus the ring radius (`bl_floor`: the fraction of
    // that drop; 0 = the ostium centres), and the arc runs `BL_JOIN` rad into each ring
    let floor_end = |name: &str, k: usize| {
        let drop = p.bl_floor * (lm.vein(name).radius + ring_r[k]);
        sub(o(name), scale(up, drop))
    };
    let mut bl = rl;
    let (fl, fr) = (floor_end("LIPV", 0), floor_end("RIPV", 1));
    arc_band_ext(mesh, &in_la, c, fl, fr, hw, BL_JOIN, &mut bl);
    masks.push((Lesion::Bl, bl));
    let mut mil = vec![false; mesh.n_tets()];
    arc_band(mesh, &in_la, c, o("LIPV"), m_lat, hw, &mut mil);
    masks.push((Lesion::Mil, mil));
    // AL via a waypoint on the anterior roof (the direct arc would run posteriorly)
    let roof = {
        let d = normalize(add(scale(up, 0.8), scale(ant, 0.6))).unwrap();
        add(c, scale(d, 0.02))
    };
    let mut al = vec![false; mesh.n_tets()];
    // the two arcs overlap by AL_JOIN rad at the waypoint, so that the kinked line stays closed
    // on coarse meshes (without it, the 7 mm tets of the coarse mesh leave a gap at the kink)
    let hw_al = 0.5 * p.al_width;
    arc_band_ext(mesh, &in_la, c, o("RSPV"), roof, hw_al, AL_JOIN, &mut al);
    arc_band_ext(mesh, &in_la, c, roof, m_ant, hw_al, AL_JOIN, &mut al);
    masks.push((Lesion::Al, al));
    masks.sort_by_key(|(l, _)| *l);
    Ok(LesionMap { masks, la_tag })
}

/// Mark tets of `keep` whose vertex values of `f` change sign or whose centroid value (the mean of
/// the vertex values) is within `hw` of zero.
fn level_set_band(
    mesh: &TetMesh,
    keep: &impl Fn(usize) -> bool,
    f: impl Fn(u32) -> f64,
    hw: f64,
    out: &mut [bool],
) {
    for (e, t) in mesh.tets.iter().enumerate() {
        if !keep(e) {
            continue;
        }
        let vals = t.map(&f);
        if vals.iter().any(|v| !v.is_finite()) {
            continue;
        }
        let lo = vals.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let mean = vals.iter().sum::<f64>() / 4.0;
        if (lo <= 0.0 && hi >= 0.0) || mean.abs() < hw {
            out[e] = true;
        }
    }
}

/// The band around the plane through c, p, q, restricted to the wedge between the rays c->p and c->q.
fn arc_band(
    mesh: &TetMesh,
    keep: &impl Fn(usize) -> bool,
    c: V3,
    p: V3,
    q: V3,
    hw: f64,
    out: &mut [bool],
) {
    arc_band_ext(mesh, keep, c, p, q, hw, 0.0, out)
}

/// Angle (rad) by which the BL floor line runs past its ends into the PVI rings (about 2.5 mm).
const BL_JOIN: f64 = 0.1;

/// Angle (rad) by which each arc of the kinked AL extends past its ends (about 4 mm on this LA).
const AL_JOIN: f64 = 0.15;

/// [`arc_band`] with the wedge widened by `ext` rad beyond each end.
#[allow(clippy::too_many_arguments)]
fn arc_band_ext(
    mesh: &TetMesh,
    keep: &impl Fn(usize) -> bool,
    c: V3,
    p: V3,
    q: V3,
    hw: f64,
    ext: f64,
    out: &mut [bool],
) {
    let (u, w) = (sub(p, c), sub(q, c));
    let Some(n) = normalize(cross(u, w)) else {
        return;
    };
    let full = angle(u, w);
    let in_wedge = |x: V3| {
        let d = sub(x, c);
        let d = sub(d, scale(n, dot(d, n)));
        angle(d, u) + angle(d, w) <= full + 2.0 * ext + 1e-6
    };
    for (e, t) in mesh.tets.iter().enumerate() {
        if !keep(e) || !in_wedge(centroid(mesh, e)) {
            continue;
        }
        let vals = t.map(|v| dot(n, sub(mesh.nodes[v as usize], c)));
        let lo = vals.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let mean = vals.iter().sum::<f64>() / 4.0;
        if (lo <= 0.0 && hi >= 0.0) || mean.abs() < hw {
            out[e] = true;
        }
    }
}

/// Radius of the LA opening onto the mitral valve: mean distance from the valve centre of the LA
/// nodes lying in the valve plane on the cavity side (the inner rim).
fn annulus_radius(mesh: &TetMesh, in_la: &impl Fn(usize) -> bool, mitral: V3, up: V3) -> f64 {
    let mut rmin = f64::INFINITY;
    for (e, t) in mesh.tets.iter().enumerate() {
        if !in_la(e) {
            continue;
        }
        for &v in t {
            let d = sub(mesh.nodes[v as usize], mitral);
            if dot(d, up).abs() < 1e-4 {
                rmin = rmin.min(crate::vec3::norm(d));
            }
        }
    }
    if rmin.is_finite() { rmin } else { 0.012 }
}

/// Volume fraction of the tets with `mask` among the tets with `region` (0..1).
pub fn fraction(mesh: &TetMesh, region: i32, mask: &[bool]) -> f64 {
    let mut tot = 0.0;
    let mut abl = 0.0;
    for (e, &m) in mask.iter().enumerate() {
        if mesh.regions[e] == region {
            let v = mesh.tet_volume(e).abs();
            tot += v;
            if m {
                abl += v;
            }
        }
    }
    abl / tot
}

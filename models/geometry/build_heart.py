#!/usr/bin/env python3
"""Synthetic four-chamber heart for the whole-heart simulator (issue 6, paper section
"Whole heart finite element model", regions of tab:PassiveMech).

The paper's heart is segmented from MRI, which cannot be shipped; this script builds a simplified but
topologically equivalent heart from ellipsoids and tubes with Gmsh's OpenCASCADE kernel (the tool the
paper used), meshes it with linear tetrahedra and writes Gmsh MSH 4.1 (ASCII, coordinates in metres)
plus a JSON file of landmarks (vein ostia, valve centres, sinus node) for the rule-based placement of
activation sites and ablation lesions in `crates/anatomy`.

Construction (all lengths in mm while building, written in m):
* ventricles: truncated ellipsoidal shells (LV wall 10 mm, RV free wall 4 mm), base plane z = 0,
  apex towards -z, RV on the +x side (y is anterior);
* a fibrous valve plane of thickness `T_VALVE` above the base, split into the four valve plates
  (mitral, aortic over the LV; tricuspid, pulmonary over the RV); the atria, the aorta and the
  pulmonary artery sit on their valve, so atrial and ventricular myocardium never share a node
  (the electrical insulation of the annulus fibrosus; the paper's AV delay is a separate stimulus);
* atria: ellipsoidal shells (wall 2.5 mm) cut below their equator, so that each rises from a broad
  floor on its AV valve plate (issue 12; `LA_CUT`, `RA_CUT`), that touch in an interatrial septum (the only electrical
  RA-LA connection of this model), with four pulmonary veins on the LA and both venae cavae on the RA,
  and an appendage on each (`APPENDAGES`: ellipsoidal lobes fused to the atrium, part of its region,
  located by `appendages` in the landmark file);
* every myocardial wall and valve plate is split by a helper mid-surface, so that a
  tetrahedron can never span a wall: at least two elements through every wall by construction;
* the pericardium is a layer of thickness `T_PERI` around the ventricles and `T_PERI_ATRIA` around
  the atria (the union of the dilated outer ellipsoids, kept `ART_GAP` off the great arteries; no
  mid-surface, it is not a heart wall), split at z = `Z_PERI_SPLIT` into an apical
  and a basal part; its nodes on the heart
  interface are duplicated so that the epicardium (Gamma_P) and the pericardium's inner surface
  (Gamma_S) are distinct, coincident surfaces for the sliding contact of eq:boundcond.

Usage:  build_heart.py {coarse|default|all} [--out DIR]
The output is deterministic (single thread, fixed options, fixed number formatting): rerunning the
command reproduces the committed files byte for byte with the same gmsh version (see gmsh_version in
the landmark file).
"""
import argparse
import json
import math
import os
import sys
import time

import gmsh
import numpy as np

# ---------------------------------------------------------------- parameters (mm)
T_VALVE = 4.0          # valve plane thickness
LV_IN = (28.0, 28.0, 80.0)   # cavity ~130 mL (issue: 120-160 mL)
T_LV = 10.0
RV_C = (26.0, 0.0)     # RV ellipsoid centre (x, y) in the base plane
RV_IN = (40.0, 43.0, 76.0)   # cavity (minus the LV) ~134 mL
T_RV = 4.0
T_ATRIA = 2.5
# Atria (issue 12): each rises from a broad floor on its AV valve plate, as in a real heart, where
# the atrial wall inserts along the whole mitral / tricuspid annulus. The LA ellipsoid is cut below
# its equator (section 24 x 18 mm of a 28 x 21 mm cavity, the wall at its base 31 deg from the
# vertical), so its contraction pulls the valve plate up (the +AVPD of atrial systole); before it
# sat on a 13 x 10 mm neck (wall 62 deg from the vertical) and could only pull the neck inwards.
# The RA floor is limited by the tricuspid plate (a ~33 mm wide crescent between the LV footprint
# and the RV's outer ellipse): 11 mm semi-axis across it (was 8).
LA_C = (0.0, -16.0)
LA_IN = (28.0, 21.0, 31.0)
LA_CUT = 24.0          # x semi-axis of the LA cavity section in the valve plane
RA_C = (52.0, -14.5)
RA_IN = (23.0, 22.0, 29.0)
RA_CUT = 11.0
AO_C = (8.0, 22.0)
PA_C = (45.0, 24.0)
R_ART_IN, T_ART = 9.0, 2.0
ART_LEN = 70.0          # aorta / PA above the valve plane
MV_AV_SPLIT_Y = 5.0     # plane y = const between mitral (posterior) and aortic plate
TV_PV_SPLIT_Y = 0.0
T_PERI = 4.0           # pericardial layer around the ventricles
# around the atria (z >= 0): thicker (issue 12). The layer's outer surface is fixed, so for an
# inward motion d of the atrial wall it resists like a confined layer, (kappa + 4 mu / 3) d / T:
# with the basal kappa 5e4 Pa of tab:PassiveMech and T = 4 mm that is 12.5 MPa/m, stiffer than the
# k_epi = 10 MPa/m springs themselves, so the "more compliant" basal pericardium of the paper was
# the stiffest part of the atria's support. The paper does not state the layer's thickness
# (a "concentric layer of tissue around the entire heart", fritz13a); 10 mm gives 5 MPa/m.
T_PERI_ATRIA = 10.0
ART_GAP = 1.5          # the atrial pericardium keeps this distance from the great arteries
Z_PERI_SPLIT = -40.0
VEIN_LEN = 24.0
T_VEIN = 1.5
# pulmonary veins: direction on the LA mid-ellipsoid in normalised coordinates, lumen radius (the
# z components were 0.48, -0.05, 0.55, 0 on the 26 mm high LA before issue 12's broad floor; scaled
# by 0.84 on the 31 mm LA, so that the ostia keep their distances, 15.0 / 16.7 mm within the left /
# right pair, and the PVI rings and the lesion fractions of tab:LASystole stay as calibrated)
PVS = {
    "LSPV": ((-0.78, -0.42, 0.40), 5.0),
    "LIPV": ((-0.82, -0.52, -0.042), 4.5),
    "RSPV": ((0.52, -0.60, 0.46), 5.0),
    "RIPV": ((0.55, -0.83, 0.0), 4.5),
}
CAVAE = {
    "SVC": ((0.05, 0.15, 1.0), 9.0),
    "IVC": ((0.35, -0.85, -0.25), 10.0),
}
# atrial appendages (issue 11): ellipsoidal lobes with the atrial wall thickness. `base`: direction
# of the base point on the atrium's mid-ellipsoid (normalised coordinates); `axis`: direction of
# the lobe; `cav`: cavity semi-axes (along the axis, across, across); the cavity starts `inset` mm
# inside the atrial cavity, so the two cavities are one. The LAA sits anterolaterally-superiorly on
# the LA, lateral of the anterior line (AL) and at the end of Bachmann's bundle; the RAA
# anterolaterally-superiorly on the RA, next to the SVC (the sinus node lies at their junction).
APPENDAGES = {
    "LAA": dict(atrium="LA", base=(-0.55, 0.75, 0.45), axis=(-0.45, 0.85, 0.10),
                cav=(14.0, 7.0, 5.5), inset=4.0),
    "RAA": dict(atrium="RA", base=(0.45, 0.80, 0.35), axis=(0.75, 0.60, 0.25),
                cav=(11.0, 6.5, 5.0), inset=3.0),
}

RESOLUTIONS = {
    # mesh sizes (mm): myocardium of LV, RV, atria; valves/vessels; pericardium
    # (the thin vessel walls need vessel <= 4: at 4.5-6 the IVC surface mesh self-intersects)
    "coarse": dict(lv=12.0, rv=9.0, atria=7.0, valve=8.0, vessel=4.0, peri=14.0, curv=12),
    "default": dict(lv=9.0, rv=7.0, atria=5.0, valve=6.0, vessel=4.0, peri=12.0, curv=12),
}


def z_center_for_cut(semi_x, semi_z, cut_x):
    """Height of an ellipsoid centre above a plane that cuts it in a section of x semi-axis cut_x."""
    return semi_z * math.sqrt(1.0 - (cut_x / semi_x) ** 2)


LA_Z = T_VALVE + z_center_for_cut(LA_IN[0], LA_IN[2], LA_CUT)
RA_Z = T_VALVE + z_center_for_cut(RA_IN[0], RA_IN[2], RA_CUT)


def log(msg):
    print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------- OCC helpers
occ = None


def ellipsoid(c, s):
    t = occ.addSphere(0, 0, 0, 1.0)
    occ.dilate([(3, t)], 0, 0, 0, s[0], s[1], s[2])
    occ.translate([(3, t)], c[0], c[1], c[2])
    return (3, t)


def box(x0, y0, z0, x1, y1, z1):
    return (3, occ.addBox(x0, y0, z0, x1 - x0, y1 - y0, z1 - z0))


BIG = 400.0


def halfspace_z(lo=None, hi=None):
    return box(-BIG, -BIG, -BIG if lo is None else lo, BIG, BIG, BIG if hi is None else hi)


def halfspace_y(lo=None, hi=None):
    return box(-BIG, -BIG if lo is None else lo, -BIG, BIG, BIG if hi is None else hi, BIG)


def cut(a, b, keep_tool=False):
    out, _ = occ.cut([a] if isinstance(a, tuple) else a, [b] if isinstance(b, tuple) else b,
                     removeObject=True, removeTool=not keep_tool)
    return out


def intersect(a, b, keep_tool=False):
    out, _ = occ.intersect([a] if isinstance(a, tuple) else a, [b] if isinstance(b, tuple) else b,
                           removeObject=True, removeTool=not keep_tool)
    return out


def fuse(parts):
    if len(parts) == 1:
        return parts
    out, _ = occ.fuse(parts[:1], parts[1:])
    return out


def copy(dt):
    return occ.copy(dt if isinstance(dt, list) else [dt])


def cylinder(p, d, length, r):
    d = np.asarray(d, float)
    d = d / np.linalg.norm(d) * length
    return (3, occ.addCylinder(p[0], p[1], p[2], d[0], d[1], d[2], r))


def rotated_ellipsoid(c, s, d):
    """Ellipsoid with centre c and semi-axes s, its first axis along the direction d."""
    t = ellipsoid((0.0, 0.0, 0.0), s)
    d = np.asarray(d, float)
    d = d / np.linalg.norm(d)
    ax = np.cross([1.0, 0.0, 0.0], d)
    if np.linalg.norm(ax) > 1e-12:
        occ.rotate([t], 0, 0, 0, ax[0], ax[1], ax[2], math.acos(max(-1.0, min(1.0, d[0]))))
    occ.translate([t], c[0], c[1], c[2])
    return t


def appendage_frames(la_c, ra_c):
    """Per appendage: base point on the atrial mid-wall, unit axis, centre of the lobe (mm)."""
    out = {}
    for name, a in APPENDAGES.items():
        c, s = (la_c, LA_IN) if a["atrium"] == "LA" else (ra_c, RA_IN)
        mid_s = tuple(x + T_ATRIA / 2 for x in s)
        p, _ = ellipsoid_point_normal(c, mid_s, a["base"])
        d = np.asarray(a["axis"], float)
        d = d / np.linalg.norm(d)
        out[name] = dict(atrium=a["atrium"], base=p, axis=d, centre=p + d * (a["cav"][0] - a["inset"]))
    return out


def ellipsoid_point_normal(c, s, u):
    """Point on the ellipsoid (centre c, semi-axes s) in normalised direction u, and outward normal."""
    u = np.asarray(u, float)
    u = u / np.linalg.norm(u)
    p = np.asarray(c) + np.asarray(s) * u
    n = u / np.asarray(s)
    return p, n / np.linalg.norm(n)


# ---------------------------------------------------------------- geometry
def build():
    """Create all solids; return {label: [dimTags]} for materials, cavities and helpers."""
    L = {}
    lv_c = (0.0, 0.0, 0.0)
    rv_c = (RV_C[0], RV_C[1], 0.0)
    lv_out_s = tuple(a + T_LV for a in LV_IN)
    lv_mid_s = tuple(a + T_LV / 2 for a in LV_IN)
    rv_out_s = tuple(a + T_RV for a in RV_IN)
    rv_mid_s = tuple(a + T_RV / 2 for a in RV_IN)
    la_c = (LA_C[0], LA_C[1], LA_Z)
    ra_c = (RA_C[0], RA_C[1], RA_Z)
    la_out_s = tuple(a + T_ATRIA for a in LA_IN)
    ra_out_s = tuple(a + T_ATRIA for a in RA_IN)
    la_mid_s = tuple(a + T_ATRIA / 2 for a in LA_IN)
    ra_mid_s = tuple(a + T_ATRIA / 2 for a in RA_IN)

    # --- vessels (veins on the atria, arteries on their valves)
    veins = {}
    for name, (u, r) in list(PVS.items()):
        p, n = ellipsoid_point_normal(la_c, la_mid_s, u)
        veins[name] = dict(atrium="LA", ostium=p, axis=n, r=r)
    for name, (u, r) in list(CAVAE.items()):
        p, n = ellipsoid_point_normal(ra_c, ra_mid_s, u)
        veins[name] = dict(atrium="RA", ostium=p, axis=n, r=r)

    def vein_solids(v, lumen_extra=0.0):
        start = v["ostium"] - v["axis"] * 8.0       # begin inside the cavity
        length = 8.0 + VEIN_LEN
        outer = cylinder(start, v["axis"], length, v["r"] + T_VEIN)
        lumen = cylinder(start - v["axis"] * lumen_extra, v["axis"], length + lumen_extra, v["r"])
        return outer, lumen

    # --- filled outer shapes
    lv_out = intersect(ellipsoid(lv_c, lv_out_s), halfspace_z(hi=0.0))
    rv_out = intersect(ellipsoid(rv_c, rv_out_s), halfspace_z(hi=0.0))
    lv_in = intersect(ellipsoid(lv_c, LV_IN), halfspace_z(hi=0.0))
    rv_in = intersect(ellipsoid(rv_c, RV_IN), halfspace_z(hi=0.0))
    # cavities
    lv_cav = copy(lv_in)
    rv_cav = cut(copy(rv_in), copy(lv_out))
    # myocardium
    lv_myo = cut(copy(lv_out), copy(lv_in))
    rv_myo = cut(cut(copy(rv_out), copy(rv_in)), copy(lv_out))
    occ.remove(lv_in + rv_in, recursive=True)
    # mid-surface helpers (solids whose boundary splits the walls)
    lv_mid = intersect(ellipsoid(lv_c, lv_mid_s), halfspace_z(hi=0.0))
    rv_mid = cut(intersect(ellipsoid(rv_c, rv_mid_s), halfspace_z(hi=0.0)), copy(lv_out))

    # --- valve plane: vertical extrusion of the ventricular footprint
    lv_foot = (3, occ.addCylinder(0, 0, 0, 0, 0, T_VALVE, lv_out_s[0]))
    rv_foot = (3, occ.addCylinder(0, 0, 0, 0, 0, T_VALVE, 1.0))
    occ.dilate([rv_foot], 0, 0, 0, rv_out_s[0], rv_out_s[1], 1.0)
    occ.translate([rv_foot], rv_c[0], rv_c[1], 0.0)
    rv_plate = cut([rv_foot], copy(lv_foot))
    mv = intersect(copy(lv_foot), halfspace_y(hi=MV_AV_SPLIT_Y))
    av = intersect(lv_foot, halfspace_y(lo=MV_AV_SPLIT_Y))
    tv = intersect(copy(rv_plate), halfspace_y(hi=TV_PV_SPLIT_Y))
    pv = intersect(rv_plate, halfspace_y(lo=TV_PV_SPLIT_Y))
    valve_mid = halfspace_z(hi=T_VALVE / 2)

    # --- atria
    above = T_VALVE
    la_out = intersect(ellipsoid(la_c, la_out_s), halfspace_z(lo=above))
    ra_out = intersect(ellipsoid(ra_c, ra_out_s), halfspace_z(lo=above))
    la_in = intersect(ellipsoid(la_c, LA_IN), halfspace_z(lo=above))
    ra_in = intersect(ellipsoid(ra_c, RA_IN), halfspace_z(lo=above))
    la_mid = intersect(ellipsoid(la_c, la_mid_s), halfspace_z(lo=above))
    ra_mid = intersect(ellipsoid(ra_c, ra_mid_s), halfspace_z(lo=above))
    # appendages: lobes fused to the atrial outer shape, mid-surface helper and cavity
    apps = appendage_frames(la_c, ra_c)
    app_in = {}
    for name, a in apps.items():
        cav = APPENDAGES[name]["cav"]
        grow = lambda t: tuple(x + t for x in cav)
        out_e = rotated_ellipsoid(a["centre"], grow(T_ATRIA), a["axis"])
        mid_e = rotated_ellipsoid(a["centre"], grow(T_ATRIA / 2), a["axis"])
        app_in[name] = rotated_ellipsoid(a["centre"], cav, a["axis"])
        if a["atrium"] == "LA":
            la_out = fuse(la_out + [out_e])
            la_mid = fuse(la_mid + [mid_e])
        else:
            ra_out = fuse(ra_out + [out_e])
            ra_mid = fuse(ra_mid + [mid_e])

    vessel = {}
    la_cav = fuse(copy(la_in) + [app_in["LAA"]])
    ra_cav = fuse(copy(ra_in) + [app_in["RAA"]])
    lumens = {}
    for name, v in veins.items():
        outer, lumen = vein_solids(v)
        atr_out = la_out if v["atrium"] == "LA" else ra_out
        # vessel wall: tube minus lumen minus the atrium it enters
        wall = cut(cut([outer], copy(lumen)), copy(atr_out))
        vessel[name] = wall
        lumens[name] = lumen
        if v["atrium"] == "LA":
            la_cav = fuse(la_cav + copy(lumen))
        else:
            ra_cav = fuse(ra_cav + copy(lumen))
    # atrial myocardium: shell minus the cavity (incl. lumens); the RA wall yields to the LA wall
    la_myo = cut(copy(la_out), copy(la_cav))
    ra_myo = cut(cut(copy(ra_out), copy(ra_cav)), copy(la_out))
    occ.remove(la_in + ra_in, recursive=True)
    for lm in lumens.values():
        occ.remove([lm], recursive=True)

    arteries = {}
    for name, c in (("aorta", AO_C), ("pulmonary_artery", PA_C)):
        outer = (3, occ.addCylinder(c[0], c[1], T_VALVE, 0, 0, ART_LEN, R_ART_IN + T_ART))
        lumen = (3, occ.addCylinder(c[0], c[1], T_VALVE, 0, 0, ART_LEN, R_ART_IN))
        arteries[name] = cut([outer], [lumen])
        vessel[name] = arteries[name]
    art_mid = []
    for c in (AO_C, PA_C):
        art_mid.append((3, occ.addCylinder(c[0], c[1], T_VALVE, 0, 0, ART_LEN, R_ART_IN + T_ART / 2)))
    vein_mid = []
    for name, v in veins.items():
        start = v["ostium"] - v["axis"] * 8.0
        vein_mid.append(cylinder(start, v["axis"], 8.0 + VEIN_LEN, v["r"] + T_VEIN / 2))

    # --- pericardium: union of dilated outer shapes minus the (filled) heart
    def dilated(tp, tpa):
        parts = [
            intersect(ellipsoid(lv_c, tuple(a + tp for a in lv_out_s)), halfspace_z(hi=T_VALVE)),
            intersect(ellipsoid(rv_c, tuple(a + tp for a in rv_out_s)), halfspace_z(hi=T_VALVE)),
            intersect(ellipsoid(la_c, tuple(a + tpa for a in la_out_s)), halfspace_z(lo=0.0)),
            intersect(ellipsoid(ra_c, tuple(a + tpa for a in ra_out_s)), halfspace_z(lo=0.0)),
        ]
        parts = [p[0] for p in parts]
        for name, a in apps.items():
            cav = APPENDAGES[name]["cav"]
            parts.append(rotated_ellipsoid(a["centre"], tuple(x + T_ATRIA + tpa for x in cav), a["axis"]))
        out = fuse(parts)
        # the great arteries stay free: no pericardium in their lumen or on their wall
        for c in (AO_C, PA_C):
            out = cut(out, [(3, occ.addCylinder(c[0], c[1], T_VALVE, 0, 0, ART_LEN + BIG / 4,
                                                R_ART_IN + T_ART + ART_GAP))])
        return out

    peri_all = dilated(T_PERI, T_PERI_ATRIA)
    peri_split = halfspace_z(hi=Z_PERI_SPLIT)

    L.update(LV=lv_myo, RV=rv_myo, LA=la_myo, RA=ra_myo,
             valve_mitral=mv, valve_aortic=av, valve_tricuspid=tv, valve_pulmonary=pv)
    for name, w in vessel.items():
        L["vessel_" + name] = w
    L.update(cav_LV=lv_cav, cav_RV=rv_cav, cav_LA=la_cav, cav_RA=ra_cav)
    L["peri"] = peri_all
    occ.remove(art_mid + vein_mid, recursive=True)  # vessels are not heart walls: no mid-surface
    helpers = dict(h_lv=lv_mid, h_rv=rv_mid, h_valve=[valve_mid], h_la=la_mid, h_ra=ra_mid,
                   h_split=[peri_split],
                   h_lvout=lv_out, h_rvout=rv_out, h_laout=la_out, h_raout=ra_out)
    geo = dict(veins=veins, la_c=la_c, ra_c=ra_c, appendages=apps)
    return L, helpers, geo


# priority of labels when a fragment piece lies in several inputs (first wins)
PRIORITY = ["cav_LV", "cav_RV", "cav_LA", "cav_RA",
            "valve_mitral", "valve_aortic", "valve_tricuspid", "valve_pulmonary",
            "LV", "RV", "LA", "RA",
            "vessel_LSPV", "vessel_LIPV", "vessel_RSPV", "vessel_RIPV", "vessel_SVC", "vessel_IVC",
            "vessel_aorta", "vessel_pulmonary_artery", "peri"]
# "filled heart" helpers: a pericardium piece inside one of these is a gap inside the heart, not peri
FILLED = ["h_lvout", "h_rvout", "h_laout", "h_raout"]


def classify_fragments(L, helpers):
    labels = []
    inputs = []
    for k, v in L.items():
        for dt in v:
            labels.append(k)
            inputs.append(dt)
    for k, v in helpers.items():
        for dt in v:
            labels.append(k)
            inputs.append(dt)
    out, omap = occ.fragment(inputs, [])
    occ.synchronize()
    member = {}
    for lab, children in zip(labels, omap):
        for c in children:
            if c[0] == 3:
                member.setdefault(c[1], set()).add(lab)
    region = {}
    for vol, labs in sorted(member.items()):
        lab = next((p for p in PRIORITY if p in labs), None)
        if lab == "peri" and any(f in labs for f in FILLED):
            lab = None  # inside the heart's outer envelope: a void between shells (should not exist)
        region[vol] = lab
    return region


def mid_of(pts):
    return np.mean(np.asarray(pts), axis=0)


def gmsh_session(name):
    global occ
    gmsh.initialize(["-noenv"])
    gmsh.option.setNumber("General.Terminal", int(os.environ.get("HEART_VERBOSE", "0")))
    gmsh.option.setNumber("General.NumThreads", 1)
    gmsh.option.setNumber("Mesh.MaxNumThreads1D", 1)
    gmsh.option.setNumber("Mesh.MaxNumThreads2D", 1)
    gmsh.option.setNumber("Mesh.MaxNumThreads3D", 1)
    gmsh.option.setNumber("Geometry.OCCParallel", 0)
    gmsh.option.setNumber("Mesh.RandomSeed", 1)
    gmsh.model.add(name)
    occ = gmsh.model.occ


def build_geometry(prefix):
    """Build and fragment the solids; write `prefix.brep` and `prefix.json` (labels by centre of
    mass). Every resolution is meshed from this file, so all meshes share one geometry."""
    t0 = time.time()
    gmsh_session("heart_geometry")
    L, helpers, geo = build()
    log(f"solids built in {time.time() - t0:.1f} s")
    region = classify_fragments(L, helpers)
    gmsh.write(prefix + ".brep")
    g2 = dict(geo)
    g2["veins"] = {k: dict(v, ostium=list(map(float, v["ostium"])), axis=list(map(float, v["axis"])))
                   for k, v in geo["veins"].items()}
    g2["appendages"] = {k: {q: (list(map(float, x)) if q != "atrium" else x) for q, x in v.items()}
                        for k, v in geo["appendages"].items()}
    with open(prefix + ".json", "w") as f:
        json.dump(dict(geo=g2, coms=[[list(occ.getCenterOfMass(3, v)), lab]
                                       for v, lab in region.items()]), f)
    gmsh.finalize()
    log(f"geometry (fragment of {len(region)} pieces) done in {time.time() - t0:.1f} s")


def build_mesh(res, outdir, name, prefix):
    gmsh_session(name)
    t0 = time.time()
    occ.importShapes(prefix + ".brep")
    occ.synchronize()
    with open(prefix + ".json") as f:
        c = json.load(f)
    geo = c["geo"]
    for v in geo["veins"].values():
        v["ostium"] = np.asarray(v["ostium"])
        v["axis"] = np.asarray(v["axis"])
    region = {}
    for _, v in gmsh.model.getEntities(3):
        com = np.asarray(occ.getCenterOfMass(3, v))
        best = min(c["coms"], key=lambda r: np.linalg.norm(np.asarray(r[0]) - com))
        region[v] = best[1]
    log(f"fragment done in {time.time() - t0:.1f} s: {len(region)} pieces")
    h = dict(RESOLUTIONS[res])
    if os.environ.get("HEART_SIZES"):  # development only: override sizes, e.g. "atria=4,vessel=3"
        for kv in os.environ["HEART_SIZES"].split(","):
            k, v = kv.split("=")
            h[k] = float(v)

    # remove cavities (kept only as bounding surfaces) and anything unlabelled
    dev_drop = os.environ.get("HEART_DROP", "").split(",")  # development only: bisect meshing failures
    drop = [(3, v) for v, lab in region.items() if lab is None or lab.startswith("cav_")
            or any(d and lab.startswith(d) for d in dev_drop)]
    cav_vols = {v: lab for v, lab in region.items() if lab is not None and lab.startswith("cav_")}
    # surfaces of the cavities, recorded before removal
    cav_surf = {}
    for v, lab in cav_vols.items():
        for _, s in gmsh.model.getBoundary([(3, v)], oriented=False):
            cnt = cav_surf.setdefault(lab, {})
            cnt[abs(s)] = cnt.get(abs(s), 0) + 1
    # a face between two pieces of the same cavity (cut by a helper) is inside the cavity: not a wall
    cav_surf = {lab: {s for s, n in cnt.items() if n == 1} for lab, cnt in cav_surf.items()}
    gmsh.model.removeEntities(drop, recursive=False)
    region = {v: lab for v, lab in region.items() if (3, v) not in drop}

    # mesh sizes: constant per volume class
    size_of = {}
    for v, lab in region.items():
        if lab == "LV":
            size_of[v] = h["lv"]
        elif lab == "RV":
            size_of[v] = h["rv"]
        elif lab in ("LA", "RA"):
            size_of[v] = h["atria"]
        elif lab.startswith("valve_"):
            size_of[v] = h["valve"]
        elif lab.startswith("vessel_"):
            size_of[v] = h["vessel"]
        else:
            size_of[v] = h["peri"]
    fields = []
    for hv in sorted(set(size_of.values())):
        vols = [v for v, s in size_of.items() if s == hv]
        f = gmsh.model.mesh.field.add("Constant")
        gmsh.model.mesh.field.setNumber(f, "VIn", hv)
        gmsh.model.mesh.field.setNumber(f, "VOut", 1e22)
        gmsh.model.mesh.field.setNumber(f, "IncludeBoundary", 1)
        gmsh.model.mesh.field.setNumbers(f, "VolumesList", vols)
        fields.append(f)
    # free lid surfaces (vein ends) take the atrial size
    lid_surfs = []
    for lab, ss in cav_surf.items():
        for s in ss:
            up, _ = gmsh.model.getAdjacencies(2, s)
            if len([u for u in up if u in region]) == 0:
                lid_surfs.append(s)
    if lid_surfs:
        f = gmsh.model.mesh.field.add("Constant")
        gmsh.model.mesh.field.setNumber(f, "VIn", h["vessel"])
        gmsh.model.mesh.field.setNumber(f, "VOut", 1e22)
        gmsh.model.mesh.field.setNumbers(f, "SurfacesList", sorted(lid_surfs))
        fields.append(f)
    fmin = gmsh.model.mesh.field.add("Min")
    gmsh.model.mesh.field.setNumbers(fmin, "FieldsList", fields)
    gmsh.model.mesh.field.setAsBackgroundMesh(fmin)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", h.get("curv", 12))
    gmsh.option.setNumber("Mesh.Algorithm", 6)
    gmsh.option.setNumber("Mesh.Algorithm3D", int(h.get("alg3d", 1)))
    gmsh.option.setNumber("Mesh.Optimize", 1)
    gmsh.option.setNumber("Mesh.OptimizeNetgen", 1)
    # the IVC crosses the atrial pericardium's outer surface near the seam of its cylinder, which
    # leaves sub-millimetre curves there; the frontal-Delaunay surface mesh then intersects itself
    # (a PLC error of the volume mesh), MeshAdapt does not
    for v, lab in region.items():
        if lab == "vessel_IVC":
            for _, s in gmsh.model.getBoundary([(3, v)], oriented=False):
                gmsh.model.mesh.setAlgorithm(2, abs(s), 1)
    gmsh.model.mesh.generate(2)
    log(f"surface mesh done in {time.time() - t0:.1f} s")
    try:
        gmsh.model.mesh.generate(3)
    except Exception as e:
        import re
        for sid in map(int, re.findall(r"surface (\d+)", str(e))):
            up, _ = gmsh.model.getAdjacencies(2, sid)
            labs = [region.get(u) for u in up] + [c for c, ss in cav_surf.items() if sid in ss]
            com = gmsh.model.occ.getCenterOfMass(2, sid)
            log(f"surface {sid}: {labs} at {com}")
        raise
    log(f"volume mesh done in {time.time() - t0:.1f} s")

    data = extract(region, cav_surf, geo)
    write_outputs(data, outdir, name, res)
    gmsh.finalize()


# ---------------------------------------------------------------- extraction and classification
def extract(region, cav_surf, geo):
    node_tags, coords, _ = gmsh.model.mesh.getNodes()
    coords = coords.reshape(-1, 3)
    order = np.argsort(node_tags)
    node_tags = node_tags[order]
    coords = coords[order]
    tag_to_idx = {int(t): i for i, t in enumerate(node_tags)}

    region_names = sorted(set(region.values()), key=lambda s: PRIORITY.index(s))
    tets = []
    tet_reg = []
    for v in sorted(region):
        lab = region[v]
        types, _, enodes = gmsh.model.mesh.getElements(3, v)
        for t, en in zip(types, enodes):
            if t != 4:
                raise RuntimeError(f"volume {v}: unexpected element type {t}")
            en = en.reshape(-1, 4)
            for row in en:
                tets.append([tag_to_idx[int(x)] for x in row])
                tet_reg.append(lab)
    tets = np.asarray(tets, dtype=np.int64)
    # orientation: positive volume
    x = coords
    d = np.einsum("ij,ij->i", x[tets[:, 1]] - x[tets[:, 0]],
                  np.cross(x[tets[:, 2]] - x[tets[:, 0]], x[tets[:, 3]] - x[tets[:, 0]]))
    neg = d < 0
    tets[neg, 2], tets[neg, 3] = tets[neg, 3].copy(), tets[neg, 2].copy()

    # surface triangles per surface entity
    surf_tris = {}
    for dim, s in gmsh.model.getEntities(2):
        types, _, enodes = gmsh.model.mesh.getElements(2, s)
        tri = [en.reshape(-1, 3) for t, en in zip(types, enodes) if t == 2]
        if tri:
            surf_tris[s] = np.asarray([[tag_to_idx[int(a)] for a in row] for row in np.vstack(tri)])
    # upward adjacency of surfaces
    surf_labels = {}
    for s in surf_tris:
        up, _ = gmsh.model.getAdjacencies(2, s)
        kept = [u for u in up if u in region]
        labs = set(region[u] for u in kept)
        for clab, ss in cav_surf.items():
            if s in ss:
                labs.add(clab)
        if len(kept) == 2 and len(labs) == 1:
            labs = set()  # internal face between two pieces of one region (a helper mid-surface)
        surf_labels[s] = labs
    return dict(coords=coords, tets=tets, tet_reg=tet_reg, surf_tris=surf_tris,
                surf_labels=surf_labels, region_names=region_names, geo=geo)


def group(labs):
    """Map the set of labels adjacent to a surface to the physical surface groups it belongs to."""
    g = []
    cav = [l for l in labs if l.startswith("cav_")]
    mats = [l for l in labs if not l.startswith("cav_")]
    myo = {"LV", "RV", "LA", "RA"}
    for c in cav:
        ch = c[4:]
        g.append(ch + "_endo")
        if not any(m in myo for m in mats):
            g.append(ch + "_lid")
    if cav:
        return g
    s = set(mats)
    if "peri" in s and len(s) == 2:
        other = (s - {"peri"}).pop()
        if not other.startswith("vessel_"):
            g.append("epicardium")      # heart side; pericardium side is generated by duplication
            if other in ("LV", "RV"):
                g.append("V_epi")
            elif other in ("LA", "RA"):
                g.append(other + "_epi")
    elif s == {"peri"}:
        g.append("pericardium_outer")
    elif len(s) == 1 and next(iter(s)).startswith("vessel_"):
        g.append("vessel_free")          # lumen wall, ends: split further by geometry
    elif len(s) == 1 and next(iter(s)) in myo | {"valve_mitral", "valve_aortic", "valve_tricuspid",
                                                  "valve_pulmonary"}:
        g.append("heart_free")           # exposed heart surface (not covered by the pericardium)
    if len(s) == 2 and s & {"LV", "RV"} and any(m.startswith("valve_") for m in s):
        g.append("V_base")
    if len(s) == 2 and "LA" in s and any(m.startswith("valve_") for m in s):
        g.append("LA_base")
    if len(s) == 2 and "RA" in s and any(m.startswith("valve_") for m in s):
        g.append("RA_base")
    if s == {"LA", "RA"}:
        g.append("interatrial")
    for m in s:
        if m.startswith("vessel_") and len(s) == 2 and (s - {m}) & {"LA", "RA"}:
            g.append("ostium_" + m[7:])
    return g


def write_outputs(d, outdir, name, res):
    coords, tets, tet_reg = d["coords"], d["tets"], d["tet_reg"]
    geo = d["geo"]
    surf_groups = {}
    for s, tris in sorted(d["surf_tris"].items()):
        for g in group(d["surf_labels"][s]):
            if g in ("vessel_free",):
                # vessel end annuli: triangles whose centroid lies in the end plane
                continue
            surf_groups.setdefault(g, []).append(tris)
    # vessel ends: planar exposed vessel faces at the distal end
    vessel_end_groups = {}
    for s, tris in sorted(d["surf_tris"].items()):
        if "vessel_free" not in group(d["surf_labels"][s]):
            continue
        lab = next(iter(d["surf_labels"][s]))[7:]
        cen = coords[tris].mean(axis=1)
        if lab in geo["veins"]:
            v = geo["veins"][lab]
            end = v["ostium"] + v["axis"] * VEIN_LEN
            dist = (cen - end) @ v["axis"]
        else:
            c = AO_C if lab == "aorta" else PA_C
            dist = cen[:, 2] - (T_VALVE + ART_LEN)
        if np.all(np.abs(dist) < 1e-6 * 1e3):
            vessel_end_groups.setdefault(lab + "_end", []).append(tris)
    for k, v in vessel_end_groups.items():
        surf_groups[k] = v
    surf_groups = {k: np.vstack(v) for k, v in surf_groups.items()}

    # duplicate the nodes of the heart-pericardium interface for the pericardium's tets
    is_peri = np.array([r == "peri" for r in tet_reg])
    epi = surf_groups.get("epicardium", np.zeros((0, 3), int))
    iface = np.unique(epi)
    dup = {int(n): len(coords) + k for k, n in enumerate(iface)}
    coords = np.vstack([coords, coords[iface]])
    for e in np.nonzero(is_peri)[0]:
        tets[e] = [dup.get(int(n), int(n)) for n in tets[e]]
    surf_groups["pericardium_inner"] = np.vectorize(lambda n: dup[int(n)])(epi) if len(epi) else epi
    # the outer pericardium surface is a face of the pericardium's tets: where it meets the
    # interface (the rim of the valve plane, z = T_VALVE) it must take the pericardium's copies
    # too, else the heart's rim nodes end up in Gamma_D (fixed) while the pericardium tets beside
    # them use the copies (issue 12: 80 valve-rim nodes were fixed this way and held the base)
    if "pericardium_outer" in surf_groups and len(epi):
        surf_groups["pericardium_outer"] = np.vectorize(lambda n: dup.get(int(n), int(n)))(
            surf_groups["pericardium_outer"])

    # pericardium split apical / basal by tet centroid height (in mm)
    cz = coords[tets].mean(axis=1)[:, 2]
    tet_reg = [("peri_apical" if cz[e] < Z_PERI_SPLIT else "peri_basal") if r == "peri" else r
               for e, r in enumerate(tet_reg)]

    # orient triangles: exterior tet faces outward of their tet; lids into their cavity
    faces = {}
    for e, t in enumerate(tets):
        for f in ((1, 2, 3), (0, 3, 2), (0, 1, 3), (0, 2, 1)):
            tri = (t[f[0]], t[f[1]], t[f[2]])
            faces.setdefault(tuple(sorted(tri)), []).append(tri)
    def orient(tris, cav_center=None):
        out = []
        for tri in tris:
            k = tuple(sorted(int(a) for a in tri))
            owners = faces.get(k, [])
            if len(owners) == 1:
                out.append(owners[0])
            else:
                out.append(tuple(int(a) for a in tri))
        return np.asarray(out, dtype=np.int64)
    for g in list(surf_groups):
        surf_groups[g] = orient(surf_groups[g])
    # lids: orient consistently with the rest of the cavity surface (normals into the cavity)
    for ch in ("LV", "RV", "LA", "RA"):
        g = ch + "_endo"
        surf_groups[g] = orient_closed(surf_groups[g], coords, faces)
        lid = ch + "_lid"
        if lid in surf_groups:
            endo_set = {tuple(sorted(t)): tuple(t) for t in surf_groups[g]}
            surf_groups[lid] = np.asarray([endo_set[tuple(sorted(t))] for t in surf_groups[lid]])

    # Dirichlet set of the paper: vein ends and the outer pericardium
    diri = [surf_groups[k] for k in ("LSPV_end", "LIPV_end", "RSPV_end", "RIPV_end", "SVC_end",
                                     "IVC_end", "pericardium_outer") if k in surf_groups]
    surf_groups["dirichlet"] = np.vstack(diri)

    write_msh(os.path.join(outdir, name + ".msh"), coords * 1e-3, tets, tet_reg, surf_groups)
    # landmarks (metres)
    lm = dict(
        units="m",
        gmsh_version=gmsh.option.getString("General.Version"),
        resolution=res,
        sizes_mm=RESOLUTIONS[res],
        lv_axis=dict(base_center=[0.0, 0.0, 0.0], apex_endo=[0.0, 0.0, -LV_IN[2] * 1e-3],
                     apex_epi=[0.0, 0.0, -(LV_IN[2] + T_LV) * 1e-3], direction_apex_to_base=[0, 0, 1]),
        rv_center=[RV_C[0] * 1e-3, RV_C[1] * 1e-3, 0.0],
        anterior=[0.0, 1.0, 0.0],
        la_center=[c * 1e-3 for c in geo["la_c"]],
        ra_center=[c * 1e-3 for c in geo["ra_c"]],
        valves=dict(mitral=[LA_C[0] * 1e-3, LA_C[1] * 1e-3, T_VALVE * 1e-3],
                    tricuspid=[RA_C[0] * 1e-3, RA_C[1] * 1e-3, T_VALVE * 1e-3],
                    aortic=[AO_C[0] * 1e-3, AO_C[1] * 1e-3, T_VALVE * 1e-3],
                    pulmonary=[PA_C[0] * 1e-3, PA_C[1] * 1e-3, T_VALVE * 1e-3]),
        veins={k: dict(atrium=v["atrium"], ostium=[float(a) * 1e-3 for a in v["ostium"]],
                       axis=[float(a) for a in v["axis"]], radius=v["r"] * 1e-3)
               for k, v in geo["veins"].items()},
        sinus_node=sinus_node(geo),
        appendages=appendage_landmarks(geo),
        wall_thickness=dict(LV=T_LV * 1e-3, RV=T_RV * 1e-3, LA=T_ATRIA * 1e-3, RA=T_ATRIA * 1e-3,
                            pericardium=T_PERI * 1e-3, pericardium_atria=T_PERI_ATRIA * 1e-3),
        z_peri_split=Z_PERI_SPLIT * 1e-3,
    )
    with open(os.path.join(outdir, name + ".landmarks.json"), "w") as f:
        json.dump(lm, f, indent=1, sort_keys=True)
        f.write("\n")


def appendage_landmarks(geo):
    """Per appendage (m): `ostium` 3 mm beyond the base point along the axis (the plane that
    separates the lobe from the atrial body), `axis`, `radius` of a cylinder containing the lobe,
    `tip`."""
    out = {}
    for name, a in geo["appendages"].items():
        cav = APPENDAGES[name]["cav"]
        base, d, c = (np.asarray(a[k], float) for k in ("base", "axis", "centre"))
        out[name] = dict(atrium=a["atrium"], ostium=[float(x) * 1e-3 for x in base + 3.0 * d],
                         axis=[float(x) for x in d],
                         radius=(max(cav[1], cav[2]) + T_ATRIA + 2.0) * 1e-3,
                         tip=[float(x) * 1e-3 for x in c + d * (cav[0] + T_ATRIA)])
    return out


def sinus_node(geo):
    """Junction of the RA appendage and the SVC: on the RA mid-wall, anterolateral to the SVC
    ostium, halfway (about 14 mm each) between the SVC ostium and the RAA ostium (paper: loewe16e)."""
    ra_c = geo["ra_c"]
    s = tuple(a + T_ATRIA / 2 for a in RA_IN)
    u = np.array(CAVAE["SVC"][0], float)
    u /= np.linalg.norm(u)
    w = u + np.array([0.25, 0.45, -0.25])
    p, _ = ellipsoid_point_normal(ra_c, s, w)
    return [float(a) * 1e-3 for a in p]


def orient_closed(tris, coords, faces):
    """Orient a closed triangle surface consistently (BFS over shared edges), normals into the
    cavity, i.e. the same orientation as the tissue's outward faces."""
    tris = [list(map(int, t)) for t in tris]
    n = len(tris)
    edge_tris = {}
    for i, t in enumerate(tris):
        for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
            edge_tris.setdefault(tuple(sorted((a, b))), []).append(i)
    fixed = [False] * n
    # seeds: triangles that are exterior faces of a tet keep that orientation
    for i, t in enumerate(tris):
        if len(faces.get(tuple(sorted(t)), [])) == 1:
            fixed[i] = True
    done = list(fixed)
    queue = [i for i in range(n) if fixed[i]]
    while queue:
        i = queue.pop()
        t = tris[i]
        for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
            for j in edge_tris[tuple(sorted((a, b)))]:
                if done[j]:
                    continue
                u = tris[j]
                # consistent orientation: the shared edge runs the other way in the neighbour
                has_same = any((u[k], u[(k + 1) % 3]) == (a, b) for k in range(3))
                if has_same:
                    tris[j] = [u[0], u[2], u[1]]
                done[j] = True
                queue.append(j)
    if not all(done):
        raise RuntimeError("cavity surface has triangles not connected to the tissue")
    return np.asarray(tris, dtype=np.int64)


def fmt(x):
    return repr(float(x)) if x != 0 else "0"


def write_msh(path, coords, tets, tet_reg, surf_groups):
    """MSH 4.1 ASCII. One volume entity per region, one surface entity per physical surface group
    (a triangle in several groups is written once per group, so that each group is complete for a
    reader that takes one physical tag per entity). All nodes sit in one block of volume entity 1."""
    reg_names = [r for r in PRIORITY[4:] if r in set(tet_reg) and r != "peri"]
    reg_names += [r for r in ("peri_apical", "peri_basal") if r in set(tet_reg)]
    surf_names = sorted(surf_groups)
    lines = ["$MeshFormat", "4.1 0 8", "$EndMeshFormat", "$PhysicalNames",
             str(len(reg_names) + len(surf_names))]
    phys_vol = {r: i + 1 for i, r in enumerate(reg_names)}
    phys_surf = {s: 100 + i + 1 for i, s in enumerate(surf_names)}
    for s in surf_names:
        lines.append(f'2 {phys_surf[s]} "{s}"')
    for r in reg_names:
        lines.append(f'3 {phys_vol[r]} "{r}"')
    lines.append("$EndPhysicalNames")
    # entities with bounding boxes
    lines += ["$Entities", f"0 0 {len(surf_names)} {len(reg_names)}"]
    tet_reg_arr = np.asarray(tet_reg)

    def bbox(nodes):
        p = coords[np.unique(nodes)]
        lo, hi = p.min(axis=0), p.max(axis=0)
        return " ".join(fmt(a) for a in list(lo) + list(hi))
    for i, s in enumerate(surf_names):
        lines.append(f"{i + 1} {bbox(surf_groups[s])} 1 {phys_surf[s]} 0")
    for i, r in enumerate(reg_names):
        lines.append(f"{i + 1} {bbox(tets[tet_reg_arr == r])} 1 {phys_vol[r]} 0")
    lines.append("$EndEntities")
    nn = len(coords)
    lines += ["$Nodes", f"1 {nn} 1 {nn}", f"3 1 0 {nn}"]
    lines += [str(i + 1) for i in range(nn)]
    lines += [f"{fmt(p[0])} {fmt(p[1])} {fmt(p[2])}" for p in coords]
    lines.append("$EndNodes")
    ntri = sum(len(v) for v in surf_groups.values())
    ne = ntri + len(tets)
    lines += ["$Elements", f"{len(surf_names) + len(reg_names)} {ne} 1 {ne}"]
    k = 1
    for i, s in enumerate(surf_names):
        tr = surf_groups[s]
        lines.append(f"2 {i + 1} 2 {len(tr)}")
        for t in tr:
            lines.append(f"{k} {t[0] + 1} {t[1] + 1} {t[2] + 1}")
            k += 1
    for i, r in enumerate(reg_names):
        sel = tets[tet_reg_arr == r]
        lines.append(f"3 {i + 1} 4 {len(sel)}")
        for t in sel:
            lines.append(f"{k} {t[0] + 1} {t[1] + 1} {t[2] + 1} {t[3] + 1}")
            k += 1
    lines.append("$EndElements")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("resolution", choices=["coarse", "default", "all"])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "meshes"))
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        # development only: HEART_GEOMETRY_CACHE=/path/prefix keeps the fragmented geometry
        prefix = os.environ.get("HEART_GEOMETRY_CACHE") or os.path.join(tmp, "heart")
        if not os.path.exists(prefix + ".json"):
            build_geometry(prefix)
        for res in (["coarse", "default"] if a.resolution == "all" else [a.resolution]):
            t0 = time.time()
            build_mesh(res, a.out, "heart_" + res, prefix)
            print(f"wrote {os.path.join(a.out, 'heart_' + res)}.msh in {time.time() - t0:.1f} s")


if __name__ == "__main__":
    sys.exit(main())

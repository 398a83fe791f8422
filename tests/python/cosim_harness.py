"""Shared helpers of the cosim python tests: build/locate the `cosim` binary and the FMUs, run a
scene, read results, and an independent monolithic model of the lumped heart + circulation.

The monolithic model is written here from docs/design.md sections 3 and 4 (not from the Rust code):
the chamber volumes are states of the circulation, the chamber pressures follow algebraically from
the time-varying elastance p = E(t) (V - V0), and the 17-state ODE is integrated by scipy's Radau.
"""
import csv
import math
import os
import subprocess
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
FMU_DIR = ROOT / "target" / "fmu"


def target_dir():
    return Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))


_BUILT = {}


def cosim_bin():
    """Release `cosim`, built once per session (cargo is a no-op when it is up to date)."""
    if "bin" not in _BUILT:
        if os.environ.get("COSIM_BIN"):  # a prebuilt binary (e.g. while cargo is busy elsewhere)
            _BUILT["bin"] = Path(os.environ["COSIM_BIN"])
        else:
            subprocess.run(["cargo", "build", "--release", "-q", "-p", "master"], cwd=ROOT, check=True)
            _BUILT["bin"] = target_dir() / "release" / "cosim"
    return _BUILT["bin"]


def fmus():
    """Build and package every FMU of the workspace into target/fmu (once per session)."""
    if "fmus" not in _BUILT:
        if not os.environ.get("COSIM_SKIP_PACKAGE"):  # FMUs already in target/fmu
            subprocess.run([str(cosim_bin()), "package"], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        _BUILT["fmus"] = FMU_DIR
    return _BUILT["fmus"]


def run_cosim(scene, out, *args, check=True):
    fmus()
    p = subprocess.run([str(cosim_bin()), "run", str(scene), "--out", str(out), "--quiet", *map(str, args)],
                       cwd=ROOT, capture_output=True, text=True)
    if check and p.returncode != 0:
        raise AssertionError(f"cosim failed ({p.returncode}):\n{p.stdout}\n{p.stderr}")
    return p


def read_csv(path):
    with open(path) as f:
        r = csv.reader(f)
        header = next(r)
        rows = np.array([[float(x) for x in row] for row in r])
    return {h: rows[:, i] for i, h in enumerate(header)}


# ---- lumped heart (docs/design.md section 4 table) ----
CHAMBERS = ["LV", "RV", "LA", "RA"]
HEART = {  # E_pass, E_act, V0, t_C, T_C, T_R
    "LA": (0.13, 0.12, 4.0, 0.0, 0.12, 0.12),
    "RA": (0.10, 0.08, 4.0, 0.0, 0.12, 0.12),
    "LV": (0.10, 1.20, 5.0, 0.16, 0.30, 0.15),
    "RV": (0.05, 0.45, 10.0, 0.16, 0.30, 0.15),
}
P_DIASTATIC = {"LV": 8.0, "LA": 8.0, "RV": 4.0, "RA": 4.0}


def activation(t, t_c, dur_c, dur_r, period):
    tm = (t - t_c) % period
    if tm < dur_c:
        return 0.5 * (1.0 - math.cos(math.pi * tm / dur_c))
    if tm < dur_c + dur_r:
        return 0.5 * (1.0 + math.cos(math.pi * (tm - dur_c) / dur_r))
    return 0.0


def elastance(c, t, period=1.2, heart=HEART):
    e_pass, e_act, _, t_c, dc, dr = heart[c]
    return e_pass + e_act * activation(t, t_c, dc, dr, period)


# ---- circulation (docs/design.md section 3, tab:CircWholeHeartParameter / tab:circInitial) ----
CIRC = dict(R_SysArt=0.03, C_SysArt=3.0, V_SysArtUnstr=800.0, R_SysPer=0.6, R_SysVen=0.03, C_SysVen=150.0,
            V_SysVenUnstr=2850.0, R_PulArt=0.02, C_PulArt=10.0, V_PulArtUnstr=150.0, R_PulPer=0.07,
            R_PulVen=0.03, C_PulVen=15.0, V_PulVenUnstr=200.0, rho_Blood=1060.0)
VALVES = {  # A_Ref (cm^2), M_max, M_min, K_o, K_c
    "Mitral": (15.0, 0.7, 0.001, 15.0, 3.0),
    "Tricuspid": (15.0, 0.7, 0.001, 20.0, 6.0),
    "Aortic": (7.0, 0.95, 0.001, 10.0, 6.0),
    "Pulmonary": (7.0, 0.7, 0.001, 20.0, 10.0),
}
from circ_reference import MMHG  # noqa: E402  (Pa per mmHg: the Python harness's one definition)


def valve_LB(valve, zeta, rho=1060.0):
    """Inertance L (mmHg s^2/mL) and Bernoulli coefficient B (mmHg s^2/mL^2) of a valve."""
    a_ref, m_max, m_min, _, _ = VALVES[valve]
    s = (m_max - m_min) * zeta + m_min
    a_eff = a_ref * 1e-4 * s / (1.0 - s)  # m^2
    L = 2.0 * math.pi * rho / math.sqrt(a_eff)  # kg/m^4 = Pa s^2/m^3
    B = rho / (2.0 * a_eff ** 2)  # kg/m^7 = Pa s^2/m^6
    return L / MMHG * 1e-6, B / MMHG * 1e-12


# state order
S = ["V_LV", "V_RV", "V_LA", "V_RA", "V_SysArt", "V_SysVen", "V_PulArt", "V_PulVen",
     "Q_Aortic", "Q_Pulmonary", "Q_Mitral", "Q_Tricuspid",
     "zeta_Aortic", "zeta_Pulmonary", "zeta_Mitral", "zeta_Tricuspid"]


def initial_state(heart=HEART):
    v = {c: heart[c][2] + P_DIASTATIC[c] / heart[c][0] for c in CHAMBERS}  # V0 + p / E_pass
    x = dict(V_LV=v["LV"], V_RV=v["RV"], V_LA=v["LA"], V_RA=v["RA"],
             V_SysArt=1064.2, V_PulArt=294.16, V_PulVen=344.39)
    x["V_SysVen"] = 5680.0 - sum(x.values())
    for k in S:
        x.setdefault(k, 0.0)
    return np.array([x[k] for k in S])


def rhs_factory(period=1.2, heart=HEART, circ=CIRC):
    P = circ

    def rhs(t, x):
        d = dict(zip(S, x))
        p = {c: elastance(c, t, period, heart) * (d["V_" + c] - heart[c][2]) for c in CHAMBERS}
        pc_sa = (d["V_SysArt"] - P["V_SysArtUnstr"]) / P["C_SysArt"]
        pc_pa = (d["V_PulArt"] - P["V_PulArtUnstr"]) / P["C_PulArt"]
        p_sv = (d["V_SysVen"] - P["V_SysVenUnstr"]) / P["C_SysVen"]
        p_pv = (d["V_PulVen"] - P["V_PulVenUnstr"]) / P["C_PulVen"]
        q_sysper = (pc_sa - p_sv) / P["R_SysPer"]
        q_sysven = (p_sv - p["RA"]) / P["R_SysVen"]
        q_pulper = (pc_pa - p_pv) / P["R_PulPer"]
        q_pulven = (p_pv - p["LA"]) / P["R_PulVen"]
        dp = {"Aortic": p["LV"] - pc_sa, "Pulmonary": p["RV"] - pc_pa,
              "Mitral": p["LA"] - p["LV"], "Tricuspid": p["RA"] - p["RV"]}
        res = {"Aortic": P["R_SysArt"], "Pulmonary": P["R_PulArt"], "Mitral": 0.0, "Tricuspid": 0.0}
        dq, dz = {}, {}
        for v in VALVES:
            q, z = d["Q_" + v], d["zeta_" + v]
            L, B = valve_LB(v, z, P["rho_Blood"])
            dq[v] = (dp[v] - res[v] * q - B * q * abs(q)) / L
            _, _, _, k_o, k_c = VALVES[v]
            dz[v] = (1.0 - z) * k_o * dp[v] if dp[v] > 0 else z * k_c * dp[v]
        der = dict(
            V_LV=d["Q_Mitral"] - d["Q_Aortic"], V_RV=d["Q_Tricuspid"] - d["Q_Pulmonary"],
            V_LA=q_pulven - d["Q_Mitral"], V_RA=q_sysven - d["Q_Tricuspid"],
            V_SysArt=d["Q_Aortic"] - q_sysper, V_SysVen=q_sysper - q_sysven,
            V_PulArt=d["Q_Pulmonary"] - q_pulper, V_PulVen=q_pulper - q_pulven)
        for v in VALVES:
            der["Q_" + v] = dq[v]
            der["zeta_" + v] = dz[v]
        return np.array([der[k] for k in S])

    return rhs


def monolithic(t_end, period=1.2, heart=HEART, dt_out=1e-3, rtol=1e-10, atol=1e-10):
    """Radau solution sampled every dt_out: dict time, p_C, V_C."""
    from scipy.integrate import solve_ivp
    t_eval = np.arange(0.0, t_end + 0.5 * dt_out, dt_out)
    sol = solve_ivp(rhs_factory(period, heart), (0.0, t_end), initial_state(heart), method="Radau",
                    t_eval=t_eval, rtol=rtol, atol=atol, max_step=2e-3)
    assert sol.success, sol.message
    out = {"time": sol.t}
    for i, k in enumerate(S):
        out[k] = sol.y[i]
    for c in CHAMBERS:
        e = np.array([elastance(c, t, period, heart) for t in sol.t])
        out["p_" + c] = e * (out["V_" + c] - heart[c][2])
    return out


def beats(t, p, v, period=1.2):
    """Per-beat EDV, ESV, peak p, min p (same definitions as the cosim report)."""
    res = []
    k = 0
    while (k + 1) * period <= t[-1] + 1e-9:
        m = (t >= k * period - 1e-9) & (t <= (k + 1) * period + 1e-9)
        res.append(dict(edv=v[m].max(), esv=v[m].min(), pmax=p[m].max(), pmin=p[m].min()))
        k += 1
    return res

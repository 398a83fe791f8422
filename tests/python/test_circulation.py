"""fmpy harness for circulation.fmu (issue 2): validation, an independent scipy Radau solution of the
same equations, rollback and serialization, directional derivatives against external finite
differences with rollback, stiff and extreme cases, and bad input.

The FMU is target/fmu/circulation.fmu (built by `cosim package` / tests/run-all.sh) or $CIRCULATION_FMU.
"""

import ctypes
import os
import pathlib

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, defaultCallbacks
from fmpy.validation import validate_fmu

from circ_reference import PAPER, VOLUMES, input_table, solve_zoh, waveform

ROOT = pathlib.Path(__file__).resolve().parents[2]
FMU = os.environ.get("CIRCULATION_FMU", str(ROOT / "target" / "fmu" / "circulation.fmu"))
INPUTS = ["p_LV", "p_RV", "p_LA", "p_RA"]
OUT_V = ["V_LV", "V_RV", "V_LA", "V_RA"]


@pytest.fixture(scope="module")
def md():
    assert os.path.exists(FMU), f"{FMU} missing: run `cosim package` first"
    return read_model_description(FMU)


@pytest.fixture(scope="module")
def unzipped():
    return extract(FMU)


class Slave:
    """An FMU2Slave with a log collector and name-based access."""

    def __init__(self, md, unzipped, name="c", tolerance=None, start=None):
        self.log = []

        def logger(env, inst, status, cat, msg):
            self.log.append((status, msg.decode()))

        self._cb = fmi2CallbackFunctions()
        self._cb.logger = fmi2CallbackLoggerTYPE(logger)
        self._cb.allocateMemory = defaultCallbacks.allocateMemory
        self._cb.freeMemory = defaultCallbacks.freeMemory
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self._cb)
        self.fmu.setupExperiment(tolerance=tolerance, startTime=0.0)
        self.fmu.enterInitializationMode()
        for k, v in (start or {}).items():
            self.set(k, v)
        self.fmu.exitInitializationMode()
        self.t = 0.0

    def set(self, name, value):
        self.fmu.setReal([self.vr[name]], [value])

    def get(self, names):
        return np.array(self.fmu.getReal([self.vr[n] for n in names]))

    def step_ramp(self, p0, p1, h):
        """Inputs linear over [t, t+h] from p0 to p1 (the master's convention)."""
        self.fmu.setReal([self.vr[n] for n in INPUTS], list(p0))
        self.fmu.setRealInputDerivatives([self.vr[n] for n in INPUTS], [1] * 4, list((np.asarray(p1) - np.asarray(p0)) / h))
        self.fmu.doStep(self.t, h)
        self.t += h

    def run(self, T, h, wave=waveform):
        for k in range(int(round(T / h))):
            t = k * h
            self.step_ramp(wave(t), wave(t + h), h)


def test_validate_fmu_reports_no_problem():
    assert validate_fmu(FMU) == []


def test_fmpy_cosimulation_matches_independent_scipy_radau_over_10s():
    """fmpy drives the FMU with a pressure table (zero-order hold per step); scipy integrates the same
    equations written independently in circ_reference.py with the same held pressures."""
    h, T = 5e-3, 10.0
    t = np.round(np.arange(0, T + h / 2, h), 12)
    r = simulate_fmu(FMU, fmi_type="CoSimulation", input=input_table(t), output=VOLUMES + ["V_total"],
                     output_interval=h, stop_time=T, relative_tolerance=1e-10)
    ref = solve_zoh(PAPER, t, waveform(t), rtol=1e-10, atol=1e-9)
    assert len(r) == len(t)
    for i, n in enumerate(VOLUMES):
        rel = np.max(np.abs(r[n] - ref[:, i]) / np.abs(ref[:, i]))
        assert rel < 1e-6, f"{n}: max relative difference {rel:.2e}"
    assert np.max(np.abs(r["V_total"] - PAPER["V_Tot"])) / PAPER["V_Tot"] < 1e-10


@pytest.mark.parametrize("form", [0.5, 1.0])
def test_valve_inertance_form_matches_independent_scipy_radau(form):
    """valve_inertance_form = c adds -c (dL/dt) Q to L dQ/dt (1: momentum form d(L Q)/dt; issue 15):
    the FMU against circ_reference.py's own equations over 3 beats, and the paper's form (c = 0)
    differs from it (the term is not a no-op)."""
    h, T = 5e-3, 3.6
    t = np.round(np.arange(0, T + h / 2, h), 12)
    r = simulate_fmu(FMU, fmi_type="CoSimulation", input=input_table(t), output=VOLUMES + ["Q_Mitral"],
                     output_interval=h, stop_time=T, relative_tolerance=1e-10,
                     start_values={"valve_inertance_form": form})
    ref = solve_zoh(dict(PAPER, valve_inertance_form=form), t, waveform(t), rtol=1e-10, atol=1e-9)
    paper = solve_zoh(PAPER, t, waveform(t), rtol=1e-10, atol=1e-9)
    for i, n in enumerate(VOLUMES):
        rel = np.max(np.abs(r[n] - ref[:, i]) / np.abs(ref[:, i]))
        assert rel < 1e-6, f"c = {form}, {n}: max relative difference {rel:.2e}"
    assert np.max(np.abs(paper[:, 0] - ref[:, 0])) > 0.1, "the form changes nothing"


def test_rollback_is_bitwise_and_serialized_state_continues_identically(md, unzipped):
    a = Slave(md, unzipped, "a")
    a.run(0.45, 1e-3)  # into ejection: valves moving
    names = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    state = a.fmu.getFMUstate()
    t_saved = a.t
    first = []
    for k in range(20):
        a.step_ramp(waveform(a.t), waveform(a.t + 1e-3), 1e-3)
        first.append(a.get(names))
    a.fmu.setFMUstate(state)
    a.t = t_saved
    second = []
    for k in range(20):
        a.step_ramp(waveform(a.t), waveform(a.t + 1e-3), 1e-3)
        second.append(a.get(names))
    assert np.array_equal(np.array(first), np.array(second)), "rollback is not bitwise"

    blob = a.fmu.serializeFMUstate(state)
    b = Slave(md, unzipped, "b")
    s2 = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(s2)
    b.t = t_saved
    third = []
    for k in range(20):
        b.step_ramp(waveform(b.t), waveform(b.t + 1e-3), 1e-3)
        third.append(b.get(names))
    assert np.array_equal(np.array(first), np.array(third)), "deserialized state does not continue identically"
    a.fmu.freeFMUstate(state)
    b.fmu.freeFMUstate(s2)


@pytest.mark.parametrize("t_probe", [0.2, 0.45, 1.05])  # ejection onset, late ejection, atrial kick
def test_directional_derivative_matches_external_finite_difference(md, unzipped, t_probe):
    h = 1e-3
    s = Slave(md, unzipped, "dd", tolerance=1e-12)
    s.run(t_probe, h)
    p0, p1 = waveform(s.t), waveform(s.t + h)
    st = s.fmu.getFMUstate()
    t0 = s.t
    s.step_ramp(p0, p1, h)
    vr_u = [s.vr[n] for n in OUT_V]
    vr_k = [s.vr[n] for n in INPUTS]
    J = np.zeros((4, 4))
    for j in range(4):
        seed = [0.0] * 4
        seed[j] = 1.0
        J[:, j] = s.fmu.getDirectionalDerivative(vr_u, vr_k, seed)
    # External: perturb p(t+h) of input j with p(t) fixed, by rollback.
    F = np.zeros((4, 4))
    for j in range(4):
        cols = []
        for sgn in (1, -1):
            s.fmu.setFMUstate(st)
            s.t = t0
            q1 = np.array(p1, dtype=float)
            d = 1e-2 * max(1.0, abs(q1[j]))
            q1[j] += sgn * d
            s.step_ramp(p0, q1, h)
            cols.append(s.get(OUT_V))
        F[:, j] = (cols[0] - cols[1]) / (2 * d)
    scale = np.max(np.abs(F))
    assert scale > 0
    big = np.abs(F) > 1e-3 * scale
    assert np.all(np.abs(J - F) <= 1e-5 * np.abs(F) + 1e-9 * scale), f"J=\n{J}\nFD=\n{F}"
    assert np.all(np.abs(J[big] - F[big]) <= 1e-5 * np.abs(F[big]))
    s.fmu.freeFMUstate(st)


def scaled_wave(k, period=1.2):
    """Pressures scaled by k (0 to 300 mmHg for k = 2.3) at a given period."""
    return lambda t: np.clip(k * waveform(t * 1.2 / period), 0.0, 300.0)


EXTREME = {
    "M_min_1e-6": dict(start={f"{v}_M_min": 1e-6 for v in ["Mitral", "Tricuspid", "Aortic", "Pulmonary"]}, T=2.4, h=1e-3),
    "K_x100": dict(start={**{f"{v}_K_o": 100 * k for v, k in [("Mitral", 15), ("Tricuspid", 20), ("Aortic", 10), ("Pulmonary", 20)]},
                          **{f"{v}_K_c": 100 * k for v, k in [("Mitral", 3), ("Tricuspid", 6), ("Aortic", 6), ("Pulmonary", 10)]}}, T=2.4, h=1e-3),
    "h_1e-5": dict(start={}, T=0.05, h=1e-5),
    "h_0.1": dict(start={}, T=12.0, h=0.1),
    "p_0_to_300": dict(start={}, T=2.4, h=1e-3, wave=scaled_wave(2.3)),
    "hr_180": dict(start={"t_cycle": 1 / 3}, T=2.0, h=1e-3, wave=scaled_wave(1.0, period=1 / 3)),
}


@pytest.mark.parametrize("case", list(EXTREME))
def test_stiff_and_extreme_cases_stay_finite_and_conservative(md, unzipped, case):
    c = EXTREME[case]
    s = Slave(md, unzipped, case, start=c["start"])
    s.run(c["T"], c["h"], c.get("wave", waveform))
    outs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    y = s.get(outs)
    assert np.all(np.isfinite(y)), dict(zip(outs, y))
    vt = s.get(["V_total"])[0]
    assert abs(vt - PAPER["V_Tot"]) / PAPER["V_Tot"] < 1e-10
    z = s.get(["zeta_Aortic", "zeta_Pulmonary", "zeta_Mitral", "zeta_Tricuspid"])
    assert np.all((z >= 0) & (z <= 1))


def expect_error(s, fn, *words):
    n = len(s.log)
    with pytest.raises(Exception):
        fn()
    msgs = " | ".join(m for _, m in s.log[n:])
    for w in words:
        assert w in msgs, f"'{w}' not in log: {msgs}"


def test_bad_input_is_rejected_with_a_named_reason_and_instance_stays_usable(md, unzipped):
    s = Slave(md, unzipped, "bad")
    expect_error(s, lambda: s.set("p_LV", float("nan")), "p_LV", "finite")
    expect_error(s, lambda: s.set("p_RA", float("inf")), "p_RA")
    expect_error(s, lambda: s.set("C_SysArt", -1.0), "C_SysArt", "(0, inf)")
    expect_error(s, lambda: s.set("R_SysPer", 0.0), "R_SysPer")
    expect_error(s, lambda: s.set("V_LV_0", 100.0), "V_LV_0", "fixed parameter")
    expect_error(s, lambda: s.fmu.doStep(0.0, 0.0), "communicationStepSize")
    expect_error(s, lambda: s.fmu.doStep(0.0, -1e-3), "communicationStepSize")
    expect_error(s, lambda: s.fmu.doStep(0.5, 1e-3), "currentCommunicationPoint")
    expect_error(s, lambda: s.fmu.getReal([9999]), "9999")
    expect_error(s, lambda: s.fmu.setReal([9999], [1.0]), "9999")
    # still usable after every rejected call
    s.run(0.1, 1e-3)
    assert np.all(np.isfinite(s.get(OUT_V)))

    # a step before initialization
    f = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier="circulation", instanceName="early")
    log = []
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(lambda e, i, st, c, m: log.append(m.decode()))
    cb.allocateMemory = defaultCallbacks.allocateMemory
    cb.freeMemory = defaultCallbacks.freeMemory
    f.instantiate(callbacks=cb)
    with pytest.raises(Exception):
        f.doStep(0.0, 1e-3)
    assert any("not allowed in state 'instantiated'" in m for m in log), log
    # inconsistent initial volumes: a clear error at exitInitializationMode
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.setReal([s.vr["V_Tot"]], [100.0])
    with pytest.raises(Exception):
        f.exitInitializationMode()
    assert any("V_Tot" in m and "V_SysVen" in m for m in log), log


def test_wrong_guid_is_refused(md, unzipped):
    f = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=unzipped, modelIdentifier="circulation", instanceName="g")
    with pytest.raises(Exception):
        f.instantiate()

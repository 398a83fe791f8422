"""fmpy as an independent FMI 2.0 importer for the cosim FMUs.

1. Replay: the chamber pressures recorded by `cosim` (lumped scene) fed to circulation.fmu step by
   step through fmpy's FMU2Slave, with the same input ramps cosim drives (value at t, slope to
   t+h) and cosim's own step sizes (t_k + h is not exactly t_{k+1} in floating point), reproduce
   cosim's circulation volumes bitwise.
2. The Reference-FMU re-implementations (tests/fmus/*) validate with fmpy and, simulated by fmpy,
   reproduce tests/reference/reference-fmus/<Model>_out.csv (Stair's early end included).
3. heart3d.fmu alone under fmpy (constant pressures, no input derivatives) returns the lumped law
   V = V0 + p / E(t).
"""
import shutil

import numpy as np
import pytest

import cosim_harness as H

import fmpy  # noqa: E402  (requirements.txt: a missing fmpy fails, it does not skip)
from fmpy import read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

REF = H.ROOT / "tests" / "reference" / "reference-fmus"


def slave(fmu_path, tmp_path, name):
    md = read_model_description(str(fmu_path))
    d = fmpy.extract(str(fmu_path), unzipdir=str(tmp_path / name))
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    return md, s


def test_replay_pressures_through_circulation_fmu(tmp_path):
    out = tmp_path / "run"
    H.run_cosim(H.ROOT / "models" / "scenes" / "lumped.toml", out, "--beats", 2)
    ts = H.read_csv(out / "timeseries.csv")
    cp = H.read_csv(out / "coupling.csv")
    assert np.allclose(cp["h"], 0.001), "replay assumes no halved steps"
    md, s = slave(H.fmus() / "circulation.fmu", tmp_path, "circulation")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s.instantiate()
    s.setupExperiment(startTime=0.0, stopTime=ts["time"][-1])
    p_in = [vr["p_" + c] for c in H.CHAMBERS]
    v_out = [vr["V_" + c] for c in H.CHAMBERS]
    s.setReal(p_in, [ts["p_" + c][0] for c in H.CHAMBERS])
    # the master initializes the circulation from the heart's volumes
    s.setReal([vr[f"V_{c}_0"] for c in H.CHAMBERS], [ts["heart.V_" + c][0] for c in H.CHAMBERS])
    s.setReal([vr["t_cycle"]], [1.2])
    s.enterInitializationMode()
    s.exitInitializationMode()
    worst = 0.0
    n = len(ts["time"])
    for k in range(n - 1):
        # cosim's step sizes differ from 0.001 in the last bits (0.0010000000000000009 ...); a
        # replay with h = 0.001 drifts to ~3e-7 mL through the integrator's step-size decisions
        t, h = ts["time"][k], cp["h"][k]
        p0 = [ts["p_" + c][k] for c in H.CHAMBERS]
        p1 = [ts["p_" + c][k + 1] for c in H.CHAMBERS]
        s.setReal(p_in, p0)
        s.setRealInputDerivatives(p_in, [1] * 4, [(b - a) / h for a, b in zip(p0, p1)])
        s.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        v = s.getReal(v_out)
        for i, c in enumerate(H.CHAMBERS):
            worst = max(worst, abs(v[i] - ts["circulation.V_" + c][k + 1]))
    s.terminate()
    s.freeInstance()
    print(f"replay: max |V_fmpy - V_cosim| = {worst:.3e} mL over {n - 1} steps")
    assert worst == 0.0, f"fmpy replay differs from cosim by {worst:e} mL"


@pytest.mark.parametrize("model,step,stop,rtol", [
    ("Dahlquist", 0.1, 10.0, 1e-12), ("VanDerPol", 0.01, 20.0, 1e-9), ("BouncingBall", 0.01, 3.0, 1e-9),
    ("Stair", 0.2, 10.0, 0.0), ("Resource", 1.0, 1.0, 0.0)])
def test_reference_fmus_under_fmpy(model, step, stop, rtol):
    path = H.fmus() / f"{model}.fmu"
    problems = validate_fmu(str(path))
    assert problems == [], problems
    res = simulate_fmu(str(path), fmi_type="CoSimulation", output_interval=step, stop_time=stop)
    ref = H.read_csv(REF / f"{model}_out.csv")
    names = [k for k in ref if k != "time"]
    assert len(res) == len(ref["time"]), f"{model}: {len(res)} rows vs {len(ref['time'])}"
    assert np.allclose(res["time"], ref["time"], rtol=0, atol=1e-9)
    for n in names:
        got = np.asarray(res[n], dtype=float)
        assert np.all(np.abs(got - ref[n]) <= rtol * np.abs(ref[n])), f"{model}.{n}"


def test_heart_fmu_alone_follows_lumped_law():
    path = H.fmus() / "heart3d.fmu"
    assert validate_fmu(str(path)) == []
    res = simulate_fmu(str(path), fmi_type="CoSimulation", output_interval=0.001, stop_time=1.2,
                       start_values={"p_LV": 10.0})
    t = res["time"]
    e = np.array([H.elastance("LV", x) for x in t])
    v = H.HEART["LV"][2] + 10.0 / e
    assert np.max(np.abs(res["V_LV"] - v)) < 1e-9

"""Lumped heart + circulation: cosim (strong FMI coupling of heart3d.fmu and circulation.fmu)
against an independent monolithic solution of the same equations (cosim_harness.monolithic:
scipy Radau, rtol = atol = 1e-10, written from docs/design.md sections 3-4, not from the Rust code).

Goal: per-beat EDV, ESV and peak pressure of the four chambers agree within 0.5% over 10 beats at
h = 1 ms, and the difference shrinks as h shrinks (2 ms -> 1 ms -> 0.5 ms over 2 beats, both solutions compared on the common
2 ms sampling grid so that the sampling of the extremes is the same)."""
import numpy as np
import pytest

import cosim_harness as H

SCENE = H.ROOT / "models" / "scenes" / "lumped.toml"


@pytest.fixture(scope="module")
def reference10():
    return H.monolithic(12.0)


def per_beat(d, c):
    return H.beats(d["time"], d["p_" + c], d["V_" + c] if "V_" + c in d else d["heart.V_" + c])


def on_grid(d, dt):
    """The rows at multiples of dt, so that extremes of both solutions are sampled alike."""
    k = d["time"] / dt
    m = np.abs(k - np.round(k)) < 1e-6
    return {key: v[m] for key, v in d.items()}


def max_rel_diff(run, ref, nbeats=None, grid=None):
    if grid is not None:
        run, ref = on_grid(run, grid), on_grid(ref, grid)
    worst = 0.0
    for c in H.CHAMBERS:
        a, b = per_beat(run, c), per_beat(ref, c)
        n = min(len(a), len(b)) if nbeats is None else nbeats
        for k in range(n):
            for key in ("edv", "esv", "pmax"):
                worst = max(worst, abs(a[k][key] - b[k][key]) / abs(b[k][key]))
    return worst


def test_ten_beats_agree_with_monolithic_radau(tmp_path, reference10):
    H.run_cosim(SCENE, tmp_path / "run")
    ts = H.read_csv(tmp_path / "run" / "timeseries.csv")
    d = max_rel_diff(ts, reference10)
    print(f"max relative difference of per-beat EDV/ESV/peak p over 10 beats: {100 * d:.4f} %")
    assert len(per_beat(ts, "LV")) == 10
    assert d < 0.005


def test_difference_shrinks_with_step(tmp_path):
    ref = H.monolithic(2.4)
    diffs = []
    for h in (0.002, 0.001, 0.0005):
        out = tmp_path / f"h{h}"
        H.run_cosim(SCENE, out, "--beats", 2, "--step", h)
        diffs.append(max_rel_diff(H.read_csv(out / "timeseries.csv"), ref, grid=0.002))
    print("max relative differences for h = 2, 1, 0.5 ms:", diffs)
    assert diffs[0] > diffs[1] > diffs[2]

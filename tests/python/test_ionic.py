"""Cell models (issue 4) against myokit/CVODE runs of the reference CellML files.

Goal: `heart3d cell` reproduces myokit's action potential of every model (RMP and peak within
0.5 mV, max dV/dt within 5 %, APD50 and APD90 within 2 ms) at CL 1000 and 1200 ms,
  * on the first beat from the CellML initial state (stored myokit runs, `_b1_`), and
  * at steady state: one beat from the cached state after 1000 beats (crates/ionic/data) against
    myokit's 1000th beat (stored, `_b1000_`); the trace RMS difference is printed.
Reference: tests/ionic/reference/*, made by tests/ionic/myokit_reference.py (see its header);
one short case (TP06, first beat) is re-run with myokit here (myokit and SUNDIALS are required).
The adaptive single-cell step (`--adaptive TOL`) is checked on the first beats too.
Also: unknown model and dt above max_dt give clear errors.
"""
import csv
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..', '..'))
REF = os.path.join(ROOT, 'tests', 'ionic', 'reference')
DATA = os.path.join(ROOT, 'crates', 'ionic', 'data')
MODELS = ['tp06-epi', 'courtemanche', 'ohara2011-endo', 'ohara2011-epi',
          'ohara-endo', 'ohara-mid', 'ohara-epi']
CLS = [1000, 1200]
TOL = {'rmp_mV': ('abs', 0.5), 'peak_mV': ('abs', 0.5), 'dvdt_max_V_per_s': ('rel', 0.05),
       'apd50_ms': ('abs', 2.0), 'apd90_ms': ('abs', 2.0)}


def _target_dirs():
    dirs = []
    if os.environ.get('CARGO_TARGET_DIR'):
        dirs.append(os.environ['CARGO_TARGET_DIR'])
    dirs += [os.path.join(ROOT, 'target'), os.path.join(ROOT, 'target', 'ionic')]
    return dirs


@pytest.fixture(scope='session')
def cell():
    """The `heart3d cell` command (or the same module built alone as ionic's `cell` example)."""
    if os.environ.get('HEART3D_BIN'):
        return [os.environ['HEART3D_BIN'], 'cell']
    for d in _target_dirs():
        p = os.path.join(d, 'release', 'heart3d')
        if os.path.exists(p):
            return [p, 'cell']
    for d in _target_dirs():
        p = os.path.join(d, 'release', 'examples', 'cell')
        if os.path.exists(p):
            return [p]
    r = subprocess.run(['cargo', 'build', '--release', '-p', 'fmu-heart3d', '--bin', 'heart3d'],
                       cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        subprocess.run(['cargo', 'build', '--release', '-p', 'ionic', '--example', 'cell'],
                       cwd=ROOT, check=True)
    for d in _target_dirs():
        for p, c in [(os.path.join(d, 'release', 'heart3d'), ['cell']),
                     (os.path.join(d, 'release', 'examples', 'cell'), [])]:
            if os.path.exists(p):
                return [p] + c
    pytest.fail('could not build heart3d cell')


def read_kv(path):
    with open(path) as f:
        return {r['quantity']: float(r['value']) for r in csv.DictReader(f)}


def read_trace(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return [float(r['t_ms']) for r in rows], [float(r['V_mV']) for r in rows]


def run_cell(cell, tmp, *args):
    r = subprocess.run(cell + list(args) + ['--out', str(tmp)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return read_kv(os.path.join(tmp, 'biomarkers.csv'))


def compare(ours, ref, label):
    bad = []
    for q, (kind, tol) in TOL.items():
        d = ours[q] - ref[q]
        err = abs(d) / abs(ref[q]) if kind == 'rel' else abs(d)
        print('%s %-17s rust %10.3f  myokit %10.3f  diff %+8.3f' % (label, q, ours[q], ref[q], d))
        if not err <= tol:
            bad.append('%s: %.4f vs %.4f (tolerance %s %g)' % (q, ours[q], ref[q], kind, tol))
    assert not bad, label + ': ' + '; '.join(bad)


def trace_rms(ours_dir, ref_trace):
    t1, v1 = read_trace(os.path.join(ours_dir, 'trace.csv'))
    t2, v2 = read_trace(ref_trace)
    ref = {round(t, 3): v for t, v in zip(t2, v2)}
    d = [(v - ref[round(t, 3)]) ** 2 for t, v in zip(t1, v1) if round(t, 3) in ref]
    assert len(d) > 0.9 * len(t1)
    return (sum(d) / len(d)) ** 0.5


@pytest.mark.parametrize('model', MODELS)
@pytest.mark.parametrize('cl', CLS)
def test_first_beat_against_myokit(cell, tmp_path, model, cl):
    """Beat 1 from the CellML initial state, RL2 at dt 0.01 ms vs stored myokit (CVODE 1e-8)."""
    stem = os.path.join(REF, '%s_cl%d_b1' % (model, cl))
    ours = run_cell(cell, tmp_path, '--model', model, '--cl', str(cl), '--beats', '1')
    compare(ours, read_kv(stem + '_biomarkers.csv'), '%s CL %d beat 1' % (model, cl))
    rms = trace_rms(tmp_path, stem + '_trace.csv')
    print('%s CL %d beat 1: trace RMS difference %.3f mV' % (model, cl, rms))
    assert rms < 2.0


@pytest.mark.parametrize('model', MODELS)
def test_adaptive_first_beat_against_myokit(cell, tmp_path, model):
    """Beat 1 at CL 1000 ms with the adaptive step (`--adaptive 0.1`, smallest step 0.005 ms) vs
    stored myokit (CVODE 1e-8), same tolerances; APD90 within 0.2 ms (measured: TP06 +0.03,
    ORd endo +0.01, CRN +0.04 ms against CVODE 1e-10)."""
    stem = os.path.join(REF, '%s_cl1000_b1' % model)
    ours = run_cell(cell, tmp_path, '--model', model, '--cl', '1000', '--beats', '1',
                    '--dt', '0.005', '--adaptive', '0.1')
    ref = read_kv(stem + '_biomarkers.csv')
    compare(ours, ref, '%s CL 1000 beat 1, adaptive' % model)
    assert abs(ours['apd90_ms'] - ref['apd90_ms']) < 0.2, (ours, ref)
    rms = trace_rms(tmp_path, stem + '_trace.csv')
    print('%s CL 1000 beat 1 adaptive: trace RMS difference %.3f mV' % (model, rms))
    assert rms < 2.0


@pytest.mark.parametrize('model', MODELS)
@pytest.mark.parametrize('cl', CLS)
def test_steady_state_against_myokit(cell, tmp_path, model, cl):
    """One beat from the cached state after 1000 beats vs myokit's 1000th beat."""
    stem = os.path.join(REF, '%s_cl%d_b1000' % (model, cl))
    cached = os.path.join(DATA, '%s_cl%d.json' % (model, cl))
    for f in (stem + '_biomarkers.csv', cached):
        assert os.path.exists(f), 'missing reference data ' + f
    ours = run_cell(cell, tmp_path, '--model', model, '--cl', str(cl), '--beats', '1',
                    '--from-steady-state')
    compare(ours, read_kv(stem + '_biomarkers.csv'), '%s CL %d steady state' % (model, cl))
    rms = trace_rms(tmp_path, stem + '_trace.csv')
    print('%s CL %d steady state: trace RMS difference %.3f mV' % (model, cl, rms))
    assert rms < 3.0


def test_myokit_rerun_tp06_first_beat(cell, tmp_path):
    """Re-run myokit now (one short case) rather than trusting the stored file."""
    sys.path.insert(0, os.path.join(ROOT, 'tests', 'ionic'))
    import myokit_reference as mr  # needs myokit (requirements.txt) and SUNDIALS (run-all.sh)
    assert os.path.isdir(mr.REF), 'missing reference CellML folder ' + mr.REF
    t, v, dv, _, _ = mr.run('tp06-epi', 1000.0, 1, 1e-8)
    ref = mr.biomarkers(t, v, dv)
    ours = run_cell(cell, tmp_path, '--model', 'tp06-epi', '--cl', '1000', '--beats', '1')
    compare(ours, ref, 'tp06-epi CL 1000 beat 1 (myokit re-run)')


def test_unknown_model_is_a_clear_error(cell, tmp_path):
    r = subprocess.run(cell + ['--model', 'noble62', '--out', str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode != 0
    assert 'noble62' in r.stderr and all(m in r.stderr for m in MODELS), r.stderr


def test_dt_above_max_dt_is_a_clear_error(cell, tmp_path):
    r = subprocess.run(cell + ['--model', 'ohara-endo', '--dt', '0.2', '--out', str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode != 0
    assert 'max_dt' in r.stderr and '0.2' in r.stderr, r.stderr


def test_generated_code_is_current(tmp_path):
    """crates/ionic/src/generated/*.rs is what gen_models.py makes from the CellML files now."""
    cellml = os.path.join(ROOT, 'tests', 'reference', 'cellml')
    assert os.path.isdir(cellml), 'missing reference CellML folder ' + cellml
    env = dict(os.environ, IONIC_GEN_OUT=str(tmp_path))
    subprocess.run([sys.executable, os.path.join(ROOT, 'crates', 'ionic', 'gen', 'gen_models.py')],
                   env=env, check=True, capture_output=True)
    files = sorted(p for p in os.listdir(tmp_path) if p.endswith('.rs'))
    assert files == ['courtemanche.rs', 'ohara2011.rs', 'tp06.rs']
    subprocess.run(['rustfmt', '--edition', '2024'] + [str(tmp_path / f) for f in files], check=True)
    for f in files:
        with open(tmp_path / f) as a, open(os.path.join(ROOT, 'crates', 'ionic', 'src', 'generated', f)) as b:
            assert a.read() == b.read(), f + ' differs from a fresh generation: regenerate'

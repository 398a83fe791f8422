#!/usr/bin/env python3
"""Reference simulations of the cell models with myokit (CVODE) from the reference CellML files.

    target/venv/bin/python tests/ionic/myokit_reference.py --beats N [--cl 1000 1200] [--models ...]

For each model and cycle length: load the CellML file, replace its hard-coded stimulus by a
block train (the file's amplitude and duration at the start of every beat, period CL), pace N beats
from the file's initial state with CVODE (abs/rel tolerance 1e-8 unless --tol), record the last
beat every 0.005 ms and write to tests/ionic/reference/:

    <model>_cl<CL>_b<N>_biomarkers.csv   quantity,value   (issue 4 definitions, as in `heart3d cell`)
    <model>_cl<CL>_b<N>_trace.csv        t_ms,V_mV        (last beat, every 0.1 ms)
    <model>_cl<CL>_b<N>_state.json       final state (state names as in the CellML file)

The paper's ORd variant (ohara-endo/mid/epi) is built here from ohara_rudy_2011_endo.cellml with
myokit's API, independently of the Rust code: celltype set, INa steady states replaced by the
Passini 2016 forms of tests/reference/ode/ORdmm.ode, GNa = 31, Dutta scalings of GKr, GKs, GK1, PCa, GNaL.
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import myokit
import myokit.formats

REF = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'reference', 'cellml')
OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'reference')

# model name -> (file, stimulus variable, stimulus amplitude variable, duration variable, edits)
FILES = {
    'tp06-epi': 'ten_tusscher_model_2006_epi.cellml',
    'courtemanche': 'courtemanche_ramirez_nattel_1998.cellml',
    'ohara2011-endo': 'ohara_rudy_2011_endo.cellml',
    'ohara2011-epi': 'ohara_rudy_2011_epi.cellml',
    'ohara-endo': 'ohara_rudy_2011_endo.cellml',
    'ohara-mid': 'ohara_rudy_2011_endo.cellml',
    'ohara-epi': 'ohara_rudy_2011_endo.cellml',
}
STIM = {  # stimulus current, amplitude, duration, membrane potential
    'tp06-epi': ('membrane.i_Stim', 'membrane.stim_amplitude', 'membrane.stim_duration', 'membrane.V'),
    'courtemanche': ('membrane.i_st', 'membrane.stim_amplitude', 'membrane.stim_duration', 'membrane.V'),
    'ohara': ('membrane.Istim', 'membrane.i_Stim_Amplitude', 'membrane.i_Stim_PulseDuration', 'membrane.v'),
}


def passini_dutta(m, celltype):
    """ORd 2011 -> the paper's variant (Passini 2016 INa + Dutta 2016 scalings, as in ORdmm.ode)."""
    m.get('environment.celltype').set_rhs(celltype)
    ina = m.get('INa')
    ina.get('GNa').set_rhs(31)
    ina.get('mss').set_rhs(myokit.parse_expression(
        '1 / (1 + exp(-(membrane.v + 39.57 + 9.4) / 7.5))', context=ina))
    ina.get('hss').set_rhs(myokit.parse_expression(
        '1 / (1 + exp((membrane.v + 78.5) / 6.22))', context=ina))
    ina.get('hssp').set_rhs(myokit.parse_expression(
        '1 / (1 + exp((membrane.v + 78.5 + 6.2) / 6.22))', context=ina))
    assert ina.get('jss').rhs().code(ina) == 'hss', ina.get('jss').rhs().code()
    for var, f in [('IKr.GKr_b', 1.119), ('IKs.GKs_b', 1.648), ('IK1.GK1_b', 1.414),
                   ('ICaL.PCa_b', 1.018), ('INaL.GNaL_b', 2.274)]:
        v = m.get(var)
        v.set_rhs(v.eval() * f)


def build(name):
    m = myokit.formats.importer('cellml').model(os.path.join(REF, FILES[name]))
    if name.startswith('ohara-'):
        passini_dutta(m, {'ohara-endo': 0, 'ohara-epi': 1, 'ohara-mid': 2}[name])
    key = 'ohara' if name.startswith('ohara') else name
    stim, amp, dur, v = STIM[key]
    amplitude = m.get(amp).eval()
    duration = m.get(dur).eval()
    s = m.get(stim)
    # bind a pace variable
    pace = s.parent().add_variable_allow_renaming('pace')
    pace.set_rhs(0)
    pace.set_binding('pace')
    s.set_rhs(myokit.Multiply(myokit.Name(pace), myokit.Name(m.get(amp))))
    m.validate()
    return m, m.get(v), amplitude, duration


def biomarkers(t, v, dvdt):
    rmp = v[0]
    peak = v.max()
    iup = int(np.argmax(dvdt))
    out = {'rmp_mV': rmp, 'peak_mV': peak, 'dvdt_max_V_per_s': dvdt[iup]}
    for x in (50, 90):
        thr = peak - x / 100 * (peak - rmp)
        ok = np.nonzero((v[iup:-1] >= thr) & (v[iup + 1:] < thr))[0]
        if len(ok) == 0:
            out['apd%d_ms' % x] = float('nan')
            continue
        i = iup + ok[0] + 1
        f = (v[i - 1] - thr) / (v[i - 1] - v[i])
        out['apd%d_ms' % x] = t[i - 1] + f * (t[i] - t[i - 1]) - t[iup]
    return out


def run(name, cl, beats, tol, log_dt=0.005):
    m, vvar, amplitude, duration = build(name)
    p = myokit.pacing.blocktrain(period=cl, duration=duration, offset=0, level=1)
    sim = myokit.Simulation(m, p)
    sim.set_tolerance(tol, tol)
    t0 = time.time()
    if beats > 1:
        sim.run(cl * (beats - 1), log=myokit.LOG_NONE)
    t1 = time.time()
    vq = vvar.qname()
    d = sim.run(cl, log=[m.time().qname(), vq, 'dot(' + vq + ')'], log_interval=log_dt)
    t2 = time.time()
    t = np.array(d[m.time().qname()]) - cl * (beats - 1)
    v = np.array(d[vq])
    dv = np.array(d['dot(' + vq + ')'])
    state = sim.state()
    names = [s.qname() for s in m.states()]
    return t, v, dv, dict(zip(names, state)), (t2 - t0) / beats


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--beats', type=int, required=True)
    ap.add_argument('--cl', type=float, nargs='+', default=[1000.0, 1200.0])
    ap.add_argument('--models', nargs='+', default=list(FILES))
    ap.add_argument('--tol', type=float, default=1e-8)
    ap.add_argument('--out', default=OUT)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    for name in a.models:
        for cl in a.cl:
            t, v, dv, state, spb = run(name, cl, a.beats, a.tol)
            b = biomarkers(t, v, dv)
            stem = os.path.join(a.out, '%s_cl%d_b%d' % (name, round(cl), a.beats))
            with open(stem + '_biomarkers.csv', 'w') as f:
                f.write('quantity,value\n')
                for k, x in b.items():
                    f.write('%s,%.10g\n' % (k, x))
            step = int(round(0.1 / 0.005))
            with open(stem + '_trace.csv', 'w') as f:
                f.write('t_ms,V_mV\n')
                for ti, vi in zip(t[::step], v[::step]):
                    f.write('%.4f,%.8g\n' % (ti, vi))
            with open(stem + '_state.json', 'w') as f:
                json.dump({'model': name, 'cl_ms': cl, 'beats': a.beats, 'tolerance': a.tol,
                           'seconds_per_beat': spb, 'myokit': myokit.__version__,
                           'state': state}, f, indent=1)
            print('%s cl %g beats %d: %s  (%.3f s/beat)' % (
                name, cl, a.beats, ', '.join('%s %.3f' % kv for kv in b.items()), spb), flush=True)


if __name__ == '__main__':
    main()

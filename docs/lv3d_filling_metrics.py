"""Per-beat numbers of an LV `cosim run` (its results folder: timeseries.csv, coupling.csv, lv3d/edpvr.csv),
as docs/verification-lv3d.md ("Filling", "Limit cycle") defines them:
EDV = largest V_LV before the aortic valve opens (zeta_Aortic > 0.01 after 0.05 s into the beat), ESV = min V_LV,
EDP = p_LV at the onset of the isovolumic contraction (the last sample before dp/dt rises above 10 % of the
beat's dp/dt_max: after the A wave, before the upstroke, where a catheter reads LVEDP); "EDP at EDV" = p_LV at
EDV (the closing mitral valve lets a few tenths of a mL in after the contraction starts, so this carries the
first milliseconds of the upstroke; the definition before the limit-cycle calibration),
E / A = peak mitral flow in the second half of the beat / in its first 0.25 s, kick = EDV - V_LV at the beat
start (the lumped LA contracts after it), suction = min p_LV, spike = peak p_LV minus p_LV 50 ms later (a dome
falls by a few mmHg), MR = EDV - V_LV at aortic opening (backflow through the closing mitral valve), IVC = last
mitral closure (zeta_Mitral < 0.01) to aortic opening, IVR = aortic closure to mitral opening, max |2nd
difference| of p_LV over the beat's accepted steps, SV_diff = the circulation's value at the beat's end,
tries = mean coupling tries per step in the beat, V0 = the unloaded cavity volume (EDPVR at 0 mmHg).
Usage: python3 lv3d_filling_metrics.py RESULTS_DIR [T=1.2]"""
import csv
import sys

d = sys.argv[1]
T = float(sys.argv[2]) if len(sys.argv) > 2 else 1.2
rows = list(csv.DictReader(open(f"{d}/timeseries.csv")))
col = lambda k: [float(r[k]) for r in rows]
t, v, p = col("time"), col("heart.V_LV"), col("p_LV")
qm, za, zm = col("circulation.Q_Mitral"), col("circulation.zeta_Aortic"), col("circulation.zeta_Mitral")
vla, pla, svd = col("heart.V_LA"), col("p_LA"), col("circulation.SV_diff_last_cycle")
cp = list(csv.DictReader(open(f"{d}/coupling.csv")))
ct, cit = [float(r["t"]) for r in cp], [float(r["iterations"]) for r in cp]
try:
    V0 = float(list(csv.DictReader(open(f"{d}/lv3d/edpvr.csv")))[0]["V_mL"])
except (OSError, IndexError, KeyError):
    V0 = None
nb = int(round(t[-1] / T))
head = ["beat", "EDV (mL)", "ESV (mL)", "EF (%)", "peak p_LV (mmHg)", "min p_LV (mmHg)", "EDP (mmHg)", "EDP at EDV",
        "E / A (mL/s)", "kick (mL, % EDV)", "V_LA (mL)", "p_LA (mmHg)", "IVC (ms)", "dp/dt max (mmHg/s)", "IVR (ms)",
        "spike (mmHg)", "MR (mL)", "max 2nd diff (mmHg)", "SV_diff (mL)", "tries/step"] + (["ESV - V0 (mL)"] if V0 else [])
print(f"V0 = {V0} mL")
print("| " + " | ".join(head) + " |")
print("|" + " --- |" * len(head))
for b in range(nb):
    idx = [i for i in range(len(t)) if b * T - 1e-9 <= t[i] <= (b + 1) * T + 1e-9]
    s = lambda x: [x[i] for i in idx]
    tt, vv, pp, zz, zmm = s(t), s(v), s(p), s(za), s(zm)
    rel = [x - tt[0] for x in tt]
    iopen = next((k for k in range(len(idx)) if zz[k] > 0.01 and rel[k] > 0.05), None)
    if iopen is None:
        continue
    edv = max(vv[:iopen])
    ied = vv.index(edv)
    esv = min(vv)
    e = max(q for q, r in zip(s(qm), rel) if r >= T / 2)
    a = max([q for q, r in zip(s(qm), rel) if r < 0.25] + [0.0])
    ipk = max(range(len(idx)), key=lambda k: pp[k])
    after = [pp[k] for k in range(ipk, len(idx)) if rel[k] - rel[ipk] <= 0.05 + 1e-9]
    rate = lambda k: (pp[k] - pp[k - 1]) / (tt[k] - tt[k - 1])
    dpdt = max(rate(k) for k in range(1, len(pp)))
    k = iopen - 1
    while k > 1 and rate(k) >= 0.1 * dpdt:
        k -= 1
    edp = pp[k]
    d2 = max(abs(p[i + 1] - 2 * p[i] + p[i - 1]) for i in idx if 0 < i < len(p) - 1)
    shut = [k for k in range(iopen) if zmm[k] >= 0.01]
    ivc = 1000 * (tt[iopen] - tt[shut[-1] + 1]) if shut and shut[-1] + 1 < iopen else float("nan")
    iac = next((k for k in range(iopen + 1, len(idx)) if zz[k] < 0.01), None)
    imo = next((k for k in range(iac, len(idx)) if zmm[k] >= 0.01), None) if iac else None
    ivr = 1000 * (tt[imo] - tt[iac]) if iac and imo else float("nan")
    tries = [c for tc, c in zip(ct, cit) if b * T - 1e-9 <= tc < (b + 1) * T - 1e-9]
    kick = edv - vv[0]
    cells = [f"{b + 1}", f"{edv:.1f}", f"{esv:.1f}", f"{100 * (edv - esv) / edv:.1f}", f"{max(pp):.1f}", f"{min(pp):.1f}",
             f"{edp:.1f}", f"{pp[ied]:.1f}", f"{e:.0f} / {a:.0f}", f"{kick:.1f} ({100 * kick / edv:.1f} %)",
             f"{min(s(vla)):.1f}-{max(s(vla)):.1f}", f"{min(s(pla)):.1f}-{max(s(pla)):.1f}", f"{ivc:.0f}", f"{dpdt:.0f}",
             f"{ivr:.0f}", f"{pp[ipk] - after[-1]:.1f}", f"{edv - vv[iopen]:.1f}", f"{d2:.2f}", f"{svd[idx[-1]]:.2f}",
             f"{sum(tries) / max(len(tries), 1):.3f}"] + ([f"{esv - V0:.1f}"] if V0 else [])
    print("| " + " | ".join(cells) + " |")

"""Per-beat filling numbers of an LV `cosim run` (its timeseries.csv), as docs/verification-lv3d.md
("Filling") defines them: EDV = largest V_LV before the aortic valve opens (zeta_Aortic > 0.01 after
0.05 s), ESV = min V_LV, EDP = p_LV at EDV, E / A = peak mitral flow in the second half of the beat /
in its first 0.25 s (the lumped atria contract at t = 0 of each beat), kick = EDV - V_LV at the beat
start, suction = min p_LV, spike = the early-ejection overshoot (first local maximum of p_LV after
the peak of p_LV minus p_LV 50 ms later (a dome falls by a few mmHg), backflow = the mitral
volume that flows back into the LA after the E wave (integral of Q_Mitral < 0 over the second half
of the beat), pre-ejection MR = EDV - V_LV at aortic opening (what flows back through the closing
mitral valve after the A wave), max |2nd difference| of p_LV.  Usage: python3 lv3d_filling_metrics.py timeseries.csv [V0_mL] [T=1.2]"""
import csv
import sys

rows = list(csv.DictReader(open(sys.argv[1])))
V0 = float(sys.argv[2]) if len(sys.argv) > 2 else None
T = float(sys.argv[3]) if len(sys.argv) > 3 else 1.2
col = lambda k: [float(r[k]) for r in rows]
t, v, p = col("time"), col("heart.V_LV"), col("p_LV")
qm, za, zm = col("circulation.Q_Mitral"), col("circulation.zeta_Aortic"), col("circulation.zeta_Mitral")
vla, pla = col("heart.V_LA"), col("p_LA")
nb = int(round(t[-1] / T))
print("| beat | EDV (mL) | ESV (mL) | EF (%) | peak p_LV (mmHg) | min p_LV (mmHg) | EDP (mmHg) | E / A peak (mL/s) | E/A | kick (mL, % EDV) | V_LA min-max (mL) | p_LA min-max (mmHg) | peak - p(+50 ms) (mmHg) | backflow after E (mL) | pre-ejection MR (mL) | max 2nd diff (mmHg) |"
      + (" V0 - ESV (mL) |" if V0 else ""))
print("| --- " * (16 + (1 if V0 else 0)) + "|")
for b in range(nb):
    idx = [i for i in range(len(t)) if b * T - 1e-9 <= t[i] <= (b + 1) * T + 1e-9]
    s = lambda x: [x[i] for i in idx]
    tt, vv, pp = s(t), s(v), s(p)
    rel = [x - tt[0] for x in tt]
    iopen = next(k for k in range(len(idx)) if s(za)[k] > 0.01 and rel[k] > 0.05)
    edv = max(vv[:iopen])
    ied = vv.index(edv)
    esv = min(vv)
    e = max(q for q, r in zip(s(qm), rel) if r >= T / 2)
    a = max([q for q, r in zip(s(qm), rel) if r < 0.25] + [0.0])
    kick = edv - vv[0]
    # early-ejection spike: fall of p_LV within 50 ms of its peak
    ipk = max(range(len(idx)), key=lambda k: pp[k])
    after = [pp[k] for k in range(ipk, len(idx)) if rel[k] - rel[ipk] <= 0.05 + 1e-9]
    spike = pp[ipk] - after[-1]
    back = -sum(min(q, 0.0) * (tt[k + 1] - tt[k]) for k, q in enumerate(s(qm)[:-1]) if rel[k] >= T / 2)
    d2 = max(abs(pp[k + 1] - 2 * pp[k] + pp[k - 1]) for k in range(1, len(pp) - 1))
    line = (f"| {b + 1} | {edv:.1f} | {esv:.1f} | {100 * (edv - esv) / edv:.1f} | {max(pp):.1f} | {min(pp):.1f} | "
            f"{pp[ied]:.1f} | {e:.0f} / {a:.0f} | {e / a if a > 1 else float('inf'):.2f} | {kick:.1f} ({100 * kick / edv:.0f} %) | "
            f"{min(s(vla)):.1f}-{max(s(vla)):.1f} | {min(s(pla)):.1f}-{max(s(pla)):.1f} | {spike:.1f} | {back:.1f} | {edv - vv[iopen]:.1f} | {d2:.2f} |")
    if V0:
        line += f" {V0 - esv:.1f} |"
    print(line)

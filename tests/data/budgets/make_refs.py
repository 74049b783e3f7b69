#!/usr/bin/env python3
"""Independent float references of the issue-12 specs (tests/budgets.rs reads them).

For each spec in tests/data/ (the scipy elliptic SOS, the Butterworth band-pass zpk and the
Q15 biquad), writes `<name>.in.csv` (raw input codes of s16.15: a 0.9 full-scale chirp DC to
Nyquist, the 0.9 full-scale pass-band sine with the largest internal gain among 32 across
the pass band, and a step 0 -> max -> min; 2048 samples each, one after the other with
zero-state resets marked by the `part` column) and `<name>.ref.csv` (scipy.signal.sosfilt in
float64 of the exact input values, one run per part, `%.17g`). Run from the repository
root: python3 tests/data/budgets/make_refs.py
"""
import numpy as np, scipy.signal as sg, tomllib

N = 2048
HI = 2**15 - 1

def sos_of(spec):
    f = spec["filter"]
    if f["type"] == "sos":
        return np.array(f["sections"], float)
    z = np.array([complex(*v) for v in f["zeros"]])
    p = np.array([complex(*v) for v in f["poles"]])
    return sg.zpk2sos(z, p, f["gain"])

def internal_gain(sos, w):
    """Largest gain from the input to a section output of the cascade at w."""
    g, h = 0.0, np.ones_like(w, dtype=complex)
    for s in sos:
        _, hs = sg.freqz(s[:3], s[3:], worN=w)
        h = h * hs
        g = np.maximum(g, np.abs(h))
    return g

for name in ["ellip6_lp_sat", "butter8_bp_zpk_sat", "q15_biquad"]:
    spec = tomllib.load(open(f"tests/data/{name}.toml", "rb"))
    sos = sos_of(spec)
    w, H = sg.sosfreqz(sos, 8192)
    band = w[np.abs(H) >= 0.7 * np.abs(H).max()]
    cand = band[np.linspace(0, len(band) - 1, 32).astype(int)]
    w_sine = cand[np.argmax(internal_gain(sos, cand))]
    k = np.arange(N)
    parts = {
        "chirp": np.round(0.9 * HI * np.sin(np.pi * k * k / (2.0 * (N - 1)))),
        "sine": np.round(0.9 * HI * np.cos(w_sine * k)),
        "step": np.concatenate([np.zeros(8), np.full(1020, HI), np.full(1020, -HI - 1)]),
    }
    with open(f"tests/data/budgets/{name}.in.csv", "w") as fi, open(f"tests/data/budgets/{name}.ref.csv", "w") as fr:
        fi.write("part,u\n")
        fr.write("part,y\n")
        for i, (pname, codes) in enumerate(parts.items()):
            y = sg.sosfilt(sos, codes * 2.0**-15)
            for c, v in zip(codes.astype(int), y):
                fi.write(f"{i},{c}\n")
                fr.write(f"{i},{v:.17g}\n")
    print(name, "sine at", w_sine / np.pi, "x Nyquist")

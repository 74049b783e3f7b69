#!/usr/bin/env python3
"""Independent check of a qforge design on the stimuli users sign off on (issue 12).

Usage: stimulus_errors.py SPEC DESIGN_DIR [QFORGE_BINARY]

Reads a SISO sos / zpk / tf / fir spec, computes its float reference with scipy in float64
(sosfilt), runs the design's bit-true model (`qforge simulate DIR --raw`) on uniform noise,
a 0.9 full-scale chirp (DC to Nyquist), a 0.9 full-scale sinusoid (cosine phase) at the frequency of the
filter's peak gain, the worst of 32 such sines across the pass band (|H| >= 0.7 of its
peak), a step (0 -> max code -> min code) and a constant input at half full scale, and
prints per stimulus: RMS and max of (bit-true - float), the same against the
float reference clipped to the output format, the reference peak, and the datapath
overflow events the model reports. The last lines give the DC error (mean error over the
last 4096 samples of the constant input). Nothing here uses qforge's own float reference.
"""
import csv, os, re, subprocess, sys, tempfile
import numpy as np
import scipy.signal as sg
try:
    import tomllib
except ImportError:  # python < 3.11
    import tomli as tomllib

def fmt(s):
    m = re.fullmatch(r"([su])(\d+)\.(-?\d+)", s)
    return m.group(1) == "s", int(m.group(2)), int(m.group(3))

def main():
    spec_path, ddir = sys.argv[1], sys.argv[2]
    exe = sys.argv[3] if len(sys.argv) > 3 else "qforge"
    spec = tomllib.load(open(spec_path, "rb"))
    f = spec["filter"]
    if f["type"] == "sos":
        sos = np.array(f["sections"], float)
    elif f["type"] == "zpk":
        z = np.array([complex(*v) for v in f["zeros"]])
        p = np.array([complex(*v) for v in f["poles"]])
        sos = sg.zpk2sos(z, p, f["gain"])
    elif f["type"] == "transfer_function":
        sos = sg.tf2sos(f["num"], f["den"])
    elif f["type"] == "fir":
        sos = sg.tf2sos(f["taps"], [1.0] + [0.0] * (len(f["taps"]) - 1))
    else:
        sys.exit(f"{spec_path}: filter type {f['type']} is not handled by this script")
    import json
    design = json.load(open(os.path.join(ddir, "design.json")))
    fi = design["inputs"][0]["format"]
    fo = design["outputs"][0]["format"]
    # formats serialize as {"signed":..,"word":..,"frac":..} or a string
    def parse(x):
        if isinstance(x, str):
            return fmt(x)
        return x["signed"], x["word"], x["frac"]
    si, wi, qi = parse(fi)
    so, wo, qo = parse(fo)
    hi_i, lo_i = 2 ** (wi - 1) - 1, -(2 ** (wi - 1))
    out_hi, out_lo = (2 ** (wo - 1) - 1) * 2.0 ** -qo, -(2 ** (wo - 1)) * 2.0 ** -qo
    w, H = sg.sosfreqz(sos, 1 << 14)
    w_peak = w[np.argmax(np.abs(H))]
    rng = np.random.default_rng(1)
    n = 1 << 14
    k = np.arange(n)
    stimuli = {
        "noise": rng.integers(lo_i, hi_i + 1, 1 << 16),
        "chirp": np.round(0.9 * hi_i * np.sin(np.pi * k * k / (2.0 * (n - 1)))).astype(int),
        "sine": np.round(0.9 * hi_i * np.cos(w_peak * k)).astype(int),
        "step": np.concatenate([np.zeros(8, int), np.full(4096, hi_i), np.full(4096, lo_i)]),
        "dc": np.full(n, int(np.floor(0.5 * hi_i + 0.5))),
    }
    passband = w[np.abs(H) >= 0.7 * np.abs(H).max()]
    sweep = passband[np.linspace(0, len(passband) - 1, 32).astype(int)]
    print(f"# {os.path.basename(spec_path)}: output {fo}, peak gain {np.abs(H).max():.4f} at {w_peak / np.pi:.4f} x Nyquist")
    print(f"{'stimulus':8} {'rms':>10} {'max':>10} {'rms(clip)':>10} {'max(clip)':>10} {'ref peak':>9} {'overflows':>9}")
    def run(t, codes):
        fin, fout = os.path.join(t, "in.csv"), os.path.join(t, "out.csv")
        with open(fin, "w") as fh:
            fh.write(design["inputs"][0]["name"] + "\n")
            fh.write("\n".join(str(int(c)) for c in codes) + "\n")
        r = subprocess.run([exe, "simulate", ddir, "--input", fin, "--output", fout, "--raw"],
                           capture_output=True, text=True, check=True)
        ev = int(re.search(r"overflow events: (\d+)", r.stderr).group(1))
        y = np.loadtxt(fout, skiprows=1) * 2.0 ** -qo
        ref = sg.sosfilt(sos, codes * 2.0 ** -qi)
        return y, ref, ev
    with tempfile.TemporaryDirectory() as t:
        worst = None
        for wk in sweep:
            codes = np.round(0.9 * hi_i * np.cos(wk * np.arange(4096))).astype(int)
            y, ref, ev = run(t, codes)
            rms = np.sqrt(np.mean((y - np.clip(ref, out_lo, out_hi)) ** 2))
            if worst is None or rms > worst[0]:
                worst = (rms, wk, codes)
        stimuli["sine_worst"] = worst[2]
        print(f"# worst pass-band sine at {worst[1] / np.pi:.4f} x Nyquist")
        for name, codes in stimuli.items():
            y, ref, ev = run(t, codes)
            e = y - ref
            ec = y - np.clip(ref, out_lo, out_hi)
            print(f"{name:8} {np.sqrt(np.mean(e**2)):10.3e} {np.abs(e).max():10.3e} {np.sqrt(np.mean(ec**2)):10.3e} {np.abs(ec).max():10.3e} {np.abs(ref).max():9.4f} {ev:9d}")
            if name == "dc":
                print(f"dc error (mean over the last 4096 samples, input {int(np.floor(0.5 * hi_i + 0.5))} codes): {np.mean(e[-4096:]):.3e}")

main()

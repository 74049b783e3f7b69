#!/usr/bin/env python3
"""Measures qforge against the references of make_cases.py (for the issue-11 notes):
float reference error as a fraction of the output peak (simulate --float), inspect's H2,
L1 and DC gain relative errors and pole distances. Usage:
    compare.py QFORGE_BINARY [case ...]
"""
import json, os, subprocess, sys, tempfile
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def read(path):
    return np.loadtxt(path, skiprows=1, ndmin=1)


def main():
    exe = sys.argv[1]
    names = sys.argv[2:] or sorted(f[:-9] for f in os.listdir(HERE) if f.endswith(".ref.json"))
    tmp = tempfile.mkdtemp()
    for name in names:
        ref = json.load(open(os.path.join(HERE, f"{name}.ref.json")))
        spec = os.path.join(HERE, f"{name}.toml")
        o = subprocess.run([exe, "inspect", spec, "--json"], capture_output=True, text=True)
        line = f"{name:20s}"
        if o.returncode != 0:
            line += f" inspect FAILED: {o.stderr.strip().splitlines()[0] if o.stderr.strip() else o.returncode}"
        else:
            j = json.loads(o.stdout)
            rel = lambda g, w: abs(g - w) / abs(w)
            line += (f" H2 {j['h2_norm'][0][0]:.6e} ({rel(j['h2_norm'][0][0], ref['h2_norm']):.1e})"
                     f" L1 {j['l1_norm'][0][0]:.6e} ({rel(j['l1_norm'][0][0], ref['l1_norm']):.1e})"
                     f" DC ({rel(j['dc_gain'][0][0], ref['dc_gain']):.1e})")
            want = [complex(*p) for p in ref["poles"]]
            got = [complex(*p) for p in j["poles"]]
            worst = 0.0
            if len(got) != len(want):
                line += f" [{len(got)} poles, reference {len(want)}]"
            for g in got:
                if not want:
                    break
                i = int(np.argmin([abs(g - w) for w in want]))
                worst = max(worst, abs(g - want[i]))
                want.pop(i)
            line += f" poles {worst:.1e} r={j['max_pole_radius']:.9f}"
        errs = []
        for stim in ["step", "noise"]:
            out = os.path.join(tmp, f"{name}.{stim}.csv")
            o = subprocess.run([exe, "simulate", spec, "--float", "--input",
                                os.path.join(HERE, f"{name}.{stim}.in.csv"), "--output", out],
                               capture_output=True, text=True)
            if o.returncode != 0:
                errs.append("FAIL")
                continue
            g, w = read(out), read(os.path.join(HERE, f"{name}.{stim}.out.csv"))
            errs.append(f"{np.max(np.abs(g - w)) / np.max(np.abs(w)):.1e}")
        line += " sim " + "/".join(errs)
        print(line, flush=True)


main()

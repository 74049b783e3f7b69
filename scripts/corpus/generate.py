#!/usr/bin/env python3
"""qforge numerical-truth corpus: filter specs the way users bring them, and references computed
independently of qforge in high precision.

Requirements: Python >= 3.11 (tomllib) with numpy, scipy and mpmath:

    python3 -m pip install numpy scipy mpmath

Commands (from the repository root):

    python3 scripts/corpus/generate.py [--jobs N]       # regenerate tests/data/corpus/ (deterministic)
    python3 scripts/corpus/generate.py --check [NAME..] # recompute a few filters, compare with the
                                                        # committed files (CI); exit 1 on a mismatch

What is written (tests/data/corpus/README.md describes the formats):

    specs/<name>.toml   the spec (SCHEMA.md v1; every float written with repr, so the double is exact)
    ref/<name>.json     its references: poles, DC gain, H2, L1 with bounds, the modal form in
                        double-double, the step response at 128 indices and 256 noise samples
    index.json          every filter with its class, and the versions that generated it

The references describe the filter the spec says (its exact float64 values), not the design
scipy intended: reference.py explains the two methods and the precision checks.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import multiprocessing
import sys
import time
import tomllib
from pathlib import Path

import mpmath as mp
import numpy as np
import scipy

sys.path.insert(0, str(Path(__file__).resolve().parent))
import recipes as rc  # noqa: E402
import reference as ref  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "tests" / "data" / "corpus"

# Precision ladder (decimal digits): a result is kept when its computation at two consecutive
# rungs agrees to AGREE relative (poles, residues, DC, H2, step, noise), i.e. far below the
# double-double (~32 digits) the modal data is stored in.
LADDER = [50, 100, 200, 400, 800]
AGREE = mp.mpf("1e-36")
# Method 2 (a realization without roots, matrix discretization) must agree with method 1 to this.
CHECK_AGREE = mp.mpf("1e-28")

# Filters recomputed by `--check` without names (fast ones, every class: discrete tf/zpk/sos,
# continuous zoh/tustin, an analytic L1 tail, MIMO, and one that is unstable as written).
CHECK_SAMPLE = [
    "f001_butter_o1_lp_d_sos",
    "f002_butter_o7_lp_d_tf",
    "f003_butter_o5_lp_zoh_zpk",
    "f013_butter_o2_bp_d_tf",
    "f023_butter_o2_bs_tus_zpk",
    "f054_cheby2_o1_lp_tus_tf",
    "m008_ss2_3in3out_d",
]


def seed_of(name: str) -> int:
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little")


def dd(x) -> str:
    """A value as two doubles `hi lo` with hi + lo = x to ~32 digits (hi = nearest double)."""
    hi = float(x)
    lo = float(x - hi)
    return f"{hi!r} {lo!r}"


def cdd(z) -> str:
    return f"{dd(z.real)} {dd(z.imag)}"


class Ref:
    """One spec's references, with how they were checked."""

    def __init__(self, spec: dict, seed: int):
        t0 = time.process_time()
        self.spec = spec
        self.seed = seed
        prev = None
        for lo, hi in zip(LADDER, LADDER[1:]):
            with mp.workdps(lo):
                r1 = prev if prev is not None else ref.compute(spec, seed)
            with mp.workdps(hi):
                r2 = ref.compute(spec, seed)
            dis = ref.disagreement(r1, r2)
            if dis <= AGREE:
                break
            prev = r2
        else:
            raise ref.RefError(f"digits not stable up to {LADDER[-1]} digits ({mp.nstr(dis, 3)})")
        self.r, self.dps, self.dis = r2, (lo, hi), dis
        if not self.r["stable"]:
            # unstable as written: poles only (qforge must refuse it)
            self.check, self.check_dps, self.l1 = {"freq": 0, "step": 0, "points": 0}, None, None
            self.cpu = time.process_time() - t0
            return
        # method 2, at the kept precision (raised if its own realization needs more digits)
        for p in [hi] + [x for x in LADDER if x > hi]:
            with mp.workdps(p):
                chk = ref.cross_check(ref.System(spec), self.r["modal"])
            if chk["freq"] <= CHECK_AGREE and chk["step"] <= CHECK_AGREE:
                break
        else:
            raise ref.RefError(
                f"methods disagree: H {mp.nstr(chk['freq'], 3)}, step {mp.nstr(chk['step'], 3)}"
            )
        self.check, self.check_dps = chk, p
        with mp.workdps(hi):
            self.l1 = ref.l1_norms(self.r["modal"]) if self.r["stable"] else None
        self.cpu = time.process_time() - t0

    def worst_output(self) -> list[float]:
        """Per output, the worst-case |y| for inputs in range: sum_j L1_oj |u_j|max (upper bounds)."""
        sysm = ref.System(self.spec)
        umin = [2.0 ** (w - 1 - f) for (w, f) in sysm.formats]  # |most negative value|
        return [
            sum(self.l1[(o, j)][1] * umin[j] for j in range(sysm.m)) for o in range(sysm.p)
        ]


def fnum(x) -> float:
    return float(x)


def ref_doc(name: str, meta: dict, spec: dict, rr: Ref, budget: float, note: str) -> str:
    r = rr.r
    m = r.get("modal")
    sysm = ref.System(spec)
    doc = {
        "name": name,
        "spec": f"specs/{name}.toml",
        **meta,
        "inputs": [{"name": p["name"], "format": p["format"]} for p in spec["input"]],
        "outputs": [p["name"] for p in spec["output"]],
        "budget_rms": budget,
        "budget_note": note,
        "stable": r["stable"],
        "digits": {
            "dps": list(rr.dps),
            "disagreement": float(rr.dis),
            "check_dps": rr.check_dps,
            "check_freq": float(rr.check["freq"]),
            "check_step": float(rr.check["step"]),
            "check_points": rr.check["points"],
        },
        "poles": [[fnum(p.real), fnum(p.imag)] for p in r["poles"]],
        "radius_margin": fnum(r["radius_margin"]),
    }
    if r["stable"]:
        doc["cancelled_at_origin"] = m.cancelled
        doc["dc_gain"] = [[fnum(x) for x in row] for row in r["dc_gain"]]
        doc["h2_norm"] = [[fnum(x) for x in row] for row in r["h2_norm"]]
        doc["l1_norm"] = [[rr.l1[(o, j)][3] for j in range(sysm.m)] for o in range(sysm.p)]
        doc["l1_bounds"] = [
            [[rr.l1[(o, j)][0], rr.l1[(o, j)][1]] for j in range(sysm.m)] for o in range(sysm.p)
        ]
        doc["l1_samples"] = max(v[2] for v in rr.l1.values())
        # how the tail was closed: "sum" (bound below 1e-13), "analytic" (a dominant mode), or
        # "bound" (the interval keeps the tail bound)
        doc["l1_tail"] = sorted({v[4] for v in rr.l1.values()})
        # per output: sum_j sum_i |c_oi||b_ij| |u_j|max / (1 - |p_i|), the scale of the modal
        # states; a double-double simulation of the modal form errs by ~1e-31 of it
        umin = [2.0 ** (w - 1 - f) for (w, f) in sysm.formats]
        doc["modal_abs_gain"] = [
            fnum(mp.fsum(abs(c[o] * b[j]) * umin[j] / (1 - abs(p)) for p, b, c in m.modes for j in range(sysm.m)))
            for o in range(sysm.p)
        ]
        half = [(p, b, c) for p, b, c in m.modes if p.imag >= 0]
        doc["modal"] = {
            "d": " ".join(dd(x) for row in m.d for x in row),
            "modes": [
                " ".join([cdd(p)] + [cdd(x) for x in b] + [cdd(x) for x in c]) for p, b, c in half
            ],
        }
        codes = [(1 << (w - 1)) - 1 for (w, _) in sysm.formats]
        doc["step"] = {
            "codes": codes,
            "index": ref.step_indices_log(),
            "y": [[fnum(v) for v in y] for y in r["step"]],
        }
        doc["noise"] = {
            "seed": rr.seed,
            "samples": ref.N_NOISE_STORED,
            "y": [[fnum(v) for v in y] for y in r["noise"]],
        }
    return "{\n" + ",\n".join(
        f"{json.dumps(k)}: {json.dumps(v, separators=(',', ':'))}" for k, v in doc.items()
    ) + "\n}\n"


def budget_for(rr: Ref, r: dict):
    worst = min(rr.worst_output())
    b, rng, lsb = rc.budget_of(worst, r["out_word"], r["lsbs"])
    note = (
        f"{r['lsbs']} LSB of a {r['out_word']}-bit output spanning +-{rng!r} "
        f"(worst-case output {worst:.6g} = L1 x largest input)"
    )
    return b, note


def siso_job(r: dict) -> list[tuple]:
    """All forms of one design: (name, spec text, ref json, index entry)."""
    forms = rc.siso_forms(r)
    tomls = {f: rc.siso_filter_toml(r, f) for f in forms}
    inputs = [("x", r["input_format"])]
    outputs = ["y"]

    def text(form, budget):
        ft, call = tomls[form]
        band = f"{r['fc']!r} Hz" if "edges" not in r else f"{r['edges'][0]!r}-{r['edges'][1]!r} Hz"
        comments = [
            "qforge numerical-truth corpus (scripts/corpus/generate.py; do not edit by hand)",
            f"design: {call}",
            f"fs/fc = {r['fs_over_fc']:.6g}; band {band}",
        ]
        desc = f"{r['family']} {r['band']} order {r['poles']} as {form}, fs/fc {r['fs_over_fc']:.4g}"
        return rc.spec_text(rc.siso_name(r, form), desc, comments, r["fs"], inputs, outputs, ft, budget)

    # the budget comes from the zpk form's reference (all forms share it: same cost comparison)
    spec0 = tomllib.loads(text("zpk", 1.0))
    r0 = Ref(spec0, seed_of(rc.siso_name(r, "zpk")))
    if not r0.r["stable"]:
        raise ref.RefError(f"{r['id']}: the zpk form is unstable")
    budget, note = budget_for(r0, r)
    out = []
    for form in forms:
        name = rc.siso_name(r, form)
        t = text(form, budget)
        spec = tomllib.loads(t)
        rr = r0 if form == "zpk" else Ref(spec, seed_of(name))
        meta = {
            "design": r["id"],
            "family": r["family"],
            "band": r["band"],
            "order": r["poles"],
            "form": form,
            "time": {"d": "discrete", "zoh": "zoh", "tus": "tustin"}[r["time"]],
            "fs_over_fc": r["fs_over_fc"],
            "mimo": False,
        }
        out.append((name, t, ref_doc(name, meta, spec, rr, budget, note), meta | {"name": name, "stable": rr.r["stable"], "budget_rms": budget}))
        print(f"  {name}: {rr.cpu:.1f} s CPU, {rr.dps[1]} digits", flush=True)
    return out


def mimo_job(r: dict) -> list[tuple]:
    name = rc.mimo_name(r)
    inputs = [(f"u{j}", f) for j, f in enumerate(r["formats"])]
    outputs = [f"y{o}" for o in range(r["p"])]
    comments = [
        "qforge numerical-truth corpus (scripts/corpus/generate.py; do not edit by hand)",
        f"random badly scaled state space: {r['n']} states (scales 1e-3..1e3), {r['m']} inputs, {r['p']} outputs",
    ]
    desc = f"random MIMO state space, {r['n']} states, states scaled over decades"

    def text(ft, budget):
        return rc.spec_text(name, desc, comments, r["fs"], inputs, outputs, ft, budget)

    # first pass: scale C so that each output's worst case is the drawn gain
    rr0 = Ref(tomllib.loads(text(rc.mimo_filter_toml(r), 1.0)), seed_of(name))
    worst0 = rr0.worst_output()
    # 3 significant digits: the spec must not depend on the last bits of a float L1 sum
    c_scale = [float(f"{g / w:.3g}") for g, w in zip(r["out_gain"], worst0)]
    ft = rc.mimo_filter_toml(r, c_scale)
    spec = tomllib.loads(text(ft, 1.0))
    rr = Ref(spec, seed_of(name))
    budget, note = budget_for(rr, r)
    t = text(ft, budget)
    assert tomllib.loads(t)["filter"] == spec["filter"]
    spec = tomllib.loads(t)
    meta = {
        "design": r["id"],
        "family": "mimo",
        "band": "mimo",
        "order": r["n"],
        "form": "ss",
        "time": {"d": "discrete", "zoh": "zoh", "tus": "tustin"}[r["time"]],
        "fs_over_fc": None,
        "mimo": True,
    }
    return [(name, t, ref_doc(name, meta, spec, rr, budget, note), meta | {"name": name, "stable": rr.r["stable"], "budget_rms": budget})]


def run_job(job):
    kind, r = job
    t0 = time.process_time()
    try:
        res = siso_job(r) if kind == "siso" else mimo_job(r)
    except ref.RefError as e:
        raise RuntimeError(f"{r['id']}: {e}") from e
    return r["id"], res, time.process_time() - t0


def all_jobs():
    siso, mimo = rc.recipes()
    return [("siso", r) for r in siso] + [("mimo", r) for r in mimo]


def versions() -> dict:
    return {
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "mpmath": mp.__version__,
    }


def generate(jobs: int, only: list[str] | None, out: Path):
    todo = all_jobs()
    if only:
        todo = [j for j in todo if j[1]["id"] in only]
    (out / "specs").mkdir(parents=True, exist_ok=True)
    (out / "ref").mkdir(parents=True, exist_ok=True)
    entries = {}
    t0 = time.time()
    with multiprocessing.Pool(jobs) as pool:
        for k, (rid, res, cpu) in enumerate(pool.imap(run_job, todo)):
            for name, text, js, entry in res:
                (out / "specs" / f"{name}.toml").write_text(text)
                (out / "ref" / f"{name}.json").write_text(js)
                entries[name] = entry
            print(f"[{k + 1}/{len(todo)}] {rid}: {len(res)} specs, {cpu:.1f} s CPU", flush=True)
    index_path = out / "index.json"
    if only and index_path.exists():
        old = json.loads(index_path.read_text())
        for e in old["filters"]:
            entries.setdefault(e["name"], e)
    index = {
        "generator": "scripts/corpus/generate.py",
        "seed": rc.SEED,
        "versions": versions(),
        "filters": [entries[k] for k in sorted(entries)],
    }
    index_path.write_text(
        "{\n"
        + f'"generator": {json.dumps(index["generator"])},\n"seed": {index["seed"]},\n'
        + f'"versions": {json.dumps(index["versions"])},\n"filters": [\n'
        + ",\n".join(json.dumps(e, separators=(",", ":")) for e in index["filters"])
        + "\n]\n}\n"
    )
    print(f"{len(entries)} specs in {out} ({time.time() - t0:.0f} s wall)")


# ------------------------------------------------------------------------------------------
# --check: recompute and compare
# ------------------------------------------------------------------------------------------


def numbers(v):
    """Flatten a JSON value into numbers (strings of numbers included) and other leaves."""
    if isinstance(v, dict):
        for k in sorted(v):
            for p, x in numbers(v[k]):
                yield (f"{k}.{p}" if p else k), x
    elif isinstance(v, list):
        for i, x in enumerate(v):
            for p, y in numbers(x):
                yield (f"{i}.{p}" if p else str(i)), y
    elif isinstance(v, str):
        parts = v.split()
        try:
            fl = [float(x) for x in parts]
            for i, x in enumerate(fl):
                yield f"#{i}", x
        except ValueError:
            yield "", v
    else:
        yield "", v


def compare(name: str, committed: dict, fresh: dict) -> list[str]:
    skip = set()
    a = {k: v for k, v in committed.items() if k not in skip}
    b = {k: v for k, v in fresh.items() if k not in skip}
    if sorted(a) != sorted(b):
        return [f"{name}: keys differ: {sorted(set(a) ^ set(b))}"]
    errs = []
    for key in sorted(a):
        la, lb = list(numbers(a[key])), list(numbers(b[key]))
        if len(la) != len(lb):
            errs.append(f"{name}: {key}: {len(la)} vs {len(lb)} values")
            continue
        tol = 1e-10 if key.startswith("l1_") or key == "digits" else 1e-13
        for (pa, xa), (_, xb) in zip(la, lb):
            if isinstance(xa, (int, float)) and isinstance(xb, (int, float)) and not isinstance(xa, bool):
                if key == "digits":
                    continue  # how far the checks went is informative, not data
                if abs(xa - xb) > tol * max(abs(xa), abs(xb)) and abs(xa - xb) > 1e-300:
                    errs.append(f"{name}: {key}.{pa}: committed {xa!r}, regenerated {xb!r}")
            elif xa != xb:
                errs.append(f"{name}: {key}.{pa}: committed {xa!r}, regenerated {xb!r}")
        if len(errs) > 20:
            break
    return errs


NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def spec_text_differs(name: str, committed: str, regenerated) -> list[str]:
    """The spec text against the recipe's: the same text with every number masked, and the
    numbers within 1e-14 relative (about 45 ulps). The same numpy and scipy still differ in
    the last bits between machines: OpenBLAS picks its kernels by CPU (DYNAMIC_ARCH), and
    the MIMO recipes' matrix products round differently on an AMD EPYC than where the data
    was generated (m008: one entry of A 3 ulps apart)."""
    if regenerated is None:
        return [f"{name}: the recipe does not generate specs/{name}.toml"]
    if NUMBER.sub("#", committed) != NUMBER.sub("#", regenerated):
        return [f"{name}: specs/{name}.toml differs from what the recipe generates (text)"]
    errs = []
    for a, b in zip(NUMBER.findall(committed), NUMBER.findall(regenerated)):
        xa, xb = float(a), float(b)
        if abs(xa - xb) > 1e-14 * max(abs(xa), abs(xb)):
            errs.append(f"{name}: specs/{name}.toml: committed {a}, the recipe gives {b}")
    return errs


def check(names: list[str], out: Path) -> int:
    index = json.loads((out / "index.json").read_text())
    same_versions = index["versions"].get("scipy") == scipy.__version__ and index["versions"].get(
        "numpy"
    ) == np.__version__
    known = {e["name"]: e for e in index["filters"]}
    jobs = {j[1]["id"]: j for j in all_jobs()}
    errs = []
    t0 = time.process_time()
    for name in names:
        if name not in known:
            errs.append(f"{name}: not in {out / 'index.json'}")
            continue
        kind, r = jobs[known[name]["design"]]
        # 1. the references, recomputed from the committed spec file
        text = (out / "specs" / f"{name}.toml").read_text()
        spec = tomllib.loads(text)
        committed = json.loads((out / "ref" / f"{name}.json").read_text())
        rr = Ref(spec, committed.get("noise", {}).get("seed", seed_of(name)))
        meta = {k: committed[k] for k in ("design", "family", "band", "order", "form", "time", "fs_over_fc", "mimo")}
        fresh = json.loads(
            ref_doc(name, meta, spec, rr, committed["budget_rms"], committed["budget_note"])
        )
        e = compare(name, committed, fresh)
        # 2. the spec file itself, regenerated from the recipe (scipy's designs may differ in the
        # last bit between scipy versions: compared only with the versions that generated it)
        if same_versions:
            res = siso_job(r) if kind == "siso" else mimo_job(r)
            regen = {n: t for n, t, _, _ in res}
            e += spec_text_differs(name, text, regen.get(name))
        print(f"{name}: {'ok' if not e else 'MISMATCH'}", flush=True)
        errs += e
    print(f"checked {len(names)} filters in {time.process_time() - t0:.1f} s CPU"
          + ("" if same_versions else f" (spec text not compared: generated with {index['versions']}, running {versions()})"))
    for e in errs:
        print("error:", e, file=sys.stderr)
    return 1 if errs else 0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--only", nargs="*", help="regenerate only these design ids (f001, m003, ...)")
    ap.add_argument("--check", nargs="*", metavar="NAME", help="recompute these filters (default: a fixed sample) and compare with the committed data")
    ap.add_argument("--list", action="store_true", help="print the designs and exit")
    ap.add_argument("--out", type=Path, default=OUT, help=f"output folder (default {OUT.relative_to(ROOT)})")
    a = ap.parse_args()
    if a.list:
        for kind, r in all_jobs():
            names = [rc.siso_name(r, f) for f in rc.siso_forms(r)] if kind == "siso" else [rc.mimo_name(r)]
            print(r["id"], " ".join(names))
        return 0
    if a.check is not None:
        return check(a.check or CHECK_SAMPLE, a.out)
    generate(a.jobs, a.only, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The corpus' filters, designed the way users bring them: scipy.signal designs written as tf,
zpk and sos spec files (SCHEMA.md v1), and badly scaled MIMO state spaces.

Deterministic: one seeded numpy Generator draws every parameter, in a fixed order.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import scipy.signal as sg

SEED = 20261218

FAMILIES = ["butter", "cheby1", "cheby2", "ellip", "bessel"]
BANDS = ["lowpass", "highpass", "bandpass", "bandstop"]
BAND_SHORT = {"lowpass": "lp", "highpass": "hp", "bandpass": "bp", "bandstop": "bs"}
TIMES = ["d", "zoh", "tus"]  # discrete; continuous + zoh; continuous + tustin
DRAWS = 2  # designs per (family, band, time)
SAMPLE_RATES = [1e4, 48e3, 1e5, 2e5, 5e5, 1e6, 1e7]
INPUT_FORMATS = ["s16.15", "s16.15", "s16.15", "s16.15", "s12.11", "s14.13", "s18.17", "s24.23"]
OUTPUT_WORDS = [16, 18, 20, 24]
BUDGET_LSBS = [1, 2, 4]
MIMO_PER_TIME = 8


def _strata(rng, n, lo, hi, log=True):
    """n values stratified over [lo, hi] (log-uniform), shuffled."""
    u = (np.arange(n) + rng.random(n)) / n
    v = np.exp(np.log(lo) + u * (np.log(hi) - np.log(lo))) if log else lo + u * (hi - lo)
    rng.shuffle(v)
    return [float(x) for x in v]


def recipes():
    """Every SISO design and every MIMO state space, as parameter dicts, in corpus order."""
    rng = np.random.default_rng(SEED)
    combos = [(f, b, t) for f in FAMILIES for b in BANDS for t in TIMES for _ in range(DRAWS)]
    lphp = [c for c in combos if c[1] in ("lowpass", "highpass")]
    bpbs = [c for c in combos if c[1] in ("bandpass", "bandstop")]
    orders_lphp = [1 + (i % 12) for i in range(len(lphp))]
    rng.shuffle(orders_lphp)
    orders_bpbs = [1 + (i % 6) for i in range(len(bpbs))]
    rng.shuffle(orders_bpbs)
    ratio_lphp = _strata(rng, len(lphp), 4.0, 1e6)
    ratio_bpbs = _strata(rng, len(bpbs), 6.0, 1e6)
    it = {"lphp": 0, "bpbs": 0}
    out = []
    for i, (family, band, time) in enumerate(combos):
        key = "lphp" if band in ("lowpass", "highpass") else "bpbs"
        k = it[key]
        it[key] += 1
        n = (orders_lphp if key == "lphp" else orders_bpbs)[k]
        ratio = (ratio_lphp if key == "lphp" else ratio_bpbs)[k]
        fs = float(rng.choice(SAMPLE_RATES))
        fc = fs / ratio
        r = {
            "id": f"f{i + 1:03d}",
            "family": family,
            "band": band,
            "time": time,
            "N": int(n),
            "poles": int(n if key == "lphp" else 2 * n),
            "fs": fs,
            "fc": fc,
            "fs_over_fc": ratio,
            "input_format": str(rng.choice(INPUT_FORMATS)),
            "out_word": int(rng.choice(OUTPUT_WORDS)),
            "lsbs": int(rng.choice(BUDGET_LSBS)),
            "rp": float(rng.choice([0.1, 0.5, 1.0, 3.0] if family == "cheby1" else [0.1, 0.5, 1.0])),
            "rs": float(rng.choice([40.0, 60.0, 80.0])),
            "bw": float(rng.uniform(0.05, 0.5)),
            "prewarp": bool(rng.random() < 0.5),
        }
        if key == "bpbs":
            bw = r["bw"] * fc
            f1 = math.sqrt(fc * fc + bw * bw / 4) - bw / 2
            r["edges"] = [f1, f1 + bw]
        out.append(r)
    out += issue_recipes()
    mimo = []
    for t_i, time in enumerate(TIMES):
        for j in range(MIMO_PER_TIME):
            mimo.append(mimo_recipe(rng, len(mimo) + 1, time))
    return out, mimo


def issue_recipes():
    """The cases issue 11 reports, designed as a user would: a continuous 4th-order Bessel
    low-pass (poles ~1e5 rad/s, gain ~1e20) with ZOH at 200 kHz; an 8th-order elliptic low-pass
    with its edge at 0.01 fs and a 5th-order one at 0.001 fs (poles near 1); a 10 Hz notch and
    a 10 Hz resonator at 1 MSPS (poles ~6e-5 from z = 1)."""
    base = {"input_format": "s16.15", "out_word": 20, "lsbs": 2, "rp": 0.5, "rs": 60.0,
            "bw": 0.0, "prewarp": False}
    return [
        {**base, "id": "i001", "family": "bessel", "band": "lowpass", "time": "zoh", "N": 4,
         "poles": 4, "fs": 200e3, "fc": 16e3, "fs_over_fc": 12.5},
        {**base, "id": "i002", "family": "ellip", "band": "lowpass", "time": "d", "N": 8,
         "poles": 8, "fs": 100e3, "fc": 1e3, "fs_over_fc": 100.0},
        {**base, "id": "i003", "family": "ellip", "band": "lowpass", "time": "d", "N": 5,
         "poles": 5, "fs": 1e6, "fc": 1e3, "fs_over_fc": 1000.0},
        {**base, "id": "i004", "family": "notch", "band": "bandstop", "time": "d", "N": 2,
         "poles": 2, "fs": 1e6, "fc": 10.0, "fs_over_fc": 1e5, "q": 30.0},
        {**base, "id": "i005", "family": "peak", "band": "bandpass", "time": "d", "N": 2,
         "poles": 2, "fs": 1e6, "fc": 10.0, "fs_over_fc": 1e5, "q": 30.0},
    ]


def siso_name(r, form):
    return f"{r['id']}_{r['family']}_o{r['poles']}_{BAND_SHORT[r['band']]}_{r['time']}_{form}"


def siso_forms(r):
    return ["tf", "zpk", "sos"] if r["time"] == "d" else ["tf", "zpk"]


def _design(r, output):
    family, n = r["family"], r["N"]
    if family in ("notch", "peak"):
        f = sg.iirnotch if family == "notch" else sg.iirpeak
        b, a = f(r["fc"], r["q"], fs=r["fs"])
        return {"ba": (b, a), "zpk": sg.tf2zpk(b, a), "sos": sg.tf2sos(b, a)}[output]
    analog = r["time"] != "d"
    wn = r["edges"] if "edges" in r else r["fc"]
    if analog:
        wn = [2 * math.pi * w for w in wn] if isinstance(wn, list) else 2 * math.pi * wn
        kw = {"btype": r["band"], "analog": True, "output": output}
    else:
        kw = {"btype": r["band"], "analog": False, "output": output, "fs": r["fs"]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy's BadCoefficients: we want what users get
        if family == "butter":
            return sg.butter(n, wn, **kw)
        if family == "cheby1":
            return sg.cheby1(n, r["rp"], wn, **kw)
        if family == "cheby2":
            return sg.cheby2(n, r["rs"], wn, **kw)
        if family == "ellip":
            return sg.ellip(n, r["rp"], r["rs"], wn, **kw)
        if family == "bessel":
            return sg.bessel(n, wn, norm="phase", **kw)
    raise ValueError(family)


def design_call(r, output):
    """The scipy call, for the spec's header comment."""
    if r["family"] in ("notch", "peak"):
        conv = {"ba": "", "zpk": ", then scipy.signal.tf2zpk(b, a)", "sos": ", then scipy.signal.tf2sos(b, a)"}
        return f"b, a = scipy.signal.iir{r['family']}({r['fc']!r}, {r['q']!r}, fs={r['fs']!r}){conv[output]}"
    wn = r["edges"] if "edges" in r else r["fc"]
    args = {"butter": "", "cheby1": f"{r['rp']}, ", "cheby2": f"{r['rs']}, ",
            "ellip": f"{r['rp']}, {r['rs']}, ", "bessel": ""}[r["family"]]
    if r["time"] == "d":
        w = f"{wn}" if not isinstance(wn, list) else f"[{wn[0]!r}, {wn[1]!r}]"
        return f"scipy.signal.{r['family']}({r['N']}, {args}{w}, btype='{r['band']}', fs={r['fs']!r}, output='{output}')"
    w = f"2*pi*{wn!r}" if not isinstance(wn, list) else f"2*pi*[{wn[0]!r}, {wn[1]!r}]"
    extra = ", norm='phase'" if r["family"] == "bessel" else ""
    return f"scipy.signal.{r['family']}({r['N']}, {args}{w}, btype='{r['band']}', analog=True{extra}, output='{output}')"


def conj_pairs(roots, what):
    """Roots as [re, im] with every complex root beside its exact conjugate (cplxpair): scipy's
    pairs may differ in the last bit, and a spec's complex roots must pair exactly for the
    filter to be real."""
    roots = [complex(x) for x in roots]
    real = [x.real for x in roots if x.imag == 0]
    pos = [x for x in roots if x.imag > 0]
    neg = [x for x in roots if x.imag < 0]
    if len(pos) != len(neg):
        raise ValueError(f"{what}: unpaired complex roots")
    out = []
    for x in sorted(real):
        out.append([x, 0.0])
    for x in sorted(pos, key=lambda c: (c.real, c.imag)):
        j = min(range(len(neg)), key=lambda k: abs(neg[k] - x.conjugate()))
        y = neg.pop(j)
        if abs(y - x.conjugate()) > 1e-12 * abs(x):
            raise ValueError(f"{what}: {x} has no conjugate")
        out.append([x.real, x.imag])
        out.append([x.real, -x.imag])
    return out


def fl(x):
    return repr(float(x))


def arr(v):
    return "[" + ", ".join(fl(x) for x in v) + "]"


def mat(m):
    return "[" + ", ".join(arr(r) for r in m) + "]"


def siso_filter_toml(r, form):
    """The [filter] table of one form, and the scipy call it came from."""
    lines = []
    if r["time"] == "d":
        time = ['time = "discrete"']
    else:
        time = ['time = "continuous"', f'discretization = "{"zoh" if r["time"] == "zoh" else "tustin"}"']
        if r["time"] == "tus" and r["prewarp"]:
            f0 = r["fc"] if "edges" not in r else math.sqrt(r["edges"][0] * r["edges"][1])
            time.append(f"prewarp_hz = {fl(f0)}")
    if form == "tf":
        b, a = _design(r, "ba")
        lines += ['type = "transfer_function"'] + time
        lines += [f"num = {arr(b)}", f"den = {arr(a)}"]
    elif form == "zpk":
        z, p, k = _design(r, "zpk")
        zz = conj_pairs(z, "zeros")
        pp = conj_pairs(p, "poles")
        lines += ['type = "zpk"'] + time
        lines += [f"zeros = {mat(zz)}", f"poles = {mat(pp)}", f"gain = {fl(k)}"]
    else:
        sos = _design(r, "sos")
        lines += ['type = "sos"'] + time
        lines += [f"sections = {mat(sos)}"]
    return "\n".join(lines), design_call(r, {"tf": "ba", "zpk": "zpk", "sos": "sos"}[form])


def spec_text(name, description, comments, fs, inputs, outputs, filter_toml, budget):
    head = "\n".join(f"# {c}" for c in comments)
    ins = "\n".join(f'[[input]]\nname = "{n}"\nformat = "{f}"\n' for n, f in inputs)
    outs = "\n".join(f'[[output]]\nname = "{n}"\n' for n in outputs)
    return (
        f"{head}\nversion = 1\nname = \"{name}\"\ndescription = \"{description}\"\n"
        f"sample_rate_hz = {fl(fs)}\n\n{ins}\n{outs}\n[filter]\n{filter_toml}\n\n"
        f"[budget]\noutput_error_rms = {fl(budget)}\n"
    )


def budget_of(worst_out, out_word, lsbs):
    """k LSB of a W-bit output whose range is the power of two above the worst-case output."""
    rng = 2.0 ** math.ceil(math.log2(worst_out))
    lsb = rng / 2.0 ** (out_word - 1)
    return lsbs * lsb, rng, lsb


# ------------------------------------------------------------------------------------------
# MIMO state spaces
# ------------------------------------------------------------------------------------------


def mimo_recipe(rng, idx, time):
    n = int(rng.integers(2, 11))
    m_in = int(rng.integers(1, 4))
    p_out = int(rng.integers(1, 4))
    fs = float(rng.choice(SAMPLE_RATES))
    lam = []
    while len(lam) < n:
        f = 10 ** rng.uniform(math.log10(fs * 1e-5), math.log10(fs * 0.15))
        w = 2 * math.pi * f
        if n - len(lam) >= 2 and rng.random() < 0.6:
            zeta = 10 ** rng.uniform(-2, -0.05)
            pole = complex(-zeta * w, w * math.sqrt(1 - zeta * zeta))
            if all(abs(pole - q) > 0.05 * abs(pole) for q in lam):
                lam += [pole, pole.conjugate()]
        else:
            if all(abs(-w - q) > 0.05 * w for q in lam):
                lam.append(complex(-w, 0.0))
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    v = q @ (np.eye(n) + 0.4 * rng.standard_normal((n, n)) / math.sqrt(n))
    scales = 10 ** rng.uniform(-3, 3, n)
    b0 = rng.standard_normal((n, m_in))
    c0 = rng.standard_normal((p_out, n))
    d0 = 0.3 * rng.standard_normal((p_out, m_in)) if rng.random() < 0.5 else np.zeros((p_out, m_in))
    out_gain = [float(x) for x in 10 ** rng.uniform(-0.3, 0.9, p_out)]
    formats = [str(rng.choice(INPUT_FORMATS)) for _ in range(m_in)]
    prewarp = bool(rng.random() < 0.5)
    return {
        "id": f"m{idx:03d}",
        "time": time,
        "n": n,
        "m": m_in,
        "p": p_out,
        "fs": fs,
        "lam": lam,
        "v": v,
        "scales": scales,
        "b0": b0,
        "c0": c0,
        "d0": d0,
        "out_gain": out_gain,
        "formats": formats,
        "prewarp": prewarp,
        "out_word": int(rng.choice(OUTPUT_WORDS)),
        "lsbs": int(rng.choice(BUDGET_LSBS)),
    }


def mimo_name(r):
    return f"{r['id']}_ss{r['n']}_{r['m']}in{r['p']}out_{r['time']}"


def _mimo_blocks(r):
    """Real block-diagonal modal matrix (continuous or discrete poles) and per-mode gains."""
    t = 1.0 / r["fs"]
    n = r["n"]
    lam = r["lam"]
    poles = lam if r["time"] != "d" else [complex(np.exp(x * t)) for x in lam]
    a = np.zeros((n, n))
    g = np.zeros(n)
    i = 0
    while i < n:
        p = poles[i]
        # mode weight so each mode's DC contribution is O(1)
        wgt = abs(lam[i]) if r["time"] != "d" else (1 - abs(p))
        if p.imag != 0:
            a[i, i], a[i, i + 1], a[i + 1, i], a[i + 1, i + 1] = p.real, p.imag, -p.imag, p.real
            g[i] = g[i + 1] = wgt
            i += 2
        else:
            a[i, i] = p.real
            g[i] = wgt
            i += 1
    return a, g, poles


def mimo_matrices(r, c_scale=None):
    """A, B, C, D of the badly scaled system: A = S V L V^-1 S^-1, B = S V B0, C = C0 V^-1 S^-1."""
    a_l, g, _ = _mimo_blocks(r)
    s = np.diag(r["scales"])
    sv = s @ r["v"]
    svi = np.linalg.inv(sv)
    a = sv @ a_l @ svi
    b = sv @ (r["b0"] * g[:, None])
    c0 = r["c0"] if c_scale is None else r["c0"] * np.asarray(c_scale)[:, None]
    c = c0 @ svi
    d = r["d0"] if c_scale is None else r["d0"] * np.asarray(c_scale)[:, None]
    return a, b, c, d


def mimo_filter_toml(r, c_scale=None):
    a, b, c, d = mimo_matrices(r, c_scale)
    lines = ['type = "state_space"']
    if r["time"] == "d":
        lines.append('time = "discrete"')
    else:
        lines.append('time = "continuous"')
        lines.append(f'discretization = "{"zoh" if r["time"] == "zoh" else "tustin"}"')
        if r["time"] == "tus" and r["prewarp"]:
            f0 = float(np.median([abs(x) for x in r["lam"]])) / (2 * math.pi)
            f0 = min(f0, 0.4 * r["fs"])
            lines.append(f"prewarp_hz = {fl(f0)}")
    lines += [f"a = {mat(a)}", f"b = {mat(b)}", f"c = {mat(c)}", f"d = {mat(d)}"]
    return "\n".join(lines)

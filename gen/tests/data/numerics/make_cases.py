#!/usr/bin/env python3
"""Independent references for the numerics cases of issue 11 (qforge).

Writes, for every case below, `<case>.toml` (the spec as a user would write it from scipy's
output), `<case>.ref.json` (poles, DC gain, H2 and L1 norms) and `<case>.<stim>.in.csv` /
`<case>.<stim>.out.csv` (float reference outputs). Everything is computed with mpmath at
60 significant digits from the exact double-precision numbers written in the spec, by methods
qforge does not use: partial fractions of the exact rational function (mpmath polyroots with
extra precision), the exact ZOH of each continuous mode (exp(p T), (exp(p T) - 1)/p), the exact
bilinear map of every root, the direct difference equation in high precision (as a
cross-check of the modal form), and closed-form sums for the norms with a rigorous tail bound.

Run from anywhere: `python3 gen/tests/data/numerics/make_cases.py` (scipy, numpy, mpmath).
"""
import json
import os

import mpmath as mp
import numpy as np
from scipy import signal

mp.mp.dps = 60
HERE = os.path.dirname(os.path.abspath(__file__))
N_STIM = 3000


def fnum(x):
    return repr(float(x))


def toml_list(v):
    return "[" + ", ".join(fnum(x) for x in v) + "]"


def toml_roots(v):
    return "[" + ", ".join(f"[{fnum(np.real(x))}, {fnum(np.imag(x))}]" for x in v) + "]"


# ------------------------------------------------------------------ exact systems in mpmath
class Modal:
    """H(z) = D + sum_i R_i / (z - p_i), distinct poles (conjugates listed both)."""

    def __init__(self, d, poles, res):
        self.d, self.p, self.r = mp.re(mp.mpc(d)), list(poles), list(res)

    def simulate(self, u):
        s = [mp.mpc(0)] * len(self.p)
        y = []
        for uk in u:
            uk = mp.mpf(uk)
            y.append(self.d * uk + mp.re(mp.fsum(r * x for r, x in zip(self.r, s))))
            s = [p * x + uk for p, x in zip(self.p, s)]
        return y

    def dc(self):
        return self.d + mp.re(mp.fsum(r / (1 - p) for r, p in zip(self.r, self.p)))

    def h2(self):
        acc = self.d ** 2
        for ri, pi in zip(self.r, self.p):
            for rj, pj in zip(self.r, self.p):
                acc += mp.re(ri * mp.conj(rj) / (1 - pi * mp.conj(pj)))
        return mp.sqrt(acc)

    def l1(self):
        """sum |h[k]|, h[0] = D, h[k] = Re sum R_i p_i^(k-1): closed form per sample in
        80-bit long double (mode constants from mpmath), chunked, until the rigorous tail
        bound sum_i |R_i| rho_i^(N-1) / (1 - rho_i) is below 1e-14 of the sum."""
        rho = [abs(p) for p in self.p]
        ld = lambda z: np.longdouble(str(mp.re(z))) + 1j * np.longdouble(str(mp.im(z)))
        pl = [ld(p) for p in self.p]
        head = abs(float(self.d))
        k0, chunk = 1, 1 << 18
        while True:
            # h[k0 + j] = Re sum_i R_i p_i^(k0 - 1 + j): the chunk's first power exactly
            # (mpmath), the others by a running product in long double (relative error
            # below 1e-13 over a chunk).
            h = np.zeros(chunk, dtype=np.longdouble)
            for p, pli, r in zip(self.p, pl, self.r):
                steps = np.full(chunk, pli)
                steps[0] = ld(r * p ** (k0 - 1))
                h += np.real(np.cumprod(steps))
            head += float(np.sum(np.abs(h), dtype=np.longdouble))
            k0 += chunk
            tail = sum(float(abs(r)) * float(rh) ** (k0 - 1) / (1 - float(rh))
                       for r, rh in zip(self.r, rho))
            if tail <= 1e-14 * head:
                return head, tail, k0

    def poles(self):
        return self.p


class Rational:
    """H(z) = B(z)/A(z) (descending powers, same length), simulated by the difference
    equation in mpmath; norms by long sums (only for fast-decaying cases)."""

    def __init__(self, b, a, poles):
        n = max(len(b), len(a))
        self.b = [mp.mpf(0)] * (n - len(b)) + [mp.mpf(x) for x in b]
        self.a = [mp.mpf(0)] * (n - len(a)) + [mp.mpf(x) for x in a]
        self.p = poles

    def simulate(self, u):
        n = len(self.a)
        x = [mp.mpf(0)] * n
        y = [mp.mpf(0)] * n
        out = []
        for uk in u:
            x = [mp.mpf(uk)] + x[:-1]
            yk = (mp.fsum(bi * xi for bi, xi in zip(self.b, x))
                  - mp.fsum(ai * yi for ai, yi in zip(self.a[1:], y[:-1]))) / self.a[0]
            y = [yk] + y[:-1]
            out.append(yk)
        return out

    def dc(self):
        return mp.fsum(self.b) / mp.fsum(self.a)

    def impulse(self, n):
        return self.simulate([1] + [0] * (n - 1))

    def h2(self, n):
        return mp.sqrt(mp.fsum(v * v for v in self.impulse(n)))

    def l1(self, n):
        h = self.impulse(n)
        return float(mp.fsum(abs(v) for v in h)), float(abs(h[-1])) * n, n

    def poles(self):
        return self.p


def modal_from_zpk(z, p, k):
    """Discrete zpk (mp numbers), distinct poles -> Modal."""
    d = k if len(z) == len(p) else mp.mpf(0)
    res = []
    for i, pi in enumerate(p):
        num = k * mp.fprod([pi - zj for zj in z])
        den = mp.fprod([pi - pl for l, pl in enumerate(p) if l != i])
        res.append(num / den)
    return Modal(d, p, res)


def mp_roots(coefs):
    c = [mp.mpf(x) for x in coefs]
    while c and c[-1] == 0:
        c = c[:-1]
    zeros_at_origin = len(coefs) - len(c)
    r = mp.polyroots(c, maxsteps=500, extraprec=400) if len(c) > 1 else []
    return list(r) + [mp.mpc(0)] * zeros_at_origin


def modal_from_tf(b, a):
    n = len(a)
    bp = [0.0] * (n - len(b)) + list(b)
    poles = mp_roots(a)
    B = [mp.mpf(x) for x in bp]
    A = [mp.mpf(x) for x in a]
    dA = mp_polyder(A)
    res = [mp.polyval(B, p) / mp.polyval(dA, p) for p in poles]
    return Modal(B[0] / A[0], poles, res)


def mp_polyder(c):
    n = len(c) - 1
    return [c[i] * (n - i) for i in range(n)]


def mpc(x):
    return mp.mpc(float(np.real(x)), float(np.imag(x)))


# ------------------------------------------------------------------ cases
CASES = {}


def case(name, spec_filter, sys, rate, budget=None, note="", hp_norms=None):
    CASES[name] = dict(filter=spec_filter, sys=sys, rate=rate, budget=budget, note=note,
                       hp_norms=hp_norms)


def bessel4():
    z, p, k = signal.bessel(4, 2 * np.pi * 20e3, analog=True, output="zpk")
    return z, p, k


def add_cases():
    fs = 200e3
    T = 1 / mp.mpf(fs)
    z, p, k = bessel4()
    pz = [mpc(x) for x in p]
    kk = mp.mpf(float(k))
    # ZOH of each continuous mode (no zeros: D = 0).
    res_c = [kk / mp.fprod([pi - pl for l, pl in enumerate(pz) if l != i]) for i, pi in enumerate(pz)]
    zd = [mp.exp(pi * T) for pi in pz]
    res_d = [r * (mp.exp(pi * T) - 1) / pi for r, pi in zip(res_c, pz)]
    filt = (f'type = "zpk"\ntime = "continuous"\ndiscretization = "zoh"\nzeros = []\n'
            f"poles = {toml_roots(p)}\ngain = {fnum(k)}\n")
    case("bessel4_zpk_zoh", filt, Modal(0, zd, res_d), fs,
         note="scipy bessel(4, 2 pi 20 kHz, analog=True, output='zpk'), ZOH at 200 kHz")
    # Tustin: exact bilinear map of every root.
    filt_t = filt.replace('"zoh"', '"tustin"')
    c2 = 2 / T
    pd = [(1 + pi * T / 2) / (1 - pi * T / 2) for pi in pz]
    kd = kk / mp.fprod([c2 - pi for pi in pz])
    zz = [mp.mpc(-1)] * 4
    case("bessel4_zpk_tustin", filt_t, modal_from_zpk(zz, pd, kd), fs,
         note="the same Bessel zpk, Tustin at 200 kHz")
    # The same Bessel filter as a continuous tf (what scipy's zpk2tf gives).
    b, a = signal.zpk2tf(z, p, k)
    filt_tf = (f'type = "transfer_function"\ntime = "continuous"\ndiscretization = "zoh"\n'
               f"num = {toml_list(b)}\nden = {toml_list(a)}\n")
    # exact ZOH of the tf given in doubles: its own continuous poles
    cp = mp_roots(a)
    A = [mp.mpf(x) for x in a]
    B = [mp.mpf(0)] * (len(a) - len(b)) + [mp.mpf(x) for x in b]
    dA = mp_polyder(A)
    rc = [mp.polyval(B, pi) / mp.polyval(dA, pi) for pi in cp]
    case("bessel4_tf_zoh", filt_tf,
         Modal(0, [mp.exp(pi * T) for pi in cp], [r * (mp.exp(pi * T) - 1) / pi for r, pi in zip(rc, cp)]),
         fs, note="the Bessel filter as scipy zpk2tf's continuous tf, ZOH at 200 kHz")

    # Elliptic low-passes as one discrete tf (and as SOS).
    for order, wn, name in [(8, 0.02, "ellip8"), (5, 0.01, "ellip5")]:
        b, a = signal.ellip(order, 0.1, 80, wn)
        filt = f'type = "transfer_function"\nnum = {toml_list(b)}\nden = {toml_list(a)}\n'
        case(f"{name}_tf", filt, modal_from_tf(b, a), 1e6,
             note=f"scipy ellip({order}, 0.1, 80, {wn}) as one discrete tf (edge {wn / 2} fs)")
        sos = signal.ellip(order, 0.1, 80, wn, output="sos")
        rows = ",\n  ".join(toml_list(s) for s in sos)
        filt = f'type = "sos"\nsections = [\n  {rows},\n]\n'
        # exact filter of the given sections: product of the section rationals
        zs, ps, k = [], [], mp.mpf(1)
        for s in sos:
            k *= mp.mpf(s[0]) / mp.mpf(s[3])
            first = s[2] == 0 and s[5] == 0
            zs += mp_roots(s[:2] if first else s[:3])
            ps += mp_roots(s[3:5] if first else s[3:])
        case(f"{name}_sos", filt, modal_from_zpk(zs, ps, k), 1e6,
             note=f"scipy ellip({order}, 0.1, 80, {wn}, output='sos')")

    # 10 Hz notch and resonator at 1 MSPS (poles 1.05e-6 inside the unit circle).
    for fn, name in [(signal.iirnotch, "notch10"), (signal.iirpeak, "peak10")]:
        b, a = fn(10.0, 30.0, fs=1e6)
        filt = f'type = "transfer_function"\nnum = {toml_list(b)}\nden = {toml_list(a)}\n'
        case(f"{name}_tf", filt, modal_from_tf(b, a), 1e6,
             note=f"scipy {fn.__name__}(10, 30, fs=1e6): poles 1.05e-6 inside the unit circle")

    # FIR given as a tf over z^30, and as taps.
    h = signal.firwin(31, 0.1)
    den = [1.0] + [0.0] * 30
    filt = f'type = "transfer_function"\nnum = {toml_list(h)}\nden = {toml_list(den)}\n'
    case("fir31_tf", filt, Rational(h, den, [mp.mpc(0)] * 30), 1e6,
         note="scipy firwin(31, 0.1) as num over z^30", hp_norms=40)
    filt = f'type = "fir"\ntaps = {toml_list(h)}\n'
    case("fir31_taps", filt, Rational(h, den, [mp.mpc(0)] * 30), 1e6,
         note="scipy firwin(31, 0.1) as taps", hp_norms=40)

    # Repeated poles: a zpk with a double real pole and a double complex pair.
    pr = [0.9, 0.9, complex(0.7, 0.2), complex(0.7, -0.2), complex(0.7, 0.2), complex(0.7, -0.2)]
    zr = [-1.0, -1.0, -1.0, 0.5]
    pm = [mpc(x) for x in pr]
    zm = [mpc(x) for x in zr]
    g = mp.fprod([1 - x for x in pm]) / mp.fprod([1 - x for x in zm])
    gain = float(mp.re(g))
    filt = (f'type = "zpk"\nzeros = {toml_roots(zr)}\npoles = {toml_roots(pr)}\n'
            f"gain = {fnum(gain)}\n")
    # exact: polynomials of the given roots in mpmath
    bz = mp_poly_from_roots(zm)
    az = mp_poly_from_roots(pm)
    bz = [mp.re(c) * mp.mpf(gain) for c in bz]
    az = [mp.re(c) for c in az]
    case("repeated_zpk", filt, Rational(bz, az, pm), 1e5,
         note="double real pole 0.9 and double pair 0.7 +- 0.2i, unit DC gain", hp_norms=3000)
    # A triple pole given as a tf in double coefficients (the roots of the rounded
    # polynomial are a cluster of radius ~1e-5 around 0.8).
    a = np.poly([0.8, 0.8, 0.8])
    b = np.poly([-1.0, -1.0, -1.0]) * (0.2 ** 3 / 8)
    filt = f'type = "transfer_function"\nnum = {toml_list(b)}\nden = {toml_list(a)}\n'
    case("triple_tf", filt, Rational(b, a, mp_roots(a)), 1e5,
         note="(z + 1)^3 / (z - 0.8)^3 expanded by numpy.poly", hp_norms=3000)


def mp_poly_from_roots(r):
    c = [mp.mpc(1)]
    for x in r:
        nc = c + [mp.mpc(0)]
        for i in range(len(c)):
            nc[i + 1] -= x * c[i]
        c = nc
    return c


def budget_for(l1):
    rng = 2.0 ** int(np.ceil(np.log2(max(l1, 1e-300))))
    return rng * 2.0 ** -15 / 4


def stimuli(name):
    rng = np.random.default_rng(abs(hash(name)) % (2 ** 32) if False else 11)
    step = [0.0] * 10 + [0.5] * (N_STIM - 10)
    noise = list(np.round(rng.uniform(-1, 1 - 2 ** -15, N_STIM) * 2 ** 15) / 2 ** 15)
    return {"step": step, "noise": noise}


def main():
    add_cases()
    summary = {}
    for name, c in CASES.items():
        sys = c["sys"]
        if isinstance(sys, Modal):
            l1, tail, n_l1 = sys.l1()
            h2 = sys.h2()
        else:
            n = c["hp_norms"]
            l1, tail, n_l1 = sys.l1(n)
            h2 = sys.h2(n)
        dc = sys.dc()
        poles = [[float(mp.re(p)), float(mp.im(p))] for p in sys.poles()]
        ref = {
            "name": name,
            "note": c["note"],
            "poles": poles,
            "max_pole_radius": float(max(abs(p) for p in sys.poles())),
            "min_distance_to_unit_circle": float(min(1 - abs(p) for p in sys.poles())),
            "dc_gain": float(dc),
            "h2_norm": float(h2),
            "l1_norm": l1,
            "l1_tail_bound": tail,
            "l1_samples": n_l1,
            "method": type(sys).__name__,
        }
        budget = budget_for(l1)
        spec = (f"# issue-11 numerics case `{name}`: {c['note']}.\n"
                f"# Generated by make_cases.py (references in {name}.ref.json).\n"
                f"version = 1\nname = \"{name}\"\nsample_rate_hz = {fnum(c['rate'])}\n\n"
                f"[[input]]\nname = \"u\"\nformat = \"s16.15\"\n\n[[output]]\nname = \"y\"\n\n"
                f"[filter]\n{c['filter']}\n[budget]\noutput_error_rms = {fnum(budget)}\n"
                f"overflow = \"never\"\n")
        with open(os.path.join(HERE, f"{name}.toml"), "w") as f:
            f.write(spec)
        for stim, u in stimuli(name).items():
            y = sys.simulate(u)
            if isinstance(sys, Modal) and name.endswith("_tf"):
                # cross-check the modal form against the difference equation
                b = [float(x) for x in c["filter"].split("num = ")[1].split("\n")[0].strip("[]").split(",")]
                a = [float(x) for x in c["filter"].split("den = ")[1].split("\n")[0].strip("[]").split(",")]
                y2 = Rational(b, a, []).simulate(u[:600])
                err = max(abs(p - q) for p, q in zip(y[:600], y2))
                assert err < mp.mpf(10) ** -30, (name, err)
            with open(os.path.join(HERE, f"{name}.{stim}.in.csv"), "w") as f:
                f.write("u\n" + "\n".join(repr(float(v)) for v in u) + "\n")
            with open(os.path.join(HERE, f"{name}.{stim}.out.csv"), "w") as f:
                f.write("y\n" + "\n".join(mp.nstr(v, 20) for v in y) + "\n")
        with open(os.path.join(HERE, f"{name}.ref.json"), "w") as f:
            json.dump(ref, f, indent=1)
        summary[name] = (ref["h2_norm"], ref["l1_norm"], ref["max_pole_radius"])
        print(f"{name:22s} H2 {ref['h2_norm']:.9e} L1 {ref['l1_norm']:.9e} "
              f"(tail {tail:.1e}, {n_l1} samples) r_max {ref['max_pole_radius']:.12f}")


if __name__ == "__main__":
    main()

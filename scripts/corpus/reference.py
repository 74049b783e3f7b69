"""High-precision references of a qforge spec: the filter the spec *says*.

Everything starts from the exact float64 values written in the spec file (an mpmath `mpf`
built from a float is exact), never from the design the values were rounded from: for an
ill-conditioned transfer function the rounded coefficients are a different filter, possibly
an unstable one, and that is what the reference describes.

Two independent methods, both in mpmath at `mp.dps` digits:

1. Modal (the reference): roots of the spec's polynomials (companion eigenvalues polished by
   Newton on the polynomial itself), or its zpk / SOS roots directly, or the eigenvectors of
   a state space; residues; then the exact discretization of each mode (ZOH: e^{pT} and
   (e^{pT} - 1)/p; Tustin: the bilinear map, prewarped as qforge defines it). Poles, DC gain,
   H2 (closed-form double sum over the modes), the step response at any index (closed form)
   and the noise response (mode recursion) follow from (D, p_i, b_i, c_i).
2. Realization (the check): a state space of the spec built without roots (companion form of
   a tf, a cascade of first-order sections of a zpk, the SOS cascade, the given A, B, C, D),
   discretized by the matrix exponential of the augmented matrix (ZOH) or the bilinear matrix
   formulas (Tustin), then simulated and evaluated on the unit circle. It must agree with the
   modal form.

The L1 norm is summed in float64 from the modal data (rounded once from mpmath, per chunk)
with a rigorous bound on the rounding error and on the tail (sum |c_i||b_i| |p_i|^N/(1-|p_i|)).
"""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np

MASK64 = (1 << 64) - 1

# Length of the step and noise runs the Rust test simulates (qforge's own noise run is 2^16).
N_RUN = 1 << 16
# Noise samples computed here in mpmath and committed (the test checks its own double-double
# simulation of the modal data against them, then runs it for N_RUN samples).
N_NOISE_STORED = 256
# Step-response indices committed: the first 64, then 64 log-spaced up to N_RUN - 1.
STEP_HEAD = 64
STEP_LOG = 64


class RefError(Exception):
    """The reference cannot be computed as specified (a generator-side problem)."""


# ---------------------------------------------------------------------------------------------
# Input stimuli (documented in tests/data/corpus/README.md; the Rust test implements the same)
# ---------------------------------------------------------------------------------------------


def splitmix64(seed: int):
    """Vigna's splitmix64: yields 64-bit unsigned integers."""
    state = seed & MASK64
    while True:
        state = (state + 0x9E3779B97F4A7C15) & MASK64
        z = state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
        yield z ^ (z >> 31)


def parse_format(fmt: str) -> tuple[int, int]:
    """`s<w>.<f>` -> (w, f). The corpus uses signed formats only."""
    if not fmt.startswith("s"):
        raise RefError(f"corpus inputs are signed formats, got {fmt}")
    w, f = fmt[1:].split(".")
    return int(w), int(f)


def noise_codes(seed: int, widths: list[int], n: int) -> list[list[int]]:
    """n samples of i.i.d. uniform raw codes over each input's full range: per sample, per
    input in order, one splitmix64 draw; its top w bits read as a w-bit two's complement code."""
    g = splitmix64(seed)
    out = []
    for _ in range(n):
        row = []
        for w in widths:
            u = next(g) >> (64 - w)
            row.append(u - (1 << w) if u >= (1 << (w - 1)) else u)
        out.append(row)
    return out


def step_indices_log() -> list[int]:
    """First STEP_HEAD indices, then STEP_LOG log-spaced ones up to N_RUN - 1 (deduplicated)."""
    idx = set(range(STEP_HEAD))
    lo, hi = math.log(STEP_HEAD), math.log(N_RUN - 1)
    for i in range(STEP_LOG):
        idx.add(int(round(math.exp(lo + (hi - lo) * (i + 1) / STEP_LOG))))
    return sorted(k for k in idx if k < N_RUN)


# ---------------------------------------------------------------------------------------------
# The spec as exact numbers
# ---------------------------------------------------------------------------------------------


class System:
    """A spec's filter as exact mpmath numbers (from the TOML floats)."""

    def __init__(self, spec: dict):
        f = spec["filter"]
        self.kind = {
            "transfer_function": "tf",
            "zpk": "zpk",
            "sos": "sos",
            "state_space": "ss",
        }[f["type"]]
        self.time = f.get("time", "discrete")
        self.disc = f.get("discretization")
        self.prewarp_hz = f.get("prewarp_hz")
        self.fs = spec["sample_rate_hz"]
        self.formats = [parse_format(p["format"]) for p in spec["input"]]
        self.m = len(spec["input"])
        self.p = len(spec["output"])
        self.f = f

    # the exact values, at the current precision (mpf(float) is exact at any precision)
    def tf(self):
        return [mp.mpf(x) for x in self.f["num"]], [mp.mpf(x) for x in self.f["den"]]

    def zpk(self):
        z = [mp.mpc(r[0], r[1]) for r in self.f["zeros"]]
        p = [mp.mpc(r[0], r[1]) for r in self.f["poles"]]
        return z, p, mp.mpf(self.f["gain"])

    def sos(self):
        return [[mp.mpf(x) for x in s] for s in self.f["sections"]]

    def ss(self):
        a = mp.matrix([[mp.mpf(x) for x in r] for r in self.f["a"]])
        b = mp.matrix([[mp.mpf(x) for x in r] for r in self.f["b"]])
        c = mp.matrix([[mp.mpf(x) for x in r] for r in self.f["c"]])
        n = a.rows
        d = self.f.get("d")
        d = (
            mp.matrix([[mp.mpf(x) for x in r] for r in d])
            if d is not None
            else mp.zeros(c.rows, b.cols)
        )
        return a, b, c, d, n

    def period(self):
        return mp.mpf(1) / mp.mpf(self.fs)

    def tustin_step(self):
        """qforge's Tustin step: T, or T' = 2/w tan(w T/2) prewarped at w = 2 pi prewarp_hz."""
        t = self.period()
        if self.prewarp_hz is None:
            return t
        w = 2 * mp.pi * mp.mpf(self.prewarp_hz)
        return 2 / w * mp.tan(w * t / 2)

    def umax(self):
        """Largest input code per input (the step amplitude), as real values."""
        return [mp.mpf((1 << (w - 1)) - 1) / mp.mpf(2) ** fr for (w, fr) in self.formats]


# ---------------------------------------------------------------------------------------------
# Polynomials and roots
# ---------------------------------------------------------------------------------------------


def strip_leading(c):
    i = 0
    while i < len(c) and c[i] == 0:
        i += 1
    return c[i:]


def polyval(c, x):
    y = mp.mpf(0)
    for a in c:
        y = y * x + a
    return y


def polyder(c):
    n = len(c) - 1
    return [c[k] * (n - k) for k in range(n)]


def quad_roots(a, b, c):
    """Roots of a x^2 + b x + c (a != 0), cancellation-free."""
    disc = b * b - 4 * a * c
    if disc >= 0:
        s = mp.sqrt(disc)
        q = -(b + s) / 2 if b >= 0 else -(b - s) / 2
        r1 = q / a
        r2 = c / q if q != 0 else mp.mpf(0)
        return [mp.mpc(r1), mp.mpc(r2)]
    re = -b / (2 * a)
    im = mp.sqrt(-disc) / (2 * abs(a))
    return [mp.mpc(re, im), mp.mpc(re, -im)]


def clean_conjugates(roots, what):
    """Real roots exactly real, complex ones in exact conjugate pairs (a real polynomial's)."""
    tol = mp.mpf(10) ** (-(mp.mp.dps * 2 // 3))
    out, pos, neg = [], [], []
    for r in roots:
        if abs(r.imag) <= tol * max(abs(r), mp.mpf(1) * tol):
            out.append(mp.mpc(r.real, 0))
        elif r.imag > 0:
            pos.append(r)
        else:
            neg.append(r)
    if len(pos) != len(neg):
        raise RefError(f"{what}: complex roots do not pair into conjugates")
    for r in pos:
        j = min(range(len(neg)), key=lambda k: abs(neg[k] - mp.conj(r)))
        if abs(neg[j] - mp.conj(r)) > tol * max(abs(r), 1) * 1e6:
            raise RefError(f"{what}: root {r} has no conjugate")
        neg.pop(j)
        out += [r, mp.conj(r)]
    return out


def poly_roots(c, what):
    """All roots of the real polynomial c (descending). Exact zero roots from trailing zeros;
    the rest from the companion eigenvalues, polished by Newton on the polynomial itself."""
    c = strip_leading(c)
    if not c:
        raise RefError(f"{what}: zero polynomial")
    zeros = 0
    while len(c) > 1 and c[-1] == 0:
        c = c[:-1]
        zeros += 1
    n = len(c) - 1
    roots = [mp.mpc(0)] * zeros
    if n == 0:
        return roots
    if n == 1:
        return roots + [mp.mpc(-c[1] / c[0])]
    if n == 2:
        return roots + quad_roots(c[0], c[1], c[2])
    dps = mp.mp.dps
    with mp.workdps(dps + 20):
        comp = mp.zeros(n, n)
        for j in range(n):
            comp[0, j] = -c[j + 1] / c[0]
        for i in range(1, n):
            comp[i, i - 1] = 1
        ev = mp.eig(comp, left=False, right=False)
        dc = polyder(c)
        pol = []
        for r in ev:
            r = mp.mpc(r)
            for _ in range(60):
                d = polyval(dc, r)
                if d == 0:
                    break
                step = polyval(c, r) / d
                r -= step
                if abs(step) <= abs(r) * mp.mpf(10) ** (-(dps + 15)):
                    break
            pol.append(r)
        # residual check: |P(r)| relative to sum |c_k| |r|^(n-k)
        for r in pol:
            scale = polyval([abs(x) for x in c], abs(r))
            if abs(polyval(c, r)) > scale * mp.mpf(10) ** (-(dps + 5)):
                raise RefError(f"{what}: root {mp.nstr(r, 8)} did not converge")
    roots += [mp.mpc(r) for r in pol]
    return clean_conjugates(roots, what)


def check_distinct(poles, what):
    """Refuse (nearly) repeated poles: the modal form needs simple poles."""
    tol = mp.mpf(10) ** (-(mp.mp.dps // 3))
    for i in range(len(poles)):
        for j in range(i):
            if abs(poles[i] - poles[j]) <= tol * max(abs(poles[i]), mp.mpf(1) * tol):
                raise RefError(f"{what}: repeated pole {mp.nstr(poles[i], 10)}")


# ---------------------------------------------------------------------------------------------
# Method 1: the modal form
# ---------------------------------------------------------------------------------------------


class Modal:
    """H = D + sum_i c_i b_i^T / (x - p_i) over every mode (conjugates included):
    x = s (continuous) or z (discrete); c_i outputs-vector, b_i inputs-vector."""

    def __init__(self, d, modes, cancelled=0):
        self.d = d  # list of lists (p x m) of mpf
        self.modes = modes  # list of (p, b list, c list), mpc
        self.cancelled = cancelled

    def residue(self, i, o, j):
        _, b, c = self.modes[i]
        return c[o] * b[j]


def siso_modal_from_zpk(z, p, k, what):
    check_distinct(p, what)
    if len(z) > len(p):
        raise RefError(f"{what}: more zeros than poles")
    d = k if len(z) == len(p) else mp.mpf(0)
    modes = []
    for i, pi in enumerate(p):
        num = k
        for zj in z:
            num *= pi - zj
        den = mp.mpc(1)
        for l, pl in enumerate(p):
            if l != i:
                den *= pi - pl
        modes.append((pi, [mp.mpc(1)], [num / den]))
    return Modal([[mp.mpf(d)]], modes)


def siso_modal_from_tf(num, den, what):
    den = strip_leading(den)
    num = strip_leading(num)
    if len(num) > len(den):
        raise RefError(f"{what}: improper")
    poles = poly_roots(den, what + " den")
    check_distinct(poles, what)
    dd = polyder(den)
    d = num[0] / den[0] if len(num) == len(den) else mp.mpf(0)
    modes = []
    for pi in poles:
        modes.append((pi, [mp.mpc(1)], [polyval(num, pi) / polyval(dd, pi)]))
    return Modal([[d]], modes)


def sos_to_zpk(sections, what):
    """A cascade's zeros, poles and gain; exact pole-zero pairs at z = 0 cancelled."""
    zs, ps, k = [], [], mp.mpf(1)
    for s in sections:
        b, a = s[:3], s[3:]
        if a[0] == 0:
            raise RefError(f"{what}: a0 = 0")
        bb = strip_leading(b)
        if not bb:
            raise RefError(f"{what}: a zero section")
        k *= bb[0] / a[0]
        # numerator b0 z^2 + b1 z + b2: its degree is 2 minus the leading zeros; the section is
        # (b0 z^2 + b1 z + b2) / (a0 z^2 + a1 z + a2) in z.
        zs += poly_roots(bb, what + " section zeros") if len(bb) > 1 else []
        ps += poly_roots(list(a), what + " section poles")
    # a numerator of degree < 2 means zeros at infinity: fine (fewer zeros than poles)
    cancelled = 0
    while any(z == 0 for z in zs) and any(p == 0 for p in ps):
        zs.remove(next(z for z in zs if z == 0))
        ps.remove(next(p for p in ps if p == 0))
        cancelled += 1
    return zs, ps, k, cancelled


def ss_modal(a, b, c, d, what):
    """Modes of a state space from its eigen-decomposition (left and right vectors)."""
    n = a.rows
    e, el, er = mp.eig(a, left=True, right=True)
    e = [mp.mpc(x) for x in e]
    check_distinct(e, what)
    # pair conjugates and take each pair's vectors from one member, so that conjugate modes
    # are exact conjugates
    tol = mp.mpf(10) ** (-(mp.mp.dps * 2 // 3))
    modes = []
    used = [False] * n
    for i in range(n):
        if used[i]:
            continue
        lam = e[i]
        real = abs(lam.imag) <= tol * max(abs(lam), tol)
        if not real and lam.imag < 0:
            continue  # handled by its partner
        used[i] = True
        vr = [er[r, i] for r in range(n)]
        vl = [el[i, r] for r in range(n)]
        s = mp.fsum(vl[r] * vr[r] for r in range(n))
        vl = [x / s for x in vl]
        bi = [mp.fsum(vl[r] * b[r, j] for r in range(n)) for j in range(b.cols)]
        ci = [mp.fsum(c[o, r] * vr[r] for r in range(n)) for o in range(c.rows)]
        if real:
            # the vectors carry an arbitrary complex phase: normalize_modes makes them real
            modes.append((mp.mpc(lam.real, 0), bi, ci))
        else:
            j = min(
                (k for k in range(n) if not used[k]), key=lambda k: abs(e[k] - mp.conj(lam))
            )
            used[j] = True
            modes.append((lam, bi, ci))
            modes.append((mp.conj(lam), [mp.conj(x) for x in bi], [mp.conj(x) for x in ci]))
    if len(modes) != n:
        raise RefError(f"{what}: eigenvalues do not pair")
    dm = [[d[o, j] for j in range(d.cols)] for o in range(d.rows)]
    return Modal(dm, modes)


def discretize(sysm: System, cm: Modal) -> Modal:
    """Exact per-mode discretization of a continuous modal form."""
    if sysm.disc == "zoh":
        t = sysm.period()
        modes = []
        for p, b, c in cm.modes:
            ep = mp.exp(p * t)
            g = (ep - 1) / p if p != 0 else t
            modes.append((ep, [x * g for x in b], c))
        return Modal(cm.d, modes, cm.cancelled)
    if sysm.disc == "tustin":
        t = sysm.tustin_step()
        modes = []
        d = [[mp.mpc(x) for x in row] for row in cm.d]
        for p, b, c in cm.modes:
            mm = 1 - p * t / 2
            pd = (1 + p * t / 2) / mm
            modes.append((pd, [x * t / mm for x in b], [x / mm for x in c]))
            for o in range(len(c)):
                for j in range(len(b)):
                    d[o][j] += c[o] * b[j] * t / (2 * mm)
        return Modal([[x.real for x in row] for row in d], modes, cm.cancelled)
    raise RefError(f"continuous filter with discretization {sysm.disc!r}")


def normalize_modes(m: Modal) -> Modal:
    """b_i scaled so its largest entry is exactly 1 (c_i scaled inversely); order by pole."""
    modes = []
    for p, b, c in m.modes:
        j = max(range(len(b)), key=lambda k: abs(b[k]))
        s = b[j]
        bb, cc = [x / s for x in b], [x * s for x in c]
        if p.imag == 0:  # a real mode's vectors are real once the phase is divided out
            bb, cc = [mp.mpc(x.real, 0) for x in bb], [mp.mpc(x.real, 0) for x in cc]
        modes.append((p, bb, cc))
    modes.sort(key=lambda t: (float(t[0].real), float(t[0].imag)))
    return Modal(m.d, modes, m.cancelled)


def spec_poles(sysm: System):
    """The discrete poles alone (no residues): enough to tell an unstable spec, whose modal form
    may not exist (a pole exactly at z = 1 of a rounded tf, or a repeated one)."""
    if sysm.kind == "tf":
        _, den = sysm.tf()
        p = poly_roots(den, "tf den")
    elif sysm.kind == "zpk":
        p = clean_conjugates(sysm.zpk()[1], "poles")
    elif sysm.kind == "sos":
        p = sos_to_zpk(sysm.sos(), "sos")[1]
    else:
        a = sysm.ss()[0]
        p = [mp.mpc(x) for x in mp.eig(a, left=False, right=False)]
    if sysm.time == "continuous":
        if sysm.disc == "zoh":
            t = sysm.period()
            p = [mp.exp(x * t) for x in p]
        else:
            t = sysm.tustin_step()
            p = [(1 + x * t / 2) / (1 - x * t / 2) for x in p]
    return sorted(p, key=lambda z: (float(z.real), float(z.imag)))


def modal_of(sysm: System) -> Modal:
    """Method 1: the spec's discrete modal form at the current precision."""
    what = sysm.kind
    cont = sysm.time == "continuous"
    if sysm.kind == "tf":
        num, den = sysm.tf()
        if not cont:
            # discrete: num left-padded to len(den) (qforge/scipy/MATLAB convention)
            num = [mp.mpf(0)] * (len(den) - len(num)) + num
        m = siso_modal_from_tf(num, den, what)
    elif sysm.kind == "zpk":
        z, p, k = sysm.zpk()
        m = siso_modal_from_zpk(clean_conjugates(z, "zeros"), clean_conjugates(p, "poles"), k, what)
    elif sysm.kind == "sos":
        if cont:
            raise RefError("sos is discrete")
        z, p, k, canc = sos_to_zpk(sysm.sos(), what)
        m = siso_modal_from_zpk(z, p, k, what)
        m.cancelled = canc
    else:
        a, b, c, d, _ = sysm.ss()
        m = ss_modal(a, b, c, d, what)
    if cont:
        m = discretize(sysm, m)
    return normalize_modes(m)


# ---------------------------------------------------------------------------------------------
# Quantities from the modal form
# ---------------------------------------------------------------------------------------------


def eval_modal(m: Modal, z):
    """H(z) as a p x m list."""
    p, mm = len(m.d), len(m.d[0])
    h = [[mp.mpc(m.d[o][j]) for j in range(mm)] for o in range(p)]
    for pi, b, c in m.modes:
        g = 1 / (z - pi)
        for o in range(p):
            for j in range(mm):
                h[o][j] += c[o] * b[j] * g
    return h


def dc_gain(m: Modal):
    """H(1). A value below 10^(-dps/2) of the terms it is summed from is a zero of H at DC (a
    high-pass written as zpk or SOS has it exactly) and is stored as 0."""
    h = eval_modal(m, mp.mpf(1))
    out = []
    for o, row in enumerate(h):
        r = []
        for j, x in enumerate(row):
            terms = abs(m.d[o][j]) + mp.fsum(abs(c[o] * b[j] / (1 - p)) for p, b, c in m.modes)
            r.append(mp.mpf(0) if abs(x) <= terms * mp.mpf(10) ** (-mp.mp.dps // 2) else x.real)
        out.append(r)
    return out


def h2_norms(m: Modal):
    """sqrt(D^2 + sum_{i,l} r_i conj(r_l) / (1 - p_i conj(p_l))) per output/input pair."""
    p, mm = len(m.d), len(m.d[0])
    out = []
    for o in range(p):
        row = []
        for j in range(mm):
            r = [c[o] * b[j] for _, b, c in m.modes]
            ps = [x[0] for x in m.modes]
            s = mp.mpf(m.d[o][j]) ** 2
            acc = mp.mpc(0)
            for i in range(len(r)):
                for l in range(len(r)):
                    acc += r[i] * mp.conj(r[l]) / (1 - ps[i] * mp.conj(ps[l]))
            s += acc.real
            if s < 0:
                raise RefError("negative H2^2 (unstable?)")
            row.append(mp.sqrt(s))
        out.append(row)
    return out


def step_response(m: Modal, u, idx):
    """y_o[k] for k in idx, all inputs held at u_j from k = 0, zero state (closed form)."""
    p, mm = len(m.d), len(m.d[0])
    out = [[] for _ in range(p)]
    du = [mp.fsum(m.d[o][j] * u[j] for j in range(mm)) for o in range(p)]
    bu = [mp.fsum(b[j] * u[j] for j in range(mm)) for _, b, _ in m.modes]
    for k in idx:
        for o in range(p):
            acc = mp.mpc(du[o])
            for i, (pi, _, c) in enumerate(m.modes):
                if k:
                    acc += c[o] * bu[i] * (1 - pi**k) / (1 - pi)
            out[o].append(acc.real)
    return out


def noise_response(m: Modal, codes, formats):
    """y_o[k], k < len(codes), from the zero state: x_i <- p_i x_i + b_i . u[k]."""
    p, mm = len(m.d), len(m.d[0])
    scale = [mp.mpf(2) ** -fr for (_, fr) in formats]
    # each conjugate pair once, doubled
    half = [(pi, b, c, 1 if pi.imag == 0 else 2) for pi, b, c in m.modes if pi.imag >= 0]
    x = [mp.mpc(0)] * len(half)
    out = [[] for _ in range(p)]
    for row in codes:
        u = [row[j] * scale[j] for j in range(mm)]
        for o in range(p):
            acc = mp.fsum(m.d[o][j] * u[j] for j in range(mm))
            for i, (_, _, c, w) in enumerate(half):
                acc += w * (c[o] * x[i]).real
            out[o].append(acc)
        for i, (pi, b, _, _) in enumerate(half):
            x[i] = pi * x[i] + mp.fsum(b[j] * u[j] for j in range(mm))
    return out


# ---------------------------------------------------------------------------------------------
# Method 2: a realization without roots, discretized with matrices
# ---------------------------------------------------------------------------------------------


def companion(num, den):
    """Controllable canonical form of num/den (same length, den[0] != 0)."""
    a0 = den[0]
    a = [x / a0 for x in den]
    b = [x / a0 for x in num]
    n = len(a) - 1
    A = mp.zeros(n, n)
    for j in range(n):
        A[0, j] = -a[j + 1]
    for i in range(1, n):
        A[i, i - 1] = 1
    B = mp.zeros(n, 1)
    B[0, 0] = 1
    C = mp.zeros(1, n)
    for j in range(n):
        C[0, j] = b[j + 1] - b[0] * a[j + 1]
    D = mp.matrix([[b[0]]])
    return A, B, C, D


def series(s1, s2):
    """s2 after s1 (state spaces as (A, B, C, D))."""
    a1, b1, c1, d1 = s1
    a2, b2, c2, d2 = s2
    n1, n2 = a1.rows, a2.rows
    A = mp.zeros(n1 + n2, n1 + n2)
    B = mp.zeros(n1 + n2, b1.cols)
    C = mp.zeros(c2.rows, n1 + n2)
    for i in range(n1):
        for j in range(n1):
            A[i, j] = a1[i, j]
        for j in range(b1.cols):
            B[i, j] = b1[i, j]
    bc = b2 * c1
    bd = b2 * d1
    for i in range(n2):
        for j in range(n1):
            A[n1 + i, j] = bc[i, j]
        for j in range(n2):
            A[n1 + i, n1 + j] = a2[i, j]
        for j in range(b1.cols):
            B[n1 + i, j] = bd[i, j]
    dc = d2 * c1
    for o in range(c2.rows):
        for j in range(n1):
            C[o, j] = dc[o, j]
        for j in range(n2):
            C[o, n1 + j] = c2[o, j]
    return A, B, C, d2 * d1


def zpk_chain(z, p, k):
    """Cascade of first-order complex sections (x - z_i)/(x - p_i), then 1/(x - p_i), gain k."""
    s = None
    for i, pi in enumerate(p):
        if i < len(z):
            sec = (mp.matrix([[pi]]), mp.matrix([[1]]), mp.matrix([[pi - z[i]]]), mp.matrix([[1]]))
        else:
            sec = (mp.matrix([[pi]]), mp.matrix([[1]]), mp.matrix([[1]]), mp.matrix([[0]]))
        s = sec if s is None else series(s, sec)
    if s is None:
        return mp.zeros(0, 0), mp.zeros(0, 1), mp.zeros(1, 0), mp.matrix([[k]])
    A, B, C, D = s
    return A, B, C * k, D * k


def realization(sysm: System):
    """Method 2: the discrete (A, B, C, D) of the spec, built without roots (except the SOS
    and zpk cascades, which are the spec's own factors). Continuous filters are realized in
    time normalized to the sample period (s = sigma / T) and discretized with unit step."""
    cont = sysm.time == "continuous"
    t = sysm.period()
    if sysm.kind == "tf":
        num, den = sysm.tf()
        num = [mp.mpf(0)] * (len(den) - len(num)) + num
        if cont:
            num = [x * t**k for k, x in enumerate(num)]
            den = [x * t**k for k, x in enumerate(den)]
        A, B, C, D = companion(num, den)
    elif sysm.kind == "zpk":
        z, p, k = sysm.zpk()
        if cont:
            k = k * t ** (len(p) - len(z))
            z = [x * t for x in z]
            p = [x * t for x in p]
        A, B, C, D = zpk_chain(z, p, k)
    elif sysm.kind == "sos":
        s = None
        for sec in sysm.sos():
            b, a = sec[:3], sec[3:]
            sec_ss = companion(b, a)
            s = sec_ss if s is None else series(s, sec_ss)
        A, B, C, D = s
    else:
        A, B, C, D, _ = sysm.ss()
        if cont:
            A, B = A * t, B * t
    if not cont:
        return A, B, C, D
    n = A.rows
    if sysm.disc == "zoh":
        aug = mp.zeros(n + B.cols, n + B.cols)
        for i in range(n):
            for j in range(n):
                aug[i, j] = A[i, j]
            for j in range(B.cols):
                aug[i, n + j] = B[i, j]
        e = mp.expm(aug)
        Ad = mp.matrix(n, n)
        Bd = mp.matrix(n, B.cols)
        for i in range(n):
            for j in range(n):
                Ad[i, j] = e[i, j]
            for j in range(B.cols):
                Bd[i, j] = e[i, n + j]
        return Ad, Bd, C, D
    tn = sysm.tustin_step() / t
    eye = mp.eye(n)
    mm = eye - A * (tn / 2)
    minv = mm**-1
    Ad = minv * (eye + A * (tn / 2))
    Bd = minv * B * tn
    Cd = C * minv
    Dd = D + Cd * B * (tn / 2)
    return Ad, Bd, Cd, Dd


def eval_ss(ss, z):
    A, B, C, D = ss
    n = A.rows
    if n == 0:
        return [[mp.mpc(D[o, j]) for j in range(D.cols)] for o in range(D.rows)]
    x = mp.lu_solve(mp.eye(n) * z - A, B) if B.cols == 1 else (mp.eye(n) * z - A) ** -1 * B
    h = C * x + D
    return [[mp.mpc(h[o, j]) for j in range(h.cols)] for o in range(h.rows)]


def step_ss(ss, u, n):
    A, B, C, D = ss
    nn = A.rows
    uv = mp.matrix([[x] for x in u])
    x = mp.zeros(nn, 1)
    bu = B * uv
    du = D * uv
    out = [[] for _ in range(D.rows)]
    for _ in range(n):
        y = C * x + du if nn else du
        for o in range(D.rows):
            out[o].append(mp.mpc(y[o]).real)
        if nn:
            x = A * x + bu
    return out


def test_points(sysm: System, m: Modal):
    """Points on the unit circle where both methods are evaluated: DC, Nyquist, and around the
    slowest and fastest pole angles (so a narrow-band filter is probed where it acts)."""
    th = {mp.mpf(0), mp.pi, mp.pi / 2}
    for p, _, _ in m.modes:
        if p != 0:
            w = abs(mp.log(p))  # ~ the continuous pole magnitude times T
            for f in (mp.mpf("0.5"), mp.mpf(1), mp.mpf(2)):
                if w * f < mp.pi:
                    th.add(w * f)
    ths = sorted(th)
    # at most 9 points: keep the extremes and a spread
    if len(ths) > 9:
        keep = [ths[round(i * (len(ths) - 1) / 8)] for i in range(9)]
        ths = sorted(set(keep))
    return [mp.expj(x) for x in ths]


# ---------------------------------------------------------------------------------------------
# One full computation at the current precision
# ---------------------------------------------------------------------------------------------


def compute(spec: dict, seed: int) -> dict:
    """Method 1 at the current precision: poles; for a stable spec also the modal form, DC
    gain, H2, the committed step-response indices and noise samples."""
    sysm = System(spec)
    # |e^{pT}| < 1 iff Re p < 0, and Tustin maps the open left half plane inside the circle
    poles = spec_poles(sysm)
    rmax = max((abs(p) for p in poles), default=mp.mpf(0))
    stable = bool(rmax < 1)
    r = {"poles": poles, "radius_margin": 1 - rmax, "stable": stable}
    if not stable:
        return r  # qforge must refuse it; the modal form may not even exist
    m = modal_of(sysm)
    r["modal"] = m
    r["poles"] = [p for p, _, _ in m.modes]
    r["dc_gain"] = dc_gain(m)
    r["h2_norm"] = h2_norms(m)
    r["step"] = step_response(m, sysm.umax(), step_indices_log())
    codes = noise_codes(seed, [w for (w, _) in sysm.formats], N_NOISE_STORED)
    r["noise"] = noise_response(m, codes, sysm.formats)
    return r


def cross_check(sysm: System, m: Modal) -> dict:
    """Method 2 against method 1: relative disagreement of H on the unit circle (relative to the
    largest |H| probed) and of the first 64 step samples (relative to their peak)."""
    ss = realization(sysm)
    zs = test_points(sysm, m)
    hm = [eval_modal(m, z) for z in zs]
    hs = [eval_ss(ss, z) for z in zs]
    scale = max(abs(x) for h in hm for row in h for x in row) or mp.mpf(1)
    dh = max(abs(a - b) for h1, h2 in zip(hm, hs) for r1, r2 in zip(h1, h2) for a, b in zip(r1, r2))
    u = sysm.umax()
    s1 = step_response(m, u, list(range(64)))
    s2 = step_ss(ss, u, 64)
    ds = mp.mpf(0)
    for y1, y2 in zip(s1, s2):
        pk = max(abs(v) for v in y1) or mp.mpf(1)
        ds = max(ds, max(abs(a - b) for a, b in zip(y1, y2)) / pk)
    return {"freq": dh / scale, "step": ds, "points": len(zs)}


def disagreement(r1: dict, r2: dict) -> mp.mpf:
    """Largest relative difference between two computations (poles, residues, DC, H2, step,
    noise), each relative to its own scale."""
    worst = mp.mpf(0)

    def upd(x):
        nonlocal worst
        if x > worst:
            worst = x

    if len(r1["poles"]) != len(r2["poles"]) or r1["stable"] != r2["stable"]:
        return mp.inf
    for p1, p2 in zip(r1["poles"], r2["poles"]):
        upd(abs(p1 - p2) / max(abs(p2), mp.mpf(10) ** -300))
    if "modal" in r2:
        m1, m2 = r1["modal"], r2["modal"]
        if len(m1.modes) != len(m2.modes):
            return mp.inf
        rs = [abs(c[o] * b[j]) for _, b, c in m2.modes for o in range(len(c)) for j in range(len(b))]
        rscale = max(rs) if rs else mp.mpf(1)
        for (p1, b1, c1), (p2, b2, c2) in zip(m1.modes, m2.modes):
            for o in range(len(c1)):
                for j in range(len(b1)):
                    upd(abs(c1[o] * b1[j] - c2[o] * b2[j]) / rscale)
    for key in ("dc_gain", "h2_norm"):
        if key in r2:
            flat2 = [x for row in r2[key] for x in row]
            flat1 = [x for row in r1[key] for x in row]
            sc = max(abs(x) for x in flat2) or mp.mpf(1)
            for a, b in zip(flat1, flat2):
                upd(abs(a - b) / sc)
    for key in ("step", "noise"):
        if key in r2:
            for y1, y2 in zip(r1[key], r2[key]):
                pk = max(abs(v) for v in y2) or mp.mpf(1)
                upd(max(abs(a - b) for a, b in zip(y1, y2)) / pk)
    upd(abs(r1["radius_margin"] - r2["radius_margin"]) / max(abs(r2["radius_margin"]), mp.mpf(10) ** -300))
    return worst


# ---------------------------------------------------------------------------------------------
# L1 norm: float64 sum with rigorous error and tail bounds
# ---------------------------------------------------------------------------------------------

U = 2.0**-53
L1_CHUNK = 4096
L1_BLOCK = 32
L1_MAX = 1 << 28
L1_REL_GOAL = 1e-13
L1_MAX_RUNS = 200000


def analytic_tail(half, r, q0, goal):
    """sum_{q >= q0} |h[q+1]|, h[q+1] = sum_i w_i Re(r_i p_i^q), as an interval, once one mode
    (a real pole or a conjugate pair) has the largest radius alone; None when it cannot be
    done to `goal` (absolute) yet.

    Real dominant pole p: when |r_d| |p|^q0 exceeds sum of the other terms' magnitudes at q0 it
    does for every later q (the others' radii are smaller), so h keeps its sign (p > 0) or
    alternates it (p < 0) and the tail is exactly |sum_i w_i Re(r_i p_i^q0 / (1 -+ p_i))|.
    Dominant pair p = rho e^{i theta}: sum |2 Re(r p^q)| over the runs of constant sign of
    cos(theta q + arg r) (each run a geometric sum, exact), plus or minus the other modes'
    tail bound sum_i w_i |r_i| |p_i|^q0 / (1 - |p_i|)."""
    rad = [abs(p) for p, _ in half]
    d = max(range(len(half)), key=lambda i: rad[i])
    if any(i != d and rad[i] >= rad[d] for i in range(len(half))):
        return None
    pd, wd = half[d]
    rd = r[d]
    others = [i for i in range(len(half)) if i != d]
    if pd.imag == 0:
        lead = abs(rd) * rad[d] ** q0
        if lead <= mp.fsum(half[i][1] * abs(r[i]) * rad[i] ** q0 for i in others):
            return None
        sgn = 1 if pd.real > 0 else -1
        t = abs(mp.fsum(w * (r[i] * p**q0 / (1 - sgn * p)).real for i, (p, w) in enumerate(half)))
        return t, t
    rest = mp.fsum(half[i][1] * abs(r[i]) * rad[i] ** q0 / (1 - rad[i]) for i in others)
    if rest > goal:
        return None
    theta = mp.arg(pd)
    phi = mp.arg(rd)
    m = mp.ceil((theta * q0 + phi - mp.pi / 2) / mp.pi)
    a = q0
    pw = pd**q0
    powers = {}
    total = mp.mpf(0)
    for _ in range(L1_MAX_RUNS):
        b = int(mp.ceil((mp.pi / 2 + m * mp.pi - phi) / theta))
        b = max(b, a)
        n = b - a
        if n not in powers:
            powers[n] = pd**n
        total += abs(wd * (rd * pw * (1 - powers[n]) / (1 - pd)).real)
        pw *= powers[n]
        a = b
        m += 1
        remaining = wd * abs(rd) * rad[d] ** a / (1 - rad[d])
        if remaining <= goal * mp.mpf("1e-3"):
            return total - rest, total + rest + remaining
    return None


def l1_norms(m: Modal):
    """Per output/input pair: (lower, upper, samples summed, estimate). h[0] = D; h[q+1] =
    sum_i c_i b_i p_i^q. Chunks of L1_CHUNK samples: p_i^(chunk start) and p_i^j (j < chunk)
    come from mpmath rounded once, so each float sample carries at most
    gamma * sum_i |r_i| |p_i|^q error, gamma = 2 (n + 8) u; the pairwise sum adds
    (log2(chunk) + 2) u of the sum; the tail beyond N is at most
    sum_i |r_i| |p_i|^N / (1 - |p_i|), or is summed analytically once one mode dominates
    (`analytic_tail`). The same pass checks H2^2 against D^2 + sum h^2 (the impulse energy)."""
    p_out, m_in = len(m.d), len(m.d[0])
    half = [(pi, 1 if pi.imag == 0 else 2) for pi, _, _ in m.modes if pi.imag >= 0]
    bc = [(b, c) for pi, b, c in m.modes if pi.imag >= 0]
    n = len(half)
    pairs = [(o, j) for o in range(p_out) for j in range(m_in)]
    rmp = [[c[o] * b[j] for (b, c) in bc] for (o, j) in pairs]
    res = np.array([[complex(x) for x in row] for row in rmp], dtype=complex).reshape(len(pairs), n)
    wts = np.array([float(w) for _, w in half])
    absr = [[abs(x) for x in row] for row in rmp]
    rad = [abs(pi) for (pi, _) in half]
    beta = np.zeros((n, L1_CHUNK), dtype=complex)
    for i, (pi, _) in enumerate(half):
        x = mp.mpc(1)
        for j in range(L1_CHUNK):
            beta[i, j] = complex(x)
            x *= pi
    pc = [pi**L1_CHUNK for (pi, _) in half]
    gamma = 2 * (n + 8) * U
    sums = [[] for _ in pairs]
    energy = [[] for _ in pairs]
    hmax = [0.0] * len(pairs)
    start = [mp.mpc(1)] * n
    q0 = 0
    d0 = [abs(float(m.d[o][j])) for (o, j) in pairs]
    done = [None] * len(pairs)

    def tail_bound(k, q):
        return mp.fsum(half[i][1] * absr[k][i] * rad[i] ** q / (1 - rad[i]) for i in range(n))

    while True:
        alpha = np.zeros((len(pairs), L1_BLOCK, n), dtype=complex)
        for b in range(L1_BLOCK):
            for i in range(n):
                alpha[:, b, i] = res[:, i] * complex(start[i])
                start[i] *= pc[i]
        if n:
            h = np.real((alpha * wts).reshape(len(pairs) * L1_BLOCK, n) @ beta)
        else:
            h = np.zeros((len(pairs) * L1_BLOCK, L1_CHUNK))
        h = h.reshape(len(pairs), L1_BLOCK * L1_CHUNK)
        for k in range(len(pairs)):
            if done[k] is None:
                hk = h[k].reshape(L1_BLOCK, L1_CHUNK)
                sums[k].extend(np.sum(np.abs(hk), axis=1).tolist())
                energy[k].extend(np.sum(hk * hk, axis=1).tolist())
                hmax[k] = max(hmax[k], float(np.max(np.abs(hk))))
        q0 += L1_BLOCK * L1_CHUNK
        for k in range(len(pairs)):
            if done[k] is not None:
                continue
            part = d0[k] + math.fsum(sums[k])
            goal = L1_REL_GOAL * max(part, 1e-300)
            tl = tail_bound(k, q0)
            bulk = mp.fsum(half[i][1] * absr[k][i] * (1 - rad[i] ** q0) / (1 - rad[i]) for i in range(n))
            err = gamma * bulk + (math.log2(L1_CHUNK) + 2) * U * part * 1.01 + U * d0[k]
            if n == 0 or tl <= goal:
                done[k] = (part - err, part + err + tl, q0, "sum", tl)
            elif q0 >= L1_MAX or q0 % (L1_BLOCK * L1_CHUNK * 8) == 0:
                at = analytic_tail(half, rmp[k], q0, goal)
                if at is not None:
                    done[k] = (part - err + at[0], part + err + at[1], q0, "analytic", tl)
                elif q0 >= L1_MAX:
                    done[k] = (part - err, part + err + tl, q0, "bound", tl)
        if all(x is not None for x in done):
            break
    out = {}
    h2 = h2_norms(m)
    for k, (o, j) in enumerate(pairs):
        lo, hi, q, how, tl = done[k]
        # the impulse energy against the closed-form H2 (only when the sum reached the tail)
        if how == "sum":
            e = mp.mpf(float(m.d[o][j])) ** 2 + math.fsum(energy[k])
            tol = 4 * (hi - lo + tl) * (hmax[k] + abs(float(m.d[o][j]))) + mp.mpf("1e-12") * h2[o][j] ** 2
            if abs(h2[o][j] ** 2 - e) > tol:
                raise RefError(f"H2^2 {mp.nstr(h2[o][j]**2, 12)} != impulse energy {mp.nstr(e, 12)}")
        out[(o, j)] = (float(lo), float(hi), q, float((lo + hi) / 2), how)
    return out

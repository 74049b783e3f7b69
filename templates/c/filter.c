/*
{%- for l in v.header_lines %}
 * {{ l }}
{%- endfor %}
 *
 * Arithmetic: every sum is exact in an unsigned accumulator of its width class
 * (wrap-around is defined in C; the design proves the exact sum fits), mapped back to
 * signed by qf_s32/qf_s64 without undefined or implementation-defined behaviour. Right
 * shifts of negative values are done on the complement, so they round toward minus
 * infinity on any compiler. No floating point.
 */
#include "{{ v.name }}.h"

/* ---- helpers (static inline: constant arguments fold at -O1 and above) ---- */

{%- if v.h.mul32 %}

/* Unsigned products: `1u *` keeps them unsigned even where int is wider than the type. */
static inline uint32_t qf_mul32(uint32_t a, uint32_t b)
{
    return (uint32_t)(1u * a * b);
}
{%- endif %}
{%- if v.h.s32 %}

/* The signed value of a 32-bit two's complement pattern. */
static inline int32_t qf_s32(uint32_t u)
{
    return u <= (uint32_t)INT32_MAX ? (int32_t)u : -(int32_t)(uint32_t)~u - 1;
}
{%- endif %}
{%- if v.h.mul64 %}

/* Unsigned product modulo 2^64 (`1u *` keeps it unsigned even where int is wider). */
static inline uint64_t qf_mul64(uint64_t a, uint64_t b)
{
    return (uint64_t)(1u * a * b);
}
{%- endif %}
{%- if v.h.smul32 %}

/* The exact product of two int32_t values (|a * b| <= 2^62: no overflow). */
static inline int64_t qf_smul32(int32_t a, int32_t b)
{
    return (int64_t)a * b;
}
{%- endif %}
{%- if v.h.s64 %}

/* The signed value of a 64-bit two's complement pattern. */
static inline int64_t qf_s64(uint64_t u)
{
    return u <= (uint64_t)INT64_MAX ? (int64_t)u : -(int64_t)(uint64_t)~u - 1;
}
{%- endif %}
{%- if v.h.asr64 %}

/* x >> s rounding toward minus infinity (floor), for every x and s. */
static inline int64_t qf_asr64(int64_t x, unsigned s)
{
    if (s > 63u) {
        return x < 0 ? -1 : 0;
    }
    if (x >= 0) {
        return (int64_t)((uint64_t)x >> s);
    }
    return -(int64_t)((uint64_t)~(uint64_t)x >> s) - 1;
}
{%- endif %}
{%- if v.h.sat64 %}

/* Clamp to [lo, hi]. */
static inline int64_t qf_sat64(int64_t x, int64_t lo, int64_t hi)
{
    return x < lo ? lo : (x > hi ? hi : x);
}
{%- endif %}
{%- if v.h.wrap_s %}

/* The low w bits of u as a signed w-bit code (1 <= w <= 64). */
static inline int64_t qf_wrap_s(uint64_t u, unsigned w)
{
    uint64_t mask;
    uint64_t m;
    if (w >= 64u) {
        return qf_s64(u);
    }
    mask = (UINT64_C(1) << w) - 1u;
    m = u & mask;
    if ((m >> (w - 1u)) != 0u) {
        return -(int64_t)((uint64_t)~m & mask) - 1;
    }
    return (int64_t)m;
}
{%- endif %}
{%- if v.h.wrap_u %}

/* The low w bits of u as an unsigned w-bit code (1 <= w <= 63). */
static inline int64_t qf_wrap_u(uint64_t u, unsigned w)
{
    return (int64_t)(u & ((UINT64_C(1) << w) - 1u));
}
{%- endif %}
{%- if v.h.shl64 %}

/* The low 64 bits of x << l, for every l. */
static inline uint64_t qf_shl64(int64_t x, unsigned l)
{
    return l > 63u ? 0u : (uint64_t)x << l;
}
{%- endif %}
{%- if v.h.shl_sat64 %}

/* x << l clamped to [lo, hi]: lo_t = ceil(lo / 2^l), hi_t = floor(hi / 2^l). */
static inline int64_t qf_shl_sat64(int64_t x, unsigned l, int64_t lo_t, int64_t hi_t,
                                   int64_t lo, int64_t hi)
{
    if (x < lo_t) {
        return lo;
    }
    if (x > hi_t) {
        return hi;
    }
    return qf_s64(qf_shl64(x, l));
}
{%- endif %}
{%- if v.h.i128 %}

/* ---- two-word signed integers for accumulators wider than 64 bits ---- */

/* A 128-bit two's complement value: hi:lo. */
typedef struct {
    uint64_t lo;
    uint64_t hi;
} qf_i128;
{%- if v.h.i128_make %}

static inline qf_i128 qf_i128_make(uint64_t hi, uint64_t lo)
{
    qf_i128 r;
    r.lo = lo;
    r.hi = hi;
    return r;
}
{%- endif %}
{%- if v.h.i128_from %}

/* Sign extension of x. */
static inline qf_i128 qf_i128_from(int64_t x)
{
    return qf_i128_make(x < 0 ? ~UINT64_C(0) : 0u, (uint64_t)x);
}
{%- endif %}
{%- if v.h.i128_add %}

/* a + b modulo 2^128. */
static inline qf_i128 qf_i128_add(qf_i128 a, qf_i128 b)
{
    qf_i128 r;
    r.lo = a.lo + b.lo;
    r.hi = a.hi + b.hi + (r.lo < a.lo ? 1u : 0u);
    return r;
}
{%- endif %}
{%- if v.h.i128_mul %}

/* The exact signed product a * b (64 x 64 -> 128 bits) from 32-bit halves. */
static inline qf_i128 qf_i128_mul(int64_t a, int64_t b)
{
    const uint64_t ua = (uint64_t)a;
    const uint64_t ub = (uint64_t)b;
    const uint64_t a0 = ua & UINT64_C(0xffffffff);
    const uint64_t a1 = ua >> 32;
    const uint64_t b0 = ub & UINT64_C(0xffffffff);
    const uint64_t b1 = ub >> 32;
    const uint64_t p00 = qf_mul64(a0, b0);
    const uint64_t p01 = qf_mul64(a0, b1);
    const uint64_t p10 = qf_mul64(a1, b0);
    const uint64_t p11 = qf_mul64(a1, b1);
    const uint64_t mid = (p00 >> 32) + (p01 & UINT64_C(0xffffffff)) + (p10 & UINT64_C(0xffffffff));
    qf_i128 r;
    r.lo = (mid << 32) | (p00 & UINT64_C(0xffffffff));
    r.hi = p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
    /* unsigned -> signed: subtract 2^64 * b if a < 0, 2^64 * a if b < 0 */
    if (a < 0) {
        r.hi -= ub;
    }
    if (b < 0) {
        r.hi -= ua;
    }
    return r;
}
{%- endif %}
{%- if v.h.i128_shl %}

/* a << n modulo 2^128. */
static inline qf_i128 qf_i128_shl(qf_i128 a, unsigned n)
{
    if (n == 0u) {
        return a;
    }
    if (n < 64u) {
        return qf_i128_make((a.hi << n) | (a.lo >> (64u - n)), a.lo << n);
    }
    if (n < 128u) {
        return qf_i128_make(a.lo << (n - 64u), 0u);
    }
    return qf_i128_make(0u, 0u);
}
{%- endif %}
{%- if v.h.i128_asr %}

/* a >> n rounding toward minus infinity (unsigned shifts plus sign fill), for every n. */
static inline qf_i128 qf_i128_asr(qf_i128 a, unsigned n)
{
    const uint64_t fill = (a.hi >> 63) != 0u ? ~UINT64_C(0) : 0u;
    if (n == 0u) {
        return a;
    }
    if (n < 64u) {
        return qf_i128_make((a.hi >> n) | (fill << (64u - n)), (a.lo >> n) | (a.hi << (64u - n)));
    }
    if (n == 64u) {
        return qf_i128_make(fill, a.hi);
    }
    if (n < 128u) {
        return qf_i128_make(fill, (a.hi >> (n - 64u)) | (fill << (128u - n)));
    }
    return qf_i128_make(fill, fill);
}
{%- endif %}
{%- if v.h.i128_lt %}

/* Signed a < b. */
static inline int qf_i128_lt(qf_i128 a, qf_i128 b)
{
    const uint64_t sign = UINT64_C(1) << 63;
    if (a.hi != b.hi) {
        return (a.hi ^ sign) < (b.hi ^ sign);
    }
    return a.lo < b.lo;
}
{%- endif %}
{%- if v.h.i128_sat %}

/* a clamped to [lo, hi]. */
static inline int64_t qf_i128_sat(qf_i128 a, int64_t lo, int64_t hi)
{
    if (qf_i128_lt(a, qf_i128_from(lo))) {
        return lo;
    }
    if (qf_i128_lt(qf_i128_from(hi), a)) {
        return hi;
    }
    return qf_s64(a.lo);
}
{%- endif %}
{%- if v.h.i128_shl_sat %}

/* a << l clamped to [lo, hi]: lo_t = ceil(lo / 2^l), hi_t = floor(hi / 2^l). */
static inline int64_t qf_i128_shl_sat(qf_i128 a, unsigned l, int64_t lo_t, int64_t hi_t,
                                      int64_t lo, int64_t hi)
{
    if (qf_i128_lt(a, qf_i128_from(lo_t))) {
        return lo;
    }
    if (qf_i128_lt(qf_i128_from(hi_t), a)) {
        return hi;
    }
    return qf_s64(qf_shl64(qf_s64(a.lo), l));
}
{%- endif %}
{%- endif %}

/* ---- coefficients: raw codes (value = raw * 2^-frac) ---- */
{%- for k in v.coefs %}
static const {{ k.ctype }} {{ k.ident }} = {{ k.literal }}; /* {{ k.comment }} */
{%- endfor %}
{%- for u in v.unused_coefs %}
/* {{ u }} */
{%- endfor %}

void {{ v.name }}_init({{ v.name }}_state *s)
{
{%- for st in v.states %}
    s->{{ st.field }} = 0;
{%- endfor %}
{%- if v.no_state %}
    s->unused = 0;
{%- endif %}
}

void {{ v.name }}_step({{ v.name }}_state *s, const {{ v.port_t }} in[{{ v.upper }}_N_IN],
        {{ v.port_t }} out[{{ v.upper }}_N_OUT])
{
{%- for p in v.used_inputs %}
    const {{ p.ctype }} {{ p.local }} = ({{ p.ctype }})in[{{ p.index }}]; /* {{ p.name }}: {{ p.format }} */
{%- endfor %}
{%- for sm in v.sums %}
{{ "" }}
{%- for c in sm.comment %}
    /* {{ c }} */
{%- endfor %}
    {{ sm.acc_ty }} {{ sm.acc }} = {{ sm.acc_init }};{% match sm.half_note %}{% when Some with (k) %} /* + 2^{{ k }}: round half up */{% when None %}{% endmatch %}
{%- for t in sm.terms %}
{%- match t.op %}
{%- when TermOp::Add with (e) %}
    {{ sm.acc }} += {{ e }}; /* {{ t.why }} */
{%- when TermOp::Call with (f, e) %}
    {{ sm.acc }} = {{ f }}({{ sm.acc }}, {{ e }}); /* {{ t.why }} */
{%- when TermOp::Zero %}
    /* {{ t.why }} */
{%- endmatch %}
{%- endfor %}
    {% match sm.store_ty %}{% when Some with (ct) %}const {{ ct }} {% when None %}{% endmatch %}{{ sm.dest }} = ({{ sm.cast }}){{ sm.q }};
{%- endfor %}
{%- if v.void_in %}
    (void)in; /* no sum reads an input */
{%- endif %}
{%- if v.no_state %}
    (void)s; /* no state */
{%- endif %}
{%- for l in v.unread_signals %}
    (void){{ l }}; /* signal written but read by no sum */
{%- endfor %}

    /* all states update together, from the old state */
{%- for st in v.states %}
    s->{{ st.field }} = {{ st.next }};
{%- endfor %}
}

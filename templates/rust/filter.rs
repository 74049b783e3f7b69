{% for l in v.header_lines -%}
//! {{ l }}
{% endfor -%}
//!
//! `{{ v.name }}`: bit-true fixed-point filter ({{ v.realization }} realization, {{ v.architecture }}).
//! `no_std` compatible: only `core`, no allocation, no floating point.
//!
//! Arithmetic: every value is stored in the narrowest signed integer holding its format;
//! every sum is exact in a signed accumulator of its width class (`i32`, `i64`, `i128`): the
//! design proves the exact sum and every partial sum fit it, so no operation overflows (a
//! build with `-C overflow-checks=on` panics if one did). `>>` on signed integers rounds
//! toward minus infinity. Raw codes: a value is `raw * 2^-frac` of its format.
//!
//! Typed port conversions with the `fixed` crate are behind `feature = "fixed"`.

/// Number of input ports (`inputs[]`, spec order):
{%- for p in v.inputs %}
/// `inputs[{{ p.index }}]` = {{ p.name }} ({{ p.format }})
{%- endfor %}
pub const N_IN: usize = {{ v.n_in }};

/// Number of output ports (`step`'s result, spec order):
{%- for p in v.outputs %}
/// `out[{{ p.index }}]` = {{ p.name }} ({{ p.format }})
{%- endfor %}
pub const N_OUT: usize = {{ v.n_out }};

/// Raw port codes: {{ v.port_why }}.
pub type Port = {{ v.port_ty }};

/// Input port names (CSV header), spec order.
pub const INPUT_NAMES: [&str; N_IN] = [{% for p in v.inputs %}"{{ p.name }}"{% if !loop.last %}, {% endif %}{% endfor %}];

/// Output port names (CSV header), spec order.
pub const OUTPUT_NAMES: [&str; N_OUT] = [{% for p in v.outputs %}"{{ p.name }}"{% if !loop.last %}, {% endif %}{% endfor %}];

/// Smallest code of each input's format.
pub const INPUT_MIN: [i64; N_IN] = [{% for p in v.inputs %}{{ p.min }}{% if !loop.last %}, {% endif %}{% endfor %}];

/// Largest code of each input's format.
pub const INPUT_MAX: [i64; N_IN] = [{% for p in v.inputs %}{{ p.max }}{% if !loop.last %}, {% endif %}{% endfor %}];

// ---- coefficients: raw codes (value = raw * 2^-frac) ----
{%- for k in v.coefs %}

/// {{ k.doc }}
pub const {{ k.ident }}: {{ k.ty }} = {{ k.raw }};
{%- endfor %}
{%- for u in v.unused_coefs %}
// {{ u }}
{%- endfor %}

/// The filter state: the raw code of every state register.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Filter {
{%- for st in v.states %}
    /// {{ st.doc }}
    pub {{ st.field }}: {{ st.ty }},
{%- endfor %}
}
{%- if v.wrap_s %}

/// The low `w` bits of `x` as a signed `w`-bit code (1 <= w <= 64).
#[inline(always)]
const fn wrap_s(x: i64, w: u32) -> i64 {
    (x << (64 - w)) >> (64 - w)
}
{%- endif %}
{%- if v.wrap_u %}

/// The low `w` bits of `x` as an unsigned `w`-bit code (1 <= w <= 63).
#[inline(always)]
const fn wrap_u(x: i64, w: u32) -> i64 {
    x & ((1i64 << w) - 1)
}
{%- endif %}

impl Filter {
    /// The zero state (the model's initial state).
    pub const fn new() -> Filter {
        Filter {
{%- for st in v.states %}
            {{ st.field }}: 0,
{%- endfor %}
        }
    }

    /// Back to the zero state.
    pub fn reset(&mut self) {
        *self = Filter::new();
    }

    /// One sample: `inputs` holds raw input codes (each within its format: checked in
    /// debug builds), the result the raw output codes; the state advances. Bit-exact with
    /// the qforge model.
    #[inline]
    pub fn step(&mut self, inputs: &[Port; N_IN]) -> [Port; N_OUT] {
{%- for p in v.inputs %}
        debug_assert!(
            (INPUT_MIN[{{ p.index }}]..=INPUT_MAX[{{ p.index }}]).contains(&(inputs[{{ p.index }}] as i64)),
            "input {{ p.name }} outside {{ p.format }}"
        );
{%- endfor %}
{%- for p in v.used_inputs %}
        let {{ p.local }}: {{ p.ty }} = inputs[{{ p.index }}] as {{ p.ty }}; // {{ p.name }}: {{ p.format }}
{%- endfor %}
{%- if v.void_in %}
        let _ = inputs; // no sum reads an input
{%- endif %}
        let mut out: [Port; N_OUT] = [0; N_OUT];
{%- for sm in v.sums %}
{{ "" }}
{%- for c in sm.comment %}
        // {{ c }}
{%- endfor %}
        let {{ sm.acc }}: {{ sm.acc_ty }} =
{%- match sm.half %}{% when Some with ((h, k)) %} {{ h }} // + 2^{{ k }}: round half up{% when None %}{% endmatch %}
{%- if sm.empty %} 0{% endif %}
{%- for t in sm.terms %}
{%- match t.kind %}
{%- when TermKind::Product with (k, x, sh) %}
            {% if !t.lead %}+ {% endif %}{% if sh.clone() > 0 %}(({{ sm.acc_ty }}::from({{ k }}) * {{ sm.acc_ty }}::from({{ x }})) << {{ sh }}){% else %}{{ sm.acc_ty }}::from({{ k }}) * {{ sm.acc_ty }}::from({{ x }}){% endif %} // {{ t.why }}
{%- when TermKind::Product64 with (k, x, sh) %}
            {% if !t.lead %}+ {% endif %}{% if sh.clone() > 0 %}(i128::from(i64::from({{ k }}) * i64::from({{ x }})) << {{ sh }}){% else %}i128::from(i64::from({{ k }}) * i64::from({{ x }})){% endif %} // {{ t.why }}
{%- when TermKind::Plain with (x, sh) %}
            {% if !t.lead %}+ {% endif %}{% if sh.clone() > 0 %}({{ sm.acc_ty }}::from({{ x }}) << {{ sh }}){% else %}{{ sm.acc_ty }}::from({{ x }}){% endif %} // {{ t.why }}
{%- when TermKind::Zero %}
            // {{ t.why }}
{%- endmatch %}
{%- endfor %}
        ;
{%- match sm.shift %}
{%- when ShiftKind::Right with (by) %}
        let {{ sm.q }}: {{ sm.q_ty }} = {{ sm.acc }} >> {{ by }}; // {{ sm.shift_why }}
{%- when ShiftKind::Exact %}
        let {{ sm.q }}: {{ sm.q_ty }} = {{ sm.acc }}; // {{ sm.shift_why }}
{%- when ShiftKind::Left with (by) %}
        let {{ sm.q }}: {{ sm.q_ty }} = {{ sm.q_ty }}::from({{ sm.acc }}) << {{ by }}; // {{ sm.shift_why }}
{%- endmatch %}
        {% match sm.let_ty %}{% when Some with (ty) %}let {{ sm.dest }}: {{ ty }}{% when None %}{{ sm.dest }}{% endmatch %} =
{%- match sm.store %}
{%- when StoreKind::Saturate with (lo, hi) %}
{%- match lo %}{% when Some with (m) %} if {{ sm.q }} < {{ m }} {
            {{ m }}
        } else{% when None %}{% endmatch %}
{%- match hi %}{% when Some with (m) %} if {{ sm.q }} > {{ m }} {
            {{ m }}
        } else{% when None %}{% endmatch %}
{%- if lo.is_some() || hi.is_some() %} {
            {{ sm.q }} as {{ sm.store_ty }}
        }; // saturate to {{ sm.store_ty }}
{%- else %} {{ sm.q }} as {{ sm.store_ty }}; // saturate: the value cannot leave the format
{%- endif %}
{%- when StoreKind::WrapSigned with (w) %} wrap_s({{ sm.q }} as i64, {{ w }}) as {{ sm.store_ty }}; // wrap: the low {{ w }} bits
{%- when StoreKind::WrapUnsigned with (w) %} wrap_u({{ sm.q }} as i64, {{ w }}) as {{ sm.store_ty }}; // wrap: the low {{ w }} bits
{%- when StoreKind::Fits %} {{ sm.q }} as {{ sm.store_ty }}; // the value fits the format
{%- endmatch %}
{%- endfor %}
{%- for l in v.unread_signals %}
        let _ = {{ l }}; // signal written but read by no sum
{%- endfor %}

        // all states update together, from the old state
{%- for st in v.states %}
        self.{{ st.field }} = {{ st.next }};
{%- endfor %}
        out
    }
}

/// Typed port conversions with the `fixed` crate (a value is `raw * 2^-frac`).
#[cfg(feature = "fixed")]
pub mod typed {
{%- if v.fixed_ok %}
    use fixed::types::extra::{ {%- for u in v.fixed_fracs %}{{ u }}{% if !loop.last %}, {% endif %}{% endfor -%} };
    use fixed::{ {%- for t in v.fixed_types %}{{ t }}{% if !loop.last %}, {% endif %}{% endfor -%} };

    /// The inputs as `fixed` numbers, spec order.
    pub type Inputs = ({% for p in v.inputs %}{{ p.fixed.as_deref().unwrap_or("") }}{% if !loop.last %}, {% else if loop.index == 1 %},{% endif %}{% endfor %});

    /// The outputs as `fixed` numbers, spec order.
    pub type Outputs = ({% for p in v.outputs %}{{ p.fixed.as_deref().unwrap_or("") }}{% if !loop.last %}, {% else if loop.index == 1 %},{% endif %}{% endfor %});

    /// The raw input codes of `x`; `None` when a value lies outside its port's format.
    pub fn to_raw(x: Inputs) -> Option<[super::Port; super::N_IN]> {
        let raw = [{% for p in v.inputs %}x.{{ p.index }}.to_bits() as i64{% if !loop.last %}, {% endif %}{% endfor %}];
        let mut codes = [0; super::N_IN];
        for k in 0..super::N_IN {
            if !(super::INPUT_MIN[k]..=super::INPUT_MAX[k]).contains(&raw[k]) {
                return None;
            }
            codes[k] = raw[k] as super::Port;
        }
        Some(codes)
    }

    /// The outputs of raw output codes.
    pub fn from_raw(y: &[super::Port; super::N_OUT]) -> Outputs {
        ({% for p in v.outputs %}<{{ p.fixed.as_deref().unwrap_or("") }}>::from_bits(y[{{ p.index }}] as _){% if !loop.last %}, {% else if loop.index == 1 %},{% endif %}{% endfor %})
    }

    impl super::Filter {
        /// One sample in `fixed` numbers; `None` (and no step) when an input lies outside
        /// its port's format.
        pub fn step_fixed(&mut self, x: Inputs) -> Option<Outputs> {
            let codes = to_raw(x)?;
            Some(from_raw(&self.step(&codes)))
        }
    }
{%- else %}
    // No typed conversions: {{ v.fixed_why }}.
{%- endif %}
}

/*
{%- for l in v.header_lines %}
 * {{ l }}
{%- endfor %}
 *
 * {{ v.name }}: bit-true fixed-point filter ({{ v.realization }} realization).
 * C99, <stdint.h> only, no dynamic memory, no floating point.
 */
#ifndef {{ v.upper }}_H
#define {{ v.upper }}_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Number of input ports (in[], spec order):
{%- for p in v.inputs %}
 *   in[{{ p.index }}] = {{ p.name }} ({{ p.format }})
{%- endfor %}
 */
#define {{ v.upper }}_N_IN {{ v.n_in }}

/* Number of output ports (out[], spec order):
{%- for p in v.outputs %}
 *   out[{{ p.index }}] = {{ p.name }} ({{ p.format }})
{%- endfor %}
 */
#define {{ v.upper }}_N_OUT {{ v.n_out }}

/* Raw port codes: {{ v.port_why }}. */
typedef {{ v.port_ctype }} {{ v.port_t }};

/* Filter state: the raw code of every state register. */
typedef struct {
{%- for st in v.states %}
    {{ st.ctype }} {{ st.field }}; /* {{ st.comment }} */
{%- endfor %}
{%- if v.no_state %}
    int32_t unused; /* no state: a placeholder (C forbids empty structs) */
{%- endif %}
} {{ v.name }}_state;

/* Zero state (the model's initial state). */
void {{ v.name }}_init({{ v.name }}_state *s);

/* One sample: in[] holds raw input codes (each within its format), out[] receives the raw
 * output codes; s advances to the next state. Bit-exact with the qforge model. */
void {{ v.name }}_step({{ v.name }}_state *s, const {{ v.port_t }} in[{{ v.upper }}_N_IN],
        {{ v.port_t }} out[{{ v.upper }}_N_OUT]);

#ifdef __cplusplus
}
#endif

#endif /* {{ v.upper }}_H */

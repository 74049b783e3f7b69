{% for l in header -%}
// {{ l }}
{% endfor -%}
//
// {{ top }}: place-and-route wrapper of `{{ core }}` (hdl/{{ core }}.v), written by `qforge synth`.
// Not part of the design: it exists only to measure the core's fmax with {{ placer }} on an
// {{ part }}, which has {{ user_ios }} user I/Os; the core has {{ port_bits }} port bits. This module
// serializes the data ports: a shift register fed by pin `sin` is copied into registers that
// drive the core's data inputs when `en` is high, and the core's data outputs are loaded into a
// shift register (when the core's `valid` is high) that shifts out of pin `sout`. `rst`, `en` and
// the core's control outputs are registered too. Every core port is driven by or feeds a
// register of this module, so the clock's fmax that the placer reports is the core's.
// Data inputs, most significant first: {{ data_in }} ({{ w_in }} bits).
// Data outputs, most significant first: {{ data_out }} ({{ w_out }} bits).

module {{ top }} (
{%- for p in pins %}
    {{ "{:<20}"|format(p.decl) }}// {{ p.comment }}
{%- endfor %}
);
{%- if w_in > 0 %}
    localparam integer W_IN = {{ w_in }};
{%- endif %}
{%- if w_out > 0 %}
    localparam integer W_OUT = {{ w_out }};
{%- endif %}

    reg rst_q;
    reg en_q;
{%- if w_in > 0 %}
    reg [W_IN-1:0] in_sr;  // serial-to-parallel shift register
    reg [W_IN-1:0] in_q;   // the core's data inputs
{%- endif %}
{%- if w_out > 0 %}
    wire [W_OUT-1:0] core_out;
    reg [W_OUT-1:0] out_sr;  // parallel-to-serial shift register
{%- endif %}
{%- for c in ctl_out %}
    wire core_{{ c }};
{%- endfor %}

    always @(posedge clk) begin
        rst_q <= rst;
        en_q <= en;
{%- if w_in == 1 %}
        in_sr <= sin;
        if (en) in_q <= in_sr;
{%- else if w_in > 1 %}
        in_sr <= {in_sr[W_IN-2:0], sin};
        if (en) in_q <= in_sr;
{%- endif %}
{%- for c in ctl_out %}
        {{ c }} <= core_{{ c }};
{%- endfor %}
{%- if w_out > 0 %}
{%- if has_valid %}
        if (core_valid) out_sr <= core_out;
        else out_sr <= {% if w_out == 1 %}1'b0{% else %}{out_sr[W_OUT-2:0], 1'b0}{% endif %};
{%- else %}
        out_sr <= core_out;
{%- endif %}
{%- endif %}
    end
{%- if w_out > 0 %}

    assign sout = out_sr[W_OUT-1];
{%- endif %}

    {{ core }} core (
        .clk(clk),
        .rst(rst_q),
        .en(en_q){% for c in conns %},
        .{{ c.port }}({{ c.net }}){% endfor %}
    );
endmodule

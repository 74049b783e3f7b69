{% for l in header -%}
// {{ l }}
{% endfor -%}
//
// Parallel datapath: one input sample per clock (en), outputs and the next state loaded
// at the accepting edge (latency 1). Every width below is fixed by the design; they are
// localparams on purpose (a parameter override would break the match with the model).
`default_nettype none

module {{ name }} (
{%- for p in ports %}
    {{ p.dir }} {{ p.ty }}{{ p.name }}{% if !loop.last %},{% endif %}  // {{ p.comment }}
{%- endfor %}
);

    // ---- widths of ports, states and signals ----
{%- for w in widths %}
    localparam {{ w.ty }} {{ w.name }} = {{ w.value }};  // {{ w.comment }}
{%- endfor %}

    // ---- coefficients (raw codes; value = raw * 2^-frac) ----
{%- for c in coefs %}
    localparam {{ c.ty }} {{ c.name }} = {{ c.value }};  // {{ c.comment }}
{%- endfor %}

    // ---- state registers ----
{%- for r in regs %}
    {{ r.kind }} {{ r.ty }}{{ r.name }}{% match r.init %}{% when Some with (e) %} = {{ e }}{% when None %}{% endmatch %};  // {{ r.comment }}
{%- endfor %}
{% for s in sums %}
    // ---- {% for h in s.heading %}{% if !loop.first %}
    //      {% endif %}{{ h }}{% endfor %}
{%- for p in s.params %}
    localparam {{ p.ty }} {{ p.name }} = {{ p.value }};  // {{ p.comment }}
{%- endfor %}
{%- for w in s.wires %}
    {{ w.kind }} {{ w.ty }}{{ w.name }}{% match w.init %}{% when Some with (e) %} = {{ e }}{% when None %}{% endmatch %};  // {{ w.comment }}
{%- endfor %}
{% endfor %}
    // ---- registers: reset, then one sample per accepting edge ----
    always @(posedge clk) begin
        if (rst) begin
{%- for r in resets %}
            {{ r.lhs }} <= {{ r.rhs }};
{%- endfor %}
            valid <= 1'b0;
        end else begin
            valid <= en;
            if (en) begin
{%- for l in loads %}
                {{ l.lhs }} <= {{ l.rhs }};
{%- endfor %}
            end
        end
    end
{%- match unused %}{% when Some with (bits) %}

    // Bits the arithmetic discards by design (wrapped high bits, operands no sum reads).
    // verilator lint_off UNUSEDSIGNAL
    wire unused = &{{ bits }};
    // verilator lint_on UNUSEDSIGNAL
{%- when None %}{% endmatch %}

endmodule

`default_nettype wire

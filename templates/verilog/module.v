{% for l in header -%}
// {{ l }}
{% endfor -%}
//
// Parallel datapath: one input sample per clock (en), outputs and the next state loaded
// at the accepting edge (latency 1). Every width below is fixed by the design; they are
// localparams on purpose (a parameter override would break the match with the model).
{%- match tdm %}{% when Some with (t) %}
// TDM core: C = {{ t.channels }} channels share this one datapath (the same sums, bit for bit, as
// the single-channel core); each channel has its own copy of every state register, in a
// memory of C entries read at the sample's channel ch (asynchronous read: registers or
// distributed RAM) and written back at the accepting edge. Every channel is an independent
// filter: any order of channels, back to back or not. After rst (and at power-up) the C
// copies are zeroed one channel per clock (C clocks, ready low; en is ignored meanwhile).
{%- when None %}{% endmatch %}
`default_nettype none

module {{ name }} (
{%- for p in ports %}
    {{ p.dir }} {{ p.ty }}{{ p.name }}{% if !loop.last %},{% endif %}  // {{ p.comment }}
{%- endfor %}
);

    // ---- widths of ports, states and signals ----
{%- match tdm %}{% when Some with (t) %}
    localparam integer CHANNELS = {{ t.channels }};  // C, the channels served
    localparam integer CH_W = {{ t.ch_w }};  // bits of a channel id 0 .. C-1
    localparam [CH_W-1:0] LAST_CH = {{ t.ch_w }}'d{{ t.channels - 1 }};
    localparam [CH_W-1:0] CH_ONE = {{ t.ch_w }}'d1;
{%- when None %}{% endmatch %}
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
{%- match tdm %}{% when Some with (t) %}
    // ---- channel memories: zeroed after rst one channel per clock, then each accepted
    // sample writes its channel's next state ----
    reg clearing = 1'b1;  // the state copies are being zeroed
    reg [CH_W-1:0] clr_ch = {CH_W{1'b0}};  // the channel zeroed at this edge
    wire take = en & ~clearing;  // the accepting edge
    assign ready = ~clearing;

    always @(posedge clk) begin
        if (clearing) begin
{%- for a in t.clears %}
            {{ a.lhs }} <= {{ a.rhs }};
{%- endfor %}
        end else if (en) begin
{%- for a in t.writes %}
            {{ a.lhs }} <= {{ a.rhs }};
{%- endfor %}
        end
    end

    always @(posedge clk) begin
        if (rst) begin
            clearing <= 1'b1;
            clr_ch <= {CH_W{1'b0}};
        end else if (clearing) begin
            clearing <= clr_ch != LAST_CH;
            clr_ch <= (clr_ch == LAST_CH) ? {CH_W{1'b0}} : clr_ch + CH_ONE;
        end
    end
{% when None %}{% endmatch %}
    // ---- registers: reset, then one sample per accepting edge ----
    always @(posedge clk) begin
        if (rst) begin
{%- for r in resets %}
            {{ r.lhs }} <= {{ r.rhs }};
{%- endfor %}
            valid <= 1'b0;
        end else begin
            valid <= {{ take }};
            if ({{ take }}) begin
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

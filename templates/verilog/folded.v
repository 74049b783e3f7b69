{% for l in header -%}
// {{ l }}
{% endfor -%}
//
// Folded datapath: the {{ ops_n }} products of a sample time-multiplexed on {{ units_n }} shared
// multiply-accumulate unit(s), {{ cycles }} clocks per sample. A rising edge with en and ready
// high takes a sample; each unit then issues one op per clock from its schedule (operand
// and coefficient register, product register, accumulator); each sum is quantized from its
// unit's accumulator in its write cycle; states and outputs are committed together in the
// last cycle, when valid rises (latency {{ cycles }} + 1). en is ignored while busy. Every width
// below is fixed by the design; they are localparams on purpose (a parameter override
// would break the match with the model).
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

    // ---- schedule control ----
{%- for c in control %}
    localparam {{ c.ty }} {{ c.name }} = {{ c.value }};  // {{ c.comment }}
{%- endfor %}
    reg  busy;  // a sample is being computed
    reg  [W_STEP-1:0] step;  // its cycle, 0 .. LAST_STEP
    wire last_cycle = busy & (step == LAST_STEP);  // states and outputs commit at its end
    assign ready = ~busy | last_cycle;
    wire accept = en & ready;

    // ---- coefficients (raw codes; value = raw * 2^-frac) ----
{%- for c in coefs %}
    localparam {{ c.ty }} {{ c.name }} = {{ c.value }};  // {{ c.comment }}
{%- endfor %}

    // ---- registers: accepted inputs, states (with their next values), signals, outputs ----
{%- for r in regs %}
    {{ r.kind }} {{ r.ty }}{{ r.name }}{% match r.init %}{% when Some with (e) %} = {{ e }}{% when None %}{% endmatch %};  // {{ r.comment }}
{%- endfor %}
{% for u in units %}
    // ---- {{ u.heading }} ----
{%- for p in u.params %}
    localparam {{ p.ty }} {{ p.name }} = {{ p.value }};  // {{ p.comment }}
{%- endfor %}
    reg  {{ u.issue }};  // an op issues in this cycle
    reg  signed [{{ u.w_o }}-1:0] {{ u.opnd }};  // its operand, sign-extended (zero-extended when unsigned)
    reg  signed [{{ u.w_c }}-1:0] {{ u.coef }};  // its coefficient, sign-extended
    reg  {{ u.first }};  // first op of its sum: load the accumulator instead of adding
    reg  signed [{{ u.w_o }}-1:0] {{ u.a }};  // multiplier input register (operand)
    reg  signed [{{ u.w_c }}-1:0] {{ u.b }};  // multiplier input register (coefficient)
    reg  {{ u.v1 }}, {{ u.f1 }};  // valid and first flags beside the input registers
    reg  signed [{{ u.w_p }}-1:0] {{ u.pr }};  // product register
    reg  {{ u.v2 }}, {{ u.f2 }};  // valid and first flags beside the product register
    reg  signed [{{ u.w_a }}-1:0] {{ u.acc }};  // accumulator: holds a sum's exact value in its write cycle
{%- match u.mux %}{% when Some with (m) %}
    reg  [{{ m.hi }}:0] {{ m.sel }}, {{ m.s1 }}, {{ m.s2 }};  // index of the product's shift among {{ m.list }}, at issue, input and product stage
{%- when None %}{% endmatch %}

    // the op this unit issues in each cycle of the schedule
    always @(*) begin
        {{ u.issue }} = 1'b0;
        {{ u.opnd }} = {{ "{" }}{{ u.w_o }}{1'b0}};
        {{ u.coef }} = {{ "{" }}{{ u.w_c }}{1'b0}};
        {{ u.first }} = 1'b0;
{%- match u.mux %}{% when Some with (m) %}
        {{ m.sel }} = {{ m.zero }};
{%- when None %}{% endmatch %}
        if (busy) begin
            case (step)
{%- for c in u.cases %}
                {{ c.step }}: begin {{ u.issue }} = 1'b1; {{ u.opnd }} = {{ c.oe }}; {{ u.coef }} = {{ c.ce }};{% if c.first %} {{ u.first }} = 1'b1;{% endif %}{% match c.sel %}{% when Some with (k) %}{% match u.mux %}{% when Some with (m) %} {{ m.sel }} = {{ k }};{% when None %}{% endmatch %}{% when None %}{% endmatch %} end  // {{ c.comment }}
{%- endfor %}
                default: ;
            endcase
        end
    end
    wire signed [{{ u.w_p }}-1:0] {{ u.mul }} = $signed({{ u.ae }}) * $signed({{ u.be }});  // exact product of the input registers
    wire signed [{{ u.w_a }}-1:0] {{ u.pext }} = {{ u.pe }};  // the product at accumulator width (exact: every term fits its sum's accumulator)
{%- match u.single %}{% when Some with (s) %}
    wire signed [{{ u.w_a }}-1:0] {{ u.psh }} = {{ s.0 }};  // the product aligned to the accumulator LSB: every op shifts by {{ s.1 }}
{%- when None %}{% endmatch %}
{%- match u.mux %}{% when Some with (m) %}
    reg  signed [{{ u.w_a }}-1:0] {{ u.psh }};  // the product aligned to its sum's accumulator LSB
    always @(*) begin
        case ({{ m.s2 }})
{%- for c in m.cases %}
            {{ c.0 }}: {{ u.psh }} = {{ c.1 }};
{%- endfor %}
            default: {{ u.psh }} = {{ "{" }}{{ u.w_a }}{1'b0}};
        endcase
    end
{%- when None %}{% endmatch %}
    always @(posedge clk) begin
        {{ u.a }} <= {{ u.opnd }};
        {{ u.b }} <= {{ u.coef }};
        {{ u.v1 }} <= {{ u.issue }} & ~rst;
        {{ u.f1 }} <= {{ u.first }};
        {{ u.pr }} <= {{ u.mul }};
        {{ u.v2 }} <= {{ u.v1 }} & ~rst;
        {{ u.f2 }} <= {{ u.f1 }};
{%- match u.mux %}{% when Some with (m) %}
        {{ m.s1 }} <= {{ m.sel }};
        {{ m.s2 }} <= {{ m.s1 }};
{%- when None %}{% endmatch %}
        if ({{ u.v2 }}) {{ u.acc }} <= {{ u.f2 }} ? {{ u.psh }} : {{ u.acc }} + {{ u.psh }};
    end
{% endfor %}
{%- for q in quants %}
    // ---- {% for h in q.heading %}{% if !loop.first %}
    //      {% endif %}{{ h }}{% endfor %}
{%- for p in q.params %}
    localparam {{ p.ty }} {{ p.name }} = {{ p.value }};  // {{ p.comment }}
{%- endfor %}
{%- for w in q.wires %}
    {{ w.kind }} {{ w.ty }}{{ w.name }}{% match w.init %}{% when Some with (e) %} = {{ e }}{% when None %}{% endmatch %};  // {{ w.comment }}
{%- endfor %}
{% endfor %}
    // ---- control, writes and commit ----
    always @(posedge clk) begin
        if (rst) begin
            busy <= 1'b0;
            step <= {W_STEP{1'b0}};
            valid <= 1'b0;
{%- for r in resets %}
            {{ r.lhs }} <= {{ r.rhs }};
{%- endfor %}
        end else begin
            if (accept) begin
                busy <= 1'b1;
                step <= {W_STEP{1'b0}};
{%- for l in input_loads %}
                {{ l.lhs }} <= {{ l.rhs }};
{%- endfor %}
            end else if (last_cycle) begin
                busy <= 1'b0;
            end else if (busy) begin
                step <= step + STEP_ONE;
            end
            if (busy) begin
                case (step)
{%- for w in writes %}
                    {{ w.0 }}: begin
{%- for l in w.1 %}
                        {{ l.lhs }} <= {{ l.rhs }};
{%- endfor %}
                    end
{%- endfor %}
                    default: ;
                endcase
            end
            valid <= last_cycle;
            if (last_cycle) begin
{%- for c in commits %}
                {{ c.lhs }} <= {{ c.rhs }};
{%- endfor %}
            end
        end
    end
{%- match unused %}{% when Some with (bits) %}

    // Bits the arithmetic discards by design (sign copies above a sum's accumulator,
    // operands no op reads).
    // verilator lint_off UNUSEDSIGNAL
    wire unused = &{{ bits }};
    // verilator lint_on UNUSEDSIGNAL
{%- when None %}{% endmatch %}

endmodule

`default_nettype wire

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
    {{ p.decl }}{% if !loop.last %},{% endif %}  // {{ p.comment }}
{%- endfor %}
);

    // ---- widths of ports, states and signals ----
{%- for w in widths %}
    {{ w.decl }}  // {{ w.comment }}
{%- endfor %}

    // ---- schedule control ----
{%- for c in control %}
    {{ c.decl }}  // {{ c.comment }}
{%- endfor %}
    reg  busy;  // a sample is being computed
    reg  [W_STEP-1:0] step;  // its cycle, 0 .. LAST_STEP
    wire last_cycle = busy & (step == LAST_STEP);  // states and outputs commit at its end
    assign ready = ~busy | last_cycle;
    wire accept = en & ready;

    // ---- coefficients (raw codes; value = raw * 2^-frac) ----
{%- for c in coefs %}
    {{ c.decl }}  // {{ c.comment }}
{%- endfor %}

    // ---- registers: accepted inputs, states (with their next values), signals, outputs ----
{%- for r in regs %}
    {{ r.code }}  // {{ r.comment }}
{%- endfor %}
{% for u in units %}
    // ---- {{ u.heading }} ----
{%- for p in u.params %}
    {{ p.decl }}  // {{ p.comment }}
{%- endfor %}
{%- for r in u.regs %}
    {{ r.code }}  // {{ r.comment }}
{%- endfor %}

    // the op this unit issues in each cycle of the schedule
    always @(*) begin
{%- for l in u.defaults %}
        {{ l }}
{%- endfor %}
        if (busy) begin
            case (step)
{%- for c in u.cases %}
                {{ c.0 }}: begin {{ c.1 }} end  // {{ c.2 }}
{%- endfor %}
                default: ;
            endcase
        end
    end
{%- for w in u.wires %}
    {{ w.code }}  // {{ w.comment }}
{%- endfor %}
{%- match u.shift_mux %}{% when Some with (m) %}
    always @(*) begin
        case ({{ m.select }})
{%- for c in m.cases %}
            {{ c.0 }}: {{ m.target }} = {{ c.1 }};
{%- endfor %}
            default: {{ m.target }} = {{ "{" }}{{ m.width }}{1'b0}};
        endcase
    end
{%- when None %}{% endmatch %}
    always @(posedge clk) begin
{%- for l in u.clocked %}
        {{ l }}
{%- endfor %}
    end
{% endfor %}
{%- for q in quants %}
    // ---- {% for h in q.heading %}{% if !loop.first %}
    //      {% endif %}{{ h }}{% endfor %}
{%- for p in q.params %}
    {{ p.decl }}  // {{ p.comment }}
{%- endfor %}
{%- for w in q.wires %}
    {{ w.code }}  // {{ w.comment }}
{%- endfor %}
{% endfor %}
    // ---- control, writes and commit ----
    always @(posedge clk) begin
        if (rst) begin
            busy <= 1'b0;
            step <= {W_STEP{1'b0}};
            valid <= 1'b0;
{%- for r in resets %}
            {{ r }}
{%- endfor %}
        end else begin
            if (accept) begin
                busy <= 1'b1;
                step <= {W_STEP{1'b0}};
{%- for l in input_loads %}
                {{ l }}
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
                        {{ l }}
{%- endfor %}
                    end
{%- endfor %}
                    default: ;
                endcase
            end
            valid <= last_cycle;
            if (last_cycle) begin
{%- for c in commits %}
                {{ c }}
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

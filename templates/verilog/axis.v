{% for l in header -%}
// {{ l }}
{% endfor -%}
//
// AXI4-Stream wrapper of {{ name }} ({% if folded %}folded core, {{ cps }} clock(s) per sample{% else %}parallel core, one sample per clock{% endif %},
// latency {{ latency }}): s_axis_* in, m_axis_* out, one filter sample per transfer.
// tdata packing (little-endian byte-aligned lanes, the spec's port order):
{%- for l in packing %}
//{{ l }}
{%- endfor %}
// Flow: a transfer on s_axis (tvalid and tready high at a rising edge) is the core's
// accepting edge (en). The core cannot stall, so every accepted sample reserves an entry of
// the output buffer (DEPTH entries: the {{ p.in_flight }} sample(s) the core can hold in flight, the one on
// m_axis, and one more so that s_axis_tready depends on registers only); s_axis_tready is
// low while none is free{% if folded %} or the core is busy (ready low){% endif %}, and during rst. No sample is lost or
// duplicated under any tvalid/tready pattern; with m_axis_tready held high the wrapper
// takes a sample every {% if folded %}{{ cps }} clocks (the core's rate){% else %}clock{% endif %}. s_axis_tlast is stored with the sample's
// entry and leaves on m_axis_tlast with its output (tie it low when unused).
// rst: synchronous, active high; clears the core and the buffer (samples in it are dropped).
{%- if p.tdm() %}
// TDM: C = {{ p.channels }} channels, one parallel core {{ name }}_tdm (the same arithmetic, one copy of
// every state per channel). Each sample's channel id 0 .. {{ p.channels - 1 }} comes on s_axis_tuser, in any
// order; it is stored with the sample's entry and leaves on m_axis_tuser with its outputs
// (and tlast). Channel c's outputs are those of an independent filter fed channel c's
// samples only. After rst the core zeroes its C state copies (C clocks, s_axis_tready low).
// s_axis_tuser must be below C (an id >= C is outside the contract).
{%- endif %}
`default_nettype none

module {{ name }}_axis (
    input  wire clk,  // rising-edge clock
    input  wire rst,  // synchronous, active high
    input  wire [{{ p.s_width - 1 }}:0] s_axis_tdata,  // input lanes (header)
    input  wire s_axis_tvalid,
    output wire s_axis_tready,
    input  wire s_axis_tlast,  // passed through with the sample
{%- if p.tdm() %}
    input  wire [{{ p.ch_w - 1 }}:0] s_axis_tuser,  // the sample's channel, 0 .. {{ p.channels - 1 }}
{%- endif %}
    output wire [{{ p.m_width - 1 }}:0] m_axis_tdata,  // output lanes (header)
    output wire m_axis_tvalid,
    input  wire m_axis_tready,
    output wire m_axis_tlast{% if p.tdm() %},
    output wire [{{ p.ch_w - 1 }}:0] m_axis_tuser  // the channel of the outputs{% endif %}
);

    localparam integer DEPTH = {{ p.depth }};  // output buffer: {{ p.in_flight }} in flight + 1 on m_axis + 1
    localparam [{{ p.ptr_w - 1 }}:0] LAST = {{ p.ptr_w }}'d{{ p.depth - 1 }};  // the last buffer index
    localparam [{{ p.ptr_w - 1 }}:0] PTR_ONE = {{ p.ptr_w }}'d1;
    localparam [{{ p.cnt_w - 1 }}:0] FULL = {{ p.cnt_w }}'d{{ p.depth }};  // DEPTH entries reserved
    localparam [{{ p.cnt_w - 1 }}:0] CNT_ONE = {{ p.cnt_w }}'d1;

    wire core_valid;  // the core's outputs carry a new sample (one clock)
    wire core_ready;  // the core can take a sample at this edge
    wire accept = s_axis_tvalid & s_axis_tready;  // the core's en
    wire pop = m_axis_tvalid & m_axis_tready;
{%- for l in p.outputs %}
    wire {% if l.signed %}signed {% endif %}[{{ l.word_msb }}:0] core_{{ l.port }};  // {{ l.format }}
{%- endfor %}

    reg [{{ p.cnt_w - 1 }}:0] reserved = {{ p.cnt_w }}'d0;  // entries taken: in the core or in the buffer
    reg [{{ p.cnt_w - 1 }}:0] filled = {{ p.cnt_w }}'d0;  // entries holding an output
    reg [{{ p.ptr_w - 1 }}:0] rsv_ptr = {{ p.ptr_w }}'d0;  // entry of the next accepted sample
    reg [{{ p.ptr_w - 1 }}:0] wr_ptr = {{ p.ptr_w }}'d0;  // entry of the core's next output
    reg [{{ p.ptr_w - 1 }}:0] rd_ptr = {{ p.ptr_w }}'d0;  // entry on m_axis
    reg [{{ p.m_width - 1 }}:0] buf_data [0:DEPTH-1];
    reg buf_last [0:DEPTH-1];
{%- if p.tdm() %}
    reg [{{ p.ch_w - 1 }}:0] buf_user [0:DEPTH-1];  // channel of the entry's sample
{%- endif %}

    assign s_axis_tready = ~rst & core_ready & (reserved != FULL);
    assign m_axis_tvalid = filled != {{ p.cnt_w }}'d0;
    assign m_axis_tdata = buf_data[rd_ptr];
    assign m_axis_tlast = buf_last[rd_ptr];
{%- if p.tdm() %}
    assign m_axis_tuser = buf_user[rd_ptr];
{%- endif %}
{%- if !folded && !p.tdm() %}
    assign core_ready = 1'b1;  // the parallel core takes a sample every clock
{%- endif %}

    {{ name }}{% if p.tdm() %}_tdm{% endif %} core (
        .clk(clk),
        .rst(rst),
        .en(accept),
{%- if p.tdm() %}
        .ch(s_axis_tuser),
{%- endif %}
{%- for l in p.inputs %}
        .{{ l.port }}(s_axis_tdata[{{ l.hi }}:{{ l.lo }}]),
{%- endfor %}
{%- for l in p.outputs %}
        .{{ l.port }}(core_{{ l.port }}),
{%- endfor %}
        .valid(core_valid){% if folded || p.tdm() %},
        .ready(core_ready){% endif %}
    );

    always @(posedge clk) begin
        if (accept) begin
            buf_last[rsv_ptr] <= s_axis_tlast;
{%- if p.tdm() %}
            buf_user[rsv_ptr] <= s_axis_tuser;
{%- endif %}
        end
        if (core_valid) begin
            buf_data[wr_ptr] <= {{ m_concat }};
        end
    end

    always @(posedge clk) begin
        if (rst) begin
            reserved <= {{ p.cnt_w }}'d0;
            filled <= {{ p.cnt_w }}'d0;
            rsv_ptr <= {{ p.ptr_w }}'d0;
            wr_ptr <= {{ p.ptr_w }}'d0;
            rd_ptr <= {{ p.ptr_w }}'d0;
        end else begin
            if (accept) begin
                rsv_ptr <= (rsv_ptr == LAST) ? {{ p.ptr_w }}'d0 : rsv_ptr + PTR_ONE;
            end
            if (core_valid) begin
                wr_ptr <= (wr_ptr == LAST) ? {{ p.ptr_w }}'d0 : wr_ptr + PTR_ONE;
            end
            if (pop) begin
                rd_ptr <= (rd_ptr == LAST) ? {{ p.ptr_w }}'d0 : rd_ptr + PTR_ONE;
            end
            if (accept && !pop) begin
                reserved <= reserved + CNT_ONE;
            end else if (pop && !accept) begin
                reserved <= reserved - CNT_ONE;
            end
            if (core_valid && !pop) begin
                filled <= filled + CNT_ONE;
            end else if (pop && !core_valid) begin
                filled <= filled - CNT_ONE;
            end
        end
    end
{%- if !pads.is_empty() %}

    // The padding bits of the input lanes are ignored.
    // verilator lint_off UNUSEDSIGNAL
    wire unused_pad = &{1'b0{% for q in pads %}, s_axis_tdata[{{ q.hi }}:{{ q.lo }}]{% endfor %}};
    // verilator lint_on UNUSEDSIGNAL
{%- endif %}
endmodule

`default_nettype wire

{% for l in header -%}
// {{ l }}
{% endfor -%}
//
// Self-checking test bench of {{ name }}_axis (Icarus Verilog). +list=<file>: one stimulus per
// line, `<in.csv> <expected.csv> <mode>` (the design folder's vectors: raw codes, a header
// line). Mode 0: s_axis_tvalid and m_axis_tready held high, and the wrapper must take a
// sample at the core's full rate. Mode 1: both random (about half the clocks). Mode 2:
// random, with heavy backpressure (m_axis_tready high a quarter of the clocks). Inputs are
// garbage while tvalid is low and in the lanes' padding bits; tlast marks every fifth
// sample and must come back with the same samples. Every m_axis transfer is compared (==,
// every bit of every lane) with the next expected row; a missing, extra or different sample
// is an error. Ends with `PASS ...` (exit 0) or `FAIL ...` ($fatal, exit status 1).
{%- if p.tdm() %}
// TDM ({{ p.channels }} channels): every input row starts with the sample's channel (s_axis_tuser),
// every expected row with the channel its outputs must come back with (m_axis_tuser); the
// rows interleave independent per-channel runs of the model in any order.
{%- endif %}
// tdata packing:
{%- for l in packing %}
//{{ l }}
{%- endfor %}
`default_nettype none

module tb_{{ name }}_axis;
    localparam integer N_IN = {{ p.inputs.len() }}{% if p.tdm() %} + 1;  // the inputs and the channel{% else %};{% endif %}
    localparam integer N_OUT = {{ p.outputs.len() }}{% if p.tdm() %} + 1;  // the outputs and the channel{% else %};{% endif %}

    reg clk = 1'b0;
    reg rst = 1'b1;
    reg [{{ p.s_width - 1 }}:0] s_tdata = {{ p.s_width }}'d0;
    reg s_tvalid = 1'b0;
    reg s_tlast = 1'b0;
    wire s_tready;
    wire [{{ p.m_width - 1 }}:0] m_tdata;
    wire m_tvalid;
    reg m_tready = 1'b0;
    wire m_tlast;
{%- if p.tdm() %}
    reg [{{ p.ch_w - 1 }}:0] s_tuser = {{ p.ch_w }}'d0;
    wire [{{ p.ch_w - 1 }}:0] m_tuser;
    integer ch_in, ch_exp;  // channel columns of the rows
{%- endif %}

    {{ name }}_axis dut (
        .clk(clk), .rst(rst),
        .s_axis_tdata(s_tdata), .s_axis_tvalid(s_tvalid), .s_axis_tready(s_tready),
        .s_axis_tlast(s_tlast),
        .m_axis_tdata(m_tdata), .m_axis_tvalid(m_tvalid), .m_axis_tready(m_tready),
        .m_axis_tlast(m_tlast){% if p.tdm() %},
        .s_axis_tuser(s_tuser), .m_axis_tuser(m_tuser){% endif %}
    );

    always #5 clk = ~clk;

    reg [8*1024-1:0] list_name;
    reg [8*1024-1:0] in_name;
    reg [8*1024-1:0] exp_name;
    reg [8*4096-1:0] line;
    integer list_fd, in_fd, exp_fd, mode, r, re, stim, n_in, n_out, errors, total, wait_clk;
    integer cycle, first_accept, last_accept;
    reg running = 1'b0;
    reg [31:0] seed_s = 32'h1234567;
    reg [31:0] seed_m = 32'h7654321;
    reg [31:0] seed_g = 32'h2545f491;
{%- for l in p.inputs %}
    reg signed [63:0] v_{{ loop.index0 }};  // input {{ l.name }}
{%- endfor %}
{%- for l in p.outputs %}
    reg signed [{{ l.lane - 1 }}:0] e_{{ loop.index0 }};  // expected {{ l.name }}, extended to its lane
{%- endfor %}
    reg [{{ p.m_width - 1 }}:0] expected;

    // Garbage: the generator's word repeated over tdata.
    task garble;
        begin
            seed_g = seed_g * 32'd1103515245 + 32'd12345;
            s_tdata = { {{- p.s_width / 32 + 1 }}{seed_g}};
        end
    endtask

    // ---- sink: compares every m_axis transfer (values from before the edge) ----
    always @(posedge clk) begin
        if (running && m_tvalid && m_tready) begin
            re = $fscanf(exp_fd, "{{ out_format }}"{% if p.tdm() %}, ch_exp{% endif %}{% for l in p.outputs %}, e_{{ loop.index0 }}{% endfor %});
            if (re != N_OUT) begin
                $display("FAIL %0s: output %0d was not expected (the vectors have %0d)", exp_name, n_out, n_out);
                errors = errors + 1;
            end else begin
                expected = {{ e_concat }};
                if (m_tdata !== expected) begin
                    $display("FAIL %0s: sample %0d: m_axis_tdata %h, expected %h", exp_name, n_out, m_tdata, expected);
                    errors = errors + 1;
                end
{%- if p.tdm() %}
                if (m_tuser !== ch_exp[{{ p.ch_w - 1 }}:0]) begin
                    $display("FAIL %0s: sample %0d: m_axis_tuser %0d, expected %0d", exp_name, n_out, m_tuser, ch_exp);
                    errors = errors + 1;
                end
{%- endif %}
                if (m_tlast !== (n_out % 5 == 4)) begin
                    $display("FAIL %0s: sample %0d: m_axis_tlast %b, expected %b", exp_name, n_out, m_tlast, n_out % 5 == 4);
                    errors = errors + 1;
                end
            end
            n_out = n_out + 1;
        end
    end

    // ---- sink's tready: changes on falling edges ----
    always @(negedge clk) begin
        cycle = cycle + 1;
        seed_m = seed_m * 32'd1103515245 + 32'd12345;
        case (mode)
            0: m_tready <= 1'b1;
            1: m_tready <= seed_m[16];
            default: m_tready <= seed_m[17:16] == 2'd0;
        endcase
    end

    initial begin
        errors = 0;
        total = 0;
        stim = 0;
        mode = 0;
        cycle = 0;
        if (!$value$plusargs("list=%s", list_name)) begin
            $display("FAIL no +list=<file>");
            $fatal(1, "no +list");
        end
        list_fd = $fopen(list_name, "r");
        if (list_fd == 0) begin
            $display("FAIL cannot open the stimulus list %0s", list_name);
            $fatal(1, "no list");
        end
        r = $fscanf(list_fd, "%s %s %d\n", in_name, exp_name, mode);
        while (r == 3) begin
            in_fd = $fopen(in_name, "r");
            exp_fd = $fopen(exp_name, "r");
            if (in_fd == 0 || exp_fd == 0) begin
                $display("FAIL cannot open %0s or %0s", in_name, exp_name);
                $fatal(1, "no vectors");
            end
            r = $fgets(line, in_fd);
            r = $fgets(line, exp_fd);
            @(negedge clk);
            rst = 1'b1;
            s_tvalid = 1'b0;
            @(negedge clk);
            @(negedge clk);
            rst = 1'b0;
            running = 1'b1;
            n_in = 0;
            n_out = 0;
            first_accept = -1;
            last_accept = -1;
            r = $fscanf(in_fd, "{{ in_format }}"{% if p.tdm() %}, ch_in{% endif %}{% for l in p.inputs %}, v_{{ loop.index0 }}{% endfor %});
            while (r == N_IN) begin
                if (mode != 0) begin
                    seed_s = seed_s * 32'd1103515245 + 32'd12345;
                    while (seed_s[16] == 1'b0) begin
                        s_tvalid = 1'b0;
                        garble;
                        @(negedge clk);
                        seed_s = seed_s * 32'd1103515245 + 32'd12345;
                    end
                end
                garble;  // padding bits stay garbage
{%- for l in p.inputs %}
                s_tdata[{{ l.hi }}:{{ l.lo }}] = v_{{ loop.index0 }}[{{ l.word_msb }}:0];
{%- endfor %}
                s_tlast = (n_in % 5 == 4);
{%- if p.tdm() %}
                s_tuser = ch_in[{{ p.ch_w - 1 }}:0];
{%- endif %}
                s_tvalid = 1'b1;
                @(posedge clk);
                while (!s_tready) @(posedge clk);
                if (first_accept < 0) first_accept = cycle;
                last_accept = cycle;
                @(negedge clk);
                n_in = n_in + 1;
                r = $fscanf(in_fd, "{{ in_format }}"{% if p.tdm() %}, ch_in{% endif %}{% for l in p.inputs %}, v_{{ loop.index0 }}{% endfor %});
            end
            s_tvalid = 1'b0;
            garble;
            wait_clk = 0;
            while (n_out < n_in && wait_clk < 100 * ({{ p.depth }} + {{ cps }}) + 1000) begin
                @(negedge clk);
                wait_clk = wait_clk + 1;
            end
            repeat ({{ cps }} * 4 + 8) @(negedge clk);
            running = 1'b0;
            if (n_out != n_in) begin
                $display("FAIL %0s: %0d samples in, %0d out", exp_name, n_in, n_out);
                errors = errors + 1;
            end
            re = $fscanf(exp_fd, "{{ out_format }}"{% if p.tdm() %}, ch_exp{% endif %}{% for l in p.outputs %}, e_{{ loop.index0 }}{% endfor %});
            if (re == N_OUT) begin
                $display("FAIL %0s: more expected rows than inputs (%0d)", exp_name, n_in);
                errors = errors + 1;
            end
            if (mode == 0 && n_in > 1 && last_accept - first_accept != (n_in - 1) * {{ cps }}) begin
                $display("FAIL %0s: not full throughput: %0d samples took %0d clocks (expected %0d)", exp_name, n_in, last_accept - first_accept, (n_in - 1) * {{ cps }});
                errors = errors + 1;
            end
            total = total + n_in;
            $fclose(in_fd);
            $fclose(exp_fd);
            stim = stim + 1;
            r = $fscanf(list_fd, "%s %s %d\n", in_name, exp_name, mode);
        end
        $fclose(list_fd);
        if (errors == 0 && total > 0) begin
            $display("PASS {{ name }}_axis: %0d stimuli, %0d samples bit-exact", stim, total);
            $finish;
        end else begin
            $display("FAIL {{ name }}_axis: %0d stimuli, %0d samples, %0d errors", stim, total, errors);
            $fatal(1, "mismatch");
        end
    end
endmodule

`default_nettype wire

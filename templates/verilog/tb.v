{% for l in header -%}
// {{ l }}
{% endfor -%}
//
// Test bench of {{ name }} for Icarus Verilog and Verilator (--timing).
// +list=<file>: one stimulus per line, `<in.csv> <out.csv> <mode>` (mode 0: en held high,
// 1: gaps of 0..3 idle clocks between samples, deterministic). For each: reset, feed every
// input row (raw codes, header line skipped), write one output row per valid (with the
// header), and check that valid comes exactly LATENCY clocks after each accepted sample
// and that the outputs hold between valids. Errors are printed as `TBERR <index> ...`.
// Standalone (self-checking): with +expect, the second file of each line is the expected
// output (the design folder's vectors/<stim>.out.csv) and is compared (==) with every valid
// output instead of being written; the bench ends with `PASS ...` (exit 0) or `FAIL ...`
// ($fatal, exit status 1), e.g. from the design folder:
//   iverilog -g2005 -o tb hdl/{{ name }}.v hdl/tb_{{ name }}.v && vvp tb +list=vectors/check.list +expect
{%- if folded %}
// Folded design: a row is applied only where ready is high; while busy, en is held high
// (mode 0) or random (mode 1) with garbage inputs, which the design must ignore.
{%- endif %}
`default_nettype none

module tb_{{ name }};
    localparam integer LATENCY = {{ latency }};
    localparam integer N_IN = {{ n_inputs }};

    reg clk = 1'b0;
    reg rst = 1'b1;
    reg en = 1'b0;
{%- for p in ports %}
    {{ p.kind }} {{ p.ty }}{{ p.id }};
{%- endfor %}
    wire valid;
{%- if folded %}
    wire ready;  // folded: a sample is taken only where en and ready are high
{%- endif %}

    {{ name }} dut (
        .clk(clk), .rst(rst), .en(en),
{%- for p in ports %}
        .{{ p.id }}({{ p.id }}),
{%- endfor %}
        .valid(valid){% if folded %},
        .ready(ready){% endif %}
    );

    always #5 clk = ~clk;

    // ---- monitor: samples on every rising edge (values from before the edge) ----
    integer fo = 0;
    integer fe = 0;
    integer re = 0;
    integer n_valid = 0;
    integer n_expected = 0;
    reg expect_mode = 1'b0;
{%- for o in outs %}
    reg {{ o.ty }}e_{{ o.id }};  // expected
{%- endfor %}
    integer stim = 0;
    integer errors = 0;
    reg armed = 1'b0;
    reg rst_d = 1'b1;
    reg [{{ latency_msb }}:0] hist = 0;  // hist[k]: a sample was accepted k+1 edges ago
    reg [{{ out_msb }}:0] last_out = 0;
    always @(posedge clk) begin
        if (armed) begin
            if (valid !== hist[LATENCY-1]) begin
                $display("TBERR %0d valid=%b at edge %0t, expected %b (latency %0d)", stim, valid, $time, hist[LATENCY-1], LATENCY);
                errors = errors + 1;
            end
            if (!valid && !rst_d && {{ out_concat }} !== last_out) begin
                $display("TBERR %0d outputs changed without valid at %0t", stim, $time);
                errors = errors + 1;
            end
            if (valid && expect_mode) begin
                re = $fscanf(fe, "{{ expect_format }}", {{ expect_args }});
                if (re != {{ outs.len() }}) begin
                    $display("FAIL %0d: output %0d was not expected", stim, n_valid);
                    errors = errors + 1;
                end else if ({{ out_concat }} !== {{ expect_concat }}) begin
                    $display("FAIL %0d: sample %0d: got {{ out_format_sp }} expected {{ out_format_sp }}", stim, n_valid, {{ out_args }}, {{ expect_args }});
                    errors = errors + 1;
                end
                n_valid = n_valid + 1;
            end else if (valid) begin
                $fwrite(fo, "{{ out_format }}", {{ out_args }});
            end
        end
        last_out <= {{ out_concat }};
        rst_d <= rst;
{%- if folded %}
        hist <= {hist[LATENCY-1:0], en & ready & ~rst};
{%- else %}
        hist <= {hist[LATENCY-1:0], en & ~rst};
{%- endif %}
    end

    // ---- driver: changes inputs on falling edges ----
    reg [8*1024-1:0] list_name;
    reg [8*1024-1:0] in_name;
    reg [8*1024-1:0] out_name;
    reg [8*4096-1:0] line;
    integer list_fd, in_fd, mode, r, n_rows, gap;
    reg [31:0] seed;
{%- for i in inputs %}
    reg signed [63:0] {{ i.var }};
{%- endfor %}

    initial begin
{%- for i in inputs %}
        {{ i.id }} = {{ i.zero }};
{%- endfor %}
        if (!$value$plusargs("list=%s", list_name)) begin
            $display("TBERR -1 no +list=<file>");
            $display("FAIL no +list=<file>");
            $finish;
        end
        expect_mode = $test$plusargs("expect");
        list_fd = $fopen(list_name, "r");
        if (list_fd == 0) begin
            $display("TBERR -1 cannot open the stimulus list");
            $finish;
        end
        r = $fscanf(list_fd, "%s %s %d\n", in_name, out_name, mode);
        while (r == 3) begin
            in_fd = $fopen(in_name, "r");
            if (expect_mode) begin
                fe = $fopen(out_name, "r");
                fo = fe;
                if (fe != 0) r = $fgets(line, fe);
            end else begin
                fo = $fopen(out_name, "w");
            end
            if (in_fd == 0 || fo == 0) begin
                $display("TBERR %0d cannot open the stimulus files", stim);
                $finish;
            end
            if (!expect_mode) $fwrite(fo, "{{ out_header }}");
            n_valid = 0;
            r = $fgets(line, in_fd);
            seed = 32'h2545f491;
            @(negedge clk);
            rst = 1'b1;
            en = 1'b0;
            @(negedge clk);
            @(negedge clk);
            rst = 1'b0;
            armed = 1'b1;
            n_rows = 0;
            r = $fscanf(in_fd, "{{ row_format }}", {{ row_args }});
            while (r == N_IN) begin
{%- if folded %}
                // busy: en ignored; held high (mode 0) or random (mode 1), inputs garbage
                while (!ready) begin
                    seed = seed * 32'd1103515245 + 32'd12345;
                    en = (mode == 0) ? 1'b1 : seed[20];
{%- for i in inputs %}
                    {{ i.id }} = ~{{ i.var }}[{{ i.msb }}:0];
{%- endfor %}
                    @(negedge clk);
                end
{%- endif %}
                if (mode != 0) begin
                    seed = seed * 32'd1103515245 + 32'd12345;
                    en = 1'b0;
{%- for i in inputs %}
                    {{ i.id }} = ~{{ i.var }}[{{ i.msb }}:0];
{%- endfor %}
                    gap = {30'd0, seed[17:16]};
                    repeat (gap) @(negedge clk);
                end
{%- for i in inputs %}
                {{ i.id }} = {{ i.var }}[{{ i.msb }}:0];
{%- endfor %}
                en = 1'b1;
                @(negedge clk);
                n_rows = n_rows + 1;
                r = $fscanf(in_fd, "{{ row_format }}", {{ row_args }});
            end
            en = 1'b0;
            repeat (LATENCY + 2) @(negedge clk);
            if (expect_mode) begin
                if (n_valid != n_rows) begin
                    $display("FAIL %0d: %0d samples in, %0d valid outputs", stim, n_rows, n_valid);
                    errors = errors + 1;
                end
                re = $fscanf(fe, "{{ expect_format }}", {{ expect_args }});
                if (re == {{ outs.len() }}) begin
                    $display("FAIL %0d: more expected rows than inputs (%0d)", stim, n_rows);
                    errors = errors + 1;
                end
                n_expected = n_expected + n_rows;
            end
            $fclose(in_fd);
            $fclose(fo);
            fo = 0;
            stim = stim + 1;
            r = $fscanf(list_fd, "%s %s %d\n", in_name, out_name, mode);
        end
        $fclose(list_fd);
        $display("TBDONE %0d stimuli, %0d errors", stim, errors);
        if (expect_mode) begin
            if (errors == 0 && n_expected > 0) begin
                $display("PASS {{ name }}: %0d stimuli, %0d samples bit-exact", stim, n_expected);
            end else begin
                $display("FAIL {{ name }}: %0d stimuli, %0d samples, %0d errors", stim, n_expected, errors);
                $fatal(1, "mismatch");
            end
        end
        $finish;
    end
endmodule

`default_nettype wire

{% for l in header -%}
-- {{ l }}
{% endfor -%}
--
-- GHDL test bench of {{ name }}: reads a list file (generic LIST, default "list.txt") of
-- lines `<in.csv> <out.csv> <mode>`; for each line it resets the design, drives every input
-- row (header `{{ in_header }}`, raw decimal codes) and writes one row per valid output
-- (header `{{ out_header }}`) to <out.csv>. Mode `held`: en held high, each row applied at
-- the first clock where ready is high. Mode `gaps`: once ready, a fixed irregular pattern
-- of 0..3 idle clocks (en low), then the row with en high for one clock. Inputs are
-- garbage whenever no row is applied{% if folded %} (and while busy, where en is random in mode `gaps`){% endif %},
-- to show that they are ignored. A monitor checks at every edge that valid comes exactly
-- LATENCY clocks after each accepting edge (en and ready high) and that the outputs hold
-- between valids; a violation stops the simulation (severity failure).
-- Standalone (self-checking): with the generic EXPECT = true, the second file of each line
-- is the expected output (the design folder's vectors/<stim>.out.csv) and is compared (=)
-- with every valid output instead of being written; modes may also be written 0 (held) and
-- 1 (gaps). The bench ends with `PASS ...` (exit 0) or `FAIL ...` (severity failure,
-- nonzero exit status), e.g. from the design folder:
--   ghdl -a --std=08 hdl/{{ name }}.vhd hdl/tb_{{ name }}.vhd && ghdl -e --std=08 tb_{{ name }}
--   ghdl -r --std=08 tb_{{ name }} -gLIST=vectors/check.list -gEXPECT=true

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;
use std.textio.all;

entity tb_{{ name }} is
  generic (LIST : string := "list.txt"; EXPECT : boolean := false);
end entity tb_{{ name }};

architecture sim of tb_{{ name }} is
  signal clk   : std_logic := '0';
  signal rst   : std_logic := '1';
  signal en    : std_logic := '0';
  signal valid : std_logic;
{%- if folded %}
  signal ready : std_logic;
{%- else %}
  signal ready : std_logic := '1';  -- the parallel datapath takes a sample every clock
{%- endif %}
{%- for p in inputs %}
  signal {{ p.name }} : {{ p.vtype }} := (others => '0');
{%- endfor %}
{%- for p in outputs %}
  signal {{ p.name }} : {{ p.vtype }};
{%- endfor %}
  signal done  : boolean := false;

  constant LATENCY : positive := {{ latency }};  -- clocks from an accepting edge to valid

  -- Idle clocks after each accepted sample in mode `gaps` (13 entries, cycled).
  type gap_table is array (0 to 12) of natural;
  constant GAPS : gap_table := (0, 2, 1, 3, 0, 0, 1, 2, 3, 1, 0, 2, 1);

  -- The next blank-separated word of l.
  procedure get_word(l : inout line; w : out line) is
    variable buf : string(1 to 4096);
    variable n : natural := 0;
    variable c : character;
  begin
    while l /= null and l'length > 0 and (l(l'left) = ' ' or l(l'left) = HT) loop
      read(l, c);
    end loop;
    while l /= null and l'length > 0 and l(l'left) /= ' ' and l(l'left) /= HT and n < buf'length loop
      read(l, c);
      n := n + 1;
      buf(n) := c;
    end loop;
    w := new string'(buf(1 to n));
  end procedure get_word;
{%- if any_wide %}

  -- Ports wider than a VHDL integer: decimal text <-> signed, digit by digit.
  procedure read_dec(l : inout line; v : out signed) is
    variable acc : signed(v'length - 1 downto 0) := (others => '0');
    variable c : character;
    variable neg : boolean := false;
  begin
    while l'length > 0 and l(l'left) = ' ' loop
      read(l, c);
    end loop;
    if l'length > 0 and l(l'left) = '-' then
      neg := true;
      read(l, c);
    end if;
    while l'length > 0 and l(l'left) >= '0' and l(l'left) <= '9' loop
      read(l, c);
      acc := resize(acc * 10, acc'length) + (character'pos(c) - character'pos('0'));
    end loop;
    if neg then
      acc := -acc;
    end if;
    v := acc;
  end procedure read_dec;

  procedure write_dec(l : inout line; v : in signed) is
    alias x : signed(v'length - 1 downto 0) is v;
    variable mag : unsigned(v'length downto 0);
    variable digits : string(1 to 48);
    variable n : natural := 0;
  begin
    if x(x'left) = '1' then
      mag := unsigned(-resize(x, v'length + 1));
      write(l, character'('-'));
    else
      mag := unsigned(resize(x, v'length + 1));
    end if;
    loop
      n := n + 1;
      digits(n) := character'val(character'pos('0') + to_integer(mag rem 10));
      mag := mag / 10;
      exit when mag = 0;
    end loop;
    for i in n downto 1 loop
      write(l, digits(i));
    end loop;
  end procedure write_dec;
{%- endif %}

  -- A decimal number of the expected file (any width; blanks and commas before it skipped).
  procedure read_exp(l : inout line; v : out signed) is
    variable acc : signed(v'length - 1 downto 0) := (others => '0');
    variable c : character;
    variable neg : boolean := false;
  begin
    while l'length > 0 and (l(l'left) = ' ' or l(l'left) = ',') loop
      read(l, c);
    end loop;
    if l'length > 0 and l(l'left) = '-' then
      neg := true;
      read(l, c);
    end if;
    while l'length > 0 and l(l'left) >= '0' and l(l'left) <= '9' loop
      read(l, c);
      acc := resize(acc * 10, acc'length) + (character'pos(c) - character'pos('0'));
    end loop;
    if neg then
      acc := -acc;
    end if;
    v := acc;
  end procedure read_exp;

  procedure read_exp(l : inout line; v : out unsigned) is
    variable t : signed(v'length downto 0);
  begin
    read_exp(l, t);
    v := unsigned(t(v'length - 1 downto 0));
  end procedure read_exp;
begin
  dut : entity work.{{ name }}
    port map (
      clk => clk,
      rst => rst,
      en => en,
{%- for p in inputs %}
      {{ p.name }} => {{ p.name }},
{%- endfor %}
{%- for p in outputs %}
      {{ p.name }} => {{ p.name }},
{%- endfor %}
      valid => valid{% if folded %},
      ready => ready{% endif %}
    );

  clock : process
  begin
    while not done loop
      clk <= '0';
      wait for 5 ns;
      clk <= '1';
      wait for 5 ns;
    end loop;
    wait;
  end process clock;

  stimulus : process
    file flist : text;
    file fin : text;
    file fout : text;
    variable ll, l, lo : line;
    variable w_in, w_out, w_mode : line;
    variable c : character;
    variable iv : integer;
{%- for p in inputs %}
{%- if p.wide %}
    variable {{ p.var }} : {{ p.var_type }};
{%- endif %}
{%- endfor %}
    variable gaps_mode : boolean;
    variable k, g : natural;
{%- for p in inputs %}
    variable r_{{ p.name }} : {{ p.vtype }};  -- the row being applied
{%- endfor %}
{%- for p in outputs %}
    variable last_{{ p.name }} : {{ p.vtype }};  -- before the previous edge
{%- endfor %}
    -- hist(k): the edge k + 1 clocks ago accepted a sample.
    type hist_t is array (0 to LATENCY - 1) of boolean;
    variable hist : hist_t := (others => false);
    variable rst_d : boolean := true;  -- rst was high at the previous edge
    variable seed : natural := 1;  -- garbage generator state
    variable le : line;  -- an expected row (EXPECT)
    variable n_valid, n_rows, n_total, errors, stims : natural := 0;
{%- for p in outputs %}
    variable e_{{ p.name }} : {{ p.vtype }};  -- expected (EXPECT)
{%- endfor %}

    -- n pseudo-random bits (garbage for inputs that must be ignored).
    impure function rand_bits(n : positive) return std_logic_vector is
      variable r : std_logic_vector(n - 1 downto 0);
    begin
      for i in 0 to n - 1 loop
        seed := (seed * 75 + 74) mod 65537;
        if (seed / 256) mod 2 = 1 then
          r(i) := '1';
        else
          r(i) := '0';
        end if;
      end loop;
      return r;
    end function rand_bits;

    -- Garbage on every input.
    procedure garble is
    begin
{%- for p in inputs %}
      {{ p.name }} <= {{ p.base }}(rand_bits({{ p.width }}));
{%- endfor %}
    end procedure garble;

    -- One clock. At the edge (values from before it): the monitor's checks, and an output
    -- row when valid is high. Then 1 ns for the design's registers and ready to settle.
    procedure tick is
      variable accepted : boolean;
    begin
      wait until rising_edge(clk);
      accepted := en = '1' and ready = '1' and rst = '0';
      assert (valid = '1') = hist(LATENCY - 1)
        report "tb: valid = " & std_logic'image(valid) & " at " & time'image(now)
          & ", expected " & boolean'image(hist(LATENCY - 1)) & " (latency "
          & integer'image(LATENCY) & ")"
        severity failure;
      if valid /= '1' and rst = '0' and not rst_d then
        assert {% for p in outputs %}{% if p.comma %} and {% endif %}{{ p.name }} = last_{{ p.name }}{% endfor %}
          report "tb: outputs changed without valid at " & time'image(now)
          severity failure;
      end if;
      if valid = '1' and EXPECT then
        if endfile(fout) then
          report "FAIL: output " & integer'image(n_valid) & " was not expected";
          errors := errors + 1;
        else
          readline(fout, le);
{%- for p in outputs %}
          read_exp(le, e_{{ p.name }});
          if {{ p.name }} /= e_{{ p.name }} then
            report "FAIL: sample " & integer'image(n_valid) & ": {{ p.name }} = "
              & to_hstring({{ p.name }}) & ", expected " & to_hstring(e_{{ p.name }});
            errors := errors + 1;
          end if;
{%- endfor %}
        end if;
        n_valid := n_valid + 1;
      elsif valid = '1' then
{%- for p in outputs %}
{%- if p.comma %}
        write(lo, character'(','));
{%- endif %}
{%- if p.fits %}
        write(lo, to_integer({{ p.name }}));
{%- else if p.signed %}
        write_dec(lo, {{ p.name }});
{%- else %}
        write_dec(lo, signed('0' & {{ p.name }}));
{%- endif %}
{%- endfor %}
        writeline(fout, lo);
      end if;
      for i in LATENCY - 1 downto 1 loop
        hist(i) := hist(i - 1);
      end loop;
      hist(0) := accepted;
      rst_d := rst = '1';
{%- for p in outputs %}
      last_{{ p.name }} := {{ p.name }};
{%- endfor %}
      wait for 1 ns;
    end procedure tick;
  begin
    file_open(flist, LIST, read_mode);
    while not endfile(flist) loop
      readline(flist, ll);
      get_word(ll, w_in);
      get_word(ll, w_out);
      get_word(ll, w_mode);
      next when w_in'length = 0;
      assert w_mode.all = "held" or w_mode.all = "gaps" or w_mode.all = "0" or w_mode.all = "1"
        report "list: mode must be held or gaps, not " & w_mode.all severity failure;
      gaps_mode := w_mode.all = "gaps" or w_mode.all = "1";
      file_open(fin, w_in.all, read_mode);
      if EXPECT then
        file_open(fout, w_out.all, read_mode);
        readline(fout, le);  -- header
      else
        file_open(fout, w_out.all, write_mode);
        write(lo, string'("{{ out_header }}"));
        writeline(fout, lo);
      end if;
      n_valid := 0;
      n_rows := 0;
      readline(fin, l);  -- input header: {{ in_header }}
      rst <= '1';
      en <= '0';
      tick;
      tick;
      rst <= '0';
      k := 0;
      while not endfile(fin) loop
        readline(fin, l);
        next when l'length = 0;
{%- for p in inputs %}
{%- if p.comma %}
        read(l, c);  -- ','
{%- endif %}
{%- if p.wide %}
        read_dec(l, {{ p.var }});
{%- else %}
        read(l, iv);
{%- endif %}
{%- if p.wide %}
        r_{{ p.name }} := {% if p.signed %}{{ p.var }}({{ p.msb }} downto 0){% else %}unsigned({{ p.var }}({{ p.msb }} downto 0)){% endif %};
{%- else %}
        r_{{ p.name }} := {% if p.signed %}to_signed{% else %}to_unsigned{% endif %}(iv, {{ p.width }});
{%- endif %}
{%- endfor %}
        -- Busy: garbage inputs, en held high (held) or random (gaps).
        while ready /= '1' loop
          garble;
          if gaps_mode then
            en <= rand_bits(1)(0);
          else
            en <= '1';
          end if;
          tick;
        end loop;
        if gaps_mode then
          g := GAPS(k mod GAPS'length);
          k := k + 1;
          for i in 1 to g loop
            en <= '0';
            garble;
            tick;
          end loop;
        end if;
{%- for p in inputs %}
        {{ p.name }} <= r_{{ p.name }};
{%- endfor %}
        en <= '1';
        tick;
        n_rows := n_rows + 1;
      end loop;
      en <= '0';
      for i in 0 to LATENCY loop
        tick;
      end loop;
      if EXPECT then
        if n_valid /= n_rows then
          report "FAIL " & w_out.all & ": " & integer'image(n_rows) & " samples in, "
            & integer'image(n_valid) & " valid outputs";
          errors := errors + 1;
        end if;
        if not endfile(fout) then
          readline(fout, le);
          if le'length > 0 then
            report "FAIL " & w_out.all & ": more expected rows than inputs";
            errors := errors + 1;
          end if;
        end if;
        n_total := n_total + n_rows;
        stims := stims + 1;
      end if;
      file_close(fin);
      file_close(fout);
      deallocate(w_in);
      deallocate(w_out);
      deallocate(w_mode);
    end loop;
    file_close(flist);
    done <= true;
    if EXPECT then
      if errors = 0 and n_total > 0 then
        report "PASS {{ name }}: " & integer'image(stims) & " stimuli, " & integer'image(n_total)
          & " samples bit-exact";
      else
        report "FAIL {{ name }}: " & integer'image(stims) & " stimuli, " & integer'image(n_total)
          & " samples, " & integer'image(errors) & " errors"
          severity failure;
      end if;
    end if;
    std.env.finish;
  end process stimulus;
end architecture sim;

{% for l in header -%}
-- {{ l }}
{% endfor -%}
--
-- Self-checking GHDL test bench of {{ name }}_axis: reads a list file (generic LIST) of lines
-- `<in.csv> <expected.csv> <mode>` (the design folder's vectors: raw codes, a header line).
-- Mode 0: s_axis_tvalid and m_axis_tready held high, and the wrapper must take a sample at
-- the core's full rate. Mode 1: both random (about half the clocks). Mode 2: random, with
-- heavy backpressure (m_axis_tready high a quarter of the clocks). Inputs are garbage while
-- tvalid is low and in the lanes' padding bits; tlast marks every fifth sample and must come
-- back with the same samples. Every m_axis transfer is compared (=, every bit of every lane)
-- with the next expected row; a missing, extra or different sample is an error. Ends with
-- `PASS ...` (exit 0) or `FAIL ...` (severity failure, nonzero exit status).
{%- if p.tdm() %}
-- TDM ({{ p.channels }} channels): every input row starts with the sample's channel (s_axis_tuser),
-- every expected row with the channel its outputs must come back with (m_axis_tuser); the
-- rows interleave independent per-channel runs of the model in any order.
{%- endif %}
-- tdata packing:
{%- for l in packing %}
--{{ l }}
{%- endfor %}

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;
use ieee.math_real.all;
use std.textio.all;

entity tb_{{ name }}_axis is
  generic (LIST : string := "list.txt");
end entity tb_{{ name }}_axis;

architecture sim of tb_{{ name }}_axis is
  constant CPS : positive := {{ cps }};  -- clocks per sample of the core
  signal clk      : std_logic := '0';
  signal rst      : std_logic := '1';
  signal s_tdata  : std_logic_vector({{ p.s_width - 1 }} downto 0) := (others => '0');
  signal s_tvalid : std_logic := '0';
  signal s_tready : std_logic;
  signal s_tlast  : std_logic := '0';
  signal m_tdata  : std_logic_vector({{ p.m_width - 1 }} downto 0);
  signal m_tvalid : std_logic;
  signal m_tready : std_logic := '0';
  signal m_tlast  : std_logic;
{%- if p.tdm() %}
  signal s_tuser  : std_logic_vector({{ p.ch_w - 1 }} downto 0) := (others => '0');
  signal m_tuser  : std_logic_vector({{ p.ch_w - 1 }} downto 0);
{%- endif %}
  signal done     : boolean := false;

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

  -- A decimal number (any width) into v, two's complement.
  procedure read_dec(l : inout line; v : out signed) is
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
  end procedure read_dec;
begin
  dut : entity work.{{ name }}_axis
    port map (
      clk => clk, rst => rst,
      s_axis_tdata => s_tdata, s_axis_tvalid => s_tvalid, s_axis_tready => s_tready,
      s_axis_tlast => s_tlast,
      m_axis_tdata => m_tdata, m_axis_tvalid => m_tvalid, m_axis_tready => m_tready,
      m_axis_tlast => m_tlast{% if p.tdm() %},
      s_axis_tuser => s_tuser, m_axis_tuser => m_tuser{% endif %}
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
    file fexp : text;
    variable ll, l, le : line;
    variable w_in, w_exp, w_mode : line;
    variable mode : natural;
    variable seed1 : positive := 12345;
    variable seed2 : positive := 67890;
    variable x : real;
    variable cur : std_logic_vector({{ p.s_width - 1 }} downto 0);
    variable got : std_logic_vector({{ p.m_width - 1 }} downto 0);  -- m_axis_tdata at the edge
    variable got_last : std_logic;  -- m_axis_tlast at the edge
{%- if p.tdm() %}
    variable got_user : std_logic_vector({{ p.ch_w - 1 }} downto 0);  -- m_axis_tuser at the edge
    variable ch_in, ch_exp : signed(31 downto 0);  -- the channel columns of the rows
    variable cur_user : std_logic_vector({{ p.ch_w - 1 }} downto 0);
{%- endif %}
    variable presenting, src_done, s_hs, m_hs : boolean;
    variable n_in, n_out, errors, total, stims, cycle, waited : natural := 0;
    variable first_accept, last_accept : integer;
{%- for l in p.inputs %}
    variable v_{{ loop.index0 }} : signed(63 downto 0);  -- input {{ l.name }}
{%- endfor %}
{%- for l in p.outputs %}
    variable e_{{ loop.index0 }} : signed({{ l.lane - 1 }} downto 0);  -- expected {{ l.name }}, extended to its lane
{%- endfor %}

    impure function coin(p : real) return boolean is
    begin
      uniform(seed1, seed2, x);
      return x < p;
    end function coin;

    impure function garbage return std_logic_vector is
      variable r : std_logic_vector({{ p.s_width - 1 }} downto 0);
    begin
      for i in r'range loop
        if coin(0.5) then
          r(i) := '1';
        else
          r(i) := '0';
        end if;
      end loop;
      return r;
    end function garbage;

    -- One clock: the handshakes at the edge (values from before it), then 1 ns to settle.
    procedure tick is
    begin
      wait until rising_edge(clk);
      s_hs := s_tvalid = '1' and s_tready = '1';
      m_hs := m_tvalid = '1' and m_tready = '1';
      got := m_tdata;
      got_last := m_tlast;
{%- if p.tdm() %}
      got_user := m_tuser;
{%- endif %}
      cycle := cycle + 1;
      wait for 1 ns;
    end procedure tick;
  begin
    file_open(flist, LIST, read_mode);
    while not endfile(flist) loop
      readline(flist, ll);
      get_word(ll, w_in);
      get_word(ll, w_exp);
      get_word(ll, w_mode);
      next when w_in'length = 0;
      mode := natural'value(w_mode.all);
      file_open(fin, w_in.all, read_mode);
      file_open(fexp, w_exp.all, read_mode);
      readline(fin, l);  -- header
      readline(fexp, le);  -- header
      rst <= '1';
      s_tvalid <= '0';
      m_tready <= '0';
      tick;
      tick;
      rst <= '0';
      n_in := 0;
      n_out := 0;
      waited := 0;
      first_accept := -1;
      last_accept := -1;
      presenting := false;
      src_done := false;
      loop
        if not presenting and not src_done then
          if endfile(fin) then
            src_done := true;
          elsif mode = 0 or coin(0.5) then
            readline(fin, l);
            if l'length = 0 then
              src_done := true;
            else
{%- if p.tdm() %}
              read_dec(l, ch_in);
              cur_user := std_logic_vector(ch_in({{ p.ch_w - 1 }} downto 0));
{%- endif %}
{%- for l in p.inputs %}
              read_dec(l, v_{{ loop.index0 }});
{%- endfor %}
              cur := garbage;  -- padding bits stay garbage
{%- for l in p.inputs %}
              cur({{ l.hi }} downto {{ l.lo }}) := std_logic_vector(v_{{ loop.index0 }}({{ l.word_msb }} downto 0));
{%- endfor %}
              presenting := true;
            end if;
          end if;
        end if;
        if presenting then
          s_tdata <= cur;
          s_tvalid <= '1';
{%- if p.tdm() %}
          s_tuser <= cur_user;
{%- endif %}
          if n_in mod 5 = 4 then
            s_tlast <= '1';
          else
            s_tlast <= '0';
          end if;
        else
          s_tdata <= garbage;
          s_tvalid <= '0';
        end if;
        if mode = 0 or (mode = 1 and coin(0.5)) or (mode > 1 and coin(0.25)) then
          m_tready <= '1';
        else
          m_tready <= '0';
        end if;
        tick;
        if s_hs then
          presenting := false;
          if first_accept < 0 then
            first_accept := cycle;
          end if;
          last_accept := cycle;
          n_in := n_in + 1;
        end if;
        if m_hs then
          if endfile(fexp) then
            report "FAIL " & w_exp.all & ": output " & integer'image(n_out) & " was not expected";
            errors := errors + 1;
          else
            readline(fexp, le);
{%- if p.tdm() %}
            read_dec(le, ch_exp);
            if got_user /= std_logic_vector(ch_exp({{ p.ch_w - 1 }} downto 0)) then
              report "FAIL " & w_exp.all & ": sample " & integer'image(n_out) & ": m_axis_tuser "
                & to_hstring(got_user) & ", expected channel " & integer'image(to_integer(ch_exp));
              errors := errors + 1;
            end if;
{%- endif %}
{%- for l in p.outputs %}
            read_dec(le, e_{{ loop.index0 }});
            if got({{ l.lane_hi }} downto {{ l.lo }}) /= std_logic_vector(e_{{ loop.index0 }}) then
              report "FAIL " & w_exp.all & ": sample " & integer'image(n_out) & ": {{ l.name }} lane "
                & to_hstring(got({{ l.lane_hi }} downto {{ l.lo }})) & ", expected "
                & to_hstring(std_logic_vector(e_{{ loop.index0 }}));
              errors := errors + 1;
            end if;
{%- endfor %}
            if (got_last = '1') /= (n_out mod 5 = 4) then
              report "FAIL " & w_exp.all & ": sample " & integer'image(n_out) & ": tlast "
                & std_logic'image(got_last);
              errors := errors + 1;
            end if;
          end if;
          n_out := n_out + 1;
        end if;
        if src_done and not presenting then
          waited := waited + 1;
        end if;
        exit when src_done and not presenting and (n_out >= n_in or waited > 100 * ({{ p.depth }} + CPS) + 1000);
      end loop;
      s_tvalid <= '0';
      for i in 0 to 4 * CPS + 8 loop
        tick;
        if m_hs then
          n_out := n_out + 1;
        end if;
      end loop;
      if n_out /= n_in then
        report "FAIL " & w_exp.all & ": " & integer'image(n_in) & " samples in, "
          & integer'image(n_out) & " out";
        errors := errors + 1;
      end if;
      if not endfile(fexp) then
        readline(fexp, le);
        if le'length > 0 then
          report "FAIL " & w_exp.all & ": more expected rows than inputs";
          errors := errors + 1;
        end if;
      end if;
      if mode = 0 and n_in > 1 and last_accept - first_accept /= (n_in - 1) * CPS then
        report "FAIL " & w_exp.all & ": not full throughput: " & integer'image(n_in)
          & " samples took " & integer'image(last_accept - first_accept) & " clocks";
        errors := errors + 1;
      end if;
      total := total + n_in;
      stims := stims + 1;
      file_close(fin);
      file_close(fexp);
    end loop;
    file_close(flist);
    done <= true;
    if errors = 0 and total > 0 then
      report "PASS {{ name }}_axis: " & integer'image(stims) & " stimuli, "
        & integer'image(total) & " samples bit-exact";
      std.env.finish;
    else
      report "FAIL {{ name }}_axis: " & integer'image(stims) & " stimuli, "
        & integer'image(total) & " samples, " & integer'image(errors) & " errors"
        severity failure;
    end if;
    wait;
  end process stimulus;
end architecture sim;

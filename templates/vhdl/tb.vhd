{% for l in header -%}
-- {{ l }}
{% endfor -%}
--
-- GHDL test bench of {{ name }}: reads a list file (generic LIST, default "list.txt") of
-- lines `<in.csv> <out.csv> <mode>`; for each line it resets the design, drives every input
-- row (header `{{ in_header }}`, raw decimal codes) with en held high (mode `held`) or with
-- a fixed irregular pattern of 0..3 idle clocks after each sample (mode `gaps`), and writes
-- one row per valid output (header `{{ out_header }}`) to <out.csv>.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;
use std.textio.all;

entity tb_{{ name }} is
  generic (LIST : string := "list.txt");
end entity tb_{{ name }};

architecture sim of tb_{{ name }} is
  signal clk   : std_logic := '0';
  signal rst   : std_logic := '1';
  signal en    : std_logic := '0';
  signal valid : std_logic;
{%- for p in inputs %}
  signal {{ p.name }} : {{ p.vtype }} := (others => '0');
{%- endfor %}
{%- for p in outputs %}
  signal {{ p.name }} : {{ p.vtype }};
{%- endfor %}
  signal done  : boolean := false;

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
      valid => valid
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

    -- One clock; an output row is written when valid was high at this edge.
    procedure tick is
    begin
      wait until rising_edge(clk);
      if valid = '1' then
{%- for p in outputs %}
{%- if p.comma %}
        write(lo, character'(','));
{%- endif %}
        {{ p.write }}
{%- endfor %}
        writeline(fout, lo);
      end if;
    end procedure tick;
  begin
    file_open(flist, LIST, read_mode);
    while not endfile(flist) loop
      readline(flist, ll);
      get_word(ll, w_in);
      get_word(ll, w_out);
      get_word(ll, w_mode);
      next when w_in'length = 0;
      assert w_mode.all = "held" or w_mode.all = "gaps"
        report "list: mode must be held or gaps, not " & w_mode.all severity failure;
      gaps_mode := w_mode.all = "gaps";
      file_open(fin, w_in.all, read_mode);
      file_open(fout, w_out.all, write_mode);
      write(lo, string'("{{ out_header }}"));
      writeline(fout, lo);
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
        {{ p.assign }}
{%- endfor %}
        en <= '1';
        tick;
        if gaps_mode then
          g := GAPS(k mod GAPS'length);
          k := k + 1;
          for i in 1 to g loop
            en <= '0';
            tick;
          end loop;
        end if;
      end loop;
      en <= '0';
      tick;
      tick;
      file_close(fin);
      file_close(fout);
      deallocate(w_in);
      deallocate(w_out);
      deallocate(w_mode);
    end loop;
    file_close(flist);
    done <= true;
    std.env.finish;
  end process stimulus;
end architecture sim;

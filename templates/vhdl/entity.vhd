{% for l in header -%}
-- {{ l }}
{% endfor -%}
--
-- VHDL-2008, ieee.numeric_std only. Latency {{ latency }} clock: the output register is
-- loaded at the edge that accepts a sample (en = '1'), with valid = '1' for one clock.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

entity {{ name }} is
  port (
    clk   : in  std_logic;  -- rising edge
    rst   : in  std_logic;  -- synchronous, active high: state and outputs to zero, valid low
    en    : in  std_logic;  -- a sample is taken at a rising edge where en = '1'
{%- for p in inputs %}
    {{ p.name }} : in  {{ p.vtype }}({{ p.hi }} downto 0);  -- {{ p.comment }}
{%- endfor %}
{%- for p in outputs %}
    {{ p.name }} : out {{ p.vtype }}({{ p.hi }} downto 0);  -- {{ p.comment }}
{%- endfor %}
    valid : out std_logic   -- outputs carry the next sample (one clock)
  );
end entity {{ name }};

architecture rtl of {{ name }} is
  -- Widths and coefficients are fixed by the design (not generics): changing one breaks
  -- the bit-exact match with the qforge model.
{%- for c in consts %}
  -- {{ c.comment }}
  constant {{ c.name }} : {{ c.ty }} := {{ c.value }};
{%- endfor %}
{% for s in signals %}
  signal {{ s.name }} : {{ s.vtype }};  -- {{ s.comment }}
{%- endfor %}
begin
{%- for s in sums %}
{% for c in s.comments %}
  -- {{ c }}
{%- endfor %}
{%- for a in s.assigns %}
{%- for c in a.pre %}
  -- {{ c }}
{%- endfor %}
  {{ a.lhs }} <= {% for l in a.rhs %}{% if !loop.first %}
    {% endif %}{{ l }}{% endfor %};{{ a.post }}
{%- endfor %}
{%- endfor %}

  -- Registers: one sample per clock with en held high.
  regs : process (clk)
  begin
    if rising_edge(clk) then
      if rst = '1' then
{%- for r in regs %}
        {{ r.name }} <= (others => '0');
{%- endfor %}
        valid <= '0';
      else
        valid <= en;
        if en = '1' then
{%- for r in regs %}
          {{ r.name }} <= {{ r.next }};
{%- endfor %}
        end if;
      end if;
    end if;
  end process regs;
end architecture rtl;

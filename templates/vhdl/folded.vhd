{% for l in header -%}
-- {{ l }}
{% endfor -%}
--
-- VHDL-2008, ieee.numeric_std only. FOLDED architecture: the products of a sample are
-- time-multiplexed on {{ n_units }} shared multiply-accumulate unit(s) by a static schedule
-- (qforge_model::schedule), {{ clocks }} clock(s) per sample, latency {{ latency }} clocks.
--
-- A sample is accepted at a rising edge where en = '1' and ready = '1' (the inputs are
-- latched then); valid = '1' for one clock {{ latency }} edges later, with the outputs. en and
-- the inputs are ignored while busy, except in the last cycle of a sample (ready high),
-- where the next sample may be accepted at the same edge that commits this one.
--
-- Per unit, an op issued in cycle c loads the operand register a (sign-extended) and the
-- coefficient register b at the end of cycle c; the product p = a * b at the end of c + 1;
-- the accumulator acc <= (first ? 0 : acc) + (p << shift) at the end of c + 2. A sum is
-- quantized from its unit's accumulator in its write cycle (its last op + 3) and its target
-- register loads it at the end of that cycle: a signal register, or the shadow of a state
-- or an output, which load at the end of the last cycle.
{%- for l in summary %}
--   {{ l }}
{%- endfor %}

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

entity {{ name }} is
  port (
    clk   : in  std_logic;  -- rising edge
    rst   : in  std_logic;  -- synchronous, active high: every register to zero, valid low
    en    : in  std_logic;  -- a sample is taken at a rising edge where en = '1' and ready = '1'
{%- for p in inputs %}
    {{ p.name }} : in  {{ p.vtype }}({{ p.hi }} downto 0);  -- {{ p.comment }}
{%- endfor %}
{%- for p in outputs %}
    {{ p.name }} : out {{ p.vtype }}({{ p.hi }} downto 0);  -- {{ p.comment }}
{%- endfor %}
    valid : out std_logic;  -- outputs carry the next sample (one clock)
    ready : out std_logic   -- a sample can be accepted at the next rising edge
  );
end entity {{ name }};

architecture rtl of {{ name }} is
  -- Widths, coefficients and the schedule are fixed by the design (not generics):
  -- changing one breaks the bit-exact match with the qforge model.
{%- for c in consts %}
  -- {{ c.comment }}
  constant {{ c.decl }};
{%- endfor %}
{% for s in signals %}
  signal {{ s.name }} : {{ s.vtype }};  -- {{ s.comment }}
{%- endfor %}
begin
  ready <= '1' when busy = '0' or step = LAST else '0';

  -- One clocked process (fast to simulate): the MAC pipelines, the decode of step into
  -- the ops issued and the sums written in each cycle, the commit and the control.
  fold : process (clk)
{%- for v in vars %}
    variable {{ v.name }} : {{ v.vtype }};  -- {{ v.comment }}
{%- endfor %}
  begin
    if rising_edge(clk) then
      if rst = '1' then
{%- for l in reset %}
        {{ l }}
{%- endfor %}
      else
        -- MAC pipelines: product stage, accumulator stage.
{%- for l in pipeline %}
        {{ l }}
{%- endfor %}

        -- Decode of step while busy: ops issued (a, b loaded) and sums written.
{%- for l in defaults %}
        {{ l }}
{%- endfor %}
        if busy = '1' then
          case to_integer(step) is
{%- for c in cycles %}
            when {{ c.step }} =>
{%- for l in c.lines %}
              {{ l }}
{%- endfor %}
{%- endfor %}
            when others =>
              null;
          end case;
          if step = LAST then
            -- End of the sample: states and outputs load their shadows.
{%- for l in commit %}
            {{ l }}
{%- endfor %}
            valid <= '1';
          end if;
        end if;

        -- Control: accept a sample (inputs latched, step 0) or advance step.
        if en = '1' and (busy = '0' or step = LAST) then
{%- for l in latch %}
          {{ l }}
{%- endfor %}
          step <= (others => '0');
          busy <= '1';
        elsif busy = '1' then
          if step = LAST then
            busy <= '0';
          else
            step <= step + 1;
          end if;
        end if;
      end if;
    end if;
  end process fold;
end architecture rtl;

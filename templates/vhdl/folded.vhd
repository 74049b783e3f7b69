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
    rst   : in  std_logic;  -- synchronous, active high: state, outputs, control to zero, valid low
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
  constant {{ c.name }} : {{ c.ty }} := {{ c.value }};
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
{%- for r in reset %}
        {{ r.0 }} <= {% if r.1 %}'0'{% else %}(others => '0'){% endif %};
{%- endfor %}
      else
        -- MAC pipelines: product stage, accumulator stage.
{%- for u in units %}
        -- unit {{ u.u }}
        if {{ u.v1 }} = '1' then
          {{ u.p }} <= {{ u.a }} * {{ u.b }};
        end if;
        {{ u.v2 }} <= {{ u.v1 }};
        {{ u.f2 }} <= {{ u.f1 }};
{%- match u.sh %}{% when Some with (sh) %}
        {{ sh.1 }} <= {{ sh.0 }};
{%- when None %}{% endmatch %}
        if {{ u.v2 }} = '1' then
{%- match u.single %}{% when Some with (s) %}
          {{ u.t }} := {% match s %}{% when Some with (k) %}shift_left(resize({{ u.p }}, {{ u.wacc }}), {{ k }}){% when None %}resize({{ u.p }}, {{ u.wacc }}){% endmatch %};
{%- when None %}
{%- match u.sh %}{% when Some with (sh) %}
          case to_integer({{ sh.1 }}) is
{%- for arm in u.shift_arms %}
            when {{ arm.0 }} =>
              {{ u.t }} := {% match arm.1 %}{% when Some with (k) %}shift_left(resize({{ u.p }}, {{ u.wacc }}), {{ k }}){% when None %}resize({{ u.p }}, {{ u.wacc }}){% endmatch %};
{%- endfor %}
          end case;
{%- when None %}{% endmatch %}
{%- endmatch %}
          if {{ u.f2 }} = '1' then
            {{ u.acc }} <= {{ u.t }};  -- first op of a sum
          else
            {{ u.acc }} <= {{ u.acc }} + {{ u.t }};
          end if;
        end if;
{%- endfor %}

        -- Decode of step while busy: ops issued (a, b loaded) and sums written.
{%- for u in units %}
        {{ u.v1 }} <= '0';
{%- endfor %}
        valid <= '0';
        if busy = '1' then
          case to_integer(step) is
{%- for c in cycles %}
            when {{ c.step }} =>
{%- for i in c.issues %}
              -- {{ i.comment }}
              {{ i.a }} <= {{ i.a_expr }};
              {{ i.b }} <= {{ i.b_expr }};
{%- match i.sel %}{% when Some with (sel) %}
              {{ sel.0 }} <= to_unsigned({{ sel.1 }}, {{ sel.2 }});
{%- when None %}{% endmatch %}
              {{ i.f1 }} <= '{{ i.first }}';
              {{ i.v1 }} <= '1';
{%- endfor %}
{%- for w in c.writes %}
{%- for l in w.comments %}
              -- {{ l }}
{%- endfor %}
              {{ w.acc }} := {{ w.unit_acc }}({{ w.wacc }} - 1 downto 0);
              {{ w.q.lhs }} := {% for l in w.q.rhs %}{% if !loop.first %}
                {% endif %}{{ l }}{% endfor %};
              {{ w.out.lhs }} <= {% for l in w.out.rhs %}{% if !loop.first %}
                {% endif %}{{ l }}{% endfor %};{{ w.out.post }}
{%- endfor %}
{%- endfor %}
            when others =>
              null;
          end case;
          if step = LAST then
            -- End of the sample: states and outputs load their shadows.
{%- for r in regs %}
            {{ r.name }} <= {{ r.next }};
{%- endfor %}
            valid <= '1';
          end if;
        end if;

        -- Control: accept a sample (inputs latched, step 0) or advance step.
        if en = '1' and (busy = '0' or step = LAST) then
{%- for l in latch %}
          {{ l.0 }} <= {{ l.1 }};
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

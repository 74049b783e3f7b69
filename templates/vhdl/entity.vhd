{% for l in header -%}
-- {{ l }}
{% endfor -%}
--
-- VHDL-2008, ieee.numeric_std only. Latency {{ latency }} clock: the output register is
-- loaded at the edge that accepts a sample (en = '1'), with valid = '1' for one clock.
{%- match tdm %}{% when Some with (t) %}
-- TDM entity: C = {{ t.channels }} channels share this one datapath (the same sums, bit for bit, as
-- the single-channel entity); each channel has its own copy of every state register, in a
-- memory of C entries read at the sample's channel ch (asynchronous read: registers or
-- distributed RAM) and written back at the accepting edge. Every channel is an independent
-- filter: any order of channels, back to back or not. After rst (and at power-up) the C
-- copies are zeroed one channel per clock (C clocks, ready = '0'; en is ignored meanwhile).
{%- when None %}{% endmatch %}

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

entity {{ name }} is
  port (
    clk   : in  std_logic;  -- rising edge
    rst   : in  std_logic;  -- synchronous, active high: state and outputs to zero, valid low
    en    : in  std_logic;  -- a sample is taken at a rising edge where en = '1'
{%- match tdm %}{% when Some with (t) %}
    ch    : in  unsigned({{ t.ch_w - 1 }} downto 0);  -- the sample's channel, 0 .. {{ t.channels - 1 }}
{%- when None %}{% endmatch %}
{%- for p in inputs %}
    {{ p.name }} : in  {{ p.vtype }}({{ p.hi }} downto 0);  -- {{ p.comment }}
{%- endfor %}
{%- for p in outputs %}
    {{ p.name }} : out {{ p.vtype }}({{ p.hi }} downto 0);  -- {{ p.comment }}
{%- endfor %}
    valid : out std_logic{% if tdm.is_some() %};  -- outputs carry the next sample (one clock)
    ready : out std_logic   -- '0' while the state copies are cleared (rst, power-up){% else %}   -- outputs carry the next sample (one clock){% endif %}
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
{%- match tdm %}{% when Some with (t) %}

  -- Channel memories: one copy of every state per channel.
  constant CHANNELS : positive := {{ t.channels }};  -- C, the channels served
{%- for m in t.mems %}
  type {{ m.mem }}_t is array (0 to CHANNELS - 1) of {{ m.vtype }};
  signal {{ m.mem }} : {{ m.mem }}_t;  -- state {{ m.state }}, one per channel
{%- endfor %}
  signal clearing : std_logic := '1';  -- the state copies are being zeroed
  signal clr_ch : natural range 0 to CHANNELS - 1 := 0;  -- the channel zeroed at this edge
  signal take : std_logic;  -- the accepting edge
{%- when None %}{% endmatch %}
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

{%- match tdm %}{% when Some with (t) %}

  -- Channel memories: zeroed after rst one channel per clock, then each accepted sample
  -- writes its channel's next state.
  take <= en and not clearing;
  ready <= not clearing;
{%- for m in t.mems %}
  {{ m.state }} <= {{ m.mem }}(to_integer(ch));
{%- endfor %}

  mems : process (clk)
  begin
    if rising_edge(clk) then
      if clearing = '1' then
{%- for m in t.mems %}
        {{ m.mem }}(clr_ch) <= (others => '0');
{%- endfor %}
      elsif en = '1' then
{%- for m in t.mems %}
        {{ m.mem }}(to_integer(ch)) <= {{ m.next }};
{%- endfor %}
      end if;
    end if;
  end process mems;

  clear : process (clk)
  begin
    if rising_edge(clk) then
      if rst = '1' then
        clearing <= '1';
        clr_ch <= 0;
      elsif clearing = '1' then
        if clr_ch = CHANNELS - 1 then
          clearing <= '0';
          clr_ch <= 0;
        else
          clr_ch <= clr_ch + 1;
        end if;
      end if;
    end if;
  end process clear;
{%- when None %}{% endmatch %}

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
        valid <= {% if tdm.is_some() %}take{% else %}en{% endif %};
        if {% if tdm.is_some() %}take{% else %}en{% endif %} = '1' then
{%- for r in regs %}
          {{ r.name }} <= {{ r.next }};
{%- endfor %}
        end if;
      end if;
    end if;
  end process regs;
end architecture rtl;

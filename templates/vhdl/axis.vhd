{% for l in header -%}
-- {{ l }}
{% endfor -%}
--
-- AXI4-Stream wrapper of {{ name }} ({% if folded %}folded core, {{ cps }} clock(s) per sample{% else %}parallel core, one sample per clock{% endif %},
-- latency {{ latency }}): s_axis_* in, m_axis_* out, one filter sample per transfer.
-- tdata packing (little-endian byte-aligned lanes, the spec's port order):
{%- for l in packing %}
--{{ l }}
{%- endfor %}
-- Flow: a transfer on s_axis (tvalid and tready high at a rising edge) is the core's
-- accepting edge (en). The core cannot stall, so every accepted sample reserves an entry of
-- the output buffer (DEPTH entries: the {{ p.in_flight }} sample(s) the core can hold in flight, the one on
-- m_axis, and one more so that s_axis_tready depends on registers only); s_axis_tready is
-- low while none is free{% if folded %} or the core is busy (ready low){% endif %}, and during rst. No sample is lost or
-- duplicated under any tvalid/tready pattern; with m_axis_tready held high the wrapper
-- takes a sample every {% if folded %}{{ cps }} clocks (the core's rate){% else %}clock{% endif %}. s_axis_tlast is stored with the sample's
-- entry and leaves on m_axis_tlast with its output (tie it low when unused).
-- rst: synchronous, active high; clears the core and the buffer (samples in it are dropped).
{%- if p.tdm() %}
-- TDM: C = {{ p.channels }} channels, one parallel core {{ name }}_tdm (the same arithmetic, one copy of
-- every state per channel). Each sample's channel id 0 .. {{ p.channels - 1 }} comes on s_axis_tuser, in any
-- order; it is stored with the sample's entry and leaves on m_axis_tuser with its outputs
-- (and tlast). Channel c's outputs are those of an independent filter fed channel c's
-- samples only. After rst the core zeroes its C state copies (C clocks, s_axis_tready low).
-- s_axis_tuser must be below C (an id >= C is outside the contract).
{%- endif %}

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

entity {{ name }}_axis is
  port (
    clk           : in  std_logic;  -- rising edge
    rst           : in  std_logic;  -- synchronous, active high
    s_axis_tdata  : in  std_logic_vector({{ p.s_width - 1 }} downto 0);  -- input lanes (header)
    s_axis_tvalid : in  std_logic;
    s_axis_tready : out std_logic;
    s_axis_tlast  : in  std_logic;  -- passed through with the sample
{%- if p.tdm() %}
    s_axis_tuser  : in  std_logic_vector({{ p.ch_w - 1 }} downto 0);  -- the sample's channel, 0 .. {{ p.channels - 1 }}
{%- endif %}
    m_axis_tdata  : out std_logic_vector({{ p.m_width - 1 }} downto 0);  -- output lanes (header)
    m_axis_tvalid : out std_logic;
    m_axis_tready : in  std_logic;
    m_axis_tlast  : out std_logic{% if p.tdm() %};
    m_axis_tuser  : out std_logic_vector({{ p.ch_w - 1 }} downto 0)  -- the channel of the outputs{% endif %}
  );
end entity {{ name }}_axis;

architecture rtl of {{ name }}_axis is
  constant DEPTH : positive := {{ p.depth }};  -- output buffer: {{ p.in_flight }} in flight + 1 on m_axis + 1
  type data_t is array (0 to DEPTH - 1) of std_logic_vector({{ p.m_width - 1 }} downto 0);
  type last_t is array (0 to DEPTH - 1) of std_logic;
  signal buf_data : data_t;
  signal buf_last : last_t;
{%- if p.tdm() %}
  type user_t is array (0 to DEPTH - 1) of std_logic_vector({{ p.ch_w - 1 }} downto 0);
  signal buf_user : user_t;  -- channel of the entry's sample
{%- endif %}
  signal reserved : natural range 0 to DEPTH := 0;  -- entries taken: in the core or in the buffer
  signal filled   : natural range 0 to DEPTH := 0;  -- entries holding an output
  signal rsv_ptr  : natural range 0 to DEPTH - 1 := 0;  -- entry of the next accepted sample
  signal wr_ptr   : natural range 0 to DEPTH - 1 := 0;  -- entry of the core's next output
  signal rd_ptr   : natural range 0 to DEPTH - 1 := 0;  -- entry on m_axis
  signal accept, pop, tready, tvalid : std_logic;
  signal core_valid : std_logic;  -- the core's outputs carry a new sample (one clock)
  signal core_ready : std_logic;  -- the core can take a sample at this edge
{%- for l in p.inputs %}
  signal core_{{ l.port }} : {% if l.signed %}signed{% else %}unsigned{% endif %}({{ l.word_msb }} downto 0);  -- {{ l.format }}
{%- endfor %}
{%- for l in p.outputs %}
  signal core_{{ l.port }} : {% if l.signed %}signed{% else %}unsigned{% endif %}({{ l.word_msb }} downto 0);  -- {{ l.format }}
{%- endfor %}

  function next_ptr(p : natural) return natural is
  begin
    if p = DEPTH - 1 then
      return 0;
    end if;
    return p + 1;
  end function next_ptr;
begin
  tready <= '1' when rst = '0' and core_ready = '1' and reserved /= DEPTH else '0';
  tvalid <= '1' when filled /= 0 else '0';
  s_axis_tready <= tready;
  m_axis_tvalid <= tvalid;
  accept <= s_axis_tvalid and tready;
  pop <= tvalid and m_axis_tready;
  m_axis_tdata <= buf_data(rd_ptr);
  m_axis_tlast <= buf_last(rd_ptr);
{%- if p.tdm() %}
  m_axis_tuser <= buf_user(rd_ptr);
{%- endif %}
{%- if !folded && !p.tdm() %}
  core_ready <= '1';  -- the parallel core takes a sample every clock
{%- endif %}
{%- for l in p.inputs %}
  core_{{ l.port }} <= {% if l.signed %}signed{% else %}unsigned{% endif %}(s_axis_tdata({{ l.hi }} downto {{ l.lo }}));
{%- endfor %}

  core : entity work.{{ name }}{% if p.tdm() %}_tdm{% endif %}
    port map (
      clk => clk,
      rst => rst,
      en => accept,
{%- if p.tdm() %}
      ch => unsigned(s_axis_tuser),
{%- endif %}
{%- for l in p.inputs %}
      {{ l.port }} => core_{{ l.port }},
{%- endfor %}
{%- for l in p.outputs %}
      {{ l.port }} => core_{{ l.port }},
{%- endfor %}
      valid => core_valid{% if folded || p.tdm() %},
      ready => core_ready{% endif %}
    );

  buffer_data : process (clk)
  begin
    if rising_edge(clk) then
      if accept = '1' then
        buf_last(rsv_ptr) <= s_axis_tlast;
{%- if p.tdm() %}
        buf_user(rsv_ptr) <= s_axis_tuser;
{%- endif %}
      end if;
      if core_valid = '1' then
{%- for l in p.outputs %}
        buf_data(wr_ptr)({{ l.lane_hi }} downto {{ l.lo }}) <= std_logic_vector(resize(core_{{ l.port }}, {{ l.lane }}));
{%- endfor %}
      end if;
    end if;
  end process buffer_data;

  buffer_control : process (clk)
  begin
    if rising_edge(clk) then
      if rst = '1' then
        reserved <= 0;
        filled <= 0;
        rsv_ptr <= 0;
        wr_ptr <= 0;
        rd_ptr <= 0;
      else
        if accept = '1' then
          rsv_ptr <= next_ptr(rsv_ptr);
        end if;
        if core_valid = '1' then
          wr_ptr <= next_ptr(wr_ptr);
        end if;
        if pop = '1' then
          rd_ptr <= next_ptr(rd_ptr);
        end if;
        if accept = '1' and pop = '0' then
          reserved <= reserved + 1;
        elsif pop = '1' and accept = '0' then
          reserved <= reserved - 1;
        end if;
        if core_valid = '1' and pop = '0' then
          filled <= filled + 1;
        elsif pop = '1' and core_valid = '0' then
          filled <= filled - 1;
        end if;
      end if;
    end if;
  end process buffer_control;
end architecture rtl;

//! AXI4-Stream wrappers of a core: `hdl/<name>_axis.v`, `hdl/<name>_axis.vhd` and their
//! self-checking test benches `hdl/tb_<name>_axis.v`, `hdl/tb_<name>_axis.vhd`
//! (templates `templates/{verilog,vhdl}/axis*`).
//!
//! This view decides the wrapper's few widths: the byte-aligned lanes of `tdata` and the
//! depth of the output buffer. Everything else (the core's arithmetic) stays in the core.
//!
//! **Packing** (little-endian lanes, the order of the spec's ports): port `k` occupies the
//! lane `[8 * b_k + 8 * ceil(w_k / 8) - 1 : 8 * b_k]` of `tdata`, `b_k` the bytes of the
//! ports before it, `w_k` its word. An input is the low `w_k` bits of its lane (the bits
//! above are ignored); an output is sign-extended (signed formats) or zero-extended
//! (unsigned) to its lane. `tdata` is a whole number of bytes, as AXI4-Stream requires.
//!
//! **Flow control.** The core cannot stall once it has taken a sample (FIXED_POINT.md,
//! "Hardware interface"): its output comes `latency` clocks later whatever the consumer does.
//! So the wrapper reserves an entry of its output buffer for every sample it accepts, and
//! accepts (`s_axis_tready`) only while an entry is free and the core is ready: no sample
//! is lost or duplicated under any `tvalid`/`tready` pattern. The buffer holds the samples
//! in flight in the core (at most `ceil(latency / clocks_per_sample)`) plus the one on
//! `m_axis`, plus one so that `s_axis_tready` depends on registers only (never
//! combinationally on `m_axis_tready`) and still stays high when the consumer never stalls:
//! depth `ceil(latency / clocks_per_sample) + 2`, full throughput (one sample per
//! `clocks_per_sample` clocks). `tlast` is stored with the reserved entry and leaves with
//! its sample.
//!
//! **TDM** (`target.channels` = C > 1): the wrapper instantiates the TDM core
//! `<name>_tdm` (the same sums, one copy of every state per channel, see
//! [`super::verilog::emit_tdm`]) and carries each sample's channel id on `s_axis_tuser`
//! (`ceil(log2 C)` bits, at least 1); the id is stored with the sample's entry, like
//! `tlast`, and leaves on `m_axis_tuser` with its outputs. Parallel cores only.

use super::{Emitted, Header};
use crate::error::{Error, Result};
use askama::Template;
use qforge_model::{Design, Port};
use std::path::PathBuf;

/// One port's lane of `tdata`.
#[derive(Debug, Clone)]
pub struct Lane {
    /// The core's port, `in_u` or `out_x_hat`.
    pub port: String,
    /// The spec's port name.
    pub name: String,
    /// Its format, e.g. `s16.15`.
    pub format: String,
    /// Port word in bits.
    pub word: u32,
    /// MSB index of the word (`word - 1`).
    pub word_msb: u32,
    /// Lowest `tdata` bit of the lane.
    pub lo: u32,
    /// Highest `tdata` bit of the word (`lo + word - 1`).
    pub hi: u32,
    /// Highest `tdata` bit of the lane.
    pub lane_hi: u32,
    /// Lane width in bits (a multiple of 8).
    pub lane: u32,
    /// Bits of the lane above the word.
    pub pad: u32,
    /// Signed format.
    pub signed: bool,
    /// The port's value is wider than a VHDL integer (the VHDL bench reads it digit by
    /// digit).
    pub wide: bool,
    /// Not the first lane (a comma precedes it in a CSV row).
    pub comma: bool,
}

/// The wrapper's plan: lanes and buffer.
#[derive(Debug, Clone)]
pub struct AxisPlan {
    /// Input lanes (`s_axis_tdata`).
    pub inputs: Vec<Lane>,
    /// Output lanes (`m_axis_tdata`).
    pub outputs: Vec<Lane>,
    /// `s_axis_tdata` width (bits, a multiple of 8).
    pub s_width: u32,
    /// `m_axis_tdata` width.
    pub m_width: u32,
    /// Samples in flight in the core at most: `ceil(latency / clocks_per_sample)`.
    pub in_flight: u32,
    /// Output buffer entries: `in_flight + 2`.
    pub depth: u32,
    /// Bits of a buffer index (0 .. depth - 1).
    pub ptr_w: u32,
    /// Bits of an occupancy count (0 .. depth).
    pub cnt_w: u32,
    /// Channels served (TDM); 1: a single-channel wrapper without `tuser`.
    pub channels: u32,
    /// Bits of `tuser`, the channel id (TDM).
    pub ch_w: u32,
}

fn lanes(ports: &[Port], prefix: &str) -> (Vec<Lane>, u32) {
    let mut lo = 0;
    let mut v = Vec::new();
    for (k, p) in ports.iter().enumerate() {
        let word = p.format.word;
        let lane = word.div_ceil(8) * 8;
        v.push(Lane {
            port: format!("{prefix}_{}", p.name),
            name: p.name.clone(),
            format: p.format.to_string(),
            word,
            word_msb: word - 1,
            lo,
            hi: lo + word - 1,
            lane_hi: lo + lane - 1,
            lane,
            pad: lane - word,
            signed: p.format.signed,
            wide: word > 31,
            comma: k > 0,
        });
        lo += lane;
    }
    (v, lo)
}

/// Bits to hold every value `0..=n`.
fn bits_for(n: u32) -> u32 {
    (u32::BITS - n.leading_zeros()).max(1)
}

impl AxisPlan {
    /// The lanes and the buffer of `d`'s wrapper serving `channels` channels.
    pub fn new(d: &Design, channels: u32) -> AxisPlan {
        let (inputs, s_width) = lanes(&d.inputs, "in");
        let (outputs, m_width) = lanes(&d.outputs, "out");
        let cps = d.clocks_per_sample.max(1);
        let in_flight = d.latency.div_ceil(cps).max(1);
        let depth = in_flight + 2;
        AxisPlan {
            inputs,
            outputs,
            s_width: s_width.max(8),
            m_width: m_width.max(8),
            in_flight,
            depth,
            ptr_w: bits_for(depth - 1),
            cnt_w: bits_for(depth),
            channels: channels.max(1),
            ch_w: super::verilog::channel_bits(channels),
        }
    }

    /// A TDM wrapper (more than one channel).
    pub fn tdm(&self) -> bool {
        self.channels > 1
    }

    /// The packing as comment lines (both HDLs' headers and the benches').
    pub fn packing_lines(&self) -> Vec<String> {
        let mut v = Vec::new();
        for (bus, lanes, what) in [
            ("s_axis_tdata", &self.inputs, "input"),
            ("m_axis_tdata", &self.outputs, "output"),
        ] {
            for l in lanes.iter() {
                let ext = match (what, l.pad, l.signed) {
                    ("input", 0, _) => String::new(),
                    ("input", _, _) => format!(", bits {}..{} ignored", l.hi + 1, l.lane_hi),
                    (_, 0, _) => String::new(),
                    (_, _, true) => ", sign-extended to the lane".to_string(),
                    (_, _, false) => ", zero-extended to the lane".to_string(),
                };
                v.push(format!(
                    "  {bus}[{}:{}]  {what} {} ({}, {} bits, raw code{ext})",
                    l.lane_hi, l.lo, l.name, l.format, l.word
                ));
            }
        }
        if self.tdm() {
            for (bus, what) in [
                ("s_axis_tuser", "the sample's channel"),
                ("m_axis_tuser", "the channel of the output"),
            ] {
                v.push(format!(
                    "  {bus}[{}:0]  {what}, 0 .. {} (TDM, {} channels)",
                    self.ch_w - 1,
                    self.channels - 1,
                    self.channels
                ));
            }
        }
        v
    }
}

/// A padding slice of `s_axis_tdata` (Verilog lint: read, so not unused).
struct Pad {
    hi: u32,
    lo: u32,
}

#[derive(Template)]
#[template(path = "verilog/axis.v", escape = "none")]
struct VerilogAxis<'a> {
    header: Vec<String>,
    name: &'a str,
    folded: bool,
    latency: u32,
    cps: u32,
    p: &'a AxisPlan,
    packing: Vec<String>,
    pads: Vec<Pad>,
    /// The output lanes, extended, highest first: `{ {8{core_out_y[23]}}, core_out_y }`.
    m_concat: String,
}

#[derive(Template)]
#[template(path = "vhdl/axis.vhd", escape = "none")]
struct VhdlAxis<'a> {
    header: Vec<String>,
    name: &'a str,
    folded: bool,
    latency: u32,
    cps: u32,
    p: &'a AxisPlan,
    packing: Vec<String>,
}

#[derive(Template)]
#[template(path = "verilog/tb_axis.v", escape = "none")]
struct VerilogAxisTb<'a> {
    header: Vec<String>,
    name: &'a str,
    p: &'a AxisPlan,
    packing: Vec<String>,
    /// `$fscanf` format of an input row, e.g. `%d,%d\n`.
    in_format: String,
    /// `$fscanf` format of an expected-output row.
    out_format: String,
    /// Clocks per sample of the core.
    cps: u32,
    /// The expected lanes, highest first: `{e_1, e_0}`.
    e_concat: String,
}

#[derive(Template)]
#[template(path = "vhdl/tb_axis.vhd", escape = "none")]
struct VhdlAxisTb<'a> {
    header: Vec<String>,
    name: &'a str,
    p: &'a AxisPlan,
    packing: Vec<String>,
    /// Clocks per sample of the core.
    cps: u32,
}

/// The output lanes as one Verilog concatenation, highest lane first, each word extended
/// to its lane.
fn verilog_concat(outputs: &[Lane]) -> String {
    let parts: Vec<String> = outputs
        .iter()
        .rev()
        .map(|l| {
            let core = format!("core_{}", l.port);
            match (l.pad, l.signed) {
                (0, _) => core,
                (n, true) => format!("{{{n}{{{core}[{}]}}}}, {core}", l.word_msb),
                (n, false) => format!("{n}'d0, {core}"),
            }
        })
        .collect();
    format!("{{{}}}", parts.join(", "))
}

/// The AXI4-Stream wrappers of `d` and their benches, serving `channels` channels (TDM
/// when more than one: then also the TDM cores `hdl/<name>_tdm.{v,vhd}`).
pub fn emit(
    d: &Design,
    plan: &super::plan::Plan,
    header: &Header,
    channels: u32,
) -> Result<Vec<Emitted>> {
    if channels > 1 && d.schedule.is_some() {
        return Err(Error::Usage(format!(
            "target.channels = {channels}: the TDM wrapper is built on the parallel core only; \
             this design is folded\n  help: use architecture = \"parallel\" with channels"
        )));
    }
    let p = AxisPlan::new(d, channels);
    let render = |r: std::result::Result<String, askama::Error>| {
        r.map(|mut s| {
            if !s.ends_with('\n') {
                s.push('\n');
            }
            s
        })
        .map_err(|e| Error::Internal(format!("axis template: {e}")))
    };
    let packing = p.packing_lines();
    let pads = p
        .inputs
        .iter()
        .filter(|l| l.pad > 0)
        .map(|l| Pad {
            hi: l.lane_hi,
            lo: l.hi + 1,
        })
        .collect();
    let folded = d.schedule.is_some();
    let name = d.name.as_str();
    let row = |n: usize| vec!["%d"; n + usize::from(p.tdm())].join(",") + "\\n";
    let v = VerilogAxis {
        header: header.lines(),
        name,
        folded,
        latency: d.latency,
        cps: d.clocks_per_sample,
        p: &p,
        packing: packing.clone(),
        pads,
        m_concat: verilog_concat(&p.outputs),
    };
    let vh = VhdlAxis {
        header: header.lines(),
        name,
        folded,
        latency: d.latency,
        cps: d.clocks_per_sample,
        p: &p,
        packing: packing.clone(),
    };
    let vt = VerilogAxisTb {
        header: header.lines(),
        name,
        p: &p,
        packing: packing.clone(),
        in_format: row(p.inputs.len()),
        out_format: row(p.outputs.len()),
        cps: d.clocks_per_sample.max(1),
        e_concat: format!(
            "{{{}}}",
            (0..p.outputs.len())
                .rev()
                .map(|k| format!("e_{k}"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let ht = VhdlAxisTb {
        header: header.lines(),
        name,
        p: &p,
        packing,
        cps: d.clocks_per_sample.max(1),
    };
    let mut files = Vec::new();
    if p.tdm() {
        files.push(super::verilog::emit_tdm(d, plan, header, channels)?);
        files.push(super::vhdl::emit_tdm(d, plan, header, channels)?);
    }
    files.extend([
        Emitted {
            path: PathBuf::from(format!("hdl/{name}_axis.v")),
            contents: render(v.render())?,
        },
        Emitted {
            path: PathBuf::from(format!("hdl/{name}_axis.vhd")),
            contents: render(vh.render())?,
        },
        Emitted {
            path: PathBuf::from(format!("hdl/tb_{name}_axis.v")),
            contents: render(vt.render())?,
        },
        Emitted {
            path: PathBuf::from(format!("hdl/tb_{name}_axis.vhd")),
            contents: render(ht.render())?,
        },
    ]);
    Ok(files)
}

/// One channel's vectors for [`interleave`]: its input and expected-output CSV texts (a
/// header line, then one row per sample, as `vectors/<stim>.{in,out}.csv`).
#[derive(Debug, Clone)]
pub struct ChannelVectors {
    /// The inputs (`<stim>.in.csv`).
    pub inputs: String,
    /// The model's outputs on them (`<stim>.out.csv`).
    pub outputs: String,
}

/// The vectors of a TDM bench: the channels' rows interleaved in a random order (seeded,
/// any channel at any step while it has rows left, so runs of one channel and every
/// transition between channels occur), each row prefixed by its channel. Returns the input
/// and the expected CSV texts. Channel `k`'s expected rows are the model run on channel
/// `k`'s inputs alone, so a core that mixes the channels' states fails. At most `limit`
/// rows per channel.
pub fn interleave(
    channels: &[ChannelVectors],
    limit: usize,
    seed: u64,
) -> Result<(String, String)> {
    let rows = |t: &str| -> (String, Vec<String>) {
        let mut l = t.lines();
        let head = l.next().unwrap_or("").to_string();
        (
            head,
            l.filter(|r| !r.trim().is_empty())
                .take(limit)
                .map(str::to_string)
                .collect(),
        )
    };
    let mut ins = Vec::new();
    let mut outs = Vec::new();
    let (mut hin, mut hout) = (String::new(), String::new());
    for (k, c) in channels.iter().enumerate() {
        let (hi, i) = rows(&c.inputs);
        let (ho, o) = rows(&c.outputs);
        if i.len() != o.len() {
            return Err(Error::Internal(format!(
                "TDM vectors: channel {k} has {} input rows and {} expected rows",
                i.len(),
                o.len()
            )));
        }
        (hin, hout) = (hi, ho);
        ins.push(i);
        outs.push(o);
    }
    let mut next = vec![0usize; channels.len()];
    let mut state = seed | 1;
    let mut text_in = format!("channel,{hin}\n");
    let mut text_out = format!("channel,{hout}\n");
    loop {
        let live: Vec<usize> = (0..channels.len())
            .filter(|&k| next[k] < ins[k].len())
            .collect();
        if live.is_empty() {
            break;
        }
        // xorshift64: reproducible, no dependency.
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let k = live[(state % live.len() as u64) as usize];
        text_in.push_str(&format!("{k},{}\n", ins[k][next[k]]));
        text_out.push_str(&format!("{k},{}\n", outs[k][next[k]]));
        next[k] += 1;
    }
    Ok((text_in, text_out))
}

/// The TDM vectors of a design folder (`vectors/tdm/`): channel `k` replays the stimulus
/// `stimuli[k % stimuli.len()]` of `vectors/` (the model's outputs on it are its expected
/// rows), interleaved in a random order by [`interleave`]; `vectors/tdm/check.list` runs
/// them at full rate (mode 0) and under random handshakes (mode 1).
pub fn tdm_vectors(
    vectors: &std::path::Path,
    stimuli: &[String],
    channels: u32,
) -> Result<Vec<Emitted>> {
    if stimuli.is_empty() {
        return Err(Error::Internal("TDM vectors: no stimuli".into()));
    }
    let read = |p: std::path::PathBuf| std::fs::read_to_string(&p).map_err(|e| Error::io(p, e));
    let mut ch = Vec::new();
    let mut names = Vec::new();
    for k in 0..channels as usize {
        let s = &stimuli[k % stimuli.len()];
        ch.push(ChannelVectors {
            inputs: read(vectors.join(format!("{s}.in.csv")))?,
            outputs: read(vectors.join(format!("{s}.out.csv")))?,
        });
        names.push(format!("channel {k}: {s}"));
    }
    let (i, o) = interleave(&ch, usize::MAX, 0x9e37_79b9_7f4a_7c15)?;
    Ok(vec![
        Emitted {
            path: PathBuf::from("vectors/tdm/axis.in.csv"),
            contents: i,
        },
        Emitted {
            path: PathBuf::from("vectors/tdm/axis.out.csv"),
            contents: o,
        },
        Emitted {
            path: PathBuf::from("vectors/tdm/check.list"),
            contents: "vectors/tdm/axis.in.csv vectors/tdm/axis.out.csv 0\n\
                       vectors/tdm/axis.in.csv vectors/tdm/axis.out.csv 1\n"
                .to_string(),
        },
        Emitted {
            path: PathBuf::from("vectors/tdm/README"),
            contents: format!(
                "TDM vectors of the AXI4-Stream wrapper ({channels} channels), rows interleaved in a \
                 random order,\nthe first column the channel (s_axis_tuser / m_axis_tuser):\n{}\n",
                names.join("\n")
            ),
        },
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_hold_their_range() {
        assert_eq!(bits_for(1), 1);
        assert_eq!(bits_for(2), 2);
        assert_eq!(bits_for(3), 2);
        assert_eq!(bits_for(4), 3);
    }

    #[test]
    fn interleave_keeps_each_channels_order() {
        let c = |a: &str, b: &str| ChannelVectors {
            inputs: format!("u\n{a}"),
            outputs: format!("y\n{b}"),
        };
        let ch = [
            c("1\n2\n3\n4", "10\n20\n30\n40"),
            c("5\n6\n7", "50\n60\n70"),
        ];
        let (i, o) = interleave(&ch, usize::MAX, 7).unwrap();
        let rows: Vec<&str> = i.lines().skip(1).collect();
        assert_eq!(i.lines().next(), Some("channel,u"));
        assert_eq!(rows.len(), 7);
        let of = |k: &str| -> Vec<&str> {
            rows.iter()
                .filter(|r| r.starts_with(k))
                .map(|r| &r[2..])
                .collect()
        };
        assert_eq!(of("0,"), ["1", "2", "3", "4"]);
        assert_eq!(of("1,"), ["5", "6", "7"]);
        // the expected rows follow the same order
        for (a, b) in i.lines().zip(o.lines()).skip(1) {
            assert_eq!(a[..2], b[..2]);
            assert_eq!(format!("{}0", &a[2..]), b[2..]);
        }
        // not round-robin
        assert_ne!(rows, ["0,1", "1,5", "0,2", "1,6", "0,3", "1,7", "0,4"]);
    }
}

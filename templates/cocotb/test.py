{% for l in header -%}
# {{ l }}
{% endfor -%}
#
# cocotb test of {{ name }} on Icarus Verilog: replays every vector of the design folder
# (vectors/<stim>.in.csv, raw codes) into hdl/{{ name }}.v{% if folded %} (a sample where ready is high){% endif %}, with en
# held high and with gaps, and compares every valid output with vectors/<stim>.out.csv
# (==, the bit-true model's outputs). Run from anywhere:
#   python3 cocotb/test_{{ name }}.py      # prints PASS or FAIL, exit status 1 on FAIL
# (cocotb 2.x from PyPI; the build goes to cocotb/sim_build). QFORGE_VECTORS=DIR replays the
# vectors of DIR instead.
import csv
import os
import pathlib
import sys

import cocotb
from cocotb.clock import Clock
from cocotb.triggers import FallingEdge

HERE = pathlib.Path(__file__).resolve().parent
DESIGN = HERE.parent
NAME = "{{ name }}"
INPUTS = [{% for p in inputs %}"{{ p.id }}", {% endfor %}]
OUTPUTS = [{% for p in outputs %}("{{ p.id }}", {% if p.signed %}True{% else %}False{% endif %}), {% endfor %}]
FOLDED = {% if folded %}True{% else %}False{% endif %}
LATENCY = {{ latency }}


def vectors_dir():
    return pathlib.Path(os.environ.get("QFORGE_VECTORS", DESIGN / "vectors"))


def rows(path):
    with open(path, newline="") as f:
        r = csv.reader(f)
        next(r)
        return [[int(v) for v in row] for row in r if row]


def value(sig, signed):
    v = sig.value
    return v.to_signed() if signed else v.to_unsigned()


async def replay(dut, inputs, gaps):
    """Drives one stimulus; returns the output rows seen with valid high."""
    got = []
    dut.rst.value = 1
    dut.en.value = 0
    for _ in range(2):
        await FallingEdge(dut.clk)
    dut.rst.value = 0
    seed = 0x2545F491
    pending = list(inputs)
    idle = 0
    while pending or idle < LATENCY + 2:
        await FallingEdge(dut.clk)
        if int(dut.valid.value) == 1:
            got.append([value(getattr(dut, n), s) for n, s in OUTPUTS])
        if not pending:
            dut.en.value = 0
            idle += 1
            continue
        seed = (seed * 1103515245 + 12345) & 0xFFFFFFFF
        ready = (not FOLDED) or int(dut.ready.value) == 1
        if ready and not (gaps and (seed >> 16) & 3 == 0):
            for n, v in zip(INPUTS, pending.pop(0)):
                getattr(dut, n).value = v
            dut.en.value = 1
        else:
            dut.en.value = 0
    return got


@cocotb.test()
async def matches_the_model(dut):
    cocotb.start_soon(Clock(dut.clk, 10, unit="ns").start())
    vdir = vectors_dir()
    stims = sorted(p.name[: -len(".in.csv")] for p in vdir.glob("*.in.csv"))
    assert stims, f"no vectors in {vdir}"
    total = 0
    for stim in stims:
        inputs = rows(vdir / f"{stim}.in.csv")
        expected = rows(vdir / f"{stim}.out.csv")
        for gaps in (False, True):
            got = await replay(dut, inputs, gaps)
            assert len(got) == len(expected), (
                f"{stim}: {len(got)} outputs, expected {len(expected)}"
            )
            for k, (g, e) in enumerate(zip(got, expected)):
                assert g == e, f"{stim} (gaps {gaps}): sample {k}: got {g}, expected {e}"
            total += len(got)
    dut._log.info(f"{NAME}: {len(stims)} stimuli, {total} samples bit-exact")


def main():
    from cocotb_tools.runner import get_results, get_runner

    runner = get_runner("icarus")
    build = HERE / "sim_build"
    runner.build(
        sources=[DESIGN / "hdl" / f"{NAME}.v"],
        hdl_toplevel=NAME,
        build_dir=build,
        always=True,
        timescale=("1ns", "1ps"),
    )
    xml = runner.test(
        hdl_toplevel=NAME,
        test_module=f"test_{NAME}",
        test_dir=HERE,
        build_dir=build,
        timescale=("1ns", "1ps"),
    )
    n, failed = get_results(xml)
    if n == 0 or failed:
        print(f"FAIL cocotb {NAME}: {failed} of {n} test(s) failed")
        sys.exit(1)
    print(f"PASS cocotb {NAME}: {n} test(s)")


if __name__ == "__main__":
    main()

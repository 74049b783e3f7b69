#!/usr/bin/env bash
# qforge: install what the tests need (when missing) and run every test tier.
# This is the README's test command; .ci/run calls it.
set -euo pipefail
cd "$(dirname "$0")/.."

# Debian packages the co-simulation, synthesis and report tiers use: command -> package.
need_apt=()
for pair in iverilog:iverilog verilator:verilator ghdl:ghdl yosys:yosys gcc:gcc clang:clang \
            arm-none-eabi-gcc:gcc-arm-none-eabi chromium:chromium \
            nextpnr-ice40:nextpnr-ice40 icepack:fpga-icestorm; do
  tool=${pair%%:*}
  pkg=${pair#*:}
  command -v "$tool" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "== installing ${need_apt[*]} (Debian packages)"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need_apt[@]}" >/dev/null
  else
    echo "error: missing Debian packages ${need_apt[*]}; install them with: sudo apt-get install -y ${need_apt[*]}" >&2
    exit 2
  fi
fi

# clang's sanitizer runtime is a separate Debian package (libclang-rt-<major>-dev).
probe=$(mktemp -d)
if command -v clang >/dev/null 2>&1 &&
   ! echo 'int main(void) { return 0; }' | clang -x c -fsanitize=address,undefined -o "$probe/a" - 2>/dev/null; then
  rt="libclang-rt-$(clang -dumpversion | cut -d. -f1)-dev"
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "== installing $rt (clang's sanitizer runtime)"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$rt" >/dev/null
  else
    echo "error: clang cannot link -fsanitize=address; install it with: sudo apt-get install -y $rt" >&2
    exit 2
  fi
fi
rm -rf "$probe"

echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy -D warnings"
cargo clippy --workspace --all-targets --locked -- -D warnings
echo "== cargo test"
cargo test --workspace --locked

#!/usr/bin/env bash
# Wake-up latency of the octopus loop pacing versus cyclictest (rt-tests) at
# the same SCHED_FIFO priority, period (1 ms) and cycle count, in one run.
# Needs root (or CAP_SYS_NICE) and the rt-tests package.
set -euo pipefail
cd "$(dirname "$0")/.."
PRIO=${1:-80}
CYCLES=${2:-30000}
command -v cyclictest >/dev/null || { echo "install rt-tests (apt-get install rt-tests)"; exit 1; }
cargo build -q --release -p octopus-rt --example wake_latency
echo "machine: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) CPUs, kernel $(uname -r), load $(cut -d' ' -f1-3 /proc/loadavg)"
./target/release/examples/wake_latency "$PRIO" "$CYCLES"
hist=$(mktemp)
cyclictest -m -q -p "$PRIO" -i 1000 -l "$CYCLES" -h 5000 >"$hist"
python3 - "$hist" "$CYCLES" <<'PY'
import sys
rows = [l.split() for l in open(sys.argv[1]) if l[:1].isdigit()]
counts = [(int(r[0]), int(r[1])) for r in rows]
total = sum(c for _, c in counts)
def q(p):
    acc = 0
    for us, c in counts:
        acc += c
        if acc >= p * total:
            return us
    return counts[-1][0]
mx = next((l.split()[-1] for l in open(sys.argv[1]) if 'Max Latencies' in l), '?')
avg = next((l.split()[-1] for l in open(sys.argv[1]) if 'Avg Latencies' in l), '?')
print(f"cyclictest p50_us={q(0.5)} p99_us={q(0.99)} max_us={int(mx)} mean_us={int(avg)} cycles={total}")
PY
rm -f "$hist"

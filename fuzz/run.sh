#!/usr/bin/env bash
# Runs every fuzz target for a bounded time (CI). Usage:
#   fuzz/run.sh [seconds-per-target]   (default 60)
# Needs cargo-fuzz (`cargo install cargo-fuzz`) and a nightly toolchain for
# the sanitizer flags; without nightly it falls back to RUSTC_BOOTSTRAP=1 on
# the default toolchain. Exits non-zero on the first crash; the crashing
# input is left in fuzz/artifacts/<target>/ (turn it into a regression test
# in the owning crate).
set -euo pipefail
cd "$(dirname "$0")"
secs="${1:-60}"
targets=(protocol robot_description scenario safety_config supervisor)
if rustup toolchain list 2>/dev/null | grep -q '^nightly'; then
  run=(cargo +nightly fuzz)
else
  export RUSTC_BOOTSTRAP=1
  run=(cargo fuzz)
fi
"${run[@]}" build -O
for t in "${targets[@]}"; do
  echo "== fuzz target $t for ${secs}s"
  mkdir -p "corpus/$t"
  # Seed with the repository's own well-formed inputs.
  case "$t" in
    robot_description) cp -n ../config/octopus3.toml "corpus/$t/" 2>/dev/null || true ;;
    scenario) cp -n ../config/scenarios/*.toml seeds/scenario/*.toml "corpus/$t/" 2>/dev/null || true ;;
  esac
  "${run[@]}" run -O "$t" "corpus/$t" -- -max_total_time="$secs" -rss_limit_mb=2048 -print_final_stats=1
done
echo "all fuzz targets ran ${secs}s each without a crash"

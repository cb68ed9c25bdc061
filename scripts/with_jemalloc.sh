#!/usr/bin/env bash
# Runs a command with jemalloc as malloc, page-keeping (issue 18, docs/speed.md):
#   scripts/with_jemalloc.sh python bench/bench_model.py
# XLA's CPU runtime allocates each step's temporary buffer anew (3.2 GiB for the paper-size
# training step at batch 16); glibc serves such a block with a fresh mmap, so every step
# page-faults it in again (~850 000 faults, 1.2-1.8 s of system time a step here, and more
# when the kernel must reclaim or compact first). jemalloc with decay off keeps the pages
# and hands them back to the next step: no faults after the first. Without the library
# (Debian: libjemalloc2; `make bench-deps` installs it as root) the command runs unchanged.
set -euo pipefail
lib="$(ldconfig -p 2>/dev/null | grep -o '/[^ ]*libjemalloc\.so\.2' | head -1 || true)"
if [ -n "$lib" ]; then
  export LD_PRELOAD="${lib}${LD_PRELOAD:+:$LD_PRELOAD}"
  export MALLOC_CONF="${MALLOC_CONF:-dirty_decay_ms:-1,muzzy_decay_ms:-1}"
else
  echo "with_jemalloc.sh: libjemalloc.so.2 not found (Debian: apt-get install libjemalloc2); running with the system malloc" >&2
fi
exec "$@"

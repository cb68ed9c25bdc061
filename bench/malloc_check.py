"""Which malloc a bench process runs with, recorded in its JSON line (docs/speed.md: the
JAX training step's time depends on it; scripts/with_jemalloc.sh)."""

from pathlib import Path


def malloc_in_use() -> str:
    """The malloc of this process: jemalloc (scripts/with_jemalloc.sh) or system."""
    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:
        return "unknown"
    return "jemalloc" if "libjemalloc" in maps else "system"

"""Runs a Python file or module with `import open3d` failing, as on a GPU machine without it.

usage: python tests/bench/no_open3d.py (FILE.py | -m MODULE) [ARGS...]
"""

import importlib.abc
import os
import runpy
import sys


class _BlockOpen3d(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "open3d" or name.startswith("open3d."):
            raise ImportError(f"No module named {name!r} (blocked by {__file__})")
        return None


def main() -> None:
    sys.meta_path.insert(0, _BlockOpen3d())
    if sys.argv[1] == "-m":
        module, sys.argv = sys.argv[2], sys.argv[2:]
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    else:
        sys.argv = sys.argv[1:]
        sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))  # as `python FILE`
        runpy.run_path(sys.argv[0], run_name="__main__")


if __name__ == "__main__":
    main()

"""Every command the README shows names a real entry point, config, variant, key and flag.

The commands themselves run in other tests (and `make demo`); this keeps the README from
drifting away from the code: a renamed flag or config key fails here.
"""

import importlib.util
import re
import shlex
from pathlib import Path

import pytest

from lcpr_jax.config_file import load_config
from tests.conftest import REPO_ROOT

README = (REPO_ROOT / "README.md").read_text()


def _commands() -> list[str]:
    """`python ...` lines of the README's code, continuation lines joined."""
    joined = re.sub(r"\\\n\s*", " ", README)
    commands = []
    for line in joined.splitlines():
        line = line.strip()
        if line.startswith("python ") or line.startswith(".venv/bin/python "):
            commands.append(line.split("#")[0].strip())
    return commands


COMMANDS = _commands()


def _source_of(argv: list[str]) -> tuple[str, list[str]]:
    """The entry point's source text (module or script) and the remaining arguments."""
    if argv[1] == "-m":
        spec = importlib.util.find_spec(argv[2])
        assert spec is not None, f"README runs `python -m {argv[2]}`, which does not exist"
        origin = spec.origin
        if origin.endswith("__init__.py"):
            main = importlib.util.find_spec(argv[2] + ".__main__")
            origin = main.origin if main else origin
        return Path(origin).read_text(), argv[3:]
    script = REPO_ROOT / argv[1]
    assert script.is_file(), f"README runs `python {argv[1]}`, which does not exist"
    return script.read_text(), argv[2:]


def test_the_readme_shows_commands():
    assert len(COMMANDS) >= 15


@pytest.mark.parametrize("command", COMMANDS)
def test_command_names_real_entry_points_configs_keys_and_flags(command):
    argv = shlex.split(command.replace("$", "X"))
    source, args = _source_of(argv)
    config_spec = next((a.split("=", 1)[1] for a in args if a.startswith("--config=")), None)
    if "--config" in args:
        config_spec = args[args.index("--config") + 1]
    config = load_config(config_spec or "configs/default.py", root=REPO_ROOT)
    for arg in args:
        if arg.startswith("--config."):
            key = arg[len("--config.") :].split("=", 1)[0]
            node = config
            for part in key.split("."):
                assert part in node, f"README's {arg}: no config key {key!r}"
                node = node[part]
        elif arg.startswith("--"):
            flag = arg[2:].split("=", 1)[0]
            names = {flag, flag.replace("-", "_"), flag.removeprefix("no-").replace("-", "_")}
            assert any(
                f'"{n}"' in source or f"'{n}'" in source or f"--{n}" in source for n in names
            ), f"README's `{command}` passes --{flag}, which its entry point does not define"

"""Every command the README and docs/*.md show names a real entry point, config, variant, key
and flag.

The commands themselves run in other tests (and `make demo`); this keeps the documents from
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
# The README's long records (the cross-scene benchmark, real KITTI geometry, speed).
DOCS = {path.name: path.read_text() for path in sorted((REPO_ROOT / "docs").glob("*.md"))}


def _commands(text: str) -> list[str]:
    """`python ...` lines of a document's code, continuation lines joined."""
    joined = re.sub(r"\\\n\s*", " ", text)
    commands = []
    for line in joined.splitlines():
        line = line.strip()
        if line.startswith("python ") or line.startswith(".venv/bin/python "):
            commands.append(line.split("#")[0].strip())
    return commands


COMMANDS = _commands(README) + [c for text in DOCS.values() for c in _commands(text)]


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


def _anchors(text: str) -> set[str]:
    """GitHub's anchors of a Markdown text's headings (lower case, punctuation dropped,
    spaces to hyphens; a repeated heading also gets -1, -2, ...)."""
    anchors, seen = set(), {}
    fenced = False
    for line in text.splitlines():
        fenced = fenced != line.startswith("```")
        match = re.match(r"#{1,6} (.*)", line)
        if fenced or not match:
            continue
        slug = re.sub(r"[^\w\- ]", "", match.group(1).strip().lower()).replace(" ", "-")
        anchors.add(slug if slug not in seen else f"{slug}-{seen[slug]}")
        seen[slug] = seen.get(slug, 0) + 1
    return anchors


DOCUMENTS = {Path("README.md"): README, **{Path("docs") / name: t for name, t in DOCS.items()}}
LINKS = [
    (path, target)
    for path, text in DOCUMENTS.items()
    for target in re.findall(r"\]\(([^)\s]+)\)", text)
    if not re.match(r"[a-z]+:", target)  # http(s), mailto
]


def test_the_documents_link_each_other():
    assert any(str(t).startswith("docs/cross_scene.md#") for _, t in LINKS)


@pytest.mark.parametrize(("document", "target"), LINKS, ids=[f"{p}:{t}" for p, t in LINKS])
def test_every_link_reaches_a_file_and_heading(document, target):
    """The README's sections moved to docs/ (and their links back) still resolve: a renamed
    heading or a moved file fails here."""
    file_part, _, anchor = target.partition("#")
    path = (REPO_ROOT / document).parent / file_part if file_part else REPO_ROOT / document
    assert path.exists(), f"{document} links {target}: {path} does not exist"
    if anchor:
        assert anchor in _anchors(path.read_text()), f"{document} links {target}: no such heading"

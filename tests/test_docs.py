"""The documentation holds together: links resolve, the README's commands are the real ones.

Checked on README.md, baselines/README.md and docs/*.md: every relative link and image points to
an existing file (and a ``#anchor`` to a heading of that file); the README's "Two commands" are
exactly the main command and the command ``.ci/run`` runs; every ``crowdfv ...`` command in their
code blocks parses with the real command line; the README's scene example is a valid
scene; the README stays short; the architecture figure's script runs.
"""

import importlib.util
import re
import shlex
import tomllib
from pathlib import Path

import pytest

from crowdfv.cli import UsageError, build_parser
from crowdfv.grid import build_grid
from crowdfv.scene import parse_scene

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
PAGES = [README, ROOT / "baselines" / "README.md", *sorted(DOCS.glob("*.md"))]

# The main job: install the package and run the main example. The README's first command.
MAIN_COMMAND = ("python3 -m venv .venv && . .venv/bin/activate && pip install . && "
                "crowdfv run examples/room.toml --out results/room")
README_MAX_LINES = 200
# The pages the README promises (docs/<name>.md), each linked from it.
REQUIRED_PAGES = ("scene-format", "numerics", "performance", "verification", "validation", "architecture")

FENCE = re.compile(r"^(```|~~~)[^\n]*\n.*?^\1[ \t]*$", re.S | re.M)
INLINE_CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
REF_LINK = re.compile(r"^\s*\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)", re.M)
HTML_SRC = re.compile(r"<(?:img|a)\b[^>]*\b(?:src|href)=\"([^\"]+)\"", re.I)
COMMENT = re.compile(r"<!--.*?-->", re.S)
HEADING = re.compile(r"^#{1,6}[ \t]+(.+?)[ \t]*#*[ \t]*$", re.M)


def _prose(text):
    """The text without fenced code blocks, inline code spans and HTML comments (no links there)."""
    return INLINE_CODE.sub("code", COMMENT.sub("", FENCE.sub("", text)))


def _slug(heading):
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens.

    >>> _slug("Outputs of `crowdfv run SCENE --out DIR`")
    'outputs-of-crowdfv-run-scene---out-dir'
    """
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(path):
    """Every anchor of a markdown file's headings (repeats get ``-1``, ``-2``, ... as on GitHub)."""
    seen = {}
    out = set()
    for heading in HEADING.findall(FENCE.sub("", path.read_text(encoding="utf-8"))):
        slug = _slug(heading)
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def _targets(path):
    prose = _prose(path.read_text(encoding="utf-8"))
    return LINK.findall(prose) + REF_LINK.findall(prose) + HTML_SRC.findall(prose)


def _relative(target):
    return not re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target) and not target.startswith("//")


def _section(text, title):
    """The body of the ``## title`` section of a markdown text."""
    m = re.search(rf"^## {re.escape(title)}[ \t]*\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert m, f"no '## {title}' section"
    return m.group(1)


def _blocks(text):
    """The contents of the fenced code blocks of a markdown text, with their info strings."""
    return [(m.group(1).strip(), m.group(2).strip())
            for m in re.finditer(r"^```([^\n]*)\n(.*?)^```[ \t]*$", text, re.S | re.M)]


def _ci_command():
    """The one command of .ci/run (after the shebang, comments, ``set`` and the ``cd`` to the root)."""
    lines = [ln.strip() for ln in (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()]
    commands = [ln for ln in lines if ln and not ln.startswith("#") and not ln.startswith("set ")
                and not ln.startswith("cd ")]
    assert len(commands) == 1, commands
    return commands[0]


def test_the_pages_exist_and_the_readme_links_them():
    targets = {t.split("#")[0] for t in _targets(README)}
    for name in REQUIRED_PAGES:
        assert (DOCS / f"{name}.md").is_file(), name
        assert f"docs/{name}.md" in targets, f"README.md does not link docs/{name}.md"
    assert "baselines/README.md" in targets


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_and_image_resolves(page):
    targets = [t for t in _targets(page) if _relative(t)]
    assert targets or page.name != "README.md" or page.parent != ROOT, "the README links nothing"
    broken = []
    for target in targets:
        file, _, anchor = target.partition("#")
        dest = (page.parent / file).resolve() if file else page
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            broken.append(f"{target}: no heading with this anchor in {dest.relative_to(ROOT)}")
    assert not broken, f"{page.relative_to(ROOT)}: " + "; ".join(broken)


def test_every_image_is_a_file_of_the_repository():
    for page in PAGES:
        for target in _targets(page):
            if _relative(target) and target.lower().endswith((".png", ".svg", ".jpg", ".gif")):
                dest = (page.parent / target).resolve()
                assert dest.is_file() and dest.stat().st_size > 0, target
                assert ROOT in dest.parents, f"{target} lies outside the repository"


def test_the_two_commands_are_the_main_command_and_what_ci_runs():
    blocks = [body for _, body in _blocks(_section(README.read_text(encoding="utf-8"), "Two commands"))]
    assert blocks == [MAIN_COMMAND, _ci_command()]
    assert (ROOT / "examples" / "room.toml").is_file()


def test_the_readme_is_short():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n < README_MAX_LINES, f"README.md has {n} lines"


def _crowdfv_commands(page):
    """The ``crowdfv ...`` commands of a page's shell code blocks, as argument lists."""
    for info, body in _blocks(page.read_text(encoding="utf-8")):
        if info in ("", "sh", "bash", "console"):
            for line in body.splitlines():
                for part in line.split("&&"):
                    if part.strip().startswith("crowdfv "):
                        yield shlex.split(part, comments=True)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_commands_in_code_blocks_parse(page):
    commands = list(_crowdfv_commands(page))
    if page == README:
        assert len(commands) >= 5
    parser = build_parser()
    for words in commands:
        try:
            args = parser.parse_args(words[1:])
        except (UsageError, SystemExit) as err:
            raise AssertionError(f"{page.name}: {shlex.join(words)}: {err}") from None
        assert args.command == words[1]


def test_the_readme_scene_example_is_a_valid_scene():
    scenes = [body for info, body in _blocks(README.read_text(encoding="utf-8")) if info == "toml"]
    assert scenes
    for body in scenes:
        scene = parse_scene(tomllib.loads(body), source="README.md")
        grid = build_grid(scene)
        assert grid.exit.any() and grid.floor.any()


def test_the_architecture_figure_script_writes_a_png(tmp_path):
    spec = importlib.util.spec_from_file_location("make_architecture_figure", DOCS / "make_architecture_figure.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = module.main(["--out", str(tmp_path / "a.png"), "--dpi", "40"])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

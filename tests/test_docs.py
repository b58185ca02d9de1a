"""The documentation: no file of the repository points at a file that is not in it, and the
Sphinx site builds with warnings as errors.

* References that can only resolve outside the repository (the reading material the project was
  written from) are errors: they would be dead links for everyone else.
* Relative links of Markdown (``[text](path)``), the files that reStructuredText and MyST
  directives read (``literalinclude``, ``include``, ``plot``, ``image``, ``figure``), and
  repository paths mentioned in text (``docs/theory.md``, ``tests/vehicles.py``) must exist.
* ``make docs`` builds the site in CI; here the same build runs when Sphinx is installed.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# spelled in pieces, so that this file does not match itself
OUTSIDE = ["../" + "shared", "paper" + "-notes", "design" + ".md"]
TEXT_SUFFIXES = {".md", ".rst", ".py", ".toml", ".txt", ".cfg", ".ini", ".json", ".yml", ".yaml", ".html", ""}
MD_LINK = re.compile(r"!?\[[^\]\n]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
DIRECTIVE = re.compile(r"(?:^\s*\.\.\s+|^\s*```\{)(literalinclude|include|plot|image|figure)(?:::|\})[ \t]+(\S+)",
                       re.MULTILINE)
MENTION = re.compile(r"(?<![\w./-])((?:docs|tests|examples|benchmarks|src)/[\w./-]*\.(?:md|rst|py|toml|png|svg|json))\b")


def _files() -> list[Path]:
    """Tracked files and new files not ignored (what the next commit would hold), that exist."""
    try:
        out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                             cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git work tree")
    paths = [ROOT / p for p in out.decode().split("\0") if p]
    here = Path(__file__).resolve()           # its own examples of dead links are deliberate
    return [p for p in paths if p.is_file() and p.suffix in TEXT_SUFFIXES and "baseline" not in p.parts
            and p.resolve() != here]


def _text(p: Path) -> str:
    try:
        return p.read_text("utf-8")
    except UnicodeDecodeError:
        return ""


@pytest.fixture(scope="module")
def files():
    return _files()


def test_the_files_are_listed(files):
    names = {p.relative_to(ROOT).as_posix() for p in files}
    assert {"README.md", "docs/theory.md", "docs/conf.py", "src/dualspin/cli.py"} <= names
    assert "tests/test_docs.py" not in names


def test_no_file_refers_to_material_outside_the_repository(files):
    bad = [f"{p.relative_to(ROOT)}:{i}: {s!r}" for p in files
           for i, line in enumerate(_text(p).splitlines(), 1) for s in OUTSIDE if s in line]
    assert bad == []


def _target(base: Path, link: str) -> Path | None:
    """The file a relative link points at (None for URLs and in-page anchors)."""
    if re.match(r"^[a-z][a-z0-9+.-]*:", link) or link.startswith(("#", "/")):
        return None
    return (base / link.split("#", 1)[0]).resolve()


def test_relative_links_and_included_files_exist(files):
    bad = []
    for p in files:
        if p.suffix not in (".md", ".rst"):
            continue
        text = _text(p)
        targets = [m.group(1) for m in MD_LINK.finditer(text)] if p.suffix == ".md" else []
        targets += [m.group(2) for m in DIRECTIVE.finditer(text)]
        for link in targets:
            t = _target(p.parent, link)
            if t is not None and not t.exists():
                bad.append(f"{p.relative_to(ROOT)}: {link}")
    assert bad == []


def test_repository_paths_mentioned_exist(files):
    """A path mentioned in text exists from the repository's root or from the file's folder."""
    bad = []
    for p in files:
        for m in MENTION.finditer(_text(p)):
            if not (ROOT / m.group(1)).exists() and not (p.parent / m.group(1)).exists():
                bad.append(f"{p.relative_to(ROOT)}: {m.group(1)}")
    assert bad == []


def test_the_link_checks_can_fail(tmp_path):
    """The patterns find what they are for (a dead link, a dead mention, an outside reference)."""
    text = "See [the theory](docs/nothere.md), docs/missing.md and ../" + "shared/x.\n"
    links = [m.group(1) for m in MD_LINK.finditer(text)]
    assert links == ["docs/nothere.md"] and not _target(ROOT, links[0]).exists()
    assert [m.group(1) for m in MENTION.finditer(text)] == ["docs/nothere.md", "docs/missing.md"]
    assert any(s in text for s in OUTSIDE)
    rst = ".. literalinclude:: ../src/dualspin/schemas/nothere.json\n```{literalinclude} examples/x.toml\n"
    assert [m.group(2) for m in DIRECTIVE.finditer(rst)] == ["../src/dualspin/schemas/nothere.json", "examples/x.toml"]


def test_sphinx_builds_without_warnings(tmp_path):
    for module in ("sphinx", "numpydoc", "myst_parser", "sphinxarg"):
        pytest.importorskip(module)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    r = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                        "-d", str(tmp_path / "doctrees"), str(ROOT / "docs"), str(tmp_path / "html")],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-5000:]
    for page in ("index", "tutorial", "theory", "reference", "sampled-data", "schemas", "cli", "examples",
                 "api/index", "api/generated/dualspin.analyze", "api/design"):
        assert (tmp_path / "html" / f"{page}.html").is_file(), page
    assert len(list((tmp_path / "html" / "_images").glob("*.png"))) >= 2     # the executed examples


def test_the_api_reference_lists_every_public_name():
    """Every name of ``dualspin._EXPORTS`` has an entry in docs/api/index.rst, and every study
    module its page."""
    import dualspin

    api = (ROOT / "docs" / "api" / "index.rst").read_text("utf-8")
    entries = set(re.findall(r"^   (\w+)$", api, re.MULTILINE))
    public = {n for names in dualspin._EXPORTS.values() for n in names}
    assert public - entries == set()
    for module in ("design", "sweep", "montecarlo", "simulate", "report"):
        assert (ROOT / "docs" / "api" / f"{module}.rst").read_text("utf-8").count(f"automodule:: dualspin.{module}") == 1

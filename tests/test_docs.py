"""The documentation refers only to what the repository holds (issue: a self-contained repository).

- every `path.py:name` (or `path.py:Class.method`) in docs/equations.md names a file of the repository
  that defines that top-level name (or that method of that class), read with ast (nothing imported);
- every repository path that docs/references.md gives as a place of use exists;
- no tracked file names the external design note or the seed's file, nor a path into the shared folder
  beside the checkout: a user of the repository never gets them (docs/design.md and docs/references.md
  replace them);
- every relative markdown link (and image) in docs/*.md and README.md points to an existing file.

Pure standard library: fast, no dolfinx.
"""

import ast
import re
import shutil
import subprocess
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EQUATIONS = ROOT / "docs" / "equations.md"
REFERENCES = ROOT / "docs" / "references.md"

# `path/to/file.py:name` or `path/to/file.py:Class.method`, inside backticks
CODE_REF = re.compile(r"`((?:[\w.-]+/)*[\w.-]+\.py):([A-Za-z_]\w*)(?:\.([A-Za-z_]\w*))?`")
# a repository file in backticks, e.g. `dem/contact.py`, `README.md`
PATH_REF = re.compile(r"`((?:[\w.-]+/)*[\w-]+\.(?:py|md|toml|csv|json|png))`")
# [text](target) and ![alt](target); the target ends at whitespace or ')'
MD_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")

# Built from parts so that this file does not itself contain the names it forbids.
FORBIDDEN = ("DESIGN" + ".md", "immersed-collapse" + "-supplement", "../" + "shared")


@cache
def _top_level(path: Path) -> tuple[set[str], dict[str, set[str]]]:
    """Top-level names of a module (defs, classes, assignments) and, per class, its members."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    members: dict[str, set[str]] = {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            names.add(node.name)
        elif isinstance(node, ast.ClassDef):
            names.add(node.name)
            inner: set[str] = set()
            for item in node.body:
                if isinstance(item, ast.FunctionDef | ast.AsyncFunctionDef):
                    inner.add(item.name)
                elif isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
                    inner.add(item.target.id)          # dataclass fields
            members[node.name] = inner
        elif isinstance(node, ast.Assign):
            names.update(t.id for t in node.targets if isinstance(t, ast.Name))
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return names, members


def _code_refs() -> list[tuple[str, str, str | None]]:
    found = CODE_REF.findall(EQUATIONS.read_text(encoding="utf-8"))
    return sorted({(path, name, member or None) for path, name, member in found}, key=str)


def test_equations_page_maps_the_seed():
    # The page must cover the supplement: (1.1)–(1.5), (2.1), (3.1)–(3.9) and Appendix A, each in a row
    # that names code (a page that lost its mappings would pass the name check below vacuously).
    text = EQUATIONS.read_text(encoding="utf-8")
    rows = [line for line in text.splitlines() if line.startswith("| (") or line.startswith("| App")]
    labels = {line.split("|")[1].strip() for line in rows if CODE_REF.search(line)}
    wanted = {f"(1.{k})" for k in range(1, 6)} | {"(2.1)"} | {f"(3.{k})" for k in (1, 2, 3, 4, 6, 7, 8, 9)}
    wanted |= {"(3.5a)", "(3.5b)", "App. A"}
    assert wanted <= labels, f"equations without a mapping: {sorted(wanted - labels)}"


@pytest.mark.parametrize("path,name,member", _code_refs(), ids=lambda x: x or "")
def test_equations_names_exist(path, name, member):
    file = ROOT / path
    assert file.is_file(), f"docs/equations.md names {path}, which is not in the repository"
    names, members = _top_level(file)
    assert name in names, f"{path} defines no top-level {name!r} (docs/equations.md)"
    if member is not None:
        assert name in members, f"{path}:{name} is not a class, so {name}.{member} cannot exist"
        assert member in members[name], f"{path}: class {name} has no {member!r} (docs/equations.md)"


def test_equations_has_many_mappings():
    # ~100 mappings today; a regex that silently stopped matching would leave the test above empty
    assert len(_code_refs()) >= 60


def test_reference_places_of_use_exist():
    paths = sorted(set(PATH_REF.findall(REFERENCES.read_text(encoding="utf-8"))))
    assert len(paths) >= 30
    missing = [p for p in paths if not (ROOT / p).is_file()]
    assert not missing, f"docs/references.md cites files that do not exist: {missing}"


def _tracked_files() -> list[Path]:
    git = shutil.which("git")
    if git is None:
        pytest.skip("git is not installed: cannot list the tracked files")
    proc = subprocess.run([git, "ls-files", "-z"], cwd=ROOT, capture_output=True, timeout=60)
    if proc.returncode != 0:
        pytest.skip(f"not a git checkout ({proc.stderr.decode(errors='replace').strip()})")
    return [ROOT / p for p in proc.stdout.decode().split("\0") if p]


def test_no_file_names_external_documents():
    hits = []
    for file in _tracked_files():
        if not file.is_file():            # deleted in the work tree, not yet committed
            continue
        data = file.read_bytes()
        for word in FORBIDDEN:
            if word.encode() in data:
                line = data[: data.index(word.encode())].count(b"\n") + 1
                hits.append(f"{file.relative_to(ROOT)}:{line}: {word}")
    assert not hits, "files name documents outside the repository:\n" + "\n".join(hits)


def _markdown_files() -> list[Path]:
    return sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]


def test_relative_markdown_links_resolve():
    broken, seen = [], 0
    for md in _markdown_files():
        text = md.read_text(encoding="utf-8")
        text = re.sub(r"```.*?```", "", text, flags=re.S)      # code blocks hold no links
        for target in MD_LINK.findall(text):
            if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
                continue                                       # URL, mailto:, in-page anchor
            seen += 1
            rel = target.split("#", 1)[0]
            if not (md.parent / rel).exists():
                broken.append(f"{md.relative_to(ROOT)}: {target}")
    assert seen > 0
    assert not broken, "broken relative links:\n" + "\n".join(broken)

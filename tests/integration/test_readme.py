"""The documentation is true: the README and docs' Python examples run as written (each in
a scratch folder), the README stays a front door (at most 10 KiB), and every relative
link in the README and the docs points at a file of the repository.

A ```python block whose first line is ``# slow`` is marked slow (``pytest -m "not slow"``
leaves it out); a block that is not meant to run as written is fenced otherwise
(```text, ```py-fragment).
"""
import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
#: every file whose ```python blocks are examples, README first
DOCUMENTS = [README, *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "fmu").glob("*/README.md"))]
README_LIMIT = 10240  # bytes: the README is a front door; the rest goes into docs/

_BLOCK = re.compile(r"^```python\n(.*?)^```", flags=re.S | re.M)


def _examples():
    """pytest params, one per ```python block: id ``docs/traces.md:example2``."""
    params = []
    for doc in DOCUMENTS:
        name = doc.relative_to(ROOT).as_posix()
        for i, code in enumerate(_BLOCK.findall(doc.read_text(encoding="utf-8"))):
            slow = code.split("\n", 1)[0].strip() == "# slow"
            params.append(pytest.param(doc, code, id=f"{name}:example{i + 1}",
                                       marks=[pytest.mark.slow] if slow else []))
    return params


EXAMPLES = _examples()


def test_the_readme_has_a_python_example():
    assert any(p.values[0] == README for p in EXAMPLES)


@pytest.mark.parametrize("doc, code", EXAMPLES)
def test_example_runs(doc, code, tmp_path):
    cwd = os.getcwd()
    os.chdir(tmp_path)  # the examples may write files, e.g. run.mcap
    try:
        exec(compile(code, str(doc), "exec"), {"__name__": "__main__"})
    finally:
        os.chdir(cwd)


def test_the_readme_is_at_most_10_kib():
    size = README.stat().st_size
    assert size <= README_LIMIT, (f"README.md is {size} bytes, over {README_LIMIT}: move "
                                  f"details into docs/ and link them")


#: [text](target) links, and backticked paths into the repository's folders (a path with a
#: wildcard, e.g. `cosim/files/examples/*.toml`, must match at least one file)
_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
_PATH = re.compile(r"`((?:docs|fmu|cosim|controllers|traces|tests|benchmarks)/[^`\s<>{}:]+)`")
_FENCE = re.compile(r"^```.*?^```", flags=re.S | re.M)


def _links(doc):
    """(target, resolved path) of every relative link and backticked repository path of
    ``doc``, outside code blocks."""
    text = _FENCE.sub("", doc.read_text(encoding="utf-8"))
    for target in _LINK.findall(text):
        if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL, or an anchor in the same page
        yield target, (doc.parent / target.split("#", 1)[0]).resolve()
    for target in _PATH.findall(text):
        path = target.rstrip(".,;:)")
        yield target, ROOT / path  # relative to the repository, as the docs write them


@pytest.mark.parametrize("doc", DOCUMENTS, ids=lambda d: d.relative_to(ROOT).as_posix())
def test_relative_links_point_at_files(doc):
    broken = [target for target, path in _links(doc)
              if not (any(ROOT.glob(path.relative_to(ROOT).as_posix())) if "*" in target
                      else path.exists())]
    assert not broken, f"{doc.relative_to(ROOT)}: links to missing files: {broken}"

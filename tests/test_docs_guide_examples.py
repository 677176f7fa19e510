"""Every example on the documentation's guide pages runs as written.

The Python examples of ``docs/index.rst`` and ``docs/user_guide/*.rst`` are
doctests (``>>>``), run here with their outputs checked; a command-line
transcript (``$ decpomdp ...`` in a text block) is run and its lines compared
with what the command prints, up to the ``...`` that ends a shortened one.
"""

import doctest
import re
import shlex
from pathlib import Path

import pytest

from decpomdp import cli

DOCS = Path(__file__).resolve().parent.parent / "docs"
PAGES = [DOCS / "index.rst"] + sorted((DOCS / "user_guide").glob("*.rst"))


@pytest.mark.slow
@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(DOCS)))
def test_python_examples_are_doctests_that_pass(page, monkeypatch, tmp_path):
    text = page.read_text()
    # Python shown on a guide page is a doctest, never a block that nothing runs.
    assert ".. code-block:: python" not in text, f"{page.name}: a Python block that is not a doctest (use pycon, >>>)"
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")
    pytest.importorskip("matplotlib")
    result = doctest.testfile(str(page), module_relative=False, optionflags=doctest.ELLIPSIS, verbose=False,
                              report=True, raise_on_error=False)
    assert result.failed == 0, f"{page.name}: {result.failed} of {result.attempted} examples failed (see above)"


def test_the_guide_has_examples_on_its_pages():
    counts = {str(p.relative_to(DOCS)): p.read_text().count(">>> ") for p in PAGES}
    pages = ("index.rst", "user_guide/models.rst", "user_guide/controllers.rst", "user_guide/experiments.rst")
    assert all(counts[name] >= 3 for name in pages), counts


TRANSCRIPT = re.compile(r"^\.\. code-block:: text\n\n((?:   .*\n|\n)+)", re.M)


def transcripts():
    for page in PAGES:
        for block in TRANSCRIPT.findall(page.read_text()):
            lines = [line[3:] for line in block.rstrip("\n").split("\n")]
            if lines and lines[0].startswith("$ decpomdp "):
                yield pytest.param(lines, id=f"{page.name}: {lines[0][2:40]}")


@pytest.mark.slow
@pytest.mark.parametrize("lines", list(transcripts()))
def test_command_line_transcripts_are_what_the_command_prints(lines, capsys):
    argv = shlex.split(lines[0][len("$ decpomdp "):])
    shown = lines[1:]
    if shown and shown[-1] == "...":
        shown = shown[:-1]
    code = cli.main(argv)
    out = capsys.readouterr().out.splitlines()
    assert code == 0
    assert out[:len(shown)] == shown

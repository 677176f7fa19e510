"""What the fuzz tests share: mutations of text files (hypothesis strategies), for the reader fuzz
(``test_fuzz_readers.py``) and the .dpomdp mutation tests (``test_models_dpomdp_mutation.py``),
and a fuzz run in a child process under an address-space limit (the reader and command fuzz)."""

import json
import os
import subprocess
import sys
from pathlib import Path

from hypothesis import strategies as st

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

#: The child's address-space limit and the memory limit its estimates use.
ADDRESS_SPACE = 4 * 2**30
MEMORY_LIMIT = "1G"

# Tokens that are meaningful somewhere in the grammar, or nearly so.
DPOMDP_POOL = ["*", ":", "#", '"', '"*"', "uniform", "identity", "reset", "include", "exclude", "start", "T:", "O:",
        "R:", "agents:", "states:", "0", "1", "2", "3", "7", "99", "-1", "0.5", "1.0", "+20", "1e309", "nan", "inf",
        "1_0", ".", "-", "e5", "1e-3", "reward", "cost", "x-y", "\t", "", "²", "٣", "unifrom", "\ufeff",
        "99999999999", "999999999999", "40000", "1e308", "-1e308", "1.0000000001", "-0.0000000001",
        "# decpomdp labels: [\"x\"]"]

#: Mutations of lines and tokens.
LINE_OPS = ["delete line", "duplicate line", "swap lines", "delete token", "duplicate token", "replace token",
            "insert token", "truncate line", "insert text line"]
#: Those and mutations of the whole file.
FILE_OPS = LINE_OPS + ["truncate file", "byte order mark"]


@st.composite
def text_mutants(draw, lines, pool, ops=FILE_OPS):
    """A text of ``lines`` with one to three of ``ops`` applied: lines deleted, duplicated, swapped,
    truncated or inserted, tokens deleted, duplicated, replaced or inserted (from ``pool`` or
    random text), and with :data:`FILE_OPS` the file truncated or given a byte order mark."""
    lines = list(lines)
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(ops))
        tokens = lines[i].split(" ")
        k = draw(st.integers(0, max(len(tokens) - 1, 0)))
        if op == "delete line" and len(lines) > 1:
            del lines[i]
        elif op == "duplicate line":
            lines.insert(i, lines[i])
        elif op == "swap lines":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "delete token":
            del tokens[k]
            lines[i] = " ".join(tokens)
        elif op == "duplicate token":
            tokens.insert(k, tokens[k])
            lines[i] = " ".join(tokens)
        elif op in ("replace token", "insert token"):
            new = draw(st.one_of(st.sampled_from(pool), st.text(max_size=6)))
            if op == "replace token":
                tokens[k] = new
            else:
                tokens.insert(k, new)
            lines[i] = " ".join(tokens)
        elif op == "truncate line":
            lines[i] = lines[i][: draw(st.integers(0, len(lines[i])))]
        elif op == "insert text line":
            lines.insert(i, draw(st.text(max_size=20)))
        elif op == "truncate file":
            lines = lines[: i + 1]
        elif op == "byte order mark":
            lines[0] = "\ufeff" + lines[0]
    return "\n".join(lines)


def run_child(module: str, cases: int, seed=None, timeout=600, env=None):
    """``module.run_all(cases, seed)`` (a test module beside this file) in a child process under
    :data:`ADDRESS_SPACE`, with ``DECPOMDP_MEMORY_LIMIT`` at :data:`MEMORY_LIMIT` and one BLAS
    thread: ``(exit status, the stats it printed or None, its stderr)``."""
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))

    env = {**os.environ, "DECPOMDP_MEMORY_LIMIT": MEMORY_LIMIT, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           **(env or {})}
    code = (f"import json, sys; sys.path.insert(0, {str(HERE)!r}); import {module} as f; "
            f"print(json.dumps(f.run_all({int(cases)}, {seed!r})))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout,
                          preexec_fn=limit, env=env)
    stats = json.loads(done.stdout.strip().splitlines()[-1]) if done.returncode == 0 else None
    return done.returncode, stats, done.stderr

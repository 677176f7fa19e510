"""Mutations of text files for the fuzz tests (hypothesis strategies), shared by the reader
fuzz (``test_fuzz_readers.py``) and the .dpomdp mutation tests (``test_models_dpomdp_mutation.py``)."""

from hypothesis import strategies as st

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

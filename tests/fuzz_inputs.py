"""The long runs of the fuzz tests: ``python tests/fuzz_inputs.py --kind all --cases 2000 --seed 1``.

``--kind readers`` (issue 14): mutated ``.dpomdp``, ``.ndpomdp`` and policy files are read by
the library and the command line (``tests/test_fuzz_readers.py`` has the mutations and the
checks; the suite runs 600 of them); it needs the benchmark files in ``../shared/problems``.

``--kind commands``: whole command lines with built-in specs of hostile sizes, hostile option
values, output paths that are empty, directories, FIFOs, stand-in devices, links or the input,
and inputs that are FIFOs (fed, endless, silent), directories, links or empty
(``tests/test_fuzz_commands.py``; the suite runs 150).

Both run in a child process under a 4 GiB address-space limit with
``DECPOMDP_MEMORY_LIMIT=1G``; each prints its cases and outcomes and fails at the first case
that gives a traceback, another exit status than 0 and 2, a changed input, a MemoryError or
too many seconds.
"""

import argparse
import runpy
import sys
import time
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def readers(cases: int, seed) -> int:
    return runpy.run_path(str(TESTS / "test_fuzz_readers.py"))["main"](
        ["--cases", str(cases)] + ([] if seed is None else ["--seed", str(seed)]))


def commands(cases: int, seed) -> int:
    fuzz = runpy.run_path(str(TESTS / "test_fuzz_commands.py"))
    start = time.perf_counter()
    status, stats, err = fuzz["run_child"](cases, seed, timeout=24 * 3600)
    if status != 0:
        print(err[-8000:], file=sys.stderr)
        print(f"FAILED (status {status}) after {time.perf_counter() - start:.0f} s", file=sys.stderr)
        return 1
    by_command = ", ".join(f"{k} {v}" for k, v in sorted(stats.items()) if not k.startswith("exit"))
    print(f"commands {stats['exit 0'] + stats['exit 2']:6d} cases ({by_command}): {stats['exit 0']:6d} exit 0, "
          f"{stats['exit 2']:6d} exit 2 with an error line; no input changed, every output a regular file")
    print(f"all {stats['exit 0'] + stats['exit 2']} command cases passed in {time.perf_counter() - start:.0f} s "
          f"(address space {fuzz['ADDRESS_SPACE'] // 2**30} GiB, DECPOMDP_MEMORY_LIMIT={fuzz['MEMORY_LIMIT']})")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="the long runs of the fuzz tests")
    parser.add_argument("--kind", choices=["readers", "commands", "all"], default="readers",
                        help="which fuzz test (default readers, the mutated files)")
    parser.add_argument("--cases", type=int, default=10000, help="cases of each kind (default 10000)")
    parser.add_argument("--seed", type=int, default=None, help="hypothesis seed (default: derandomized)")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(TESTS))
    status = 0
    if args.kind in ("readers", "all"):
        status |= readers(args.cases, args.seed)
    if args.kind in ("commands", "all"):
        status |= commands(args.cases, args.seed)
    return status


if __name__ == "__main__":
    sys.exit(main())

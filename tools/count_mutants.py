"""Count the mutants a `mutmut run` would test, per module, without running a test.

Generates them the way mutmut 3.8.1 does (into mutants/, git-ignored) and reads the
per-file lists it writes there.  Run from the repository root:

    python tools/count_mutants.py        # per module; -v: per function too

mutmut regenerates only the files whose source changed: after a change to
[tool.mutmut] (do_not_mutate_patterns, ...) remove mutants/ first.
"""
import contextlib
import io
import json
import sys
from collections import Counter
from pathlib import Path

import mutmut.__main__  # noqa: F401  (sets the multiprocessing start method mutmut expects)
from mutmut.__main__ import create_mutants
from mutmut.utils.file_utils import copy_also_copy_files, copy_src_dir, setup_source_paths


def main(verbose: bool) -> int:
    with contextlib.redirect_stdout(io.StringIO()):      # mutmut names every file it copies
        copy_src_dir()
        copy_also_copy_files()
        setup_source_paths()
        create_mutants(1)
    total = 0
    for meta in sorted(Path("mutants/src").rglob("*.py.meta")):
        names = json.loads(meta.read_text())["exit_code_by_key"]
        total += len(names)
        print(f"{len(names):5d}  {meta.relative_to('mutants')}"[:-5])
        if verbose:
            for function, n in Counter(k.split("__mutmut_")[0] for k in names).most_common():
                print(f"       {n:5d}  {function}")
    print(f"{total:5d}  in all")
    return 0


if __name__ == "__main__":
    raise SystemExit(main("-v" in sys.argv))

"""Run some tests against every mutant whose name matches a pattern: what
``MUTANT_UNDER_TEST=<name> python -m pytest ...`` does for each, forked from one process
that has imported everything once (a mutant then costs its tests, not Python's start).
Needs the mutants of a `mutmut run` or of tools/count_mutants.py.  From the repository root:

    python tools/mutants_against.py 'l2g.data.prepare.x_data_summary*' -- tests/test_prepare.py -k data_summary

Prints each mutant's verdict (killed: a test failed) and the survivors' numbers.  The
tests are those of mutants/tests/ (mutmut copies tests/ there when it runs).
"""
import fnmatch
import json
import os
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    split = argv.index("--")
    patterns, pytest_args = argv[:split], ["-x", "-q", "-p", "no:cacheprovider", "--tb=no", *argv[split + 1:]]
    os.chdir("mutants")
    sys.path.insert(0, str(Path("src").resolve()))
    import pytest
    names = [name for meta in sorted(Path("src").rglob("*.py.meta"))
             for name in json.loads(meta.read_text())["exit_code_by_key"]
             if any(fnmatch.fnmatch(name, p) for p in patterns)]
    pytest.main(["--collect-only", "-qq", "-p", "no:cacheprovider", *argv[split + 1:]])   # import once

    def failed(mutant: str) -> bool:
        pid = os.fork()
        if pid == 0:
            os.environ["MUTANT_UNDER_TEST"] = mutant
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            os._exit(int(pytest.main(pytest_args)))
        return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) != 0

    if failed(""):
        print("the tests fail without a mutant")
        return 1
    survivors = []
    for name in names:
        killed = failed(name)
        print("killed  " if killed else "SURVIVED", name, flush=True)
        survivors += [] if killed else [name.rsplit("_", 1)[1]]
    print(f"{len(names) - len(survivors)} of {len(names)} killed; survivors: {' '.join(survivors)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

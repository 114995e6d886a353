"""What the fast tier compiles: each DEM kernel variant's compile seconds and the test that
compiled it, from an empty-cache run with a compile listener in every process.

    .venv/bin/python benchmarks/suite_compiles.py run OUT    # empty caches in OUT, then pytest
    .venv/bin/python benchmarks/suite_compiles.py report OUT

``run`` makes empty kernel and numba caches under OUT, compiles ``make install``'s scenes
(``granflow compile``, as a fresh clone has them), then runs the fast tier as ``make test``
does, with ``benchmarks/compile_log`` on ``PYTHONPATH``: its ``sitecustomize`` logs every
top-level numba compile of every process (it imports numba at start-up, so the start-up tests
fail under it: ten of them). ``report`` sums the logs by kernel variant
(``KernelFlags.key()``, docs/performance.md "The test suite's compiles") or module.
"""

from __future__ import annotations

import collections
import json
import os
import re
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
INSTALL_SCENES = ("granflow/presets/mn01_paper.toml", "examples/mn01.toml")


def run(out: Path) -> int:
    logs = out / "log"
    for sub in ("k", "n", "log"):
        (out / sub).mkdir(parents=True, exist_ok=False)
    env = {**os.environ, "GRANFLOW_KERNEL_CACHE": str(out / "k"), "NUMBA_CACHE_DIR": str(out / "n")}
    bin_dir = Path(sys.executable).parent
    subprocess.run([bin_dir / "granflow", "-q", "compile", *INSTALL_SCENES], env=env, check=True,
                   cwd=ROOT)  # fmt: skip
    env.update(COMPILE_LOG_DIR=str(logs), PYTHONPATH=str(HERE / "compile_log"))
    pytest = [sys.executable, "-m", "pytest", "-n", "auto", "--dist", "loadgroup",
              "--no-loadscope-reorder", "-q", "--durations=80"]  # fmt: skip
    return subprocess.run(pytest, env=env, cwd=ROOT).returncode


def report(out: Path) -> None:
    seconds: dict[str, float] = collections.defaultdict(float)
    tests: dict[str, set[str]] = collections.defaultdict(set)
    processes = 0
    for path in sorted((out / "log").glob("*.json")):
        processes += 1
        for name, dt, test in json.loads(path.read_text()):
            match = re.search(r"_kernel_([0-9]+)_", name)
            key = match.group(1) if match else name.rsplit(".", 1)[0]
            seconds[key] += dt
            tests[key].add(test.split(" ")[0])
    print(f"{processes} processes compiled, {sum(seconds.values()):.0f} s in all")
    for key, total in sorted(seconds.items(), key=lambda kv: -kv[1]):
        print(f"{total:7.1f} s  {key:24s}  {sorted(tests[key])[0][:90]}")


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or args[0] not in ("run", "report"):
        print(__doc__, file=sys.stderr)
        return 2
    out = Path(args[1])
    if args[0] == "run":
        return run(out)
    report(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

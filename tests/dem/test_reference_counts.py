"""The time loop's reference counting: what numba's atomic counts cost per step.

numba counts a reference (an atomic add, then a subtract) for each array a kernel takes out of
a tuple or is handed, unless its pruning pass removes the pair; docs/dem.md ("The kernel's
parts") has the rules the kernel follows so that it does. At N = 10^3 a step is ~13 us and a
count ~7 ns, so the 98 counts a step of the first split kernel cost it 3-4 % against the
hand-inlined loop (44 a step). This test counts them as numba's own debug output prints them
(``NUMBA_DEBUG_NRT``, one line per operation) in a fresh process with empty caches, so the
kernels are compiled with the printing in: the steps of a 101-step call less those of a
1-step call, per step. Not a timing: the count is a property of the generated code. A
count above zero means an array's reference is counted on every step again.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.slow  # two compiles of the whole kernel from empty caches

SCRIPT = textwrap.dedent(
    """
    import sys
    from granflow_dem.config import SceneConfig
    from granflow_dem.simulation import Simulation

    contact = {"damping_convention": sys.argv[1]}
    if sys.argv[1] == "lammps":  # as benchmarks/dem_vs_lammps.py sets it for LAMMPS
        contact["onset_quadrature"] = False
    scene = {"domain": {"length": 100.0}, "particles": {"count": 100}, "contact": contact}
    sim = Simulation(SceneConfig.model_validate(scene), seed=1)
    sim.advance(2000)  # flowing, with contacts, past the first list builds
    for n in (1, 101):
        print("=== call", n, flush=True)
        sim.advance(n)
    print("=== end", flush=True)
    """
)


def counts_per_step(convention: str, tmp_path) -> float:
    cache = tmp_path / convention
    env = {
        **os.environ,
        "NUMBA_DEBUG_NRT": "1",
        "NUMBA_CACHE_DIR": str(cache / "numba"),
        "GRANFLOW_KERNEL_CACHE": str(cache / "kernels"),
    }
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, convention],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
        check=True,
    ).stdout
    ops = {}
    current = None
    for line in out.splitlines():
        if line.startswith("=== call"):
            current = int(line.split()[2])
            ops[current] = 0
        elif line.startswith("=== end"):
            current = None
        elif current is not None and ("NRT_Incref" in line or "NRT_Decref" in line):
            ops[current] += 1
    return (ops[101] - ops[1]) / 100


@pytest.mark.parametrize("convention", ["per_pair", "lammps"])
def test_a_serial_step_counts_no_references(convention, tmp_path):
    # none since run_steps' two loops (twenty-fifth session, 2026-12-18): 20 a step before
    # them, all of them the neighbour list's and the clock's readings', which the loop
    # reassigned at a list build (docs/performance.md, "Gravity by parity, and the loop's two
    # loops"); the hand-inlined loop before the kernel's split: 44
    assert counts_per_step(convention, tmp_path) == 0

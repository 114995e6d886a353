"""The ``granflow`` console script (and ``python -m granflow``).

SIGINT and SIGTERM are taken as a flag from the first moment, before the command line's
imports (granflow.signals): a signal while the process starts must not become a traceback.
The run commands (simulate, reproduce, sweep) keep the flag for their whole work and end
with one line and status 130 / 143; the other commands get Python's own handling back
(granflow.cli) and a signal that came while starting is delivered then. A signal that comes
after a run command has finished, before the exit status is decided, still gives its status
(and one line); once the status is decided, while the interpreter tears down, signals are
ignored and the status stands.
"""

from __future__ import annotations

import gc
import sys


def main() -> None:
    import signal

    from granflow.signals import EXIT_STATUS, StopFlag, hold_signals

    startup = StopFlag()
    previous = hold_signals(startup)
    from granflow.cli import main as cli

    try:
        cli(obj={"startup_signals": (startup, previous)})
        code = 0
    except SystemExit as exc:
        code = exc.code
    if code in (0, None) and startup:  # the command had ended when the signal came
        sys.stderr.write(f"interrupted by {startup.name} as granflow ended\n")
        code = startup.exit_status
    # the status is decided: a signal while the interpreter shuts down (Python would give it
    # its default action again) changes nothing
    for sig in EXIT_STATUS:
        signal.signal(sig, signal.SIG_IGN)
    # the process ends: its garbage collections while the interpreter tears its modules down
    # need not look at the objects it holds (numba's alone are ~10^5; that took 0.3-0.5 s of
    # a run's end, docs/performance.md "Start-up"). atexit handlers still run, and objects
    # freed by reference counting are freed as before.
    gc.freeze()
    raise SystemExit(code)

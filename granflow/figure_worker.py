"""The worker of :mod:`granflow.background_figures`: ``python -m granflow.figure_worker``.

It reads figures to write from its standard input and answers each on its standard output
(frames of pickles), until its input ends. Ctrl-C is not its to handle (the run that started
it decides when to stop), and whatever a library prints goes to its standard error, never into
the answers.
"""

from __future__ import annotations

import os
import pickle
import signal
import sys
from pathlib import Path


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    requests = os.fdopen(os.dup(0), "rb")
    answers = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # a print goes to standard error, not into the answers
    import matplotlib.backends.backend_agg  # noqa: F401 (most of the start: before a figure)
    import matplotlib.backends.backend_pdf  # noqa: F401

    from granflow.background_figures import read_frame, send_frame

    while (frame := read_frame(requests)) is not None:
        write, blob, stem, dpi = pickle.loads(frame)
        try:
            write(pickle.loads(blob), Path(stem), dpi)
            error = None
        except Exception as exc:  # noqa: BLE001 (the process that asked raises it)
            error = exc
        send_frame(answers, _pickled(error))
    return 0


def _pickled(error: BaseException | None) -> bytes:
    try:
        return pickle.dumps(error)
    except Exception:  # noqa: BLE001 (an error that does not pickle: its type and message)
        return pickle.dumps(RuntimeError(f"{type(error).__name__}: {error}"))


if __name__ == "__main__":
    sys.exit(main())

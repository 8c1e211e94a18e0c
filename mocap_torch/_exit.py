"""Leaving a finished command without the interpreter's teardown.

After a ``mocap-track`` run, Python's finalisation (the modules' objects freed one by one: torch,
dynamo's and inductor's caches, the loaded kernels) took 1.6-2.0 s on our 2-core machines, after
the results were written and every ``atexit`` handler had run in 0.02 s: time a user waits for
nothing at the end of every command, and of every job of a sweep run as a process. A command that
returned normally leaves through :func:`exit_now` instead: the threads joined and the
``atexit`` handlers run as the interpreter does (logging's flush among them), then the
standard streams flushed, then ``os._exit``. A command that raises
(``sys.exit(2)`` for bad input, an error) leaves the usual way.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading

__all__ = ["exit_now"]


def exit_now(code: int = 0) -> None:
    """Run the ``atexit`` handlers, flush stdout and stderr, and end the process with ``code``, skipping finalisation.

    ``MOCAP_TORCH_FAST_EXIT=0`` keeps the usual exit (for a debugger or a profiler that reports at
    finalisation); so does a Python without ``atexit._run_exitfuncs`` or ``threading._shutdown``.
    """
    run = getattr(atexit, "_run_exitfuncs", None)
    join = getattr(threading, "_shutdown", None)
    if os.environ.get("MOCAP_TORCH_FAST_EXIT", "1") == "0" or run is None or join is None:
        sys.exit(code)
    # the interpreter's own order: the threads joined first (and the hooks of threading._register_atexit run,
    # which concurrent.futures' and loky's executors need before their atexit handlers), then atexit's handlers
    join()
    run()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):  # closed or replaced streams: nothing left to write
            pass
    os._exit(code)

"""mocap_torch._exit.exit_now: a finished command's atexit handlers and output survive the fast exit."""

import os
import subprocess
import sys

import pytest

CODE = """
import atexit, sys
from mocap_torch._exit import exit_now
atexit.register(lambda: open(sys.argv[1], "w").write("handler ran"))
print("buffered line", end="")  # no newline: still in stdout's buffer when the process ends
exit_now(int(sys.argv[2]))
print("never reached")
"""


@pytest.mark.parametrize("fast", ["1", "0"])
@pytest.mark.parametrize("code", [0, 3])
def test_exit_now_runs_the_handlers_flushes_and_keeps_the_code(tmp_path, fast, code):
    marker = tmp_path / "marker"
    r = subprocess.run(
        [sys.executable, "-c", CODE, str(marker), str(code)], capture_output=True, text=True, timeout=120,
        env={**os.environ, "MOCAP_TORCH_FAST_EXIT": fast},
    )  # fmt: skip
    assert r.returncode == code, r.stderr[-2000:]
    assert r.stdout == "buffered line"
    assert marker.read_text() == "handler ran"

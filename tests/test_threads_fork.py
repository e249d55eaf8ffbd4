"""A forked worker takes the thread limit its parent exported for it (review finding of 2026-12-16)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

_SCRIPT = """
import os
from bayespelvis._threads import blas_threads, kernel_threads
with blas_threads(children=True):
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.write(w, str(kernel_threads()).encode())
        os._exit(0)
    os.close(w)
    print(kernel_threads(), os.read(r, 16).decode())
    os.waitpid(pid, 0)
"""


@pytest.mark.skipif(not hasattr(os, "fork"), reason="fork only")
def test_a_forked_child_takes_the_exported_limit_as_its_own():
    """In a fresh process (no threads yet, so the fork is safe): the parent keeps its cores, the child takes 1."""
    env = {k: v for k, v in os.environ.items() if not k.endswith("NUM_THREADS") and k != "BAYESPELVIS_KERNEL_THREADS"}
    out = subprocess.run([sys.executable, "-c", _SCRIPT], env=env, capture_output=True, text=True, check=True)
    parent, child = out.stdout.split()
    assert child == "1" and int(parent) >= 1

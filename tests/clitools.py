"""The ``animsynth`` command as the tests run it: a separate process, its output kept."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent
# A watchdog for a command that hangs, not a time limit: a busy machine only makes the
# tests slower.
WATCHDOG_S = 900


def animsynth(*args: str, cwd: Path, toy_nodes: bool = False) -> subprocess.CompletedProcess:
    """Run ``animsynth ARGS`` in ``cwd``; with ``toy_nodes`` the tests' toy node types
    (tests/toynodes.py) are loaded as a plugin."""
    env = dict(os.environ)
    if toy_nodes:
        env.update(ANIMSYNTH_PLUGINS="toynodes",
                   PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "animsynth.runtime.cli", *args], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=WATCHDOG_S)

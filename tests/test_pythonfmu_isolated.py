"""The tests that load pythonfmu FMUs into their process, run in a pytest process of their own.

A pythonfmu FMU embeds an interpreter that, loaded into a running Python, leaves objects the
cyclic collector can crash on later (seen: a segmentation fault in ``gc.collect()`` of a later
test). So ``make test`` deselects the ``pythonfmu_inprocess`` modules and runs them here, in a
child that ends with ``os._exit`` (no interpreter teardown after the last test): their result is
this test's, and nothing they leave reaches the rest of the suite. One child per module: two
of them in one process crash it the same way.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODULES = ["tests/hil/substructures/test_fmu.py", "tests/hil/substructures/test_brake_fmu.py",
           "tests/hil/offline/test_blackbox.py"]
#: the child: pytest with a plugin that leaves by ``os._exit`` once the summary is written
#: (pytest's own clean-up after it is where the collector met those objects)
CHILD = """
import os, sys, pytest
class Leave:
    status = 1
    def pytest_sessionfinish(self, session, exitstatus):
        Leave.status = int(exitstatus)
    @pytest.hookimpl(trylast=True)
    def pytest_unconfigure(self, config):
        sys.stdout.flush(); sys.stderr.flush(); os._exit(Leave.status)
pytest.main(sys.argv[1:], plugins=[Leave()])
os._exit(Leave.status)
"""


@pytest.mark.timeout(900)
@pytest.mark.parametrize("module", MODULES)
def test_the_pythonfmu_modules_pass_in_their_own_process(module: str) -> None:
    if os.environ.get("HIL_PYTHONFMU_CHILD"):
        pytest.skip("already the child")
    env = {**os.environ, "HIL_PYTHONFMU_CHILD": "1", "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-c", CHILD, "-q", "-p", "no:cacheprovider", "-m",
                           "pythonfmu_inprocess and not slow and not realtime", module],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=880,
                          check=False)
    tail = (proc.stdout + proc.stderr)[-3000:]
    passed = " passed" in proc.stdout and not any(
        word in proc.stdout for word in (" failed", " error"))
    if proc.returncode == -signal.SIGSEGV and passed:
        pytest.xfail("known defect (docs/fmi.md): every test passed, then the process died of "
                     "SIGSEGV (a pythonfmu FMU loaded in-process)")
    assert proc.returncode == 0, tail
    assert passed, tail

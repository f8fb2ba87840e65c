"""The autouse guards of tests/conftest.py see what they promise to see."""

from __future__ import annotations

import threading
import time

from hil.link.threads import BackgroundLoop
from tests.conftest import _ours


def test_leak_guard_sees_the_project_s_daemon_threads() -> None:
    loop = BackgroundLoop("guard-probe", lambda: None, 0.01)
    assert loop._thread.daemon  # the project's threads are daemons: the guard must not skip them
    try:
        assert _ours(loop._thread)
    finally:
        loop.close()


def test_leak_guard_leaves_library_threads_alone() -> None:
    thread = threading.Thread(target=time.sleep, args=(0,), daemon=True)
    assert not _ours(thread)

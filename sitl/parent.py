"""Stop the SITL when the process that started it is gone (a campaign worker killed mid-flight must not leave
its vehicle running): a daemon thread watches the parent's pid."""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable

log = logging.getLogger(__name__)


def exit_with_parent(stop: Callable[[], None], poll_s: float = 0.5) -> threading.Thread:
    """Call ``stop()`` once the parent process has exited (this process is re-parented); returns the thread."""
    parent = os.getppid()
    done = threading.Event()

    def watch() -> None:
        while not done.wait(poll_s):
            if os.getppid() != parent:
                log.warning("parent process %d is gone: stopping", parent)
                stop()
                return

    t = threading.Thread(target=watch, name="parent-watch", daemon=True)
    t.start()
    return t

"""Stop the SITL when the process that started it is gone (a campaign worker killed mid-flight must not leave
its vehicle running): a daemon thread watches the parent's pid."""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable

log = logging.getLogger(__name__)


def _gone(parent: int) -> bool:
    if os.getppid() != parent:  # re-parented: the parent has exited
        return True
    try:
        os.kill(parent, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, someone else's (a pid reused): not ours any more
        return True
    return False


def exit_with_parent(stop: Callable[[], None], poll_s: float = 0.5, grace_s: float = 5.0) -> threading.Thread | None:
    """Call ``stop()`` once the parent process has exited; if this process is still there ``grace_s`` later,
    leave at once (no one is left to read what it would write). Returns the watching thread (None under init)."""
    parent = os.getppid()
    if parent <= 1:
        return None  # started by init (PID 1, as in a container): no parent to outlive
    done = threading.Event()

    def watch() -> None:
        while not done.wait(poll_s):
            if _gone(parent):
                log.warning("parent process %d is gone: stopping", parent)
                stop()
                time.sleep(grace_s)
                os._exit(3)

    t = threading.Thread(target=watch, name="parent-watch", daemon=True)
    t.start()
    return t

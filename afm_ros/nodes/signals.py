"""Signal handling for nodes that stop at a point of their own choosing (light: no ROS)."""
from __future__ import annotations

import signal
from typing import Any


def stop_on_signals(stop: list[int] | None = None) -> list[int]:
    """
    Install SIGINT and SIGTERM handlers that only record the signal; return their list.

    For nodes that must finish what they are doing (a chunk being written, a message
    being played, a control period) and stop at a point of their choosing: loop
    ``while not stop``. The handlers append to ``stop`` when given (else a new list).
    """
    stop = [] if stop is None else stop

    def request_stop(signum: int, _frame: Any) -> None:
        stop.append(signum)

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    return stop

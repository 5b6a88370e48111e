"""What every domain's controller SDK (``<domain>/client.py``) does alike: bounded waits on the
runner's mode service, so that a controller never waits for ever for a runner that died."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from .bus import BusError

log = logging.getLogger("fmrc.controller")


def wait_ready(ready: Callable[[], bool], give_up_after: float) -> bool:
    """Ask ``ready()`` (the mode service's READY) until it says true; False once it has raised
    BusError (no answer) for ``give_up_after`` seconds in a row: the runner is gone."""
    silent_since = time.monotonic()
    while True:
        try:
            if ready():
                return True
            silent_since = time.monotonic()  # it answers, just not ready yet
        except BusError as exc:
            if time.monotonic() - silent_since > give_up_after:
                log.info("runner gone (%s); stopping", exc)
                return False
        time.sleep(0.02)


def wait_trial_over(over: threading.Event, ping: Callable[[], object], give_up_after: float) -> bool:
    """Wait for ``over`` (the trial's end); False if ``ping()`` (READY during a trial: side-effect
    free, the runner answers false and records nothing) raised BusError for ``give_up_after``
    seconds in a row first: the runner died mid-trial."""
    silent_since = time.monotonic()
    while not over.wait(0.5):
        try:
            ping()
            silent_since = time.monotonic()
        except BusError as exc:
            if time.monotonic() - silent_since > give_up_after:
                log.info("runner gone mid-trial (%s); stopping", exc)
                return False
    return True

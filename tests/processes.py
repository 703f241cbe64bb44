"""Helpers for tests that start real processes."""

import os
import time


def group_ends(pgid: int, within: float) -> bool:
    """Whether every process of group ``pgid`` is gone within ``within`` seconds (a pool's
    resource tracker, for one, leaves a moment after the main process)."""
    deadline = time.time() + within
    while time.time() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.2)
    return False

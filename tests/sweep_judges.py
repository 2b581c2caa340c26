"""Judges for tests/test_sweep.py, imported by file path in the sweep's child processes."""

import os
import time


def final(result, variable="c.y", abort=False, exit_abort=False, sleep=0.0):
    """The last recorded value of ``variable``; or abort the process before the result (``abort``), or
    after it has been printed (``exit_abort``: the child leaves with ``os._exit``, made an abort here, as
    pythonfmu's exit-time crash would), or take ``sleep`` seconds first."""
    if abort:
        os.abort()
    if exit_abort:
        os._exit = lambda code: os.abort()
    time.sleep(sleep)
    t, y = result[variable]
    return {"t": float(t[-1]), "y": float(y[-1]), "rows": int(t.size)}

"""arm_sim's timing probe: publish and command-receipt times (monotonic ns), kept only when
``TVSL_TIMING_FILE`` names an .npz to write at exit (the benchmark's latency figure)."""
from __future__ import annotations

import os
import time
from array import array

TIMING_ENV = 'TVSL_TIMING_FILE'


class Timing:
    """Publish and receipt times (monotonic ns) kept only when TVSL_TIMING_FILE is set."""

    def __init__(self):
        self.path = os.environ.get(TIMING_ENV) or None
        self.published_ns = array('q')
        self.received_ns = array('q')
        if self.path is None:
            self.published = self.received = _nothing

    def published(self) -> None:
        self.published_ns.append(time.monotonic_ns())

    def received(self) -> None:
        self.received_ns.append(time.monotonic_ns())

    def save(self, **extra) -> None:
        if self.path is None:
            return
        import numpy as np
        np.savez(self.path, published_ns=np.frombuffer(self.published_ns, dtype=np.int64),
                 received_ns=np.frombuffer(self.received_ns, dtype=np.int64), **extra)


def _nothing() -> None:
    pass


__all__ = ['TIMING_ENV', 'Timing']

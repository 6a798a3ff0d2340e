"""Output into a pipe whose reader went away (``itae_report BAG | head``): quiet, as CLI tools are.

Python raises BrokenPipeError at the first write after the reader closed its end (or at the
interpreter's last flush: "Exception ignored ... BrokenPipeError", exit 120) and prints a
traceback. :func:`say` drops the rest of the output instead, and the work goes on: a
``--json FILE`` or ``--plot DIR`` asked for is still written.
"""
from __future__ import annotations

import os
import sys


def say(text: str, stream=None) -> None:
    """``print(text)`` to `stream` (default stdout), flushed; once the reader has gone the
    stream is pointed at /dev/null, so this and every later write are dropped quietly."""
    stream = sys.stdout if stream is None else stream
    try:
        print(text, file=stream)
        stream.flush()
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, stream.fileno())  # the buffered rest now flushes into /dev/null
        finally:
            os.close(devnull)

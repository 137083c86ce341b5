"""Cyclic garbage collection paused for one long pass over many messages.

A run or a replay allocates hundreds of thousands of short-lived message objects, all freed
by reference counting; they still trigger collections, and each full one scans every
long-lived object of the process (the imported stack alone is hundreds of thousands). A whole
indoor run leaves about 500 objects in cycles, so nothing piles up while the collector rests.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """No cyclic collection inside the block; the previous state is restored after it."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()

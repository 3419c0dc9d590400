"""Results kept per argument objects, compared by identity.

The host work of a call of :func:`gojax.solve` that depends only on the model and the settings it
is given (their partition into arrays and structure, the programs' labels and keys) took about
0.6 ms of a 12 ms solve of a 134-frame trial (IST, PPS), redone on every call with the same model
and settings. Models and settings are immutable (:class:`equinox.Module`), so a result computed
for one model object holds for as long as that object lives: :class:`IdentityMemo` keeps the
results of the last few argument tuples, holding the arguments so that their ids stay theirs.
Written here because :func:`functools.lru_cache` compares arguments by equality and hash, which
for a model walks its whole pytree (the cost to save).
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Callable

__all__ = ["IdentityMemo"]


class IdentityMemo:
    """``fn(*args)``, computed once per tuple of argument objects (``is``, not ``==``) among the
    last ``size`` tuples it was called with; the arguments are held by the memo meanwhile."""

    def __init__(self, fn: Callable, size: int = 32):
        self._fn = fn
        self._size = size
        self._entries: collections.OrderedDict = collections.OrderedDict()
        self._lock = threading.Lock()
        self.__wrapped__ = fn
        self.__doc__ = fn.__doc__

    def __call__(self, *args):
        key = tuple(map(id, args))
        with self._lock:
            hit = self._entries.get(key)
            if hit is not None:
                self._entries.move_to_end(key)
                return hit[1]
        value = self._fn(*args)
        with self._lock:
            self._entries[key] = (args, value)  # the arguments held: no other object takes their ids
            while len(self._entries) > self._size:
                self._entries.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()

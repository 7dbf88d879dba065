"""Host copies of device arrays: on CUDA each read-back is one replay of a graph into pinned memory, which a
read lends out while it can (:data:`~silkflame_warp.core.memory.LENT_BUFFERS`,
:data:`~silkflame_warp.core.memory.LEND_BYTES`)."""

from __future__ import annotations

import sys
from collections.abc import Callable

import numpy as np
import warp as wp

from ..core import memory

__all__ = ["ReadBack", "host_copy"]


def host_copy(array: wp.array) -> np.ndarray:
    """A NumPy copy of ``array`` (on the CPU device, ``numpy()`` is a view of live memory)."""
    host = array.numpy()
    return host.copy() if array.device.is_cpu else host


class _Lease:
    """The owner of a lent buffer's arrays: every array :meth:`ReadBack.read` lends holds it (NumPy's base), and
    every view or buffer of one holds that array, so that its reference count says whether the buffer is free. It
    holds the buffer's memory, which outlives the read-back while an array of it lives."""

    __slots__ = ("__array_interface__", "_view")

    def __init__(self, view: np.ndarray) -> None:
        self.__array_interface__, self._view = view.__array_interface__, view


class ReadBack:
    """One read-back on CUDA, captured once for each pinned host buffer it writes and replayed at every read: a
    copy of a device array, or what a fill function's kernels write straight into the pinned memory
    (:func:`~silkflame_warp.core.memory.host_visible`: no copy).

    Args:
        array: The CUDA array read back.
        fill: ``fill(out)`` writes into ``out``, an array of ``array``'s shape and type, what is read; None:
            ``array`` itself is read.
    """

    def __init__(self, array: wp.array, fill: Callable[[wp.array], None] | None = None) -> None:
        self._array, self._fill = array, fill
        self._own = self._capture()  # (graph, host view): read into, then copied, when none can be lent
        self._lent: list[tuple[wp.Graph, np.ndarray, _Lease]] = []
        self._lendable = memory.lendable(array.capacity)  # buffers it may still lend
        self._unheld = 0  # a lease's reference count while no array holds it (:meth:`_holders`)

    def _holders(self, i: int) -> int:
        """The reference count of lent buffer ``i``'s lease, counted the same way every time."""
        return sys.getrefcount(self._lent[i][2])

    def _capture(self) -> tuple[wp.Graph, np.ndarray]:
        """A pinned buffer of the read's shape, and the graph that writes the read into it."""
        out, host = memory.host_visible(self._array.shape, self._array.dtype, self._array.device)
        with wp.ScopedCapture(device=self._array.device) as capture:
            if self._fill is None:
                wp.copy(host, self._array)
            else:
                self._fill(out)
        return capture.graph, host.numpy()  # the view keeps the pinned memory the graph writes

    def read(self) -> np.ndarray:
        """Replay a graph, wait for the device, and return what it wrote: a lent buffer where one is free (no
        array of an earlier read holds it) or can be made, else a copy."""
        free = [i for i in range(len(self._lent)) if self._holders(i) == self._unheld]
        lent = self._lent[free[0]] if free else None
        if lent is None and self._lendable:
            self._lendable -= 1
            graph, view = self._capture()
            self._lent.append((graph, view, _Lease(view)))
            self._unheld = self._holders(-1)  # before any array holds it
            lent = self._lent[-1]
        graph, view = lent[:2] if lent is not None else self._own
        wp.capture_launch(graph)
        wp.synchronize_device(graph.device)
        return view.copy() if lent is None else np.asarray(lent[2])

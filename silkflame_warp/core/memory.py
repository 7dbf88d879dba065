"""Memory a scene needs, checked before anything is allocated.

Too large a scene is refused with a :class:`~silkflame_warp.ParamError` that says how much memory
it needs and how much is free, instead of failing part-way with a raw allocation error.
"""

from __future__ import annotations

import os

import warp as wp

from .params import ParamError

__all__ = ["LEND_BYTES", "LENT_BUFFERS", "available_bytes", "check_host_memory", "check_memory", "host_visible",
           "lendable", "simulator_bytes"]

DEVICE_BYTES_PER_POINT = 24
"""State per point on the device: position and velocity (2 x 12 bytes); a variant that uses a force
array adds :data:`FORCE_BYTES_PER_POINT`, the heat model :data:`HEAT_BYTES_PER_POINT`."""
FORCE_BYTES_PER_POINT = 12
"""The force accumulator (vec3), for the variants that use one."""
HEAT_BYTES_PER_POINT = 4
"""The temperature (float32), with the heat model on."""
DEVICE_BYTES_PER_FLAME = 128
"""Per-flame device arrays: spring constants and rest lengths (vec3), the other parameters (float32),
the offset (vec3d) and the first non-finite step (int64), rounded up."""
HOST_BYTES_PER_POINT = 36
"""Host memory per point for reading frames back: float32 positions and their float64 world sum."""
LENT_BUFFERS = 3
"""Pinned buffers a CUDA read-back lends out in turn, at most (:class:`~silkflame_warp.sim.readback.ReadBack`):
the array a read returns is the memory the device wrote, not a copy of it, and that memory is written again only
once no array holds it (a loop that keeps the last frame or two reads without a copy). With every one of them
held, a read copies."""
LEND_BYTES = 256 * 1024 * 1024
"""Pinned memory a CUDA read-back's lent buffers take at most, together: a read larger than a third of it lends
fewer, one larger than all of it none (it is copied every time)."""


def available_bytes(device=None) -> int | None:
    """Free memory, in bytes, on a Warp device (host memory for the CPU or None); None if unknown."""
    if device is not None and getattr(device, "is_cuda", False):
        return int(device.free_memory)
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - platforms without sysconf
        return None


def _size(n: float) -> str:
    n = float(n) if n < 2**1000 else float("inf")
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:,.0f} {unit}" if unit == "bytes" else f"{n:,.1f} {unit}"
        n /= 1024
    raise AssertionError  # pragma: no cover


def _refuse_if_short(need: int, free: int | None, what: str, where: str) -> None:
    if free is not None and need > free:
        raise ParamError(f"{what} needs about {_size(need)} of {where} memory, but only {_size(free)} is free: "
                         "use fewer flames or a smaller cloth")


def check_host_memory(need: int, what: str) -> None:
    """Raise :class:`ParamError` naming ``what`` if ``need`` bytes of host memory are not free."""
    _refuse_if_short(need, available_bytes(None), what, "host")


def simulator_bytes(n_flames: int, n_points: int, forces: bool = True, heat: bool = True) -> tuple[int, int]:
    """``(device, host)`` bytes a simulator of ``n_flames`` flames of ``n_points`` points needs, about,
    with a force array (``forces``) and temperatures (``heat``) or without."""
    points = n_flames * n_points
    per_point = DEVICE_BYTES_PER_POINT + FORCE_BYTES_PER_POINT * forces + HEAT_BYTES_PER_POINT * heat
    return points * per_point + n_flames * DEVICE_BYTES_PER_FLAME, points * HOST_BYTES_PER_POINT


def lendable(read_bytes: int) -> int:
    """Buffers a CUDA read-back of ``read_bytes`` lends out at most (:data:`LENT_BUFFERS`, :data:`LEND_BYTES`)."""
    return min(LENT_BUFFERS, LEND_BYTES // max(1, read_bytes))


def check_memory(n_flames: int, n_points: int, device, forces: bool = True, heat: bool = True) -> None:
    """Refuse, before allocating, a simulator the device (and the host, to read frames back) cannot hold.

    On the CPU device both needs come out of host memory. On CUDA the host's includes the buffers that the
    positions' read-back lends (:func:`lendable`).

    Raises:
        ParamError: Not enough free memory; says how much is needed and how much is free.
    """
    on_device, on_host = simulator_bytes(n_flames, n_points, forces, heat)
    what = f"simulating {n_flames:,} flames of {n_points:,} points"
    if device.is_cuda:
        _refuse_if_short(on_device, available_bytes(device), what, f"{device.alias} device")
        read = n_flames * n_points * 12  # the world positions, float32
        check_host_memory(on_host + lendable(read) * read, what)
    else:
        check_host_memory(on_device + on_host, what)


def host_visible(shape, dtype, device) -> tuple[wp.array, wp.array]:
    """A zeroed array that kernels on ``device`` write and the host reads in place, with no copy.

    Returns ``(array, host)``: ``array`` for kernel launches on ``device``, ``host`` a CPU array of
    the same memory (``host.numpy()`` views it). On CUDA that is pinned host memory, which the
    device addresses directly (unified addressing): a kernel's stores reach the host as it runs,
    so no copy is needed to see them, and a synchronisation makes sure every store has landed.
    A copy from the device goes into ``host`` (``wp.copy(host, src)``, a copy to the host), never
    into ``array``; the host writes ``host`` once the device is idle. On the CPU both are one
    ordinary array.
    """
    host = wp.zeros(shape, dtype=dtype, device="cpu", pinned=device.is_cuda)
    if device.is_cpu:
        return host, host
    array = wp.array(ptr=host.ptr, shape=host.shape, dtype=dtype, device=device,
                     deleter=lambda ptr, size, keep=host: None)  # the view keeps the host memory alive
    return array, host

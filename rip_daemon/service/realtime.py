"""Best-effort real-time set-up of the daemon's process; every refusal is reported, none is fatal.

SCHED_FIFO priority, mlockall, CPU affinity, a PM QoS request holding /dev/cpu_dma_latency at
0 (what cyclictest does), and gc.freeze + gc.disable so no collection runs inside the loop
(the loop frees everything by reference counting; it builds no cycles).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import struct
from dataclasses import dataclass, field
from typing import IO, Optional

from rip_daemon.config import RealtimeConfig

_MCL_CURRENT = 1
_MCL_FUTURE = 2
_M_ARENA_MAX = -8


@dataclass
class RealtimeState:
    """What was applied and what was refused (with the reason), for the start-up log."""

    applied: list[str] = field(default_factory=list)
    refused: dict[str, str] = field(default_factory=dict)
    _dma_latency: Optional[IO[bytes]] = None

    def release(self) -> None:
        """Drop the PM QoS request and re-enable the garbage collector."""
        if self._dma_latency is not None:
            self._dma_latency.close()
            self._dma_latency = None
        gc.enable()


def apply_realtime(cfg: RealtimeConfig) -> RealtimeState:
    """Apply each configured measure that the process is allowed to; never raises."""
    state = RealtimeState()
    if cfg.cpu_affinity:
        _try(state, "cpu_affinity", lambda: os.sched_setaffinity(0, set(cfg.cpu_affinity)))
    if cfg.sched_priority > 0:
        _try(state, "sched_fifo", lambda: os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(cfg.sched_priority)))
    if cfg.mlockall:
        _try(state, "mlockall", _mlockall)
    if cfg.cpu_dma_latency:
        def hold_dma_latency() -> None:
            f = open("/dev/cpu_dma_latency", "wb", buffering=0)
            f.write(struct.pack("i", 0))
            state._dma_latency = f
        _try(state, "cpu_dma_latency", hold_dma_latency)
    if cfg.gc_freeze:
        gc.collect()
        gc.freeze()
        gc.disable()
        state.applied.append("gc_freeze")
    return state


def _mlockall() -> None:
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    libc.mallopt(_M_ARENA_MAX, 1)  # one malloc arena: each extra one would be 64 MiB locked in RAM
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


def _try(state: RealtimeState, name: str, action) -> None:
    try:
        action()
    except (OSError, AttributeError, ValueError) as exc:
        state.refused[name] = getattr(exc, "strerror", None) or str(exc)
    else:
        state.applied.append(name)

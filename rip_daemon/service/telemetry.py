"""Telemetry: one CSV row per tick, written in chunks by a writer thread that is idle between them.

The loop only formats a row (a few microseconds) and appends it to a list; every `chunk_rows`
rows the chunk goes to a thread that blocks on a queue and spends its time in write(2), which
releases the GIL. `close` hands over the rest and waits for it, so no row is lost on any exit.
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path
from typing import IO, Optional

COLUMNS = ("t", "r", "alpha", "beta", "alpha_dot_hat", "beta_dot_hat", "u", "state", "latency_us",
           "compute_us", "alpha_true", "beta_true", "alpha_dot_true", "beta_dot_true", "fault")
_ROW = "%.4f,%.6f,%.6f,%.6f,%.5f,%.5f,%.4f,%s,%.1f,%.1f"
_TRUTH = ",%.6f,%.6f,%.5f,%.5f"
_WRITER_STACK_BYTES = 512 * 1024


class TelemetryWriter:
    """Appends rows to a CSV file without blocking the control loop on the disk."""

    def __init__(self, path: str | Path, chunk_rows: int = 100) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: Optional[IO[str]] = open(self.path, "w", encoding="ascii", buffering=1 << 16)
        self._file.write(",".join(COLUMNS) + "\n")
        self._chunk: list[str] = []
        self._chunk_rows = chunk_rows
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._error: Optional[BaseException] = None
        self.rows = 0
        previous = threading.stack_size(_WRITER_STACK_BYTES)  # under mlockall every stack byte is resident
        try:
            self._thread = threading.Thread(target=self._drain, name="telemetry-writer", daemon=True)
            self._thread.start()
        finally:
            threading.stack_size(previous)

    def record(self, t: float, r: float, alpha: float, beta: float, ad_hat: float, bd_hat: float,
               u: float, state: str, latency_us: float, compute_us: float,
               truth: tuple[float, float, float, float] | None, fault: str | None = None) -> None:
        """One tick; `fault` is the reason while in the fault state (quoted: it may hold commas)."""
        line = _ROW % (t, r, alpha, beta, ad_hat, bd_hat, u, state, latency_us, compute_us)
        line += (_TRUTH % truth) if truth is not None else ",,,,"
        line += ',"' + fault.replace('"', '""') + '"\n' if fault else ",\n"
        self._chunk.append(line)
        self.rows += 1
        if len(self._chunk) >= self._chunk_rows:
            self._queue.put("".join(self._chunk))
            self._chunk = []

    def close(self) -> None:
        """Write every row recorded so far and close the file; idempotent."""
        if self._file is None:
            return
        if self._chunk:
            self._queue.put("".join(self._chunk))
            self._chunk = []
        self._queue.put(None)
        self._thread.join()
        self._file.close()
        self._file = None
        if self._error is not None:
            raise OSError(f"telemetry: writing {self.path} failed: {self._error}")

    def _drain(self) -> None:
        while True:
            chunk = self._queue.get()
            if chunk is None:
                break
            try:
                self._file.write(chunk)
                self._file.flush()
            except OSError as exc:  # keep draining so close() never hangs
                self._error = exc


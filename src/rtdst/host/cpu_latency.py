"""Idle CPUs kept awake while a real-time loop runs: a CPU latency request (design §11.11).

Linux's PM QoS interface: a process that writes a 32-bit bound (µs) to
``/dev/cpu_dma_latency`` and keeps the file open forbids every CPU the idle states whose exit
latency exceeds the bound; closing the file withdraws the request (the process's end closes
it too). With 0 the idle governor picks polling: a CPU with nothing to run spins instead of
halting, so that the message or timer that wakes it finds it running — on a virtual machine
there is then no exit to the hypervisor and back on every wake-up. Real-time measurement tools
ask for the same by default (``cyclictest``). The price is that idle CPUs spin: power on a lab
PC, CPU time the host does not get back on a shared one.

Writing the file needs root (its mode is 0600); elsewhere the request is refused, said so in
the returned description, and the run goes on without it.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

#: Linux's PM QoS CPU latency device
DEVICE = Path("/dev/cpu_dma_latency")


@contextmanager
def cpus_awake(max_latency_us: int = 0, device: Path | None = None) -> Iterator[str]:
    """Hold a CPU latency request of ``max_latency_us`` (0: idle CPUs poll) for the ``with``
    block on ``device`` (default :data:`DEVICE`); yields what was granted, in words, for the
    run's record."""
    if not (isinstance(max_latency_us, int) and 0 <= max_latency_us < 2**31):
        raise ValueError(f"CPU latency bound must be a whole number of µs in 0 … 2³¹−1, got "
                         f"{max_latency_us!r}")
    device = DEVICE if device is None else device
    try:
        fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
        try:
            os.write(fd, struct.pack("=i", max_latency_us))
        except OSError:
            os.close(fd)
            raise
    except OSError as exc:  # the block runs outside this handler (no chained tracebacks)
        refused = f"CPU latency request refused ({exc.strerror}: {device})"
    else:
        refused = ""
    if refused:
        yield f"{refused}; CPUs may halt when idle"
        return
    try:
        yield (f"idle CPUs poll (CPU latency request 0 µs, {device})" if max_latency_us == 0
               else f"idle states ≤ {max_latency_us} µs exit latency ({device})")
    finally:
        os.close(fd)

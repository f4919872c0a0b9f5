"""rtdst.host — the machine's real-time facilities, below both the test loop and the lab server.

What a fixed-rate loop needs from the operating system, whichever side of a link it runs on
(design §10.5): memory touched before the clock (:func:`~rtdst.host.memory.prefaulted`), the
garbage collector paused (:func:`~rtdst.host.memory.paused_gc`), ``SCHED_FIFO``
(:func:`~rtdst.host.scheduling.realtime_priority`), idle CPUs kept polling
(:mod:`~rtdst.host.cpu_latency`) and the timing statistics every run reports
(:func:`~rtdst.host.timing.timing_stats`). It imports no other stage.
"""

"""Real-time runtime: the fixed-step loop, clocks, timing log, RT settings, reports.

Worker interface (see docs/timing_log.md and docs/deploy.md):

* compiled: subclass ``hdfra_rt.rt.loop.CycleWorker`` (cimport it from
  ``hdfra_rt/rt/loop.pxd``) and override
  ``cdef int substep(self, TimingRecord* rec) noexcept nogil``;
* Python: any object with ``io_and_step(substep_index, major_index, t_sched_s)``
  (wrapped in ``PyWorkerAdapter``), optional ``attach(clock, schedule)``,
  ``safe_stop()`` and ``progress_fields()``.

``hdfra_rt.rt.runtime.Runtime`` owns the loop, the clock, the RT settings, the log
writer, the signal handling and the safe shutdown.
"""

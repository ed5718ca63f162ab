"""RT settings: warnings when not permitted, errors with require_rt (libfranka's
enforce mode). The not-permitted paths are forced by monkeypatching."""
from __future__ import annotations

import errno
import gc
import os

import pytest

from hdfra_rt.errors import UserError
from hdfra_rt.rt import rtsettings
from hdfra_rt.rt.rtsettings import GcFrozen, RtSettings, apply_rt_settings


def refuse(*a, **k):
    raise PermissionError(errno.EPERM, "Operation not permitted")


@pytest.fixture
def warnings_seen():
    return []


def test_sched_fifo_not_permitted_warns(monkeypatch, warnings_seen):
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    applied = apply_rt_settings(RtSettings(priority=80), warn=warnings_seen.append)
    assert applied.sched_fifo is None
    assert len(warnings_seen) == 1 and "SCHED_FIFO priority 80 not permitted" in warnings_seen[0]
    assert "LimitRTPRIO" in warnings_seen[0]
    assert applied.as_dict()["warnings"] == warnings_seen


def test_sched_fifo_not_permitted_require_rt_errors(monkeypatch, warnings_seen):
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with pytest.raises(UserError, match="SCHED_FIFO.*--require-rt"):
        apply_rt_settings(RtSettings(priority=80, require_rt=True), warn=warnings_seen.append)
    assert warnings_seen == []


def test_mlock_not_permitted(monkeypatch, warnings_seen):
    monkeypatch.setattr(rtsettings, "_mlockall", lambda flags: errno.EPERM)
    applied = apply_rt_settings(RtSettings(mlock=True), warn=warnings_seen.append)
    assert not applied.mlocked and "mlockall" in warnings_seen[0] and "LimitMEMLOCK" in warnings_seen[0]
    with pytest.raises(UserError, match="mlockall"):
        apply_rt_settings(RtSettings(mlock=True, require_rt=True), warn=warnings_seen.append)


def test_affinity_not_permitted(monkeypatch, warnings_seen):
    monkeypatch.setattr(os, "sched_setaffinity", refuse)
    applied = apply_rt_settings(RtSettings(cpu=0), warn=warnings_seen.append)
    assert applied.affinity is None and "CPU 0" in warnings_seen[0]
    with pytest.raises(UserError, match="CPU 0"):
        apply_rt_settings(RtSettings(cpu=0, require_rt=True), warn=warnings_seen.append)


def test_require_rt_restores_what_was_applied(monkeypatch):
    calls = []
    monkeypatch.setattr(rtsettings, "_mlockall", lambda flags: calls.append("lock") or 0)
    monkeypatch.setattr(rtsettings, "_munlockall", lambda: calls.append("unlock") or 0)
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with pytest.raises(UserError):
        apply_rt_settings(RtSettings(mlock=True, priority=50, require_rt=True))
    assert calls == ["lock", "unlock"]


def test_mlockall_flags(monkeypatch):
    seen = []
    monkeypatch.setattr(rtsettings, "_mlockall", lambda flags: seen.append(flags) or 0)
    monkeypatch.setattr(rtsettings, "_munlockall", lambda: 0)
    applied = apply_rt_settings(RtSettings(mlock=True))
    assert seen == [rtsettings.MCL_CURRENT | rtsettings.MCL_FUTURE] and applied.mlocked
    applied.restore()


@pytest.mark.parametrize("kw", [{"priority": 0}, {"priority": 100}, {"cpu": -1}, {"cpu": 10_000}])
def test_bad_values_are_user_errors(kw):
    with pytest.raises(UserError):
        apply_rt_settings(RtSettings(**kw))


def test_permitted_settings_apply_and_restore():
    """On a machine where it is permitted (root here) it really applies; else it warns."""
    warn = []
    before = os.sched_getscheduler(0)
    applied = apply_rt_settings(RtSettings(priority=10, cpu=0), warn=warn.append)
    try:
        if applied.sched_fifo:
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
        if applied.affinity:
            assert os.sched_getaffinity(0) == {0}
    finally:
        applied.restore()
    assert os.sched_getscheduler(0) == before


def test_gc_frozen_inside_loop():
    was = gc.isenabled()
    with GcFrozen(True):
        assert not gc.isenabled() and gc.get_freeze_count() > 0
    assert gc.isenabled() == was and gc.get_freeze_count() == 0


def test_runtime_freezes_gc_during_the_loop():
    from hdfra_rt.rt import loop
    from hdfra_rt.rt.runtime import Runtime
    from hdfra_rt.rt.schedule import Schedule

    seen = []

    class W:
        def io_and_step(self, sub, major, t):
            seen.append(gc.isenabled())

    Runtime(Schedule(), lambda s: W(), clock=loop.SimClock(), max_cycles=5).run()
    assert seen == [False] * 5 and gc.isenabled()


def test_host_info_fields():
    info = rtsettings.host_info()
    assert {"hostname", "kernel", "cpu_count", "preempt_rt"} <= set(info)

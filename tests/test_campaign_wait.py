"""How the campaign's client waits for results: asleep until a result arrives or the open batch
is due (never a poll), on a fake cluster whose runs finish after a delay, and on Dask's own
``as_completed`` (the notification the wait relies on)."""

from __future__ import annotations

import dataclasses
import queue
import threading

import pytest

import tcp_muscle.experiments.campaign.engine as engine
from tcp_muscle.experiments.campaign.store import ResultStore


class RecordingCondition(threading.Condition):
    """A condition that records what each ``wait`` returned (False: it timed out)."""

    def __init__(self):
        super().__init__()
        self.waits: list[bool] = []

    def wait(self, timeout=None):
        r = super().wait(timeout)
        self.waits.append(r)
        return r


@dataclasses.dataclass
class FakeRun:
    run_id: str
    settings: dict


class FakeFuture:
    status = "finished"

    def __init__(self, settings):
        self.settings = settings

    def release(self):
        pass


class FakeClient:
    """Submits nothing anywhere: ``map`` returns futures that the fake ``as_completed``
    finishes after each run's ``delay`` [s]."""

    def nthreads(self):
        return {"worker": 1}

    def map(self, fn, settings, tokens, traces, key, retries, pure):
        return [FakeFuture(s) for s in settings]


class FakeAsCompleted:
    """The part of ``distributed.as_completed`` the engine uses; a timer thread queues each
    future's result after its delay and notifies ``thread_condition`` as Dask does."""

    def __init__(self, with_results=True, raise_errors=False):
        self.queue: queue.Queue = queue.Queue()
        self.thread_condition = RecordingCondition()
        self.checks = 0
        self.batches: list[int] = []
        self.timers: list[threading.Timer] = []

    def update(self, fs):
        for f in fs:
            t = threading.Timer(f.settings["delay"], self._finish, (f,))
            self.timers.append(t)
            t.start()

    def _finish(self, f):
        self.queue.put_nowait((f, {"metrics": {"status": "ok"}, "trace": None}))
        with self.thread_condition:
            self.thread_condition.notify()

    def has_ready(self):
        self.checks += 1
        return not self.queue.empty()

    def next_batch(self, block=True):
        out = []
        while not self.queue.empty():
            out.append(self.queue.get())
        if out:
            self.batches.append(len(out))
        return out


@pytest.fixture
def fake_cluster(monkeypatch):
    import distributed

    made: list[FakeAsCompleted] = []

    def as_completed(**kw):
        made.append(FakeAsCompleted(**kw))
        return made[-1]

    monkeypatch.setattr(distributed, "as_completed", as_completed)
    # a long cap: a wake-up that did not come from a result or a due batch would show as a
    # timed-out wait (and a slow test), never as a pass
    monkeypatch.setattr(engine, "_WAIT_CAP_S", 60.0)
    yield made
    for ac in made:
        for t in ac.timers:
            t.cancel()


def store_in(path, batch_seconds: float) -> ResultStore:
    return ResultStore(path, ["run_id"], {"run_id": "str"}, batch_rows=1000,
                       batch_seconds=batch_seconds)


def test_the_client_sleeps_until_a_result_arrives(tmp_path, fake_cluster):
    runs = [FakeRun(f"r{i}", {"delay": d}) for i, d in enumerate((0.3, 0.6, 0.9))]
    store = store_in(tmp_path, batch_seconds=1e9)
    handled = []

    def handle(run, res, err, client):
        assert err is None
        handled.append(run.run_id)
        store.append({"run_id": run.run_id})

    suspects, _ = engine._run_window(FakeClient(), None, None, runs, handle, store)
    ac = fake_cluster[0]
    assert suspects == [] and handled == ["r0", "r1", "r2"]
    # one sleep per result, each ended by the result's notification; a 2 ms poll checks
    # ~450 times over the 0.9 s
    assert ac.thread_condition.waits and all(ac.thread_condition.waits)
    assert len(ac.thread_condition.waits) <= 3 + 2
    assert ac.checks <= 6 * 3 + 4


def test_results_arriving_together_are_handled_as_one_batch(tmp_path, fake_cluster,
                                                            monkeypatch):
    """Woken by the first of a burst, the client lets the rest queue up (``_GATHER_S``, long
    here against the burst's 40 ms) and handles them in one go, not with a wake-up each."""
    monkeypatch.setattr(engine, "_GATHER_S", 0.5)
    runs = [FakeRun(f"r{i}", {"delay": 0.2 + 0.01 * i}) for i in range(5)]
    store = store_in(tmp_path, batch_seconds=1e9)
    handled = []
    engine._run_window(FakeClient(), None, None, runs,
                       lambda run, res, err, client: handled.append(run.run_id), store)
    assert sorted(handled) == [r.run_id for r in runs]
    assert fake_cluster[0].batches == [5]


def test_an_open_batch_is_stored_when_due_while_no_result_arrives(tmp_path, fake_cluster):
    runs = [FakeRun("a", {"delay": 0.05}), FakeRun("b", {"delay": 1.5})]
    store = store_in(tmp_path, batch_seconds=0.3)
    parts_at = {}

    def handle(run, res, err, client):
        parts_at[run.run_id] = len(store.part_files())
        store.append({"run_id": run.run_id})

    engine._run_window(FakeClient(), None, None, runs, handle, store)
    ac = fake_cluster[0]
    # "a"'s batch was stored at its due time, 1.2 s before "b" arrived (not at the cap)
    assert parts_at == {"a": 0, "b": 1}
    assert False in ac.thread_condition.waits         # the wait that ended at the due time
    assert len(ac.thread_condition.waits) <= 2 + 3
    store.flush()
    assert len(store.part_files()) == 2


def test_seconds_to_due_follows_the_open_batch(tmp_path):
    store = store_in(tmp_path, batch_seconds=5.0)
    assert store.seconds_to_due() is None
    store.append({"run_id": "x"})
    assert 0.0 < store.seconds_to_due() <= 5.0
    store.batch_seconds = 0.0
    assert store.seconds_to_due() == 0.0 and store.due()
    store.flush()
    assert store.seconds_to_due() is None


def test_the_wait_wakes_on_a_result_of_dask_as_completed(monkeypatch):
    """The contract with ``distributed``: its ``as_completed`` notifies ``thread_condition``
    when it queues a result, so the wait ends with the result, not at its cap."""
    import time

    from distributed import Client, as_completed

    monkeypatch.setattr(engine, "_WAIT_CAP_S", 60.0)
    with Client(processes=False, n_workers=1, threads_per_worker=1,
                dashboard_address=":0") as client:
        ac = as_completed(with_results=True, raise_errors=False)
        cond = RecordingCondition()
        ac.thread_condition = cond
        ac.update([client.submit(time.sleep, 0.3, pure=False)])
        engine._wait_ready(ac, None)
        assert ac.has_ready()
        assert cond.waits == [True]                   # woken by the result
        fut, res = ac.next_batch(block=False)[0]
        assert fut.status == "finished" and res is None


def test_a_dask_without_the_condition_falls_back_to_a_short_sleep(monkeypatch):
    class Bare:   # an as_completed without the (undocumented) thread_condition
        def has_ready(self) -> bool:
            return False

    slept: list[float] = []
    monkeypatch.setattr(engine.time, "sleep", slept.append)
    engine._wait_ready(Bare(), 0.5)
    engine._wait_ready(Bare(), 0.0001)
    assert slept == [engine._FALLBACK_SLEEP_S, 0.0001]

"""A warm worker (WorkerPool): one process serves many requests and keeps its model,
reloads it for another checkpoint, is replaced after a crash, a hang or its idle
timeout, and leaves no process behind after a cancel or a stop."""

import os
import shutil
import signal
import time

import numpy as np
import pytest

from ddfho.worker.client import WorkerClient, WorkerPool
from ddfho.worker.protocol import PROTOCOL_VERSION
from tests.fixed_models import fixed_checkpoint

PYTHON = os.environ.get("DDFHO_TEST_PYTHON") or __import__("sys").executable


def _finish(client, timeout=240):
    final = client.wait(timeout)
    assert final is not None, "the run did not end"
    return final


def _until(client, kind, timeout=120):
    """Poll until an event of ``kind`` arrived; returns the events so far."""
    events, deadline = [], time.monotonic() + timeout
    while not any(e["type"] == kind for e in events):
        assert time.monotonic() < deadline and not client.done, events
        events += client.poll()
        time.sleep(0.02)
    return events


def _gone(pid: int) -> bool:
    """True once ``pid`` no longer exists (a zombie, not yet reaped, still does)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _worker_children() -> list[int]:
    """Our child processes that run ``ddfho.worker``."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                cmd = fh.read()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == os.getpid() and b"ddfho.worker" in cmd:
            found.append(int(entry))
    return found


@pytest.fixture()
def pool():
    p = WorkerPool(idle_timeout_s=0)
    yield p
    p.stop(wait=30)


def test_one_process_serves_requests_and_reloads_for_another_checkpoint(pool, make_request, tmp_path, checkpoints):
    first = _finish(WorkerClient(PYTHON, make_request(), pool=pool).start())
    pid = pool.worker.pid
    second_client = WorkerClient(PYTHON, make_request(output=str(tmp_path / "2.npz")), pool=pool).start()
    second = _finish(second_client)
    assert first["type"] == second["type"] == "result", (first, second)
    assert second_client.pid == pid and pool.worker.pid == pid and not _gone(pid)
    assert first["model_loaded"] and not second["model_loaded"]  # the model stayed loaded
    assert second_client.returncode is None  # the worker lives on

    # Another checkpoint (a model with other outputs): the same process loads it.
    other = fixed_checkpoint(tmp_path / "other.pt", depth=0.6)
    third = _finish(WorkerClient(PYTHON, make_request() | {"checkpoint": str(other), "output": str(tmp_path / "3.npz")},
                                 pool=pool).start())
    assert third["type"] == "result" and third["model_loaded"] and pool.worker.pid == pid
    with np.load(second["mesh"]) as a, np.load(third["mesh"]) as b:
        # the new model's mesh: hits at depth 0.6 instead of 0.85 of the domain put the surface
        # elsewhere (bounding boxes several cm apart), so the request was answered by the new weights
        box = lambda v: np.concatenate([v.min(axis=0), v.max(axis=0)])  # noqa: E731
        assert np.abs(box(b["vertices"]) - box(a["vertices"])).max() > 0.03
    # The same path rewritten with other weights is another checkpoint too.
    shutil.copy(other, tmp_path / "swap.pt")
    _finish(WorkerClient(PYTHON, make_request() | {"checkpoint": str(tmp_path / "swap.pt")}, pool=pool).start())
    time.sleep(0.01)
    shutil.copy(checkpoints["good"], tmp_path / "swap.pt")
    fourth = _finish(WorkerClient(PYTHON, make_request() | {"checkpoint": str(tmp_path / "swap.pt")}, pool=pool).start())
    assert fourth["model_loaded"] and pool.worker.pid == pid and pool.worker.requests_served == 5


def test_a_worker_killed_mid_request_is_replaced(pool, make_request):
    client = WorkerClient(PYTHON, make_request(), pool=pool).start()
    _until(client, "progress")
    pid = client.pid
    os.kill(pid, signal.SIGKILL)
    final = _finish(client, 60)
    assert final["type"] == "error" and "killed by signal 9 (SIGKILL)" in final["message"], final
    again = WorkerClient(PYTHON, make_request(), pool=pool).start()
    assert _finish(again)["type"] == "result" and again.pid != pid and _gone(pid)


def test_cancel_stops_the_request_and_leaves_no_process_behind(make_request):
    # A long grace period: the worker stops the request itself at its next progress point.
    pool = WorkerPool(idle_timeout_s=0, grace_s=30)
    client = WorkerClient(PYTHON, make_request(), pool=pool).start()
    events = _until(client, "progress")
    while not any(e.get("stage") == "querying rays" for e in events):
        events += client.poll()
        time.sleep(0.01)
    pid = client.pid
    client.cancel()
    assert _finish(client, 60)["type"] == "cancelled"
    assert not os.path.exists(make_request()["output"])
    # cancelled in place: the same warm process serves the next request
    again = WorkerClient(PYTHON, make_request(), pool=pool).start()
    assert _finish(again)["type"] == "result" and again.pid == pid
    pool.stop(wait=30)
    assert _gone(pid) and _worker_children() == []  # exited and reaped: no zombie


def test_a_worker_that_ignores_cancel_is_killed_and_replaced(fake_python, make_request):
    body = (f"trap '' TERM\necho '{{\"type\": \"ready\", \"pid\": 1, \"protocol\": {PROTOCOL_VERSION}}}'\n"
            "read request\nwhile true; do sleep 0.1; done")
    python = fake_python(body)
    pool = WorkerPool(idle_timeout_s=0, grace_s=0.3)
    client = WorkerClient(python, make_request(), pool=pool).start()
    deadline = time.monotonic() + 20
    while not client._sent and time.monotonic() < deadline:
        time.sleep(0.02)
    pid = client.pid
    client.cancel()
    assert _finish(client, 30)["type"] == "cancelled"
    assert pool.worker.wait_exit(10) and _gone(pid)
    again = WorkerClient(python, make_request(), pool=pool).start()
    assert again.pid != pid
    pool.stop(wait=10)
    assert _worker_children() == []


def test_a_hanging_worker_is_stopped_and_the_next_run_gets_a_fresh_one(fake_python, make_request):
    body = (f"echo '{{\"type\": \"ready\", \"pid\": 1, \"protocol\": {PROTOCOL_VERSION}}}'\n"
            "read request\nexec sleep 60")
    python = fake_python(body)
    pool = WorkerPool(idle_timeout_s=0)
    client = WorkerClient(python, make_request(), pool=pool, stall_timeout_s=1.0).start()
    final = _finish(client, 30)
    assert final["message"] == "the worker stopped responding for 1 s and was stopped"
    again = WorkerClient(python, make_request(), pool=pool, stall_timeout_s=1.0).start()
    assert again.pid != client.pid
    pool.stop(wait=10)


def test_idle_worker_exits_by_itself(make_request):
    pool = WorkerPool(idle_timeout_s=3)
    client = WorkerClient(PYTHON, make_request(quality="draft"), pool=pool).start()
    assert _finish(client)["type"] == "result"
    assert pool.worker.wait_exit(30) and pool.worker.returncode == 0 and _gone(client.pid)
    again = WorkerClient(PYTHON, make_request(), pool=pool).start()  # a fresh one starts
    assert _finish(again)["type"] == "result" and again.pid != client.pid
    pool.stop(wait=30)

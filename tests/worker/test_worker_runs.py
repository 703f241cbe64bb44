"""The real worker in real processes: results, progress, cancellation, errors, the CLI."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from ddfho.worker.client import WorkerClient
from ddfho.worker.protocol import PROTOCOL_VERSION, parse_event, to_line

PYTHON = sys.executable  # the test interpreter: has ddfho and torch


def _run(request, **kwargs):
    """Start a client and poll it like a UI timer would: (client, events in arrival order)."""
    client = WorkerClient(PYTHON, request, **kwargs).start()
    events = []
    deadline = time.monotonic() + 180
    while not client.done and time.monotonic() < deadline:
        events += client.poll()
        time.sleep(0.02)
    events += client.poll()
    assert client.done, "the worker did not finish"
    return client, events


def _no_leftovers(output):
    folder = os.path.dirname(output)
    assert not os.path.exists(output)
    assert not os.path.isdir(folder) or not [n for n in os.listdir(folder) if ".tmp" in n]


def test_request_gives_a_mesh_with_streamed_progress(make_request, domain_ball):
    request = make_request()
    t0 = time.monotonic()
    client, events = _run(request)
    kinds = [e["type"] for e in events]
    assert kinds[0] == "started" and kinds[-1] == "result", kinds
    assert set(kinds[1:-1]) == {"progress"}
    progress = [e for e in events if e["type"] == "progress"]
    fractions = [e["fraction"] for e in progress]
    assert all(0.0 <= f <= 1.0 for f in fractions) and fractions == sorted(fractions)
    stages = [e["stage"] for e in progress]
    for stage in ("loading model", "encoding", "querying rays", "meshing"):
        assert stage in stages
    # Streamed while the worker runs, not held back to the end: "received" is stamped by
    # the client's reader as each line arrives, so the events' arrivals must span most
    # of the run as the worker itself timed it (from reading the request to the mesh).
    span = events[-1]["received"] - progress[0]["received"]
    assert span > 0.5 * events[-1]["seconds"], ([round(e["received"] - t0, 2) for e in events],
                                                events[-1]["seconds"])
    print("arrival times after start (s):", [round(e["received"] - t0, 2) for e in events])

    result = client.result
    assert client.error is None and client.returncode == 0
    assert result["mesh"] == os.path.abspath(request["output"]) and result["seconds"] > 0
    with np.load(result["mesh"]) as mesh:
        v, f, colours = mesh["vertices"], mesh["faces"], mesh["colours"]
    assert v.dtype == np.float32 and v.shape == (result["vertices"], 3) and np.isfinite(v).all()
    assert f.dtype == np.int32 and f.shape == (result["faces"], 3) and 0 <= f.min() and f.max() < len(v)
    # the add-on shows these photo colours on the inserted mesh
    assert colours.dtype == np.uint8 and colours.shape == (len(v), 4)
    # camera frame, metres: the fixed model's blob lies inside the hand's domain ball
    centre, radius = domain_ball(request["hand"])
    assert np.linalg.norm(v - centre, axis=1).max() < 1.05 * radius
    # every view of the fixed model sees the same hit depth: the blob is centred on the ball,
    # up to the meshing grid (draft: 64 voxels across the ball, about 2 voxels allowed)
    # (its bounding box's middle: a mesh decimated where flat has no centred vertex mean)
    assert np.linalg.norm(0.5 * (v.min(0) + v.max(0)) - centre) < 0.075 * radius  # up to 2.5 draft voxels


def test_cancel_at_a_progress_point(make_request):
    request = make_request()
    # a grace period longer than any gap between progress points: the worker stops itself
    client = WorkerClient(PYTHON, request, grace_s=30).start()
    events = []
    while not any(e.get("stage") == "querying rays" for e in events):
        events += client.poll()
        assert not client.done, events
        time.sleep(0.01)
    client.cancel()
    final = client.wait(timeout=60)
    assert final["type"] == "cancelled", (final, client.stderr_tail)
    assert client.returncode == 3  # the worker stopped itself, not the grace-period kill
    pid = events[0]["pid"]
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    _no_leftovers(request["output"])


def test_closing_stdin_cancels_like_a_dead_parent(make_request):
    request = make_request(id="r1")
    proc = subprocess.Popen([PYTHON, "-m", "ddfho.worker"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL)
    ready = json.loads(proc.stdout.readline())
    assert ready["type"] == "ready" and ready["pid"] == proc.pid and ready["protocol"] == PROTOCOL_VERSION
    proc.stdin.write(to_line(request).encode())
    proc.stdin.flush()
    events = []
    for line in proc.stdout:
        events.append(json.loads(line))
        if events[-1]["type"] == "progress":
            proc.stdin.close()
            break
    events += [json.loads(line) for line in proc.stdout]
    assert proc.wait(timeout=60) == 3
    assert events[-1] == {"type": "cancelled", "id": "r1"}
    assert all(e["id"] == "r1" for e in events)
    _no_leftovers(request["output"])


@pytest.mark.parametrize("which, message", [
    ("missing", "checkpoint not found"),
    ("corrupt", "is damaged or not a ddfho checkpoint"),
    ("empty", "found no object surface"),
])
def test_bad_checkpoints_and_empty_results_are_one_line_errors(make_request, which, message):
    request = make_request(which)
    client, events = _run(request)
    assert client.result is None and client.returncode == 1
    assert message in client.error and "\n" not in client.error, client.error
    assert events[-1]["type"] == "error" and [e["type"] for e in events].count("error") == 1
    _no_leftovers(request["output"])


def test_worker_checks_the_image_size(make_request):
    client, _ = _run(make_request(image_size=[640, 480]))
    assert "image_size is for an image width of 640 px but the image has 128 px" in client.error


def test_invalid_request_fails_before_a_process_starts(make_request):
    client = WorkerClient(PYTHON, make_request(quality="ultra")).start()
    assert client.done and client.wait(0) == client.final
    assert "unknown quality 'ultra'" in client.error
    assert client.returncode is None  # nothing was started


def test_cli_worker_with_a_request_file(make_request, tmp_path):
    request = make_request(export=str(tmp_path / "out" / "mesh.obj"))
    path = tmp_path / "request.json"
    path.write_text(json.dumps(request))
    done = subprocess.run([PYTHON, "-m", "ddfho.cli", "worker", "--request", str(path)], stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    events = [parse_event(line) for line in lines]
    assert None not in events, lines  # stdout holds events only; library output went to stderr
    assert [e["type"] for e in events[:2]] == ["ready", "started"] and events[-1]["type"] == "result"
    assert os.path.isfile(request["output"])
    assert events[-1]["export"] == request["export"] and os.path.getsize(request["export"]) > 0


def test_cli_worker_check():
    done = subprocess.run([PYTHON, "-m", "ddfho.cli", "worker", "--check"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert "torch" in done.stdout and "ddfho" in done.stdout

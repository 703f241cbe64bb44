"""The client against broken interpreters and workers, interpreter discovery, and the
torch-free import the Blender add-on relies on."""

import json
import os
import subprocess
import sys
import sysconfig
import time
import venv
from pathlib import Path

import pytest

from ddfho.errors import DdfhoError
from ddfho.worker import discovery
from ddfho.worker.client import WorkerClient, check_worker_python, find_worker_python
from ddfho.worker.protocol import PROTOCOL_VERSION, parse_request

ROOT = Path(__file__).resolve().parents[2]
NO_TORCH = "echo \"ModuleNotFoundError: No module named 'torch'\" >&2; exit 1"


def _finish(client, timeout=30):
    t0 = time.monotonic()
    final = client.wait(timeout)
    assert final is not None, "the client hung"
    return final, time.monotonic() - t0


def test_interpreter_without_torch(fake_python, make_request):
    python = fake_python(NO_TORCH)
    message = check_worker_python(python)
    assert python in message and "No module named 'torch'" in message
    assert ".venv/bin/python" in message and "make setup" in message and "\n" not in message
    final, _ = _finish(WorkerClient(python, make_request()).start())
    assert final["type"] == "error"
    assert "exited with code 1" in final["message"] and "No module named 'torch'" in final["message"]
    assert "Worker Python" in final["message"]  # the fix


def test_real_interpreter_lacking_the_dependencies(tmp_path):
    """A bare venv that sees ddfho's source but has neither numpy nor torch."""
    env_dir = tmp_path / "bare"
    venv.EnvBuilder(with_pip=False, symlinks=True).create(env_dir)
    python = env_dir / "bin" / "python"
    site = Path(sysconfig.get_path("purelib", vars={"base": str(env_dir), "platbase": str(env_dir)}))
    site.mkdir(parents=True, exist_ok=True)
    (site / "ddfho_src.pth").write_text(str(ROOT / "core") + "\n")
    message = check_worker_python(str(python), timeout=60)
    assert message and str(python) in message and "No module named" in message, message


def test_missing_interpreter(tmp_path, make_request):
    missing = str(tmp_path / "no" / "python")
    assert "does not exist" in check_worker_python(missing)
    client = WorkerClient(missing, make_request()).start()
    assert client.done and "cannot start the worker Python" in client.error


def test_hanging_worker_hits_the_stall_timeout(fake_python, make_request):
    client = WorkerClient(fake_python("exec sleep 60"), make_request(), stall_timeout_s=1.0).start()
    final, seconds = _finish(client)
    assert final["message"] == "the worker stopped responding for 1 s and was stopped"
    assert client.returncode is not None and client.returncode < 0  # killed
    assert seconds < 20


def test_crashing_worker_reports_its_exit_code_and_last_stderr(fake_python, make_request):
    client = WorkerClient(fake_python("echo 'Fatal Python error: Segmentation fault' >&2; exit 139"),
                          make_request()).start()
    final, _ = _finish(client)
    assert final["type"] == "error" and client.returncode == 139
    assert "exited with code 139" in final["message"] and "Segmentation fault" in final["message"]


READY = f"echo '{{\"type\": \"ready\", \"pid\": 1, \"protocol\": {PROTOCOL_VERSION}}}'"


def test_noise_on_stdout_does_not_break_the_stream(fake_python, make_request):
    body = "\n".join([
        "echo 'Warning: some library printed this'",
        READY,
        "read request",
        "echo '{\"type\": \"started\", \"id\": 7, \"pid\": 1}'",
        "echo '{not json'",
        "echo '{\"type\": \"progress\", \"id\": 7, \"fraction\": 0.5, \"stage\": \"encoding\"}'",
        "echo '{\"type\": \"progress\", \"id\": 6, \"fraction\": 0.9, \"stage\": \"meshing\"}'",
        "echo '{\"type\": \"result\", \"id\": 7, \"mesh\": \"/m.npz\", \"vertices\": 4, \"faces\": 4, \"seconds\": 0.1}'",
    ])
    client = WorkerClient(fake_python(body), make_request(id=7)).start()
    final, _ = _finish(client)
    assert final["type"] == "result" and client.returncode == 0
    # the event of another request (id 6) is not this run's
    assert [(e["type"], e.get("fraction")) for e in client.poll()] == [("started", None), ("progress", 0.5),
                                                                      ("result", None)]
    assert "Warning: some library printed this" in client.stderr_tail


def test_worker_of_another_protocol_version_is_refused(fake_python, make_request):
    """An old worker (protocol 1 sent "started" first) or a newer one: one clear line, no request sent."""
    for first in ("echo '{\"type\": \"started\", \"pid\": 1}'",
                  "echo '{\"type\": \"ready\", \"pid\": 1, \"protocol\": 99, \"ddfho\": \"9.0\"}'"):
        body = f"{first}\nread request && echo \"$request\" > {fake_python.folder}/got; sleep 30"
        client = WorkerClient(fake_python(body), make_request()).start()
        final, seconds = _finish(client)
        assert final["type"] == "error" and seconds < 20, final
        assert "speaks worker protocol" in final["message"] and f"this client protocol {PROTOCOL_VERSION}" in \
            final["message"] and "\n" not in final["message"], final["message"]
        assert not (fake_python.folder / "got").exists() or not (fake_python.folder / "got").read_text().strip()


def test_cancel_of_a_worker_that_ignores_it(fake_python, make_request):
    """Terminated after the grace period; the run still ends as cancelled."""
    body = f"trap '' TERM\n{READY}\nwhile true; do sleep 0.1; done"
    client = WorkerClient(fake_python(body), make_request(), grace_s=0.3).start()
    deadline = time.monotonic() + 20
    while client.worker.ready is None and time.monotonic() < deadline:  # the request is out
        time.sleep(0.02)
    client.cancel()
    final, seconds = _finish(client)
    assert final["type"] == "cancelled" and client.returncode < 0 and seconds < 10


def test_client_imports_without_torch_and_bpy():
    code = ("import sys; sys.modules['torch'] = None; sys.modules['bpy'] = None\n"
            "import ddfho.worker.client as c\n"
            "assert sys.modules['torch'] is None and sys.modules['bpy'] is None\n"
            "assert c.find_worker_python() != sys.executable  # torch is not importable here\n"
            "print('ok')")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_find_worker_python_order(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "bin"))
    monkeypatch.setenv(discovery.ENV_VAR, "/opt/py/bin/python")
    assert find_worker_python() == "/opt/py/bin/python"
    monkeypatch.delenv(discovery.ENV_VAR)
    assert find_worker_python() == sys.executable  # ddfho and torch import here
    monkeypatch.setattr(discovery, "_importable", lambda *names: False)
    assert find_worker_python() is None
    (tmp_path / "bin").mkdir()
    script = tmp_path / "bin" / "ddfho"
    script.write_text(f"#!{sys.executable}\nfrom ddfho.cli import main\n")
    script.chmod(0o755)
    assert find_worker_python() == sys.executable  # the ddfho script's interpreter
    registered = tmp_path / "registered-python"
    registered.write_text("")
    discovery.register_python(str(registered))
    assert json.loads(discovery.registry_path().read_text()) == {"python": str(registered)}
    assert discovery.registry_path().parent == tmp_path / "config" / "ddfho"
    assert find_worker_python() == str(registered)  # the registration comes before PATH


def test_register_and_check_the_test_interpreter(tmp_path, monkeypatch):
    done = subprocess.run([sys.executable, "-m", "ddfho.worker", "--register"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert discovery.registered_python() == sys.executable
    assert check_worker_python(sys.executable) is None

    def no_subprocess(*args, **kwargs):
        raise AssertionError("a passed check is cached")

    monkeypatch.setattr(discovery.subprocess, "run", no_subprocess)
    assert check_worker_python(sys.executable) is None


@pytest.mark.parametrize("change, message", [
    ({"quality": "ultra"}, "unknown quality 'ultra'"),
    ({"K": [[0, 0, 1], [0, 1, 1], [0, 0, 1]]}, "K must be a finite 3x3 matrix"),
    ({"hand": {"pose": [0] * 44}}, "request: 'hand': 'pose' has 44 values, expected 45"),
    ({"output": "mesh.obj"}, "'output' must be a .npz file"),
    ({"image_size": [128]}, "'image_size' must be [width, height]"),
    ({"colour": 1}, "'colour' must be true or false"),
    ({"color": True}, "unknown entries ['color']"),
    ({"image": None}, "'image' must be a file path"),
])
def test_bad_requests_give_one_line_errors(make_request, change, message):
    with pytest.raises(DdfhoError) as info:
        parse_request({**make_request(), **change})
    assert message in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(DdfhoError, match="lacks 'output'"):
        parse_request({k: v for k, v in make_request().items() if k != "output"})
    with pytest.raises(DdfhoError, match="not valid JSON"):
        parse_request("{")


def test_default_checkpoint(tmp_path, monkeypatch):
    from ddfho import default_model

    monkeypatch.setattr(default_model, "DEFAULT_CHECKPOINT", tmp_path / "default.pt")
    assert default_model.default_checkpoint() is None
    with pytest.raises(DdfhoError, match="no checkpoint given and no default model is installed; pass a checkpoint"):
        default_model.resolve_checkpoint(None)
    (tmp_path / "default.pt").write_bytes(b"")
    assert default_model.resolve_checkpoint(None) == tmp_path / "default.pt"
    assert default_model.resolve_checkpoint("x.pt") == Path("x.pt")

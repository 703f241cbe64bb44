"""The inference path imports only what it uses: no torch._dynamo or torchvision (about
2 s of every start), nothing of training, rendering or Blender; and the plain-torch
ResNet that replaces torchvision's builders is torchvision's, weight for weight."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

#: Modules the CLI's reconstruct and the worker must not import.
DENIED = ("torch._dynamo", "torch._inductor", "torchvision", "bpy", "ddfho.train", "ddfho.evaluate",
          "ddfho.synth", "ddfho.render", "ddfho.grasp", "ddfho.data.factory", "ddfho.data.synthetic",
          "ddfho.data.obman", "ddfho.data.ho3d", "ddfho.data.mow", "matplotlib",
          "torch.fx.experimental.symbolic_shapes")  # torch.broadcast_shapes imports it (about 0.5 s)

_PROBE = """
import json, sys, threading
{setup}
denied = {denied!r}
print(json.dumps(sorted(m for m in sys.modules if any(m == d or m.startswith(d + ".") for d in denied))))
"""


def _imported(setup: str, denied=DENIED) -> list[str]:
    done = subprocess.run([sys.executable, "-c", _PROBE.format(setup=setup, denied=denied)], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_cli_reconstruct_imports_nothing_on_the_deny_list(make_request, tmp_path):
    request = make_request()
    (tmp_path / "hand.json").write_text(json.dumps(request["hand"]))
    (tmp_path / "cam.json").write_text(json.dumps({"K": request["K"]}))
    argv = ["reconstruct", "--image", request["image"], "--hand", str(tmp_path / "hand.json"), "--camera",
            str(tmp_path / "cam.json"), "--checkpoint", request["checkpoint"], "--quality", "draft", "--quiet",
            "-o", str(tmp_path / "out.glb")]
    setup = f"from ddfho.cli import main\nassert main({argv!r}) == 0"
    assert _imported(setup) == []
    assert (tmp_path / "out.glb").stat().st_size > 0


def test_worker_request_imports_nothing_on_the_deny_list(make_request):
    """What a worker imports to serve a request (the same function the process runs)."""
    request = make_request()
    setup = ("import io\nfrom ddfho.worker.server import Events, ModelCache, serve\n"
             "out = io.StringIO()\n"
             f"assert serve({json.dumps(request)!r}, Events(out), threading.Event(), ModelCache()) == 0, out.getvalue()")
    assert _imported(setup) == []


def test_the_deny_list_catches_an_import():
    """The probe itself: a denied module imported on the way is reported."""
    assert "torch._dynamo" in _imported("import ddfho.model.factory, torch._dynamo")


@pytest.mark.parametrize("name", ["resnet18", "resnet34"])
def test_plain_torch_resnet_is_torchvisions(name):
    """Same seed -> the same parameters and buffers under the same names, and the same
    outputs, as torchvision's builder (checkpoints and encoder_weights files stay valid)."""
    import torchvision

    from ddfho.model.resnet import resnet

    torch.manual_seed(3)
    ours = resnet(name).eval()
    torch.manual_seed(3)
    theirs = getattr(torchvision.models, name)(weights=None).eval()
    a, b = ours.state_dict(), theirs.state_dict()
    assert list(a) == list(b)
    for key in a:
        assert torch.equal(a[key], b[key]), key
    x = torch.rand(2, 3, 64, 64, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        np.testing.assert_allclose(ours(x).numpy(), theirs(x).numpy(), rtol=0, atol=1e-6)

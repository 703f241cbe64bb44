"""Hand detection as a request to a separate process (the Blender add-on's Detect Hand).

Blender has neither torch nor mediapipe, so the add-on runs the detection in the
worker's interpreter, like reconstruction (docs/worker.md), as its own request type:

    <python> -m ddfho.handpose.request  < request.json  > reply.json

Request (JSON on stdin): ``{"image": path, "K": 3x3, "side": "right" | "left" | null,
"hand_box": [x0, y0, x1, y1] | null}``.  Reply (one JSON line on stdout): ``{"ok":
true, "record": <pose file of ddfho.handpose.photo>}`` or ``{"ok": false, "error":
"<one line>"}``.  The client half (:func:`detect_in_subprocess`) imports only the
standard library, so Blender can load it.
"""

from __future__ import annotations

import json
import subprocess
import sys

from ddfho.errors import DdfhoError

#: Seconds a detection may take (the first run builds the hand model's cache).
TIMEOUT_S = 180.0


def detect_in_subprocess(python: str, request: dict, timeout: float = TIMEOUT_S) -> dict:
    """Run one detection request in ``python``; the pose record, or DdfhoError with the
    worker's one-line message."""
    try:
        proc = subprocess.run([python, "-m", "ddfho.handpose.request"], input=json.dumps(request),
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise DdfhoError(f"hand detection took longer than {timeout:.0f} s and was stopped; try a smaller photo "
                         "or a hand box") from None
    except OSError as exc:
        raise DdfhoError(f"cannot start the worker Python {python} for hand detection ({exc}); set the "
                         "add-on's Worker Python preference") from None
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise DdfhoError(f"hand detection failed in {python} (exit {proc.returncode}): {tail}")
    reply = json.loads(lines[-1])
    if not reply.get("ok"):
        raise DdfhoError(reply.get("error", "hand detection failed"))
    return reply["record"]


def serve_one(request: dict) -> dict:
    """Answer one request (in the worker's interpreter)."""
    import numpy as np

    from ddfho.data.transforms import load_rgb
    from ddfho.handpose.photo import pose_record

    try:
        K = np.asarray(request["K"], dtype=np.float64)
        box = request.get("hand_box")
        record = pose_record(load_rgb(request["image"]), K, side=request.get("side"),
                             hand_box=tuple(box) if box else None, k_source="Blender camera")
    except DdfhoError as exc:
        return {"ok": False, "error": str(exc)}
    except (KeyError, TypeError, ValueError) as exc:
        return {"ok": False, "error": f"bad hand detection request ({exc!r})"}
    return {"ok": True, "record": record}


def main() -> int:
    try:
        request = json.loads(sys.stdin.read())
    except json.JSONDecodeError as exc:
        print(json.dumps({"ok": False, "error": f"the hand detection request is not JSON ({exc})"}))
        return 0
    print(json.dumps(serve_one(request)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The ``ddfho worker`` protocol (docs/worker.md): JSON requests in, JSON events out.

A worker serves many requests, one at a time.  It first sends ``ready`` (its pid and
:data:`PROTOCOL_VERSION`); the parent then writes one request per stdin line and
reads one JSON object per stdout line ("events"), each tagged with the request's
``id``.  During a request the parent may send ``{"type": "cancel", "id": ...}``;
closing stdin cancels the running request and ends the worker.

Numpy and the torch-free parts of ddfho only: the client imports this inside
Blender's Python, where torch is not installed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError
from ddfho.hand.pose_file import pose_from_dict
from ddfho.quality import DEFAULT_QUALITY, QUALITIES
from ddfho.recon.inputs import camera_from_dict

#: Bumped whenever requests or events change incompatibly; the client refuses a
#: worker whose ``ready`` event names another version.
PROTOCOL_VERSION = 2
#: Events that end a request: the worker then waits for the next one.
FINAL = ("result", "error", "cancelled")
EVENT_TYPES = ("ready", "started", "progress", *FINAL)
EXIT_OK, EXIT_ERROR, EXIT_CANCELLED = 0, 1, 3

_REQUIRED = ("image", "K", "hand", "output")
_OPTIONAL = {"id": None, "image_size": None, "checkpoint": None, "quality": DEFAULT_QUALITY, "device": "cpu",
             "export": None, "colour": True}


def cancel_message(request_id=None) -> dict:
    """The line that cancels request ``request_id`` (None: whichever is running)."""
    return {"type": "cancel", "id": request_id}


def request_id(data) -> object:
    """The ``id`` of a request (dict or JSON text), or None when it has none or is unreadable."""
    if isinstance(data, (str, bytes)):
        try:
            data = json.loads(data)
        except (json.JSONDecodeError, UnicodeDecodeError):
            return None
    return data.get("id") if isinstance(data, dict) else None


@dataclass(frozen=True)
class Request:
    """A checked request.

    image: the RGB photo's path.  K: (3, 3) float64 intrinsics in pixels (OpenCV:
    x right, y down, z forward).  image_size: (W, H) pixels the K belongs to, checked
    against the image, or None.  hand: as :func:`ddfho.hand.pose_file.read_pose_file`
    returns, in the OpenCV camera frame (metres, radians).  checkpoint: path, or None
    for the default model.  output: the .npz mesh to write.  export: also write the
    mesh here (camera frame; any format ``ddfho reconstruct`` writes), or None.
    colour: give the mesh vertex colours from the photo (stored as "colours" in the .npz).
    id: the parent's tag for the request (any JSON value), repeated in its events.
    """

    image: Path
    K: np.ndarray
    hand: dict
    output: Path
    id: object = None
    image_size: tuple[int, int] | None = None
    checkpoint: Path | None = None
    quality: str = DEFAULT_QUALITY
    device: str = "cpu"
    export: Path | None = None
    colour: bool = True

    def check_image(self, width: int, height: int) -> None:
        """The loaded image (``width`` x ``height`` px) must be the size K is for."""
        if self.image_size is not None:
            camera_from_dict({"K": self.K, "width": self.image_size[0], "height": self.image_size[1]}, width, height,
                             "the request's image_size")


def _path(data: dict, key: str) -> Path:
    value = data[key]
    if not isinstance(value, (str, Path)) or not str(value):
        raise DdfhoError(f"request: '{key}' must be a file path (a non-empty string), got {value!r}")
    return Path(value)


def parse_request(data) -> Request:
    """A :class:`Request` from a JSON object (dict) or its text, with one-line errors."""
    if isinstance(data, (str, bytes)):
        try:
            data = json.loads(data)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DdfhoError(f"the request is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise DdfhoError("the request must be a JSON object")
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise DdfhoError(f"the request lacks {', '.join(map(repr, missing))}; it needs "
                         f"{', '.join(_REQUIRED)} and takes {', '.join(_OPTIONAL)}")
    unknown = sorted(set(data) - set(_REQUIRED) - set(_OPTIONAL))
    if unknown:
        raise DdfhoError(f"the request has unknown entries {unknown}; allowed: "
                         f"{', '.join((*_REQUIRED, *_OPTIONAL))}")
    data = {**_OPTIONAL, **data}
    output = _path(data, "output")
    if output.suffix.lower() != ".npz":
        raise DdfhoError(f"request: 'output' must be a .npz file, got {output.name}")
    size = data["image_size"]
    if size is not None:
        try:
            size = tuple(int(v) for v in size)
        except (TypeError, ValueError):
            size = ()
        if len(size) != 2 or min(size) <= 0:
            raise DdfhoError(f"request: 'image_size' must be [width, height] in pixels, got {data['image_size']!r}")
    if data["quality"] not in QUALITIES:
        raise DdfhoError(f"request: unknown quality {data['quality']!r}; choose one of {', '.join(QUALITIES)}")
    if not isinstance(data["device"], str) or not data["device"]:
        raise DdfhoError(f"request: 'device' must be a torch device name (cpu, cuda, cuda:1, ...), "
                         f"got {data['device']!r}")
    if not isinstance(data["id"], (str, int, type(None))) or isinstance(data["id"], bool):
        raise DdfhoError(f"request: 'id' must be a string or an integer, got {data['id']!r}")
    if not isinstance(data["colour"], bool):
        raise DdfhoError(f"request: 'colour' must be true or false, got {data['colour']!r}")
    return Request(id=data["id"], image=_path(data, "image"), K=camera_from_dict({"K": data["K"]}, 0, 0, "request"),
                   hand=pose_from_dict(data["hand"], "request: 'hand'"), output=output, image_size=size,
                   checkpoint=None if data["checkpoint"] is None else _path(data, "checkpoint"),
                   quality=data["quality"], device=data["device"],
                   export=None if data["export"] is None else _path(data, "export"), colour=data["colour"])


def _plain(value):
    """JSON encoder fallback: numpy arrays and scalars, paths."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def to_line(obj: dict) -> str:
    """One protocol line (request, cancel or event): compact JSON, ASCII, no newline inside."""
    return json.dumps(obj, default=_plain, separators=(",", ":")) + "\n"


def one_line(text: str) -> str:
    """``text`` with its lines joined: event messages are a single line."""
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


def event(kind: str, **fields) -> dict:
    if kind not in EVENT_TYPES:
        raise ValueError(f"unknown event type {kind!r}")
    return {"type": kind, **fields}


def parse_event(line) -> dict | None:
    """The event in one stdout line, or None for anything else (library noise)."""
    if isinstance(line, bytes):
        line = line.decode("utf-8", "replace")
    line = line.strip()
    if not line.startswith("{"):
        return None
    try:
        obj = json.loads(line)
    except json.JSONDecodeError:
        return None
    return obj if isinstance(obj, dict) and obj.get("type") in EVENT_TYPES else None

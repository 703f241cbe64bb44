"""Loader for an official MANO model file (``MANO_RIGHT.pkl``) that the user owns.

MANO is licensed (non-commercial, not redistributable), so ddfho never ships it; a
licensed user points ddfho at their copy and gets MANO's mesh, joints, shape space
and pose correctives behind the same :class:`~ddfho.hand.model.HandModel` interface
as the open hand.

The file is a Python-2 pickle (read with ``encoding='latin1'``) whose arrays are
partly ``chumpy`` objects.  They are read with small stand-in classes, so chumpy
need not be installed, and only numpy / scipy.sparse / chumpy classes may be
constructed by the unpickler: any other class in the file is refused.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError
from ddfho.hand import skeleton
from ddfho.hand.model import HandModel

#: MANO's fingertip vertices (thumb, index, middle, ring, pinky) on its 778-vertex mesh.
MANO_TIP_VERTEX_IDS: tuple[int, ...] = (745, 317, 444, 556, 673)
MANO_NUM_VERTS = 778

_FIX = "pass the MANO_RIGHT.pkl downloaded from the MANO website (mano.is.tue.mpg.de)"


class _ChumpyStandIn:
    """Receives the pickled state of a chumpy object; its array is ``state['x']``."""

    def __init__(self, *args, **kwargs):
        self.state = None

    def __setstate__(self, state):
        self.state = state

    def to_array(self) -> np.ndarray:
        state = self.state
        if isinstance(state, dict) and "x" in state:
            return np.asarray(state["x"])
        raise DdfhoError("the MANO file holds a chumpy expression ddfho cannot evaluate; " + _FIX)


_ALLOWED = {
    ("numpy", "ndarray"), ("numpy", "dtype"), ("numpy.core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "scalar"), ("copy_reg", "_reconstructor"), ("copyreg", "_reconstructor"),
    ("__builtin__", "object"), ("builtins", "object"), ("__builtin__", "set"), ("builtins", "set"),
    ("__builtin__", "frozenset"), ("builtins", "frozenset"),
    ("_codecs", "encode"),  # how protocol-2 pickles written by Python 3 store bytes
}
_SPARSE = {"csc_matrix", "csr_matrix", "coo_matrix"}


class _MANOUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if module.startswith("chumpy"):
            return _ChumpyStandIn
        if module.startswith("scipy.sparse") and name in _SPARSE:
            import scipy.sparse

            return getattr(scipy.sparse, name)
        if (module, name) in _ALLOWED:
            return super().find_class(module, name)
        raise DdfhoError(f"the MANO file asks to construct {module}.{name}, which a MANO model never holds; "
                         f"refusing to load it ({_FIX})")


def _array(raw: dict, key: str, path: Path) -> np.ndarray:
    if key not in raw:
        raise DdfhoError(f"{path} has no '{key}' entry, so it is not a MANO model file; {_FIX}")
    value = raw[key]
    if isinstance(value, _ChumpyStandIn):
        value = value.to_array()
    elif hasattr(value, "toarray"):  # scipy sparse
        value = value.toarray()
    return np.asarray(value)


def read_mano_pickle(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The arrays of a MANO pickle as plain numpy (chumpy and sparse converted)."""
    path = Path(path)
    if not path.is_file():
        raise DdfhoError(f"MANO file not found: {path}; {_FIX}")
    try:
        with open(path, "rb") as fh:
            raw = _MANOUnpickler(fh, encoding="latin1").load()
    except DdfhoError:
        raise
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means a broken file
        raise DdfhoError(f"cannot read MANO file {path} ({type(exc).__name__}: {exc}); it is damaged or not a "
                         f"pickle; {_FIX}") from None
    if not isinstance(raw, dict):
        raise DdfhoError(f"{path} does not hold a MANO model dictionary; {_FIX}")
    keys = ("v_template", "f", "J_regressor", "weights", "kintree_table", "shapedirs", "posedirs")
    out = {k: _array(raw, k, path) for k in keys}
    for k in ("hands_components", "hands_mean"):
        if k in raw:
            out[k] = _array(raw, k, path)
    return out


def _check_shape(a: np.ndarray, shape: tuple, name: str, path: Path) -> None:
    ok = a.ndim == len(shape) and all(s is None or s == n for s, n in zip(shape, a.shape))
    if not ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise DdfhoError(f"{path}: '{name}' has shape {a.shape}, expected {want}; the file is not a MANO hand "
                         f"model; {_FIX}")


def load_mano(path: str | os.PathLike, *, num_betas: int = 10, tip_vertex_ids=None, dtype=None) -> HandModel:
    """A :class:`HandModel` from an official ``MANO_RIGHT.pkl``.

    Args:
        path: the pickle file.
        num_betas: shape coefficients to keep (MANO has 10).
        tip_vertex_ids: 5 fingertip vertex ids (thumb..pinky); default MANO's own
            (only valid for its 778-vertex mesh).
        dtype: torch dtype of the buffers (default float32).
    """
    import torch

    path = Path(path)
    if "left" in path.name.lower():
        raise DdfhoError(f"{path.name} looks like a left-hand MANO file; ddfho models the right hand and mirrors "
                         "left hands at the input (pass MANO_RIGHT.pkl and side='left' on the input)")
    a = read_mano_pickle(path)
    v = a["v_template"].astype(np.float64)
    _check_shape(v, (None, 3), "v_template", path)
    nv = len(v)
    _check_shape(a["f"], (None, 3), "f", path)
    _check_shape(a["weights"], (nv, skeleton.NUM_JOINTS), "weights", path)
    _check_shape(a["J_regressor"], (skeleton.NUM_JOINTS, nv), "J_regressor", path)
    _check_shape(a["shapedirs"], (nv, 3, None), "shapedirs", path)
    _check_shape(a["posedirs"], (nv, 3, 9 * (skeleton.NUM_JOINTS - 1)), "posedirs", path)
    parents = a["kintree_table"].astype(np.int64)[0].copy()
    parents[0] = -1
    if tuple(parents.tolist()) != skeleton.PARENTS:
        raise DdfhoError(f"{path}: kinematic tree {parents.tolist()} is not MANO's hand tree; {_FIX}")
    if a["shapedirs"].shape[2] < num_betas:
        raise DdfhoError(f"{path} has {a['shapedirs'].shape[2]} shape directions, fewer than num_betas={num_betas}")
    if tip_vertex_ids is None:
        if nv != MANO_NUM_VERTS:
            raise DdfhoError(f"{path} has {nv} vertices, not MANO's {MANO_NUM_VERTS}; give tip_vertex_ids "
                             "(5 fingertip vertices: thumb, index, middle, ring, pinky)")
        tip_vertex_ids = MANO_TIP_VERTEX_IDS
    tips = np.asarray(tip_vertex_ids, dtype=np.int64)
    if tips.shape != (skeleton.NUM_TIPS,) or tips.min() < 0 or tips.max() >= nv:
        raise DdfhoError(f"tip_vertex_ids must be 5 vertex ids in [0, {nv}), got {list(tip_vertex_ids)}")

    jreg = a["J_regressor"].astype(np.float64)
    shapedirs = a["shapedirs"][:, :, :num_betas].astype(np.float64)
    model = HandModel(
        name=f"mano:{path.name}",
        v_template=v,
        faces=a["f"].astype(np.int64),
        weights=a["weights"],
        j_template=jreg @ v,
        shapedirs=shapedirs,
        j_shapedirs=np.einsum("jv,vcs->jcs", jreg, shapedirs),
        posedirs=a["posedirs"].reshape(nv * 3, -1).T,
        tip_vertex_ids=tips,
        hands_components=a.get("hands_components"),
        hands_mean=a.get("hands_mean"),
        dtype=dtype or torch.float32,
    )
    return model

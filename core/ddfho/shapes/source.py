"""``ObjectSource``: an indexable, seeded supply of objects for dataset generation."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ddfho.errors import DdfhoError
from ddfho.shapes.categories import CATEGORIES, canonical_category
from ddfho.shapes.object_mesh import ObjectMesh


def _check_index(name: str, value) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 0:
        raise DdfhoError(f"{name} must be a non-negative integer, got {value!r}; pass e.g. 0")
    return int(value)


class ObjectSource:
    """Objects by (index, seed): procedural categories or the meshes of a folder.

    ``get(index, seed)`` is deterministic per pair.  Procedural: the category is
    ``categories[index % len(categories)]`` (requested categories, in
    :data:`CATEGORIES` order) and the instance is seeded with
    ``SeedSequence([seed, index])``.  Folder: the file is
    ``files[index % len(files)]`` (sorted, see :func:`scan_objects`); the same seed
    sequence draws its size if its units need rescaling, and the instance id is the
    file's relative path without suffix, folders joined by "-" ("can/a.obj" -> "can-a").

    Unreadable files: ``get`` raises :class:`DdfhoError` naming the file.  Callers
    either skip on that error, or filter first with :meth:`valid_indices`, which
    reads every file once.

    Args:
        categories: procedural categories (aliases allowed); default all eight.
        directory: a folder of user meshes instead (exclusive with ``categories``).
        category: category of every mesh in ``directory``; default: each file's
            parent-folder name when it names a category.
        up, scale: the folder's up axis and units (:func:`ddfho.shapes.load_object`).
    """

    def __init__(self, categories: Sequence[str] | None = None, *, directory: str | os.PathLike | None = None,
                 category: str | None = None, up: str = "z", scale=None):
        self.up, self.scale = up, scale
        if directory is not None:
            if categories is not None:
                raise DdfhoError("give ObjectSource either categories (procedural) or directory (user meshes), not both")
            from ddfho.shapes.user_mesh import scan_objects

            self.directory = Path(directory)
            self.files = scan_objects(directory)
            self.category = canonical_category(category) if category is not None else None
            self.categories: tuple[str, ...] = ()
        else:
            if isinstance(categories, str):
                categories = [categories]
            wanted = {canonical_category(c) for c in (CATEGORIES if categories is None else categories)}
            if not wanted:
                raise DdfhoError(f"ObjectSource needs at least one category; use some of {', '.join(CATEGORIES)}")
            self.directory = None
            self.files = []
            self.category = None
            self.categories = tuple(c for c in CATEGORIES if c in wanted)

    @classmethod
    def procedural(cls, categories: Sequence[str] | None = None) -> ObjectSource:
        return cls(categories)

    @classmethod
    def from_directory(cls, directory: str | os.PathLike, category: str | None = None, up: str = "z",
                       scale=None) -> ObjectSource:
        return cls(directory=directory, category=category, up=up, scale=scale)

    @property
    def is_procedural(self) -> bool:
        return self.directory is None

    def __len__(self) -> int:
        """Distinct items before indices wrap: files, or categories for procedural sources."""
        return len(self.files) if self.files else len(self.categories)

    def _rng(self, index: int, seed: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([seed, index]))

    def get(self, index: int, seed: int) -> ObjectMesh:
        """The object for (index, seed); see the class docstring."""
        index, seed = _check_index("index", index), _check_index("seed", seed)
        if self.is_procedural:
            from ddfho.shapes.generate import generate

            category = self.categories[index % len(self.categories)]
            return generate(category, self._rng(index, seed), instance_id=f"{category}-s{seed}-i{index}")
        from ddfho.shapes.user_mesh import load_object

        path = self.files[index % len(self.files)]
        obj = load_object(path, category=self.category, rng=self._rng(index, seed), up=self.up, scale=self.scale)
        # unique within the folder: "can/a.obj" -> "can-a" (a file at the top keeps its stem)
        obj.instance_id = "-".join(path.relative_to(self.directory).with_suffix("").parts)
        return obj

    def valid_indices(self) -> list[int]:
        """Indices in ``range(len(self))`` whose object can be read (every one for a
        procedural source).  Reads each file once; nothing is cached."""
        if self.is_procedural:
            return list(range(len(self.categories)))
        from ddfho.shapes.user_mesh import read_mesh

        valid = []
        for i, path in enumerate(self.files):
            try:
                read_mesh(path)
            except DdfhoError:
                continue
            valid.append(i)
        return valid

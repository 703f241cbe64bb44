"""A frozen view of a dataset that is still being rendered.

``ddfho synth`` rewrites a dataset's split files as samples finish, so a training run
beside it would see its splits grow under it, including samples that ``ddfho rays`` has
not yet given the extra ray kinds the config trains on.  A view is a second dataset
folder whose split files are a copy, taken once, of the rendered dataset's; its
``samples/``, ``objects/`` and ``cache/`` are links into the rendered dataset, so nothing
is copied and the samples are the very same files::

    VIEW/dataset.json      the dataset's, plus "view_of" and "view_counts"
    VIEW/splits/*.txt      the dataset's split files when the view was (re)frozen
    VIEW/samples -> ../DATA/samples   (and objects, cache: relative links)

Freezing again (the next time training resumes) copies the grown split files; the
links stay.  A view is only a folder of links and small files: deleting it loses nothing.
"""

from __future__ import annotations

import os
from pathlib import Path

from ddfho.data.sample_format import SPLITS, finished_samples, read_json, read_split, sample_name, write_json
from ddfho.errors import DdfhoError
from ddfho.io_utils import atomic_path

LINKED = ("samples", "objects", "cache")


def freeze_view(data: str | Path, view: str | Path) -> dict[str, int]:
    """Make or refresh ``view`` so that it shows the samples of ``data`` finished now.

    Returns the number of samples per split in the view.  Only samples whose folder is
    complete are listed (the split files of a running render may lag behind, never lead).
    """
    data, view = Path(data).resolve(), Path(view)
    if not (data / "dataset.json").is_file() or not (data / "samples").is_dir():
        raise DdfhoError(f"{data} is not a ddfho synth dataset (no dataset.json or samples/); "
                         "render it with `ddfho synth --out DIR` first")
    if view.resolve() == data:
        raise DdfhoError(f"the view {view} is the dataset itself; choose another folder, e.g. {data}-v")
    view.mkdir(parents=True, exist_ok=True)
    (data / "cache").mkdir(exist_ok=True)
    for name in LINKED:
        link = view / name
        target = Path(os.path.relpath(data / name, view.resolve()))
        if link.is_symlink():
            if (view / os.readlink(link)).resolve() == (data / name).resolve():
                continue
            link.unlink()
        elif link.exists():
            raise DdfhoError(f"{link} is a real folder, not a link into {data}; {view} is not a view, "
                             "choose another folder")
        link.symlink_to(target, target_is_directory=True)
    done = finished_samples(data)
    counts = {}
    for split in SPLITS:
        try:
            ids = [i for i in read_split(data, split) if i in done]
        except DdfhoError:  # no split files yet: nothing has finished
            ids = []
        counts[split] = len(ids)
        with atomic_path(view / "splits" / f"{split}.txt") as tmp:
            tmp.write_text("".join(f"{sample_name(i)}\n" for i in ids))
    meta = read_json(data / "dataset.json")
    meta["view_of"] = str(data)
    meta["view_counts"] = counts
    write_json(view / "dataset.json", meta)
    return counts

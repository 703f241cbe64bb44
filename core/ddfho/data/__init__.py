"""On-disk datasets: ddfho's synthetic sample format (reader and atomic writer), and
torch datasets producing the batch contract (:mod:`ddfho.data.batch`) from it and from
the official ObMan, HO3D and MOW layouts (``docs/datasets.md``).
Format: ``docs/dataset-format.md``.

Public API (import from the submodules, which load torch/trimesh lazily):
``ddfho.data.factory.build_dataset``, ``detect_layout``;
``ddfho.data.synthetic.SyntheticDataset``; ``ddfho.data.obman.ObManDataset``;
``ddfho.data.ho3d.HO3DDataset``; ``ddfho.data.mow.MOWDataset``;
``ddfho.data.items.Record``, ``ItemBuilder``, ``collate``;
``ddfho.data.crop`` and ``ddfho.data.transforms`` (images, crops, colour jitter).
"""

"""Reconstruction in a separate process (``ddfho worker``) and the client that drives it.

The worker (:mod:`~ddfho.worker.server`) runs torch; the client
(:mod:`~ddfho.worker.client`), :mod:`~ddfho.worker.protocol` and
:mod:`~ddfho.worker.discovery` need only numpy, for Blender's Python.  Nothing here
imports ``bpy``.  Protocol: docs/worker.md.
"""

"""Synthetic ObMan-like data: ``ddfho synth``.

Object (:mod:`ddfho.shapes`) -> grasp (:mod:`ddfho.grasp`) -> placement in front of the
camera -> Cycles render (:mod:`ddfho.render`) -> ground-truth DDF rays
(:mod:`ddfho.ddf`) -> one atomically written sample (:mod:`ddfho.data.sample_format`).
"""

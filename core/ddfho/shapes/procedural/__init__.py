"""Procedural builders, one module per category, and the pieces they share.

Each category module has ``build(rng, size) -> trimesh.Trimesh``: a closed solid
whose largest extent is about ``size`` metres, in the category's canonical
orientation (``docs/shapes.md``); :func:`ddfho.shapes.procedural.finish.finish`
then centres it and fixes the size exactly.  Shared pieces: :mod:`.lathe`
(revolved profiles), :mod:`.loft` (stacked sections), :mod:`.implicit` (smooth
unions of distance fields + marching cubes).
"""

from ddfho.shapes.procedural import bottle, bowl, camera, can, cellphone, jar, knife, remote

#: Category name -> ``build(rng, size)``.
BUILDERS = {
    "bottle": bottle.build,
    "bowl": bowl.build,
    "camera": camera.build,
    "can": can.build,
    "cellphone": cellphone.build,
    "jar": jar.build,
    "knife": knife.build,
    "remote": remote.build,
}

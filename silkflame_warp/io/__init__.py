"""Outputs: atomic publishing (:mod:`.publish`), the frame writers (USD, npz), image files, PNG, and the
Blender import; and one input, the layout stage a scene file's ``[emit]`` reads (:mod:`.layout`).

Imports :mod:`silkflame_warp.core` only.
"""

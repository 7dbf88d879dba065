"""The ground floor: parameters, the cloth's topology, stability, memory, scenes and their file keys (with
[emit] as data), and the look.

Imports nothing else of the package (the packaged textures apart).
"""

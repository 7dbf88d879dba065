"""``python -m bench``: the frame-rate study (see :mod:`bench.runner`)."""

from .runner import main

main()

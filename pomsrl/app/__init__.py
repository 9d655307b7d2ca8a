"""The application, the top layer: the command line, the demo and the experiments.

It may import every layer below it (engines and the car-following case study); nothing
imports it except the ``pomsrl`` console script and ``python -m pomsrl``.
"""

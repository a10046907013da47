"""Physics and numerics of collapse: pure functions and frozen dataclasses (numpy, scipy, numba, mpmath).

The core never imports typer, rich, matplotlib or the CLI (a test enforces it).
"""

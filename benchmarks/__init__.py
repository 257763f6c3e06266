"""Benchmarks of the coupled DS (speed, LASA / pose-LASA accuracy, peers); run ``benchmarks/run.py``.

Not part of the installed package: the bench-only dependencies are ``pip install -e .[bench]``.
"""

"""Baseline implementations of the bilateral sample loop, for ``bench/run.py``."""

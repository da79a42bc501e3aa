"""Benchmarks: ``python -m bench [NAME ...]`` runs every ``bench/bench_*.py`` (or the named ones).

Each module exposes ``main() -> None`` that prints its numbers and the ratio against a baseline
measured in the same run.
"""

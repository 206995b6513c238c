"""Helpers shared by the tests: tiny datasets, trained debug models, episode writers.

Importable as ``support.<module>`` (``pytest`` puts ``tests/`` on the path, see pyproject).
"""

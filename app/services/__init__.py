"""Orchestration: load rows, convert API units to SI, call the engine, persist.

This is the only layer of ``app`` that imports :mod:`engine`.
"""

"""The sub-commands of ``pipeline.py``: one module per step, each with ``register(sub)``.

A module adds its parser with ``register`` and sets ``func`` to a function
``(args) -> int`` that calls the library and prints. No physics here.
"""

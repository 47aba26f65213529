"""Experiments that regenerate pages of ``docs/`` (each runnable with ``python -m``)."""

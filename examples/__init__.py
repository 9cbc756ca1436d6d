"""Worked examples (run from the repository root, e.g. ``python -m examples.behaviour_cloning``)."""

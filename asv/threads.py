"""Torch's thread count for a controller's network, set in one place.

The reward network of an NMPC step is one small grid: extra threads add overhead, and on a
busy machine they wait for cores (a step of 265 ms with two threads against 2.1 ms with one,
measured for issue 26). Results also depend on the count, since it changes the order of float
reductions. ``asvdock bench`` runs every worker on one thread; ``asvdock dock`` does the same
unless ``--threads`` asks otherwise.
"""

from __future__ import annotations

import sys


def limit_torch_threads(threads: int = 1) -> None:
    """Set torch's intra-op threads to ``threads``, only if the controller imported torch
    (the expert does not need it, and importing torch costs a second)."""
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != threads:
        torch.set_num_threads(threads)

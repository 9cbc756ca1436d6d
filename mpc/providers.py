"""The NMPC variants in the controller registry: the ``mpc`` entry of the
``asv_docking.controllers`` entry points (pyproject.toml), imported by :mod:`asv.controllers`.

Every shipped variant (:data:`mpc.registry.VARIANTS`) is registered by its name with a factory
``(model=None, **options) -> NmpcController`` (:func:`mpc.controller.make_controller`). This
module sits above both :mod:`mpc.registry` (the specs) and :mod:`mpc.controller` (the
controller, which reads the specs), so neither imports the other back.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from asv.controllers import register
from mpc.controller import make_controller
from mpc.registry import VARIANTS

__all__: list[str] = []


def _factory(name: str) -> Callable[..., Any]:
    def build(model: Any = None, **options: Any):
        return make_controller(name, model=model, **options)

    build.__name__ = f"build_{name.replace('-', '_')}"
    build.__doc__ = f"The registry's {name!r}: {VARIANTS[name].description}."
    return build


for _name in VARIANTS:
    register(_name)(_factory(_name))

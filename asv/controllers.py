"""Controllers by name: one registry that the CLI, the dataset and the benchmark share.

A provider module registers factories with :func:`register`; :func:`build` imports the
providers on first use, so ``build("mpc-learned")`` works without the caller importing
:mod:`mpc`. The providers are announced as entry points of the group :data:`ENTRY_POINTS`
(pyproject.toml's ``[project.entry-points."asv_docking.controllers"]``; Gymnasium finds its
plugins the same way), so this floor names no module of a floor above it; a package of your
own adds its controllers by declaring an entry point there. The entry points are package
metadata: after editing them, reinstall (``pip install -e .``; ``make`` does it when
pyproject.toml changes). A factory takes keyword options (for example ``model=`` a reward
model path) and returns an object with the simulator's controller protocol (see
:mod:`asv.sim`).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from asv.entry_points import announced_modules
from asv.errors import ConfigurationError

#: Entry-point group of the modules that register controllers when imported.
ENTRY_POINTS = "asv_docking.controllers"
#: Further provider modules, imported after the entry points' ones (for code that cannot
#: declare an entry point, such as a test); none in the package.
PROVIDERS: tuple[str, ...] = ()


def provider_modules() -> list[str]:
    """The modules that register controllers: the entry points' (by entry name), then
    :data:`PROVIDERS`, each once (see :func:`asv.entry_points.announced_modules`)."""
    return announced_modules(ENTRY_POINTS, PROVIDERS, "controllers")


_REGISTRY: dict[str, Callable[..., object]] = {}
_loaded = False


def register(name: str) -> Callable[[Callable[..., object]], Callable[..., object]]:
    """Decorator: ``@register("expert")`` on a factory ``(**options) -> controller``."""

    def decorate(factory: Callable[..., object]) -> Callable[..., object]:
        if name in _REGISTRY and _REGISTRY[name] is not factory:
            raise ConfigurationError(f"controller {name!r} is registered twice")
        _REGISTRY[name] = factory
        return factory

    return decorate


def _load_providers() -> None:
    global _loaded
    if not _loaded:
        for module in provider_modules():
            try:
                importlib.import_module(module)
            except ModuleNotFoundError as exc:
                if exc.name != module:  # a provider that exists but fails to import
                    raise
        _loaded = True


def names() -> list[str]:
    """Names of every registered controller, sorted."""
    _load_providers()
    return sorted(_REGISTRY)


def build(name: str, **options) -> object:
    """A new controller by name; unknown names raise with the list of known ones."""
    _load_providers()
    if name not in _REGISTRY:
        raise ConfigurationError(f"unknown controller {name!r}; known: {', '.join(names())}")
    return _REGISTRY[name](**options)


def factory(name: str) -> Callable[..., object]:
    """The registered factory of ``name`` (what defines its controller: see
    :mod:`benchmarks.definitions`); unknown names raise with the list of known ones."""
    _load_providers()
    if name not in _REGISTRY:
        raise ConfigurationError(f"unknown controller {name!r}; known: {', '.join(names())}")
    return _REGISTRY[name]

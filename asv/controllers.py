"""Controllers by name: one registry that the CLI, the dataset and the benchmark share.

A provider module registers factories with :func:`register`; :func:`build` imports the known
providers on first use, so ``build("mpc-learned")`` works without the caller importing
:mod:`mpc`. A factory takes keyword options (for example ``model=`` a reward model path) and
returns an object with the simulator's controller protocol (see :mod:`asv.sim`).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from asv.errors import ConfigurationError

# Modules that register controllers when imported.
PROVIDERS: tuple[str, ...] = ("asv.expert", "mpc.controller", "benchmarks.oracle")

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
        for module in PROVIDERS:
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

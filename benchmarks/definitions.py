"""What defines a benchmark row's episode, as one hash per controller row.

A stored row is reused only while everything that produced it is unchanged (DESIGN.md,
"Honest benchmarks"). The package's code is covered by :func:`benchmarks.store.code_fingerprint`
(a change moves the whole file aside); the command-line settings by the header's settings (a
change is refused). What a user can edit in a file of their own is covered here, per row, so
that an edit reruns exactly the rows it affects:

- the resolved controller spec (a variant file, ``--set`` overrides, or a shipped variant);
- the reward-model file's bytes, for rows whose terms read reward maps;
- the source file of a provider module that registered the row's controller;
- the harbour (every field of a ``--harbour`` file) and the plant condition (every field of a
  ``--conditions`` table or the ``--disturbance`` preset);
- for every row but the expert's, the expert row's definition: its trajectory is the
  reference of the similarity metrics (Fréchet, DTW).
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
from pathlib import Path
from typing import Any

from benchmarks.config import BenchConfig
from benchmarks.records import EXPERT, ORACLE

__all__ = ["file_sha256", "row_definitions", "row_settings", "spec_of", "uses_reward_model"]


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes, read in 1 MiB blocks (a checkpoint can be large)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _plain(obj: Any) -> Any:
    """JSON-ready form of a dataclass tree (tuples as lists, keys sorted when dumped)."""
    return json.loads(json.dumps(dataclasses.asdict(obj), default=str))


def spec_of(config: BenchConfig, name: str):
    """The :class:`~mpc.config.ControllerSpec` row ``name`` runs, or None for a controller
    that is not a spec-based NMPC (expert, oracle, a provider's own code).

    A spec given in ``config.specs`` (a variant file, or a variant with ``--set`` overrides)
    wins over the shipped variant of the same name.
    """
    for spec in config.specs:
        if spec.name == name:
            return spec
    if name in (EXPERT, ORACLE):
        return None
    from mpc.registry import VARIANTS  # noqa: PLC0415 - casadi-heavy; benchmarks is floor 4

    return VARIANTS.get(name)


def uses_reward_model(spec) -> bool:
    """Whether a spec's terms read reward maps (so its episodes depend on ``--model``)."""
    return any(term.build().maps for term in spec.terms)


def _model_part(config: BenchConfig, spec) -> dict:
    """The reward model a spec-based row uses: a checkpoint's hash, or a built-in keyword."""
    from irl.model import default_model_path  # noqa: PLC0415

    key = config.model if config.model is not None else spec.reward_model
    if key in ("handcrafted", "random"):
        return {"model": key}  # built in: covered by the code fingerprint
    path = default_model_path() if key == "default" else Path(key)
    return {"model_sha256": file_sha256(path) if path.is_file() else f"missing:{path}"}


def _provider_part(config: BenchConfig, name: str) -> dict:
    """A registered controller outside the package: its factory's source file, hashed."""
    from asv import controllers  # noqa: PLC0415

    factory = controllers.factory(name)
    part: dict[str, Any] = {"factory": f"{factory.__module__}.{factory.__qualname__}"}
    try:
        source = inspect.getsourcefile(factory)
    except TypeError:  # a builtin or C factory: its name is all there is
        source = None
    if source and Path(source).is_file():
        part["source_sha256"] = file_sha256(source)
    # A provider's controller may read the reward model (``model=``, the shipped one when
    # None): its episodes depend on that file.
    from irl.model import default_model_path  # noqa: PLC0415

    model = Path(config.model) if config.model is not None else default_model_path()
    if model.is_file():
        part["model_sha256"] = file_sha256(model)
    return part


def _controller_part(config: BenchConfig, name: str) -> dict:
    if name == EXPERT:
        return {"controller": EXPERT}
    if name == ORACLE:
        return {"controller": ORACLE, "oracle_config": _plain(config.oracle_config)}
    spec = spec_of(config, name)
    if spec is not None:
        from mpc.config import spec_to_dict  # noqa: PLC0415

        part = {"spec": spec_to_dict(spec)}
        if uses_reward_model(spec):
            part.update(_model_part(config, spec))
        return part
    return _provider_part(config, name)


def _digest(data: dict) -> str:
    text = json.dumps(data, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def row_definitions(config: BenchConfig) -> dict[str, str]:
    """A short hash per row of ``config.rows``: equal hashes, equal episodes (same code).

    Returns
    -------
    dict
        Row name -> 16 hex digits.
    """
    world: dict[str, Any] = {"condition": _plain(config.plant_condition)}
    if config.harbour is not None:
        from asv.harbour_file import spec_to_dict  # noqa: PLC0415

        world["harbour"] = json.loads(json.dumps(spec_to_dict(config.harbour)))
    expert = _digest({**world, **_controller_part(config, EXPERT)})
    out = {EXPERT: expert}
    for name in config.rows:
        if name != EXPERT:
            out[name] = _digest({**world, **_controller_part(config, name), "expert": expert})
    return out


def row_settings(config: BenchConfig) -> dict[str, dict]:
    """The summary's ``row_settings``: per row its definition, where its spec came from
    (``shipped``, ``spec`` for a variant file or overrides, ``code`` for the expert, the
    oracle and providers' controllers), the ``--set`` assignments that apply to it and, for a
    ``spec`` row, the resolved spec itself."""
    from benchmarks.rows import split_override  # noqa: PLC0415

    definitions = row_definitions(config)
    out = {}
    for name in config.rows:
        given = next((s for s in config.specs if s.name == name), None)
        spec = spec_of(config, name)
        entry: dict[str, Any] = {
            "definition": definitions[name],
            "source": "spec" if given is not None else ("shipped" if spec else "code"),
            "overrides": [
                text
                for text in config.overrides
                if split_override(text)[0] in (None, name) and given is not None
            ],
        }
        if given is not None:
            from mpc.config import spec_to_dict  # noqa: PLC0415

            entry["spec"] = spec_to_dict(given)
        out[name] = entry
    return out

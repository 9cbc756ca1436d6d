"""Episodes as MCAP files with Foxglove schemas: open one in Foxglove and scrub through it.

Written with the ``foxglove-sdk`` package (its protobuf-encoded Foxglove schemas, one channel
per topic); every topic is in the ``world`` frame (the harbour's: x east, y north, m) and
stamped with the episode's time from 0 (``log_time`` = ``t`` in ns). Topics, for a run named
``NAME`` (the controller's name, characters other than letters, digits, ``-`` and ``_``
replaced by ``_``):

======================  ========================  =============================================
topic                   schema                    messages
======================  ========================  =============================================
``/harbour``            ``foxglove.SceneUpdate``  1: piers, walls, moored vessels, clutter
                                                  (filled), bays (outlined, the goal green),
                                                  the docking target (an arrow)
``/NAME/pose``          ``foxglove.PoseInFrame``  one per state of the run (heading as a
                                                  quaternion about +z)
``/NAME/tf``            ``foxglove.FrameTransform`` one per state: ``world`` -> ``NAME``
                                                  (follow the vessel in a 3D panel)
``/NAME/hull``          ``foxglove.SceneUpdate``  one per state: the hull's outline
``/NAME/force``         ``foxglove.Vector3``      one per control step: the commanded surge and
                                                  sway force X, Y (N) in the body frame, z = 0
``/NAME/moment``        ``foxglove.Vector3``      one per control step: the yaw moment N (N m)
                                                  as z
``/NAME/force_fraction`` ``foxglove.Vector3``     instead of the two above where only
                                                  ``|X|, |Y|, |N|`` over their limits are known
                                                  (a benchmark row's samples)
``/NAME/reward``        ``foxglove.Grid``         one per reward map the controller kept: the
                                                  learned reward (``float32`` field
                                                  ``reward``) on its vessel-centred grid
======================  ========================  =============================================

``asvdock dock --mcap FILE`` writes the full episode (every state and step, a reward map per
step for the ``mpc-learned`` variants); ``asvdock bench --mcap-dir DIR`` writes one file per
scenario from the rows as the benchmark stores them (the ``trace`` every ``sample_dt`` and the
force samples; no reward maps: run ``dock --index I --mcap`` for one row in full).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from asv.harbour import Scenario, hull_polygon
from asv.vessel import CYBERSHIP_II, VesselParams

WORLD = "world"
#: RGBA of each obstacle kind (piers and walls grey, moored vessels red, clutter amber).
_KIND_COLOURS = {
    "pier": (0.55, 0.55, 0.55, 1.0),
    "wall": (0.30, 0.30, 0.30, 1.0),
    "moored": (0.82, 0.43, 0.43, 1.0),
}
_CLUTTER_COLOUR = (0.85, 0.62, 0.25, 1.0)
_BAY_COLOUR = (0.62, 0.70, 0.78, 1.0)
_GOAL_COLOUR = (0.30, 0.69, 0.31, 1.0)


@dataclass(frozen=True)
class Track:
    """One controller's run, as it is written.

    ``force`` rows are the commanded ``X, Y, N`` (N, N, N m) over each step starting at
    ``force_t``, or, with ``force_kind="applied_fraction"``, ``|X|, |Y|, |N|`` of the applied
    force over the vessel's limits. ``maps`` are ``(t, x_centres (W,), y_centres (H,), reward
    (H, W))`` tuples.
    """

    name: str
    t: np.ndarray  # (M,) s
    eta: np.ndarray  # (M, 3) x, y (m), psi (rad)
    force_t: np.ndarray  # (K,) s
    force: np.ndarray  # (K, 3)
    force_kind: str = "commanded"
    maps: tuple = ()


def track_from_episode(name: str, episode, map_snapshots: Sequence = ()) -> Track:
    """The full run of an :class:`asv.sim.Episode` (with the controller's ``map_snapshots``,
    ``(t, FieldMaps)`` pairs, when it kept them)."""
    cmd = np.asarray(episode.tau_cmd, dtype=float).reshape(-1, 3)
    t = np.asarray(episode.t, dtype=float)
    maps = tuple(
        (float(ts), np.asarray(m.x_centres), np.asarray(m.y_centres), np.asarray(m.reward))
        for ts, m in map_snapshots
    )
    return Track(name, t, np.asarray(episode.eta, dtype=float), t[: len(cmd)], cmd, maps=maps)


def track_from_record(record) -> Track | None:
    """The stored run of a benchmark row (:class:`benchmarks.records.EpisodeRecord`): its
    ``trace`` and the force columns of its ``samples``; None for a row without a trace."""
    trace = record.trace
    if not (isinstance(trace, np.ndarray) and trace.ndim == 2 and trace.shape[1] == 4):
        return None
    samples = record.samples
    if isinstance(samples, np.ndarray) and samples.ndim == 2 and samples.shape == (len(trace), 5):
        force = samples[:, 1:4]
    else:
        force = np.zeros((0, 3))
    t = trace[:, 0]
    return Track(record.controller, t, trace[:, 1:4], t[: len(force)], force, "applied_fraction")


def topic_name(name: str) -> str:
    """``name`` as one topic level: letters, digits, ``-`` and ``_`` (others become ``_``)."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", Path(name).stem if name.endswith(".toml") else name)


def write_episode_mcap(
    path: str | Path,
    scenario: Scenario,
    tracks: Sequence[Track],
    vessel: VesselParams = CYBERSHIP_II,
) -> dict[str, int]:
    """Write ``tracks`` over ``scenario``'s harbour as the MCAP file ``path`` (atomically).

    Returns
    -------
    dict
        Messages written per topic.
    """
    from asv.atomic import atomic_write  # noqa: PLC0415

    counts: dict[str, int] = {}
    atomic_write(path, lambda f: _write(f, scenario, tracks, vessel, counts))
    return counts


def _write(f, scenario: Scenario, tracks: Sequence[Track], vessel, counts: dict) -> None:
    import foxglove  # noqa: PLC0415 - the SDK's native module, only when writing
    from foxglove import channels as ch  # noqa: PLC0415

    context = foxglove.Context()  # this file's own: no other sink sees its messages
    writer = foxglove.open_mcap(f, context=context)
    try:
        scene = ch.SceneUpdateChannel("/harbour", context=context)
        scene.log(_harbour_scene(scenario), log_time=0)
        counts["/harbour"] = 1
        names = _unique([topic_name(t.name) for t in tracks])
        for track, name in zip(tracks, names, strict=True):
            _write_track(ch, context, track, name, vessel, counts)
    finally:
        writer.close()


def _unique(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n}_{seen[n]}")
    return out


def _write_track(ch, context, track: Track, name: str, vessel, counts: dict) -> None:
    from foxglove.messages import (  # noqa: PLC0415
        FrameTransform,
        PoseInFrame,
        SceneEntity,
        SceneUpdate,
        Vector3,
    )

    pose_ch = ch.PoseInFrameChannel(f"/{name}/pose", context=context)
    tf_ch = ch.FrameTransformChannel(f"/{name}/tf", context=context)
    hull_ch = ch.SceneUpdateChannel(f"/{name}/hull", context=context)
    colour = _controller_rgba(track.name)
    for t, pose in zip(track.t, track.eta, strict=True):
        stamp, ns = _timestamp(t), _ns(t)
        pose_ch.log(PoseInFrame(timestamp=stamp, frame_id=WORLD, pose=_pose(pose)), log_time=ns)
        position, rotation = _position_rotation(pose)
        tf_ch.log(
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=WORLD,
                child_frame_id=name,
                translation=position,
                rotation=rotation,
            ),
            log_time=ns,
        )
        hull = hull_polygon(vessel.length, vessel.beam, tuple(map(float, pose)))
        entity = SceneEntity(
            timestamp=stamp,
            frame_id=WORLD,
            id=f"{name}-hull",
            lines=[_outline(hull, colour, 0.03)],
        )
        hull_ch.log(SceneUpdate(entities=[entity]), log_time=ns)
    for topic in (f"/{name}/pose", f"/{name}/tf", f"/{name}/hull"):
        counts[topic] = len(track.t)
    if track.force_kind == "commanded":
        force_ch = ch.Vector3Channel(f"/{name}/force", context=context)
        moment_ch = ch.Vector3Channel(f"/{name}/moment", context=context)
        for t, (fx, fy, mz) in zip(track.force_t, track.force, strict=True):
            force_ch.log(Vector3(x=float(fx), y=float(fy), z=0.0), log_time=_ns(t))
            moment_ch.log(Vector3(x=0.0, y=0.0, z=float(mz)), log_time=_ns(t))
        counts[f"/{name}/force"] = counts[f"/{name}/moment"] = len(track.force)
    else:
        frac_ch = ch.Vector3Channel(f"/{name}/force_fraction", context=context)
        for t, (fx, fy, mz) in zip(track.force_t, track.force, strict=True):
            frac_ch.log(Vector3(x=float(fx), y=float(fy), z=float(mz)), log_time=_ns(t))
        counts[f"/{name}/force_fraction"] = len(track.force)
    if track.maps:
        grid_ch = ch.GridChannel(f"/{name}/reward", context=context)
        for t, xs, ys, reward in track.maps:
            grid_ch.log(_grid(t, xs, ys, reward), log_time=_ns(t))
        counts[f"/{name}/reward"] = len(track.maps)


def _ns(t: float) -> int:
    return int(round(float(t) * 1e9))


def _timestamp(t: float):
    from foxglove.messages import Timestamp  # noqa: PLC0415

    sec, nsec = divmod(_ns(t), 1_000_000_000)
    return Timestamp(sec=int(sec), nsec=int(nsec))


def _position_rotation(eta):
    """The position (z = 0) and the heading as a rotation about +z of a pose x, y, psi."""
    from foxglove.messages import Quaternion, Vector3  # noqa: PLC0415

    half = 0.5 * float(eta[2])
    return (
        Vector3(x=float(eta[0]), y=float(eta[1]), z=0.0),
        Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)),
    )


def _pose(eta):
    from foxglove.messages import Pose  # noqa: PLC0415

    position, orientation = _position_rotation(eta)
    return Pose(position=position, orientation=orientation)


def _color(rgba):
    from foxglove.messages import Color  # noqa: PLC0415

    r, g, b, a = (float(v) for v in rgba)
    return Color(r=r, g=g, b=b, a=a)


def _controller_rgba(name: str) -> tuple[float, float, float, float]:
    from matplotlib.colors import to_rgba  # noqa: PLC0415

    from asv.plotting import controller_colour  # noqa: PLC0415

    return to_rgba(controller_colour(name))


def _outline(polygon, rgba, thickness: float):
    from foxglove.messages import LinePrimitive, LinePrimitiveLineType, Point3  # noqa: PLC0415

    points = [Point3(x=float(x), y=float(y), z=0.01) for x, y in polygon.exterior.coords[:-1]]
    return LinePrimitive(
        type=LinePrimitiveLineType.LineLoop,
        thickness=thickness,
        points=points,
        color=_color(rgba),
    )


def _filled(polygon, rgba):
    """The polygon as a triangle list (shapely's constrained Delaunay triangulation)."""
    import shapely  # noqa: PLC0415
    from foxglove.messages import Point3, TriangleListPrimitive  # noqa: PLC0415

    points = []
    for tri in shapely.constrained_delaunay_triangles(polygon).geoms:
        points += [Point3(x=float(x), y=float(y), z=0.0) for x, y in tri.exterior.coords[:3]]
    return TriangleListPrimitive(points=points, color=_color(rgba))


def _harbour_scene(scenario: Scenario):
    from foxglove.messages import (  # noqa: PLC0415
        ArrowPrimitive,
        SceneEntity,
        SceneUpdate,
        TextPrimitive,
    )

    stamp = _timestamp(0.0)
    entities = []
    for k, o in enumerate(scenario.obstacles):
        rgba = _KIND_COLOURS.get(o.kind, _CLUTTER_COLOUR)
        entities.append(
            SceneEntity(
                timestamp=stamp,
                frame_id=WORLD,
                id=f"obstacle-{k}-{o.kind}",
                triangles=[_filled(o.polygon, rgba)],
                lines=[_outline(o.polygon, rgba, 0.02)],
            )
        )
    for bay in scenario.bays:
        goal = bay.index == scenario.goal_bay
        x, y = bay.polygon.centroid.coords[0]
        text = TextPrimitive(
            pose=_pose((x, y, 0.0)),
            billboard=True,
            font_size=14.0,
            scale_invariant=True,
            color=_color(_GOAL_COLOUR if goal else _BAY_COLOUR),
            text=f"bay {bay.index}" + (" (goal)" if goal else ""),
        )
        entities.append(
            SceneEntity(
                timestamp=stamp,
                frame_id=WORLD,
                id=f"bay-{bay.index}",
                lines=[_outline(bay.polygon, _GOAL_COLOUR if goal else _BAY_COLOUR, 0.03)],
                texts=[text],
            )
        )
    arrow = ArrowPrimitive(
        pose=_pose(scenario.target),
        shaft_length=0.5,
        shaft_diameter=0.05,
        head_length=0.2,
        head_diameter=0.15,
        color=_color(_GOAL_COLOUR),
    )
    entities.append(SceneEntity(timestamp=stamp, frame_id=WORLD, id="target", arrows=[arrow]))
    return SceneUpdate(entities=entities)


def _grid(t: float, xs: np.ndarray, ys: np.ndarray, reward: np.ndarray):
    from foxglove.messages import (  # noqa: PLC0415
        Grid,
        PackedElementField,
        PackedElementFieldNumericType,
        Pose,
        Quaternion,
        Vector2,
        Vector3,
    )

    xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    dx, dy = float(xs[1] - xs[0]), float(ys[1] - ys[0])
    # The grid's pose is its corner: cell (0, 0) spans [x0 - dx/2, x0 + dx/2] (rows along y).
    corner = Pose(
        position=Vector3(x=float(xs[0]) - dx / 2, y=float(ys[0]) - dy / 2, z=0.0),
        orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
    )
    data = np.ascontiguousarray(reward, dtype="<f4")
    return Grid(
        timestamp=_timestamp(t),
        frame_id=WORLD,
        pose=corner,
        column_count=int(data.shape[1]),
        cell_size=Vector2(x=dx, y=dy),
        row_stride=4 * int(data.shape[1]),
        cell_stride=4,
        fields=[
            PackedElementField(name="reward", offset=0, type=PackedElementFieldNumericType.Float32)
        ],
        data=data.tobytes(),
    )


def read_back(path: str | Path) -> dict[str, dict]:
    """Every channel of an MCAP file, decoded with its own schema (the ``mcap`` reader and
    its protobuf decoder): per topic its schema name, encoding and message count.

    Raises whatever the reader raises on a channel without a schema or a message that does
    not decode (so a test sees it).
    """
    from mcap.reader import make_reader  # noqa: PLC0415
    from mcap_protobuf.decoder import DecoderFactory  # noqa: PLC0415

    out: dict[str, dict] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            out[channel.topic] = {
                "schema": None if schema is None else schema.name,
                "encoding": channel.message_encoding,
                "messages": 0,
            }
        for _, channel, _, decoded in reader.iter_decoded_messages():
            entry = out[channel.topic]
            entry["messages"] += 1
            entry.setdefault("first", decoded)
    return out

"""Hand-made bags, good and bad, through asv.logs: every bad log is one line or a documented cut.

The logs are written from an analytic trajectory (east along the waterway, a turn on the spot,
north into bay 0 of the sample harbour, then at rest), so what the importer must return is
known without the importer: the pose at any time, and the command (its number encoded in
the force) over any step.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from asv.cli import main
from asv.errors import ConfigurationError, DatasetError
from asv.harbour_file import harbour_from_data
from asv.logs.importer import ImportConfig, check_harbour, import_bags, import_log
from asv.logs.rosbag_io import (
    WRENCH,
    LogLimits,
    LogTopics,
    OdometryMessage,
    WrenchMessage,
    read_log,
    write_log,
)
from asv.logs.sample import SAMPLE_HARBOUR, START_NS
from asv.untrusted import parse_toml

BAY0 = (1.9, 5.5, math.pi / 2)  # docking target of bay 0 (0.4 m pier + half a 3 m bay; 4 + 1.5)
LEG1, TURN, LEG2, REST = 12.0, 6.0, 14.0, 3.0  # s
Y_LANE = 2.0


def _smooth(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tau = np.clip(tau, 0.0, 1.0)
    return 3 * tau**2 - 2 * tau**3, 6 * tau * (1 - tau)


def truth(t: np.ndarray, x_start: float = -1.0) -> np.ndarray:
    """States (n, 6) x, y, psi, u, v, r of the hand-made docking at times ``t`` (s)."""
    t = np.asarray(t, dtype=float)
    out = np.zeros((len(t), 6))
    s1, d1 = _smooth(t / LEG1)
    s2, d2 = _smooth((t - LEG1) / TURN)
    s3, d3 = _smooth((t - LEG1 - TURN) / LEG2)
    leg1, turn, leg2 = t < LEG1, (t >= LEG1) & (t < LEG1 + TURN), t >= LEG1 + TURN
    out[:, 0] = np.where(leg1, x_start + (BAY0[0] - x_start) * s1, BAY0[0])
    out[:, 1] = np.where(leg2, Y_LANE + (BAY0[1] - Y_LANE) * s3, Y_LANE)
    out[:, 2] = np.where(leg1, 0.0, np.where(turn, math.pi / 2 * s2, math.pi / 2))
    # Body velocities: heading 0 on leg 1 (u = dx/dt), pi/2 on leg 2 (u = dy/dt).
    out[:, 3] = np.where(
        leg1, (BAY0[0] - x_start) * d1 / LEG1, np.where(leg2, (BAY0[1] - Y_LANE) * d3 / LEG2, 0)
    )
    out[:, 5] = np.where(turn, math.pi / 2 * d2 / TURN, 0.0)
    return out


DURATION = LEG1 + TURN + LEG2 + REST


def messages(x_start: float = -1.0, duration: float = DURATION):
    """Odometry at 20 Hz and a command at 10 Hz whose force X is its number / 1000."""
    t_odo = np.arange(0.0, duration + 1e-9, 0.05)
    states = truth(t_odo, x_start)
    odo = [
        OdometryMessage(
            START_NS + int(round(t * 1e9)) + 2_000_000, START_NS + int(round(t * 1e9)), *s
        )
        for t, s in zip(t_odo, states, strict=True)
    ]
    t_cmd = np.arange(0.0, duration + 1e-9, 0.1)
    cmd = [
        WrenchMessage(
            START_NS + int(round(t * 1e9)) + 1_000_000,
            START_NS + int(round(t * 1e9)),
            k / 1000,
            0.1,
            -0.05,
        )
        for k, t in enumerate(t_cmd)
    ]
    return odo, cmd


@pytest.fixture(scope="module")
def harbour():
    return harbour_from_data(parse_toml(SAMPLE_HARBOUR, "sample"), "sample")


def _bag(tmp_path, odo, cmd, name="bag", **topics):
    path = tmp_path / name
    write_log(path, odo, cmd, LogTopics(**topics), storage="mcap")
    return path


def _cut():
    return ImportConfig(on_problem="cut")


def test_hand_made_log_imports(tmp_path, harbour):
    odo, cmd = messages()
    result = import_log(_bag(tmp_path, odo, cmd), harbour, ImportConfig())
    demo = result.demonstration
    assert result.report.outcome == "docked" and result.report.problems == ()
    assert demo.scenario.goal_bay == 0 and result.report.goal_bay == 0
    # Docked once the vessel is within 0.2 m of the target and slow, near the end of leg 2.
    expected = truth(demo.t)
    np.testing.assert_allclose(demo.eta, expected[:, :3], atol=1e-9)
    np.testing.assert_allclose(demo.nu, expected[:, 3:], atol=1e-9)
    assert LEG1 + TURN < demo.t[-1] <= LEG1 + TURN + LEG2
    # The command in effect over step k is command k (its force X is k / 1000).
    np.testing.assert_allclose(demo.tau_cmd[:, 0], np.arange(len(demo.tau_cmd)) / 1000, atol=1e-12)
    np.testing.assert_allclose(demo.tau_cmd[:, 1:], [[0.1, -0.05]] * len(demo.tau_cmd))
    np.testing.assert_allclose(demo.tau, demo.tau_cmd)  # within CyberShip II's limits


def test_plain_wrench_and_sqlite(tmp_path, harbour):
    odo, cmd = messages()
    path = tmp_path / "db"
    write_log(path, odo, cmd, LogTopics(wrench_type=WRENCH), storage="sqlite3")
    demo = import_log(path, harbour, ImportConfig()).demonstration
    # Receive times 1 ms after the true time: still command k over step k.
    np.testing.assert_allclose(demo.tau_cmd[:, 0], np.arange(len(demo.tau_cmd)) / 1000, atol=1e-12)


def test_wrong_message_type(tmp_path, harbour):
    odo, cmd = messages()
    bag = _bag(tmp_path, odo, cmd, odometry="/odom_raw", wrench="/odom")
    with pytest.raises(
        DatasetError, match="topic /odom is geometry_msgs/msg/WrenchStamped, not nav"
    ):
        import_log(bag, harbour, ImportConfig())


def test_missing_topic(tmp_path, harbour):
    odo, cmd = messages()
    bag = _bag(tmp_path, odo, cmd)
    config = ImportConfig(wrench_topic="/thrusters/wrench")
    with pytest.raises(
        DatasetError, match=r"no topic '/thrusters/wrench'; the bag has /cmd_wrench"
    ):
        import_log(bag, harbour, config)


def test_stamps_going_backwards(tmp_path, harbour):
    odo, cmd = messages()
    odo[100], odo[101] = (
        OdometryMessage(odo[100].log_ns, odo[101].stamp_ns, *_values(odo[100])),
        OdometryMessage(odo[101].log_ns, odo[100].stamp_ns, *_values(odo[101])),
    )
    bag = _bag(tmp_path, odo, cmd)
    with pytest.raises(
        DatasetError, match=r"/odom 1 stamps not later than an earlier one at t=5\.00"
    ):
        import_log(bag, harbour, ImportConfig())
    result = import_log(bag, harbour, _cut())
    assert [(p.kind, p.count) for p in result.report.problems] == [("backwards", 1)]
    assert result.report.outcome == "docked"


def _values(m: OdometryMessage):
    return m.x, m.y, m.yaw, m.u, m.v, m.r


def test_all_header_stamps_zero(tmp_path, harbour):
    odo, cmd = messages()
    odo = [OdometryMessage(m.log_ns, 0, *_values(m)) for m in odo]
    bag = _bag(tmp_path, odo, cmd)
    with pytest.raises(DatasetError, match="try --stamps log"):
        import_log(bag, harbour, ImportConfig())
    assert import_log(bag, harbour, ImportConfig(stamps="log")).report.outcome == "docked"


@pytest.mark.parametrize("topic", ["/odom", "/cmd_wrench"])
def test_gap_longer_than_a_second(tmp_path, harbour, topic):
    odo, cmd = messages()
    start, end = START_NS + 10_000_000_000, START_NS + 11_500_000_000
    if topic == "/odom":
        odo = [m for m in odo if not start < m.stamp_ns < end]
    else:
        cmd = [m for m in cmd if not start < m.stamp_ns < end]
    bag = _bag(tmp_path, odo, cmd)
    with pytest.raises(DatasetError, match=f"{topic} 1 gaps longer than 1 s .* at t=10.00 s"):
        import_log(bag, harbour, ImportConfig())
    result = import_log(bag, harbour, _cut())
    assert [p.kind for p in result.report.problems] == ["gap"]
    # The stretch after the gap is kept: it starts at the first message after it.
    assert result.report.cut_s == pytest.approx(11.5, abs=0.11)
    demo = result.demonstration
    np.testing.assert_allclose(demo.eta[0, :2], truth([result.report.cut_s])[0, :2], atol=1e-6)
    assert demo.scenario.spawn == pytest.approx(tuple(demo.eta[0]))


def test_pose_outside_the_harbour(tmp_path, harbour):
    # The log starts 4 m west of the first pier: outside the basin, whose west wall is at
    # x = -2.3 m (end margin 2 m and a 0.3 m wall).
    odo, cmd = messages(x_start=-4.0)
    bag = _bag(tmp_path, odo, cmd)
    with pytest.raises(DatasetError, match=r"poses outside the harbour's bounds \[-2.3, 16.3\]"):
        import_log(bag, harbour, ImportConfig())
    result = import_log(bag, harbour, _cut())
    outside = sum(m.x < -2.3 for m in odo)
    assert [(p.kind, p.count) for p in result.report.problems] == [("outside", outside)]
    assert result.demonstration.eta[0, 0] >= -2.3
    assert result.report.cut_s > 0


def test_outliers(tmp_path, harbour):
    odo, cmd = messages()
    m = odo[200]
    odo[200] = OdometryMessage(m.log_ns, m.stamp_ns, m.x + 3.0, m.y, m.yaw, m.u, m.v, m.r)
    m = odo[300]
    odo[300] = OdometryMessage(m.log_ns, m.stamp_ns, m.x, m.y, m.yaw, 9.0, m.v, m.r)
    w = cmd[50]
    cmd[50] = WrenchMessage(w.log_ns, w.stamp_ns, math.nan, w.force_y, w.torque_z)
    bag = _bag(tmp_path, odo, cmd)
    with pytest.raises(DatasetError, match="outlier|twist beyond|non-finite"):
        import_log(bag, harbour, ImportConfig())
    result = import_log(bag, harbour, _cut())
    kinds = sorted((p.topic, p.detail.split(" with ")[-1][:12]) for p in result.report.problems)
    assert len(kinds) == 3, result.report.problems
    demo = result.demonstration
    # The spike and the fast sample are gone: the trajectory is the true one between the
    # samples around them (linear interpolation over 0.1 s).
    np.testing.assert_allclose(demo.eta[:, :2], truth(demo.t)[:, :2], atol=5e-3)
    # The lost command is held from the one before it.
    assert demo.tau_cmd[50, 0] == pytest.approx(0.049)


def test_never_reaches_the_bay(tmp_path, harbour):
    odo, cmd = messages(duration=LEG1 + TURN + 0.6 * LEG2)
    bag = _bag(tmp_path, odo, cmd, name="short")
    with pytest.raises(DatasetError, match="never docks in any free bay .*bay 0's target"):
        import_log(bag, harbour, ImportConfig())
    with pytest.raises(DatasetError, match="never docks in bay 3"):
        import_log(bag, harbour, ImportConfig(goal_bay=3))
    good = _bag(tmp_path, *messages(), name="good")
    manifest, reports = import_bags([good, bag], tmp_path / "ds", harbour, _cut())
    assert manifest["splits"]["train"]["count"] == 1
    assert manifest["import"]["left_out"] == [str(bag)]
    assert [r.outcome for r in reports] == ["docked", "left out"]


def test_goal_bay_and_harbour_checks(harbour):
    with pytest.raises(ConfigurationError, match="occupied"):
        check_harbour(harbour, ImportConfig(goal_bay=1))
    with pytest.raises(ConfigurationError, match="bays 0-7"):
        check_harbour(harbour, ImportConfig(goal_bay=8))
    free = harbour_from_data({"name": "x"}, "x")  # occupancy drawn per seed: no moment
    with pytest.raises(ConfigurationError, match="give its occupied bays"):
        check_harbour(free, ImportConfig())


# ------------------------------------------------------------------------ damaged files
def test_not_a_bag(tmp_path, harbour):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(np.random.default_rng(0).bytes(4000))
    with pytest.raises(DatasetError, match="junk.mcap: not a readable MCAP"):
        read_log(junk, "/odom", "/cmd_wrench")
    junk_db = tmp_path / "junk.db3"
    junk_db.write_bytes(np.random.default_rng(1).bytes(4000))
    with pytest.raises(DatasetError, match="junk.db3: not a readable rosbag2"):
        read_log(junk_db, "/odom", "/cmd_wrench")
    # A good MCAP file cut in half (a recorder killed mid-write).
    bag = _bag(tmp_path, *messages(duration=5.0))
    whole = (bag / "bag.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: len(whole) // 2])
    with pytest.raises(DatasetError, match="cut.mcap: not a readable"):
        read_log(cut, "/odom", "/cmd_wrench")
    (tmp_path / "dir").mkdir()
    with pytest.raises(DatasetError, match="no metadata.yaml"):
        read_log(tmp_path / "dir", "/odom", "/cmd_wrench")
    with pytest.raises(DatasetError, match="no such bag"):
        read_log(tmp_path / "nope", "/odom", "/cmd_wrench")
    text = tmp_path / "log.txt"
    text.write_text("x")
    with pytest.raises(DatasetError, match="not a bag"):
        read_log(text, "/odom", "/cmd_wrench")


def test_compressed_and_damaged_metadata(tmp_path):
    bag = _bag(tmp_path, *messages(duration=2.0))
    meta = bag / "metadata.yaml"
    text = meta.read_text()
    meta.write_text(text.replace("compression_mode: ''", "compression_mode: file"))
    assert "compression_mode: file" in meta.read_text()
    with pytest.raises(DatasetError, match="compressed rosbag2"):
        read_log(bag, "/odom", "/cmd_wrench")
    meta.write_text("rosbag2_bagfile_information: [")
    with pytest.raises(DatasetError, match="not a rosbag2 metadata file"):
        read_log(bag, "/odom", "/cmd_wrench")
    meta.write_bytes(b"x" * (2 << 20))
    with pytest.raises(DatasetError, match="metadata.yaml"):
        read_log(bag, "/odom", "/cmd_wrench")


def _mcap_with_chunk(path, payload: bytes):
    """An MCAP file (ros2 profile) with one zstd chunk holding ``payload`` as a message."""
    from mcap.writer import CompressionType, Writer

    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD, chunk_size=len(payload) + 4096)
        writer.start(profile="ros2")
        schema = writer.register_schema("nav_msgs/msg/Odometry", "ros2msg", b"")
        channel = writer.register_channel("/odom", "cdr", schema)
        writer.add_message(channel, log_time=1, data=payload, publish_time=1)
        writer.finish()


def test_oversized_and_lying_chunks(tmp_path):
    big = tmp_path / "big.mcap"
    _mcap_with_chunk(big, bytes(2 << 20))
    with pytest.raises(DatasetError, match="an MCAP chunk of 2 MiB, more than 1 MiB"):
        read_log(big, "/odom", "/cmd_wrench", LogLimits(max_chunk_bytes=1 << 20))
    # A chunk whose header claims less than it holds (a decompression bomb in small): found
    # without decompressing more than the claim.
    data = bytearray(big.read_bytes())
    at = data.index(b"\x06", 8)  # the chunk record's opcode (after the header record)
    # opcode, u64 record length, start time, end time, then u64 uncompressed_size, u32 crc.
    struct.pack_into("<QI", data, at + 1 + 8 + 16, 1 << 10, 0)
    liar = tmp_path / "liar.mcap"
    liar.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match="decompresses to more than"):
        read_log(liar, "/odom", "/cmd_wrench")


def test_message_and_duration_limits(tmp_path, harbour):
    bag = _bag(tmp_path, *messages())
    with pytest.raises(DatasetError, match="more than 100"):
        read_log(bag, "/odom", "/cmd_wrench", LogLimits(max_messages=100))
    with pytest.raises(DatasetError, match="the log spans 35 s, more than 10 s"):
        read_log(bag, "/odom", "/cmd_wrench", LogLimits(max_duration_s=10))
    with pytest.raises(DatasetError, match="bytes on /odom"):
        read_log(bag, "/odom", "/cmd_wrench", LogLimits(max_message_bytes=100))
    with pytest.raises(DatasetError, match="MiB of storage"):
        read_log(bag, "/odom", "/cmd_wrench", LogLimits(max_bytes=1000))


# ------------------------------------------------------------------------ the command line
@pytest.fixture()
def places(tmp_path):
    (tmp_path / "harbour.toml").write_text(SAMPLE_HARBOUR)
    odo, cmd = messages()
    good = _bag(tmp_path, odo, cmd, name="good")
    gap = _bag(
        tmp_path, [m for m in odo if not 200 < (m.stamp_ns - START_NS) / 5e7 < 240], cmd, "gap"
    )
    wrong = _bag(tmp_path, odo, cmd, name="wrong", odometry="/odom_raw", wrench="/odom")
    return {"tmp": tmp_path, "good": good, "gap": gap, "wrong": wrong}


BAD_CLI = [
    ("{wrong}", "is geometry_msgs/msg/WrenchStamped"),
    ("{good} --wrench-topic /nope", "no topic '/nope'"),
    ("{gap}", "gaps longer than 1 s"),
    ("{good} --goal-bay 2", "--goal-bay 2 is occupied"),
    ("{good} --goal-bay x", "--goal-bay"),
    ("{good} --origin 1,2", "--origin"),
    ("{good} --origin 40,0,0", "outside the harbour"),
    ("{good} --n-test 2", "--n-test 2"),
    ("{tmp}/none", "no such bag"),
    ("{good} --harbour {tmp}/no.toml", "no.toml"),
    ("{good} --max-gap 0", "--max-gap"),
]


@pytest.mark.parametrize(("args", "message"), BAD_CLI, ids=[m for _, m in BAD_CLI])
def test_cli_bad_logs_are_one_line(places, capsys, args, message):
    argv = ["import", *args.format(**places).split()]
    if "--harbour" not in argv:
        argv += ["--harbour", str(places["tmp"] / "harbour.toml")]
    argv += ["--out", str(places["tmp"] / "ds"), "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("asvdock: error:"), err
    assert message in err[0]
    assert not (places["tmp"] / "ds").exists()


def test_cli_cut_reports_every_cut(places, capsys):
    out = places["tmp"] / "ds"
    argv = ["import", str(places["good"]), str(places["gap"]), "--harbour"]
    argv += [str(places["tmp"] / "harbour.toml"), "--out", str(out), "--on-problem", "cut"]
    argv += ["--n-test", "1", "--json", str(places["tmp"] / "s.json"), "--no-progress"]
    assert main(argv) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith(f"{places['gap']}: cut: /odom 1 gaps longer than 1 s")
    assert (
        "1 train and 1 test demonstrations from 2 bags (0 left out; cuts {'gap': 1})" in lines[-1]
    )
    import json

    summary = json.loads((places["tmp"] / "s.json").read_text())
    assert summary["train"] == summary["test"] == 1 and summary["cuts"] == {"gap": 1}
    assert summary["bags"][1]["problems"][0]["kind"] == "gap"

"""report.html (issue 24): the embedded data, its escaping against hostile text, the per-sample
readout rows, and the page itself in a real browser (headless Chromium through playwright)."""

from __future__ import annotations

import base64
import hashlib
import json
import math
import os
import re
import shutil
import time
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import shapely

from asv.harbour import hull_polygon
from asv.plotting import controller_colour
from asv.vessel import CYBERSHIP_II
from benchmarks import html_report, report
from benchmarks.config import BenchConfig, scenario_of
from benchmarks.docking import episode_samples
from benchmarks.records import EpisodeRecord

# Text that would end the data's <script>, open a comment, inject markup, break a JS string
# (U+2028) or look like a template placeholder, if it were not escaped.
HOSTILE = "</script><script>alert(1)</script><!--<img src=x onerror=alert(2)>&amp;\u2028{{DATA}}"
HOSTILE_ROW = "<img src=x onerror=alert(3)>"
ROWS = ("mpc-learned", HOSTILE_ROW)


def _record(index: int, controller: str, trace, samples=None, **fields) -> EpisodeRecord:
    values = dict(
        scenario=index,
        controller=controller,
        scenario_seed=0,
        goal_bay=0,
        outcome="docked",
        status="docked",
        message="",
        n_steps=len(trace) if trace is not None else 0,
        duration_s=float(trace[-1, 0]) if trace is not None else 0.0,
        time_to_dock_s=float(trace[-1, 0]) if trace is not None else None,
        path_length_m=1.0,
        energy=1.0,
        final_pos_err_m=0.01,
        final_heading_err_deg=1.0,
        min_clearance_m=0.5,
        solver_failures=0,
        frechet_to_expert_m=None,
        dtw_to_expert_m=None,
        trace=trace,
        samples=samples,
    )
    values.update(fields)
    return EpisodeRecord(**values)


def _straight(scenario, duration: float, every: float = 0.5) -> np.ndarray:
    """(M, 4) a trace from the spawn to the target in ``duration`` s: position and heading
    linear in time."""
    t = np.arange(0.0, duration + 1e-9, every)
    start, end = np.asarray(scenario.spawn), np.asarray(scenario.target)
    turn = math.atan2(math.sin(end[2] - start[2]), math.cos(end[2] - start[2]))
    s = t / duration
    return np.column_stack(
        [
            t,
            start[0] + s * (end[0] - start[0]),
            start[1] + s * (end[1] - start[1]),
            start[2] + s * turn,
        ]  # fmt: skip
    )


def _samples_for(scenario, trace) -> np.ndarray:
    """(M, 5): constant speed, forces ramping 0 -> 1 on X, 1 -> 0 on Y, 0.5 on N, clearance."""
    m = len(trace)
    ramp = np.linspace(0.0, 1.0, m)
    speed = np.full(m, 0.25)
    clear = [scenario.clearance(p) for p in trace[:, 1:4]]
    return np.round(np.column_stack([speed, ramp, 1 - ramp, np.full(m, 0.5), clear]), 4)


@pytest.fixture(scope="module")
def run():
    """Two scenarios, three rows (one named with markup, one of old rows without samples),
    and their summary: what write_outputs gets from the runner."""
    config = BenchConfig(scenarios=2, controllers=ROWS, oracle=False)
    records = []
    for index in range(2):
        scenario = scenario_of(config, index)
        for name, duration in (("expert", 20.0), ("mpc-learned", 30.0), (HOSTILE_ROW, 25.0)):
            trace = _straight(scenario, duration)
            samples = None if name == "mpc-learned" else _samples_for(scenario, trace)
            message = HOSTILE if name == HOSTILE_ROW else ""
            records.append(_record(index, name, trace, samples, message=message))
    summary = report.summarise(records, config)
    return config, records, summary


def _data_of(page: str) -> dict:
    """The JSON of the page's data element, found as a browser's tokenizer finds it."""
    scripts = _scripts(page)
    return json.loads(next(text for attrs, text in scripts if attrs.get("id") == "replay-data"))


class _ScriptParser(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.scripts: list[tuple[dict, str]] = []
        self.tags: list[str] = []
        self._open: dict | None = None

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        if tag == "script":
            self._open, self._text = dict(attrs), []

    def handle_data(self, data):
        if self._open is not None:
            self._text.append(data)

    def handle_endtag(self, tag):
        if tag == "script" and self._open is not None:
            self.scripts.append((self._open, "".join(self._text)))
            self._open = None


def _scripts(page: str) -> list[tuple[dict, str]]:
    parser = _ScriptParser()
    parser.feed(page)
    return parser.scripts


# ------------------------------------------------------------------------- embedded data
def test_embedded_json_parses_back_whatever_the_text():
    data = {"name": HOSTILE, "nested": [{"k": "</SCRIPT >", "n": 1.5}, None], "u": "\u2029é"}
    page = html_report.render(data)
    assert _data_of(page) == data
    # Only the page's own two scripts: the hostile text opened none and closed none early.
    assert [attrs.get("id") for attrs, _ in _scripts(page)] == ["replay-data", None]
    assert len(re.findall(r"</script", page, flags=re.IGNORECASE)) == 2
    assert "<!--" not in page and "<img" not in page.lower()
    assert page.isascii()  # U+2028 and every non-ASCII character escaped


def test_embed_refuses_nan():
    with pytest.raises(ValueError):
        html_report.embed_json({"x": math.nan})


def test_the_page_asks_for_nothing_outside_itself(run):
    page = html_report.render(html_report.page_data(run[2], run[1], run[0]))
    # Outside the data (inert JSON, where a hostile name may spell "src="), no address at all.
    data = next(text for attrs, text in _scripts(page) if attrs.get("id") == "replay-data")
    markup = page.replace(data, "")
    assert not re.search(r"https?:|//[a-z]|\bsrc\s*=|\bhref\s*=|@import|url\(", markup, re.I)
    csp = re.search(r'http-equiv="Content-Security-Policy" content="([^"]+)"', page).group(1)
    assert "default-src 'none'" in csp
    # The inline script is allowed by its hash, and nothing else is.
    code = next(text for attrs, text in _scripts(page) if "id" not in attrs)
    digest = base64.b64encode(hashlib.sha256(code.encode()).digest()).decode()
    assert f"script-src 'sha256-{digest}'" in csp
    # The JS never parses markup from strings.
    js = (Path(html_report.__file__).parent / "replay" / "replay.js").read_text()
    assert not re.search(r"innerHTML|outerHTML|insertAdjacentHTML|document\.write|eval\(", js)


def test_page_data_carries_every_episode_in_table_order(run):
    config, records, summary = run
    data = html_report.page_data(summary, records, config)
    assert data["version"] == html_report.DATA_VERSION
    assert [c["name"] for c in data["controllers"]] == ["expert", *ROWS]
    assert [c["colour"] for c in data["controllers"]] == [
        controller_colour(n) for n in ("expert", *ROWS)
    ]
    assert data["force_limits"] == list(CYBERSHIP_II.tau_max)
    assert [s["index"] for s in data["scenarios"]] == [0, 1]
    for sc, index in zip(data["scenarios"], (0, 1), strict=True):
        scenario = scenario_of(config, index)
        assert sc["seed"] == scenario.seed and sc["goal_bay"] == scenario.goal_bay
        assert sc["target"] == pytest.approx(scenario.target, abs=1e-3)
        assert len(sc["obstacles"]) == len(scenario.obstacles)
        # Each obstacle's outline, as drawn, has the shapely polygon's area.
        for drawn, obstacle in zip(sc["obstacles"], scenario.obstacles, strict=True):
            area = shapely.Polygon(drawn["rings"][0], drawn["rings"][1:]).area
            assert area == pytest.approx(obstacle.polygon.area, rel=1e-3)
        assert [e["controller"] for e in sc["episodes"]] == ["expert", *ROWS]
        by_name = {r.controller: r for r in records if r.scenario == index}
        for ep in sc["episodes"]:
            rec = by_name[ep["controller"]]
            assert np.column_stack([ep["t"], ep["x"], ep["y"], ep["psi"]]) == pytest.approx(
                rec.trace, abs=1e-3
            )
            if rec.samples is None:  # a row written before samples existed
                assert ep["samples"] is None
            else:
                assert ep["samples"]["speed"] == pytest.approx(rec.samples[:, 0], abs=1e-3)
                assert np.transpose(ep["samples"]["force"]) == pytest.approx(
                    rec.samples[:, 1:4], abs=1e-3
                )
                assert ep["samples"]["clearance"] == pytest.approx(rec.samples[:, 4], abs=1e-3)
    hostile = data["scenarios"][0]["episodes"][2]
    assert hostile["message"] == HOSTILE[: html_report.MAX_MESSAGE]
    assert data["table"]["rows"][2][0] == HOSTILE_ROW
    assert data["table"]["rows"][1][2] == "100 %"


def test_long_episodes_are_thinned_and_bad_rows_kept_out(run):
    config = run[0]
    scenario = scenario_of(config, 0)
    trace = _straight(scenario, 400.0)  # 801 samples
    ep = html_report.episode_data(_record(0, "expert", trace, _samples_for(scenario, trace)), 100)
    assert len(ep["t"]) == len(ep["samples"]["speed"]) == 100
    assert ep["t"][0] == 0.0 and ep["t"][-1] == 400.0  # the start and the end are kept
    assert np.all(np.diff(ep["t"]) > 0)
    # A malformed trace (a hand-edited results file) is no trajectory; samples that do not
    # match the trace are none; an error row has neither.
    bad = html_report.episode_data(_record(0, "x", trace[:, :3]))
    assert bad["t"] == [] and bad["samples"] is None
    short = html_report.episode_data(_record(0, "x", trace, _samples_for(scenario, trace)[:5]))
    assert len(short["t"]) == html_report.MAX_SAMPLES and short["samples"] is None
    none = html_report.episode_data(_record(0, "x", None, outcome="runner_error"))
    assert none["t"] == [] and none["time_to_dock_s"] is None
    # A non-finite pose becomes null (JSON has no NaN), not an error.
    nan_trace = trace[:10].copy()
    nan_trace[3, 1] = np.inf
    assert html_report.episode_data(_record(0, "x", nan_trace))["x"][3] is None


def test_write_outputs_writes_the_page_beside_report_md(run, tmp_path):
    config, records, summary = run
    summary = json.loads(json.dumps(summary))  # the module fixture's stays untouched
    report.write_outputs(tmp_path, summary, records, config, figures=False)
    page = Path(summary["files"]["report_html"])
    assert page == tmp_path / "report.html" and (tmp_path / "report.md").exists()
    data = _data_of(page.read_text())
    assert len(data["scenarios"]) == 2
    assert json.loads((tmp_path / "summary.json").read_text())["files"]["report_html"] == str(page)
    # 2 scenarios x 3 rows of 20-30 s: well under 100 kB.
    assert page.stat().st_size < 100_000


# ----------------------------------------------------------------- samples of an episode
def test_episode_samples_against_hand_computed_values():
    scenario = scenario_of(BenchConfig(scenarios=1), 0)
    n = 21  # 2 s at 0.1 s
    t = np.arange(n) * 0.1
    eta = np.tile(np.asarray(scenario.spawn, dtype=float), (n, 1))
    eta[:, 0] += np.linspace(0.0, 1.0, n)  # 1 m east over the episode
    nu = np.column_stack([np.full(n, 0.3), np.full(n, -0.4), np.zeros(n)])  # 0.5 m/s
    tau = np.column_stack([np.linspace(-2.0, 2.0, n - 1), np.full(n - 1, 0.75), np.zeros(n - 1)])
    episode = SimpleNamespace(t=t, eta=eta, nu=nu, tau=tau)
    samples = episode_samples(scenario, episode, 0.5)
    picked = [0, 5, 10, 15, 20]  # every 0.5 s, and the last state (the last step's force)
    assert samples.shape == (5, 5)
    assert samples[:, 0] == pytest.approx(0.5)
    limits = np.asarray(CYBERSHIP_II.tau_max)
    force_index = [0, 5, 10, 15, 19]
    assert samples[:, 1:4] == pytest.approx(np.abs(tau[force_index]) / limits, abs=1e-4)
    assert samples[0, 1] == pytest.approx(1.0)  # -2 N against the 2 N limit: saturated
    union = shapely.union_all([o.polygon for o in scenario.obstacles])
    expected = [
        hull_polygon(scenario.vessel_length, scenario.vessel_beam, tuple(eta[k])).distance(union)
        for k in picked
    ]
    assert samples[:, 4] == pytest.approx(expected, abs=1e-4)
    # A planner failure: the spawn alone, no force applied.
    lone = SimpleNamespace(t=t[:1], eta=eta[:1], nu=nu[:1], tau=np.zeros((0, 3)))
    assert episode_samples(scenario, lone, 0.5)[0, 1:4] == pytest.approx([0.0, 0.0, 0.0])


def test_rows_with_samples_round_trip_and_old_rows_load():
    trace = np.array([[0.0, 1.0, 2.0, 0.1], [0.5, 1.1, 2.0, 0.1]])
    samples = np.array([[0.1, 0.2, 0.3, 0.4, 0.5], [0.0, 1.0, 0.0, 0.0, 0.25]])
    row = _record(0, "expert", trace, samples)
    back = EpisodeRecord.from_dict(json.loads(json.dumps(row.to_dict())))
    assert back.samples == pytest.approx(samples)
    assert "samples" not in row.scalars()
    old = row.to_dict()
    del old["samples"]
    assert EpisodeRecord.from_dict(old).samples is None


# ------------------------------------------------------------------------- in a browser
def _chromium() -> str | None:
    """The Chromium to drive: $ASV_CHROMIUM when set (another build, or none: ``""``), else
    ``chromium`` on the PATH or Debian's /usr/bin/chromium."""
    if "ASV_CHROMIUM" in os.environ:
        candidates = [os.environ["ASV_CHROMIUM"]]
    else:
        candidates = [shutil.which("chromium"), "/usr/bin/chromium"]
    return next((c for c in candidates if c and os.access(c, os.X_OK)), None)


#: The flags of a machine without network: without the background-networking ones Chromium
#: waits on connections it cannot make.
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _rgb(hex_colour: str) -> tuple[int, int, int]:
    return tuple(int(hex_colour[k : k + 2], 16) for k in (1, 3, 5))


@pytest.fixture(scope="module")
def browser_page(run, tmp_path_factory):
    """The page of :func:`run` open in headless Chromium, with every console message and
    page error collected (skipped, with one line saying why, where there is no Chromium)."""
    executable = _chromium()
    if executable is None:
        pytest.skip("browser test of report.html skipped: no Chromium (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("browser test of report.html skipped: playwright not installed ('.[dev]')")
    config, records, summary = run
    path = html_report.write_html(
        tmp_path_factory.mktemp("html") / "report.html", summary, records, config
    )
    messages: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            # (kind, text): console errors and warnings, page errors, alerts, requests.
            page.on("console", lambda m: messages.append((m.type, m.text)))
            page.on("pageerror", lambda e: messages.append(("error", f"page error: {e}")))
            page.on("dialog", lambda d: (messages.append(("error", d.message)), d.dismiss()))
            page.on(
                "request", lambda r: r.url.startswith("file:") or messages.append(("error", r.url))
            )
            page.goto(path.as_uri())
            page.wait_for_selector("body[data-ready='1']", timeout=10_000)
            yield page, messages, path
        finally:
            browser.close()


def _set_time(page, t: float) -> None:
    page.eval_on_selector(
        "#time", "(e, t) => { e.value = String(t); e.dispatchEvent(new Event('input')); }", t
    )


def _pixel(page, panel: int, px: float, py: float) -> tuple[int, int, int]:
    return tuple(
        page.evaluate(
            """([i, x, y]) => Array.from(document.querySelectorAll('#panels canvas')[i]
                .getContext('2d').getImageData(Math.floor(x), Math.floor(y), 1, 1).data)
                .slice(0, 3)""",
            [panel, px, py],
        )
    )


@pytest.mark.slow
def test_the_page_replays_in_chromium(browser_page, run, tmp_path):
    start = time.perf_counter()
    page, messages, _ = browser_page
    config, records, _ = run
    traces = {r.controller: r.trace for r in records if r.scenario == 0}
    assert messages == []  # on load: no console message at all, no request, no alert
    # Markup in a name and a message stays text: shown, never an element.
    assert HOSTILE_ROW in page.inner_text("#toggles")
    assert page.evaluate("document.querySelectorAll('img, iframe, object').length") == 0
    assert page.locator("#panels canvas").count() == 3
    assert page.locator("#summary tbody tr").count() == 3

    # The slider at a sample's time puts every vessel on its recorded pose; between two
    # samples, on the straight line between them.
    for t, k in ((7.0, 14), (13.25, None)):
        _set_time(page, t)
        drawn = {d["controller"]: d for d in page.evaluate("window.replay.drawn()")}
        assert set(drawn) == set(traces)
        for name, trace in traces.items():
            expected = (
                trace[k, 1:4]
                if k is not None
                else [np.interp(t, trace[:, 0], trace[:, c]) for c in (1, 2, 3)]
            )
            d = drawn[name]
            assert [d["x"], d["y"], d["psi"]] == pytest.approx(expected, abs=2e-3)
            # ... and the hull is painted there, in the controller's colour.
            assert _pixel(page, d["panel"], d["px"], d["py"]) == _rgb(controller_colour(name))
    assert page.evaluate("window.replay.state().t") == pytest.approx(13.25)
    # The readout at that time: the hostile row's speed and force ramp, and no samples for
    # the row written before they existed.
    cells = page.locator("#readout tbody tr").nth(2).locator("td").all_inner_texts()
    ramp = 13.25 / 25.0  # its X force ramps 0 -> 100 % over its 25 s
    assert cells[2] == "0.250" and cells[3].strip() == f"{100 * ramp:.0f} %"
    assert page.locator("#readout tbody tr").nth(1).locator("td").nth(2).inner_text() == "-"
    # Past an episode's end its vessel stays where it ended, marked as ended.
    _set_time(page, 22.0)
    expert = next(d for d in page.evaluate("window.replay.drawn()") if d["controller"] == "expert")
    assert [expert["x"], expert["y"]] == pytest.approx(traces["expert"][-1, 1:3], abs=2e-3)
    assert "ended" in page.locator("#readout tbody tr").first.inner_text()

    # A toggle hides a controller (panel, hull and readout) and shows it again.
    box = page.locator("#toggles input").nth(1)
    box.uncheck()
    assert page.locator("#panels canvas").count() == 2
    assert "mpc-learned" not in {d["controller"] for d in page.evaluate("window.replay.drawn()")}
    assert page.locator("#readout tbody tr").count() == 2
    box.check()
    assert page.locator("#panels canvas").count() == 3

    # Play moves time on at the chosen speed; pause holds it.
    _set_time(page, 1.0)
    page.select_option("#speed", "4")
    page.click("#play")
    page.wait_for_timeout(400)
    page.click("#play")
    held = page.evaluate("window.replay.state()")
    assert not held["playing"] and 1.5 < held["t"] < 10.0
    page.wait_for_timeout(150)
    assert page.evaluate("window.replay.state().t") == held["t"]

    # The picker changes the scenario (time back to 0); the overlaid view draws all in one.
    page.select_option("#scenario", "1")
    state = page.evaluate("window.replay.state()")
    assert state["scenario"] == 1 and state["t"] == 0
    first = next(r for r in records if r.scenario == 1 and r.controller == "expert").trace[0]
    expert = next(d for d in page.evaluate("window.replay.drawn()") if d["controller"] == "expert")
    assert [expert["x"], expert["y"]] == pytest.approx(first[1:3], abs=2e-3)
    page.select_option("#layout", "overlay")
    assert page.locator("#panels canvas").count() == 1
    assert {d["panel"] for d in page.evaluate("window.replay.drawn()")} == {0}
    page.select_option("#layout", "side")
    page.select_option("#scenario", "0")
    _set_time(page, 12.0)

    # The screenshot: written, and looked at (every controller's colour is on it).
    shot = tmp_path / "report_html.png"
    page.screenshot(path=str(shot), full_page=True)
    from PIL import Image

    pixels = np.asarray(Image.open(shot).convert("RGB")).reshape(-1, 3)
    for name in ("expert", *ROWS):
        assert np.all(pixels == _rgb(controller_colour(name)), axis=1).sum() > 50, name
    # No error since (the test's own pixel reads make Chromium warn about readbacks).
    assert [text for kind, text in messages if kind == "error"] == []
    assert time.perf_counter() - start < 20.0

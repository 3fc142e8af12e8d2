"""A rollout in a notebook: Rollout._repr_html_ shows the summary and an inline, offline replay (issue 19)."""

import html
import re

import numpy as np
import pytest

from softtip_pin.sim.rollout import Rollout
from softtip_pin.sim.scenario import PAPER, run_scenario
from softtip_pin.studies.metrics import summarize

pytestmark = pytest.mark.viz


@pytest.fixture(scope="module")
def rollout():
    return run_scenario(PAPER.with_(duration=1.0), "mifrenn")


def _srcdoc(page: str) -> str:
    m = re.search(r'<iframe srcdoc="([^"]*)"', page)
    assert m, "no inline replay"
    return html.unescape(m.group(1))


def test_the_notebook_view_has_the_summary_and_an_offline_replay(rollout):
    page = rollout._repr_html_()
    s = summarize(rollout)
    assert "<table>" in page and ">mifrenn<" in page and ">paper<" in page
    assert f"{s['final_e_n']:.3g} N" in page  # the numbers are metrics.summarize's, not recomputed
    inner = _srcdoc(page)
    assert "MeshCat" in inner and inner.count("handle_command") > 10  # meshcat inlined, the scene's commands
    assert "softtip-clock" in inner  # the replay of softtip run's rollout.html
    # offline: no script, style or image is loaded from anywhere
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", inner)
    assert "sandbox='allow-scripts'" in page  # the replay cannot reach the notebook's page


def test_without_softtip_viz_the_one_line_summary_shows(rollout, monkeypatch):
    import importlib.metadata as md

    monkeypatch.setattr(md, "entry_points", lambda **kw: [])
    page = rollout._repr_html_()
    assert page.startswith("<pre>Rollout(arm3, mifrenn") and "softtip_viz is not installed" in page


def test_a_failing_view_still_shows_the_rollout_and_why(rollout, monkeypatch):
    import importlib.metadata as md

    class Broken:
        def load(self):
            def view(r):
                raise RuntimeError("no WebGL today")

            return view

    monkeypatch.setattr(md, "entry_points", lambda **kw: [Broken()])
    page = rollout._repr_html_()
    assert "<pre>Rollout(" in page and "RuntimeError: no WebGL today" in page


def test_text_from_the_rollout_is_escaped(rollout):
    r = rollout.truncated(len(rollout))
    r.success, r.message = False, "<script>alert(1)</script>"
    page = r._repr_html_()
    assert "<script>alert(1)" not in page.split("<iframe")[0] and "&lt;script&gt;alert(1)" in page


def test_an_empty_rollout_shows_its_summary_without_a_replay(rollout):
    r = rollout.truncated(1)
    page = r._repr_html_()
    assert "1 over 0 s" in page and "<iframe" not in page
    assert isinstance(r, Rollout) and np.isfinite(r.t[0])


@pytest.mark.browser
@pytest.mark.slow
def test_the_replay_renders_in_headless_chromium(rollout, tmp_path):
    from cdp import Chrome, chromium

    if chromium() is None:
        pytest.skip("needs Debian's chromium: apt-get install chromium")
    from PIL import Image

    path = tmp_path / "cell.html"
    path.write_text("<!DOCTYPE html><meta charset='utf-8'><body>" + rollout._repr_html_() + "</body>", "utf-8")
    with Chrome(1000, 800) as c:
        c.navigate(path.as_uri())
        c.pump(4.0)
        top = c.evaluate("document.querySelector('iframe').getBoundingClientRect().top")
        png = c.screenshot(tmp_path / "cell.png")
        assert not c.exceptions, c.exceptions
    import io

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)
    scene = img[int(top) + 40:, 20:-20]
    # the scene, not an empty frame: meshcat's sky is a vertical gradient (each row one colour); the robot,
    # the plane and the arrows are what differs from their row's median
    off_row = np.abs(scene - np.median(scene, axis=1, keepdims=True)).max(axis=2) > 40
    assert off_row.mean() > 0.03, off_row.mean()

"""Outputs that say what happened (issue 25, item 6): explore on a plane, a traverse's criterion, compare's labels
and figure, the stability and sweep figures' layout, the bench's one target."""

import math

import numpy as np
import pytest

from softtip_pin.sim import kernel
from softtip_pin.sim.scenario import CONTOUR, EXPLORE, run_scenario
from softtip_pin.studies.contour import (
    TRAVERSE_BAND,
    contour_summary,
    fit_plane,
    recover_contact_points,
    traverse_held,
    traverse_mask,
)

needs_kernel = pytest.mark.skipif(not kernel.available(), reason="compiled kernel unavailable")


def _agg():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# --- 1. explore on a plane: a flat fit, no "true radius" ---------------------------------------------------------

def test_fit_plane_recovers_a_known_tilt_and_height(rng):
    """Points on the line z = h + x tan(a) (in the x-z plane) with noise: the fitted normal is (-sin a, 0, cos a)."""
    a, h = 0.02, 3e-4
    x = np.linspace(0.5, 0.6, 400)
    P = np.column_stack([x, np.zeros_like(x), h + x * math.tan(a) + 1e-6 * rng.standard_normal(len(x))])
    fit = fit_plane(P, (0.0, 0.0, 1.0))
    n = np.asarray(fit["normal"])
    assert n == pytest.approx([-math.sin(a), 0.0, math.cos(a)], abs=1e-4)
    assert fit["rms"] == pytest.approx(1e-6, rel=0.2)
    # signed to agree with the true normal, whatever the points' order
    assert np.asarray(fit_plane(P[::-1], (0.0, 0.0, -1.0))["normal"]) @ n < 0


@pytest.fixture(scope="module")
def explore_run():
    if not kernel.available():
        pytest.skip("compiled kernel unavailable")
    return run_scenario(EXPLORE, "mifrenn")


@needs_kernel
def test_explore_on_a_plane_reports_a_flat_fit_not_a_radius(explore_run, arm):
    r = explore_run
    assert r.meta["surface"]["kind"] == "plane"
    c = contour_summary(r, arm, EXPLORE.nominal.radius, EXPLORE.nominal.young_modulus)
    assert "true_radius" not in c and "recovered_radius" not in c  # a plane has none
    assert c["fit"] == "plane" and c["true_curvature"] == 0.0
    # the truth, independently: the recovered points' heights above z = 0 (the scenario's plane) and their slope
    pts, _ = recover_contact_points(r, arm, EXPLORE.nominal.radius, EXPLORE.nominal.young_modulus,
                                    traverse_mask(r) & r.contact)
    slope, height = np.polyfit(pts[:, 0] - pts[:, 0].mean(), pts[:, 2], 1)
    assert c["recovered_tilt"] == pytest.approx(abs(math.atan(slope)), rel=1e-3, abs=1e-9)
    assert c["recovered_offset"] == pytest.approx(height, abs=1e-9)
    assert c["recovered_tilt"] < 1e-3 and abs(c["recovered_offset"]) < 5e-5  # flat, on the plane
    # a curvature far below the tip's own (1/r = 67 /m): flat to the recovery's accuracy
    assert c["recovered_curvature"] < 0.1 / EXPLORE.nominal.radius


@needs_kernel
def test_explore_summary_table_names_no_radius(explore_run, arm):
    from softtip_pin.cli.run import _summary_rows
    from softtip_pin.studies.metrics import summarize

    r = explore_run
    s = summarize(r)
    s["contour"] = contour_summary(r, arm, EXPLORE.nominal.radius, EXPLORE.nominal.young_modulus)
    text = "\n".join(f"{k}  {v}" for k, v in _summary_rows(s))
    assert "radius" not in text and "true 0 mm" not in text
    assert "fitted plane" in text and "tilt" in text and "against the true plane" in text
    assert "traverse held" in text


@needs_kernel
def test_explore_contour_png_draws_the_true_plane_and_fills_the_canvas(explore_run, arm, tmp_path, monkeypatch):
    import softtip_viz.figures as figs

    plt = _agg()
    r = explore_run
    block = contour_summary(r, arm, EXPLORE.nominal.radius, EXPLORE.nominal.young_modulus)
    pts, _ = recover_contact_points(r, arm, EXPLORE.nominal.radius, EXPLORE.nominal.young_modulus,
                                    traverse_mask(r) & r.contact)
    kept = {}
    monkeypatch.setattr(figs, "_save", lambda fig, path: kept.setdefault("fig", fig) and path)
    figs.plot_contour(r, pts, block, tmp_path / "contour.png")
    fig = kept["fig"]
    ax = fig.axes[0]
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert any(lab.startswith("true surface") for lab in labels), labels
    assert any(lab.startswith("fitted plane") for lab in labels), labels
    fig.canvas.draw()
    box = ax.get_window_extent()
    W, H = fig.canvas.get_width_height()
    assert box.height > 0.6 * H and box.width > 0.7 * W  # not a strip across a blank canvas
    # the recovered points span most of the axes' height (heights magnified, not an equal-aspect line)
    y0, y1 = ax.get_ylim()
    z = (pts[:, 2] - 0.0) * 1e3
    assert (z.max() - z.min()) > 0.5 * (y1 - y0)
    plt.close(fig)


@needs_kernel
def test_cli_explore_summary_json_has_no_radius(tmp_path):
    import json
    import subprocess
    import sys

    out = tmp_path / "e"
    res = subprocess.run([sys.executable, "-m", "softtip_pin", "run", "--scenario", "explore", "--no-html", "--out",
                          str(out)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    s = json.loads((out / "summary.json").read_text())
    c = s["contour"]
    assert s["surface"]["kind"] == "plane" and c["fit"] == "plane"
    assert not any("radius" in k for k in c), sorted(c)
    assert c["held"] is True and s["judged_by"] == "contour.held" and s["converged"] is True
    assert "true 0 mm" not in res.stdout and "fitted plane" in res.stdout


# --- 2. a traverse is judged by its own criterion --------------------------------------------------------------

def test_traverse_held_criterion():
    good = {"rms_normal_error": 0.04, "lift_off_fraction": 0.0}
    assert traverse_held(good, 1.0, True)
    assert not traverse_held({**good, "rms_normal_error": (TRAVERSE_BAND + 0.01)}, 1.0, True)
    assert not traverse_held({**good, "lift_off_fraction": 0.001}, 1.0, True)
    assert not traverse_held(good, 1.0, False)
    assert not traverse_held({**good, "rms_normal_error": float("nan")}, 1.0, True)


@pytest.fixture(scope="module")
def contour_run():
    if not kernel.available():
        pytest.skip("compiled kernel unavailable")
    return run_scenario(CONTOUR, "mifrenn")


@needs_kernel
def test_contour_traverse_says_held_not_converged_no(contour_run, arm):
    from softtip_pin.cli.run import _summary_rows
    from softtip_pin.studies.metrics import summarize

    r = contour_run
    c = contour_summary(r, arm, CONTOUR.nominal.radius, CONTOUR.nominal.young_modulus)
    # the criterion, recomputed from the rollout: RMS of f_d - N over the traverse, lift-off, the speed at the end
    m = traverse_mask(r)
    rms = float(np.sqrt(np.mean((r.f_n_des[m] - r.f_n[m]) ** 2)))
    assert c["held"] is (rms <= TRAVERSE_BAND * CONTOUR.setpoints.f_n and bool(r.contact[m].all())
                         and bool(summarize(r)["slide_speed_held"]))
    assert c["held"] is True and c["true_radius"] == CONTOUR.surface_radius and "criterion" in c
    s = summarize(r)
    assert s["converged"] is False  # the step-response criterion fails on a traverse: why it is not the one shown
    s.update(contour=c, wall_time=1.0)
    rows = dict(_summary_rows(s))
    text = "\n".join(f"{k}  {v}" for k, v in rows.items())
    assert "NO" not in text and "never" not in text
    assert [v for k, v in rows.items() if k.startswith("traverse held")] == ["yes"]


@needs_kernel
def test_a_traverse_that_fails_says_no(arm):
    """The nominal controller on the cylinder holds the assumed plane's angle: the run stops (docs/results.md)."""
    r = run_scenario(CONTOUR, "nominal")
    c = contour_summary(r, arm, CONTOUR.nominal.radius, CONTOUR.nominal.young_modulus)
    assert c["held"] is False


# --- 6. one target for the bench, everywhere -------------------------------------------------------------------

def test_bench_targets_are_one_list_printed_and_cited():
    """The targets softtip bench prints are TARGETS; every target docs/performance.md states agrees with them."""
    import inspect
    import re
    from pathlib import Path

    import softtip_pin.cli.bench as cli_bench
    from softtip_pin.studies.bench import TARGETS, targets_line

    assert "targets_line()" in inspect.getsource(cli_bench._cmd_bench)  # printed from the one list
    line = targets_line()
    for key, (op, value) in TARGETS.items():
        assert f"{key} {op} {value:g}" in line
    doc = (Path(__file__).resolve().parents[1] / "docs" / "performance.md").read_text(encoding="utf-8")
    stated = re.findall(r"\b(realtime_factor|contact_fraction|ratio_to_mujoco_native|ratio_to_mujoco|ratio_to_floor|"
                        r"ratio_curved)\*{0,2}\s*(?:\|\s*)?(≥|≤|>=|<=)\s*([0-9.]+)", doc)
    assert {k for k, _, _ in stated} >= set(TARGETS), stated  # every target is cited
    ops = {"≥": ">=", "≤": "<=", ">=": ">=", "<=": "<="}
    for key, op, value in stated:
        assert (ops[op], float(value)) == TARGETS[key], (key, op, value)


# --- 3. compare: each run by robot, scenario, controller and what changed; a figure readable for 20 runs ---------

@pytest.fixture(scope="module")
def short_rollout():
    from softtip_pin.sim.scenario import PAPER

    return run_scenario(PAPER.with_(duration=0.3), "oracle")


def _variants(base, n):
    robots, ctrls = ["arm3", "kinova", "ur5", "panda", "iiwa"], ["mifrenn", "oracle", "adaptive", "nominal"]
    out = []
    for k in range(n):
        r = base.truncated(len(base))
        r.meta.update(robot=robots[k % 5], controller=ctrls[k % 4], changed=[f"sensor.noise={0.01 * k:g}"])
        r.f_n[:] = r.f_n * (1.0 + 0.05 * k)
        out.append(r)
    return out


def test_compare_labels_name_robot_scenario_controller_and_changes(short_rollout, tmp_path, capsys):
    from softtip_pin.cli.main import main

    kinova = short_rollout.truncated(len(short_rollout))
    kinova.meta.update(robot="kinova", changed=[*kinova.meta["changed"], "young_modulus=50000"])
    a, b = tmp_path / "a" / "rollout.npz", tmp_path / "mine.npz"
    a.parent.mkdir()
    short_rollout.save(a)
    kinova.save(b)
    assert main(["compare", str(a.parent), str(b), str(a)]) == 0
    lines = capsys.readouterr().out.splitlines()
    header = lines[0].split()
    assert header[:2] == ["#", "robot"]
    rows = lines[2:5]
    assert rows[0].split()[1] == "arm3" and rows[1].split()[1] == "kinova"
    assert "paper, oracle, duration=0.3" in rows[0]
    assert "paper, oracle, duration=0.3, young_modulus=50000" in rows[1]
    assert "()" not in "\n".join(rows)
    # the same run read twice is told apart by where it was read
    assert "/a]" in rows[0] and "a/rollout.npz]" in rows[2] and "[" not in rows[1]


@pytest.mark.parametrize("n", [14, 20])
def test_compare_figure_stays_readable(short_rollout, tmp_path, monkeypatch, n):
    import softtip_viz.figures as figs

    plt = _agg()
    rolls = _variants(short_rollout, n)
    from softtip_pin.cli.compare import run_identity, run_labels

    labels = run_labels([run_identity(r, f"r{k}.npz") for k, r in enumerate(rolls)])
    kept = {}
    monkeypatch.setattr(figs, "_save", lambda fig, path: kept.setdefault("fig", fig) and path)
    figs.plot_compare(rolls, labels, tmp_path / "c.png")
    fig = kept["fig"]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    W, H = fig.canvas.get_width_height()
    data_axes = [a for a in fig.axes if a.get_lines()]
    assert len(data_axes) == 3
    legends = [a.get_legend() for a in fig.axes if a.get_legend() is not None] + list(fig.legends)
    assert len(legends) == 1
    leg = legends[0].get_window_extent(renderer)
    texts = [t.get_text() for t in legends[0].get_texts()]
    assert all(lab in texts for lab in labels)  # every run in the legend, none clipped
    assert leg.x0 >= -1 and leg.y0 >= -1 and leg.x1 <= W + 1 and leg.y1 <= H + 1  # inside the image
    for a in data_axes:
        box = a.get_window_extent(renderer)
        assert not box.overlaps(leg)  # the legend is outside the axes
        assert box.height > 0.15 * H and box.width > 0.7 * W  # the plots are not squeezed
    styles = [(ln.get_color(), ln.get_linestyle()) for ln in data_axes[0].get_lines()[:n]]
    assert len(set(styles)) == n  # no repeated colour + style
    plt.close(fig)


# --- 4. the stability maps: readable at every default grid, threads named as threads ----------------------------

def _map_rows(prior, measure):
    from softtip_pin.cli.stability import DEFAULT_VALUES
    from softtip_pin.studies.sweep import grid_values

    ws = grid_values(DEFAULT_VALUES[prior], "--knowledge")
    kvs = grid_values("0.01,0.03,0.1,1,10,15,20", "--kv")  # the --kv default
    rows = []
    for i, w in enumerate(ws):
        for j, k in enumerate(kvs):
            # a mix of what cells say: no equilibrium (the top row), unstable, stable
            v = None if i == len(ws) - 1 else ((1.00212 if j % 2 else 0.99735) if measure == "spectral"
                                               else 0.25 * (j % 4))
            rows.append({"knowledge": w, "kv": k, "prior": prior, ("rho" if measure == "spectral" else "basin"): v})
    return rows, ws, kvs


@pytest.mark.parametrize("measure", ["spectral", "basin"])
@pytest.mark.parametrize("prior", ["lever", "normal", "normal-assumed", "curvature"])
def test_stability_map_layout_at_the_default_grids(prior, measure):
    from softtip_pin.cli.stability import e_star, map_figure

    plt = _agg()
    rows, ws, kvs = _map_rows(prior, measure)
    edges = ({f"e* = {e_star(1.0, 1.0, 0.3):.2f} (μ = 1)": e_star(1.0, 1.0, 0.3), f"atan μ = {math.atan(1):.2f}":
              math.atan(1.0)} if prior.startswith("normal") else None)
    fig = map_figure(rows, measure, "mifrenn: a title as the command writes it (paper, kp=0.5, ki=from the model, "
                     "μ=1)", edges=edges)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    W, H = fig.canvas.get_width_height()
    ax = fig.axes[0]
    cells = [t for t in ax.texts if t.get_text()]
    assert len(cells) == len(ws) * len(kvs)
    boxes = [t.get_window_extent(renderer) for t in cells]
    for a in range(len(boxes)):  # no two cell labels overlap
        for b in range(a + 1, len(boxes)):
            assert not boxes[a].overlaps(boxes[b]), (cells[a].get_text(), cells[b].get_text())
    for t, box in zip(cells, boxes, strict=True):  # each label inside its own cell
        x, y = t.get_position()
        (x0, y0), (x1, y1) = ax.transData.transform([(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)])
        assert x0 <= box.x0 and box.x1 <= x1 and y0 <= box.y0 and box.y1 <= y1, t.get_text()
    title = ax.title.get_window_extent(renderer)
    assert title.x0 >= 0 and title.x1 <= W and title.y1 <= H  # the title inside the image
    legends = list(fig.legends)
    if edges:
        # the notes (e*, atan μ) are a legend outside the axes: never over a cell's text
        assert len(legends) == 1 and all(name in [t.get_text().split(":")[0] for t in legends[0].get_texts()]
                                         for name in edges)
        leg = legends[0].get_window_extent(renderer)
        assert not leg.overlaps(ax.get_window_extent(renderer)) and leg.y0 >= 0
        assert not any(leg.overlaps(b) for b in boxes)
    plt.close(fig)


def test_stability_says_threads_when_the_kernel_runs_the_cells(tmp_path, capsys):
    from softtip_pin.cli.main import main
    from softtip_pin.cli.stability import on_kernel_threads
    from softtip_pin.sim.scenario import PAPER

    assert main(["stability", "--knowledge", "1", "--kv", "1", "--settle", "0.5", "--processes", "2",
                 "--out", str(tmp_path)]) == 0
    head = capsys.readouterr().out.splitlines()[0]
    if on_kernel_threads(PAPER, "mifrenn", "spectral"):
        assert head.endswith("on 2 of the kernel's threads"), head
    else:
        assert head.endswith("on 2 worker processes"), head
    assert "process(es)" not in head


def test_stability_help_gives_every_default_grid(capsys):
    from softtip_pin.cli.main import main
    from softtip_pin.cli.stability import DEFAULT_VALUES

    with pytest.raises(SystemExit):
        main(["stability", "--help"])
    text = " ".join(capsys.readouterr().out.split()).replace("- ", "-")
    for prior, grid in DEFAULT_VALUES.items():
        assert f"{prior} {grid}" in text, prior


# --- 5. the default sweep runs over the axis that moves the domain ---------------------------------------------

def test_sweep_defaults_to_the_normal_prior():
    import argparse

    from softtip_pin.cli import sweep as cli_sweep

    p = argparse.ArgumentParser()
    cli_sweep.add_command(p.add_subparsers())
    args = p.parse_args(["sweep"])
    assert args.prior == "normal" and args.knowledge is None
    assert cli_sweep.DEFAULT_VALUES["normal"] == "-0.8:0.8:9"


@needs_kernel
def test_the_normal_prior_moves_the_sweeps_domain(tmp_path):
    """At Kv = 0.1 the paper's plane settles (e = 0) and the plane tilted by -0.4 rad does not (docs/results.md's
    spectral map: rho > 1 there); the lever prior leaves the plant, so both its rows settle alike."""
    from softtip_pin.sim.scenario import PAPER
    from softtip_pin.studies.sweep import run_jobs, stability_map_jobs

    jobs = stability_map_jobs(PAPER, [-0.4, 0.0], [0.1], prior="normal")
    assert [j.scenario.surface_tilt for j in jobs] == [-0.4, 0.0]
    rows = {r["knowledge"]: r for r in run_jobs(jobs, tmp_path / "n.jsonl", processes=1)}
    assert rows[0.0]["converged"] and not rows[-0.4]["converged"]
    lever = run_jobs(stability_map_jobs(PAPER, [-1.0, 1.0], [0.1], prior="lever"), tmp_path / "l.jsonl", processes=1)
    assert lever[0]["converged"] == lever[1]["converged"]


def test_sweep_figure_title_and_note_inside_the_image(tmp_path, monkeypatch):
    import softtip_viz.figures as figs

    from softtip_pin.studies.stability import PRIORS

    plt = _agg()
    rows = [{"knowledge": w, "kv": k, "converged": (i + j) % 3 != 0, "settling": 0.5 + 0.1 * i}
            for i, w in enumerate(np.linspace(-0.8, 0.8, 9)) for j, k in enumerate(np.geomspace(0.01, 10, 7))]
    kept = {}
    monkeypatch.setattr(figs, "_save", lambda fig, path: kept.setdefault("fig", fig) and path)
    title = ("where the MiFRENN settles within 5 s, over the normal prior\n(paper on a robot with a long name "
             "from example-robot-data, kp=0.5, ki=model)")
    figs.plot_stability_map(rows, tmp_path / "m.png", title=title, ylabel=PRIORS["normal"],
                            note="the lever prior moves nothing here: every knowledge row settles alike")
    fig = kept["fig"]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    W, H = fig.canvas.get_width_height()
    ax = fig.axes[0]
    for artist in (ax.title, *fig.texts, ax.yaxis.label):
        box = artist.get_window_extent(renderer)
        assert box.x0 >= 0 and box.x1 <= W and box.y0 >= 0 and box.y1 <= H, artist.get_text()
    assert ax.get_ylabel() == PRIORS["normal"]
    plt.close(fig)

"""Help that teaches and figures that say what they show (issue 21, sections 7 and 8)."""

import argparse
import json

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

import softtip_pin as st  # noqa: E402
from softtip_pin.cli import main  # noqa: E402
from softtip_pin.cli.main import COMMANDS, build_parser  # noqa: E402


def _subparsers():
    p = build_parser()
    action = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


def test_every_command_has_examples_and_every_option_a_text():
    subs = _subparsers()
    assert len(subs) == len(COMMANDS)
    for name, sub in subs.items():
        text = sub.format_help()
        assert "examples:" in text and f"softtip {name}" in text.split("examples:", 1)[1], name
        for action in sub._actions:
            if action.option_strings and action.help is not argparse.SUPPRESS:
                assert action.help, f"softtip {name} {action.option_strings[0]} has no help text"


def test_help_descriptions_are_wrapped(capsys):
    with pytest.raises(SystemExit):
        main(["stability", "--help"])
    out = capsys.readouterr().out
    assert max(len(line) for line in out.split("examples:")[0].splitlines()) <= 100


def test_info_on_a_urdf_without_a_tip_frame(tmp_path, capsys):
    from planar_urdf import planar_urdf

    path = tmp_path / "mine.urdf"
    path.write_text(planar_urdf([0.3, 0.2], name="mine", tip="TOOL"))
    assert main(["info", str(path)]) == 0  # used to need --tip-frame just to print the model
    out = capsys.readouterr().out
    assert "j1" in out and "j2" in out and "--tip-frame" in out and "TOOL" in out
    assert main(["info", str(path), "--tip-frame", "TOOL"]) == 0
    assert "tip frame  TOOL  at q=0: [0.5 0.  0. ]" in capsys.readouterr().out
    assert main(["info", str(path), "--tip-frame", "nope"]) == 2  # a frame asked for must exist


def test_resumed_sweep_says_what_it_runs(tmp_path, capsys):
    argv = ["sweep", "--knowledge", "-1,1", "--kv", "1", "--duration", "0.3", "--processes", "1",
            "--out", str(tmp_path)]
    assert main(argv) == 0
    first = capsys.readouterr()
    assert "2 cells: 2 rollouts of 0.3 s to run" in first.out
    assert "wall clock" in first.err and "not settled in 0.3 s" in first.err
    assert main(argv) == 0
    again = capsys.readouterr()
    assert "2 cells, 2 already in" in again.out and "nothing to run" in again.out
    assert "2 rollouts" not in again.out and again.err.count("[") == 0


def test_sweep_figure_is_not_called_a_stability_domain(tmp_path, monkeypatch):
    titles = []
    import matplotlib.axes

    real = matplotlib.axes.Axes.set_title
    monkeypatch.setattr(matplotlib.axes.Axes, "set_title",
                        lambda self, label, *a, **k: (titles.append(label), real(self, label, *a, **k))[1])
    assert main(["sweep", "--knowledge", "1", "--kv", "1", "--duration", "0.2", "--processes", "1",
                 "--out", str(tmp_path)]) == 0
    assert titles and all("stability domain" not in t.lower() for t in titles)
    assert any("settles within 0.2 s" in t for t in titles)


def test_spectral_map_colours_by_time_constant(tmp_path, monkeypatch):
    from softtip_pin.cli.stability import plot_map, time_constants

    tau = time_constants([0.9993, 1.0, 1.2, 0.5, 0.0], 1e-3)
    assert tau[0] == pytest.approx(-1e-3 / np.log(0.9993)) and tau[0] == pytest.approx(1.428, rel=1e-3)
    assert np.isnan(tau[1:3]).all() and tau[3] == pytest.approx(1e-3 / np.log(2)) and np.isnan(tau[4])
    rows = [{"knowledge": w, "kv": kv, "rho": rho} for w in (0.0, 1.0)
            for kv, rho in ((0.01, 1.0018), (1.0, 0.9993), (10.0, 0.99993), (20.0, 1.83))]
    figs = []
    import matplotlib.figure

    real = matplotlib.figure.Figure.savefig
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda self, *a, **k: (figs.append(self),
                                                                                   real(self, *a, **k))[1])
    plot_map(rows, "spectral", tmp_path / "s.png", "mifrenn: spectral")
    ax = figs[0].axes[0]
    taus, unstable = (im.get_array() for im in ax.get_images())
    # column 1 (rho = 0.9993) and 2 (0.99993) are stable: coloured by tau, not by the unstable layer
    assert not np.ma.is_masked(taus[0, 1]) and float(taus[0, 1]) == pytest.approx(1.428, rel=1e-3)
    assert np.ma.getmaskarray(unstable)[0, 1] or np.isnan(unstable[0, 1])
    assert not np.isnan(unstable[0, 0]) and not np.isnan(unstable[0, 3])  # rho >= 1: red
    assert "stability domain" in ax.get_title() and "ρ ≥ 1" in ax.get_title()


def test_mifrenn_panels_share_the_time_axis(tmp_path):
    import softtip_viz.figures as figs

    from softtip_pin.sim.scenario import PAPER, run_scenario

    r = run_scenario(PAPER, "mifrenn", duration=0.6)
    seen = []
    real = figs._save
    figs._save = lambda fig, path: (seen.append(fig) if path.name == "mifrenn.png" else None, real(fig, path))[1]
    try:
        figs.plot_rollout(r, tmp_path)
    finally:
        figs._save = real
    fig = seen[0]
    fig.canvas.draw()
    panels = [a for a in fig.axes if a.get_xlabel() == "time [s]" or a.get_shared_x_axes().joined(a, fig.axes[0])]
    assert len(panels) >= 3
    lefts = {round(a.get_position().x0, 3) for a in panels}
    rights = {round(a.get_position().x1, 3) for a in panels}
    assert len(lefts) == 1 and len(rights) == 1, (lefts, rights)  # the same width: the times line up
    labels = panels[1].get_yticklabels()
    assert labels and min(t.get_fontsize() for t in labels) >= 8


def test_urdf_tip_radius_is_simulated(tmp_path, capsys):
    path = tmp_path / "big_tip.urdf"
    assert main(["urdf", "--tip-radius", "0.02", "--out", str(path)]) == 0
    assert st.load_arm(path).tip_sphere_radius == 0.02
    out = tmp_path / "run"
    assert main(["run", "--urdf", str(path), "--duration", "0.3", "--no-html", "--out", str(out)]) == 0
    assert "tip radius 20 mm from the sphere the URDF draws" in capsys.readouterr().out
    r = st.Rollout.load(out / "rollout.npz")
    sc = r.meta["scenario"]
    assert r.meta["tip"]["radius"] == 0.02 and sc["nominal"]["radius"] == 0.02 and sc["z0"] == pytest.approx(0.02)
    arm = st.load_arm(path)
    assert arm.tip_position(r.q[0])[2] == pytest.approx(0.02, abs=1e-6)  # touching: p = 0 at the start
    assert abs(r.p[0]) < 1e-6 and r.f_n.max() > 0.2
    # --radius: a mismatch study; the true tip is the flag's, the controllers keep the drawn 20 mm
    assert main(["run", "--urdf", str(path), "--radius", "0.022", "--duration", "0.05", "--no-html", "--out",
                 str(tmp_path / "mismatch")]) == 0
    m = json.loads((tmp_path / "mismatch" / "summary.json").read_text())["parameters"]
    assert m["tip"]["radius"] == 0.022 and m["nominal"]["radius"] == 0.02


def test_shipped_arm_radius_unchanged():
    from softtip_pin.sim.scenario import PAPER

    sc, arm, notes = PAPER.prepared()
    assert arm.tip_sphere_radius == 0.015 == sc.tip.radius == sc.nominal.radius and sc.z0 == PAPER.z0
    assert not any("tip radius" in n for n in notes)

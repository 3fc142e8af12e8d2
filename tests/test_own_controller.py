"""A controller of your own is first-class: run_scenario runs it, compare and the figures measure it."""

import json

import numpy as np
import pytest

import softtip_pin as st
from softtip_pin.cli import main
from softtip_pin.control.factory import make_controller
from softtip_pin.physics.plant import Plant
from softtip_pin.sim.scenario import PAPER, run_scenario
from softtip_pin.studies.metrics import summarize


def test_run_scenario_runs_a_function():
    calls = []

    def my_fn(t, q, v, sensors):
        calls.append(t)
        return arm.gravity(q) - 0.5 * v  # gravity compensation and damping: it rests, it does not press

    arm = st.load_arm()
    r = run_scenario(PAPER, my_fn, duration=0.3)
    assert len(calls) >= 300 and r.meta["controller"] == "my_fn"
    # measured against the scenario's set-points (the 1 N / 0.3 N smoothstep over 0.5 s)
    k = np.searchsorted(r.t, 0.25)
    s_ = 0.25 / 0.5
    assert r.f_n_des[k] == pytest.approx(1.0 * s_ * s_ * (3 - 2 * s_))
    assert r.f_t_des[k] == pytest.approx(0.3 * s_ * s_ * (3 - 2 * s_))
    s = summarize(r)
    assert s["setpoints"] and not s["converged"]


@pytest.mark.parametrize("backend", ["python", "kernel"])
def test_own_controller_equals_the_builtin(backend):
    # the paper's own MiFRENN, built by the user from the fitted scenario and passed as an object:
    # the same rollout as run_scenario(PAPER, "mifrenn") (bit for bit on the Python backend; the kernel
    # compiles its built-in twin, so it agrees to the last bits only: docs/performance.md)
    if backend == "kernel" and not st.sim.kernel.available():
        pytest.skip("the compiled kernel is not installed")
    sc, arm, _ = PAPER.prepared()
    plant = Plant(arm, sc.tip, sc.surface())

    class Mine:
        def __init__(self):
            self.inner = make_controller("mifrenn", arm, plant, gains=sc.gains, setpoints=sc.setpoints,
                                         nominal=sc.nominal, settings=sc.mifrenn)

        def reset(self, arm_, q0, v0):
            self.inner.reset(arm_, q0, v0)

        def __call__(self, t, q, v, sensors):
            return self.inner(t, q, v, sensors)

    mine = run_scenario(PAPER, Mine(), duration=0.8, backend=backend)
    ref = run_scenario(PAPER, "mifrenn", duration=0.8, backend=backend)
    assert mine.meta["controller"] == "Mine" and summarize(mine)["setpoints"]
    if backend == "python":
        np.testing.assert_array_equal(mine.q, ref.q)
        np.testing.assert_array_equal(mine.f_n, ref.f_n)
    else:
        np.testing.assert_allclose(mine.q, ref.q, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(mine.f_n_des, ref.f_n_des)


def test_initial_state_is_the_touching_start():
    arm = st.load_arm()
    q0, v0 = PAPER.initial_state(arm)
    sc = PAPER.prepared(arm)[0]
    np.testing.assert_array_equal(q0, sc.q0)
    assert not v0.any()
    # touching: the tip centre one radius above the plane
    assert arm.tip_position(q0)[2] == pytest.approx(sc.tip.radius, abs=1e-9)


def test_own_controller_refuses_keywords_and_non_callables():
    with pytest.raises(st.ParameterError, match="keyword"):
        run_scenario(PAPER, lambda t, q, v, s: np.zeros(3), gains=None)
    with pytest.raises(st.ParameterError, match="callable"):
        run_scenario(PAPER, 42)


def test_softtip_default_is_the_paper_tip():
    assert st.SoftTip() == PAPER.tip
    assert st.SoftTip().young_modulus == PAPER.nominal.young_modulus == 1e5


@pytest.fixture
def user_rollout(tmp_path):
    """What the README's "write your own controller" gives: st.simulate with a function, no set-points."""
    arm = st.load_arm()
    q0, _ = PAPER.initial_state(arm)

    def controller(t, q, v, sensors):
        # press down with 1 N at the tip (through the Jacobian's transpose), gravity compensated, damped
        return arm.gravity(q) - 0.5 * v + arm.tip_jacobian(q)[:3].T @ np.array([0.0, 0.0, -1.0])

    r = st.simulate(arm, PAPER.tip, PAPER.surface(), controller, q0, duration=1.0)
    path = tmp_path / "mine.npz"
    r.save(path)
    return r, path


def test_compare_measures_a_user_rollout(user_rollout, capsys):
    r, path = user_rollout
    assert main(["compare", str(path)]) == 0
    out = capsys.readouterr().out
    row = out.splitlines()[2]  # header, rule, the row
    assert "no set-points" in row and "never" not in row
    tail = r.t >= r.t[-1] - 0.1
    final_n = float(np.mean(np.where(r.contact, r.f_n, 0.0)[tail]))
    assert final_n > 0.05  # it pressed
    assert f"{final_n:.3g}" in row  # the final normal force, measured
    assert "no set-points in the rollout" in out


def test_user_rollout_figures(user_rollout, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import softtip_viz as sv
    import softtip_viz.figures as figs

    r, _ = user_rollout
    seen = {}
    real_save = figs._save

    def spy(fig, path):
        seen[path.name] = fig
        for ax in fig.axes:
            handles, labels = ax.get_legend_handles_labels()
            seen.setdefault("labels", []).extend(labels)
            # every legend entry has a line with data behind it
            for h in handles:
                if hasattr(h, "get_ydata"):
                    assert np.isfinite(np.asarray(h.get_ydata(), float)).any(), (path.name, h.get_label())
        seen.setdefault("titles", []).append(fig._suptitle.get_text() if fig._suptitle else fig.axes[0].get_title())
        return real_save(fig, path)

    figs._save = spy
    try:
        sv.plot_rollout(r, tmp_path)
    finally:
        figs._save = real_save
        plt.close("all")
    assert "$f_d$" not in seen["labels"] and "set-point" not in seen["labels"]
    assert not any("controller controller" in t for t in seen["titles"])
    assert any("controller: controller" in t for t in seen["titles"])


def test_summary_of_a_rollout_without_setpoints(user_rollout):
    r, _ = user_rollout
    s = summarize(r)
    assert s["setpoints"] is False and s["settling_n"] is None and s["final_e_n"] is None
    assert s["final_f_n"] > 0.05 and 0 < s["contact_fraction"] <= 1
    json.dumps(s)  # serialisable

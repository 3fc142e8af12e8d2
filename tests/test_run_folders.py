"""A changed run never replaces the main job's results: its default folder is named after what changed,
and a folder holding a run with other parameters is refused without --force."""

import json
import re

import pytest

from softtip_pin.cli import main
from softtip_pin.cli.run import MAX_FOLDER_NAME


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_done_when_noise_run_leaves_the_main_results(in_tmp, capsys):
    # the "done when": softtip run, then softtip run --sensor-noise 0.01
    assert main(["run", "--no-html"]) == 0
    main_summary = in_tmp / "results" / "paper_mifrenn" / "summary.json"
    before = main_summary.read_bytes()
    assert main(["run", "--no-html", "--sensor-noise", "0.01"]) == 0
    assert main_summary.read_bytes() == before
    noisy = in_tmp / "results" / "paper_mifrenn_sensor.noise-0.01" / "summary.json"
    s = json.loads(noisy.read_text())
    assert s["parameters"]["sensor"]["noise"] == 0.01 and s["run"]["changed"] == ["sensor.noise=0.01"]
    # the README's example, too
    assert main(["run", "--no-html", "--duration", "1", "--sensor-noise", "0.01", "--sensor-cutoff", "100"]) == 0
    assert (in_tmp / "results" / "paper_mifrenn_duration-1_sensor.noise-0.01_sensor.cutoff-100").is_dir()
    assert main_summary.read_bytes() == before
    # the same run again replaces its own results (a refresh)
    assert main(["run", "--no-html", "--sensor-noise", "0.01"]) == 0


def test_other_parameters_into_a_used_folder_need_force(tmp_path, capsys):
    out = tmp_path / "mine"
    assert main(["run", "--no-html", "--duration", "0.2", "--out", str(out)]) == 0
    before = (out / "summary.json").read_bytes()
    capsys.readouterr()
    assert main(["run", "--no-html", "--duration", "0.2", "--controller", "oracle", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "other parameters" in err and "--force" in err and "mifrenn" in err
    assert (out / "summary.json").read_bytes() == before
    assert main(["run", "--no-html", "--duration", "0.2", "--controller", "oracle", "--out", str(out),
                 "--force"]) == 0
    assert json.loads((out / "summary.json").read_text())["controller"] == "oracle"


def test_older_summary_without_identity_is_compared_by_its_fields(tmp_path, capsys):
    out = tmp_path / "old"
    assert main(["run", "--no-html", "--duration", "0.2", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    del s["run"]  # a summary.json written before the identity was recorded (and before the manifest)
    (out / "summary.json").write_text(json.dumps(s))
    (out / ".softtip-files.json").unlink()
    assert main(["run", "--no-html", "--duration", "0.2", "--out", str(out)]) == 0  # the same run
    assert main(["run", "--no-html", "--duration", "0.3", "--out", str(out)]) == 2


@pytest.mark.parametrize("argv,folder", [
    (["--seed", "3"], "paper_mifrenn_duration-0.05_seed-3"),  # the seed, not the start it perturbed
    (["--integrator", "rk4"], "paper_mifrenn_duration-0.05_integrator-rk4"),
    (["--controller", "oracle", "--tip-axis", "x"], "paper_oracle_duration-0.05"),  # the robot's own axis
    (["--surface-tilt", "-0.1"], "paper_mifrenn_surface_tilt-m0.1_duration-0.05"),
    (["--robot", "ur5", "--tip-axis", "-z"], "paper_ur5_mifrenn_duration-0.05_tip_axis-mz"),
    (["--young-modulus", "2e5"], "paper_mifrenn_tip.young_modulus-2e05_duration-0.05"),
])
def test_folder_names(argv, folder, in_tmp):
    assert main(["run", "--no-html", "--duration", "0.05", *argv]) == 0
    assert [p.name for p in (in_tmp / "results").iterdir()] == [folder]
    assert re.fullmatch(r"[A-Za-z0-9._-]+", folder)  # shell-safe (issue 25 item 8)


def test_long_change_lists_end_in_a_hash(in_tmp):
    argv = ["--young-modulus", "5e4", "--surface-tilt", "0.1", "--ki", "0", "--kv", "3", "--f-n", "2", "--f-t", "0.5",
            "--theta0", "0.2", "--sensor-bias", "0.01", "--friction", "0.8", "--sensor-noise", "0.01"]
    assert main(["run", "--no-html", "--duration", "0.05", *argv]) == 0
    assert main(["run", "--no-html", "--duration", "0.05", *argv[:-1], "0.02"]) == 0
    names = sorted(p.name for p in (in_tmp / "results").iterdir())
    assert len(names) == 2 and all(len(n) <= MAX_FOLDER_NAME for n in names) and names[0] != names[1]


def test_a_urdf_runs_tip_is_not_a_change_and_names_stay_shell_safe():
    """Issue 25 item 8: ``--urdf kinova.urdf --tip-frame j2s6s200_end_effector --tip-axis z`` was
    ``paper_kinova_mifrenn_tip_frame=j2s6s200_end_effector_tip_axis=0,0,1``."""
    from softtip_pin.cli.run import default_folder

    ident = {"scenario": "paper", "robot": "kinova", "controller": "mifrenn", "changed": [],
             "tip_frame": "j2s6s200_end_effector", "tip_axis": [0.0, 0.0, 1.0], "integrator": "heun", "seed": None,
             "backend": None, "log_every": 1}
    assert default_folder(ident, [], urdf=True) == "results/paper_kinova_mifrenn"
    # on a named robot another tip frame or axis is a change, named safely
    assert default_folder({**ident, "robot": "ur5"}, []) == \
        "results/paper_ur5_mifrenn_tip_frame-j2s6s200_end_effector_tip_axis-z"
    many = [f"gains.k{i}={-0.5 * i:.4g}" for i in range(30)]
    name = default_folder({**ident, "changed": many}, many, urdf=True).removeprefix("results/")
    assert re.fullmatch(r"[A-Za-z0-9._-]+", name) and len(name) <= MAX_FOLDER_NAME


def test_a_cut_name_keeps_every_change_in_summary_json(in_tmp):
    argv = ["--duration", "0.05", "--sensor-noise", "0.01", "--sensor-cutoff", "100", "--sensor-bias", "0.002",
            "--surface-tilt", "-0.05", "--young-modulus", "1.5e5", "--ki", "2", "--kv", "0.7"]
    assert main(["run", "--no-html", *argv]) == 0
    (folder,) = (in_tmp / "results").iterdir()
    assert re.fullmatch(r"[A-Za-z0-9._-]+", folder.name) and len(folder.name) <= MAX_FOLDER_NAME
    changed = json.loads((folder / "summary.json").read_text())["run"]["changed"]
    assert len(changed) == 9 and "surface_tilt=-0.05" in changed and "sensor.bias=0.002" in changed

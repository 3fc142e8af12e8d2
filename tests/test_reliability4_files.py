"""Issue 27 (reliability, fourth round), items 5 to 8 and plot's SIGTERM of item 2: files read whole, the manifest.

Each test names its item; each failed on main before the fix (docs/reliability.md, "Round 4: files read whole,
the manifest").
"""

import hashlib
import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from softtip_pin.cli import main
from softtip_pin.sim import kernel
from softtip_pin.sim.rollout import Rollout

BACKENDS = ["python"] + (["kernel"] if kernel.available() else [])
RUN = ["run", "--controller", "oracle", "--duration", "0.05", "--no-html"]


def _one_line_error(err: str) -> None:
    assert err.startswith("softtip: error: ") and err.strip().count("\n") == 0, err
    assert "Traceback" not in err and "internal error" not in err, err


@pytest.fixture(scope="module")
def good_arrays(arm, tmp_path_factory):
    from softtip_pin.sim.scenario import PAPER, run_scenario

    r = run_scenario(PAPER.with_(duration=0.05), "mifrenn", arm=arm)
    p = r.save(tmp_path_factory.mktemp("good") / "good.npz")
    with np.load(p) as z:
        return {k: z[k] for k in z.files}


def _with_meta(a: dict, change) -> dict:
    a = dict(a)
    h = json.loads(str(a["header_json"]))
    change(h["meta"])
    a["header_json"] = np.array(json.dumps(h))
    return a


def _set(path: str, value):
    def change(meta):
        *head, last = path.split(".")
        d = meta
        for k in head:
            d = d[k]
        d[last] = value
    return change


# --- item 5: a hostile rollout is refused whole, in one line, before anything uses it -------------------
HOSTILE_META = {
    "joint_name_3MB": _set("joint_names", ["j" * 3_000_000, "joint2", "joint3"]),
    "joint_name_200k": _set("joint_names", ["j" * 200_000, "joint2", "joint3"]),
    "changed_200k_items": _set("changed", ["duration=0.05"] * 200_000),
    "tip_frame_list_100k": _set("tip_frame", ["tip"] * 100_000),
    "surface_sphere_bare": _set("surface", {"kind": "sphere"}),
    "surface_normal_abc": _set("surface.normal", "abc"),
    "tip_radius_abc": _set("tip.radius", "abc"),
    "joint_names_dict": _set("joint_names", {"a": 1}),
    "ramp_abc": _set("scenario.setpoints.ramp", "abc"),
    "steps_a": _set("scenario.setpoints.steps", [["a"]]),
    "deep_meta_100k": _set("extra", json.loads("[" * 900 + "]" * 900)),  # json.dumps itself stops near 1000
    "tip_radius_400_digits": _set("tip.radius", 10**400),
    "nominal_normal_zero": _set("scenario.nominal.normal", [0, 0, 0]),
}


def _hostile_arrays(kind: str, a: dict) -> dict:
    if kind in HOSTILE_META:
        return _with_meta(a, HOSTILE_META[kind])
    a = dict(a)
    if kind == "contact_float64":
        a["contact"] = a["contact"].astype(np.float64)
    elif kind == "f_n_des_int8_zeros":
        a["f_n_des"] = np.zeros(len(a["t"]), np.int8)
    elif kind == "o4_two_columns":
        a["o4"] = a["o4"][:, :2]
    elif kind == "header_deep_text":  # 100 000 nested brackets in the header text itself
        a["header_json"] = np.array('{"success": true, "message": "", "format": 2, "meta": {"x": ' + "[" * 100_000 +
                                    "]" * 100_000 + "}}")
    return a


HOSTILE = [*HOSTILE_META, "contact_float64", "f_n_des_int8_zeros", "o4_two_columns", "header_deep_text"]
COMMANDS = {"plot": ["plot"], "plot_html": ["plot", "--html"], "compare": ["compare"], "view": ["view"]}


def _write_npz(folder: Path, arrays: dict) -> Path:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "rollout.npz").write_bytes(buf.getvalue())
    return folder


@pytest.mark.parametrize("kind", HOSTILE)
@pytest.mark.parametrize("command", list(COMMANDS))
def test_hostile_rollout_refused_whole_in_one_line(kind, command, good_arrays, tmp_path, capsys):
    d = _write_npz(tmp_path / "run", _hostile_arrays(kind, good_arrays))
    before = set(os.listdir(d))
    code = main([*COMMANDS[command], str(d), *(["--seconds", "1"] if command == "view" else [])])
    err = capsys.readouterr().err
    assert code == 2, err
    _one_line_error(err)
    assert "rollout" in err and "run softtip run again" in err, err
    assert set(os.listdir(d)) == before  # refused before anything was written


@pytest.mark.parametrize("kind", ["joint_name_200k", "tip_radius_abc", "surface_sphere_bare", "ramp_abc",
                                  "contact_float64", "f_n_des_int8_zeros"])
def test_hostile_rollout_message_names_the_field(kind, good_arrays, tmp_path):
    from softtip_pin.exceptions import SofttipError

    d = _write_npz(tmp_path / "run", _hostile_arrays(kind, good_arrays))
    field = {"joint_name_200k": "meta.joint_names[0]", "tip_radius_abc": "meta.tip.radius",
             "surface_sphere_bare": "meta.surface.center", "ramp_abc": "meta.scenario.setpoints.ramp",
             "contact_float64": "'contact'", "f_n_des_int8_zeros": "'f_n_des'"}[kind]
    with pytest.raises(SofttipError, match=field.replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        Rollout.load(d / "rollout.npz")


def _round_trip_cases():
    from softtip_pin.control.factory import CONTROLLERS
    from softtip_pin.sim.scenario import SCENARIOS

    cases = [(name, "mifrenn", {}, BACKENDS[-1]) for name in SCENARIOS]
    cases += [("paper", c, {}, b) for c in CONTROLLERS for b in BACKENDS]
    cases += [("paper", "oracle", {"robot": rb}, BACKENDS[-1]) for rb in ("ur5", "panda", "z1")]
    cases += [("paper", "oracle", {"surface_shape": "cylinder", "surface_inside": True}, b) for b in BACKENDS]
    cases += [("paper", "adaptive", {"surface_shape": "sphere"}, "python"), ("noisy", "oracle", {}, "python")]
    return cases


@pytest.mark.parametrize("scenario,controller,changes,backend", _round_trip_cases())
def test_every_legitimate_rollout_still_loads(scenario, controller, changes, backend, tmp_path):
    """The schema admits what Rollout.save writes: scenarios, controllers, robots, surfaces, both backends."""
    from softtip_pin.sim.scenario import SCENARIOS, run_scenario

    r = run_scenario(SCENARIOS[scenario].with_(duration=0.03, **changes), controller, backend=backend)
    r.meta["changed"] = [f"{k}={v}" for k, v in changes.items()]  # as softtip run adds them
    r.meta["notes"] = ["a note"]
    back = Rollout.load(r.save(tmp_path / "r.npz"))
    assert back.equals(r)


def test_own_controller_and_empty_meta_rollouts_still_load(arm, tmp_path):
    """A rollout of the API with a controller of one's own, one's own meta, and one built by hand with none."""
    import softtip_pin as st
    from softtip_pin.sim.scenario import PAPER

    sc, arm, _ = PAPER.with_(duration=0.02).prepared()

    def mine(t, q, v, sensors):
        return np.zeros(arm.nv)

    r = st.simulate(arm, sc.tip, sc.surface(), mine, sc.q0, duration=0.02,
                    meta={"experiment": {"id": 7, "tags": ["a"]}})
    assert Rollout.load(r.save(tmp_path / "mine.npz")).equals(r)
    bare = Rollout(**{f: getattr(r, f) for f in ("t", "q", "v", "tau", "p", "theta_p", "f_n", "f_t", "f_t2", "f_c",
                                                 "lam", "wrench", "contact", "slip", "cone_ratio", "o4", "o5", "op",
                                                 "f_n_des", "f_t_des", "kinetic", "potential", "elastic")})
    assert Rollout.load(bare.save(tmp_path / "bare.npz")).equals(bare)


# --- item 6: a folder's own files (the manifest, summary.json) read whole -------------------------------
def _deep(n: int) -> str:
    return "[" * n + "]" * n


FOLDER_FILES = {
    "manifest_files_list": (".softtip-files.json", '{"written_by": "softtip", "files": []}'),
    "manifest_files_string": (".softtip-files.json", '{"written_by": "softtip", "files": "forces.png"}'),
    "manifest_deep_100k": (".softtip-files.json", '{"files": ' + _deep(100_000) + "}"),
    "manifest_nul_name": (".softtip-files.json", '{"files": {"forces\\u0000.png": {"size": 1, "mtime_ns": 1}}}'),
    "manifest_entry_number": (".softtip-files.json", '{"files": {"forces.png": 5}}'),
    "manifest_huge_int": (".softtip-files.json", '{"files": {"forces.png": {"size": ' + "9" * 400 + "}}}"),
    "summary_deep_100k": ("summary.json", _deep(100_000)),
    "summary_list": ("summary.json", "[]"),
    "summary_changed_number": ("summary.json", '{"controller": "oracle", "scenario": "paper", "run": {"changed": 5}}'),
    "summary_run_list": ("summary.json", '{"controller": "oracle", "run": ["paper"]}'),
    "summary_not_utf8": ("summary.json", b"\xff\xfe{}"),
}


@pytest.mark.parametrize("kind", list(FOLDER_FILES))
def test_run_into_a_folder_with_hostile_own_files_is_one_line(kind, tmp_path, capsys):
    out = tmp_path / "D"
    out.mkdir()
    name, content = FOLDER_FILES[kind]
    (out / name).write_bytes(content if isinstance(content, bytes) else content.encode())
    code = main([*RUN, "--out", str(out)])
    captured = capsys.readouterr()
    if name == "summary.json":  # not a summary softtip can read: a file softtip did not write
        assert code == 2, captured.err
        _one_line_error(captured.err)
        assert "summary.json" in captured.err and "--force" in captured.err
        assert (out / name).read_bytes() == (content if isinstance(content, bytes) else content.encode())
        assert main([*RUN, "--out", str(out), "--force"]) == 0
    else:  # a damaged manifest proves nothing: nothing removed, a new one written, said in one line
        assert code == 0, captured.err
        assert "internal error" not in captured.err and "Traceback" not in captured.err
        assert f"{name} was damaged" in captured.out
        assert json.loads((out / name).read_text())["format"] == 2
    capsys.readouterr()
    assert main([*RUN, "--out", str(out)]) == 0  # and the same run again replaces its own


# --- item 7: a killed run can be re-run ------------------------------------------------------------------
KILLER = textwrap.dedent("""
    import os, signal, sys
    real = os.replace
    def replace(src, dst, *a, **k):
        real(src, dst, *a, **k)
        if os.path.basename(str(dst)) == "forces.png":  # killed as forces.png appears
            os.kill(os.getpid(), getattr(signal, sys.argv[1]))
    os.replace = replace
    from softtip_pin.cli import main
    sys.exit(main(sys.argv[2:]))
""")


@pytest.mark.parametrize("sig", ["SIGKILL", "SIGTERM"])
def test_a_run_killed_as_a_figure_appears_can_be_rerun(sig, tmp_path, capsys):
    out = tmp_path / "D"
    argv = ["run", "--duration", "0.2", "--no-html", "--out", str(out)]
    proc = subprocess.run([sys.executable, "-c", KILLER, sig, *argv], capture_output=True, text=True, timeout=600)
    assert proc.returncode == (-9 if sig == "SIGKILL" else 143), proc.stderr
    assert (out / "forces.png").is_file()
    manifest = json.loads((out / ".softtip-files.json").read_text())
    assert manifest["files"]["forces.png"]["sha256"] == hashlib.sha256((out / "forces.png").read_bytes()).hexdigest()
    assert main(argv) == 0, capsys.readouterr().err  # the same run again replaces its own files
    names = set(json.loads((out / ".softtip-files.json").read_text())["files"])
    assert {"rollout.npz", "summary.json", "forces.png", "errors.png", "contact.png", "joints.png"} <= names
    assert all(v["state"] == "written" for v in json.loads((out / ".softtip-files.json").read_text())["files"].values())


# --- item 8: nothing is deleted that the manifest cannot prove softtip wrote ----------------------------
def _forged(out: Path, name: str, style: str) -> dict:
    p = out / name
    st = os.stat(p)
    if style == "size_mtime":
        return {"size": st.st_size, "mtime_ns": st.st_mtime_ns}
    return {"sha256": hashlib.sha256(p.read_bytes()).hexdigest(), "size": st.st_size, "state": "written"}


@pytest.mark.parametrize("style", ["size_mtime", "sha256"])
@pytest.mark.parametrize("fmt", [None, 2])
def test_a_forged_manifest_entry_deletes_no_user_file(style, fmt, tmp_path, capsys):
    out = tmp_path / "D"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    (out / "forces.png").write_bytes(b"my own figure, not softtip's")
    files = {"notes.txt": _forged(out, "notes.txt", style)}
    if style == "size_mtime":  # a format-1 entry for a softtip name proves nothing either
        files["forces.png"] = _forged(out, "forces.png", style)
    manifest = {"written_by": "softtip", "files": files, **({"format": fmt} if fmt else {})}
    (out / ".softtip-files.json").write_text(json.dumps(manifest))
    code = main([*RUN, "--out", str(out), "--force"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert (out / "notes.txt").read_text() == "my notes"


def test_an_older_manifest_keeps_its_folder_working_and_removes_nothing(tmp_path, capsys):
    """A folder of softtip 0.2–0.4 (manifest of sizes and times): the same run again works, nothing is removed."""
    out = tmp_path / "D"
    assert main(["run", "--controller", "mifrenn", "--duration", "0.05", "--no-html", "--out", str(out)]) == 0
    files = {}
    for name in json.loads((out / ".softtip-files.json").read_text())["files"]:
        st = os.stat(out / name)
        files[name] = {"size": st.st_size, "mtime_ns": st.st_mtime_ns}
    (out / ".softtip-files.json").write_text(json.dumps({"written_by": "softtip", "files": files}))
    capsys.readouterr()
    # the same run again: its files replaced without --force, a line says the old manifest proves nothing
    assert main(["run", "--controller", "mifrenn", "--duration", "0.05", "--no-html", "--out", str(out)]) == 0
    assert "older softtip" in capsys.readouterr().out
    # rewrite as format 1 again, then an oracle run (no mifrenn.png): the unproven mifrenn.png is kept, said so
    files = {n: {"size": os.stat(out / n).st_size, "mtime_ns": os.stat(out / n).st_mtime_ns}
             for n in json.loads((out / ".softtip-files.json").read_text())["files"]}
    (out / ".softtip-files.json").write_text(json.dumps({"written_by": "softtip", "files": files}))
    assert main([*RUN, "--out", str(out), "--force"]) == 0
    text = capsys.readouterr().out
    assert (out / "mifrenn.png").is_file() and "mifrenn.png" in text and "left as they are" in text


def test_a_proven_file_is_removed_an_edited_one_kept(tmp_path, capsys):
    """The hash decides: softtip's own mifrenn.png is removed by an oracle run, one the user edited is kept."""
    out = tmp_path / "D"
    mif = ["run", "--controller", "mifrenn", "--duration", "0.05", "--no-html", "--out", str(out)]
    assert main(mif) == 0
    assert main([*RUN, "--out", str(out), "--force"]) == 0
    assert not (out / "mifrenn.png").exists()
    assert main([*mif, "--force"]) == 0
    data = bytearray((out / "mifrenn.png").read_bytes())
    data[-1] ^= 1  # same size, one bit changed: not softtip's any more
    (out / "mifrenn.png").write_bytes(bytes(data))
    assert main([*RUN, "--out", str(out), "--force"]) == 0
    assert (out / "mifrenn.png").read_bytes() == bytes(data)


# --- item 2 (plot's part): SIGTERM honoured while plot reads a hostile rollout ------------------------------
@pytest.mark.parametrize("kind", ["joint_name_3MB", "changed_200k_items", "tip_frame_list_100k"])
def test_plot_of_a_hostile_rollout_ends_on_sigterm(kind, good_arrays, tmp_path):
    d = _write_npz(tmp_path / "run", _hostile_arrays(kind, good_arrays))
    proc = subprocess.Popen([sys.executable, "-m", "softtip_pin", "plot", str(d)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(1.5)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)  # a hang guard, not a speed: main ran for minutes, ignoring it
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    # 2: refused before the signal came; 143: the signal ended it; -15: it came before the handler was installed
    assert proc.returncode in (2, 143, -signal.SIGTERM), err
    assert "Traceback" not in err and "internal error" not in err, err


def test_plot_keeps_the_runs_files_in_the_manifest(tmp_path, capsys):
    """`softtip plot` into a run's folder keeps rollout.npz and summary.json recorded: the run can be re-run."""
    out = tmp_path / "D"
    assert main([*RUN, "--out", str(out)]) == 0
    assert main(["plot", str(out)]) == 0
    names = set(json.loads((out / ".softtip-files.json").read_text())["files"])
    assert {"rollout.npz", "summary.json", "forces.png"} <= names
    capsys.readouterr()
    assert main([*RUN, "--out", str(out)]) == 0, capsys.readouterr().err


def test_bounded_parse_counts_depth_outside_strings_and_bounds_every_value():
    from softtip_pin._validate import SchemaFault, parse_json

    assert parse_json('{"a": "[[[[[[", "b": [[1], {"c": [2]}]}', 1000, max_depth=4) == \
        {"a": "[[[[[[", "b": [[1], {"c": [2]}]}  # brackets inside a string are not nesting
    for text, needle in [("[" * 40 + "]" * 40, "levels deep"), ('{"x": ' + "9" * 400 + "}", "digits"),
                         (json.dumps({"a": [{"b": "x" * 200_001}]}), "a[0].b is a text of 200001"),
                         (json.dumps(list(range(200_000))), "more than"), ("[1,", "not valid JSON"),
                         (b"\xff", "not UTF-8")]:
        with pytest.raises(SchemaFault, match=needle.replace("[", r"\[").replace("]", r"\]")):
            parse_json(text, 10**7)

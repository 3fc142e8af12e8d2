"""Issue 20 (reliability, third round): each test names its item; each failed on the code before the fix.

The "before" runs: the branch point (45b77b3) exported with its own kernel, the tests run against it
(docs/reliability.md, "How the tests were checked against the unfixed code").
"""

import json
import os
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from bounds import allocates_at_most

import softtip_pin as st
from softtip_pin.cli import main
from softtip_pin.sim import kernel

SECRET = b"softtip-test-secret: never in a page, 36+ bytes of it......\n"
BACKENDS = ["python"] + (["kernel"] if kernel.available() else [])


def _one_line_error(err: str) -> None:
    assert err.startswith("softtip: error: ") and err.strip().count("\n") == 0, err
    assert "Traceback" not in err


@pytest.fixture(scope="module")
def short_rollout(arm):
    from softtip_pin.sim.scenario import PAPER, run_scenario

    return run_scenario(PAPER.with_(duration=0.05), "damping", arm=arm)


# --- item 1: no local file in the page, through any mesh format; refused before anything is written ---------
def _robot_with_mesh(tmp_path: Path, mesh_name: str, files: dict) -> Path:
    """The shipped arm's URDF in tmp_path/robot, its tip's sphere drawn by ``meshes/<mesh_name>``."""
    d = tmp_path / "robot"
    (d / "meshes").mkdir(parents=True)
    text = st.arm_urdf_string().replace('<sphere radius="0.015"/>', f'<mesh filename="meshes/{mesh_name}"/>', 1)
    assert mesh_name in text
    (d / "robot.urdf").write_text(text)
    for name, data in files.items():
        (d / "meshes" / name).write_bytes(data if isinstance(data, bytes) else data.encode())
    return d / "robot.urdf"


def _gltf(buffer_uri: str, image_uri: str | None = None) -> dict:
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
           "buffers": [{"uri": buffer_uri, "byteLength": 36}],
           "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                          "max": [1, 1, 1], "min": [0, 0, 0]}]}
    if image_uri is not None:
        doc["images"] = [{"uri": image_uri}]
    return doc


def _glb(doc: dict) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    return b"glTF" + struct.pack("<II", 2, 12 + 8 + len(js)) + struct.pack("<II", len(js), 0x4E4F534A) + js


TRIANGLE = struct.pack("<9f", 0, 0, 0, 0.01, 0, 0, 0, 0.01, 0)


def _hostile_mesh(kind: str, secret: Path) -> tuple[str, dict]:
    rel = os.path.relpath(secret, secret.parent.parent / "robot" / "meshes")  # ../../outside/secret.bin
    if kind == "gltf_buffer_up":
        return "m.gltf", {"m.gltf": json.dumps(_gltf(rel))}
    if kind == "gltf_buffer_absolute":
        return "m.gltf", {"m.gltf": json.dumps(_gltf(str(secret)))}
    if kind == "gltf_buffer_file_url":
        return "m.gltf", {"m.gltf": json.dumps(_gltf(f"file://{secret}"))}
    if kind == "gltf_buffer_percent":
        return "m.gltf", {"m.gltf": json.dumps(_gltf(rel.replace("/", "%2F").replace(".", "%2E")))}
    if kind == "gltf_image":
        import base64

        inline = "data:application/octet-stream;base64," + base64.b64encode(TRIANGLE).decode()
        return "m.gltf", {"m.gltf": json.dumps(_gltf(inline, image_uri=rel))}
    if kind == "glb_json_chunk":
        return "m.glb", {"m.glb": _glb(_gltf(rel))}
    if kind == "obj_mtllib":
        return "m.obj", {"m.obj": f"mtllib {rel}\nv 0 0 0\nv 0.01 0 0\nv 0 0.01 0\nf 1 2 3\n"}
    if kind == "obj_texture":
        return "m.obj", {"m.obj": "mtllib m.mtl\nusemtl a\nv 0 0 0\nv 0.01 0 0\nv 0 0.01 0\nf 1 2 3\n",
                         "m.mtl": f"newmtl a\nKd 1 1 1\nmap_Kd {rel}\n"}
    if kind == "ply_texture":
        return "m.ply", {"m.ply": (f"ply\nformat ascii 1.0\ncomment TextureFile {rel}\nelement vertex 3\n"
                                   "property float x\nproperty float y\nproperty float z\nelement face 1\n"
                                   "property list uchar int vertex_indices\nend_header\n0 0 0\n0.01 0 0\n0 0.01 0\n"
                                   "3 0 1 2\n")}
    raise AssertionError(kind)


HOSTILE_MESHES = ["gltf_buffer_up", "gltf_buffer_absolute", "gltf_buffer_file_url", "gltf_buffer_percent",
                  "gltf_image", "glb_json_chunk", "obj_mtllib", "obj_texture", "ply_texture"]


def _secret(tmp_path: Path) -> Path:
    p = tmp_path / "outside" / "secret.bin"
    p.parent.mkdir(exist_ok=True)
    p.write_bytes(SECRET)
    return p


@pytest.mark.parametrize("kind", HOSTILE_MESHES)
def test_mesh_reference_outside_the_robot_refused_before_run_writes(kind, tmp_path, capsys):
    mesh, files = _hostile_mesh(kind, _secret(tmp_path))
    urdf = _robot_with_mesh(tmp_path, mesh, files)
    out = tmp_path / "o"
    code = main(["run", "--urdf", str(urdf), "--duration", "0.05", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    _one_line_error(err)
    assert "outside the robot's folder" in err or "URL scheme" in err
    assert not out.exists() or not any(out.iterdir()), sorted(os.listdir(out))  # nothing written


@pytest.mark.parametrize("kind", ["gltf_buffer_up", "obj_texture"])
@pytest.mark.parametrize("command", ["plot", "view"])
def test_mesh_reference_outside_refused_by_plot_html_and_view(kind, command, short_rollout, tmp_path, capsys):
    mesh, files = _hostile_mesh(kind, _secret(tmp_path))
    urdf = _robot_with_mesh(tmp_path, mesh, files)
    r = short_rollout.truncated(len(short_rollout))
    r.meta["urdf"] = str(urdf)
    run = tmp_path / "run"
    run.mkdir()
    r.save(run / "rollout.npz")
    argv = ["plot", str(run), "--html"] if command == "plot" else ["view", str(run), "--seconds", "0.1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    _one_line_error(err)
    assert "outside the robot's folder" in err
    assert sorted(os.listdir(run)) == ["rollout.npz"]  # no figure, no page


def test_gltf_inline_and_inside_references_are_drawn(short_rollout, tmp_path):
    import base64

    import softtip_viz as sv

    inline = "data:application/octet-stream;base64," + base64.b64encode(TRIANGLE).decode()
    urdf = _robot_with_mesh(tmp_path, "m.gltf", {"m.gltf": json.dumps(_gltf(inline)), "b.bin": TRIANGLE})
    r = short_rollout.truncated(len(short_rollout))
    r.meta["urdf"] = str(urdf)
    assert sv.export_html(r, tmp_path / "p.html").stat().st_size > 0
    (urdf.parent / "meshes" / "m.gltf").write_text(json.dumps(_gltf("b.bin")))  # a buffer beside the mesh
    assert sv.export_html(r, tmp_path / "q.html").stat().st_size > 0


# --- item 2: user code cannot crash or corrupt the kernel; both backends agree -------------------------------
class _Holds:
    """Gravity compensation and damping (it rests above the plate), with the set-points it is given."""

    def __init__(self, arm, targets=..., setpoints=None):
        self.arm = arm
        if targets is not ...:
            self.targets = targets
        if setpoints is not None:
            self.setpoints = setpoints

    def __call__(self, t, q, v, sensors):
        return self.arm.gravity(q) - 0.5 * v


def _run(controller, backend, duration=0.05, **kw):
    from softtip_pin.sim.scenario import PAPER, run_scenario

    kw.setdefault("raise_on_error", True)
    return run_scenario(PAPER, controller, duration=duration, backend=backend, **kw)


BAD_TARGETS = [(1.0,), (), (1.0, 0.3, 0.0), "ab", (1.0, "x"), (True, 0.0), None, 3.0, (1.0, None), {"a": 1, "b": 2}]


@pytest.mark.parametrize("bad", BAD_TARGETS, ids=repr)
def test_bad_targets_same_project_error_on_both_backends(arm, bad):
    messages = {}
    for backend in BACKENDS:
        with pytest.raises(st.SimulationError, match="not two real numbers") as e:
            _run(_Holds(arm, targets=bad), backend)
        messages[backend] = str(e.value)
        assert e.value.rollout is not None
    assert len(set(messages.values())) == 1, messages


@pytest.mark.parametrize("backend", BACKENDS)
def test_setpoints_of_three_refused_and_a_list_accepted(arm, backend):
    with pytest.raises(st.SimulationError, match="not two real numbers"):
        _run(_Holds(arm, setpoints=lambda t: (1.0, 0.3, 0.0)), backend)
    r = _run(_Holds(arm, targets=[1.0, 0.25]), backend)  # a list of two: accepted on both
    assert r.success and np.all(r.f_n_des == 1.0) and np.all(r.f_t_des == 0.25)
    r = _run(_Holds(arm, targets=np.array([1.0, 0.25])), backend)
    assert r.success and np.all(r.f_t_des == 0.25)


class _Reallocates(_Holds):
    """Tries to resize or replace every buffer it is handed, at every call, and counts what was allowed."""

    def __init__(self, arm):
        super().__init__(arm)
        self.allowed = []

    def __call__(self, t, q, v, sensors):
        attacks = {
            "q.resize": lambda: q.resize(4096, refcheck=False),
            "v.resize": lambda: v.resize(4096, refcheck=False),
            "wrench.resize": lambda: sensors.wrench.resize(4096, refcheck=False),
            "_w.resize": lambda: sensors._w.resize(4096, refcheck=False),
            "_w replaced": lambda: setattr(sensors, "_w", np.zeros(6)),
            "q.base shrunk": lambda: q.base.__delitem__(slice(None)),
            "wrench.base shrunk": lambda: sensors.wrench.base.__delitem__(slice(None)),
        }
        for name, attack in attacks.items():
            try:
                attack()
            except (ValueError, BufferError, AttributeError, TypeError):
                continue
            self.allowed.append(name)
        return super().__call__(t, q, v, sensors)


@pytest.mark.parametrize("backend", BACKENDS)
def test_controller_cannot_reallocate_what_it_is_handed(arm, backend):
    from softtip_pin.sim.scenario import PAPER

    c = _Reallocates(arm)
    r = _run(c, backend, duration=0.2)
    assert not c.allowed, sorted(set(c.allowed))
    ref = _run(_Holds(arm), backend, duration=0.2)
    np.testing.assert_array_equal(r.q, ref.q)
    np.testing.assert_array_equal(r.wrench, ref.wrench)
    assert PAPER.duration > 0.2


@pytest.mark.parametrize("at", [0.3, 1.0])
@pytest.mark.parametrize("backend", BACKENDS)
def test_ctrl_c_in_progress_keeps_the_partial_rollout(arm, backend, at):
    def progress(f):
        if f >= at:
            raise KeyboardInterrupt

    try:
        with pytest.raises(st.SimulationInterrupted) as e:
            _run(_Holds(arm), backend, duration=0.5, progress=progress)
    except KeyboardInterrupt:
        pytest.fail("the KeyboardInterrupt raised in progress escaped raw: the partial rollout is lost")
    r = e.value.rollout
    assert r is not None and len(r) > 10 and np.isfinite(r.q).all()
    # stopped at the first report at or after the fraction (the kernel reports every 64 steps: 64 ms here)
    assert 0.5 * at - 0.011 <= r.t[-1] <= 0.5 * at + 64e-3 + 1e-9


# --- item 3: the kernel never uses a stale robot ---------------------------------------------------------------
def _both_backends(arm, sc, plant, controller, duration=0.3):
    q0, v0 = sc.initial_state(arm)
    return {b: st.simulate(arm, sc.tip, sc.surface(), controller, q0, v0, duration, sc.dt, plant=plant, backend=b)
            for b in BACKENDS}


@pytest.mark.skipif(not kernel.available(), reason="the compiled kernel is not installed")
@pytest.mark.parametrize("change", ["gravity", "mass", "armature"])
def test_kernel_sees_a_model_changed_between_two_calls(change):
    import pinocchio as pin

    from softtip_pin.physics.plant import Plant
    from softtip_pin.sim.scenario import PAPER

    arm = st.load_arm()  # its own: changed below
    sc, arm, _ = PAPER.prepared(arm)
    plant = Plant(arm, sc.tip, sc.surface())

    tau0 = arm.gravity(sc.initial_state(arm)[0])  # held fixed: what the model change moves is then seen

    def falls(t, q, v, sensors):
        return 0.8 * tau0 - 0.5 * v

    first = _both_backends(arm, sc, plant, falls)
    assert first["python"].success
    np.testing.assert_allclose(first["kernel"].q, first["python"].q, atol=1e-9)
    m = arm.model
    if change == "gravity":
        m.gravity = pin.Motion.Zero()  # switched off
    elif change == "mass":
        inertia = m.inertias[2]
        m.inertias[2] = pin.Inertia(3.0 * inertia.mass, inertia.lever, inertia.inertia)
    else:
        m.armature = np.full(arm.nv, 0.05)  # rotor inertia on every joint
    second = _both_backends(arm, sc, plant, falls)
    assert np.abs(second["python"].q[-1] - first["python"].q[-1]).max() > 1e-3  # the change matters
    np.testing.assert_allclose(second["kernel"].q, second["python"].q, atol=1e-9)  # and the kernel saw it


# --- item 4: output folders: never through a link, never a user's file deleted --------------------------------
VICTIM = "the user's precious file\n"


def _plant_link(folder: Path, name: str, tmp_path: Path) -> Path:
    victim = tmp_path / f"victim-{name.strip('.')}"
    victim.write_text(VICTIM)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).symlink_to(victim)
    return victim


@pytest.mark.parametrize("name", [".softtip.lock", ".softtip-write-test"])
def test_run_never_writes_through_a_link_in_out(name, tmp_path, capsys):
    out = tmp_path / "o"
    victim = _plant_link(out, name, tmp_path)
    code = main(["run", "--controller", "oracle", "--duration", "0.05", "--no-html", "--out", str(out)])
    err = capsys.readouterr().err
    assert victim.read_text() == VICTIM
    if name == ".softtip.lock":
        assert code == 2 and "symbolic link" in err
        _one_line_error(err)
    else:
        assert code == 0, err  # the probe is a fresh unique name: the link is not touched
        assert (out / name).is_symlink()


SWEEP = ["sweep", "--knowledge", "1", "--kv", "1", "--duration", "0.1", "--processes", "1"]


@pytest.mark.parametrize("name", ["results.jsonl", "results.jsonl.lock"])
def test_sweep_never_reads_or_writes_through_a_link(name, tmp_path, capsys):
    out = tmp_path / "o"
    victim = _plant_link(out, name, tmp_path)
    code = main([*SWEEP, "--out", str(out)])
    err = capsys.readouterr().err
    assert victim.read_text() == VICTIM
    assert code == 2 and "symbolic link" in err, err
    _one_line_error(err)


@pytest.mark.parametrize("name", ["spectral.csv", "spectral.png"])
def test_stability_outputs_replace_a_link_never_write_through_it(name, tmp_path, capsys):
    out = tmp_path / "o"
    victim = _plant_link(out, name, tmp_path)
    code = main(["stability", "--knowledge", "1", "--kv", "1", "--processes", "1", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    assert victim.read_text() == VICTIM
    assert not (out / name).is_symlink() and (out / name).stat().st_size > 0


def test_run_deletes_no_file_it_did_not_write(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    mine = {"summary.json": '{"my": "own summary"}\n', "mifrenn.png": "my figure", "rollout.html": "my page",
            "notes.txt": "my notes"}
    for name, text in mine.items():
        (out / name).write_text(text)
    argv = ["run", "--controller", "oracle", "--duration", "0.05", "--no-html", "--out", str(out)]
    assert main(argv) == 2  # it would replace summary.json, which softtip did not write
    err = capsys.readouterr().err
    _one_line_error(err)
    assert "--force" in err
    assert {n: (out / n).read_text() for n in mine} == mine
    assert main([*argv, "--force"]) == 0  # replaces summary.json, as asked; deletes nothing else
    for name in ("mifrenn.png", "rollout.html", "notes.txt"):
        assert (out / name).read_text() == mine[name]
    assert json.loads((out / "summary.json").read_text())["controller"] == "oracle"


def test_rerun_clears_only_what_the_previous_run_recorded(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", "--controller", "mifrenn", "--duration", "0.05", "--out", str(out)]) == 0
    assert (out / "mifrenn.png").is_file() and (out / "rollout.html").is_file()
    (out / "notes.txt").write_text("my notes")
    # an oracle run draws no mifrenn.png and, with --no-html, no page: the earlier run's are removed
    assert main(["run", "--controller", "oracle", "--duration", "0.05", "--no-html", "--out", str(out),
                 "--force"]) == 0  # other parameters than the folder's run: --force
    assert not (out / "mifrenn.png").exists() and not (out / "rollout.html").exists()
    assert (out / "notes.txt").read_text() == "my notes"
    # a figure the user replaced after the run is theirs now: kept
    assert main(["run", "--controller", "mifrenn", "--duration", "0.05", "--no-html", "--out", str(out),
                 "--force"]) == 0
    (out / "mifrenn.png").write_bytes(b"edited by the user")
    assert main(["run", "--controller", "oracle", "--duration", "0.05", "--no-html", "--out", str(out),
                 "--force"]) == 0
    assert (out / "mifrenn.png").read_bytes() == b"edited by the user"


# --- item 6: signals are never lost ----------------------------------------------------------------------------
def test_a_signal_swallowed_by_a_library_is_raised_again():
    """trimesh wraps imports in ``except BaseException``: the recorded signal is raised at the next checkpoint."""
    import signal

    from softtip_pin import _interrupts

    previous = _interrupts.install()
    try:
        try:  # what trimesh does around its optional imports
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.5)
        except BaseException:  # noqa: BLE001
            pass
        with pytest.raises(_interrupts.Terminated):
            _interrupts.raise_pending()
        assert _interrupts.pending() is None and _interrupts.was_terminated()
    finally:
        _interrupts.restore(previous)
        _interrupts._RECEIVED.clear()
        _interrupts.acknowledge()


def test_main_exits_143_when_a_library_swallowed_sigterm(tmp_path, monkeypatch, capsys):
    """A command that finished although SIGTERM came (swallowed on the way) still exits 143, not 0."""
    import signal

    from softtip_pin import _interrupts
    from softtip_pin.cli import info

    real = info._cmd_info

    def swallowing(args):
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.5)
        except BaseException:  # noqa: BLE001 - as trimesh does
            pass
        return real(args)

    monkeypatch.setattr(info, "_cmd_info", swallowing)
    try:
        code = main(["info"])
    finally:
        _interrupts._RECEIVED.clear()
        _interrupts.acknowledge()
    assert code == 143, capsys.readouterr().err



def test_main_exits_143_when_a_library_turned_sigterm_into_another_error(monkeypatch, capsys):
    """Found by the CI trial: SIGTERM while matplotlib drew came out as "ValueError: Invalid affine transformation
    matrix" (the transform cut mid-way), and softtip reported an internal error, exit 1. The signal came first:
    exit 143, "terminated"."""
    import signal

    from softtip_pin import _interrupts
    from softtip_pin.cli import info

    def drawing(args):
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.5)
        except BaseException:  # noqa: BLE001 - a library that catches it, then fails in its own way
            raise ValueError("Invalid affine transformation matrix") from None

    monkeypatch.setattr(info, "_cmd_info", drawing)
    try:
        code = main(["info"])
    finally:
        _interrupts._RECEIVED.clear()
        _interrupts.acknowledge()
    err = capsys.readouterr().err
    assert code == 143 and "terminated" in err and "internal error" not in err, err


def _softtip_proc(*argv):
    return subprocess.Popen([sys.executable, "-m", "softtip_pin", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_sigterm_during_the_replay_exits_143(tmp_path, short_rollout):
    short_rollout.save(tmp_path / "rollout.npz")
    proc = _softtip_proc("view", str(tmp_path), "--seconds", "60")
    try:
        for line in proc.stdout:
            if line.startswith("replaying"):
                break
        time.sleep(0.3)
        proc.send_signal(__import__("signal").SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 143, err
    assert "Traceback" not in err


def test_stale_temporaries_of_a_killed_run_are_removed(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", "--controller", "oracle", "--duration", "0.05", "--no-html", "--out", str(out)]) == 0
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()  # a pid that has exited
    stale = [out / f".errors.png.{dead}.abcd1234.tmp", out / f".rollout.npz.{dead}.zz_99xyz.tmp",
             out / ".summary.json.k3j4h5g6.tmp"]
    live = out / f".forces.png.{os.getpid()}.abcd1234.tmp"  # a live writer's (this process): kept
    for p in [*stale, live]:
        p.write_bytes(b"half-written")
    assert main(["run", "--controller", "oracle", "--duration", "0.05", "--no-html", "--out", str(out)]) == 0
    assert not any(p.exists() for p in stale), [p.name for p in stale if p.exists()]
    assert live.exists()
    assert not [n for n in os.listdir(out) if n.endswith(".tmp") and n != live.name]


SIGNAL_TRIALS = int(os.environ.get("SOFTTIP_SIGNAL_TRIALS", "20"))


@pytest.mark.slow
def test_sigterm_at_random_moments_is_never_lost(tmp_path):
    """SIGTERM at a random moment of a whole ``softtip run`` (imports, simulation, figures, page): exit 143."""
    import signal

    rng = np.random.default_rng(20)
    t0 = time.monotonic()
    probe = subprocess.run([sys.executable, "-m", "softtip_pin", "run", "--duration", "0.5", "--out",
                            str(tmp_path / "probe")], capture_output=True, text=True, timeout=300)
    assert probe.returncode == 0, probe.stderr
    whole = time.monotonic() - t0
    counts = {"143": 0, "finished first": 0, "killed before the handler": 0, "killed in the interpreter's exit": 0,
              "lost": 0, "other": 0}
    for i in range(SIGNAL_TRIALS):
        proc = _softtip_proc("run", "--duration", "0.5", "--out", str(tmp_path / f"t{i}"))
        time.sleep(float(rng.uniform(0.05, 0.95 * whole)))
        if proc.poll() is not None:
            proc.communicate()
            counts["finished first"] += 1
            continue
        proc.send_signal(signal.SIGTERM)
        try:
            _, err = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:  # went on serving or hung: lost
            proc.kill()
            _, err = proc.communicate()
            counts["lost"] += 1
            continue
        if proc.returncode == 143 and "Traceback" not in err:
            counts["143"] += 1
        elif proc.returncode == -signal.SIGTERM and not (tmp_path / f"t{i}").exists():
            # during the interpreter's start, before main() installs the handler: the default action ended it,
            # nothing begun
            counts["killed before the handler"] += 1
        elif proc.returncode == -signal.SIGTERM:
            # after main() returned: CPython's finalization puts the default handlers back, so a SIGTERM in the
            # last moments of the interpreter's exit ends it by the default action. The command had finished:
            # every file is in place (the page is written last), none half-written (the .tmp check below)
            counts["killed in the interpreter's exit"] += 1
            assert (tmp_path / f"t{i}" / "summary.json").is_file() and (tmp_path / f"t{i}" / "rollout.html").is_file()
        elif proc.returncode == 0:
            counts["lost"] += 1
        else:
            counts["other"] += 1
            print(proc.returncode, err[-500:])
        assert not [n for n in os.listdir(tmp_path / f"t{i}") if n.endswith(".tmp")] \
            if (tmp_path / f"t{i}").exists() else True
    print(f"SIGTERM trials ({SIGNAL_TRIALS}, run of {whole:.1f} s): {counts}")
    assert counts["lost"] == 0 and counts["other"] == 0, counts
    assert counts["143"] >= SIGNAL_TRIALS // 2


# --- items 8 and 9: one clear line instead of an internal error; degenerate values refused ---------------------
def _same_names_urdf(tmp_path: Path) -> Path:
    import re

    text = st.arm_urdf_string()
    joints = re.findall(r'<joint name="([^"]+)"', text)
    # the first joint renamed after the tip link: the tip frame "tip" would then be a link and a joint
    text = text.replace(f'<joint name="{joints[0]}"', '<joint name="tip"', 1)
    p = tmp_path / "same.urdf"
    p.write_text(text)
    return p


BAD_COMMANDS = [
    (["run", "--z0", "nan"], "--z0"),
    (["run", "--z0", "inf"], "--z0"),
    (["run", "--z0", "1e308"], "--z0"),
    (["run", "--tip-frame", "joint1"], "joint1"),
    (["run", "--tip-axis", "1e308 1e308 0"], "--tip-axis"),
    (["run", "--tip-axis", "0 0 0"], "--tip-axis"),
    (["stability", "--scenario", "foo"], "--scenario"),
    (["stability", "--processes", "-1"], "--processes"),
    (["stability", "--settle", "1e5"], "--settle"),
    (["stability", "--knowledge", "0:1:10000", "--kv", "0:1:10000"], "grid"),
    (["sweep", "--knowledge", "0:1:10000", "--kv", "0:1:10000"], "grid"),
    (["bench", "--duration", "nan"], "--duration"),
    (["info", "--robot", ""], "--robot"),
    (["run", "--robot", ""], "--robot"),
]


@pytest.mark.parametrize("argv,needle", BAD_COMMANDS, ids=lambda a: " ".join(a) if isinstance(a, list) else a)
def test_bad_input_one_clear_line(argv, needle, tmp_path, capsys):
    if "joint1" in argv and "joint1" not in st.arm_urdf_string():
        pytest.skip("the shipped arm has no frame joint1")
    out = ["--out", str(tmp_path / "o")] if argv[0] in ("run", "stability", "sweep") else []
    with allocates_at_most(256 << 20):  # refused before the run, the grid or the log is allocated
        try:
            code = main([*argv, *out])
        except SystemExit as e:  # argparse's refusal of a choice
            code = e.code
    err = capsys.readouterr().err
    assert code == 2, err
    _one_line_error(err)
    assert needle in err, err
    assert "internal error" not in err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_link_and_joint_with_one_name_refused(tmp_path, capsys):
    p = _same_names_urdf(tmp_path)
    assert main(["check-urdf", str(p)]) == 2
    err = capsys.readouterr().err
    _one_line_error(err)
    assert "both a link and a joint" in err, err
    # a link and a joint of one name elsewhere (Unitree's z1 has one) still load: only the tip's is ambiguous


def _rollout_arrays(short_rollout, tmp_path) -> dict:
    p = short_rollout.save(tmp_path / "good.npz")
    with np.load(p) as z:
        return {k: z[k] for k in z.files}


def _hostile_rollout(kind: str, a: dict) -> dict:
    a = dict(a)
    if kind == "q_columns":
        a["q"] = np.hstack([a["q"], a["q"]])
    elif kind == "q_float16":
        a["q"] = a["q"].astype(np.float16)
    elif kind == "q_nan":
        a["q"] = a["q"].copy()
        a["q"][5, 1] = np.nan
    elif kind == "surface_string":
        h = json.loads(str(a["header_json"]))
        h["meta"]["surface"] = "plane"
        a["header_json"] = np.array(json.dumps(h))
    elif kind == "zero_samples":
        for k, v in a.items():
            if isinstance(v, np.ndarray) and v.ndim >= 1 and len(v) == len(a["t"]) and k != "header_json":
                a[k] = v[:0]
        a["t"] = a["t"][:0]
    elif kind == "t_huge":
        a["t"] = np.linspace(0, 1e308, len(a["t"]))
    elif kind == "controller_huge":
        h = json.loads(str(a["header_json"]))
        h["meta"]["controller"] = "x" * 5_000_000
        a["header_json"] = np.array(json.dumps(h))
    return a


HOSTILE_ROLLOUTS = ["q_columns", "q_float16", "q_nan", "surface_string", "zero_samples", "t_huge", "controller_huge"]


@pytest.mark.parametrize("kind", HOSTILE_ROLLOUTS)
@pytest.mark.parametrize("command", ["plot", "compare"])
def test_hostile_rollout_one_line(kind, command, short_rollout, tmp_path, capsys):
    import io

    a = _hostile_rollout(kind, _rollout_arrays(short_rollout, tmp_path))
    buf = io.BytesIO()
    np.savez_compressed(buf, **a)
    d = tmp_path / "run"
    d.mkdir()
    (d / "rollout.npz").write_bytes(buf.getvalue())
    with allocates_at_most(1 << 30):  # a 5 MB controller name: refused at once, not unpacked to 3 GB
        code = main([command, str(d)])
    err = capsys.readouterr().err
    if (command, kind) == ("compare", "q_columns"):  # compare reads forces and times only: the q columns
        assert code == 0 and "Traceback" not in err, err  # do not enter it, and it does not fail on them
        return
    assert code == 2, err
    _one_line_error(err)
    assert "rollout" in err and "internal error" not in err


def test_degenerate_python_values_refused():
    from softtip_pin.control.controllers import Setpoints

    with pytest.raises(st.ParameterError, match="radius"):
        st.SoftTip(radius="0.015")
    tip = st.SoftTip(radius=0.015)
    assert isinstance(tip.radius, float)
    for bad in [((math_nan := float("nan")), 1.0, 0.3), (float("inf"), 1.0, 0.3), (0.5, math_nan, 0.3)]:
        with pytest.raises(st.ParameterError, match="steps"):
            Setpoints(steps=(bad,))


def test_log_every_larger_than_the_rollout_refused_not_never_touched(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["run", "--scenario", "touchdown", "--duration", "1", "--no-html", "--out", str(out)]
    code = main([*argv, "--log-every", "1000000"])
    err = capsys.readouterr().err
    assert "never touched" not in err
    assert code == 2 and "--log-every" in err and "at most 10" in err, err
    _one_line_error(err)
    assert main([*argv, "--log-every", "10"]) == 0  # 100 of 1001 samples kept: the touchdown is seen
    assert json.loads((out / "summary.json").read_text())["touched"] is True


def test_sweep_labels_do_not_collide_when_w_rounds_alike():
    from softtip_pin.sim.scenario import PAPER
    from softtip_pin.studies.sweep import stability_map_jobs

    jobs = stability_map_jobs(PAPER, knowledge=[0.1231, 0.1234, 0.5], kv=[1.0, 1.00001])
    labels = [j.label for j in jobs]
    assert len(set(labels)) == 6, labels
    # a value that does not collide keeps its short label (earlier results resume); kv 1 and 1.00001 do collide
    assert "w=+0.500,kv=1.0" in labels and "w=+0.1231,kv=1.00001" in labels
    labels = [j.label for j in stability_map_jobs(PAPER, knowledge=[0.5, -1.0], kv=[1.0, 0.03])]
    assert labels == ["w=+0.500,kv=1", "w=+0.500,kv=0.03", "w=-1.000,kv=1", "w=-1.000,kv=0.03"]


# --- item 5: memory bounded everywhere --------------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_simulate_refuses_a_rollout_that_cannot_fit_up_front(arm, backend):
    from softtip_pin.sim.scenario import PAPER

    sc, arm_, _ = PAPER.prepared(arm)
    q0, v0 = sc.initial_state(arm_)
    with allocates_at_most(64 << 20), pytest.raises(st.ParameterError, match="GB") as e:  # before allocating
        st.simulate(arm_, sc.tip, sc.surface(), _Holds(arm_), q0, v0, duration=1e5, dt=1e-4, backend=backend)
    assert "log_every" in str(e.value) if backend == "kernel" else "backend='kernel'" in str(e.value)
    # the remedy works: what it names fits (the kernel allocates only the kept samples)
    if backend == "kernel":
        import re

        every = int(re.search(r"log_every=(\d+)", str(e.value)).group(1))
        from softtip_pin.sim.simulate import _check_memory

        _check_memory(arm_, _Holds(arm_), 1e5, 1e-4, every, "kernel", None)


def test_mifrenn_sizes_bounded():
    from softtip_pin.control.contact_id import MiFRENNSettings
    from softtip_pin.control.mifrenn import MiFRENN

    with allocates_at_most(16 << 20):  # 10^10 rules are refused from their count, never built
        for kw in ({"angle_sets": 10**5, "force_sets": 10**5}, {"angle_sets": 50, "force_sets": 50},
                   {"angle_sets": 2.5}, {"angle_sets": True}, {"angle_sets": 1}):
            with pytest.raises(st.ParameterError):
                MiFRENNSettings(**kw)
        with pytest.raises(st.ParameterError, match="rules"):
            MiFRENN(centers=[np.linspace(0, 1, 400)] * 2, widths=[0.1, 0.1], n_outputs=2)
    MiFRENNSettings(angle_sets=5, force_sets=5)  # legitimate sizes still build


def test_zipped_collada_that_inflates_past_the_budget_refused(tmp_path, capsys):
    import zipfile

    from softtip_pin.robot.mesh_paths import MAX_MESH_BYTES

    d = tmp_path / "robot"
    (d / "meshes").mkdir(parents=True)
    with zipfile.ZipFile(d / "meshes" / "m.zae", "w", zipfile.ZIP_DEFLATED) as z:
        with z.open("m.dae", "w", force_zip64=True) as fh:
            chunk = b"\0" * (1 << 20)
            for _ in range(MAX_MESH_BYTES // len(chunk) + 1):
                fh.write(chunk)
    assert (d / "meshes" / "m.zae").stat().st_size < 2e6  # small on disk
    text = st.arm_urdf_string().replace('<sphere radius="0.015"/>', '<mesh filename="meshes/m.zae"/>', 1)
    (d / "robot.urdf").write_text(text)
    with allocates_at_most(MAX_MESH_BYTES):  # refused from the zip's header, not by inflating it
        assert main(["check-urdf", str(d / "robot.urdf")]) == 2
    err = capsys.readouterr().err
    _one_line_error(err)
    assert "unpacks to" in err


def test_chain_whose_run_needs_several_data_refused(tmp_path):
    from softtip_pin.robot.model import DATA_PER_RUN, MAX_DATA_BYTES, data_memory_estimate

    assert data_memory_estimate(280) < MAX_DATA_BYTES < DATA_PER_RUN * data_memory_estimate(280)
    links = "".join(f'<link name="l{i}"><inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" '
                    'ixy="0" ixz="0" iyz="0"/></inertial></link>' for i in range(281))
    joints = "".join(f'<joint name="j{i}" type="revolute"><parent link="l{i}"/><child link="l{i + 1}"/>'
                     '<origin xyz="0 0 0.01"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" '
                     'velocity="1"/></joint>' for i in range(280))
    p = tmp_path / "chain.urdf"
    p.write_text(f'<robot name="c">{links}<link name="tip"/>{joints}<joint name="jt" type="fixed"><parent '
                 'link="l280"/><child link="tip"/></joint></robot>')
    with allocates_at_most(64 << 20), pytest.raises(st.URDFError, match="copies"):  # by the estimate, before
        st.load_arm(p)


# --- item 10: one Plant, two threads ----------------------------------------------------------------------------
def test_a_second_thread_in_a_plant_is_refused(arm):
    from softtip_pin.physics.plant import FREE, Plant, PlantBusyError, claimed
    from softtip_pin.sim.scenario import PAPER

    sc, arm_, _ = PAPER.prepared(arm)
    plant = Plant(arm_, sc.tip, sc.surface())
    q0, v0 = sc.initial_state(arm_)
    ref = plant.evaluate(q0, v0, np.zeros(arm_.nv), FREE).qdd.copy()
    seen = []
    with claimed(plant):  # this thread is inside (a rollout holds it so)
        th = threading.Thread(target=lambda: seen.append(_try(lambda: plant.evaluate(q0, v0, np.zeros(arm_.nv),
                                                                                      FREE))))
        th.start()
        th.join()
        np.testing.assert_array_equal(plant.evaluate(q0, v0, np.zeros(arm_.nv), FREE).qdd, ref)  # re-entrant
    assert isinstance(seen[0], PlantBusyError) and "not thread-safe" in str(seen[0])
    np.testing.assert_array_equal(plant.evaluate(q0, v0, np.zeros(arm_.nv), FREE).qdd, ref)  # released


def _try(fn):
    try:
        return fn()
    except Exception as e:  # noqa: BLE001
        return e


def test_two_threads_simulating_on_one_plant_never_get_a_wrong_rollout(arm):
    from softtip_pin.physics.plant import Plant, PlantBusyError
    from softtip_pin.sim.scenario import PAPER

    sc, arm_, _ = PAPER.prepared(arm)
    plant = Plant(arm_, sc.tip, sc.surface())
    q0, v0 = sc.initial_state(arm_)

    def one():
        return st.simulate(arm_, sc.tip, sc.surface(), _Holds(arm_), q0, v0, 0.3, sc.dt, plant=plant,
                           backend="python")

    ref = one()
    results = []
    threads = [threading.Thread(target=lambda: results.append(_try(one))) for _ in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    done = [r for r in results if not isinstance(r, Exception)]
    assert all(isinstance(r, PlantBusyError) for r in results if isinstance(r, Exception)), results
    assert done and all(np.array_equal(r.q, ref.q) for r in done)  # each finished rollout is the right one


# --- item 7: Dask on loopback ------------------------------------------------------------------------------------
def test_scheduler_flag_needs_the_dask_backend(tmp_path, capsys):
    assert main([*SWEEP, "--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    _one_line_error(err)
    assert "--scheduler" in err and not (tmp_path / "o").exists()


@pytest.mark.slow
def test_dask_local_cluster_listens_on_loopback_only(tmp_path):
    pytest.importorskip("distributed")
    psutil = pytest.importorskip("psutil")
    from softtip_pin.sim.scenario import PAPER
    from softtip_pin.studies.sweep import run_jobs, stability_map_jobs

    jobs = stability_map_jobs(PAPER.with_(duration=0.1), knowledge=[1.0], kv=[1.0, 2.0])
    seen = []

    def progress(done, total, row):
        me = psutil.Process()
        for p in [me, *me.children(recursive=True)]:
            try:
                seen.extend(c.laddr for c in p.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN)
            except psutil.NoSuchProcess:
                pass

    rows = run_jobs(jobs, tmp_path / "results.jsonl", processes=1, backend="dask", progress=progress)
    assert len(rows) == 2 and seen
    assert {a.ip for a in seen} <= {"127.0.0.1", "::1"}, seen  # the dashboard too (0.0.0.0:8787 before)


@pytest.mark.slow
def test_sweep_on_a_real_dask_cluster_equals_the_local_pool(tmp_path, capsys):
    """A real ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1: the same rows as the local pool."""
    pytest.importorskip("distributed")
    from softtip_pin.studies.sweep import read_results

    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--dashboard-address", "127.0.0.1:0", "--scheduler-file",
                               str(sched_file)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(0.5)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--host",
                                           "127.0.0.1", "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        grid = ["sweep", "--knowledge", "0,1", "--kv", "1", "--duration", "0.2"]
        assert main([*grid, "--backend", "dask", "--scheduler", address, "--out", str(tmp_path / "dask")]) == 0
        assert main([*grid, "--processes", "2", "--out", str(tmp_path / "pool")]) == 0
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    capsys.readouterr()

    def numbers(folder):
        rows = read_results(tmp_path / folder / "results.jsonl")
        return {r["label"]: {k: v for k, v in r.items() if isinstance(v, (int, float)) and "wall" not in k
                             and "time" not in k} for r in rows}

    dask_rows, pool_rows = numbers("dask"), numbers("pool")
    assert len(dask_rows) == 2 and all("final_e_n" in r for r in dask_rows.values())
    assert dask_rows == pool_rows
    assert all(p.poll() is not None for p in procs)  # the cluster is gone


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.3, 1.2])
def test_sigterm_while_the_dask_cluster_starts_is_one_line(tmp_path, delay):
    import signal

    pytest.importorskip("distributed")
    proc = _softtip_proc("sweep", "--backend", "dask", "--prior", "lever", "--knowledge", "1,2", "--kv", "1",
                         "--duration", "0.5", "--processes", "1", "--out", str(tmp_path / "o"))
    for line in proc.stdout:
        if line.startswith("softtip sweep"):
            break
    time.sleep(delay)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the sweep finished before the signal")
    assert proc.returncode == 143, err
    assert err.strip() == "softtip: terminated" or err.strip().endswith("softtip: terminated"), err
    assert "Traceback" not in err and len(err.strip().splitlines()) <= 3, err


def test_a_signal_raised_in_a_finalizer_is_not_printed(monkeypatch):
    """SIGTERM can land in a weakref callback or a ``__del__`` (found: WeakKeyDictionary's ``remove`` during a
    run); Python prints such an exception as "Exception ignored" with a traceback. It is recorded and raised
    again later, so the hook keeps it quiet; any other error in a finalizer still reaches the previous hook."""
    from softtip_pin import _interrupts

    seen = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: seen.append(type(u.exc_value).__name__))
    own = sys.unraisablehook

    class Signalled:
        def __del__(self):
            raise _interrupts.Terminated

    class Broken:
        def __del__(self):
            raise ValueError("a real bug in a finalizer")

    previous = _interrupts.install()
    try:
        x = Signalled()
        del x
        y = Broken()
        del y
    finally:
        _interrupts.restore(previous)
    assert seen == ["ValueError"]
    assert sys.unraisablehook is own

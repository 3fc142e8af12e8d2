"""The layers you can see (docs/architecture.md): the contract holds, no cycles, the old paths still import."""

import ast
import importlib
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "softtip_pin"
LAYERS = ("robot", "physics", "control", "sim", "studies", "cli")  # bottom up


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, modules: set[str]) -> set[str]:
    """The package's modules that ``path`` imports, function-local imports included (not ``if TYPE_CHECKING:``)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text())
    exempt = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
              for n in ast.walk(node)}
    out = set()
    for node in ast.walk(tree):
        if id(node) in exempt:
            continue
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([node.module] if node.module else []))
            for a in node.names:  # a submodule when there is one, else a name of the module ``base``
                out.add(f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base)
    return {m for m in out if m in modules and m != name}


def _graph() -> dict[str, set[str]]:
    files = sorted(PKG.rglob("*.py"))
    modules = {_module_name(f) for f in files}
    return {_module_name(f): _imports(f, modules) for f in files}


def test_no_import_cycles_function_local_imports_included():
    graph = _graph()
    assert "softtip_pin.physics.plant" in graph and graph["softtip_pin.sim.simulate"]  # the scan sees the package
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert cycles == []


def test_each_layer_imports_only_layers_below_it():
    """The same contract as import-linter's, from the scan above (so it holds without import-linter too)."""
    rank = {f"softtip_pin.{layer}": i for i, layer in enumerate(LAYERS)}

    def layer_of(mod):
        parts = mod.split(".")
        return rank.get(".".join(parts[:2])) if len(parts) > 1 else None

    upward = [(a, b) for a, deps in _graph().items() for b in deps
              if layer_of(a) is not None and layer_of(b) is not None and layer_of(b) > layer_of(a)]
    assert upward == []


def test_at_most_eight_loose_modules_at_the_top():
    loose = sorted(p.name for p in PKG.glob("*.py"))
    assert len(loose) <= 8, loose
    assert {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").exists()} >= set(LAYERS)


def test_each_layer_says_what_it_owns():
    for layer in LAYERS:
        doc = ast.get_docstring(ast.parse((PKG / layer / "__init__.py").read_text()))
        assert doc and len(doc) > 200, layer


def _lint_imports(cwd: Path) -> subprocess.CompletedProcess:
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent)) or shutil.which("lint-imports")
    if exe is None:
        pytest.skip("import-linter is not installed (pip install -e '.[test]')")
    return subprocess.run([exe, "--no-cache"], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_lint_imports_keeps_the_contract():
    res = _lint_imports(ROOT)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "2 kept, 0 broken" in res.stdout


def test_lint_imports_fails_on_an_upward_import(tmp_path):
    """A deliberate upward import (the physics importing the CLI) breaks the contract."""
    for name in ("softtip_pin", "viz"):
        shutil.copytree(ROOT / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    (tmp_path / "softtip_viz").symlink_to(tmp_path / "viz")
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    plant = tmp_path / "softtip_pin" / "physics" / "plant.py"
    plant.write_text(plant.read_text() + "\n\ndef _upward():\n    from ..cli import main  # noqa: F401\n")
    code = ("import sys; sys.path.insert(0, sys.argv[1]); sys.meta_path[:] = [f for f in sys.meta_path "
            "if 'editable' not in type(f).__module__.lower() and 'scikit' not in type(f).__module__.lower()]; "
            "from importlinter.cli import lint_imports_command; sys.argv = ['lint-imports', '--no-cache']; "
            "lint_imports_command()")
    res = subprocess.run([sys.executable, "-c", code, str(tmp_path)], cwd=tmp_path, capture_output=True, text=True,
                         timeout=120)
    if "No module named 'importlinter'" in res.stderr:
        pytest.skip("import-linter is not installed (pip install -e '.[test]')")
    assert res.returncode != 0, res.stdout[-2000:]
    assert "softtip_pin.physics is not allowed to import softtip_pin.cli" in res.stdout
    assert "- softtip_pin.physics.plant -> softtip_pin.cli.main" in res.stdout


OLD = {"contact": "physics.contact", "plant": "physics.plant", "controllers": "control.controllers",
       "simulate": "sim.simulate", "scenario": "sim.scenario", "sweep": "studies.sweep", "model": "robot.model",
       "cli_run": "cli.run"}


@pytest.mark.parametrize("old", sorted(OLD))
def test_old_module_paths_import_with_a_deprecation_warning(old):
    from softtip_pin._compat import OLD_PATHS

    sys.modules.pop(f"softtip_pin.{old}", None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mod = importlib.import_module(f"softtip_pin.{old}")
    assert any(issubclass(w.category, DeprecationWarning) and f"softtip_pin.{old}" in str(w.message) for w in caught)
    new = importlib.import_module(f"softtip_pin.{OLD_PATHS[old][0]}")
    public = [n for n in dir(new) if not n.startswith("_") and not isinstance(getattr(new, n), type(sys))]
    assert public and all(getattr(mod, n) is getattr(new, n) for n in public)


def test_old_controllers_path_still_has_the_factory_and_the_learners():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from softtip_pin.controllers import CONTROLLERS, MiFRENNController, make_controller
    from softtip_pin.control.adaptive import MiFRENNController as M
    from softtip_pin.control.factory import CONTROLLERS as C
    from softtip_pin.control.factory import make_controller as mk

    assert (CONTROLLERS, MiFRENNController, make_controller) == (C, M, mk)


def test_the_public_api_is_unchanged():
    import softtip_pin as st

    names = {"Arm", "CONTACT_LAWS", "DEFAULT_DT", "INTEGRATORS", "Plant", "Rollout", "Sensors", "SoftTip", "Surface",
             "contact_geometry", "elastic_energy", "penetration_for_force", "planar_ik", "restitution_force",
             "simulate", "zero_torque", "ArmParams", "DEFAULT_ARM", "BackendNotFoundError", "FrameNotFoundError",
             "ParameterError", "SimulationError", "SimulationInterrupted", "SofttipError", "StateError", "URDFError",
             "URDFSummary", "arm_urdf_string", "example_robot_data_share", "example_robot_urdf", "load_arm",
             "shipped_urdf_path", "validate_urdf", "write_arm_urdf", "IKError", "ROBOTS", "load_robot",
             "parse_tip_axis", "place_tip", "solve_contact_pose", "__version__"}
    assert names <= set(st.__all__)
    assert all(hasattr(st, n) for n in st.__all__)

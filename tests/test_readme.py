"""The README's Python examples run as written."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"


@pytest.mark.slow
def test_readme_python_blocks_run(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "the README has no Python example"
    monkeypatch.chdir(tmp_path)
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {})
    assert (tmp_path / "run.npz").is_file()


def test_readme_names_the_two_commands():
    text = README.read_text()
    assert "python3 -m pip install . && softtip run" in text
    assert 'python3 -m pip install -e ".[test]" && python3 -m pytest' in text
    # .ci/run runs both, in order, in a fresh venv (not the machine's Python): its executed lines, not comments
    ci = [line.strip() for line in (README.parent / ".ci" / "run").read_text().splitlines()
          if line.strip() and not line.lstrip().startswith("#")]
    venv = next(i for i, line in enumerate(ci) if line.startswith('python3 -m venv "$venv"'))
    assert ci[venv + 1] == '. "$venv/bin/activate"'
    steps = [line for line in ci if line.startswith("step ")]
    assert [s.split('" ', 1)[1] for s in steps] == ["python3 -m pip install .", "softtip run",
                                                   'python3 -m pip install -e ".[test]"', "python3 -m pytest"]


def _cli_table_commands() -> list[str]:
    """The README's CLI-table commands, in the order written; ``a / --b`` alternatives are expanded."""
    table = README.read_text().split("## The CLI at a glance", 1)[1].split("\n## ", 1)[0]
    out = []
    for row in table.splitlines():
        if not row.startswith("| `softtip"):
            continue
        first = row.split(" | ")[0].lstrip("| ")
        prev = None
        for alt in re.findall(r"`([^`]+)`", first):
            cmd = alt if alt.startswith("softtip ") else f"{prev} {alt}" if prev else None
            if cmd:
                out.append(cmd)
                prev = " ".join(cmd.split()[:2])  # "softtip run": what a bare "--flag ..." alternative continues
    return out


def _quick(cmd: str) -> list[str] | None:
    """The command's argv, made quick (a 1 s run without the HTML), or None when it cannot run as written
    (a placeholder such as DIR or FILE, a choice list, a long study or a server)."""
    import shlex

    argv = shlex.split(cmd)[1:]
    if re.search(r"\[|\\\||\b[A-Z]{2,}\b", cmd) or argv[0] in ("live", "view", "bench", "sweep", "stability",
                                                                 "plot", "compare"):
        return None
    return [*argv, "--duration", "1", "--no-html"] if argv[0] == "run" else argv  # 1 s: touchdown touches


@pytest.mark.slow
def test_readme_cli_examples_run_in_the_order_written(tmp_path, monkeypatch, capsys):
    """Issue 25 item 5: ``softtip urdf ... --out my_arm.urdf`` then ``softtip run --urdf my_arm.urdf ...`` (the
    README's names and frames agree); each runnable example of the CLI table, quick, in a fresh folder."""
    from softtip_pin.cli import main

    commands = _cli_table_commands()
    runnable = [(c, _quick(c)) for c in commands]
    runnable = [(c, a) for c, a in runnable if a is not None]
    names = [c for c, _ in runnable]
    assert any(c.startswith("softtip urdf") for c in names) and any("--urdf my_arm.urdf" in c for c in names)
    assert len(runnable) >= 8, names
    monkeypatch.chdir(tmp_path)
    for cmd, argv in runnable:
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 0, f"{cmd}: exit {code}: {err}"
    assert (tmp_path / "my_arm.urdf").is_file()


def test_the_readme_fits_a_screen_before_its_first_command():
    """Issue 25 item 2: what it is, one picture, the two commands; the set-up timings in docs/performance.md."""
    text = README.read_text()
    before = text.split("```bash", 1)[0]
    assert len(before.splitlines()) <= 25, len(before.splitlines())
    assert before.count("![") == 1  # one picture
    assert not re.search(r"\d+ ?×|\d+ s\b|\d+ min\b", text.split("## The CLI at a glance", 1)[0])  # no timings
    perf = (README.parent / "docs" / "performance.md").read_text()
    assert "## Set-up and speed: what to expect" in perf and "load" in perf.split("## Before and after")[0]

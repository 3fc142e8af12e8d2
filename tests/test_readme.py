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

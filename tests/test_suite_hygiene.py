"""The test suite checks behaviour, never a speed or a time (issue 25, item 1).

A test that asserts a rate or a wall time passes on an idle machine and fails at load 8 on 2 cores: speeds
belong in ``benchmarks/`` and ``softtip bench``. This scans every test module's AST for an ``assert`` that
orders (``<``, ``<=``, ``>``, ``>=``) a timing value: a call of ``time.monotonic``/``perf_counter``/``time``/
``process_time`` (or their ``_ns`` forms), a name assigned from one (within the function), or a name that
says it is a rate or a duration of the clock (``fps``, ``elapsed``, ``wall``, ``seconds``, ``per_second``).

What a test may do instead: assert the behaviour the time stood for (frames arrived and the pose moved;
refused before allocating: a bounded ``tracemalloc`` peak; stopped: fewer results than a full run), and
keep a hang detector as a watchdog's timeout (``thread.join(timeout)``, ``proc.communicate(timeout=...)``,
a polling deadline in a ``while``) generous enough that no load reaches it, which is not an assertion.
One form is exempt, marked ``# load-proof:`` on the assert's line with the reason: an *upper* bound of
simulated progress against the wall clock (a paced loop never runs ahead of real time), which load can
only make truer.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

TESTS = Path(__file__).resolve().parent
CLOCKS = {"monotonic", "perf_counter", "time", "process_time", "monotonic_ns", "perf_counter_ns", "time_ns",
          "process_time_ns", "thread_time"}
RATE_NAME = re.compile(r"(^|_)(fps|elapsed|wall|seconds|per_second|speedup)($|_)", re.IGNORECASE)
ORDER = (ast.Lt, ast.LtE, ast.Gt, ast.GtE)


def _is_clock_call(node: ast.AST) -> bool:
    if not isinstance(node, ast.Call):
        return False
    f = node.func
    if isinstance(f, ast.Attribute) and f.attr in CLOCKS and isinstance(f.value, ast.Name) and f.value.id == "time":
        return True
    return isinstance(f, ast.Name) and f.id in CLOCKS - {"time"}


def _timing(node: ast.AST, tainted: set[str]) -> bool:
    for n in ast.walk(node):
        if _is_clock_call(n):
            return True
        if isinstance(n, ast.Name) and (n.id in tainted or RATE_NAME.search(n.id)):
            return True
    return False


def _targets(t: ast.AST):
    for n in ast.walk(t):
        if isinstance(n, ast.Name):
            yield n.id


def timing_assertions(source: str, filename: str = "<test>") -> list[tuple[int, str]]:
    """The ``(line, text)`` of each assertion that orders a timing value in ``source``."""
    tree = ast.parse(source, filename)
    found = []
    scopes = [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Module))]
    for scope in scopes:
        body = scope.body
        nodes = [n for stmt in body for n in ast.walk(stmt)]
        tainted: set[str] = set()
        for _ in range(3):  # propagate through a few assignments (t0 = ...; dt = now - t0; ...)
            for n in nodes:
                if not isinstance(n, (ast.Assign, ast.AnnAssign, ast.AugAssign)) or n.value is None:
                    continue
                for t in (n.targets if isinstance(n, ast.Assign) else [n.target]):
                    if isinstance(t, ast.Tuple) and isinstance(n.value, ast.Tuple) \
                            and len(t.elts) == len(n.value.elts):  # a, b = x, y: pairwise
                        pairs = list(zip(t.elts, n.value.elts, strict=True))
                    else:
                        pairs = [(t, n.value)]
                    for target, value in pairs:
                        if _timing(value, tainted):
                            tainted.update(_targets(target))
        lines = source.splitlines()
        for n in nodes:
            if not isinstance(n, ast.Assert) or "# load-proof:" in lines[n.lineno - 1]:
                continue
            for c in ast.walk(n.test):
                if isinstance(c, ast.Compare) and any(isinstance(op, ORDER) for op in c.ops) \
                        and any(_timing(o, tainted) for o in [c.left, *c.comparators]):
                    found.append((n.lineno, ast.get_source_segment(source, n) or ""))
                    break
    return sorted(set(found))


def test_no_test_asserts_a_rate_or_a_time():
    bad = []
    for path in sorted(TESTS.rglob("*.py")):
        for line, text in timing_assertions(path.read_text(), str(path)):
            bad.append(f"{path.relative_to(TESTS.parent)}:{line}: {text.splitlines()[0]}")
    assert not bad, "a test asserts a speed or a time (keep it in benchmarks/):\n" + "\n".join(bad)


def test_the_scan_sees_the_forms_it_forbids():
    """The checker itself: each forbidden form is found, the allowed ones are not."""
    forbidden = [
        "def t():\n    t0 = time.monotonic()\n    work()\n    assert time.monotonic() - t0 < 5\n",
        "def t():\n    w0 = time.perf_counter()\n    n = work()\n    fps = n / (time.perf_counter() - w0)\n"
        "    assert fps >= 30, fps\n",
        "def t():\n    rc, seconds, rss = out.split()\n    assert float(seconds) < 2.0 and int(rss) < 10\n",
        "def t():\n    start = time.time()\n    dt = time.time() - start\n    assert 0.1 < dt\n",
        "def t():\n    assert elapsed_s <= 1.0\n",
    ]
    allowed = [
        "def t():\n    deadline = time.monotonic() + 60\n    while time.monotonic() < deadline:\n        poll()\n"
        "    assert done()\n",
        "def t():\n    th.join(timeout=300)\n    assert not th.is_alive()\n",
        "def t():\n    r = run(duration=0.2)\n    assert r.t[-1] >= 0.2 - 1e-9\n",
        "def t():\n    assert peak < 64 << 20\n",
        "def t():\n    w0 = time.monotonic()\n    assert s.t < 1.25 * (time.monotonic() - w0)  # load-proof: paced\n",
    ]
    for src in forbidden:
        assert timing_assertions(src), src
    for src in allowed:
        assert not timing_assertions(src), src

"""A rollout in a Jupyter notebook: its summary table and an inline, offline replay (``Rollout._repr_html_``).

The library's :class:`~softtip_pin.sim.rollout.Rollout` never imports this package (the layer contract,
docs/architecture.md); it finds :func:`rollout_html` through the entry point ``softtip_pin.html`` that
this distribution declares (pyproject.toml), and shows a plain summary when it is not there.

The replay is the ``rollout.html`` recording of ``softtip run`` (:meth:`softtip_viz.Viewer.static_html`:
meshcat's scene with its JavaScript inlined, nothing loaded from the internet) in a sandboxed iframe
(``srcdoc``: no server, no port, no file).
"""

from __future__ import annotations

import html
import math

from softtip_pin.sim.rollout import Rollout

__all__ = ["rollout_html", "summary_rows", "MAX_REPLAY_SAMPLES"]

MAX_REPLAY_SAMPLES = 2_000_000
"""Longest rollout replayed inline [samples]; a longer one shows its summary only (the page would be huge)."""


def _fmt(x, unit: str = "", digits: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        if math.isnan(x):
            return "–"
        if math.isinf(x):
            return "never"
        return f"{x:.{digits}g}{(' ' + unit) if unit else ''}"
    return html.escape(str(x))


def summary_rows(r: Rollout) -> list[tuple[str, str]]:
    """The rows of the summary table: what the rollout is, and its force-control numbers (metrics.summarize)."""
    from softtip_pin.studies.metrics import summarize

    m = r.meta if isinstance(r.meta, dict) else {}
    sc = m.get("scenario") if isinstance(m.get("scenario"), dict) else {}
    robot = m.get("robot") or m.get("urdf") or "?"
    rows = [("robot", _fmt(robot)), ("scenario", _fmt(sc.get("name", "–"))),
            ("controller", _fmt(m.get("controller", "?"))),
            ("samples", f"{len(r)} over {r.duration:.3g} s"),
            ("result", "success" if r.success else "failed: " + html.escape(r.message))]
    if len(r) < 2:
        return rows
    s = summarize(r)
    rows += [("in contact", f"{100 * s['contact_fraction']:.0f} % of the time"),
             ("final N, T (last 0.5 s)", f"{_fmt(s['final_f_n'], 'N')}, {_fmt(s['final_f_t'], 'N')}")]
    if s.get("setpoints") and s.get("touched"):
        rows += [("final |error| N, T", f"{_fmt(s.get('final_e_n'), 'N')}, {_fmt(s.get('final_e_t'), 'N')}"),
                 ("settled (2 % band) at", _fmt(s.get("settling"), "s")),
                 ("overshoot N, T", f"{_fmt(s.get('overshoot_n_pct'), '%')}, {_fmt(s.get('overshoot_t_pct'), '%')}")]
    if s.get("cone_held") is not None:
        rows.append(("friction cone held", _fmt(s["cone_held"])))
    return rows


def rollout_html(r: Rollout, replay: bool = True) -> str:
    """The notebook's view of ``r``: the summary table and, below it, the inline replay."""
    table = "".join(f"<tr><th style='text-align:left;padding-right:1em'>{k}</th><td style='text-align:left'>{v}"
                    "</td></tr>" for k, v in summary_rows(r))
    out = f"<div class='softtip-rollout'><table>{table}</table>"
    if replay and 2 <= len(r) <= MAX_REPLAY_SAMPLES:
        from .scene import Viewer

        try:
            with Viewer(r, live=False) as v:  # recorded in this process: no server, no port
                v.animate()
                page = v.static_html()
        except Exception as e:  # noqa: BLE001 - a rollout that cannot be drawn still shows its numbers
            out += f"<p>(no replay: {html.escape(str(e))})</p>"
        else:
            out += (f"<iframe srcdoc=\"{html.escape(page, quote=True)}\" sandbox='allow-scripts' "
                    "style='width:100%;height:480px;border:1px solid #ccc' title='softtip-pin replay'></iframe>")
    return out + "</div>"

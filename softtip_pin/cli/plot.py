"""``softtip plot``: redraw the figures of a run."""

from __future__ import annotations

from pathlib import Path

from .flags import HelpFormatter
from .output import MANIFEST, OutputRecord, folder_lock, load_rollout, prepare_out


def _cmd_plot(args) -> int:
    import softtip_viz as sv

    r, p = load_rollout(args.path)
    if args.html:  # every mesh the page would draw, checked before anything is written
        from softtip_viz.scene import check_meshes

        check_meshes(r)
    out = prepare_out(args.out) if args.out else p.parent
    with folder_lock(out):
        from .._io import remove_stale_temporaries

        remove_stale_temporaries(out, (*sv.FIGURES, "rollout.html", MANIFEST))
        record = OutputRecord(out)  # each figure entered, with its hash, before it appears
        with record.recording():
            written = [record.add(w) for w in sv.plot_rollout(r, out)]
            for path in written:
                print(f"wrote {path}")
            # another rollout's figure (mifrenn.png beside an oracle run): removed only if softtip wrote it
            record.clear(set(sv.FIGURES) - {Path(w).name for w in written})
            if args.html:
                print(f"wrote {record.add(sv.export_html(r, out / 'rollout.html'))}")
    return 0


def add_command(sub) -> None:
    """Register ``softtip plot``."""
    p = sub.add_parser("plot", help="redraw the figures of a run", description="Redraw the figures of a run.",
                       epilog="""examples:
  softtip plot results/paper_mifrenn          redraw forces.png, errors.png, ... beside the rollout
  softtip plot run.npz --out figures/         a rollout saved from Python, figures elsewhere
  softtip plot results/paper_mifrenn --html   and re-export rollout.html
""", formatter_class=HelpFormatter)
    p.add_argument("path", help="a folder written by softtip run, or a rollout.npz")
    p.add_argument("--out", metavar="DIR", help="where to write (default: beside the rollout)")
    p.add_argument("--html", action="store_true", help="also re-export rollout.html")
    p.set_defaults(func=_cmd_plot)

"""Matplotlib figures of rollouts: forces against set-points, errors, contact, joints, MiFRENN weights."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from softtip_pin import Rollout
from softtip_pin._io import atomic_write

__all__ = ["plot_rollout", "plot_compare", "plot_stability_map", "plot_contour", "FIGURES"]

FIGURES = ("forces.png", "errors.png", "contact.png", "joints.png", "mifrenn.png")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    def write(tmp: Path) -> None:
        fig.savefig(tmp, dpi=110, format="png")

    atomic_write(path, write)
    _plt().close(fig)
    return path


def _title(r: Rollout, what: str = "") -> str:
    """Robot, tip frame, scenario, controller and every changed parameter (a second line)."""
    m = r.meta if isinstance(r.meta, dict) else {}
    c = m.get("controller", "?")
    sc = m.get("scenario", {}).get("name", "") if isinstance(m.get("scenario"), dict) else ""
    robot = m.get("robot") or (Path(m["urdf"]).stem if m.get("urdf") else "robot")
    # a built-in by name ("mifrenn controller"); one of your own by its name ("controller: my_fn", never
    # "controller controller" for a function called controller)
    from softtip_pin.control.factory import CONTROLLERS

    who = f"{c} controller" if c in CONTROLLERS else f"controller: {c}"
    head = f"{what + ': ' if what else ''}{robot} (tip frame {m.get('tip_frame', 'tip')}), " \
           f"{sc + ' scenario, ' if sc else ''}{who}"
    changed = m.get("changed") or []
    return head + ("\nchanged: " + ", ".join(map(str, changed)) if changed else "")


def _joint_offsets(r: Rollout) -> np.ndarray:
    """Q - q0 per joint [rad] (nv columns; continuous joints' (cos, sin) pairs through Pinocchio)."""
    if r.q.shape[1] == r.v.shape[1]:
        return r.q - r.q[0]
    import pinocchio as pin

    from softtip_pin import load_arm

    arm = load_arm(r.meta.get("urdf"), tip_frame=r.meta.get("tip_frame", "tip"))
    if (arm.nq, arm.nv) != (r.q.shape[1], r.v.shape[1]):
        from softtip_pin.exceptions import SofttipError

        raise SofttipError(f"the rollout has {r.q.shape[1]} q and {r.v.shape[1]} v columns, its robot "
                           f"{Path(arm.urdf_path).name} has nq = {arm.nq}, nv = {arm.nv}: not a rollout of this robot")
    return np.array([pin.difference(arm.model, r.q[0], q) for q in r.q])


def _true_normal_angle(r: Rollout) -> float:
    """Angle of the true surface normal from the assumed one, about the bend axis [rad]."""
    m = r.meta if isinstance(r.meta, dict) else {}
    nom = m.get("scenario", {}).get("nominal", {}) if isinstance(m.get("scenario"), dict) else {}
    n_hat = np.array(nom.get("normal", (0, 0, 1)), float)
    b = np.array(nom.get("bend_axis", (0, 1, 0)), float)
    n = np.array(m.get("surface", {}).get("normal", (0, 0, 1)), float)
    n_hat, n = n_hat / np.linalg.norm(n_hat), n / np.linalg.norm(n)
    return float(np.arctan2(np.cross(n_hat, n) @ b, n_hat @ n))



MAX_POINTS = 3000
"""Most points a plotted line keeps: a figure is about 700 px wide, so a long rollout is drawn from
the minimum and the maximum of each of 1500 time buckets (spikes survive), at a cost that does not
grow with the rollout's length."""


def _envelope(t, y):
    """``(t, y)`` thinned to at most :data:`MAX_POINTS` by the min and max of each bucket, in time order."""
    t, y = np.asarray(t), np.asarray(y, float)
    n = len(t)
    if n <= MAX_POINTS:
        return t, y
    k = -(-n // (MAX_POINTS // 2))
    m = (n // k) * k
    yb = y[:m].reshape(-1, k)
    lo = np.argmin(np.where(np.isnan(yb), np.inf, yb), axis=1)
    hi = np.argmax(np.where(np.isnan(yb), -np.inf, yb), axis=1)
    idx = np.sort(np.stack([lo, hi], axis=1), axis=1) + (np.arange(len(yb)) * k)[:, None]
    idx = np.concatenate([idx.ravel(), np.arange(m, n)])
    return t[idx], y[idx]


def _line(ax, t, y, *args, log: bool = False, **kw):
    """``ax.plot`` (``ax.semilogy`` with ``log``) of a time series, thinned by :func:`_envelope`.

    A series with no finite value (the set-points of a controller that logs none) is not drawn, so
    its legend entry does not appear without a line.
    """
    if not np.any(np.isfinite(np.asarray(y, float))):
        return None
    te, ye = _envelope(t, y)
    return (ax.semilogy if log else ax.plot)(te, ye, *args, **kw)


def _legend(ax, **kw) -> None:
    """A legend when something on ``ax`` has a label (matplotlib warns on an empty one)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


def plot_rollout(r: Rollout, out_dir: str | Path) -> list[Path]:
    """Write the standard figures of one rollout into ``out_dir``; returns their paths."""
    plt = _plt()
    out = Path(out_dir)
    paths = []
    t = r.t
    # forces
    three_d = bool(np.nanmax(np.abs(r.f_t2)) > 0) if len(r) else False  # a planar arm has no t2 force
    fig, ax = plt.subplots(3 if three_d else 2, 1, figsize=(7, 6.5 if three_d else 5), sharex=True)
    # the true split of the whole contact force along the true surface, and the controller's own split of
    # its wrist reading along the plane it assumes (they differ when the plane is not the assumed one)
    _line(ax[0], t, r.f_n, label="$N$ (true)")
    if "f_n_meas" in r.internals:
        _line(ax[0], t, r.internals["f_n_meas"], color="C0", ls=":", lw=1, label="as the controller measures it")
    _line(ax[0], t, r.f_n_des, "k--", lw=1, label="$f_d$")
    ax[0].set_ylabel("normal force [N]")
    _line(ax[1], t, r.f_t, color="C1", label="$T$ (true)")
    if "f_t_meas" in r.internals:
        _line(ax[1], t, r.internals["f_t_meas"], color="C1", ls=":", lw=1, label="as the controller measures it")
    _line(ax[1], t, r.f_t_des, "k--", lw=1, label="set-point")
    if np.any(r.slip):
        step = max(1, len(t) // MAX_POINTS)  # the slipping spans, sampled as finely as the lines
        ax[1].fill_between(t[::step], 0, 1, where=r.slip[::step], transform=ax[1].get_xaxis_transform(), color="r",
                           alpha=0.12, label="slipping")
    ax[1].set_ylabel("tangent force $t_1$ [N]")
    if three_d:
        _line(ax[2], t, r.f_t2, color="C4", label="$f_{t2}$ (not regulated)")
        ax[2].axhline(0.0, color="k", ls="--", lw=1)
        ax[2].set_ylabel("tangent force $t_2$ [N]")
    ax[-1].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
        _legend(a, loc="best", fontsize=8)
    fig.suptitle(_title(r), fontsize=10)
    fig.tight_layout()
    paths.append(_save(fig, out / "forces.png"))
    # errors (log)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    f_d = float(np.nanmax(r.f_n_des)) if np.any(np.isfinite(r.f_n_des)) else 1.0
    _line(ax, t, np.abs(r.f_n_des - r.f_n) + 1e-12, log=True, label="$|e_n|$")
    _line(ax, t, np.abs(r.f_t_des - r.f_t) + 1e-12, log=True, label="$|e_t|$")
    if np.any(np.isfinite(r.f_n_des)):
        ax.axhline(0.02 * f_d, color="k", ls="--", lw=0.8, label="2 % of $f_d$")
    else:
        ax.text(0.5, 0.5, "no set-points in this rollout: no force errors\n(run_scenario(PAPER, your_controller) "
                "logs the scenario's)", transform=ax.transAxes, ha="center", va="center", fontsize=9)
    ax.set_ylim(1e-7, None)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force error [N]")
    ax.grid(alpha=0.3, which="both")
    _legend(ax, fontsize=8)
    ax.set_title(_title(r), fontsize=10)
    fig.tight_layout()
    paths.append(_save(fig, out / "errors.png"))
    # contact
    fig, ax = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
    _line(ax[0], t, r.p * 1e3)
    ax[0].set_ylabel("penetration p [mm]")
    _line(ax[1], t, r.theta_p * 1e3, color="C2")
    ax[1].set_ylabel(r"contact angle $\theta_p$ [mrad]")
    ax[1].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(_title(r), fontsize=10)
    fig.tight_layout()
    paths.append(_save(fig, out / "contact.png"))
    # joints: relative to the start pose q0, in mrad
    fig, ax = plt.subplots(2, 1, figsize=(7, 4.8), sharex=True)
    names = r.meta.get("joint_names", [f"q{i + 1}" for i in range(r.v.shape[1])])
    dq = _joint_offsets(r) * 1e3
    for i in range(dq.shape[1]):
        _line(ax[0], t, dq[:, i], label=names[i] if i < len(names) else f"q{i + 1}")
        _line(ax[1], t, r.tau[:, i])
    ax[0].set_ylabel("$q - q_0$ [mrad]")
    ax[1].set_ylabel("torque [N·m]")
    ax[1].set_xlabel("time [s]")
    ax[0].legend(fontsize=7, ncol=3)
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(_title(r, "joints relative to the start pose"), fontsize=10)
    fig.tight_layout()
    paths.append(_save(fig, out / "joints.png"))
    # MiFRENN: the estimated direction against the true one, and the consequents as a heat map
    if "beta" in r.internals:
        paths.append(_plot_mifrenn(r, out / "mifrenn.png"))
    return paths


def _rule_labels(r: Rollout, n_beta: int) -> tuple[list[str], int]:
    """Rule labels (centres of their input sets) and the number of outputs the consequents hold."""
    m = r.meta if isinstance(r.meta, dict) else {}
    sc = m.get("scenario", {}) if isinstance(m.get("scenario"), dict) else {}
    mf = sc.get("mifrenn", {})
    try:  # the geometry-learning network: inputs (theta_hat, |F|), outputs (psi, delta)
        from softtip_pin.control.contact_id import MiFRENNSettings

        net = MiFRENNSettings(**mf).build(float(sc.get("nominal", {}).get("radius", 0.015)),
                                          float(sc.get("setpoints", {}).get("f_n", 1.0)))
        labels = [f"θ̂ {c[0]:+.2f}, |F| {c[1]:.1f} N" for c in net.rule_centers]
    except Exception:  # noqa: BLE001 - an older network, or none: number the rules
        n_out = 1
        return [f"rule {k}" for k in range(n_beta)], n_out
    n_out = max(1, n_beta // max(1, len(labels)))
    return labels, n_out


def _plot_mifrenn(r: Rollout, path: Path) -> Path:
    plt = _plt()
    t = r.t
    beta = np.asarray(r.internals["beta"], float)
    beta = beta.reshape(len(t), -1)
    labels, n_out = _rule_labels(r, beta.shape[1])
    n_rules = beta.shape[1] // n_out
    # one column for the panels and one for the colour bars, so every panel has the same width and the
    # time axes line up (a colour bar stolen from a panel made the heat maps narrower than the top one)
    fig = plt.figure(figsize=(7.5, 3.2 + 2.8 * n_out), layout="constrained")
    gs = fig.add_gridspec(1 + n_out, 2, width_ratios=[1.0, 0.025], height_ratios=[1] + [1.2] * n_out)
    ax = [fig.add_subplot(gs[0, 0])]
    ax += [fig.add_subplot(gs[1 + j, 0], sharex=ax[0]) for j in range(n_out)]
    cax = [fig.add_subplot(gs[1 + j, 1]) for j in range(n_out)]
    psi = r.internals.get("psi_hat", np.full(len(t), np.nan))
    true = _true_normal_angle(r)
    _line(ax[0], t, psi * 1e3, label=r"$\hat\psi$: the estimated normal-force direction")
    ax[0].axhline(true * 1e3, color="k", ls="--", lw=1, label="true surface normal (from the assumed one)")
    _line(ax[0], t, r.theta_p * 1e3, color="C2", lw=0.8, label=r"$\theta_p$: the tip axis (link 3's line)")
    ax[0].set_ylabel("angle from the\nassumed normal [mrad]", fontsize=8)
    ax[0].legend(fontsize=7, loc="best")
    ax[0].grid(alpha=0.3)
    tail = psi[-max(1, len(t) // 10):]
    gap = float(np.nanmean(tail) - true) if np.any(np.isfinite(tail)) else float("nan")
    why = ("the estimate found the true normal" if abs(gap) < 5e-3 else
           "the force integrators carry the remaining direction error (docs/mifrenn.md)")
    ax[0].set_title(f"gap to the true normal at the end: {gap * 1e3:.0f} mrad: {why}", fontsize=8)
    names = [(r"consequents of $\hat\psi$ [mrad]", 1e3), (r"consequents of $\hat\delta$ [$10^{-3}$]", 1e3)]
    for j in range(n_out):
        cols = max(1, len(beta) // MAX_POINTS)  # at most MAX_POINTS image columns, whatever the length
        block = beta[::cols, j * n_rules:(j + 1) * n_rules] * names[min(j, 1)][1]
        lim = float(np.nanmax(np.abs(block))) or 1.0
        im = ax[1 + j].imshow(block.T, aspect="auto", origin="lower", cmap="RdBu_r", vmin=-lim, vmax=lim,
                              extent=(float(t[0]), float(t[-1]), -0.5, n_rules - 0.5), interpolation="nearest")
        step = max(1, n_rules // 12)
        ax[1 + j].set_yticks(range(0, n_rules, step), labels[:n_rules:step], fontsize=8)
        ax[1 + j].set_ylabel("rule (centres of its input sets)", fontsize=8)
        fig.colorbar(im, cax=cax[j], label=names[min(j, 1)][0] if n_out > 1 else r"consequent $\beta_k$ [mrad]")
    for a in ax[:-1]:
        a.tick_params(labelbottom=False)
    ax[-1].set_xlabel("time [s]")
    ax[0].set_xlim(float(t[0]), float(t[-1]))
    fig.suptitle(_title(r, "MiFRENN"), fontsize=10)
    return _save(fig, path)


COMPARE_LINESTYLES = ("-", "--", "-.", ":")
"""With the ten colours of the default cycle: 40 distinct (colour, line style) pairs, run k gets colour k mod 10
and style k div 10 (up to 20 runs, two styles: solid, then dashed)."""


def compare_styles(n: int) -> list[dict]:
    """Distinct ``{"color", "ls"}`` for ``n`` runs (no pair repeats up to 40 runs)."""
    return [{"color": f"C{k % 10}", "ls": COMPARE_LINESTYLES[(k // 10) % len(COMPARE_LINESTYLES)]} for k in range(n)]


def plot_compare(rollouts: Sequence[Rollout], labels: Sequence[str], path: str | Path) -> Path:
    """Normal and tangent force, and the force error, of several rollouts on shared axes.

    Readable up to 20 runs: a distinct (colour, line style) per run, the legend outside the axes (below
    them, in as many columns as the labels' length allows), the figure taller as the legend grows so the
    plots keep their size.
    """
    plt = _plt()
    n = len(rollouts)
    longest = max((len(str(lab)) for lab in labels), default=10)
    ncol = 1 if longest > 60 else (2 if longest > 30 or n <= 6 else 3)
    legend_rows = -(-(n + 1) // ncol)  # the runs and the set-point
    fig = plt.figure(figsize=(10.0, 7.0 + 0.2 * legend_rows), layout="constrained")
    gs = fig.add_gridspec(4, 1, height_ratios=[1.0, 1.0, 1.0, 0.02 + 0.2 * legend_rows / 2.3])
    ax = [fig.add_subplot(gs[0])]
    ax += [fig.add_subplot(gs[k], sharex=ax[0]) for k in (1, 2)]
    lax = fig.add_subplot(gs[3])
    lax.axis("off")
    handles = []
    for r, lab, st in zip(rollouts, labels, compare_styles(n), strict=False):
        h = _line(ax[0], r.t, r.f_n, lw=1.2, label=lab, **st)
        _line(ax[1], r.t, r.f_t, lw=1.2, **st)
        _line(ax[2], r.t, np.abs(r.f_n_des - r.f_n) + np.abs(r.f_t_des - r.f_t) + 1e-12, log=True, lw=1.0, **st)
        if h:
            handles.append(h[0])
    r0 = rollouts[0]
    h = _line(ax[0], r0.t, r0.f_n_des, color="k", ls=(0, (1, 1)), lw=0.9, label="set-point (run 1)")
    _line(ax[1], r0.t, r0.f_t_des, color="k", ls=(0, (1, 1)), lw=0.9)
    if h:
        handles.append(h[0])
    ax[0].set_ylabel("$f_n$ [N]")
    ax[1].set_ylabel(r"tangent force $f_t$ [N]")
    ax[2].set_ylabel("$|e_n|+|e_t|$ [N]")
    ax[2].set_ylim(1e-7, None)
    ax[2].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
    for a in ax[:-1]:
        a.tick_params(labelbottom=False)
    if handles:
        lax.legend(handles=handles, loc="upper center", ncol=ncol, fontsize=8, frameon=False,
                   mode="expand" if ncol > 1 else None, borderaxespad=0.0)
    fig.suptitle(f"{n} run{'s' if n != 1 else ''} compared", fontsize=10)
    return _save(fig, Path(path))


def plot_stability_map(rows: Sequence[dict], path: str | Path, title: str = "", ylabel: str | None = None,
                       note: str | None = None) -> Path:
    """Knowledge × damping grid: settling time where converged, a cross where not.

    ``ylabel``: the knowledge axis (default: MiFRENN's knowledge w); ``note``: a line under the axes (an
    axis that moves nothing says so). The title wraps inside the image.
    """
    plt = _plt()
    ws = sorted({r["knowledge"] for r in rows})
    kvs = sorted({r["kv"] for r in rows})
    grid = np.full((len(ws), len(kvs)), np.nan)
    ok = np.zeros_like(grid, bool)
    failed = np.zeros_like(grid, bool)
    for r in rows:
        i, j = ws.index(r["knowledge"]), kvs.index(r["kv"])
        ok[i, j] = bool(r.get("converged"))
        failed[i, j] = not r.get("success", True)  # the rollout stopped early: never a fast cell
        if ok[i, j]:
            grid[i, j] = r["settling"]
    fig = plt.figure(figsize=(max(7.5, 3.2 + 0.8 * len(kvs)), max(4.8, 2.4 + 0.32 * len(ws))), layout="constrained")
    ax = fig.add_subplot()
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis_r")
    for i in range(len(ws)):
        for j in range(len(kvs)):
            text = f"{grid[i, j]:.2f}" if ok[i, j] else "!" if failed[i, j] else "x"
            ax.text(j, i, text, ha="center", va="center", fontsize=7 if ok[i, j] else 9,
                    color="w" if ok[i, j] else "#d62728" if not failed[i, j] else "k",
                    fontweight="normal" if ok[i, j] else "bold")
    ax.set_xticks(range(len(kvs)), [f"{k:.3g}" for k in kvs])
    ax.set_yticks(range(len(ws)), [f"{w:+.2f}" for w in ws])
    ax.set_xlabel("damping injection $K_v$ [N·m·s/rad]")
    ax.set_ylabel(ylabel or "knowledge $w$ in the MiFRENN (1 = force along link 3, 0 = rigid tip)",
                  fontsize=9 if ylabel and len(ylabel) > 50 else 10)
    fig.colorbar(im, ax=ax, label="settling time [s] (x: not converged; !: failed, stopped early)")
    ax.set_title(title or "Stability domain of the MiFRENN scheme", fontsize=9, wrap=True)
    if note:
        fig.text(0.5, 0.0, note, ha="center", va="bottom", fontsize=8, color="#d62728", wrap=True)
        fig.get_layout_engine().set(h_pad=0.3)
    return _save(fig, Path(path))


def plot_contour(r: Rollout, points: np.ndarray, block: dict, path: str | Path) -> Path:
    """contour.png: the surface recovered by touch (points, fitted circle) over the true one, in the x–z plane.

    ``points``: the recovered contact points (softtip_pin.studies.contour.recover_contact_points);
    ``block``: the ``"contour"`` block of the summary (the fit and the errors).
    """
    surf = r.meta.get("surface", {}) if isinstance(r.meta, dict) else {}
    if surf.get("kind", "plane") == "plane":
        return _plot_contour_plane(r, points, block, surf, Path(path))
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 6.0))
    th = np.linspace(0.0, 2.0 * np.pi, 400)
    if surf.get("kind") in ("sphere", "cylinder"):
        c, R = np.asarray(surf["center"], float), float(surf["radius"])
        ax.plot(c[0] + R * np.cos(th), c[2] + R * np.sin(th), "k-", lw=1.2,
                label=f"true surface (R = {R * 1e3:.1f} mm)")
    mask = np.isnan(r.f_t_des) & np.isfinite(r.f_n_des) & r.contact
    if mask.any():
        ax.plot(r.o5[mask, 0], r.o5[mask, 2], "-", color="0.6", lw=3, alpha=0.6, label="true contact points")
    if len(points):
        step = max(1, len(points) // 600)
        ax.plot(points[::step, 0], points[::step, 2], ".", ms=3, color="C3",
                label=f"recovered (encoders, nominal tip, wrist): RMS {block['shape_error_rms'] * 1e3:.2f} mm")
    if block.get("recovered_radius"):
        cf, Rf = np.asarray(block["recovered_center"], float), float(block["recovered_radius"])
        ax.plot(cf[0] + Rf * np.cos(th), cf[2] + Rf * np.sin(th), "--", color="C0", lw=1,
                label=f"fitted circle (R = {Rf * 1e3:.1f} mm)")
    pts = np.vstack([points, r.o5[mask]]) if len(points) else r.o5[mask]
    if len(pts):
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = 0.3 * max(hi[0] - lo[0], hi[2] - lo[2], 0.01)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[2] - pad, hi[2] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(_title(r, "contour") + f"\narc {block['arc_length'] * 100:.1f} cm, RMS normal error "
                 f"{block['rms_normal_error']:.3f} N, lift-off {100 * block['lift_off_fraction']:.1f} %", fontsize=9)
    fig.tight_layout()
    return _save(fig, Path(path))


def _plot_contour_plane(r: Rollout, points: np.ndarray, block: dict, surf: dict, path: Path) -> Path:
    """contour.png on a plane: the height of the recovered points above the true plane along the path.

    A plane seen at its true scale is a line across a blank canvas; its recovery is judged by the heights
    (a fraction of a millimetre), so they are drawn against the distance along the plane, the true plane
    at height 0 and the fitted plane (tilt, height) over it.
    """
    plt = _plt()
    n = np.asarray(surf.get("normal", (0.0, 0.0, 1.0)), float)
    n /= np.linalg.norm(n)
    b = np.asarray(surf.get("bend_axis", (0.0, 1.0, 0.0)), float)
    t1 = np.cross(b, n)
    t1 /= np.linalg.norm(t1)
    s0 = np.asarray(surf.get("point", (0.0, 0.0, 0.0)), float)
    mask = np.isnan(r.f_t_des) & np.isfinite(r.f_n_des) & r.contact
    fig, ax = plt.subplots(figsize=(7.5, 4.8))

    def along(P):
        P = np.asarray(P, float).reshape(-1, 3)
        return (P - s0) @ t1 * 1e3, (P - s0) @ n * 1e3  # [mm]

    u_all = []
    if mask.any():
        u, h = along(r.o5[mask])
        u_all.append(u)
        ax.plot(u, h, "-", color="0.6", lw=3, alpha=0.6, label="true contact points")
    if len(points):
        step = max(1, len(points) // 600)
        u, h = along(points[::step])
        u_all.append(u)
        ax.plot(u, h, ".", ms=3, color="C3",
                label=f"recovered (encoders, nominal tip, wrist): RMS {block['shape_error_rms'] * 1e3:.3g} mm")
    span = np.concatenate(u_all) if u_all else np.array([-1.0, 1.0])
    lo, hi = float(span.min()), float(span.max())
    pad = 0.08 * max(hi - lo, 1.0)
    uu = np.array([lo - pad, hi + pad])
    ax.plot(uu, [0.0, 0.0], "k-", lw=1.2, label="true surface (the plane)")
    if block.get("recovered_normal") is not None and block.get("recovered_point") is not None:
        nf, pf = np.asarray(block["recovered_normal"], float), np.asarray(block["recovered_point"], float)
        # the fitted plane's line in the (along, height) frame: through pf, normal nf
        up, hp = along(pf)
        slope = -float(nf @ t1) / float(nf @ n) if abs(float(nf @ n)) > 1e-12 else 0.0
        ax.plot(uu, hp[0] + slope * (uu - up[0]), "--", color="C0", lw=1,
                label=f"fitted plane: tilt {block['recovered_tilt'] * 1e3:.3g} mrad, "
                      f"height {block['recovered_offset'] * 1e3:+.3g} mm")
    ax.set_xlim(uu[0], uu[1])
    ax.set_xlabel("distance along the plane (t1) from the nominal contact point [mm]")
    ax.set_ylabel("height above the true plane [mm]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(_title(r, "contour") + f"\narc {block['arc_length'] * 100:.1f} cm, RMS normal error "
                 f"{block['rms_normal_error']:.3f} N, lift-off {100 * block['lift_off_fraction']:.1f} % "
                 "(heights magnified: not to scale)", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)

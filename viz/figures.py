"""Matplotlib figures of rollouts: forces against set-points, errors, contact, joints, MiFRENN weights."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from softtip_pin import Rollout
from softtip_pin._io import atomic_write

__all__ = ["plot_rollout", "plot_compare", "plot_stability_map", "FIGURES"]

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


def _title(r: Rollout) -> str:
    c = r.meta.get("controller", "?")
    sc = r.meta.get("scenario", {}).get("name", "") if isinstance(r.meta.get("scenario"), dict) else ""
    return f"{sc + ' scenario, ' if sc else ''}{c} controller"


def plot_rollout(r: Rollout, out_dir: str | Path) -> list[Path]:
    """Write the standard figures of one rollout into ``out_dir``; returns their paths."""
    plt = _plt()
    out = Path(out_dir)
    paths = []
    t = r.t
    # forces
    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ax[0].plot(t, r.f_n, label="$f_n$ measured")
    ax[0].plot(t, r.f_n_des, "k--", lw=1, label="$f_d$")
    ax[0].set_ylabel("normal force [N]")
    ax[1].plot(t, r.f_t, color="C1", label=r"$\lambda$ measured")
    ax[1].plot(t, r.f_t_des, "k--", lw=1, label=r"$\lambda_d$")
    if np.any(r.slip):
        ax[1].fill_between(t, 0, 1, where=r.slip, transform=ax[1].get_xaxis_transform(), color="r", alpha=0.12,
                           label="slipping")
    ax[1].set_ylabel("tangent force [N]")
    ax[1].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(loc="best", fontsize=8)
    fig.suptitle(_title(r))
    fig.tight_layout()
    paths.append(_save(fig, out / "forces.png"))
    # errors (log)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    f_d = float(np.nanmax(r.f_n_des)) if np.any(np.isfinite(r.f_n_des)) else 1.0
    ax.semilogy(t, np.abs(r.f_n_des - r.f_n) + 1e-12, label="$|e_n|$")
    ax.semilogy(t, np.abs(r.f_t_des - r.f_t) + 1e-12, label="$|e_t|$")
    ax.axhline(0.02 * f_d, color="k", ls="--", lw=0.8, label="2 % of $f_d$")
    ax.set_ylim(1e-7, None)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force error [N]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(_title(r))
    fig.tight_layout()
    paths.append(_save(fig, out / "errors.png"))
    # contact
    fig, ax = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
    ax[0].plot(t, r.p * 1e3)
    ax[0].set_ylabel("penetration p [mm]")
    ax[1].plot(t, np.degrees(r.theta_p), color="C2")
    ax[1].set_ylabel(r"contact angle $\theta_p$ [deg]")
    ax[1].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(_title(r))
    fig.tight_layout()
    paths.append(_save(fig, out / "contact.png"))
    # joints
    fig, ax = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
    names = r.meta.get("joint_names", [f"q{i + 1}" for i in range(r.q.shape[1])])
    for i in range(r.q.shape[1]):
        ax[0].plot(t, r.q[:, i], label=names[i] if i < len(names) else f"q{i + 1}")
        ax[1].plot(t, r.tau[:, i])
    ax[0].set_ylabel("joint angle [rad]")
    ax[1].set_ylabel("torque [N·m]")
    ax[1].set_xlabel("time [s]")
    ax[0].legend(fontsize=8, ncol=3)
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(_title(r))
    fig.tight_layout()
    paths.append(_save(fig, out / "joints.png"))
    # MiFRENN
    if "beta" in r.internals:
        fig, ax = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
        beta = r.internals["beta"]
        ax[0].plot(t, beta, lw=0.8)
        ax[0].set_ylabel(r"consequents $\beta_k$ [rad]")
        ax[1].plot(t, r.internals.get("psi_hat", np.full(len(t), np.nan)), label=r"$\hat\psi$ (estimate)")
        ax[1].plot(t, r.theta_p, "k--", lw=0.8, label=r"$\theta_p$ (force along link 3)")
        ax[1].set_ylabel("direction angle [rad]")
        ax[1].set_xlabel("time [s]")
        ax[1].legend(fontsize=8)
        for a in ax:
            a.grid(alpha=0.3)
        fig.suptitle("MiFRENN weights over time")
        fig.tight_layout()
        paths.append(_save(fig, out / "mifrenn.png"))
    return paths


def plot_compare(rollouts: Sequence[Rollout], labels: Sequence[str], path: str | Path) -> Path:
    """Normal and tangent force of several rollouts on shared axes."""
    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(7.5, 7), sharex=True)
    for r, lab in zip(rollouts, labels, strict=False):
        ax[0].plot(r.t, r.f_n, label=lab)
        ax[1].plot(r.t, r.f_t, label=lab)
        ax[2].semilogy(r.t, np.abs(r.f_n_des - r.f_n) + np.abs(r.f_t_des - r.f_t) + 1e-12, label=lab)
    r0 = rollouts[0]
    ax[0].plot(r0.t, r0.f_n_des, "k--", lw=0.8, label="set-point")
    ax[1].plot(r0.t, r0.f_t_des, "k--", lw=0.8)
    ax[0].set_ylabel("$f_n$ [N]")
    ax[1].set_ylabel(r"$\lambda$ [N]")
    ax[2].set_ylabel("$|e_n|+|e_t|$ [N]")
    ax[2].set_ylim(1e-7, None)
    ax[2].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8, ncol=3)
    fig.tight_layout()
    return _save(fig, Path(path))


def plot_stability_map(rows: Sequence[dict], path: str | Path, title: str = "") -> Path:
    """Knowledge × damping grid: settling time where converged, a cross where not."""
    plt = _plt()
    ws = sorted({r["knowledge"] for r in rows})
    kvs = sorted({r["kv"] for r in rows})
    grid = np.full((len(ws), len(kvs)), np.nan)
    ok = np.zeros_like(grid, bool)
    for r in rows:
        i, j = ws.index(r["knowledge"]), kvs.index(r["kv"])
        ok[i, j] = bool(r.get("converged"))
        if ok[i, j]:
            grid[i, j] = r["settling"]
    fig, ax = plt.subplots(figsize=(7, 4.8))
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis_r")
    for i in range(len(ws)):
        for j in range(len(kvs)):
            ax.text(j, i, f"{grid[i, j]:.2f}" if ok[i, j] else "x", ha="center", va="center",
                    color="w" if ok[i, j] else "r", fontsize=7)
    ax.set_xticks(range(len(kvs)), [f"{k:.3g}" for k in kvs])
    ax.set_yticks(range(len(ws)), [f"{w:+.2f}" for w in ws])
    ax.set_xlabel("damping injection $K_v$ [N·m·s/rad]")
    ax.set_ylabel("knowledge $w$ in the MiFRENN (1 = force along link 3, 0 = rigid tip)")
    fig.colorbar(im, ax=ax, label="settling time [s] (x: not converged)")
    ax.set_title(title or "Stability domain of the MiFRENN scheme")
    fig.tight_layout()
    return _save(fig, Path(path))

"""The contact laws side by side (issue 22): N against p for the seed law, Drake's hydroelastic sphere, Hertz,
and MuJoCo's tip (calibrated for the shipped arm, and the bench's earlier uncalibrated one), measured from
MuJoCo's own static equilibria. Writes docs/figures/contact_laws.png and prints the table of
docs/performance.md.

    python benchmarks/contact_laws.py [--out docs/figures/contact_laws.png]
"""

import argparse

import numpy as np

from softtip_pin.robot.model import load_arm
from softtip_pin.sim.scenario import PAPER
from softtip_pin.studies.bench import (
    MJ_DEFAULT_SOLIMP,
    MJ_DEFAULT_SOLREF,
    calibrate_mujoco,
    calibrated_solref,
    hertz_force,
    hydroelastic_force,
    mujoco_static_curve,
    seed_force,
)

P_TABLE = np.array([0.5e-3, 1e-3, 2e-3, 3e-3])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs/figures/contact_laws.png")
    args = ap.parse_args()
    sc, arm, _ = PAPER.prepared(load_arm())
    q0, _ = sc.initial_state(arm)
    E, R = sc.tip.young_modulus, sc.tip.radius
    k = calibrate_mujoco(arm, q0, E=E, r=R)
    def equilibria(c, name):  # keep the forces that reached a static equilibrium, by penetration
        ok = (c[:, 2] < 1e-2) & (c[:, 0] > 0) & (c[:, 0] < R)
        print(f"MuJoCo {name}: {ok.sum()} of {len(c)} pushes at rest (joint speeds < 0.01 rad/s), "
              f"p up to {c[ok, 0].max() * 1e3:.2f} mm")
        c = c[ok]
        return c[np.argsort(c[:, 0])]

    cal = equilibria(mujoco_static_curve(arm, q0, np.geomspace(0.01, 4.0, 40), calibrated_solref(k), "0.9 0.9"),
                     "calibrated")
    unc = equilibria(mujoco_static_curve(arm, q0, np.geomspace(0.01, 40.0, 50), MJ_DEFAULT_SOLREF, MJ_DEFAULT_SOLIMP),
                     "uncalibrated")

    def at(c, p):  # N at p on a measured, increasing curve
        return np.interp(p, c[:, 0], c[:, 1], right=np.nan)

    rows = [("seed (πE p²)", seed_force(P_TABLE, E)), ("Drake hydroelastic (πE p²(1 − 2p/3R))",
                                                        hydroelastic_force(P_TABLE, E, R)),
            ("Hertz (ν = 0.5)", hertz_force(P_TABLE, E, R)),
            (f'MuJoCo calibrated (solref "{-k:.4g} -5", solimp 0.9 0.9)', at(cal, P_TABLE)),
            (f'MuJoCo uncalibrated (solref "{MJ_DEFAULT_SOLREF}", solimp {MJ_DEFAULT_SOLIMP})', at(unc, P_TABLE))]
    print(f"MuJoCo stiffness for this arm: k = {k:.4f} (solref \"{-k:.4g} -5\")")
    print("| law | 0.5 mm | 1 mm | 2 mm | 3 mm |\n|---|---|---|---|---|")
    for name, vals in rows:
        print(f"| {name} | " + " | ".join("–" if not np.isfinite(v) else f"{v:.4g}" for v in vals) + " |")
    # stiffness at 1 N: dN/dp
    def slope(pp, nn, f=1.0):
        i = np.searchsorted(nn, f)
        return (nn[i] - nn[i - 1]) / (pp[i] - pp[i - 1])

    p_fine = np.linspace(1e-6, 3.5e-3, 400)
    print(f"stiffness at 1 N [N/mm]: seed {slope(p_fine, seed_force(p_fine, E)) / 1e3:.3f}, "
          f"MuJoCo calibrated {slope(cal[:, 0], cal[:, 1]) / 1e3:.3f}, "
          f"uncalibrated {slope(unc[:, 0], unc[:, 1]) / 1e3:.3f}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    mm = p_fine * 1e3
    ax.plot(mm, seed_force(p_fine, E), "k-", lw=2, label="seed law  πE p²  (this package)")
    ax.plot(mm, hydroelastic_force(p_fine, E, R), "C0--", label="Drake hydroelastic  πE p²(1 − 2p/3R)")
    ax.plot(mm, hertz_force(p_fine, E, R), "C2:", label="Hertz, ν = 0.5")
    ax.plot(cal[:, 0] * 1e3, cal[:, 1], "C3o-", ms=3, label=f'MuJoCo calibrated (solref "{-k:.3g} -5", solimp 0.9 0.9)')
    ax.plot(unc[:, 0] * 1e3, unc[:, 1], "C1s-", ms=3, label="MuJoCo uncalibrated (solref 0.03 1, solimp 0.5 0.9 0.005)")
    ax.axvline(2.0, color="0.7", lw=0.8)
    ax.set_xlim(0, 3.5)
    ax.set_ylim(0, 4.5)
    ax.set_xlabel("penetration p [mm]")
    ax.set_ylabel("normal force N [N]")
    ax.set_title(f"Soft tip R = {R * 1e3:g} mm, E = {E / 1e3:g} kPa on a plane (MuJoCo: static equilibria)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

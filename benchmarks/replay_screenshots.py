"""The replay screenshots of the docs: the paper scenario on the shipped arm, UR5 and Panda, rendered by
headless Chromium (Debian's, software WebGL) from the same rollout.html that ``softtip run`` writes.

    python benchmarks/replay_screenshots.py            # writes docs/figures/scene.png, scene_ur5.png, scene_panda.png
    python benchmarks/replay_screenshots.py --out DIR  # elsewhere

Chromium's flags are ECOSYSTEM.md's: no sandbox (root), swiftshader, no network, a fresh profile;
``--virtual-time-budget`` advances the animation clock (4 s: the last second of a 5 s rollout after the
viewer's start-up).
"""

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ROBOTS = (("arm3", "scene.png"), ("ur5", "scene_ur5.png"), ("panda", "scene_panda.png"))


def screenshot(html: Path, png: Path, budget_ms: int = 4000, size=(900, 560)) -> Path:
    """Render ``html`` with headless Chromium into ``png``."""
    exe = shutil.which("chromium")
    if exe is None:
        sys.exit("needs Debian's chromium: apt-get install chromium")
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([exe, "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                        "--hide-scrollbars", f"--window-size={size[0]},{size[1]}", f"--virtual-time-budget={budget_ms}",
                        "--disable-background-networking", "--disable-component-update", "--no-first-run",
                        "--disable-sync", f"--user-data-dir={profile}", f"--screenshot={png}", html.as_uri()],
                       capture_output=True, timeout=180, check=False)
    if not png.is_file():
        sys.exit(f"chromium wrote no screenshot of {html}")
    return png


def main() -> None:
    import softtip_viz as sv

    from softtip_pin.sim.scenario import PAPER, run_scenario

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for robot, name in ROBOTS:
            r = run_scenario(PAPER.with_(robot=robot), "mifrenn")
            html = sv.export_html(r, Path(tmp) / f"{robot}.html")
            print(f"wrote {screenshot(html, args.out / name)}")


if __name__ == "__main__":
    main()

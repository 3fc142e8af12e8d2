"""softtip_viz: Meshcat scenes, recorded animations and Matplotlib figures of softtip-pin rollouts.

Depends on :mod:`softtip_pin`; the library never imports this package.
"""

from .figures import FIGURES, plot_compare, plot_contour, plot_rollout, plot_stability_map

__all__ = ["FIGURES", "plot_compare", "plot_contour", "plot_rollout", "plot_stability_map", "export_html", "serve",
           "Viewer"]


def __getattr__(name):  # meshcat is imported only when a scene is asked for
    if name in ("export_html", "serve", "Viewer"):
        from . import scene

        return getattr(scene, name)
    raise AttributeError(name)

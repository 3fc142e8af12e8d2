"""The knowledge axes of the stability maps and the sweep: what the controller's prior gets wrong.

One module below both :mod:`~softtip_pin.studies.stability` and :mod:`~softtip_pin.studies.sweep`
(each imports it; neither imports the other at module level).
"""

from __future__ import annotations

import math

from ..sim.scenario import Scenario

__all__ = ["PRIORS", "prior_scenario"]

PRIORS = {
    "lever": "knowledge w (lever prior: 0 rigid, 1 nominal soft)",
    "normal": "normal error e [rad] (true plane tilted by e, assumed flat)",
    "normal-assumed": "normal error e [rad] (assumed plane tilted by -e, true flat)",
    "curvature": "true curvature 1/R [1/m] (assumed a plane; > 0 a cylinder, < 0 inside one)",
}
"""The knowledge axes of :func:`run_grid`: what the controller's prior gets wrong (docs/results.md).

``lever``: MiFRENN's knowledge w of the rolling lever. ``normal``: the error e between the assumed
and the true normal, as the true plane tilted by e (``surface_tilt``) under the assumed flat one;
``normal-assumed``: the same e the other way round, the assumed normal turned by −e on a flat truth
(the controllers' ``nominal.normal``), so that the true normal is e from the assumed one in both.
``curvature``: the controller assumes a plane and the truth is a cylinder about the bend axis of
radius 1/|κ| touching it at the contact point (κ < 0: the tip inside it); κ = 0 the plane."""


def prior_scenario(scenario: Scenario, axis: str, value: float) -> Scenario:
    """The scenario with the prior's error ``value`` on ``axis`` (:data:`PRIORS`)."""
    v = float(value)
    if axis == "lever":
        return scenario.with_(**{"mifrenn.knowledge": v})
    if axis == "normal":
        return scenario.with_(surface_tilt=v)
    if axis == "normal-assumed":  # the true normal at +e from the assumed one: the assumed turned by -e
        return scenario.with_(**{"nominal.normal": (math.sin(v), 0.0, math.cos(v))})
    if axis == "curvature":
        if v == 0.0:
            return scenario.with_(surface_shape="plane")
        return scenario.with_(surface_shape="cylinder", surface_radius=1.0 / abs(v), surface_inside=v < 0.0)
    from ..exceptions import ParameterError

    raise ParameterError("prior axis", axis, f"one of {', '.join(PRIORS)}")

"""The physics: the soft tip meeting a rigid surface, and the plant that integrates it.

Owns the tip and the surface, the contact laws and the contact geometry (:mod:`.contact`), the
constrained plant with stick, slip and Coulomb on the whole force (:mod:`.plant`), the contact
events inside a step (:mod:`.events`), the fixed-step integrators (:mod:`.integrators`) and what a
real arm measures, the wrist force/torque sensor (:mod:`.sensors`). It imports the robot layer
below it, never the controllers or the simulation loop.
"""

from . import mesh_surface  # noqa: E402, F401 - registers Surface.mesh and Surface.heightmap

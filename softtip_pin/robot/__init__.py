"""The robot: what the arm is, before anything touches anything.

Owns the Pinocchio model of the shipped 3-DoF arm or of any URDF (:mod:`.model`), the robots known
by name (:mod:`.robots`), the checks that an untrusted URDF and its meshes pass before any parser
sees them (:mod:`.urdf_check`, :mod:`.mesh_paths`), the arm's parameters and URDF writer
(:mod:`.arm_params`), the contact-pose inverse kinematics (:mod:`.ik`, :mod:`.kinematics`) and the
shipped files (:mod:`.resources`). It imports nothing of softtip_pin's other layers: only
``softtip_pin.exceptions``, ``_io``, ``_validate`` and ``_linalg``.
"""

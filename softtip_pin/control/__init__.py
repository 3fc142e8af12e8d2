"""The control: force controllers that read encoders and the wrist sensor, never the true contact.

Owns the shared law (gravity compensation, damping injection, force loops) and the damping, oracle
and nominal controllers (:mod:`.controllers`), the gains derived from the model (:mod:`.gains`), the
MiFRENN network, which knows no robot (:mod:`.mifrenn`), the contact-geometry identification
(:mod:`.contact_id`) and the two learners built on it, adaptive and mifrenn (:mod:`.adaptive`).
It imports the physics and robot layers (the oracle reads the true plant), never the simulation.
"""

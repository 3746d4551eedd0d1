"""Physics simulator that generates the project's default datasets.

``registry.build_dataset(name, seed)`` is the entry point; the modules underneath do one job
each: ``geometry`` (planform and mass integrals), ``frames`` (wing axes and body rates),
``kinematics`` (Berman–Wang stroke, start ramp, servo), ``aero`` (quasi-steady blade-element
loads), ``hinge`` (passive elevation/pitch dynamics), ``loadcell`` (plate statics, dynamics,
noise), ``bench_air`` and ``oil_bayiz`` (the two dataset builders), ``bayiz_kinematics``
(the bundled real trajectories) and ``sampling`` (seeded parameter draws).
"""

SIM_VERSION = "1.0.0"

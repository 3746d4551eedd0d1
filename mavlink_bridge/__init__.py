"""flapinv.mavlink_bridge: the inverse model between an autopilot and the wing drivers, over MAVLink 2.

Data flow (one module each): :mod:`dialect` (``flapinv.xml`` via mavgen) → :mod:`core` (setpoints →
controller chain → wing commands, failsafe, counters; clock-free) ← :mod:`autopilot` (the simulated
autopilot with the physics plant in the loop) → :mod:`session` (both on one simulated clock) →
:mod:`record` / :mod:`fixture` (HIL fixtures: tlog + golden outputs) → :mod:`replay` (lockstep or
real time, :mod:`inject` faults) ; :mod:`link` serves cores over UDP, :mod:`tlog` reads and writes
logs, :mod:`frames` converts NED/FRD ↔ NWU/FLU, :mod:`cli` holds ``flapinv bridge``,
``flapinv autopilot-sim`` and ``flapinv hil``.
"""

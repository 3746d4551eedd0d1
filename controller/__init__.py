"""flapinv.controller: the controller layer, flown offline against the physics simulator.

The chain (one module each): :mod:`attitude` (setpoints → body wrench, wingbeat-averaged PID) →
:mod:`allocation` (wrench → per-wing lift and stroke-offset targets, checked CasADi/DAQP QPs
with priorities, over the wrench model of :mod:`effectiveness`; :mod:`codegen` emits its QP
as C) → :mod:`force_windows` (targets → the force windows the inverse model consumes, from the
templates of :mod:`characterize`) → :mod:`inverse` (learned model → stroke commands) or
:mod:`baselines` (quasi-steady inversion, lookup table), all behind :mod:`commands` →
:mod:`plant` (the dataset physics of every wing unit plus the rigid body of :mod:`vehicle`, one
CasADi rollout per wingbeat). :mod:`scenarios`, :mod:`simulate`, :mod:`plots`, :mod:`compare`
and :mod:`cli` (``flapinv simulate``) run and report it.
"""

"""The bridge's test rig (not flight code): the simulated autopilot, fault injection, tlog files,
HIL fixtures and their record/replay (``flapinv autopilot-sim``, ``flapinv hil``)."""

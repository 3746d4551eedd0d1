"""The offline rig of the controller layer (not flight code): the physics plant, the closed-loop
simulation, its scenarios, plots and comparison tables (``flapinv simulate``)."""

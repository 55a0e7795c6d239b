"""
Simulator layer: the MuJoCo braking simulator and its campaigns, on the core.

:mod:`.brake_sim` is the simulator, :mod:`.campaign` the campaigns (``rms_brake_sim``). Only
the speed under test comes from the core's governor; the physics is MuJoCo's.
"""

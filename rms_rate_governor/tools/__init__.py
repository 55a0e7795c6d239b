"""
Tools layer: command-line programs over the other layers.

``rms_rate_limit`` (:mod:`.rate_limit`: the safe-speed table and the paper's reproduction),
``rms_governor_demo`` (:mod:`.demo`: the main job, the bundled session through the node),
``rms_brake_fit`` (:mod:`.brake_fit`: brake torques from recorded stops) and
``rms_make_brake_tests`` (:mod:`.brake_tests`: brake-test bags from the simulator).
"""

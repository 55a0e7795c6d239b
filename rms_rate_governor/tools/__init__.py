"""
Tools layer: command-line programs over the other layers.

``rms_rate_limit`` (:mod:`.rate_limit`: the safe-speed table and the paper's reproduction) and
``rms_governor_demo`` (:mod:`.demo`: the main job, the bundled session through the node).
"""

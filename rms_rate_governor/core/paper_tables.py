"""
The paper's test matrix and its published figures (core layer: data only).

Ross and McDermott, section III.B: the two SRMS configurations, the three payloads, the new rate
limits the paper derived, the old limits it compared them with, and the stopping travel it
measured at the new rates. The reproduction (``rms_rate_limit --paper``, ``test_paper.py``) and
the simulator's ``paper-matrix`` campaign read them from here.

Layer: core (numpy, numba, pinocchio; no ROS).
"""

# Ross & McDermott, section III.B: new rate limits [ft/s for X, Y, Z; deg/s for R, P, Y].
PAPER_CONFIGS = {1: (-90.0, 90.0, -71.0, 0.0, 0.0, 0.0),
                 2: (-48.0, 118.0, -118.0, -26.0, -39.0, 3.0)}
PAPER_NEW = {
    (1, '32k'): (0.250, 0.252, 0.324, 1.372, 0.687, 0.718),
    (1, '100k'): (0.160, 0.161, 0.207, 0.779, 0.400, 0.411),
    (1, '250k'): (0.123, 0.124, 0.159, 0.497, 0.269, 0.267),
    (2, '32k'): (0.361, 0.349, 0.287, 0.195, 0.502, 0.935),
    (2, '100k'): (0.231, 0.223, 0.183, 0.112, 0.291, 0.542),
    (2, '250k'): (0.177, 0.171, 0.141, 0.730, 0.193, 0.361),
}
PAYLOADS = ('32k', '100k', '250k')
# The paper's old limits [ft/s, deg/s] and its measured stopping distances and angles at the
# new rates [ft, deg] (section III.B; * = over the 2 ft criterion).
PAPER_OLD = {'32k': (0.153, 0.498), '100k': (0.100, 0.284), '250k': (0.071, 0.180)}
PAPER_TRAVEL = {
    (1, '32k'): (0.990, 0.354, 2.365, 2.027, 3.417, 3.177),
    (1, '100k'): (0.749, 0.223, 2.362, 1.907, 3.497, 3.000),
    (1, '250k'): (0.624, 0.228, 2.225, 2.037, 3.690, 2.770),
    (2, '32k'): (1.445, 1.364, 0.975, 0.101, 0.229, 0.445),
    (2, '100k'): (1.283, 1.215, 0.874, 0.101, 0.229, 0.435),
    (2, '250k'): (1.161, 1.101, 0.831, 1.206, 0.232, 0.444),
}

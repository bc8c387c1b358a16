"""Gimbal stabilization controller: pure core (model, laws) and firmware shell (codec, loop).

Axis order everywhere is (phi, psi, theta): outer gimbal roll about its X, inner gimbal
yaw about its Z, platform pitch about its Y (the paper's eq. 8 ordering).
"""

"""The constants of the paper's experiment (Sect. 4), in one place: everything else imports them from here.

SI units. These are the values of the published bench; an arm file carries its own arm, and the law table
(`flexsym.bench.laws`) uses these only where the arm file says nothing.
"""

from __future__ import annotations

KP = 36.25  #: joint PD gain of eq. (12), N m/rad
KD = 0.02  #: joint PD gain of eq. (12), N m s/rad
DEGREE = 19  #: degree of the design output's polynomial in the experiment, eq. (10)
ANGLE_DEG = 180.0  #: the slew of Sect. 4, deg
T = 2.2  #: its motion time, s
SAMPLE_RATE_HZ = 4000.0  #: the controller's rate, Hz
VELOCITY_CUTOFF_HZ = 300.0  #: cut-off of the first-order filter on encoder differences that estimates theta_c', Hz
RIGID_DEGREE = 7  #: eq. (14): the rigid polynomial, zero velocity, acceleration and jerk at both ends
TORQUE_MAX = 1.2  #: the actuator limit the figures assume, N m ("about 1 N m" of torque in the paper)

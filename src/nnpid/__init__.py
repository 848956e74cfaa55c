"""nnpid: trajectory-tracking control of differential-drive mobile robots (DDMR).

The flagship is the online-trained neural-network PID controller of Ly, Thai and Phong,
"Design of neural network-PID controller for trajectory tracking of differential drive
mobile robot" (see docs/paper.md for the equation numbers cited throughout).
"""

__version__ = "0.1.0"

"""nnpid: trajectory-tracking control of differential-drive mobile robots (DDMR).

The flagship is the online-trained neural-network PID controller of Ly, Thai and Phong,
"Design of neural network-PID controller for trajectory tracking of differential drive
mobile robot" (see docs/paper.md for the equation numbers cited throughout).
"""

__version__ = "0.1.0"

__all__ = ["check_controller", "check_plant"]


def __getattr__(name: str) -> object:
    """`nnpid.check_controller` and `nnpid.check_plant` (checks.py), imported on first use so
    that `import nnpid` stays light (the CLI installs its signal handlers first)."""
    if name in __all__:
        from nnpid import checks

        return getattr(checks, name)
    raise AttributeError(f"module 'nnpid' has no attribute {name!r}")

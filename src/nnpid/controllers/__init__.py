"""Trajectory-tracking controllers; all share the contract of :mod:`nnpid.controllers.base`."""

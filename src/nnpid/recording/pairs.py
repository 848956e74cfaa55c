"""Training pairs from a recording: the network input of `nnpid train` and the recorded label.

The input is learning/model.py's `features`: the robot-frame error e_r of eq. (4) between the
recorded pose and the recorded reference, the PID-TV's filtered error rate and clamped error
integral replayed along the recorded errors (controllers/pid_tv.py `PidTv.sample`, the states
learning/dataset.py's `Labelled` records), and the feedforward V_d, Ω_d. The label is eq. (12)
from the recorded commands: u_m = (V_d - V, Ω_d - Ω). For a recording of the PID-TV itself the
pairs are exactly those a live teacher would have labelled on the same states.
"""

from __future__ import annotations

from functools import reduce

import numpy as np

from nnpid.controllers.pid_tv import PidTv, PidTvGains
from nnpid.errors import robot_frame_error
from nnpid.learning.dataset import MAX_LABELLED_ERROR, DataSet
from nnpid.learning.model import INPUTS, features
from nnpid.recording.recording import Recording

SEGMENT_S = 10.0  # s: the validation split holds out whole segments of this length


def training_pairs(rec: Recording, gains: PidTvGains) -> DataSet:
    """(x, u_m) of every sample of `rec` within MAX_LABELLED_ERROR of its reference.

    Step k's period is t_k - t_k-1 (the first step takes the second's). The group of a sample
    is its SEGMENT_S-long segment of the recording (neighbouring samples are alike, so the
    validation split holds out whole segments).
    """
    teacher = PidTv(gains)
    e_r = robot_frame_error(rec.pose_d, rec.pose)
    dt = np.diff(rec.t, prepend=2 * rec.t[0] - rec.t[1])
    x = np.empty((rec.n_samples, len(INPUTS)))
    for k in range(rec.n_samples):
        integral = teacher.states.integral  # before this step's integration, as the teacher
        teacher.sample(e_r[k : k + 1], rec.v_d[k], rec.omega_d[k], float(dt[k]))
        x[k] = features(e_r[k : k + 1], teacher.states.derivative, integral, rec.v_d[k],
                        rec.omega_d[k])[0]  # fmt: skip
    u_m = np.column_stack([rec.v_d - rec.v, rec.omega_d - rec.omega])
    keep = np.hypot(e_r[:, 0], e_r[:, 1]) < MAX_LABELLED_ERROR
    group = ((rec.t - rec.t[0]) // SEGMENT_S).astype(int)
    return DataSet(x[keep], u_m[keep], group[keep])


def recorded_pairs(recordings: list[Recording], gains: PidTvGains) -> DataSet:
    """The training pairs of several recordings (their segments numbered one after the other)."""
    data = reduce(DataSet.join, (training_pairs(rec, gains) for rec in recordings))
    if len(np.unique(data.group)) < 2:
        raise ValueError(
            f"--from: {len(data)} usable samples in one segment of {SEGMENT_S:g} s; two or more "
            "are needed (whole segments are held out for validation)"
        )
    return data
